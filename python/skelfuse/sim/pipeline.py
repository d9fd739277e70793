"""``simulate()``: a multi-camera body-tracking session with ground truth, as real capture would give it.

The pipeline, step by step: the rig and its stage → the motion's ground truth in the world → each
camera's capture times and the truth at them, in the camera's depth frame → what each camera can
see (field of view, range, self-occlusion by ray casting) → the tracker's observation model →
a :class:`skelfuse.session.Session`.
"""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np

from ..errors import InputValueError, RigError
from ..rig import Rig
from . import cameras, motion as motion_lib, occlusion, timing
from .scene import BodyMotion, Stage, play_channels
from .skeleton import JOINT_NAMES, PARENTS, REFERENCE_HEIGHT_MM, forward_kinematics, rest_offsets_mm
from .tracker import Observation, TrackerModel, observe

MotionSpec = str | Sequence[str] | os.PathLike


def simulate(
    rig: str | Rig = "paper3",
    motion: MotionSpec = "walk",
    seconds: float = 10.0,
    fps: float = 30,
    seed: int = 0,
    sync: str = "wired",
    *,
    height_mm: float = REFERENCE_HEIGHT_MM,
    depth_mode: str = cameras.DEFAULT_DEPTH_MODE,
    tracker: TrackerModel | None = None,
    stage_mm: Sequence[float] | None = None,
    floor_y_mm: float | None = None,
    rig_map=None,
):
    """Simulate ``seconds`` of K Azure Kinects tracking one person.

    rig: a name (``paper3``, ``ring:N``, ``dual_real``, ``single``; see :func:`make_rig`) or a
    :class:`~skelfuse.Rig` (world frame y down, floor at y = 0). motion: a built-in motion name, a
    comma-separated string or list of names played in sequence with cross-fades, or a ``.bvh`` path.
    sync: ``wired`` or ``unsynchronised``. tracker: the observation model (default: fitted to the
    real dual recording). stage_mm: where the person stands, world (x, z) mm (default: where the
    cameras look). floor_y_mm: the floor's y in a rig's y-down world (default 0; e.g. +1000 when the
    world is a level camera's frame 1 m above the floor). rig_map: for a ``.bvh`` motion, the clip
    skeleton's map onto K4ABT joints — an :class:`skelfuse.io.RigMap` or a dict K4ABT name → BVH
    joint name (default: the built-in map that fits; a skeleton none fits raises
    :class:`~skelfuse.RecordingError` listing the K4ABT joints not found). Deterministic for a seed.

    Returns a :class:`~skelfuse.session.Session` with positions float32[T,K,32,3] (camera depth
    frames, mm), confidence uint8[T,K,32], timestamps_us int64[T,K], truth float32[T,32,3] (world
    mm, at the master's capture times), body_ids int64[T,K] and the rig; ``metadata["clocks"]`` holds
    each camera's true clock (see :func:`skelfuse.sim.timing.capture_schedule`), and
    ``metadata["truth_stand_ins"]`` the joints a BVH clip does not record (their truth is a stand-in,
    see :meth:`~skelfuse.session.Session.measured_truth`).
    """
    from ..session import MISSING_TIMESTAMP_US, TRUTH_STAND_INS, Session

    if not (1 <= fps <= 120):
        raise InputValueError(f"fps: expected 1..120, got {fps}")
    t_count = int(round(seconds * fps))
    if t_count < 2:
        raise InputValueError(f"seconds: need at least 2 frames at {fps} fps, got {seconds} s")
    motion_rng, timing_rng, tracker_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3))
    the_rig = resolve_rig(rig, depth_mode)
    modes, stage = cameras.rig_setup(the_rig, depth_mode, stage_mm, floor_y_mm)
    model = tracker or TrackerModel.fitted()

    t_s = np.arange(t_count) / fps
    body = body_motion(motion, t_s, stage, height_mm, motion_rng, rig_map)
    delays = [int(c.depth_delay_us) for c in the_rig.cameras]
    capture_s, timestamps_us, clocks = timing.capture_schedule(t_count, fps, delays, sync, timing_rng)
    obs = observation_inputs(body, the_rig, modes, capture_s, fps, height_mm, model)
    out = observe(obs, model, fps, tracker_rng)
    timestamps_us = np.where(out.dropped, MISSING_TIMESTAMP_US, timestamps_us)
    motion_label = os.fspath(motion) if isinstance(motion, (str, os.PathLike)) else ",".join(motion)
    return Session(
        positions=out.positions,
        confidence=out.confidence,
        timestamps_us=timestamps_us,
        rig=the_rig,
        truth=body.joints_in_world_mm.astype(np.float32),
        body_ids=out.body_ids,
        metadata={
            "source": "skelfuse.sim",
            "motion": motion_label,
            "seconds": seconds,
            "fps": fps,
            "seed": seed,
            "sync": sync,
            "height_mm": height_mm,
            "depth_modes": [m.name for m in modes],
            "swapped_share": float(out.swapped.mean()),
            "clocks": clocks,
            TRUTH_STAND_INS: list(body.stand_ins),
        },
    )


