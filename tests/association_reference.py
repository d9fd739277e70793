"""The former NumPy implementation of the live server's association (``skelfuse.net.assignment`` and
``skelfuse.net.association`` before they moved to the Rust core), kept as the reference the golden
tests (tests/test_net_association_golden.py) compare the Rust path against. Unchanged but for the
imports; not part of the package.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from itertools import permutations
from typing import Any

import numpy as np

from skelfuse.errors import InputValueError, ShapeError

#: Up to this many rows and columns (after putting the smaller side first) every matching is tried
#: directly (at most 6·5·4 = 120): faster than augmenting paths for the few bodies one camera sees.
SMALL_ROWS, SMALL_COLS = 3, 6


@lru_cache(maxsize=None)
def _small_permutations(n: int, m: int) -> np.ndarray:
    """int64[P, n]: every injective map of n rows into m columns."""
    return np.array(list(permutations(range(m), n)), dtype=np.int64).reshape(-1, n)


def linear_sum_assignment(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of a minimum-cost matching of float[N,M] ``cost`` (min(N, M) pairs).

    Returns ``(rows int64[P], cols int64[P])`` sorted by row, like ``scipy.optimize.linear_sum_assignment``.
    Costs must be finite (use :func:`gated_assignment` for forbidden pairs).
    """
    c = np.asarray(cost, dtype=np.float64)
    if c.ndim != 2:
        raise ShapeError(f"cost: expected a 2-D matrix, got shape {c.shape}")
    if not np.isfinite(c).all():
        raise InputValueError("cost: every entry must be finite (forbid pairs with gated_assignment)")
    transposed = c.shape[0] > c.shape[1]
    if transposed:
        c = c.T
    n, m = c.shape
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if n <= SMALL_ROWS and m <= SMALL_COLS:  # a few bodies per camera: try every matching at once
        cols = _small_permutations(n, m)
        best = cols[int(np.argmin(c[np.arange(n), cols].sum(axis=1)))]
        rows = np.arange(n, dtype=np.int64)
        if transposed:
            order = np.argsort(best)
            return best[order], rows[order]
        return rows, best
    u, v = np.zeros(n + 1), np.zeros(m + 1)
    match_of_col = np.zeros(m + 1, np.int64)  # 1-based row matched to column j; 0 = free
    way = np.zeros(m + 1, np.int64)
    for i in range(1, n + 1):
        match_of_col[0] = i
        j0 = 0
        min_to = np.full(m + 1, np.inf)
        used = np.zeros(m + 1, bool)
        while True:
            used[j0] = True
            i0 = match_of_col[j0]
            free = ~used[1:]
            reduced = c[i0 - 1] - u[i0] - v[1:]
            better = free & (reduced < min_to[1:])
            min_to[1:][better] = reduced[better]
            way[1:][better] = j0
            candidates = np.where(free, min_to[1:], np.inf)
            j1 = int(np.argmin(candidates)) + 1
            delta = candidates[j1 - 1]
            used_cols = np.flatnonzero(used)
            u[match_of_col[used_cols]] += delta
            v[used_cols] -= delta
            min_to[1:][free] -= delta
            j0 = j1
            if match_of_col[j0] == 0:
                break
        while j0:
            j1 = way[j0]
            match_of_col[j0] = match_of_col[j1]
            j0 = j1
    cols = np.flatnonzero(match_of_col[1:])
    rows = match_of_col[1:][cols] - 1
    if transposed:
        rows, cols = cols, rows
    order = np.argsort(rows)
    return rows[order].astype(np.int64), cols[order].astype(np.int64)


