"""What a view draws, as world-frame arrays, independent of the drawing library."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import _core

#: A fused joint is drawn as occluded when no camera observed it (best level below MEDIUM: only
#: predicted, LOW, or not seen at all).
OBSERVED_LEVEL = _core.OBSERVED
#: Length of the drawn camera viewing direction (mm).
CAMERA_ARROW_MM = 400.0


@dataclass
class Scene:
    """T frames of one rig.

    cameras_mm float[K,3] camera centres and camera_forward float[K,3] unit viewing directions
    (world); views_mm float[T,K,J,3] each camera's skeleton in the world (NaN where NONE);
    fused_mm float[T,J,3]; occluded bool[T,J] (fused joints no camera observed); bones int[B,2];
    up float[3] the world's up; timestamps_us int[T]; camera_ids list[int].
    """

    cameras_mm: np.ndarray
    camera_forward: np.ndarray
    views_mm: np.ndarray | None
    fused_mm: np.ndarray
    occluded: np.ndarray
    bones: np.ndarray
    up: np.ndarray
    timestamps_us: np.ndarray
    camera_ids: list[int]

    @property
    def num_frames(self) -> int:
        return int(self.fused_mm.shape[0])


def _cameras(rig: Any) -> tuple[np.ndarray, np.ndarray, list[int]]:
    if rig is None:
        return np.zeros((0, 3)), np.zeros((0, 3)), []
    m = np.asarray(rig.world_from_camera, dtype=np.float64)
    return m[:, :3, 3], m[:, :3, 2], list(rig.camera_ids)


def scene_from_session(session: Any, method: Any = "robust") -> Scene:
    """Fuse ``session`` (with a rig) and gather everything to draw."""
    from .. import transform_points
    from ..export.fused import fuse_session
    from ..export.rotations import estimate_up

    fused = fuse_session(session, method)
    k = session.num_cameras
    views = np.stack(
        [transform_points(session.rig.world_from_camera[c], session.positions[:, c]) for c in range(k)], axis=1
    )
    views = np.where((session.confidence > 0)[..., None], views, np.nan)
    best = session.confidence.max(axis=1)
    occluded = (best < OBSERVED_LEVEL) | ~np.all(np.isfinite(fused.positions), axis=-1)
    cams, forward, ids = _cameras(session.rig)
    return Scene(
        cams,
        forward,
        views,
        fused.positions,
        occluded,
        np.asarray(session.topology.bones),
        estimate_up(fused.positions, session.topology),
        fused.timestamps_us,
        ids,
    )


def scene_from_fused_frames(
    positions_mm: np.ndarray, confidence: np.ndarray, timestamps_us: np.ndarray, topology: Any, rig: Any = None
) -> Scene:
    """A scene of fused frames only (e.g. received live from a server): positions float[T,J,3],
    confidence float[T,J] (the fused level: highest among the views)."""
    from ..export.rotations import estimate_up

    p = np.asarray(positions_mm, dtype=np.float64)
    c = np.asarray(confidence)
    occluded = (c < OBSERVED_LEVEL) | ~np.all(np.isfinite(p), axis=-1)
    cams, forward, ids = _cameras(rig)
    return Scene(
        cams,
        forward,
        None,
        p,
        occluded,
        np.asarray(topology.bones),
        estimate_up(p, topology),
        np.asarray(timestamps_us, dtype=np.int64),
        ids,
    )