def resolve_rig(rig: str | Rig, depth_mode: str) -> Rig:
    """A :class:`Rig` from a name or a rig (returned as is)."""
    if isinstance(rig, Rig):
        return rig
    if isinstance(rig, str):
        return cameras.make_rig(rig, depth_mode_name=depth_mode)
    raise RigError(f"rig: expected a rig name or an sf.Rig, got {type(rig).__name__}")


def body_motion(
    motion: MotionSpec, t_s: np.ndarray, stage: Stage, height_mm: float, rng: np.random.Generator, rig_map=None
) -> BodyMotion:
    """Ground truth of ``motion`` (names or a BVH path) at times ``t_s`` on ``stage``."""
    if isinstance(motion, os.PathLike) or (isinstance(motion, str) and motion.lower().endswith(".bvh")):
        from .bvh import bvh_motion

        return bvh_motion(os.fspath(motion), t_s, stage, height_mm, rig_map)
    if rig_map is not None:
        raise InputValueError("rig_map: only a .bvh motion takes a rig map (built-in motions are K4ABT already)")
    names = [m.strip() for m in motion.split(",")] if isinstance(motion, str) else [str(m).strip() for m in motion]
    names = [n for n in names if n]
    if not names:
        raise InputValueError("motion: expected at least one motion name")
    return play_channels(motion_lib.sequence_channels(names, t_s, rng), stage, height_mm)


def observation_inputs(body: BodyMotion, rig: Rig, modes: list, capture_s: np.ndarray, fps: float, height_mm: float, model: TrackerModel) -> Observation:
    """Everything the tracker model needs per frame and camera (see :class:`~skelfuse.sim.tracker.Observation`)."""
    world = body.joints_in_world_mm
    camera_from_world = rig.camera_from_world()
    rot, trans = camera_from_world[:, :3, :3], camera_from_world[:, :3, 3]
    at_capture = truth_at(world, capture_s * fps)  # [T,K,J,3]
    in_camera = np.einsum("kab,tkjb->tkja", rot, at_capture) + trans[None, :, None, :]
    in_view = np.stack([cameras.in_view(in_camera[:, k], m) for k, m in enumerate(modes)], axis=1)
    centres = rig.camera_positions_mm()
    hidden = occlusion.occluded(world, centres, height_mm, model.occluder_radius_scale)
    facing, exposure = facing_and_exposure(body, centres)
    rest_offsets = rest_bone_vectors(height_mm)  # [J,3] body frame
    rest_in_world = np.einsum("tab,jb->tja", body.world_from_body, rest_offsets)
    rest_in_camera = np.einsum("kab,tjb->tkja", rot, rest_in_world)
    return Observation(in_camera, in_view, hidden, facing, exposure, rest_in_camera)


def truth_at(joints_in_world_mm: np.ndarray, frame_index: np.ndarray) -> np.ndarray:
    """float64[T,K,J,3]: the truth linearly interpolated at fractional frame indices float[T,K]."""
    t_count = len(joints_in_world_mm)
    f = np.clip(frame_index, 0, t_count - 1)
    lo = np.floor(f).astype(np.int64)
    hi = np.minimum(lo + 1, t_count - 1)
    w = (f - lo)[..., None, None]
    return joints_in_world_mm[lo] * (1 - w) + joints_in_world_mm[hi] * w


def facing_and_exposure(body: BodyMotion, camera_centres_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(facing float64[T,K], hand exposure float64[T,K,2] left/right), horizontal-plane cosines."""
    to_cam = camera_centres_mm[None, :, :] - body.joints_in_world_mm[:, None, 0, :]
    to_cam[..., 1] = 0.0
    to_cam /= np.maximum(np.linalg.norm(to_cam, axis=-1, keepdims=True), 1e-9)
    forward = body.world_from_body[:, :, 2].copy()
    right = body.world_from_body[:, :, 0].copy()
    for v in (forward, right):
        v[:, 1] = 0.0
        v /= np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)
    facing = np.einsum("tx,tkx->tk", forward, to_cam)
    right_exposure = np.einsum("tx,tkx->tk", right, to_cam)
    return facing, np.stack([-right_exposure, right_exposure], axis=-1)


def rest_bone_vectors(height_mm: float) -> np.ndarray:
    """float64[J,3]: each joint minus its parent in the standing rest pose, body frame (root: zero)."""
    eye = np.broadcast_to(np.eye(3), (1, len(JOINT_NAMES), 3, 3))
    rest, _ = forward_kinematics(rest_offsets_mm(height_mm), eye, np.eye(3)[None], np.zeros((1, 3)))
    parents = np.maximum(np.asarray(PARENTS), 0)
    return rest[0] - rest[0][parents]