def gated_assignment(cost: np.ndarray, gate: float) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-cost matching that never pairs entries with ``cost > gate`` (or non-finite cost).

    Forbidden pairs get a cost above any sum of allowed ones, so the optimum uses them only when
    nothing else is left; they are then removed from the result.
    """
    c = np.asarray(cost, dtype=np.float64)
    if c.ndim != 2:
        raise ShapeError(f"cost: expected a 2-D matrix, got shape {c.shape}")
    if c.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    allowed = np.isfinite(c) & (c <= gate)
    big = (np.abs(c[allowed]).sum() if allowed.any() else 0.0) * 2 + 1.0
    rows, cols = linear_sum_assignment(np.where(allowed, c, big))
    keep = allowed[rows, cols]
    return rows[keep], cols[keep]

#: Confidence level from which a joint counts as observed (LOW = predicted, still near the body).
OBSERVED_LEVEL = 1
#: Confidence level from which a bone's length is trusted for the signature (MEDIUM = seen).
MEASURED_LEVEL = 2


@dataclass
class AssociationConfig:
    """Gates and timings of the tracker."""

    #: Largest mean joint distance (mm) between a body and a person's skeleton to be that person.
    #: 400 mm: views of one person agree to ~50–150 mm (PEERS §5: a naive merge differs by ~15 cm);
    #: two people rarely stand closer than half a metre, centre to centre.
    gate_mm: float = 400.0
    #: Largest relative body-size difference to re-identify a returning person: 3 % is 2.5 times
    #: the scatter of a three-view estimate and under half the difference of people 12 cm apart.
    reid_gate: float = 0.03
    #: Ticks a new person must be seen in before it is published.
    confirm_ticks: int = 3
    #: Seconds without any view after which a person is lost (not published, kept for re-id).
    lost_after_s: float = 0.5
    #: Seconds after which a lost person is forgotten.
    forget_after_s: float = 60.0


@dataclass
class Observation:
    """One body seen by one camera: camera index, index of the body in that camera's frame, and its
    joints in the world (float32[J,3] mm) with confidence (uint8[J])."""

    camera: int
    body: int
    joints_in_world: np.ndarray
    confidence: np.ndarray


@dataclass
class Person:
    """A tracked person: persistent id, last fused skeleton (world mm), body-size signature."""

    person_id: int
    skeleton_in_world: np.ndarray
    last_seen_s: float
    hits: int = 1
    size: float = float("nan")
    size_count: int = 0


@dataclass
class Assignment:
    """The views of one person in this tick: ``views[camera] = body index``."""

    person_id: int
    views: dict[int, int] = field(default_factory=dict)
    confirmed: bool = True


def mirror_permutation(names: list[str]) -> np.ndarray:
    """int[J]: joint index of each joint's left/right counterpart (itself for centre joints)."""
    index = {n: i for i, n in enumerate(names)}
    out = np.arange(len(names))
    for i, n in enumerate(names):
        for a, b in (("LEFT", "RIGHT"), ("RIGHT", "LEFT")):
            if a in n and n.replace(a, b) in index:
                out[i] = index[n.replace(a, b)]
    return out


def distance_matrix_mm(joints: np.ndarray, confidence: np.ndarray, skeletons: np.ndarray, mirror: np.ndarray | None = None) -> np.ndarray:
    """float64[N,P]: mean distance (mm) of each body's observed joints to each skeleton.

    joints float32[N,J,3] world mm, confidence uint8[N,J], skeletons float32[P,J,3] (finite). Joints
    with confidence >= LOW count (all joints when a body has none). With ``mirror`` (see
    :func:`mirror_permutation`) each entry is the smaller of the body's and its left/right mirror
    image's distance: a tracker that swaps sides (seen from behind) still sees the same person.
    """
    joints = np.asarray(joints, np.float64)
    skeletons = np.asarray(skeletons, np.float64)
    seen = np.asarray(confidence) >= OBSERVED_LEVEL
    seen[~seen.any(axis=1)] = True
    out = _mean_distance(joints, seen, skeletons)
    if mirror is not None:
        out = np.minimum(out, _mean_distance(joints[:, mirror], seen[:, mirror], skeletons))
    return out


