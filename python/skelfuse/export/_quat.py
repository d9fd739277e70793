"""Rotation helpers: 3×3 matrices ↔ unit quaternions (w, x, y, z), angles between rotations.

Quaternions are Hamilton, scalar first (the K4ABT order); a quaternion ``q`` and ``-q`` are the same
rotation, :func:`continuous` picks, frame by frame, the one nearer the previous frame.
"""

from __future__ import annotations

import numpy as np

from .. import _core


def quat_from_matrix(m: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
    """float64[...,4] (w, x, y, z) of rotation matrices float[...,3,3] (Shepperd's method, in the core:
    ``skelfuse_core::quaternion``): w ≥ 0, or with ``previous`` float[...,4] each in the hemisphere
    of its previous quaternion."""
    if previous is not None:
        previous = np.asarray(previous, dtype=np.float64)
    return _core.quaternions_from_matrices(np.asarray(m, dtype=np.float64), previous)


def matrix_from_quat(q: np.ndarray) -> np.ndarray:
    """float64[...,3,3] of quaternions float[...,4] (w, x, y, z); normalises first."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - w * z)
    m[..., 0, 2] = 2 * (x * z + w * y)
    m[..., 1, 0] = 2 * (x * y + w * z)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - w * x)
    m[..., 2, 0] = 2 * (x * z - w * y)
    m[..., 2, 1] = 2 * (y * z + w * x)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def continuous(quats: np.ndarray) -> np.ndarray:
    """Quaternions float[T,...,4] with each frame's sign flipped to the hemisphere of the previous frame."""
    return _core.continuous_quaternions(np.asarray(quats, dtype=np.float64))


def rotation_angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (degrees) of the rotation between matrices ``a`` and ``b`` float[...,3,3]."""
    rel = np.einsum("...ji,...jk->...ik", a, b)
    cos = (np.trace(rel, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
