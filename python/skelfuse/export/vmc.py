"""VMC protocol over OSC: drive VR avatars (Virtual Motion Capture, VSeeFace, Warudo, EVMC4U in Unity).

VMC (protocol.vmc.info) is OSC over UDP; a *Marionette* (the receiver that draws the avatar)
listens on port 39539 by default. Each fused frame goes out as one OSC bundle of:

* ``/VMC/Ext/Root/Pos`` ``s f f f f f f f`` — "root", position (m), rotation quaternion (x, y, z, w):
  the avatar's root, at the world origin (the hips carry the body's position);
* ``/VMC/Ext/Bone/Pos`` ``s f f f f f f f`` per bone — a Unity ``HumanBodyBones`` name, the bone's
  local position (m) and local rotation (x, y, z, w) in Unity's left-handed, y-up axes, relative to a
  VRM T-pose (see :mod:`.unity`);
* ``/VMC/Ext/OK`` ``i`` — 1: an avatar is loaded (the data is valid);
* ``/VMC/Ext/T`` ``f`` — the frame's time in seconds.

The argument types are those EVMC4U (the reference Unity receiver) checks before it applies a message.
VMC drives one avatar: the sink follows one person (``person_id``, default the first it sees).
Needs python-osc (``pip install skelfuse[vr]``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InputValueError
from .live import LivePoses
from .rotations import BodyAxes
from .unity import HumanoidMap, UnityFrame

#: The port VMC Marionettes (receivers) listen on by default.
DEFAULT_PORT = 39539
ROOT_ADDRESS = "/VMC/Ext/Root/Pos"
BONE_ADDRESS = "/VMC/Ext/Bone/Pos"
OK_ADDRESS = "/VMC/Ext/OK"
TIME_ADDRESS = "/VMC/Ext/T"


def _pythonosc() -> Any:
    try:
        from pythonosc import osc_bundle_builder, osc_message_builder, udp_client
    except ImportError:
        raise InputValueError(
            "VMC output needs python-osc: pip install 'skelfuse[vr]' (or pip install python-osc)"
        ) from None
    return osc_bundle_builder, osc_message_builder, udp_client


def parse_address(spec: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``HOST``, port 39539) → (host, port); :class:`InputValueError` if malformed."""
    host, _, port = spec.rpartition(":") if ":" in spec else (spec, "", str(DEFAULT_PORT))
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputValueError(f"VMC address: expected HOST:PORT (e.g. 127.0.0.1:{DEFAULT_PORT}), got {spec!r}")
    return host, int(port)


class VmcSink:
    """Send fused skeletons to a VMC receiver at ``host:port``.

    ``VmcSink(host, port, topology=K4ABT_32, axes=None, rig=None, person_id=None)``: ``axes``
    (:class:`BodyAxes`) default to the first frame's up and ``rig``'s camera 0 forward.
    ``send(timestamp_us, person_id, positions f32[J,3] world mm, confidence f32[J], rotations=None)``:
    ``rotations`` float[J,3,3] rest-relative (from :mod:`.rotations`) or None to solve them here.
    """

    def __init__(
        self,
        host: str,
        port: int = DEFAULT_PORT,
        *,
        topology: Any = None,
        axes: BodyAxes | None = None,
        rig: Any = None,
        person_id: int | None = None,
    ) -> None:
        from .. import K4ABT_32

        self._bundle, self._message, udp_client = _pythonosc()
        self.topology = topology or K4ABT_32
        self.client = udp_client.UDPClient(host, port)
        self.poses = LivePoses(self.topology, axes, rig)
        self.person_id = person_id
        self._humanoid: HumanoidMap | None = None
        self.frames_sent = 0

    def send(
        self,
        timestamp_us: int,
        person_id: int,
        positions: np.ndarray,
        confidence: np.ndarray,
        rotations: np.ndarray | None = None,
    ) -> bool:
        """Send one frame; False when it is not sent: another person's (this sink follows one), or the
        person has not yet shown every joint once."""
        if self.person_id is None:
            self.person_id = person_id
        if person_id != self.person_id:
            return False
        pose = self.poses.update(person_id, positions)
        if pose is None:
            return False  # not every joint seen yet: the avatar's proportions are not known
        filled, solved, rest_bones = pose
        if rotations is None:
            rotations = solved
        if self._humanoid is None:
            axes = self.poses._people[person_id]["solver"].axes
            self._humanoid = HumanoidMap(self.topology, UnityFrame(axes))
        bundle = self._bundle.OscBundleBuilder(self._bundle.IMMEDIATELY)
        bundle.add_content(self._transform(ROOT_ADDRESS, "root", np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])))
        for bone in self._humanoid.bones(filled, rotations, rest_bones):
            bundle.add_content(self._transform(BONE_ADDRESS, bone.name, bone.position_m, bone.rotation_xyzw))
        bundle.add_content(self._build(OK_ADDRESS, [(1, "i")]))
        bundle.add_content(self._build(TIME_ADDRESS, [(timestamp_us / 1e6, "f")]))
        self.client.send(bundle.build())
        self.frames_sent += 1
        return True

    def _transform(self, address: str, name: str, position: np.ndarray, rotation_xyzw: np.ndarray) -> Any:
        values = [(name, "s")] + [(float(v), "f") for v in position] + [(float(v), "f") for v in rotation_xyzw]
        return self._build(address, values)

    def _build(self, address: str, values: list[tuple[Any, str]]) -> Any:
        msg = self._message.OscMessageBuilder(address=address)
        for value, kind in values:
            msg.add_arg(value, kind)
        return msg.build()

    def close(self) -> None:
        """Tell the receiver the data stopped (``/VMC/Ext/OK 0``) and close the socket."""
        try:
            self.client.send(self._build(OK_ADDRESS, [(0, "i")]))
        except OSError:
            pass  # the receiver may already be gone; nothing to report at shutdown
        self.client.close()
