"""Tests of the training sets: targets, the consensus, the occlusion augmentation and the split."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import skelfuse as sf
from skelfuse.training import OcclusionAugment, consensus_targets, from_session, occlude, split_session
from skelfuse.training.augment import limb_roots, random_rotations, subtrees
from skelfuse.training.trainer import root_fusion_of

PARENTS = np.asarray(sf.K4ABT_32.parents)


@pytest.fixture(scope="module")
def session():
    return sf.sim.simulate("paper3", "arms", seconds=3, seed=8)


def test_truth_targets_are_the_normalised_truth_and_features_the_rust_ones(session):
    data = from_session(session, "truth")
    ref = np.asarray(sf.K4ABT_32.reference_bone_lengths_mm)
    np.testing.assert_allclose(data.targets, sf.normalize(session.truth, ref).reshape(len(session), -1), atol=1e-4)
    np.testing.assert_array_equal(data.features, sf.mlp_features(session.rig, session.positions, session.confidence))
    assert data.mask.min() == 1.0 and data.camera_ids == [0, 1, 2]


def test_truth_hung_from_the_fused_root_rebuilds_to_the_truth_at_that_root(session):
    """With a root fusion the truth hangs from the root the fuser fuses: rebuilt at that root with
    the truth's own bone lengths, every joint lands within the root's own error of the truth (along
    the bones leaving the root) and far nearer than the truth normalised from its own root; and the
    world offsets are the Rust ones."""
    offset = {"output_offset": "world_robust_v1", "level_weights": [0.0, 0.25, 0.6, 1.0], "inlier_distance_mm": 50.0, "iterations": 4}
    root_fusion = root_fusion_of(offset)
    assert root_fusion == {"method": "robust", "weights": (0.0, 0.25, 0.6, 1.0), "inlier_distance_mm": 50.0, "iterations": 4}
    data = from_session(session, "truth", root_fusion=root_fusion, world_offset=offset)
    plain = from_session(session, "truth")
    fused = sf.Fuser(session.rig, **root_fusion).fuse_batch(session.positions, session.confidence)
    root = sf.K4ABT_32.root
    lengths = np.linalg.norm(session.truth - session.truth[:, PARENTS.clip(0)], axis=-1).astype(np.float32)

    def error_at_fused_root(targets):
        rebuilt = np.stack([sf.denormalize(y, length, r) for y, length, r in zip(targets.reshape(-1, 32, 3), lengths, fused[:, root])])
        return np.linalg.norm(np.delete(rebuilt - session.truth, root, axis=1), axis=-1)

    root_error = np.linalg.norm(fused[:, root] - session.truth[:, root], axis=-1)
    assert root_error.max() > 1.0  # the fused root is not the true one
    hung, from_true_root = error_at_fused_root(data.targets), error_at_fused_root(plain.targets)
    assert (hung <= root_error[:, None] + 0.05).all()
    # what is left is the root error's component along the bone leaving the root: for an error of
    # random direction half its length on average (from the true root it is all of it)
    assert hung.mean() < 0.6 * from_true_root.mean()
    np.testing.assert_array_equal(
        data.world_offsets,
        sf._core.world_offset(session.rig, session.positions, session.confidence, "world_robust_v1", offset["level_weights"]),
    )
    # The other offsets: the level mean places its root with its own weights, the others with `confidence`'s.
    assert root_fusion_of({"output_offset": "world_level_mean_v1", "level_weights": [0, 0.05, 1, 1]}) == {"method": "confidence", "weights": (0.0, 0.05, 1.0, 1.0)}
    assert root_fusion_of({"output_offset": "views_level_mean_v1", "level_weights": [0, 0.05, 1, 1]})["weights"] == (0.0, 0.25, 0.6, 1.0)
    assert root_fusion_of(None)["method"] == "confidence"


def test_mean_targets_are_the_mean_fusers_output_and_masked_where_nobody_sees(session):
    s = session.slice(0, 20)
    s.confidence = s.confidence.copy()
    s.confidence[:, :, [9, 16]] = 0  # both hand tips NONE in every view (mirrored views swap left and right)
    data = from_session(s, "mean")
    _, level, norm = sf.Fuser(s.rig, "mean").fuse_batch(s.positions, s.confidence, with_confidence=True)
    assert (data.mask.reshape(-1, 32, 3)[:, 9] == 0).all() and (data.mask.reshape(-1, 32, 3)[:, 8] == 1).all()
    np.testing.assert_allclose(data.targets.reshape(-1, 32, 3)[:, 8], norm[:, 8], atol=1e-4)


def test_consensus_keeps_agreeing_views_and_drops_disagreement(session):
    s = session.slice(0, 10)
    s.confidence = np.full_like(s.confidence, 2)
    world = np.stack([sf.evaluation.single_view(s, k) for k in range(3)], axis=1)
    # Every camera sees exactly the truth: the consensus is the normalised truth.
    s.positions = np.stack(
        [sf.transform_points(np.linalg.inv(s.rig.world_from_camera[k]), s.truth) for k in range(3)], axis=1
    )
    target = consensus_targets(s, sf.K4ABT_32)
    np.testing.assert_allclose(
        target, sf.normalize(s.truth, np.asarray(sf.K4ABT_32.reference_bone_lengths_mm)), atol=0.05
    )
    # One camera's left elbow 300 mm off: the elbow and the joints below it (their normalised positions
    # hang from it) lose the consensus; the right arm keeps it.
    bad = s.positions.copy()
    bad[:, 1, 6] += 300.0
    s.positions = bad
    target = consensus_targets(s, sf.K4ABT_32)
    assert np.isnan(target[:, 6:10]).all() and np.isfinite(target[:, 13:17]).all()
    del world


def test_occlusion_hides_views_and_limbs_like_the_tracker(session):
    rng = np.random.default_rng(0)
    pos0, conf0 = session.positions.copy(), session.confidence.copy()
    pos, conf = occlude(
        session.positions, session.confidence, sf.K4ABT_32, OcclusionAugment(view_drop_prob=0.2, limb_prob=0.8), rng
    )
    np.testing.assert_array_equal(session.positions, pos0)  # inputs untouched
    np.testing.assert_array_equal(session.confidence, conf0)
    assert (conf <= conf0).all()  # occlusion only lowers levels
    dropped = (conf == 0).all(axis=2) & ~(conf0 == 0).all(axis=2)
    assert 0.1 < dropped.mean() < 0.3 and np.isnan(pos[dropped]).all()
    lowered = (conf == 1) & (conf0 == 2)
    assert lowered.mean() > 0.05
    # A predicted limb keeps its bone lengths (rigid rotation about the parent, plus ~10 mm jitter).
    kept = (conf > 0) & (conf[..., PARENTS.clip(0)] > 0)
    kept[..., 0] = False
    bone = lambda p: np.linalg.norm(p - p[..., PARENTS.clip(0), :], axis=-1)  # noqa: E731
    diff = np.abs(bone(pos) - bone(pos0))[kept & lowered]
    assert np.median(diff) < 25.0


def test_subtrees_and_limb_roots():
    below = subtrees(PARENTS)
    names = list(sf.K4ABT_32.names)
    elbow = names.index("ELBOW_LEFT")
    assert {names[j] for j in np.nonzero(below[elbow])[0]} == {
        "ELBOW_LEFT",
        "WRIST_LEFT",
        "HAND_LEFT",
        "HANDTIP_LEFT",
        "THUMB_LEFT",
    }
    assert below[0].all()  # everything hangs below the pelvis
    assert {names[r] for r in limb_roots(sf.K4ABT_32)} >= {"KNEE_RIGHT", "HEAD", "WRIST_LEFT"}


@settings(max_examples=20, deadline=None)
@given(st.integers(1, 50), st.floats(0.0, 1.0), st.integers(0, 10_000))
def test_random_rotations_are_rotations(count, angle, seed):
    r = random_rotations(np.random.default_rng(seed), count, angle)
    np.testing.assert_allclose(r @ r.transpose(0, 2, 1), np.broadcast_to(np.eye(3), r.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-9)


def test_augmented_copies_and_split(session):
    train, val = split_session(session, 0.25)
    assert len(train) + len(val) == len(session) and len(val) == round(0.25 * len(session))
    np.testing.assert_array_equal(val.positions[0], session.positions[len(train)])
    data = from_session(train, "truth", augment=OcclusionAugment(), copies=2, rng=np.random.default_rng(1))
    assert len(data) == 3 * len(train)
    n = len(train)
    np.testing.assert_array_equal(data.targets[:n], data.targets[n : 2 * n])  # targets are never occluded
    assert not np.array_equal(data.features[:n], data.features[n : 2 * n])
    with pytest.raises(sf.InputValueError, match="val_fraction"):
        split_session(session.slice(0, 2), 0.01)


def test_bad_augmentation_settings_are_refused(session):
    with pytest.raises(sf.InputValueError, match="limb_prob"):
        occlude(
            session.positions,
            session.confidence,
            sf.K4ABT_32,
            OcclusionAugment(limb_prob=1.5),
            np.random.default_rng(0),
        )
    no_rig = session.slice(0, 5)
    no_rig.rig = None
    with pytest.raises(sf.InputValueError, match="no rig"):
        from_session(no_rig)


def test_repose_turns_truth_and_every_view_alike(session):
    from skelfuse.training.repose import PoseAugment, repose

    moved = repose(session, PoseAugment(limb_prob=1.0, angle_deg=40), np.random.default_rng(3))
    ref = np.asarray(sf.K4ABT_32.reference_bone_lengths_mm)
    bone = lambda p: np.linalg.norm(p[..., 1:, :] - p[..., PARENTS[1:], :], axis=-1)  # noqa: E731
    np.testing.assert_allclose(bone(moved.truth), bone(session.truth), atol=1e-2)  # rigid turns keep bones
    assert np.abs(moved.truth - session.truth).max() > 50.0
    # Each view moved the way the truth did: its error against the (new) truth is what it was.
    before = [
        np.nanmean(np.linalg.norm(sf.evaluation.single_view(session, k) - session.truth, axis=-1)) for k in range(3)
    ]
    after = [np.nanmean(np.linalg.norm(sf.evaluation.single_view(moved, k) - moved.truth, axis=-1)) for k in range(3)]
    np.testing.assert_allclose(after, before, rtol=0.25)
    np.testing.assert_array_equal(moved.confidence, session.confidence)
    del ref


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 10_000))
def test_rotations_between_take_a_onto_b(seed):
    from skelfuse.training.augment import rotations_between

    a = np.random.default_rng(seed).normal(size=(8, 3))
    b = np.array([0.0, 1.0, 0.0])
    r = rotations_between(a, b)
    np.testing.assert_allclose(
        np.einsum("nab,nb->na", r, a / np.linalg.norm(a, axis=1, keepdims=True)), np.tile(b, (8, 1)), atol=1e-9
    )
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-9)


def test_sessions_of_different_topologies_are_refused_with_what_differs():
    from skelfuse.training.datasets import Dataset

    def part(topology, k=2):
        n, m = k * topology.num_joints * 4, topology.num_joints * 3
        return Dataset(np.zeros((3, n), np.float32), np.zeros((3, m), np.float32), np.ones((3, m), np.float32), [0, 1], topology,
                       np.asarray(topology.reference_bone_lengths_mm, np.float32))

    assert len(Dataset.concatenate([part(sf.K4ABT_32), part(sf.K4ABT_32)])) == 6
    with pytest.raises(sf.InputValueError, match=r"session 1: topology kinect_v2_25 \(25 joints\) differs from session 0's k4abt_32 \(32\)"):
        Dataset.concatenate([part(sf.K4ABT_32), part(sf.KINECT_V2_25)])
