"""The classic OpenCV paths: intrinsics with ``calibrateCamera`` and two cameras with ``stereoCalibrate``.

This is what the Azure Kinect ``green_screen`` sample (and OpenCV's ``stereo_calib``) does, kept as
a reference and for cameras without a factory calibration. The N-camera pipeline with pose graph
and bundle adjustment is :mod:`skelfuse.calibration.chessboard`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

from ..errors import CalibrationError
from . import diagnostics
from .board import Board, CharucoBoard, Chessboard, Detection, ImageLike, detect_many
from .factory import CameraIntrinsics
from .geometry import make_transform

#: Fewest usable views for intrinsics or a stereo pair (OpenCV needs 3+; fewer is not a calibration).
MIN_VIEWS = 4
_TERM = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-6)


@dataclass
class IntrinsicsResult:
    """Intrinsics estimated from board images; ``rms_px`` is OpenCV's reprojection RMS."""

    intrinsics: CameraIntrinsics
    rms_px: float
    used: list[int]
    rejected: dict[int, str]
    warnings: list[str] = field(default_factory=list)


@dataclass
class StereoResult:
    """Two-camera calibration.

    right_from_left: float64[4,4] mm (``x_right = R x_left + t``, OpenCV's R, T); rms_px: stereo
    reprojection RMS over both cameras; used / rejected: pair indices (rejected with the reason).
    """

    rms_px: float
    right_from_left: np.ndarray
    left: CameraIntrinsics
    right: CameraIntrinsics
    used: list[int]
    rejected: dict[int, str]
    warnings: list[str] = field(default_factory=list)

    @property
    def baseline_mm(self) -> float:
        return float(np.linalg.norm(self.right_from_left[:3, 3]))


def as_board(board: Board | tuple[int, int], square_mm: float | None) -> Board:
    """A :class:`Chessboard` from ``(cols, rows)`` inner corners + ``square_mm``, or the board itself."""
    if isinstance(board, tuple):
        if square_mm is None:
            raise CalibrationError("square_mm is required when the board is given as (cols, rows)")
        return Chessboard(int(board[0]), int(board[1]), float(square_mm))
    return board


def calibrate_intrinsics(
    images: Sequence[ImageLike],
    board: Board | tuple[int, int] = (9, 6),
    square_mm: float | None = None,
    *,
    detector: str = "classic",
    rational: bool = False,
    what: str = "camera",
    progress: bool = False,
) -> IntrinsicsResult:
    """Estimate one camera's intrinsics from images of a board (``cv2.calibrateCamera``).

    ``rational`` adds k4..k6 (the Azure Kinect lens model); the default 5-term model is steadier
    on small image sets. Degenerate view sets raise a :class:`CalibrationWarning`.
    """
    b = as_board(board, square_mm)
    dets = detect_many(list(images), b, detector, what, progress)
    used = [i for i, d in enumerate(dets) if d.ok]
    _require_views(used, len(dets), what)
    result = _calibrate_from_detections([dets[i] for i in used], rational, what)
    return IntrinsicsResult(result[0], result[1], used, _rejections(dets), result[2])


