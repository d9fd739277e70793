"""Golden tests: the association's Rust path (skelfuse._core, used by skelfuse.net.association and
.assignment) against the former NumPy implementation (tests/association_reference.py), piece by
piece on random inputs and as a whole tracker on simulated scenes.

Tolerances: distances and sizes are float64 in both; they differ only in summation order (NumPy
sums the 32 joints pairwise, the core in sequence), a relative 1e-12 is ~50 times that rounding.
Assignments must be the same pairs: with continuous random costs optimal matchings are unique.
"""

from __future__ import annotations

import association_reference as ref
import numpy as np
import pytest

import skelfuse as sf
from skelfuse import _core
from skelfuse.net.association import Observation, PersonTracker, body_sizes, distance_matrix_mm, mirror_permutation

RTOL = 1e-12
MIRROR = mirror_permutation(sf.K4ABT_32)
BONES = np.asarray(sf.K4ABT_32.bones, np.int64)
REFERENCE_MM = np.asarray(sf.K4ABT_32.reference_bone_lengths_mm, np.float64)


def random_bodies(rng: np.random.Generator, n: int, j: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """float32[n,j,3] mm around a few centres, uint8[n,j] levels with some all-NONE bodies."""
    centres = rng.normal(0, 1500, (n, 1, 3))
    joints = (centres + rng.normal(0, 300, (n, j, 3))).astype(np.float32)
    confidence = rng.integers(0, 4, (n, j)).astype(np.uint8)
    confidence[rng.random(n) < 0.2] = 0
    return joints, confidence


@pytest.mark.parametrize("seed", range(20))
def test_distance_matrix_equals_numpy(seed):
    rng = np.random.default_rng(seed)
    joints, confidence = random_bodies(rng, int(rng.integers(0, 12)))
    skeletons, _ = random_bodies(rng, int(rng.integers(1, 5)))
    for mirror in (None, MIRROR):
        got = distance_matrix_mm(joints, confidence, skeletons, mirror)
        want = ref.distance_matrix_mm(joints, confidence, skeletons, mirror)
        assert got.shape == want.shape and got.dtype == np.float64
        np.testing.assert_allclose(got, want, rtol=RTOL)


@pytest.mark.parametrize("seed", range(20))
def test_body_sizes_equal_numpy(seed):
    rng = np.random.default_rng(seed)
    joints, confidence = random_bodies(rng, int(rng.integers(0, 12)))
    confidence[: len(confidence) // 2] = rng.integers(2, 4, (len(confidence) // 2, 32))  # most bones measured
    got = body_sizes(joints, confidence, BONES, REFERENCE_MM)
    want = ref.body_sizes(joints, confidence, BONES, REFERENCE_MM)
    np.testing.assert_allclose(got, want, rtol=RTOL)  # NaN where too few bones, in both


@pytest.mark.parametrize("seed", range(40))
def test_assignments_equal_numpy(seed):
    rng = np.random.default_rng(seed)
    cost = rng.uniform(0, 1000, (int(rng.integers(0, 8)), int(rng.integers(0, 8))))
    if cost.size:
        cost[rng.random(cost.shape) < 0.2] = np.inf
    gate = float(rng.uniform(100, 900))
    for got, want in [
        (_core.gated_assignment(cost, gate), ref.gated_assignment(cost, gate)),
        (_core.linear_sum_assignment(np.where(np.isfinite(cost), cost, 5000.0)), ref.linear_sum_assignment(np.where(np.isfinite(cost), cost, 5000.0))),
    ]:
        assert got[0].tolist() == want[0].tolist() and got[1].tolist() == want[1].tolist()


def reference_observations(joints, confidence, cameras) -> list[ref.Observation]:
    body_in_camera = [int(np.sum(cameras[:i] == c)) for i, c in enumerate(cameras)]
    return [ref.Observation(int(c), b, joints[i], confidence[i]) for i, (c, b) in enumerate(zip(cameras, body_in_camera))]


@pytest.mark.parametrize("seed", range(20))
def test_grouping_equals_numpy(seed):
    """Views of a few people from several cameras (jittered copies) plus strays, grouped the same way."""
    rng = np.random.default_rng(seed)
    people, _ = random_bodies(rng, int(rng.integers(1, 4)))
    cameras, joints = [], []
    for k in range(int(rng.integers(1, 5))):
        for p in rng.permutation(len(people))[: int(rng.integers(0, len(people) + 1))]:
            cameras.append(k)
            joints.append(people[p] + rng.normal(0, 120, people[p].shape).astype(np.float32))
    if not cameras:
        return
    joints = np.stack(joints).astype(np.float32)
    confidence = rng.integers(0, 4, joints.shape[:2]).astype(np.uint8)
    cameras = np.asarray(cameras, np.int64)
    want = np.empty(len(cameras), np.int64)
    observations = reference_observations(joints, confidence, cameras)
    groups = ref.PersonTracker(sf.K4ABT_32)._group(observations)
    rows = {id(o): i for i, o in enumerate(observations)}
    for g, group in enumerate(groups):
        for o in group:
            want[rows[id(o)]] = g
    got = _core.group_bodies(joints, confidence, cameras, MIRROR, 400.0)
    assert got.tolist() == want.tolist()


# ----------------------------------------------------------------------------- the whole tracker
@pytest.fixture(scope="module")
def scene():
    from skelfuse.net.sources import SimScene

    return SimScene("paper3", people=3, seconds=8)


def tick_observations(scene, n: int, rng: np.random.Generator, present: set[int]) -> list[tuple[int, int, np.ndarray, np.ndarray]]:
    """(camera, body, joints_in_world, confidence) of frame n, people outside ``present`` left out,
    each view dropped with probability 0.1."""
    out = []
    for k in range(scene.rig.num_cameras):
        frame = scene.camera_frame(k, n)
        if frame is None:
            continue
        _, ids, pos, conf = frame
        world = sf.transform_points(scene.rig.world_from_camera[k], pos)
        out += [(k, b, world[b], conf[b]) for b in range(len(ids)) if ids[b] in present and rng.random() > 0.1]
    return out


def test_tracker_equals_the_numpy_tracker(scene):
    """Tick by tick the same people, ids, views and confirmation, through people leaving, coming
    back (re-identification) and dropped views."""
    new, old = PersonTracker(sf.K4ABT_32), ref.PersonTracker(sf.K4ABT_32)
    rng = np.random.default_rng(7)
    everyone = set(range(1, 4))
    phases = [(range(1000, 1040), everyone), (range(1040, 1100), {1, 3}), (range(1100, 1160), everyone), (range(1160, 1200), {2})]
    for frames, present in phases:
        for n in frames:
            views = tick_observations(scene, n, rng, present)
            got = new.associate(n / 30, [Observation(*v) for v in views])
            want = old.associate(n / 30, [ref.Observation(*v) for v in views])
            assert [(a.person_id, a.views, a.confirmed) for a in got] == [(a.person_id, a.views, a.confirmed) for a in want]
            for a in got:
                skeleton = np.mean([j for k, b, j, _ in views if a.views.get(k) == b], axis=0).astype(np.float32)
                new.observe_fused(a.person_id, n / 30, skeleton)
                old.observe_fused(a.person_id, n / 30, skeleton)
            assert new.active.keys() == old.active.keys() and new.lost.keys() == old.lost.keys()
            for pid, person in new.active.items():
                assert person.size == pytest.approx(old.active[pid].size, rel=RTOL, nan_ok=True)
    assert new.reidentified == old.reidentified >= 1
