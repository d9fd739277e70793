"""Rigid-transform helpers shared by every calibration path (float64, millimetres).

A transform is a float64[4,4] matrix ``b_from_a`` that maps a point in frame ``a`` into frame ``b``
(``p_b = R p_a + t``, t in mm). Rotations are float64[3,3]; rotation vectors are axis × angle in
radians (OpenCV's Rodrigues convention).
"""

from __future__ import annotations

import numpy as np


def make_transform(rotation: np.ndarray, translation_mm: np.ndarray) -> np.ndarray:
    """float64[4,4] from a rotation float[3,3] and a translation float[3] (mm)."""
    m = np.eye(4)
    m[:3, :3] = np.asarray(rotation, dtype=np.float64)
    m[:3, 3] = np.asarray(translation_mm, dtype=np.float64).reshape(3)
    return m


def invert(b_from_a: np.ndarray) -> np.ndarray:
    """The inverse transform ``a_from_b`` of a rigid float[4,4] ``b_from_a``."""
    r, t = b_from_a[:3, :3], b_from_a[:3, 3]
    return make_transform(r.T, -r.T @ t)


def rotation_from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """float64[3,3] from an axis-angle vector (radians), Rodrigues' formula."""
    w = np.asarray(rotvec, dtype=np.float64).reshape(3)
    theta = float(np.linalg.norm(w))
    if theta < 1e-12:
        return np.eye(3) + _hat(w)
    k = _hat(w / theta)
    return np.eye(3) + np.sin(theta) * k + (1.0 - np.cos(theta)) * (k @ k)


def rotvec_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """Axis-angle vector (radians) of a rotation matrix; stable near 0 and 180 degrees."""
    r = np.asarray(rotation, dtype=np.float64)
    cos_theta = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    theta = float(np.arccos(cos_theta))
    if theta < 1e-9:
        return np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / 2.0
    if np.pi - theta < 1e-6:
        # Near 180 degrees the antisymmetric part vanishes: take the axis from R + I.
        m = (r + np.eye(3)) / 2.0
        axis = m[:, int(np.argmax(np.diag(m)))]
        return axis / np.linalg.norm(axis) * theta
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return w / (2.0 * np.sin(theta)) * theta


def rotation_angle_deg(rotation: np.ndarray) -> float:
    """Angle of a rotation matrix in degrees (0..180)."""
    r = np.asarray(rotation, dtype=np.float64)
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


def transform_difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(rotation angle in degrees, translation distance in mm) between two transforms."""
    return rotation_angle_deg(a[:3, :3] @ b[:3, :3].T), float(np.linalg.norm(a[:3, 3] - b[:3, 3]))


def apply(b_from_a: np.ndarray, points_in_a: np.ndarray) -> np.ndarray:
    """Points float[...,3] in frame a → frame b (float64)."""
    p = np.asarray(points_in_a, dtype=np.float64)
    return p @ b_from_a[:3, :3].T + b_from_a[:3, 3]


def project_to_rotation(m: np.ndarray) -> np.ndarray:
    """The nearest rotation (Frobenius norm) to a float[3,3] matrix."""
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def average_transforms(transforms: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Weighted chordal mean of rigid transforms float[N,4,4] (rotations projected back onto SO(3))."""
    t = np.asarray(transforms, dtype=np.float64)
    w = np.ones(len(t)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    r = project_to_rotation(np.einsum("n,nij->ij", w, t[:, :3, :3]))
    return make_transform(r, np.einsum("n,ni->i", w, t[:, :3, 3]))


def weighted_kabsch(points_in_a: np.ndarray, points_in_b: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """``b_from_a`` (float64[4,4]) minimising sum w_i |b_i - (R a_i + t)|^2 (Kabsch/Umeyama, no scale).

    points_in_a, points_in_b: float[N,3] mm, N >= 3 and not collinear; weights float[N] >= 0.
    """
    a = np.asarray(points_in_a, dtype=np.float64)
    b = np.asarray(points_in_b, dtype=np.float64)
    w = np.ones(len(a)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    ca, cb = w @ a, w @ b
    h = (a - ca).T @ ((b - cb) * w[:, None])
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return make_transform(r, cb - r @ ca)


def _hat(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
