"""World frames: re-express a rig in a floor-aligned, gravity-up frame.

The default world is the first camera's depth frame, the alternative the board's
(:func:`~skelfuse.calibration.calibrate_chessboard` ``world="board"``). The floor frame comes from
the people: over a recording the feet touch the floor, so a plane fitted robustly (RANSAC, then
least squares on the inliers) to the foot joints of every camera, in the rig's world, is the floor.
An IMU gravity vector, when given, fixes the up direction and the feet only fix the height.

Floor frame: origin on the floor under the first camera, **+z up** (against gravity), +x the
horizontal direction the first camera looks along, +y = z × x (to its left); millimetres.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from ..errors import CalibrationError
from ..rig import Rig
from .geometry import apply, make_transform
from ..io._topology import joint_key
from .skeletons import MEDIUM, _validated, data_topology

#: Joints that stand on the floor, by topology name. Ankles are left out: they sit ~80 mm above the
#: foot joints and behind them, so a plane through both tilts towards where the person faces.
FOOT_JOINTS = ("FOOT_LEFT", "FOOT_RIGHT")
#: Plane RANSAC inlier distance, mm: foot joints sit a few cm above the floor and jitter by ~1 cm
#: while standing; lifted feet (steps) are rejected as outliers.
FLOOR_THRESHOLD_MM = 30.0
FLOOR_RANSAC_ITERATIONS = 300
#: The feet must spread at least this much (RMS, mm) across their second principal direction to
#: define a plane: someone standing in place gives two clusters, i.e. a line, not a floor.
MIN_FLOOR_SPREAD_MM = 50.0


def floor_frame(
    rig: Rig,
    positions: np.ndarray,
    confidence: np.ndarray,
    *,
    topology: Any = None,
    gravity_in_camera: np.ndarray | None = None,
    gravity_camera: int = 0,
    seed: int = 0,
) -> Rig:
    """A copy of ``rig`` re-expressed in the floor frame (see the module docstring).

    positions float32[T,K,J,3] / confidence uint8[T,K,J]: a recording of people standing or walking;
    gravity_in_camera: optional float[3], gravity's direction (down) in camera index
    ``gravity_camera``'s depth frame, e.g. from the IMU accelerometer at rest (negated: it reads +g up).
    The rig's ``residuals["floor"]`` records the fit (inliers, RMS distance mm).
    """
    pos, valid = _validated(positions, confidence, MEDIUM)
    feet = _foot_points(rig, pos, valid, topology)
    if gravity_in_camera is not None:
        g = np.asarray(gravity_in_camera, dtype=np.float64).reshape(3)
        if not np.linalg.norm(g) > 0:
            raise CalibrationError("gravity_in_camera: must be a non-zero vector")
        up = -(rig.world_from_camera[gravity_camera][:3, :3] @ g) / np.linalg.norm(g)
        height = float(np.percentile(feet @ up, 5))
        inliers = np.abs(feet @ up - height) < FLOOR_THRESHOLD_MM
    else:
        up, height, inliers = fit_floor(feet, seed)
        # the floor's normal points up: towards the cameras (they stand above the floor)
        if np.mean(rig.camera_positions_mm() @ up) < height:
            up, height = -up, -height
    floor_from_world = _floor_from_world(rig, up, height)
    out = copy.deepcopy(rig)
    out.world_from_camera = np.stack([floor_from_world @ m for m in rig.world_from_camera])
    out.world_frame = "floor"
    dist = feet[inliers] @ up - height
    out.residuals["floor"] = {
        "foot_points": int(len(feet)),
        "inliers": int(inliers.sum()),
        "rms_mm": float(np.sqrt(np.mean(dist**2))),
        "gravity_given": gravity_in_camera is not None,
    }
    if hasattr(rig, "residuals_mm"):
        out.residuals_mm = rig.residuals_mm
    return out


def fit_floor(points: np.ndarray, seed: int = 0) -> tuple[np.ndarray, float, np.ndarray]:
    """(unit normal float64[3], offset d mm, inliers bool[N]) of the plane n·p = d through most points."""
    rng = np.random.default_rng(seed)
    best, best_count = None, -1
    for _ in range(FLOOR_RANSAC_ITERATIONS):
        s = points[rng.choice(len(points), 3, replace=False)]
        n = np.cross(s[1] - s[0], s[2] - s[0])
        if np.linalg.norm(n) < 1e-6:
            continue
        n /= np.linalg.norm(n)
        count = int(np.sum(np.abs(points @ n - n @ s[0]) < FLOOR_THRESHOLD_MM))
        if count > best_count:
            best, best_count = (n, float(n @ s[0])), count
    if best is None:
        raise CalibrationError("floor: the foot joints are collinear; record someone walking around")
    inl = np.abs(points @ best[0] - best[1]) < FLOOR_THRESHOLD_MM
    centre = points[inl].mean(axis=0)
    _, sv, vt = np.linalg.svd(points[inl] - centre)
    spread = sv[1] / np.sqrt(inl.sum())
    if spread < MIN_FLOOR_SPREAD_MM:
        raise CalibrationError(
            f"floor: the feet cover too small an area (RMS spread {spread:.0f} mm across, need {MIN_FLOOR_SPREAD_MM:g}) "
            "to define the floor plane; record someone walking around the room, or give the IMU's gravity "
            "(gravity_in_camera; on the command line --gravity X,Y,Z from 'skelfuse devices --imu SERIAL')"
        )
    n = vt[2]
    return n, float(n @ centre), inl


def _foot_points(rig: Rig, pos: np.ndarray, valid: np.ndarray, topology: Any) -> np.ndarray:
    topology = data_topology(topology, pos.shape[2])
    if topology is None:
        raise CalibrationError(f"floor: no known topology has {pos.shape[2]} joints; pass topology= (session.topology)")
    # by key, so Kinect v2's FootLeft is K4ABT's FOOT_LEFT
    keys = [joint_key(str(n)) for n in topology.names]
    idx = [keys.index(joint_key(n)) for n in FOOT_JOINTS if joint_key(n) in keys]
    if not idx:
        raise CalibrationError(f"floor: topology {getattr(topology, 'name', '?')} has none of the joints {FOOT_JOINTS}")
    if pos.shape[1] != rig.num_cameras:
        raise CalibrationError(f"floor: positions have {pos.shape[1]} cameras, the rig {rig.num_cameras}")
    pts = [apply(rig.world_from_camera[k], pos[:, k][:, idx][valid[:, k][:, idx]]) for k in range(pos.shape[1])]
    feet = np.concatenate(pts)
    if len(feet) < 30:
        raise CalibrationError(
            f"floor: only {len(feet)} MEDIUM foot joints in the recording; need people standing in view"
        )
    return feet


def _floor_from_world(rig: Rig, up: np.ndarray, height: float) -> np.ndarray:
    cam0 = rig.world_from_camera[0]
    forward = cam0[:3, 2] - (cam0[:3, 2] @ up) * up
    if np.linalg.norm(forward) < 1e-6:
        forward = cam0[:3, 0] - (cam0[:3, 0] @ up) * up
    x = forward / np.linalg.norm(forward)
    y = np.cross(up, x)
    r = np.stack([x, y, up])  # rows: floor axes in world coordinates
    origin = cam0[:3, 3] - (cam0[:3, 3] @ up - height) * up
    return make_transform(r, -r @ origin)