def stereo_calibrate(
    left_images: Sequence[ImageLike],
    right_images: Sequence[ImageLike],
    board: Board | tuple[int, int] = (9, 6),
    square_mm: float | None = None,
    *,
    left_intrinsics: CameraIntrinsics | None = None,
    right_intrinsics: CameraIntrinsics | None = None,
    detector: str = "classic",
    progress: bool = False,
) -> StereoResult:
    """Calibrate a camera pair from synchronised board images (``cv2.stereoCalibrate``).

    left_images / right_images: equally long lists of paths or arrays (pair i taken at one moment).
    Known intrinsics (e.g. factory ones) are kept fixed, as in green_screen; otherwise each camera
    is calibrated alone and both are refined jointly with the extrinsics. Pairs where either view
    lacks the whole board are skipped and reported in ``rejected``.
    """
    if len(left_images) != len(right_images):
        raise CalibrationError(
            f"stereo_calibrate: {len(left_images)} left images but {len(right_images)} right images; pairs must match"
        )
    b = as_board(board, square_mm)
    if isinstance(b, CharucoBoard):
        raise CalibrationError(
            "stereo_calibrate: needs a chessboard; calibrate ChArUco pairs with calibrate_chessboard"
        )
    left = detect_many(list(left_images), b, detector, "left", progress)
    right = detect_many(list(right_images), b, detector, "right", progress)
    rejected = {}
    for i, (dl, dr) in enumerate(zip(left, right)):
        if not (dl.ok and dr.ok):
            rejected[i] = "; ".join(f"{side}: {d.rejected}" for side, d in (("left", dl), ("right", dr)) if not d.ok)
    used = [i for i in range(len(left)) if i not in rejected]
    _require_views(used, len(left), "stereo pair")
    warnings_: list[str] = []
    intr = []
    for side, given, dets in (("left", left_intrinsics, left), ("right", right_intrinsics, right)):
        if given is None:
            est, _rms, w = _calibrate_from_detections([dets[i] for i in used], False, f"{side} camera")
            intr.append(est)
            warnings_ += w
        else:
            intr.append(given)
    fixed = left_intrinsics is not None and right_intrinsics is not None
    flags = cv2.CALIB_FIX_INTRINSIC if fixed else cv2.CALIB_USE_INTRINSIC_GUESS
    if left_intrinsics is not None or right_intrinsics is not None:
        flags |= cv2.CALIB_RATIONAL_MODEL
    obj = [left[i].object_points.astype(np.float32) for i in used]
    rms, k1, d1, k2, d2, r, t, _e, _f = cv2.stereoCalibrate(
        obj,
        [left[i].image_points.astype(np.float32) for i in used],
        [right[i].image_points.astype(np.float32) for i in used],
        intr[0].camera_matrix.copy(),
        intr[0].dist_coeffs.copy(),
        intr[1].camera_matrix.copy(),
        intr[1].dist_coeffs.copy(),
        left[used[0]].image_size,
        flags=flags,
        criteria=_TERM,
    )
    out_l = CameraIntrinsics(k1, _trimmed_dist(d1), *left[used[0]].image_size)
    out_r = CameraIntrinsics(k2, _trimmed_dist(d2), *right[used[0]].image_size)
    diagnostics.emit(warnings_)
    return StereoResult(float(rms), make_transform(r, t.reshape(3)), out_l, out_r, used, rejected, warnings_)


def _calibrate_from_detections(
    dets: list[Detection], rational: bool, what: str
) -> tuple[CameraIntrinsics, float, list[str]]:
    size = dets[0].image_size
    flags = cv2.CALIB_RATIONAL_MODEL if rational else 0
    rms, k, dist, rvecs, _tvecs = cv2.calibrateCamera(
        [d.object_points.astype(np.float32) for d in dets],
        [d.image_points.astype(np.float32) for d in dets],
        size,
        None,
        None,
        flags=flags,
        criteria=_TERM,
    )
    intr = CameraIntrinsics(k, _trimmed_dist(dist), size[0], size[1])
    warns = diagnostics.intrinsics_warnings(intr, list(rvecs), what)
    return intr, float(rms), warns


def _trimmed_dist(dist: np.ndarray) -> np.ndarray:
    """OpenCV pads distortion vectors to 14 terms; drop trailing zeros beyond the rational 8 (or 5)."""
    d = np.asarray(dist, dtype=np.float64).reshape(-1)
    for n in (5, 8):
        if len(d) > n and not np.any(d[n:]):
            return d[:n].copy()
    return d


def _rejections(dets: list[Detection]) -> dict[int, str]:
    return {i: d.rejected for i, d in enumerate(dets) if d.rejected is not None}


def _require_views(used: list[int], total: int, what: str) -> None:
    if not used:
        raise CalibrationError(
            f"{what}: the board was found in none of the {total} images; check the board size "
            f"(inner corners, e.g. 9x6 for a 10x7-square board), lighting and focus"
        )
    if len(used) < MIN_VIEWS:
        raise CalibrationError(
            f"{what}: only {len(used)} usable views of {total} (need at least {MIN_VIEWS}); "
            f"capture more images with the whole board visible"
        )
