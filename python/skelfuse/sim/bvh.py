"""Real motion capture as the simulator's ground truth: a BVH clip on the stage.

The clip is read and retargeted to the 32 K4ABT joints by :func:`skelfuse.io.bvh_to_k4abt`
(y-down world, floor at y = 0, scaled to the person's height), resampled to the simulation's ticks,
and put on the stage: centred on the stage origin, turned so that a clip that travels walks across
the stage (sideways to the cameras) and one that stays put faces the cameras; a clip that roams
farther than the stage allows (``STAGE_EXTENT_MM``) has its pelvis path shrunk to fit — steps are
kept, the feet slide a little. A session longer than
the clip plays it again, cross-fading the end into the start over ``motion.BLEND_S`` seconds (the
person slides back to the start: a new take, not natural motion). The body is the simulator's own
skeleton in the clip's pose (:func:`with_body_proportions`): the clip gives the bone directions, the
simulated person their lengths.
"""

from __future__ import annotations

import numpy as np

from .motion import BLEND_S, min_jerk
from .scene import BodyMotion, Stage
from .skeleton import J, feet_on_floor, rest_offsets_mm, rot_y

#: A clip whose pelvis travels farther than this (mm) is turned to walk across the stage.
TRAVELLING_MM = 500.0
#: Largest horizontal extent of the pelvis path on the stage (mm): inside every named rig's view.
STAGE_EXTENT_MM = 2000.0
#: Window (s) of the moving average that separates the path from the steps.
PATH_SMOOTHING_S = 1.0


def bvh_motion(path: str, t_s: np.ndarray, stage: Stage, height_mm: float, rig_map=None) -> BodyMotion:
    """Ground truth float64[T,32,3] world mm of the BVH clip at ``path`` at times ``t_s`` on ``stage``.

    rig_map: the skeleton's K4ABT map (a :class:`~skelfuse.io.RigMap` or a dict K4ABT name → BVH
    joint name, see :func:`skelfuse.io.bvh_k4abt.as_rig_map`); default: the built-in map that fits.
    """
    from ..io import bvh_to_k4abt

    clip = bvh_to_k4abt(path, height_mm=height_mm, rig_map=rig_map)
    frames = fit_on_stage(clip.positions_mm.astype(np.float64), clip.frame_rate_hz)
    looped = loop_clip(frames, clip.frame_rate_hz, t_s)
    placed = place_on_stage(looped, frames, stage)
    body = with_body_proportions(placed, stage.floor_y_mm, height_mm)
    return BodyMotion(joints_in_world_mm=body, world_from_body=body_frames(body), stand_ins=clip.stand_ins)


def with_body_proportions(positions: np.ndarray, floor_y_mm: float, height_mm: float) -> np.ndarray:
    """The simulated person's own skeleton in the clip's pose: float64[T,32,3] world mm.

    Every bone keeps the retargeted clip's direction and takes the simulator's length for a person of
    ``height_mm`` (the proportions the Azure Kinect tracker reports, :mod:`.skeleton`), rebuilt from
    the clip's pelvis (paper Eq. 2–3 and back); then the lowest foot is put on the floor. A mocap
    rig's joints sit elsewhere than the tracker's (its neck at the base of the neck, its head joint
    in the skull: chest → neck 115–177 mm and neck → head 176–220 mm in the four clips, against the
    tracker's 234 and 88 mm), so without this the simulated views of a clip show a body no real
    tracker would report.
    """
    from .. import normalize

    lengths = np.linalg.norm(rest_offsets_mm(height_mm), axis=-1)
    pelvis = positions[:, J["PELVIS"]][:, None, :]
    rebuilt = normalize(np.ascontiguousarray(positions, np.float32), lengths.astype(np.float32)).astype(np.float64) + pelvis
    return feet_on_floor(rebuilt, floor_y_mm, height_mm)


