"""The rerun view (optional extra ``viz``: ``pip install skelfuse[viz]``, rerun-sdk ≥ 0.18).

Entities: ``world/cameras/<id>`` (a point and an arrow along the viewing direction),
``world/views/<id>`` (that camera's skeleton: joints and bones), ``world/fused`` (the fused
skeleton, bones black) and ``world/fused/occluded`` (the fused joints no camera observed, red).
Time is the ``time`` timeline in seconds from the session's first tick. Rerun's "up" is set from
the scene's up axis when it is a world axis.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InputValueError
from .scene import CAMERA_ARROW_MM, Scene

FUSED_COLOUR = (20, 20, 20)
OBSERVED_COLOUR = (40, 170, 60)
OCCLUDED_COLOUR = (230, 30, 30)
VIEW_COLOURS = ((31, 119, 180), (255, 127, 14), (148, 103, 189), (23, 190, 207), (188, 189, 34), (227, 119, 194))
JOINT_RADIUS_MM = 15.0


def import_rerun() -> Any:
    """The ``rerun`` module, or :class:`InputValueError` saying how to install it."""
    try:
        import rerun as rr
    except ImportError:
        raise InputValueError(
            "the rerun view needs rerun-sdk, which is not installed: pip install 'skelfuse[viz]' "
            "(or use a .png / .gif output, which needs only matplotlib)"
        ) from None
    return rr


def _set_time(rr: Any, seconds: float) -> None:
    if hasattr(rr, "set_time") and not hasattr(rr, "set_time_seconds"):
        rr.set_time("time", duration=seconds)
    elif hasattr(rr, "set_time_seconds"):
        rr.set_time_seconds("time", seconds)
    else:
        rr.set_time("time", duration=seconds)


def _view_coordinates(rr: Any, up: np.ndarray) -> None:
    axis = int(np.argmax(np.abs(up)))
    if abs(up[axis]) < 0.99:
        return
    names = {
        (1, -1): "RIGHT_HAND_Y_DOWN",
        (1, 1): "RIGHT_HAND_Y_UP",
        (2, 1): "RIGHT_HAND_Z_UP",
        (2, -1): "RIGHT_HAND_Z_DOWN",
    }
    name = names.get((axis, int(np.sign(up[axis]))))
    if name is not None:
        rr.log("world", getattr(rr.ViewCoordinates, name), static=True)


def _bones(joints: np.ndarray, bones: np.ndarray) -> list[np.ndarray]:
    return [joints[[a, b]] for a, b in bones if np.all(np.isfinite(joints[[a, b]]))]


def log_cameras(rr: Any, scene: Scene) -> None:
    for k, cid in enumerate(scene.camera_ids):
        colour = VIEW_COLOURS[k % len(VIEW_COLOURS)]
        rr.log(
            f"world/cameras/{cid}",
            rr.Arrows3D(
                origins=[scene.cameras_mm[k]],
                vectors=[CAMERA_ARROW_MM * scene.camera_forward[k]],
                colors=[colour],
                labels=[f"camera {cid}"],
            ),
            static=True,
        )


def log_frame(rr: Any, scene: Scene, t: int, t0_us: int | None = None) -> None:
    """Log frame ``t`` of the scene at its time (seconds since ``t0_us``, default the scene's first tick)."""
    t0 = t0_us if t0_us is not None else (scene.timestamps_us[0] if scene.timestamps_us[0] >= 0 else 0)
    _set_time(rr, float(scene.timestamps_us[t] - t0) / 1e6)
    if scene.views_mm is not None:
        for k, cid in enumerate(scene.camera_ids):
            joints = scene.views_mm[t, k]
            colour = VIEW_COLOURS[k % len(VIEW_COLOURS)]
            finite = np.all(np.isfinite(joints), axis=1)
            rr.log(
                f"world/views/{cid}/joints", rr.Points3D(joints[finite], colors=[colour], radii=JOINT_RADIUS_MM * 0.6)
            )
            rr.log(f"world/views/{cid}/bones", rr.LineStrips3D(_bones(joints, scene.bones), colors=[colour]))
    fused = scene.fused_mm[t]
    finite = np.all(np.isfinite(fused), axis=1)
    seen, hidden = finite & ~scene.occluded[t], finite & scene.occluded[t]
    rr.log("world/fused/bones", rr.LineStrips3D(_bones(fused, scene.bones), colors=[FUSED_COLOUR], radii=6.0))
    rr.log("world/fused/joints", rr.Points3D(fused[seen], colors=[OBSERVED_COLOUR], radii=JOINT_RADIUS_MM))
    rr.log("world/fused/occluded", rr.Points3D(fused[hidden], colors=[OCCLUDED_COLOUR], radii=JOINT_RADIUS_MM * 1.4))


def record(scene: Scene, path: str | None = None, spawn: bool = False, application: str = "skelfuse") -> int:
    """Log the whole scene to a ``.rrd`` file (``path``) and/or a spawned viewer; returns frames logged."""
    rr = import_rerun()
    rr.init(application, spawn=spawn)
    if path is not None:
        rr.save(path)
    _view_coordinates(rr, scene.up)
    log_cameras(rr, scene)
    for t in range(scene.num_frames):
        log_frame(rr, scene, t)
    return scene.num_frames
