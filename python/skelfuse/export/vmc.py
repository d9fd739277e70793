"""VMC protocol over OSC: drive VR avatars (Virtual Motion Capture, VSeeFace, Warudo, EVMC4U in Unity).

VMC (protocol.vmc.info) is OSC over UDP; a *Marionette* (the receiver that draws the avatar)
listens on port 39539 by default. Each fused frame goes out as one OSC bundle of:

* ``/VMC/Ext/Root/Pos`` ``s f f f f f f f`` — "root", position (m), rotation quaternion (x, y, z, w):
  the avatar's root, at the world origin (the hips carry the body's position);
* ``/VMC/Ext/Bone/Pos`` ``s f f f f f f f`` per bone — a Unity ``HumanBodyBones`` name, the bone's
  local position (m) and local rotation (x, y, z, w) in Unity's left-handed, y-up axes, relative to a
  VRM T-pose (see :mod:`.unity`);
* ``/VMC/Ext/OK`` ``i`` — 1: an avatar is loaded (the data is valid);
* ``/VMC/Ext/T`` ``f`` — the frame's time in seconds since the sink's first frame (the sender's
  relative time, as the spec means it: a float32 of Unix seconds would resolve 128 s).

The argument types are those EVMC4U (the reference Unity receiver) checks before it applies a message.
VMC drives one avatar: the sink follows one person (``person_id``, default the first it sees).
The OSC bytes are skelfuse's own (:mod:`.osc`, checked against python-osc in the tests): no extra
package is needed.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InputValueError
from . import osc
from .live import LivePoses
from .rotations import BodyAxes
from .unity import HumanoidMap, UnityFrame

#: The port VMC Marionettes (receivers) listen on by default.
DEFAULT_PORT = 39539
ROOT_ADDRESS = "/VMC/Ext/Root/Pos"
BONE_ADDRESS = "/VMC/Ext/Bone/Pos"
OK_ADDRESS = "/VMC/Ext/OK"
TIME_ADDRESS = "/VMC/Ext/T"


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

        self.topology = topology or K4ABT_32
        self.client = osc.UdpSender(host, port)
        self._bones = osc.TransformMessages(BONE_ADDRESS)
        # The same every frame: the root at the origin and "an avatar is loaded".
        self._root = osc.TransformMessages(ROOT_ADDRESS).element("root", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
        self._ok = osc.element(osc.message(OK_ADDRESS, "i", 1))
        self.poses = LivePoses(self.topology, axes, rig)
        self.person_id = person_id
        self._humanoid: HumanoidMap | None = None
        self.frames_sent = 0
        #: The first sent frame's timestamp: ``/VMC/Ext/T`` counts from it.
        self._start_us: int | None = None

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
        elements = [self._root]
        for bone in self._humanoid.bones(filled, rotations, rest_bones):
            elements.append(self._bones.element(bone.name, *bone.position_m.tolist(), *bone.rotation_xyzw.tolist()))
        elements.append(self._ok)
        if self._start_us is None:
            self._start_us = int(timestamp_us)
        elements.append(osc.element(osc.message(TIME_ADDRESS, "f", (int(timestamp_us) - self._start_us) / 1e6)))
        self.client.send(osc.bundle(elements))
        self.frames_sent += 1
        return True

    def close(self) -> None:
        """Tell the receiver the data stopped (``/VMC/Ext/OK 0``) and close the socket."""
        try:
            self.client.send(osc.message(OK_ADDRESS, "i", 0))
        except OSError:
            pass  # the receiver may already be gone; nothing to report at shutdown
        self.client.close()