def fit_on_stage(frames: np.ndarray, rate_hz: float) -> np.ndarray:
    """Shrink the pelvis' smoothed horizontal path so that it spans at most ``STAGE_EXTENT_MM``."""
    pelvis = frames[:, J["PELVIS"]] * np.array([1.0, 0.0, 1.0])
    extent = float(np.max(np.ptp(pelvis, axis=0)))
    if extent <= STAGE_EXTENT_MM:
        return frames
    width = max(1, int(round(PATH_SMOOTHING_S * rate_hz)))
    padded = np.pad(pelvis, ((width // 2, width - 1 - width // 2), (0, 0)), mode="edge")
    kernel = np.ones(width) / width
    path = np.stack([np.convolve(padded[:, a], kernel, mode="valid") for a in range(3)], axis=-1)
    shrink = 1 - STAGE_EXTENT_MM / extent
    return frames - shrink * (path - path[0])[:, None, :]


def loop_clip(frames: np.ndarray, rate_hz: float, t_s: np.ndarray) -> np.ndarray:
    """The clip (float[F,J,3] at ``rate_hz``) sampled at ``t_s``, repeated with a cross-fade when longer.

    Repetition r starts at r·period (period = duration − blend); during its first ``blend`` seconds
    the end of repetition r − 1 fades out into it.
    """
    duration = (len(frames) - 1) / rate_hz
    blend = min(BLEND_S, duration / 3)
    period = duration - blend
    if period <= 0:
        return sample(frames, np.zeros_like(t_s))
    rep, local = np.divmod(t_s, period)
    current = sample(frames, local * rate_hz)
    previous = sample(frames, (local + period) * rate_hz)
    fade_in = np.where(rep >= 1, min_jerk(local / blend), 1.0)[:, None, None]
    return previous * (1 - fade_in) + current * fade_in


def sample(frames: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``frames`` at fractional indices (clipped to the clip)."""
    f = np.clip(index, 0, len(frames) - 1)
    lo = np.floor(f).astype(np.int64)
    hi = np.minimum(lo + 1, len(frames) - 1)
    w = (f - lo)[:, None, None]
    return frames[lo] * (1 - w) + frames[hi] * w


def place_on_stage(positions: np.ndarray, clip: np.ndarray, stage: Stage) -> np.ndarray:
    """Centre the clip's mean pelvis on the stage origin and turn it (see the module docstring)."""
    pelvis = clip[:, J["PELVIS"]]
    travel = pelvis[-1] - pelvis[0]
    travel[1] = 0.0
    if np.linalg.norm(travel) > TRAVELLING_MM:
        current = np.arctan2(travel[0], travel[2])
        wanted = np.pi / 2  # along stage +x
    else:
        right = clip[0, J["HIP_RIGHT"]] - clip[0, J["HIP_LEFT"]]
        facing = np.cross(right, [0.0, 1.0, 0.0])
        current = np.arctan2(facing[0], facing[2])
        wanted = 0.0  # facing stage +z: the cameras
    turn = rot_y(np.float64(stage.yaw_rad + wanted - current))
    centre = pelvis.mean(0) * np.array([1.0, 0.0, 1.0])
    out = (positions - centre) @ turn.T
    out[..., 1] += stage.floor_y_mm
    return out + np.array([stage.origin_mm[0], 0.0, stage.origin_mm[2]])


def body_frames(positions: np.ndarray) -> np.ndarray:
    """float64[T,3,3] world-from-body rotations read off the hips (x right, y down, z forward)."""
    right = positions[:, J["HIP_RIGHT"]] - positions[:, J["HIP_LEFT"]]
    right[:, 1] = 0.0
    right /= np.maximum(np.linalg.norm(right, axis=-1, keepdims=True), 1e-9)
    down = np.broadcast_to([0.0, 1.0, 0.0], right.shape)
    forward = np.cross(right, down)
    return np.stack([right, down, forward], axis=-1)
