"""A matched multi-view sequence: what fusion, training, calibration and evaluation consume.

A :class:`Session` holds T ticks of K cameras looking at one person (the main person, when a
recording has several): per camera, the skeleton in that camera's depth frame, its per-joint
confidence and its device timestamp. Simulated sessions also carry the truth in the world frame.
Files (recordings, the MCAP session format) are read into this shape by :mod:`skelfuse.io`; the
simulator (:mod:`skelfuse.sim`) produces it directly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import InputValueError, ShapeError

#: Timestamp of a camera that has no frame at a tick (its row is all NONE).
MISSING_TIMESTAMP_US = -1
#: ``metadata`` key: names of the joints whose truth the source did not measure (stand-ins).
TRUTH_STAND_INS = "truth_stand_ins"


@dataclass
class Session:
    """T ticks × K cameras × J joints of one person.

    Attributes
    ----------
    positions: float32[T,K,J,3], millimetres, each camera's depth frame (NaN allowed where NONE).
    confidence: uint8[T,K,J], SDK levels 0 NONE, 1 LOW, 2 MEDIUM (3 HIGH never occurs in SDK 1.x).
    timestamps_us: int64[T,K], device timestamps; ``MISSING_TIMESTAMP_US`` where a camera has no frame.
    rig: the :class:`~skelfuse.Rig` the cameras belong to, or None when not calibrated yet.
    topology: the :class:`~skelfuse.Topology` of the joints (default K4ABT 32).
    truth: float32[T,J,3] world millimetres (simulator or reference system), or None.
    orientations: float32[T,K,J,4] quaternions wxyz in the camera frame, or None.
    body_ids: int64[T,K] tracker body id per camera, -1 where missing, or None.
    metadata: free JSON-able metadata (source files, simulator settings, ...);
    ``metadata["truth_stand_ins"]``: joint names whose truth is a stand-in, not a measurement
    (a motion-capture clip without fingers), see :meth:`measured_truth`.
    """

    positions: np.ndarray
    confidence: np.ndarray
    timestamps_us: np.ndarray
    rig: Any = None
    topology: Any = None
    truth: np.ndarray | None = None
    orientations: np.ndarray | None = None
    body_ids: np.ndarray | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from . import K4ABT_32

        if self.topology is None:
            self.topology = K4ABT_32
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float32)
        self.confidence = np.ascontiguousarray(self.confidence, dtype=np.uint8)
        self.timestamps_us = np.ascontiguousarray(self.timestamps_us, dtype=np.int64)
        p, c, t = self.positions, self.confidence, self.timestamps_us
        if p.ndim != 4 or p.shape[3] != 3:
            raise ShapeError(f"Session.positions: expected shape (T, K, J, 3), got {p.shape}")
        T, K, J, _ = p.shape
        if J != len(self.topology.names):
            raise ShapeError(
                f"Session.positions: topology {self.topology.name} has {len(self.topology.names)} joints, data has {J}"
            )
        if c.shape != (T, K, J):
            raise ShapeError(f"Session.confidence: expected shape {(T, K, J)}, got {c.shape}")
        if t.shape != (T, K):
            raise ShapeError(f"Session.timestamps_us: expected shape {(T, K)}, got {t.shape}")
        if self.truth is not None:
            self.truth = np.ascontiguousarray(self.truth, dtype=np.float32)
            if self.truth.shape != (T, J, 3):
                raise ShapeError(f"Session.truth: expected shape {(T, J, 3)}, got {self.truth.shape}")
        if self.orientations is not None:
            self.orientations = np.ascontiguousarray(self.orientations, dtype=np.float32)
            if self.orientations.shape != (T, K, J, 4):
                raise ShapeError(f"Session.orientations: expected shape {(T, K, J, 4)}, got {self.orientations.shape}")
        if self.body_ids is not None:
            self.body_ids = np.ascontiguousarray(self.body_ids, dtype=np.int64)
            if self.body_ids.shape != (T, K):
                raise ShapeError(f"Session.body_ids: expected shape {(T, K)}, got {self.body_ids.shape}")
        if self.rig is not None and self.rig.num_cameras != K:
            raise ShapeError(f"Session: rig has {self.rig.num_cameras} cameras, data has {K}")

    def measured_truth(self) -> np.ndarray | None:
        """float32[T,J,3]: ``truth`` with the stand-in joints (``metadata["truth_stand_ins"]``) NaN —
        what evaluation scores and training learns from; None without truth. A stand-in keeps the
        simulated body whole (the simulated tracker sees it), but no one measured where it was."""
        if self.truth is None:
            return None
        names = list(self.topology.names)
        stand_ins = self.metadata.get(TRUTH_STAND_INS) or []
        unknown = [n for n in stand_ins if n not in names]
        if unknown:
            raise InputValueError(f"Session.metadata[{TRUTH_STAND_INS!r}]: expected joint names of {self.topology.name}, got {unknown}")
        truth = self.truth.copy()
        truth[:, [names.index(n) for n in stand_ins]] = np.nan
        return truth

    @property
    def num_frames(self) -> int:
        """T, the number of ticks."""
        return int(self.positions.shape[0])

    @property
    def num_cameras(self) -> int:
        """K, the number of cameras."""
        return int(self.positions.shape[1])

    def __len__(self) -> int:
        return self.num_frames

    def aligned_in_time(self, shift_frames: "np.ndarray | None" = None) -> "Session":
        """This session with each camera's frames moved by whole ticks so that every tick shows one
        instant: camera k's tick t takes its tick t + shift_k (``shift_frames`` int[K], default the
        rig's :meth:`~skelfuse.Rig.time_offsets_frames` rounded — what the skeleton calibration
        measured); ticks left without a frame are NONE (NaN positions, timestamp
        ``MISSING_TIMESTAMP_US``). For recordings without usable timestamps (NTU ``.skeleton``) or
        matched without the rig's offsets. ``metadata["time_alignment"]`` records the shifts."""
        if shift_frames is None:
            lags = None if self.rig is None else self.rig.time_offsets_frames()
            shift_frames = np.zeros(self.num_cameras) if lags is None else lags
        shifts = np.rint(np.asarray(shift_frames, np.float64)).astype(np.int64)
        if shifts.shape != (self.num_cameras,):
            raise ShapeError(f"shift_frames: expected {self.num_cameras} values (one per camera), got shape {shifts.shape}")
        def shifted(per_tick: np.ndarray | None, fill) -> np.ndarray | None:
            return None if per_tick is None else shift_cameras(per_tick, shifts, fill)

        out = Session(
            positions=shifted(self.positions, np.nan),
            confidence=shifted(self.confidence, 0),
            timestamps_us=shifted(self.timestamps_us, MISSING_TIMESTAMP_US),
            rig=self.rig,
            topology=self.topology,
            truth=self.truth,
            orientations=shifted(self.orientations, np.nan),
            body_ids=shifted(self.body_ids, -1),
            metadata=dict(self.metadata),
        )
        out.metadata["time_alignment"] = {"shift_frames": shifts.tolist()}
        return out

    def slice(self, start: int, stop: int) -> "Session":
        """The ticks ``start:stop`` as a new session (arrays are views where numpy allows)."""
        s = slice(start, stop)
        return Session(
            positions=self.positions[s],
            confidence=self.confidence[s],
            timestamps_us=self.timestamps_us[s],
            rig=self.rig,
            topology=self.topology,
            truth=None if self.truth is None else self.truth[s],
            orientations=None if self.orientations is None else self.orientations[s],
            body_ids=None if self.body_ids is None else self.body_ids[s],
            metadata=dict(self.metadata),
        )


def shift_cameras(per_tick: np.ndarray, shifts, fill) -> np.ndarray:
    """``per_tick`` [T, K, ...] with camera k's column moved by ``shifts[k]`` ticks (:func:`shift_ticks`)."""
    return np.stack([shift_ticks(per_tick[:, k], int(s), fill) for k, s in enumerate(shifts)], axis=1)


def shift_ticks(values: np.ndarray, shift: int, fill) -> np.ndarray:
    """``values`` [T, ...] with tick t taking tick t + ``shift`` (positive: the data ran late);
    ticks with nothing to take get ``fill``."""
    out = np.full_like(values, fill)
    t = len(values)
    shift = int(np.clip(shift, -t, t))
    if shift >= 0:
        out[: max(0, t - shift)] = values[shift:]
    else:
        out[-shift:] = values[: t + shift]
    return out
