"""Joint rotations from fused joint positions, continuous over time.

Positions alone cannot drive an avatar: it needs each bone's rotation, including the twist about
the bone. :class:`RotationSolver` walks the kinematic tree root first and, per joint, finds

1. **swing**: the smallest rotation that takes the bone's rest direction, as carried by the parent's
   rotation, onto the bone's current direction (so a bone never rotates more than it must);
2. **twist** about the bone: from the neighbouring joints (:data:`~.humanoid.TWIST_REFERENCES`:
   hips and shoulders for the torso, the elbow's or knee's bend plane for the upper limbs, the thumb
   for the forearm and hand, the foot for the shin) and, where the cameras gave them, the fused K4ABT
   joint orientations. Each reference counts as much as it is well defined (its component
   perpendicular to the bone); what is missing is taken from the **previous frame's twist**, so a
   straight arm or a lost joint keeps its last twist instead of spinning or flipping.

Rotations are **rest-relative**: ``G[j]`` maps the T-pose (:mod:`.humanoid`) onto the current pose,
in the world frame, so ``G[j] @ rest_bone == current bone direction`` for each joint's own bone.
From them come the K4ABT-convention joint orientations (:meth:`JointRotations.k4abt_quaternions`),
parent-relative local rotations (BVH) and Unity-style rotations (:class:`UnityFrame`). Quaternions
are (w, x, y, z) and hemisphere-continuous over time (no sign flip between frames).

The world's up and the body's forward reference come from :class:`BodyAxes` (estimated from the
skeleton when not given: world frames here are y-down camera or floor frames, or z-up floor frames).

The per-frame work runs in the Rust core (``skelfuse_core::rotations``, which documents the method
and its constants); this module builds the body model it needs once per solver from
:mod:`.humanoid` and the axes, and keeps the sequence-level steps (axes, filling, rest bones).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import _core
from ..errors import InputValueError, ShapeError
from . import humanoid
from ._quat import continuous, quat_from_matrix

#: An axis-snapped up direction is used when the skeleton's up is within this angle of an axis (deg).
UP_SNAP_DEG = 25.0


@dataclass(frozen=True)
class BodyAxes:
    """World directions (unit float64[3]): ``up`` (against gravity) and ``forward`` (horizontal).

    ``forward`` is where the rest pose faces (default: the horizontal part of camera 0's viewing
    direction, so a person facing camera 0 faces backwards). ``right = forward × up``.
    """

    up: np.ndarray
    forward: np.ndarray

    @property
    def right(self) -> np.ndarray:
        return np.cross(self.forward, self.up)

    @property
    def world_from_anatomical(self) -> np.ndarray:
        """float64[3,3]: columns right, up, back — maps :mod:`.humanoid` directions into the world."""
        return np.column_stack([self.right, self.up, -self.forward])

    @staticmethod
    def make(up: Any, forward: Any) -> "BodyAxes":
        """Normalise ``up``; make ``forward`` horizontal (perpendicular to up) and unit."""
        up = np.asarray(up, dtype=np.float64)
        forward = np.asarray(forward, dtype=np.float64)
        if up.shape != (3,) or forward.shape != (3,) or not np.all(np.isfinite(up)) or not np.all(np.isfinite(forward)):
            raise InputValueError(f"BodyAxes: up and forward must be finite 3-vectors, got {up!r}, {forward!r}")
        up = up / np.linalg.norm(up)
        horizontal = forward - np.dot(forward, up) * up
        if np.linalg.norm(horizontal) < 1e-6:
            raise InputValueError("BodyAxes: forward is parallel to up")
        return BodyAxes(up, horizontal / np.linalg.norm(horizontal))

    @staticmethod
    def estimate(positions: np.ndarray, topology: Any, rig: Any = None) -> "BodyAxes":
        """Up from the skeleton (median root→neck direction, snapped to a world axis when close),
        forward from camera 0 of ``rig`` (or the world axis most perpendicular to up)."""
        up = estimate_up(positions, topology)
        if rig is not None and getattr(rig, "num_cameras", 0) > 0:
            forward = np.asarray(rig.world_from_camera[0], dtype=np.float64)[:3, 2]
            if abs(np.dot(forward, up)) < 0.95:
                return BodyAxes.make(up, forward)
        axes = np.eye(3)
        return BodyAxes.make(up, axes[int(np.argmin(np.abs(axes @ up)))])


def estimate_up(positions: np.ndarray, topology: Any) -> np.ndarray:
    """Unit float64[3]: the world's up, the median direction from the root to the neck (or head)."""
    names = list(topology.names)
    top = next((names.index(n) for n in ("NECK", "Neck", "SpineShoulder", "HEAD", "Head") if n in names), None)
    if top is None:
        raise InputValueError(f"estimate_up: topology {topology.name} has no neck or head joint; pass BodyAxes")
    root = int(np.flatnonzero(np.asarray(topology.parents) < 0)[0])
    p = np.asarray(positions, dtype=np.float64).reshape(-1, len(names), 3)
    v = p[:, top] - p[:, root]
    n = np.linalg.norm(v, axis=-1)
    ok = np.isfinite(n) & (n > 1e-6)
    if not ok.any():
        raise InputValueError("estimate_up: no frame has both the root and the neck")
    direction = np.median(v[ok] / n[ok, None], axis=0)
    direction /= np.linalg.norm(direction)
    axis = int(np.argmax(np.abs(direction)))
    snapped = np.zeros(3)
    snapped[axis] = np.sign(direction[axis])
    return snapped if np.degrees(np.arccos(abs(direction[axis]))) < UP_SNAP_DEG else direction


