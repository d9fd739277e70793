"""Several people: which body in which camera is which person, with ids that persist.

Per tick every camera reports B_k bodies (the tracker's own ids mean nothing across cameras). In the
world frame the views of one person lie close together, so :class:`PersonTracker`:

1. gates and assigns each camera's bodies to the people already tracked (cost: mean distance, mm,
   between the body's observed joints and the person's last fused skeleton; optimal assignment per
   camera, so one camera gives a person at most one body);
2. groups the bodies left over into new people the same way (each group's mean is its skeleton);
3. gives a new group the id of a person lost recently if their body size matches (re-identification
   across leaving and coming back: the size — median ratio of the long bones to the topology's
   reference lengths — is a body's most stable signature; a 12 cm height difference is 7 %, one
   view's estimate scatters by about 1.7 %, the median of three views by about 1.2 %), else a new id;
4. publishes a person once seen in ``confirm_ticks`` ticks (a one-frame ghost is not a person) and
   loses it after ``lost_after_s`` without views.

Positions are world millimetres; confidence the SDK levels.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .assignment import gated_assignment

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
