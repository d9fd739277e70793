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
   loses it after ``lost_after_s`` without views;
5. tracks at most ``max_people`` people at a time: the groups left over beyond it are not tracked
   (counted in ``untracked_groups``), so a burst of fake bodies cannot multiply the published frames
   and the people already tracked keep theirs.

The numbers that run for every body every tick — distances, grouping, body sizes, the optimal
assignment — are the Rust core's (``skelfuse_core::association``); the bookkeeping (ids,
confirmation, re-identification, ageing) is here. A joint counts as observed for distances from
LOW, a bone is measured for the size when both ends are MEDIUM or better, and only bones of at
least 80 mm (reference) count for the size: hands and face are noisy.

Positions are world millimetres; confidence the SDK levels.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import _core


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
    #: Most people tracked (and so published) per tick: 8 people × ~0.13 ms of fusing and filtering
    #: each keeps the server's own time per tick near its 2 ms goal (docs/live.md); a lab's capture
    #: volume holds fewer.
    max_people: int = 8


@dataclass
class Observation:
    """One body seen by one camera: camera index, index of the body in that camera's frame, and its
    joints in the world (float32[J,3] mm) with confidence (uint8[J])."""

    camera: int
    body: int
    joints_in_world: np.ndarray
    confidence: np.ndarray


@dataclass
class Bodies:
    """Every body of one tick, as arrays, ordered by camera (bodies of one camera in their frame's
    order): ``camera`` int64[N] camera index, ``body`` int64[N] index of the body in its camera's
    frame, ``joints_in_world`` float32[N,J,3] mm (float64 accepted), ``confidence`` uint8[N,J]."""

    camera: np.ndarray
    body: np.ndarray
    joints_in_world: np.ndarray
    confidence: np.ndarray

    def __len__(self) -> int:
        return len(self.camera)

    @classmethod
    def from_observations(cls, observations: list[Observation], num_joints: int) -> "Bodies":
        """Stack observations (put in camera order, stable within a camera)."""
        if not observations:
            return cls(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, num_joints, 3), np.float32), np.zeros((0, num_joints), np.uint8))
        ordered = sorted(observations, key=lambda o: o.camera)
        return cls(
            np.array([o.camera for o in ordered], np.int64),
            np.array([o.body for o in ordered], np.int64),
            np.stack([o.joints_in_world for o in ordered]),
            np.stack([np.asarray(o.confidence, np.uint8) for o in ordered]),
        )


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


def mirror_permutation(topology) -> np.ndarray:
    """int64[J]: joint index of each joint's left/right counterpart (itself for centre joints): the
    topology's own twin table (:attr:`skelfuse.Topology.twins`, any case of LEFT/RIGHT)."""
    return np.asarray(topology.twins, dtype=np.int64)


def _positions(x: np.ndarray) -> np.ndarray:
    """float32 or float64 as given (the core reads both), anything else as float64."""
    a = np.asarray(x)
    return a if a.dtype in (np.float32, np.float64) else a.astype(np.float64)


def distance_matrix_mm(joints: np.ndarray, confidence: np.ndarray, skeletons: np.ndarray, mirror: np.ndarray | None = None) -> np.ndarray:
    """float64[N,P]: mean distance (mm) of each body's observed joints to each skeleton.

    joints float32[N,J,3] world mm, confidence uint8[N,J], skeletons float32[P,J,3] (finite). Joints
    with confidence >= LOW count (all joints when a body has none). With ``mirror`` (see
    :func:`mirror_permutation`) each entry is the smaller of the body's and its left/right mirror
    image's distance: a tracker that swaps sides (seen from behind) still sees the same person.
    """
    m = None if mirror is None else np.asarray(mirror, np.int64)
    return _core.distance_matrix_mm(_positions(joints), np.asarray(confidence, np.uint8), _positions(skeletons), m)


#: A person's size is updated every this many ticks once known (it changes slowly; saves time per tick).
SIZE_EVERY_TICKS = 10


def body_sizes(joints: np.ndarray, confidence: np.ndarray, bones: np.ndarray, reference_mm: np.ndarray) -> np.ndarray:
    """float64[N]: per body, the median ratio of its measured long-bone lengths to the reference
    (1.0 = the reference body), NaN when fewer than 4 long bones are measured.

    joints float32[N,J,3] mm, confidence uint8[N,J], bones int[B,2] (parent, child), reference_mm
    float[J] (entry j: the reference length of the bone ending at joint j).
    """
    return _core.body_sizes(_positions(joints), np.asarray(confidence, np.uint8), np.asarray(bones, np.int64), np.asarray(reference_mm, np.float64))


