"""Simulated Azure Kinect placements: depth modes, rigs by name, and what each camera can see.

Depth modes (Azure Kinect hardware specification; KINECT.md §1.6) give the depth camera's field of
view and operating range. A rig is an :class:`skelfuse.Rig` in a floor-aligned world frame (y down,
gravity +y, floor at ``FLOOR_Y_MM``); the simulator keeps per-camera depth modes and the stage (where
the person stands) in ``rig.metadata["sim"]``. Body tracking works on the depth camera, so every pose
here is the depth camera's (which the device tilts 6° below its colour camera).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputValueError, RigError
from ..rig import CameraInfo, Rig, look_at
from .scene import Stage
from .skeleton import rot_x

FLOOR_Y_MM = 0.0


@dataclass(frozen=True)
class DepthMode:
    """A depth mode: horizontal × vertical field of view (deg; circular when ``circular``), range (mm)."""

    name: str
    fov_h_deg: float
    fov_v_deg: float
    min_range_mm: float
    max_range_mm: float
    circular: bool = False


DEPTH_MODES: dict[str, DepthMode] = {
    m.name: m
    for m in (
        DepthMode("NFOV_UNBINNED", 75.0, 65.0, 500.0, 3860.0),
        DepthMode("NFOV_2X2BINNED", 75.0, 65.0, 500.0, 5460.0),
        DepthMode("WFOV_2X2BINNED", 120.0, 120.0, 250.0, 2880.0, circular=True),
        DepthMode("WFOV_UNBINNED", 120.0, 120.0, 250.0, 2210.0, circular=True),
    )
}
DEFAULT_DEPTH_MODE = "NFOV_UNBINNED"

#: Default placement of named rigs: distance to the stage centre, lens height, height looked at (mm).
RING_RADIUS_MM, CAMERA_HEIGHT_MM, TARGET_HEIGHT_MM = 2500.0, 1000.0, 900.0
#: Where the person stands in front of a lone camera of a user rig, and the farthest place considered (mm).
SINGLE_CAMERA_DISTANCE_MM, SINGLE_CAMERA_MAX_DISTANCE_MM = 2000.0, 8000.0
#: Subordinate depth captures are offset by 160 µs each (KINECT.md §4.3).
DEPTH_OFFSET_US = 160

# The real dual recording (shared/data/azure_kinect_dual_bodytracking_csv, sets 01-03): trimmed
# Kabsch fit of the subordinate's joints into the master's frame (sim.stats.two_view_stats), mean of
# the three sets; the master's pitch, lens height and the subject's standing pelvis were read off the
# master's skeletons (standing pelvis→neck direction, floor under the ankles). See docs/simulator.md.
DUAL_MASTER_FROM_SUB_ROTATION = np.array(
    [[0.6641, 0.0854, -0.7428], [-0.0781, 0.9959, 0.0446], [0.7436, 0.0284, 0.6680]]
)
DUAL_MASTER_FROM_SUB_TRANSLATION_MM = np.array([1218.0, -5.0, 510.0])
DUAL_MASTER_PITCH_DOWN_DEG = 8.0
DUAL_MASTER_HEIGHT_MM = 1000.0
DUAL_SUBJECT_PELVIS_IN_MASTER_MM = np.array([-94.0, -189.0, 1948.0])
#: Median subordinate − master device timestamp of matched frames in the recording (µs).
DUAL_SUB_DELAY_US = 967


def depth_mode(name: str) -> DepthMode:
    """The :class:`DepthMode` called ``name``; :class:`InputValueError` listing the known ones."""
    try:
        return DEPTH_MODES[name.upper()]
    except KeyError:
        raise InputValueError(f"depth mode {name!r}: expected one of {sorted(DEPTH_MODES)}") from None


def make_rig(name: str, *, depth_mode_name: str = DEFAULT_DEPTH_MODE, radius_mm: float = RING_RADIUS_MM,
             camera_height_mm: float = CAMERA_HEIGHT_MM, tilt_down_deg: float | None = None) -> Rig:
    """A simulated rig by name: ``paper3``, ``ring:N``, ``dual_real`` or ``single``.

    * ``paper3`` — the paper's three Kinects (Fig. 3, a schematic only: its text states no distances,
      so the layout is ours): three cameras around the person 120° apart, ``radius_mm`` from the
      stage centre, lens ``camera_height_mm`` above the floor, looking at the body's centre, so every
      body part is seen by at least one camera, as the paper claims.
    * ``ring:N`` — N cameras evenly spaced on that circle, the first in front of the person.
    * ``dual_real`` — the geometry of the real dual recording: master and subordinate ~48° and
      ~1.3 m apart, the subject ~2 m in front of both (constants above; the other options do not apply).
    * ``single`` — one camera in front.

    ``tilt_down_deg`` pitches every camera down by that angle (negative: up) instead of aiming it at
    the body's centre.
    """
    mode = depth_mode(depth_mode_name)
    key = name.strip().lower()
    if key == "dual_real":
        return _dual_real_rig(mode)
    if key == "paper3":
        n = 3
    elif key == "single":
        n = 1
    elif key.startswith("ring:"):
        try:
            n = int(key.split(":", 1)[1])
        except ValueError:
            raise InputValueError(f"rig {name!r}: expected ring:N with an integer N, e.g. ring:4") from None
        if not 1 <= n <= 10:
            raise InputValueError(f"rig {name!r}: N must be 1..10 (the sync chain's limit), got {n}")
    else:
        raise InputValueError(f"rig {name!r}: expected paper3, ring:N, dual_real, single, or an sf.Rig")
    if not (radius_mm > 0 and 0 < camera_height_mm < 4000):
        raise InputValueError(f"rig {name!r}: expected radius_mm > 0 and camera_height_mm in (0, 4000), got {radius_mm}, {camera_height_mm}")
    if tilt_down_deg is not None and not -80 <= tilt_down_deg <= 80:
        raise InputValueError(f"rig {name!r}: tilt_down_deg must be within ±80°, got {tilt_down_deg}")
    return ring_rig(n, mode, radius_mm, camera_height_mm, label=key, tilt_down_deg=tilt_down_deg)


def ring_rig(n: int, mode: DepthMode, radius_mm: float, camera_height_mm: float, label: str, tilt_down_deg: float | None = None) -> Rig:
    """N cameras on a circle around the stage centre (world origin), looking at the body's centre or tilted."""
    centre = np.array([0.0, FLOOR_Y_MM - TARGET_HEIGHT_MM, 0.0])
    poses = []
    for k in range(n):
        azimuth = 2 * np.pi * k / n  # camera 0 in front: at +z of the stage
        eye = np.array([radius_mm * np.sin(azimuth), FLOOR_Y_MM - camera_height_mm, radius_mm * np.cos(azimuth)])
        if tilt_down_deg is None:
            target = centre
        else:
            inwards = -np.array([np.sin(azimuth), 0.0, np.cos(azimuth)])
            tilt = np.radians(tilt_down_deg)
            target = eye + np.cos(tilt) * inwards + np.array([0.0, np.sin(tilt), 0.0])  # y down: +y is down
        poses.append(look_at(eye, target))
    stage = Stage((0.0, FLOOR_Y_MM, 0.0), 0.0)
    return _sim_rig(np.stack(poses), [mode] * n, stage, label)


