"""The NumPy joint-rotation solver, kept as the golden reference of the Rust core's
(``skelfuse_core::rotations`` / ``quaternion``, wrapped by ``skelfuse.export.rotations``).

This is ``skelfuse/export/rotations.py``'s ``RotationSolver`` and ``_quat.py``'s helpers as they
were before the per-frame work moved into the core, unchanged but for names; the body model (the
package's ``RotationSolver`` derives it once from :mod:`skelfuse.export.humanoid`) and
:class:`~skelfuse.export.rotations.BodyAxes` are the package's.
Test-only: nothing in the package imports it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from skelfuse.errors import InputValueError, ShapeError
from skelfuse.export.rotations import BodyAxes, RotationSolver, fill_missing

CONDITIONING_LOW = 0.10
CONDITIONING_HIGH = 0.35
ORIENTATION_WEIGHT = 1.0
ORIENTATION_AGREEMENT_DEG = 45.0

#: Below this sine the two directions of :func:`minimal_rotation` are treated as parallel.
PARALLEL_SINE = 1e-9


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross costs ~10× more on single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def axis_angle(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """float64[3,3]: rotation by ``angle_rad`` about the unit ``axis`` (right-handed, Rodrigues)."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle_rad) * k + (1.0 - np.cos(angle_rad)) * (k @ k)


def minimal_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """float64[3,3]: the smallest rotation taking unit vector ``a`` to unit vector ``b`` (swing)."""
    axis = cross3(a, b)
    s, c = float(np.linalg.norm(axis)), float(np.dot(a, b))
    if s < PARALLEL_SINE:
        if c > 0:
            return np.eye(3)
        # Opposite: turn by 180° about any axis perpendicular to a.
        helper = np.array([1.0, 0, 0]) if abs(a[0]) < 0.9 else np.array([0, 1.0, 0])
        perp = cross3(a, helper)
        return axis_angle(perp / np.linalg.norm(perp), np.pi)
    return axis_angle(axis / s, float(np.arctan2(s, c)))


