"""Calibration: every camera of a rig in one world frame.

Paths, each ending in a :class:`~skelfuse.Rig`:

* :func:`load_factory_calibration` — the device's own intrinsics and colour↔depth extrinsics;
* :func:`calibrate_chessboard` — N cameras from synchronised images of a chessboard or ChArUco
  board: per-frame poses, a pose graph, bundle adjustment, depth frames;
* :func:`stereo_calibrate` / :func:`calibrate_intrinsics` — the classic OpenCV two-camera path;
* :func:`calibrate_from_skeletons` — no target: robust rigid fits of the tracked people;
* :func:`check_drift` — has a camera moved since the rig was made?
* :func:`floor_frame` — re-express a rig floor-aligned with gravity up (feet or IMU gravity).

Units are millimetres, camera frames the K4A depth frame (+x right, +y down, +z forward).
"""

from __future__ import annotations

from .board import CharucoBoard, Chessboard, Detection, detect
from .chessboard import (
    CameraReport,
    ChessboardCalibration,
    calibrate_chessboard,
    calibrate_from_detections,
    detect_image_sets,
    load_image_sets,
)
from .diagnostics import CalibrationWarning
from .drift import CameraDrift, DriftReport, check_drift
from .factory import CameraIntrinsics, FactoryCalibration, load_factory_calibration, load_registration_blob
from .skeletons import calibrate_from_skeletons
from .stereo import IntrinsicsResult, StereoResult, calibrate_intrinsics, stereo_calibrate
from .world import fit_floor, floor_frame

__all__ = [
    "CalibrationWarning",
    "CameraReport",
    "ChessboardCalibration",
    "calibrate_chessboard",
    "calibrate_from_detections",
    "detect_image_sets",
    "load_image_sets",
    "CameraDrift",
    "DriftReport",
    "check_drift",
    "fit_floor",
    "floor_frame",
    "calibrate_from_skeletons",
    "CameraIntrinsics",
    "CharucoBoard",
    "Chessboard",
    "Detection",
    "FactoryCalibration",
    "IntrinsicsResult",
    "StereoResult",
    "calibrate_intrinsics",
    "detect",
    "load_factory_calibration",
    "load_registration_blob",
    "stereo_calibrate",
]