def _dual_real_rig(mode: DepthMode) -> Rig:
    master_rot = rot_x(np.radians(-DUAL_MASTER_PITCH_DOWN_DEG))  # pitched down: +z tilts towards +y
    world_from_master = np.eye(4)
    world_from_master[:3, :3] = master_rot
    world_from_master[:3, 3] = [0.0, FLOOR_Y_MM - DUAL_MASTER_HEIGHT_MM, 0.0]
    u, _, vt = np.linalg.svd(DUAL_MASTER_FROM_SUB_ROTATION)  # re-orthonormalise the rounded constant
    master_from_sub = np.eye(4)
    master_from_sub[:3, :3] = u @ vt
    master_from_sub[:3, 3] = DUAL_MASTER_FROM_SUB_TRANSLATION_MM
    pelvis = world_from_master[:3, :3] @ DUAL_SUBJECT_PELVIS_IN_MASTER_MM + world_from_master[:3, 3]
    poses = np.stack([world_from_master, world_from_master @ master_from_sub])
    stage = _stage_facing_cameras((pelvis[0], FLOOR_Y_MM, pelvis[2]), poses)
    rig = _sim_rig(poses, [mode, mode], stage, "dual_real")
    rig.cameras[1].depth_delay_us = DUAL_SUB_DELAY_US
    return rig


def _stage_facing_cameras(origin_mm: tuple[float, float, float], world_from_camera: np.ndarray) -> Stage:
    """A stage at ``origin_mm`` whose +z points at the cameras' mean horizontal position."""
    to_cams = world_from_camera[:, :3, 3].mean(0) - np.asarray(origin_mm)
    return Stage(tuple(float(v) for v in origin_mm), float(np.arctan2(to_cams[0], to_cams[2])))


def _sim_rig(world_from_camera: np.ndarray, modes: list[DepthMode], stage: Stage, label: str) -> Rig:
    n = len(world_from_camera)
    infos = [
        CameraInfo(
            serial=f"SIM{k:09d}",
            sync_role="master" if k == 0 else "subordinate",
            depth_delay_us=DEPTH_OFFSET_US * k,
        )
        for k in range(n)
    ] if n > 1 else [CameraInfo(serial="SIM000000000", sync_role="standalone")]
    return Rig(world_from_camera, cameras=infos, world_frame="floor", method="simulated",
               metadata={"sim": sim_metadata(modes, stage, label)})


def sim_metadata(modes: list[DepthMode], stage: Stage, label: str) -> dict[str, Any]:
    return {"rig": label, "depth_modes": [m.name for m in modes], "stage_origin_mm": list(stage.origin_mm),
            "stage_yaw_rad": stage.yaw_rad, "floor_y_mm": FLOOR_Y_MM}


