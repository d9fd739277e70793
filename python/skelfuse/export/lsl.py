"""Lab Streaming Layer outlet: fused skeletons for labs that record them with EEG, EMG, force plates.

One LSL stream (type ``Mocap``) per sink, one sample per fused frame: for each joint x, y, z (world
mm) and its fused confidence — ``4·J`` channels (double precision, so the tick time keeps microseconds), described in the stream's XML header
(``<channels>`` with label, unit and type, the XDF mocap convention), with the rig's world frame
and the topology in ``<acquisition>``. ``with_rotations=True`` appends each joint's K4ABT-convention
orientation quaternion (w, x, y, z, world). Samples are stamped with the LSL clock when sent
(LSL maps clocks between hosts itself); the person id and the fusion tick time go in the last two
channels (``person_id``, ``tick_time_s``) so recordings keep both. Needs pylsl, which ships liblsl (``pip install skelfuse[lsl]``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InputValueError, ShapeError
from .live import LivePoses
from .rotations import BodyAxes, k4abt_frames
from ._quat import quat_from_matrix

STREAM_TYPE = "Mocap"


def _pylsl() -> Any:
    try:
        import pylsl
    except ImportError:
        raise InputValueError("LSL output needs pylsl: pip install 'skelfuse[lsl]' (or pip install pylsl)") from None
    return pylsl


def channel_labels(topology: Any, with_rotations: bool = False) -> list[tuple[str, str, str]]:
    """(label, unit, type) of every channel, in sample order."""
    out = []
    for name in topology.names:
        out += [
            (f"{name}_X", "millimeters", "PositionX"),
            (f"{name}_Y", "millimeters", "PositionY"),
            (f"{name}_Z", "millimeters", "PositionZ"),
            (f"{name}_confidence", "normalized", "Confidence"),
        ]
    if with_rotations:
        for name in topology.names:
            out += [(f"{name}_Q{c}", "normalized", f"Orientation{c}") for c in "WXYZ"]
    out.append(("person_id", "", "PersonId"))
    out.append(("tick_time_s", "seconds", "Timestamp"))
    return out


class LslSink:
    """An LSL outlet named ``name``; see the module doc. ``send`` as every sink's."""

    def __init__(
        self,
        name: str,
        *,
        topology: Any = None,
        fps: float = 30.0,
        rig: Any = None,
        axes: BodyAxes | None = None,
        with_rotations: bool = False,
        source_id: str | None = None,
    ) -> None:
        from .. import K4ABT_32

        if not name:
            raise InputValueError("LSL stream name must not be empty")
        self.pylsl = _pylsl()
        self.topology = topology or K4ABT_32
        self.with_rotations = with_rotations
        self.labels = channel_labels(self.topology, with_rotations)
        info = self.pylsl.StreamInfo(
            name, STREAM_TYPE, len(self.labels), fps, self.pylsl.cf_double64, source_id or f"skelfuse-{name}"
        )
        channels = info.desc().append_child("channels")
        for label, unit, kind in self.labels:
            ch = channels.append_child("channel")
            ch.append_child_value("label", label)
            ch.append_child_value("unit", unit)
            ch.append_child_value("type", kind)
        acquisition = info.desc().append_child("acquisition")
        acquisition.append_child_value("manufacturer", "skelfuse")
        acquisition.append_child_value("topology", self.topology.name)
        acquisition.append_child_value("world_frame", getattr(rig, "world_frame", "unknown"))
        self.outlet = self.pylsl.StreamOutlet(info)
        self.poses = LivePoses(self.topology, axes, rig) if with_rotations else None
        self._previous_quats: dict[int, np.ndarray] = {}

    def sample(
        self, timestamp_us: int, person_id: int, positions: np.ndarray, confidence: np.ndarray, rotations: Any = None
    ) -> np.ndarray:
        """float64[channels]: the sample ``send`` pushes."""
        j = len(self.topology.names)
        p = np.asarray(positions, dtype=np.float32)
        c = np.asarray(confidence, dtype=np.float32)
        if p.shape != (j, 3) or c.shape != (j,):
            raise ShapeError(
                f"LSL sample: expected positions ({j}, 3) and confidence ({j},), got {p.shape} and {c.shape}"
            )
        parts = [np.concatenate([p, c[:, None]], axis=1).ravel()]
        if self.with_rotations:
            assert self.poses is not None
            pose = self.poses.update(person_id, p)
            if pose is None:
                q = np.full((j, 4), np.nan)  # not every joint seen yet: no body axes, no rotations
            else:
                g = pose[1] if rotations is None else np.asarray(rotations, dtype=np.float64)
                axes = self.poses._people[person_id]["solver"].axes
                # In the hemisphere of this person's previous sample (no sign flip between samples).
                q = quat_from_matrix(k4abt_frames(g[None], self.topology, axes)[0], self._previous_quats.get(person_id))
                self._previous_quats[person_id] = q
            parts.append(q.ravel())
        parts.append(np.array([person_id, timestamp_us / 1e6]))
        return np.concatenate(parts).astype(np.float64)

    def send(
        self, timestamp_us: int, person_id: int, positions: np.ndarray, confidence: np.ndarray, rotations: Any = None
    ) -> None:
        """Push one fused frame (NaN where a joint is missing)."""
        self.outlet.push_sample(self.sample(timestamp_us, person_id, positions, confidence, rotations).tolist())

    def close(self) -> None:
        """Destroy the outlet (inlets see the stream end)."""
        del self.outlet