@dataclass
class JointRotations:
    """Rotations of T frames × J joints. ``rest_relative`` float64[T,J,3,3] (world; see module doc),
    ``axes`` the :class:`BodyAxes` used, ``rest_bones_mm`` float64[J,3] each joint's offset from its
    parent in the rest pose (world axes, the session's median bone lengths)."""

    rest_relative: np.ndarray
    axes: BodyAxes
    topology: Any
    rest_bones_mm: np.ndarray

    def local(self) -> np.ndarray:
        """float64[T,J,3,3]: each joint's rotation relative to its parent's (the root's is global)."""
        parents = np.asarray(self.topology.parents)
        out = self.rest_relative.copy()
        child = parents >= 0
        out[:, child] = np.einsum(
            "tjik,tjil->tjkl", self.rest_relative[:, parents[child]], self.rest_relative[:, child]
        )
        return out

    def k4abt_matrices(self) -> np.ndarray:
        """float64[T,J,3,3]: each joint's own frame (columns x, y, z) in the world, K4ABT convention."""
        return k4abt_frames(self.rest_relative, self.topology, self.axes)

    def k4abt_quaternions(self) -> np.ndarray:
        """float32[T,J,4] (w, x, y, z) in the world, K4ABT convention, hemisphere-continuous."""
        return continuous(quat_from_matrix(self.k4abt_matrices())).astype(np.float32)


def k4abt_frames(rest_relative: np.ndarray, topology: Any, axes: BodyAxes) -> np.ndarray:
    """K4ABT joint frames ``G[segment(j)] @ W @ K4ABT_AXES[j]`` (world); see :mod:`.humanoid`."""
    names = list(topology.names)
    missing = [n for n in names if n not in humanoid.K4ABT_AXES]
    if missing:
        raise InputValueError(f"K4ABT orientations need the K4ABT topology; {topology.name} has {missing[:3]}...")
    w = axes.world_from_anatomical
    rest = np.stack([w @ humanoid.K4ABT_AXES[n] for n in names])
    seg = [names.index(humanoid.K4ABT_SEGMENT_OF.get(n, n)) for n in names]
    return np.einsum("tjab,jbc->tjac", rest_relative[:, seg], rest)