class PersonTracker:
    """Associate bodies across cameras and time; see the module doc.

    ``topology``: a :class:`~skelfuse.Topology` (names for the left/right mirror, bones and reference
    bone lengths for the size signature).
    """

    def __init__(self, topology: Any, config: AssociationConfig | None = None) -> None:
        self.config = config or AssociationConfig()
        self.num_joints = len(topology.names)
        self.bones = np.asarray(topology.bones, dtype=np.int64)
        self.reference_mm = np.asarray(topology.reference_bone_lengths_mm, dtype=np.float64)
        self.mirror = mirror_permutation(topology)
        self.active: dict[int, Person] = {}
        self.lost: dict[int, Person] = {}
        self._next_id = 1
        self.reidentified = 0
        self.untracked_groups = 0  # groups of bodies not tracked: max_people were tracked already

    # ------------------------------------------------------------------ per tick
    def associate(self, t_s: float, observations: list[Observation]) -> list[Assignment]:
        """Assign this tick's observations to people; returns one :class:`Assignment` per person seen."""
        return self.associate_bodies(t_s, Bodies.from_observations(observations, self.num_joints))

    def associate_bodies(self, t_s: float, bodies: Bodies) -> list[Assignment]:
        """:meth:`associate` on the tick's bodies as arrays (what the server builds)."""
        self._age(t_s)
        people = list(self.active.values())
        person_of_body = self._match_to(people, bodies)
        members: dict[int, list[int]] = {}  # body rows per person id, people in the order of their first body
        leftovers: list[int] = []
        for row, c in enumerate(person_of_body.tolist()):  # a few bodies: a loop beats array calls here
            if c >= 0:
                members.setdefault(people[c].person_id, []).append(row)
            else:
                leftovers.append(row)
        if leftovers:
            group_of_body = _core.group_bodies(bodies.joints_in_world[leftovers], bodies.confidence[leftovers], bodies.camera[leftovers], self.mirror, self.config.gate_mm)
            for g in range(int(group_of_body.max()) + 1):
                if len(self.active) >= self.config.max_people:
                    self.untracked_groups += int(group_of_body.max()) + 1 - g
                    break
                rows = [leftovers[i] for i in np.flatnonzero(group_of_body == g)]
                members[self._new_person(t_s, bodies, rows).person_id] = rows
        cameras, indices = bodies.camera.tolist(), bodies.body.tolist()
        out = []
        for pid, rows in members.items():
            person = self.active[pid]
            if person.hits % SIZE_EVERY_TICKS == 0 or person.size_count < SIZE_EVERY_TICKS:
                self._update_size(person, self._group_size(bodies, rows))
            views = {cameras[r]: indices[r] for r in rows}
            out.append(Assignment(pid, views, confirmed=person.hits >= self.config.confirm_ticks))
        return out

    def observe_fused(self, person_id: int, t_s: float, skeleton_in_world: np.ndarray) -> None:
        """Record the fused skeleton of ``person_id`` (world mm) as its state for the next tick."""
        person = self.active[person_id]
        finite = np.isfinite(skeleton_in_world).all(axis=-1)
        person.skeleton_in_world = np.where(finite[:, None], skeleton_in_world, person.skeleton_in_world)
        person.last_seen_s = max(person.last_seen_s, t_s)
        person.hits += 1

    def expire(self, t_s: float) -> None:
        """Time out the people not seen for ``lost_after_s`` at ``t_s`` (the ticks' time base)
        without a tick: with no frames at all there is no tick to do it, and the people seen last
        would otherwise stay active (and be counted) for as long as the cameras are silent."""
        self._age(t_s)

    # ------------------------------------------------------------------ steps
    def _match_to(self, people: list[Person], bodies: Bodies) -> np.ndarray:
        """int64[N]: per camera, the optimal gated assignment of its bodies to ``people`` — the
        index in ``people`` of each body, -1 for the bodies left over."""
        if not people or not len(bodies):
            return np.full(len(bodies), -1, np.int64)
        skeletons = np.stack([p.skeleton_in_world for p in people])
        cost = _core.distance_matrix_mm(bodies.joints_in_world, bodies.confidence, _positions(skeletons), self.mirror)
        return _core.gated_assignment_per_group(cost, bodies.camera, self.config.gate_mm)

    def _group_size(self, bodies: Bodies, rows: list[int]) -> float:
        """The median size of a person's views (NaN when none has one)."""
        sizes = _core.body_sizes(bodies.joints_in_world[rows], bodies.confidence[rows], self.bones, self.reference_mm)
        finite = [s for s in sizes.tolist() if math.isfinite(s)]
        return statistics.median(finite) if finite else float("nan")  # of a few views: faster than np.median

    def _new_person(self, t_s: float, bodies: Bodies, rows: list[int]) -> Person:
        skeleton = bodies.joints_in_world[rows].mean(axis=0).astype(np.float32)
        pid = self._reidentify(self._group_size(bodies, rows))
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