def rig_setup(rig: Rig, depth_mode_name: str = DEFAULT_DEPTH_MODE, stage_mm: tuple[float, ...] | None = None,
              floor_y_mm: float | None = None) -> tuple[list[DepthMode], Stage]:
    """Depth modes and stage of any rig: from its ``metadata["sim"]``, else derived from the poses.

    For a rig not made here the stage centre is below the point closest to all optical axes (the
    place the cameras look at; for one camera, where its axis passes the body's centre height) and
    the person faces the cameras' mean position. ``stage_mm`` — world (x, z) or (x, y, z) — puts the
    person elsewhere, still facing the cameras. The world must be y-down; its floor is at
    ``floor_y_mm`` (default ``FLOOR_Y_MM``; e.g. +1000 for a world that is a level camera's frame,
    1 m above the floor).
    """
    modes, stage = _rig_setup_default(rig, depth_mode_name, FLOOR_Y_MM if floor_y_mm is None else float(floor_y_mm))
    if floor_y_mm is not None:
        if not np.isfinite(floor_y_mm):
            raise InputValueError(f"floor_y_mm: expected a finite height in mm, got {floor_y_mm}")
        stage = Stage((stage.origin_mm[0], float(floor_y_mm), stage.origin_mm[2]), stage.yaw_rad)
    if stage_mm is not None:
        xz = np.asarray(stage_mm, dtype=np.float64)
        if xz.shape not in ((2,), (3,)) or not np.all(np.isfinite(xz)):
            raise InputValueError(f"stage_mm: expected finite (x, z) or (x, y, z) in mm, got {stage_mm!r}")
        stage = _stage_facing_cameras((float(xz[0]), stage.floor_y_mm, float(xz[-1])), rig.world_from_camera)
    return modes, stage


def _rig_setup_default(rig: Rig, depth_mode_name: str, floor_y_mm: float) -> tuple[list[DepthMode], Stage]:
    meta = rig.metadata.get("sim") if isinstance(rig.metadata, dict) else None
    if meta:
        try:
            modes = [depth_mode(m) for m in meta["depth_modes"]]
            stage = Stage(tuple(float(v) for v in meta["stage_origin_mm"]), float(meta["stage_yaw_rad"]))
        except (KeyError, TypeError, ValueError) as e:
            raise RigError(f"rig metadata['sim'] is malformed ({e}); expected depth_modes, stage_origin_mm, stage_yaw_rad") from None
        if len(modes) != rig.num_cameras:
            raise RigError(f"rig metadata['sim']['depth_modes']: expected {rig.num_cameras} entries, got {len(modes)}")
        return modes, stage
    modes = [depth_mode(depth_mode_name)] * rig.num_cameras
    origin = _looked_at_floor_point(rig.world_from_camera, floor_y_mm)
    return modes, _stage_facing_cameras(origin, rig.world_from_camera)


def _looked_at_floor_point(world_from_camera: np.ndarray, floor_y_mm: float) -> tuple[float, float, float]:
    centres, axes = world_from_camera[:, :3, 3], world_from_camera[:, :3, 2]
    if len(centres) == 1:
        # where the optical axis passes the body's centre height, else 2 m ahead
        c, d = centres[0], axes[0]
        along = (floor_y_mm - TARGET_HEIGHT_MM - c[1]) / d[1] if abs(d[1]) > 1e-6 else -1.0
        p = c + (along if 0 < along < SINGLE_CAMERA_MAX_DISTANCE_MM else SINGLE_CAMERA_DISTANCE_MM) * d
    else:
        # least-squares point nearest to all optical axes
        a = np.zeros((3, 3))
        b = np.zeros(3)
        for c, d in zip(centres, axes):
            proj = np.eye(3) - np.outer(d, d)
            a += proj
            b += proj @ c
        p = np.linalg.lstsq(a, b, rcond=None)[0]
    return (float(p[0]), floor_y_mm, float(p[2]))


def in_view(joints_in_camera_mm: np.ndarray, mode: DepthMode) -> np.ndarray:
    """bool[...]: joints (float[...,3], camera frame mm) inside the mode's field of view and range."""
    x, y, z = joints_in_camera_mm[..., 0], joints_in_camera_mm[..., 1], joints_in_camera_mm[..., 2]
    rng = np.linalg.norm(joints_in_camera_mm, axis=-1)
    ok = (z > 0) & (rng >= mode.min_range_mm) & (rng <= mode.max_range_mm)
    if mode.circular:
        off_axis = np.degrees(np.arctan2(np.hypot(x, y), np.maximum(z, 1e-9)))
        return ok & (off_axis <= mode.fov_h_deg / 2)
    zs = np.maximum(z, 1e-9)
    return ok & (np.degrees(np.abs(np.arctan2(x, zs))) <= mode.fov_h_deg / 2) & (np.degrees(np.abs(np.arctan2(y, zs))) <= mode.fov_v_deg / 2)