class RotationSolver:
    """Rest-relative joint rotations, frame by frame, with the state that keeps them continuous.

    ``RotationSolver(topology, axes)``; :meth:`solve_frame` takes one frame's positions float[J,3]
    (world mm, finite) and optionally fused K4ABT orientations as world rotation matrices
    float[J,3,3] with a bool[J] mask of the joints that have one; returns float64[J,3,3].
    :meth:`solve_sequence` does T frames in one call. Use one solver per person and :meth:`reset`
    when the track is lost.

    The body model is derived here once (``segment``: per joint the (from, to) joints of the bone
    its rotation follows, None for leaves; ``rest_direction`` float64[J,3] that bone's rest
    direction in the world, NaN for leaves; ``references``: per joint its twist references
    (joint indices, rest direction in the world, ``"diff"`` or ``"cross"``); ``k4abt_rest``
    float64[J,3,3] the K4ABT rest axes in the world, or None) and handed to the core's solver,
    which holds the per-frame state.
    """

    def __init__(self, topology: Any, axes: BodyAxes) -> None:
        self.topology = topology
        self.axes = axes
        self.names = humanoid.canonical_names(topology)
        self.parents = np.asarray(topology.parents, dtype=np.int64)
        self.order = _root_first(self.parents)
        w = axes.world_from_anatomical
        self.segment = [self._segment(j) for j in range(len(self.names))]
        self.rest_direction = self._rest_directions(w)
        self.references = [self._references(j, w) for j in range(len(self.names))]
        self.k4abt_rest = None
        if all(n in humanoid.K4ABT_AXES for n in self.names):
            self.k4abt_rest = np.stack([w @ humanoid.K4ABT_AXES[n] for n in self.names])
        self._core = _core.RotationSolver(
            self.parents.tolist(),
            [None if seg is None else (seg[0], seg[1], self.rest_direction[j].tolist()) for j, seg in enumerate(self.segment)],
            [(j, kind, list(idx), rest.tolist()) for j, refs in enumerate(self.references) for idx, rest, kind in refs],
            axes.up.tolist(),
            w[:, 2].tolist(),  # the rest pose's back: the twist zero of vertical bones
            self.k4abt_rest,
        )

    def reset(self) -> None:
        """Forget the previous frame (its twists and rotations)."""
        self._core.reset()

    # ------------------------------------------------------------------ set-up
    def _segment(self, j: int) -> tuple[int, int] | None:
        name = self.names[j]
        if name in humanoid.SEGMENT_OVERRIDES:
            a, b = humanoid.SEGMENT_OVERRIDES[name]
            return self.names.index(a), self.names.index(b)
        children = np.flatnonzero(self.parents == j)
        return (j, int(children[0])) if len(children) else None

    def _rest_directions(self, w: np.ndarray) -> np.ndarray:
        """float64[J,3] rest direction (world) of each joint's segment; NaN for leaves."""
        out = np.full((len(self.names), 3), np.nan)
        for j, seg in enumerate(self.segment):
            if seg is None:
                continue
            child = self.names[seg[1]]
            if child not in humanoid.REST_DIRECTIONS:
                raise InputValueError(
                    f"RotationSolver: no rest direction for joint {child!r} of topology {self.topology.name} "
                    f"(known: the K4ABT joints)"
                )
            out[j] = w @ humanoid.REST_DIRECTIONS[child]
        return out

    def _references(self, j: int, w: np.ndarray) -> list[tuple[tuple[int, ...], np.ndarray, str]]:
        out = []
        for spec, rest in humanoid.TWIST_REFERENCES.get(self.names[j], []):
            if all(n in self.names for n in spec[1:]):
                out.append((tuple(self.names.index(n) for n in spec[1:]), w @ rest, spec[0]))
        return out

    # ------------------------------------------------------------------ solving
    def solve_frame(
        self, positions: np.ndarray, orientations: np.ndarray | None = None, has_orientation: np.ndarray | None = None
    ) -> np.ndarray:
        """float64[J,3,3] rest-relative rotations of one frame; see the class doc."""
        o, m = self._orientations(orientations, has_orientation)
        return self._core.solve_frame(np.asarray(positions, dtype=np.float64), o, m)

    def solve_sequence(
        self, positions: np.ndarray, orientations: np.ndarray | None = None, has_orientation: np.ndarray | None = None
    ) -> np.ndarray:
        """float64[T,J,3,3]: :meth:`solve_frame` of T frames ``positions`` float[T,J,3] in order
        (``orientations`` float[T,J,3,3], ``has_orientation`` bool[T,J]), in one call to the core."""
        o, m = self._orientations(orientations, has_orientation)
        return self._core.solve_sequence(np.asarray(positions, dtype=np.float64), o, m)

    def _orientations(self, orientations: Any, has_orientation: Any) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Both as the core wants them, or (None, None): orientations count only with their mask,
        and only for a topology with K4ABT axes."""
        if orientations is None or has_orientation is None or self.k4abt_rest is None:
            return None, None
        return np.asarray(orientations, dtype=np.float64), np.asarray(has_orientation, dtype=bool)


def _root_first(parents: np.ndarray) -> list[int]:
    order, frontier = [], list(np.flatnonzero(parents < 0))
    while frontier:
        j = int(frontier.pop(0))
        order.append(j)
        frontier.extend(int(c) for c in np.flatnonzero(parents == j))
    if len(order) != len(parents):
        raise InputValueError("topology: parents do not form one tree")
    return order


def fill_missing(positions: np.ndarray, topology: Any) -> np.ndarray:
    """float32[T,J,3] with NaN joints filled: the last (else the next) frame's offset from the parent,
    carried by the parent; a joint never seen at all sits at its parent. The root is held likewise."""
    p = np.array(positions, dtype=np.float64, copy=True)
    if p.ndim != 3 or p.shape[2] != 3 or p.shape[1] != len(topology.names):
        raise ShapeError(f"fill_missing: expected positions (T, {len(topology.names)}, 3), got {p.shape}")
    parents = np.asarray(topology.parents)
    for j in _root_first(parents):
        parent = parents[j]
        offset = p[:, j] if parent < 0 else p[:, j] - p[:, parent]
        offset = _hold(offset)
        p[:, j] = offset if parent < 0 else p[:, parent] + offset
    return p.astype(np.float32)


def _hold(values: np.ndarray) -> np.ndarray:
    """Forward-fill NaN rows of float[T,3] over time (back-fill the start; zeros if all NaN)."""
    ok = np.all(np.isfinite(values), axis=1)
    if ok.all():
        return values
    if not ok.any():
        return np.zeros_like(values)
    idx = np.where(ok, np.arange(len(values)), 0)
    idx = np.maximum.accumulate(idx)
    first = int(np.argmax(ok))
    idx[:first] = first
    return values[idx]


def solve_rotations(
    positions: np.ndarray,
    topology: Any,
    axes: BodyAxes | None = None,
    *,
    rig: Any = None,
    orientations_world: np.ndarray | None = None,
    orientation_mask: np.ndarray | None = None,
) -> JointRotations:
    """Rotations of a fused sequence: ``positions`` float[T,J,3] world mm (NaN joints are filled by
    :func:`fill_missing`); ``orientations_world`` float[T,J,3,3] fused K4ABT frames (world) with
    ``orientation_mask`` bool[T,J] (see :func:`fuse_orientations`). Axes default to
    :meth:`BodyAxes.estimate`."""
    p = fill_missing(positions, topology).astype(np.float64)
    axes = axes or BodyAxes.estimate(p, topology, rig)
    g = RotationSolver(topology, axes).solve_sequence(p, orientations_world, orientation_mask)
    return JointRotations(g, axes, topology, rest_bones(p, topology, axes))


def rest_bones(positions: np.ndarray, topology: Any, axes: BodyAxes) -> np.ndarray:
    """float64[J,3]: rest-pose offsets (world axes) from each joint's parent with the session's median
    bone lengths (root: zero)."""
    parents = np.asarray(topology.parents)
    names = humanoid.canonical_names(topology)
    w = axes.world_from_anatomical
    out = np.zeros((len(names), 3))
    for j, parent in enumerate(parents):
        if parent < 0:
            continue
        length = np.nanmedian(np.linalg.norm(positions[:, j] - positions[:, parent], axis=-1))
        direction = humanoid.REST_DIRECTIONS.get(names[j])
        if direction is None:
            raise InputValueError(f"rest_bones: no rest direction for joint {names[j]!r}")
        out[j] = (w @ direction) * (length if np.isfinite(length) else 0.0)
    return out


def rest_pose(topology: Any, axes: BodyAxes, bone_lengths_mm: np.ndarray | None = None) -> np.ndarray:
    """float64[J,3]: the T-pose of :mod:`.humanoid` in the world (root at the origin), with
    ``bone_lengths_mm`` float[J] (each joint's distance to its parent; default the topology's
    reference lengths, left and right averaged so the pose is symmetric)."""
    names = humanoid.canonical_names(topology)
    if bone_lengths_mm is None:
        lengths = np.array(topology.reference_bone_lengths_mm, dtype=np.float64)
        for j, name in enumerate(names):
            if name.endswith("_LEFT") and name.replace("_LEFT", "_RIGHT") in names:
                k = names.index(name.replace("_LEFT", "_RIGHT"))
                lengths[j] = lengths[k] = (lengths[j] + lengths[k]) / 2
    else:
        lengths = np.asarray(bone_lengths_mm, np.float64)
    parents = np.asarray(topology.parents)
    w = axes.world_from_anatomical
    out = np.zeros((len(names), 3))
    for j in _root_first(parents):
        if parents[j] >= 0:
            out[j] = out[parents[j]] + w @ humanoid.REST_DIRECTIONS[names[j]] * lengths[j]
    return out


#: Lowest SDK confidence level whose joint orientation is fused (MEDIUM: observed, not predicted).
ORIENTATION_MIN_CONFIDENCE = 2


def fuse_orientations(
    orientations: np.ndarray, confidence: np.ndarray, world_from_camera: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Fuse the cameras' K4ABT joint orientations into the world.

    ``orientations`` float[T,K,J,4] (w, x, y, z, each camera's depth frame), ``confidence``
    uint8[T,K,J], ``world_from_camera`` float[K,4,4]. Each view's orientation is moved into the world
    by a left multiplication (``R_world = R_world_from_camera @ R_camera``, KINECT.md §1.5); the views
    at MEDIUM or better are averaged (chordal mean: the rotation nearest the sum of their matrices).
    Returns (float64[T,J,3,3] world frames, bool[T,J] where at least one view was used).
    """
    q = np.asarray(orientations, dtype=np.float64)
    c = np.asarray(confidence)
    if q.ndim != 4 or q.shape[-1] != 4 or c.shape != q.shape[:3]:
        raise ShapeError(f"fuse_orientations: expected (T,K,J,4) and (T,K,J), got {q.shape} and {c.shape}")
    rotation = np.asarray(world_from_camera, dtype=np.float64)[:, :3, :3]
    use = (c >= ORIENTATION_MIN_CONFIDENCE) & np.all(np.isfinite(q), axis=-1) & (np.linalg.norm(q, axis=-1) > 0.5)
    safe = np.where(use[..., None], q, np.array([1.0, 0, 0, 0]))
    in_world = np.einsum("kab,tkjbc->tkjac", rotation, _matrices(safe))
    total = np.einsum("tkj,tkjab->tjab", use.astype(np.float64), in_world)
    u, _, vt = np.linalg.svd(total)
    d = np.sign(np.linalg.det(u @ vt))
    u[..., :, 2] *= d[..., None]
    return u @ vt, use.any(axis=1)


def _matrices(q: np.ndarray) -> np.ndarray:
    from ._quat import matrix_from_quat

    return matrix_from_quat(q)