def quat_from_matrix(m: np.ndarray) -> np.ndarray:
    """float64[...,4] (w, x, y, z), w ≥ 0, of rotation matrices float[...,3,3] (Shepperd's method)."""
    m = np.asarray(m, dtype=np.float64)
    flat = m.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for i, r in enumerate(flat):
        t = r[0, 0] + r[1, 1] + r[2, 2]
        if t > 0:
            s = 2.0 * np.sqrt(t + 1.0)
            q = (0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s)
        elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
            s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
            q = ((r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s)
        elif r[1, 1] > r[2, 2]:
            s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
            q = ((r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s)
        else:
            s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
            q = ((r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s)
        q = np.asarray(q) / np.linalg.norm(q)
        out[i] = q if q[0] >= 0 else -q
    return out.reshape(m.shape[:-2] + (4,))


def continuous(quats: np.ndarray) -> np.ndarray:
    """Quaternions float[T,...,4] with each frame's sign flipped to the hemisphere of the previous frame."""
    out = np.array(quats, dtype=np.float64, copy=True)
    for t in range(1, out.shape[0]):
        flip = np.sum(out[t] * out[t - 1], axis=-1) < 0
        out[t][flip] *= -1.0
    return out



class ReferenceRotationSolver:
    """The NumPy ``RotationSolver``'s per-frame solving as it was before it moved into the core
    (verbatim but for the name; the body model is the package solver's): ``solve_frame(positions float[J,3], orientations float[J,3,3] | None, has_orientation
    bool[J] | None)`` → float64[J,3,3] rest-relative rotations."""

    def __init__(self, topology: Any, axes: BodyAxes) -> None:
        # The body model (segments, rest directions, twist references, K4ABT rest axes, tree order)
        # is the package's, derived once there; what this reference checks is the per-frame solving.
        body = RotationSolver(topology, axes)
        self.topology, self.axes = topology, axes
        self.names, self.parents, self.order = body.names, body.parents, body.order
        self.segment, self.rest_direction = body.segment, body.rest_direction
        self.references, self.k4abt_rest = body.references, body.k4abt_rest
        self.reset()

    def reset(self) -> None:
        """Forget the previous frame (its twists and rotations)."""
        self.previous_twist = np.zeros(len(self.names))
        self.previous: np.ndarray | None = None

    # ------------------------------------------------------------------ solving
    def solve_frame(
        self, positions: np.ndarray, orientations: np.ndarray | None = None, has_orientation: np.ndarray | None = None
    ) -> np.ndarray:
        """float64[J,3,3] rest-relative rotations of one frame; see the class doc."""
        p = np.asarray(positions, dtype=np.float64)
        if p.shape != (len(self.names), 3):
            raise ShapeError(f"RotationSolver: expected positions of shape ({len(self.names)}, 3), got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise InputValueError("RotationSolver: positions must be finite (fill missing joints first: fill_missing)")
        g = np.empty((len(self.names), 3, 3))
        for j in self.order:
            parent = self.parents[j]
            base = np.eye(3) if parent < 0 else g[parent]
            seg = self.segment[j]
            bone = None if seg is None else p[seg[1]] - p[seg[0]]
            if bone is None or np.linalg.norm(bone) < 1e-6:
                # A leaf (or a zero-length bone) turns with its parent, keeping its last local rotation.
                g[j] = base if self.previous is None or parent < 0 else base @ self._previous_local(j)
                continue
            a = bone / np.linalg.norm(bone)
            swung = minimal_rotation(base @ self.rest_direction[j], a) @ base
            twist = self._twist(j, p, a, swung, orientations, has_orientation)
            g[j] = axis_angle(a, twist) @ swung
            self.previous_twist[j] = twist
        self.previous = g
        return g

    def _previous_local(self, j: int) -> np.ndarray:
        assert self.previous is not None
        return self.previous[self.parents[j]].T @ self.previous[j]

    def _twist(
        self, j: int, p: np.ndarray, a: np.ndarray, swung: np.ndarray, orientations: Any, has_orientation: Any
    ) -> float:
        """Twist angle (rad) about bone ``a``: weighted circular mean of the references' angles and the
        previous frame's (which fills whatever weight the references lack)."""
        sin_sum = cos_sum = weight_sum = 0.0
        for idx, rest, kind in self.references[j]:
            if kind == "diff":
                v = p[idx[0]] - p[idx[1]]
                scale = np.linalg.norm(v)
            else:
                u1, u2 = p[idx[1]] - p[idx[0]], p[idx[3]] - p[idx[2]]
                v = cross3(u1, u2)
                scale = np.linalg.norm(u1) * np.linalg.norm(u2)
            angle, conditioning = _angle_about(a, swung @ rest, v, scale)
            weight = np.clip((conditioning - CONDITIONING_LOW) / (CONDITIONING_HIGH - CONDITIONING_LOW), 0.0, 1.0)
            sin_sum += weight * np.sin(angle)
            cos_sum += weight * np.cos(angle)
            weight_sum += weight
        if (
            orientations is not None
            and self.k4abt_rest is not None
            and has_orientation is not None
            and has_orientation[j]
        ):
            observed = orientations[j] @ self.k4abt_rest[j].T  # the observed rest-relative rotation
            if (
                np.degrees(np.arccos(np.clip(np.dot(observed @ self.rest_direction[j], a), -1, 1)))
                < ORIENTATION_AGREEMENT_DEG
            ):
                reference = self._perpendicular_rest(j)
                angle, _ = _angle_about(a, swung @ reference, observed @ reference, 1.0)
                sin_sum += ORIENTATION_WEIGHT * np.sin(angle)
                cos_sum += ORIENTATION_WEIGHT * np.cos(angle)
                weight_sum += ORIENTATION_WEIGHT
        previous_weight = max(0.0, 1.0 - weight_sum) if self.previous is not None else 0.0
        # The previous twist is relative to the previous swing; re-express it for this one.
        prev = self._previous_twist_now(j, a, swung) if previous_weight > 0 else 0.0
        sin_sum += previous_weight * np.sin(prev)
        cos_sum += previous_weight * np.cos(prev)
        return float(np.arctan2(sin_sum, cos_sum)) if sin_sum or cos_sum else 0.0

    def _perpendicular_rest(self, j: int) -> np.ndarray:
        d = self.rest_direction[j]
        helper = self.axes.world_from_anatomical[:, 2] if abs(np.dot(d, self.axes.up)) > 0.7 else self.axes.up
        v = helper - np.dot(helper, d) * d
        return v / np.linalg.norm(v)

    def _previous_twist_now(self, j: int, a: np.ndarray, swung: np.ndarray) -> float:
        """The twist about ``a`` that best keeps the previous frame's rotation of joint j."""
        assert self.previous is not None
        reference = self._perpendicular_rest(j)
        angle, conditioning = _angle_about(a, swung @ reference, self.previous[j] @ reference, 1.0)
        return angle if conditioning > 1e-3 else float(self.previous_twist[j])


def _angle_about(axis: np.ndarray, start: np.ndarray, target: np.ndarray, scale: float) -> tuple[float, float]:
    """Signed angle (rad) about unit ``axis`` from ``start`` to ``target`` (both projected on the
    plane perpendicular to it) and the conditioning |target⊥| / scale."""
    s = start - np.dot(start, axis) * axis
    t = target - np.dot(target, axis) * axis
    nt = float(np.linalg.norm(t))
    if scale <= 0 or nt < 1e-9 or np.linalg.norm(s) < 1e-9:
        return 0.0, 0.0
    return float(np.arctan2(np.dot(cross3(s, t), axis), np.dot(s, t))), nt / scale


def solve_sequence(positions: np.ndarray, topology: Any, axes: BodyAxes, orientations_world=None, orientation_mask=None) -> np.ndarray:
    """float64[T,J,3,3]: the reference solver over a sequence (NaN joints filled by ``fill_missing``),
    as ``solve_rotations`` did it."""
    p = fill_missing(positions, topology).astype(np.float64)
    solver = ReferenceRotationSolver(topology, axes)
    g = np.empty(p.shape[:2] + (3, 3))
    for t in range(len(p)):
        o = None if orientations_world is None else orientations_world[t]
        m = None if orientation_mask is None else orientation_mask[t]
        g[t] = solver.solve_frame(p[t], o, m)
    return g