def _mean_distance(joints: np.ndarray, seen: np.ndarray, skeletons: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(joints[:, None] - skeletons[None], axis=-1)  # [N,P,J]
    w = seen[:, None, :].astype(np.float64)
    return (d * w).sum(axis=-1) / w.sum(axis=-1)


#: A person's size is updated every this many ticks once known (it changes slowly; saves time per tick).
SIZE_EVERY_TICKS = 10
#: Bones shorter than this (mm, reference) are left out of the size: hands and face are noisy.
SIZE_MIN_BONE_MM = 80.0


def body_sizes(joints: np.ndarray, confidence: np.ndarray, bones: np.ndarray, reference_mm: np.ndarray) -> np.ndarray:
    """float64[N]: per body, the median ratio of its measured long-bone lengths to the reference
    (1.0 = the reference body), NaN when fewer than 4 long bones are measured."""
    parent, child = bones[:, 0], bones[:, 1]
    long_bone = reference_mm[child] >= SIZE_MIN_BONE_MM
    parent, child = parent[long_bone], child[long_bone]
    conf = np.asarray(confidence)
    ok = (conf[:, parent] >= MEASURED_LEVEL) & (conf[:, child] >= MEASURED_LEVEL)
    lengths = np.linalg.norm(np.asarray(joints, np.float64)[:, child] - joints[:, parent], axis=-1)
    ratio = np.sort(np.where(ok, lengths / reference_mm[child], np.inf), axis=1)  # unmeasured last
    count = ok.sum(axis=1)
    lo = np.take_along_axis(ratio, np.maximum(count - 1, 0)[:, None] // 2, axis=1)[:, 0]
    hi = np.take_along_axis(ratio, np.maximum(count, 1)[:, None] // 2, axis=1)[:, 0]
    return np.where(count >= 4, (lo + hi) / 2, np.nan)


class PersonTracker:
    """Associate bodies across cameras and time; see the module doc.

    ``topology``: a :class:`~skelfuse.Topology` (names for the left/right mirror, bones and reference
    bone lengths for the size signature).
    """

    def __init__(self, topology: Any, config: AssociationConfig | None = None) -> None:
        self.config = config or AssociationConfig()
        self.bones = np.asarray(topology.bones, dtype=np.int64)
        self.reference_mm = np.asarray(topology.reference_bone_lengths_mm, dtype=np.float64)
        self.mirror = mirror_permutation(list(topology.names))
        self.active: dict[int, Person] = {}
        self.lost: dict[int, Person] = {}
        self._next_id = 1
        self.reidentified = 0

    # ------------------------------------------------------------------ per tick
    def associate(self, t_s: float, observations: list[Observation]) -> list[Assignment]:
        """Assign this tick's observations to people; returns one :class:`Assignment` per person seen."""
        self._age(t_s)
        by_person: dict[int, list[Observation]] = {}
        leftovers = self._match_to(list(self.active.values()), observations, by_person)
        for group in self._group(leftovers):
            person = self._new_person(t_s, group)
            by_person[person.person_id] = group
        out = []
        for pid, group in by_person.items():
            person = self.active[pid]
            if person.hits % SIZE_EVERY_TICKS == 0 or person.size_count < SIZE_EVERY_TICKS:
                self._update_size(person, self._group_size(group))
            out.append(Assignment(pid, {o.camera: o.body for o in group}, confirmed=person.hits >= self.config.confirm_ticks))
        return out

    def observe_fused(self, person_id: int, t_s: float, skeleton_in_world: np.ndarray) -> None:
        """Record the fused skeleton of ``person_id`` (world mm) as its state for the next tick."""
        person = self.active[person_id]
        finite = np.isfinite(skeleton_in_world).all(axis=-1)
        person.skeleton_in_world = np.where(finite[:, None], skeleton_in_world, person.skeleton_in_world)
        person.last_seen_s = max(person.last_seen_s, t_s)
        person.hits += 1

    # ------------------------------------------------------------------ steps
    def _cost(self, observations: list[Observation], skeletons: list[np.ndarray]) -> np.ndarray:
        joints = np.stack([o.joints_in_world for o in observations])
        confidence = np.stack([o.confidence for o in observations])
        return distance_matrix_mm(joints, confidence, np.stack(skeletons), self.mirror)

    def _match_to(self, people: list[Person], observations: list[Observation], by_person: dict[int, list[Observation]]) -> list[Observation]:
        """Per camera, optimally assign its bodies to ``people``; returns the unassigned bodies."""
        if not people or not observations:
            return list(observations)
        cost = self._cost(observations, [p.skeleton_in_world for p in people])
        leftovers: list[Observation] = []
        cameras = np.array([o.camera for o in observations])
        for camera in np.unique(cameras):
            index = np.flatnonzero(cameras == camera)
            rows, cols = gated_assignment(cost[index], self.config.gate_mm)
            for r, c in zip(rows, cols):
                by_person.setdefault(people[c].person_id, []).append(observations[index[r]])
            taken = set(index[rows].tolist())
            leftovers += [observations[i] for i in index if i not in taken]
        return leftovers

    def _group(self, observations: list[Observation]) -> list[list[Observation]]:
        """Group bodies of different cameras that are one person (greedy over cameras, optimal per camera)."""
        groups: list[list[Observation]] = []
        for camera in sorted({o.camera for o in observations}):
            obs = [o for o in observations if o.camera == camera]
            taken: set[int] = set()
            if groups:
                firsts = [group[0].joints_in_world for group in groups]
                rows, cols = gated_assignment(self._cost(obs, firsts), self.config.gate_mm)
                for r, c in zip(rows, cols):
                    groups[c].append(obs[r])
                taken = set(rows.tolist())
            groups += [[o] for i, o in enumerate(obs) if i not in taken]
        return groups

    def _group_size(self, group: list[Observation]) -> float:
        joints = np.stack([o.joints_in_world for o in group])
        sizes = body_sizes(joints, np.stack([o.confidence for o in group]), self.bones, self.reference_mm)
        sizes = sizes[np.isfinite(sizes)]
        return float(np.median(sizes)) if len(sizes) else float("nan")

    def _new_person(self, t_s: float, group: list[Observation]) -> Person:
        skeleton = np.mean([o.joints_in_world for o in group], axis=0).astype(np.float32)
        pid = self._reidentify(self._group_size(group))
        if pid is not None:
            person = self.lost.pop(pid)
            person.skeleton_in_world, person.last_seen_s = skeleton, t_s
            person.hits = self.config.confirm_ticks  # a known person is published at once
            self.reidentified += 1
        else:
            pid, self._next_id = self._next_id, self._next_id + 1
            person = Person(pid, skeleton, t_s, hits=1)
        self.active[pid] = person
        return person

    def _reidentify(self, size: float) -> int | None:
        """The lost person whose size matches best (within the re-id gate), or None."""
        best, best_d = None, self.config.reid_gate
        for pid, person in self.lost.items():
            d = abs(size - person.size) / person.size if np.isfinite(size) and np.isfinite(person.size) else np.inf
            if d <= best_d:
                best, best_d = pid, d
        return best

    @staticmethod
    def _update_size(person: Person, size: float) -> None:
        """Running mean of the per-tick size (window capped at 300 ticks so it follows slow changes)."""
        if not np.isfinite(size):
            return
        if person.size_count == 0 or not np.isfinite(person.size):
            person.size, person.size_count = size, 1
            return
        n = min(person.size_count, 300)
        person.size += (size - person.size) / (n + 1)
        person.size_count += 1

    def _age(self, t_s: float) -> None:
        for pid in [pid for pid, p in self.active.items() if t_s - p.last_seen_s > self.config.lost_after_s]:
            person = self.active.pop(pid)
            if person.hits >= self.config.confirm_ticks:
                self.lost[pid] = person  # tentative people are forgotten at once
        for pid in [pid for pid, p in self.lost.items() if t_s - p.last_seen_s > self.config.forget_after_s]:
            del self.lost[pid]
