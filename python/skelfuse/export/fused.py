"""Fuse a whole session for export: positions, confidence, tick times and, on demand, rotations."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..session import MISSING_TIMESTAMP_US
from .rotations import JointRotations, fill_missing, fuse_orientations, solve_rotations

#: Frame time assumed when a session's timestamps do not give one (30 fps, the K4ABT rate).
DEFAULT_FRAME_TIME_S = 1.0 / 30.0


@dataclass
class FusedSequence:
    """T fused frames: positions float32[T,J,3] world mm (NaN where no camera saw a joint),
    confidence float32[T,J], timestamps_us int64[T] (each tick's earliest camera timestamp),
    the session's topology and rig, and frame_time_s (median tick spacing)."""

    positions: np.ndarray
    confidence: np.ndarray
    timestamps_us: np.ndarray
    topology: Any
    rig: Any
    frame_time_s: float
    orientations: np.ndarray | None = None
    orientation_confidence: np.ndarray | None = None

    def rotations(self) -> JointRotations:
        """Continuous joint rotations (steered by the cameras' fused K4ABT orientations when the session has them)."""
        frames = mask = None
        if self.orientations is not None:
            frames, mask = fuse_orientations(self.orientations, self.orientation_confidence, self.rig.world_from_camera)
        return solve_rotations(
            self.filled(), self.topology, rig=self.rig, orientations_world=frames, orientation_mask=mask
        )

    def filled(self) -> np.ndarray:
        """float32[T,J,3]: positions with missing joints held (:func:`~.rotations.fill_missing`)."""
        return fill_missing(self.positions, self.topology)


def fuse_session(session: Any, method: Any = "robust", progress: bool = False) -> FusedSequence:
    """Fuse ``session`` (a :class:`~skelfuse.session.Session` with a rig) with ``method`` (a name or a
    :class:`~skelfuse.FusionModel`)."""
    from .. import Fuser

    fuser = Fuser(session.rig, method, topology=session.topology)
    positions, confidence, _ = fuser.fuse_batch(session.positions, session.confidence, with_confidence=True)
    ts = session.timestamps_us
    valid = ts != MISSING_TIMESTAMP_US
    tick_us = np.where(valid, ts, np.iinfo(np.int64).max).min(axis=1)
    tick_us = np.where(valid.any(axis=1), tick_us, MISSING_TIMESTAMP_US)
    steps = np.diff(tick_us[tick_us != MISSING_TIMESTAMP_US])
    frame_time_s = float(np.median(steps)) / 1e6 if len(steps) and np.median(steps) > 0 else DEFAULT_FRAME_TIME_S
    return FusedSequence(
        positions,
        confidence,
        tick_us,
        session.topology,
        session.rig,
        frame_time_s,
        orientations=session.orientations,
        orientation_confidence=session.confidence,
    )
