"""Checks that tell a trustworthy calibration from one that only looks converged.

A solve can reach a small reprojection error on a set of views that does not constrain it: a board
held face-on in every image leaves the focal length unobservable (OpenCV then happily returns
fx = 28 px on a 320 px wide image). These checks turn such cases into explicit warnings
(:class:`CalibrationWarning`, also collected on the result) instead of silent nonsense.
"""

from __future__ import annotations

import warnings

import numpy as np

from ..errors import SkelfuseWarning
from .factory import CameraIntrinsics

#: A view counts as "tilted" when the board normal is at least this far from the optical axis.
MIN_TILT_DEG = 10.0
#: Estimating intrinsics needs at least this many tilted views (Zhang's method needs non-parallel boards).
MIN_TILTED_VIEWS = 3
#: Plausible horizontal field of view of a real camera, degrees.
FOV_RANGE_DEG = (15.0, 150.0)
#: Largest plausible |fx/fy - 1| (square pixels on every camera skelfuse supports).
MAX_ASPECT_DEVIATION = 0.05


class CalibrationWarning(SkelfuseWarning):
    """A calibration finished but its geometry is degenerate or its result implausible."""


def tilt_deg(rvec: np.ndarray) -> float:
    """Angle (degrees) between a board's normal and the camera's optical axis, from a board rvec."""
    import cv2

    r, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    return float(np.degrees(np.arccos(np.clip(abs(r[2, 2]), 0.0, 1.0))))


def intrinsics_warnings(intrinsics: CameraIntrinsics, board_rvecs: list[np.ndarray], what: str) -> list[str]:
    """Reasons (possibly none) why intrinsics estimated from these board views are not trustworthy."""
    out = []
    tilts = np.array([tilt_deg(r) for r in board_rvecs]) if board_rvecs else np.zeros(0)
    tilted = int(np.sum(tilts >= MIN_TILT_DEG))
    if tilted < MIN_TILTED_VIEWS:
        most = float(tilts.max()) if tilts.size else 0.0
        out.append(
            f"{what}: degenerate geometry: the board is nearly face-on in every view ({tilted} of {len(tilts)} views "
            f"tilted >= {MIN_TILT_DEG:g} deg, the most {most:.1f} deg), so the focal length is not observable; "
            f"capture views with the board tilted 20-45 deg, or pass known (factory) intrinsics"
        )
    k = intrinsics.camera_matrix
    fx, fy = float(k[0, 0]), float(k[1, 1])
    fov = float(np.degrees(2 * np.arctan2(intrinsics.width / 2.0, abs(fx)))) if fx else 180.0
    if not FOV_RANGE_DEG[0] <= fov <= FOV_RANGE_DEG[1]:
        out.append(
            f"{what}: implausible focal length fx = {fx:.1f} px (horizontal field of view {fov:.0f} deg, expected "
            f"{FOV_RANGE_DEG[0]:g}-{FOV_RANGE_DEG[1]:g} deg)"
        )
    if fy and abs(fx / fy - 1.0) > MAX_ASPECT_DEVIATION:
        out.append(
            f"{what}: implausible pixel aspect fx/fy = {fx / fy:.3f} (expected 1 within {MAX_ASPECT_DEVIATION:g})"
        )
    return out


def emit(messages: list[str]) -> None:
    """Raise each message as a :class:`CalibrationWarning` (shown once per call site by default)."""
    for m in messages:
        warnings.warn(m, CalibrationWarning, stacklevel=3)
