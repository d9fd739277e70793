"""The simulated body: skeleton data, forward kinematics, and what each built-in motion does."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import skelfuse as sf
from skelfuse.errors import InputValueError
from skelfuse.sim import motion, scene, skeleton
from skelfuse.sim.skeleton import J

FPS = 30
STAGE = scene.Stage((0.0, 0.0, 0.0), 0.0)


def play(names, seconds=10.0, seed=0, height_mm=1750.0):
    t_s = np.arange(int(seconds * FPS)) / FPS
    ch = motion.sequence_channels(list(names), t_s, np.random.default_rng(seed))
    return scene.play_channels(ch, STAGE, height_mm)


def bone_lengths(pos):
    parents = np.asarray(skeleton.PARENTS)
    return np.linalg.norm(pos[..., 1:, :] - pos[..., parents[1:], :], axis=-1)


def test_joint_order_and_parents_match_the_core_topology():
    assert list(skeleton.JOINT_NAMES) == list(sf.K4ABT_32.names)
    assert list(skeleton.PARENTS) == [int(p) for p in sf.K4ABT_32.parents]


def test_rest_pose_left_is_left_and_mirror_is_an_involution():
    rest, _ = skeleton.forward_kinematics(
        skeleton.rest_offsets_mm(), np.broadcast_to(np.eye(3), (1, 32, 3, 3)), np.eye(3)[None], np.zeros((1, 3))
    )
    x = rest[0, :, 0]
    for i, name in enumerate(skeleton.JOINT_NAMES):
        if name.endswith("_LEFT"):
            assert x[i] < 0, name  # body frame +x is the person's right
        if name.endswith("_RIGHT"):
            assert x[i] > 0, name
    m = skeleton.mirror_index()
    assert np.array_equal(m[m], np.arange(32))
    np.testing.assert_allclose(rest[0, m, 0], -x, atol=1e-9)


@given(st.floats(1200, 2200))
def test_offsets_scale_with_height(height_mm):
    np.testing.assert_allclose(
        skeleton.rest_offsets_mm(height_mm), skeleton.rest_offsets_mm(1750.0) * height_mm / 1750.0, rtol=1e-12
    )


def test_height_out_of_range_is_refused():
    with pytest.raises(InputValueError, match="body height"):
        skeleton.rest_offsets_mm(400.0)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_forward_kinematics_keeps_bone_lengths_under_any_rotation(seed):
    rng = np.random.default_rng(seed)
    t = 3
    angles = rng.uniform(-np.pi, np.pi, size=(3, t, 32))
    local = skeleton.rot_z(angles[0]) @ skeleton.rot_x(angles[1]) @ skeleton.rot_y(angles[2])
    offsets = skeleton.rest_offsets_mm(1700.0)
    pos, glob = skeleton.forward_kinematics(offsets, local, skeleton.rot_y(rng.uniform(0, 6, t)), rng.normal(0, 500, (t, 3)))
    expected = np.linalg.norm(offsets[1:], axis=-1)
    np.testing.assert_allclose(bone_lengths(pos), np.broadcast_to(expected, (t, 31)), rtol=1e-9)
    np.testing.assert_allclose(glob @ np.swapaxes(glob, -1, -2), np.broadcast_to(np.eye(3), glob.shape), atol=1e-9)


@pytest.mark.parametrize("name", motion.motion_names())
def test_every_motion_is_a_plausible_body(name):
    body = play([name], seconds=8.0)
    pos = body.joints_in_world_mm
    assert pos.shape == (240, 32, 3) and np.all(np.isfinite(pos))
    rest = np.linalg.norm(skeleton.rest_offsets_mm()[1:], axis=-1)
    np.testing.assert_allclose(bone_lengths(pos), np.broadcast_to(rest, (240, 31)), rtol=1e-6)
    # feet on the floor (y down: no joint below the floor, the lowest foot touches it)
    assert pos[..., 1].max() <= 1e-6
    feet = pos[:, [J["ANKLE_LEFT"], J["ANKLE_RIGHT"], J["FOOT_LEFT"], J["FOOT_RIGHT"]], 1]
    assert np.all(feet.max(axis=1) > -80)
    # human speeds: no joint faster than 8 m/s between frames
    speed = np.linalg.norm(np.diff(pos, axis=0), axis=-1) * FPS / 1000
    assert speed.max() < 8.0, speed.max()


def test_squat_drops_the_pelvis_and_keeps_the_feet_planted():
    pos = play(["squat"]).joints_in_world_mm
    pelvis_y = pos[:, J["PELVIS"], 1]
    assert pelvis_y.max() - pelvis_y.min() > 350  # real squats in the dual recording: ~480 mm
    ankles = pos[:, [J["ANKLE_LEFT"], J["ANKLE_RIGHT"]]][..., [0, 2]]
    assert np.ptp(ankles, axis=0).max() < 40


def test_arms_go_above_the_head():
    pos = play(["arms"]).joints_in_world_mm
    assert np.any(pos[:, J["WRIST_RIGHT"], 1] < pos[:, J["HEAD"], 1] - 100)
    assert np.any(pos[:, J["WRIST_LEFT"], 1] < pos[:, J["HEAD"], 1] - 100)


def test_reach_crosses_the_midline():
    pos = play(["reach"], seconds=6.0).joints_in_world_mm
    # facing the cameras (+z), the person's right is world −x ... the body frame's +x maps to world −x
    right_side = np.sign(pos[0, J["SHOULDER_RIGHT"], 0] - pos[0, J["PELVIS"], 0])
    rel = (pos[:, J["WRIST_RIGHT"], 0] - pos[:, J["PELVIS"], 0]) * right_side
    assert rel.min() < -150  # the right hand well over on the left side


def test_cross_legs_crosses_the_ankles():
    pos = play(["cross_legs"], seconds=8.0).joints_in_world_mm
    right_side = np.sign(pos[0, J["HIP_RIGHT"], 0] - pos[0, J["HIP_LEFT"], 0])
    gap = (pos[:, J["ANKLE_RIGHT"], 0] - pos[:, J["ANKLE_LEFT"], 0]) * right_side
    assert gap[0] > 100 and gap.min() < 0


def test_hands_behind_back_and_at_the_chest():
    for name, sign in (("hands_behind_back", -1.0), ("hands_chest", 1.0)):
        body = play([name], seconds=7.0)
        pos, frame = body.joints_in_world_mm, body.world_from_body
        mid = int(3.5 * FPS)
        forward = frame[mid, :, 2]
        for wrist in ("WRIST_LEFT", "WRIST_RIGHT"):
            depth = (pos[mid, J[wrist]] - pos[mid, J["SPINE_NAVEL"]]) @ forward
            assert sign * depth > 100, (name, wrist, depth)


def test_turn_faces_away_and_back():
    body = play(["turn"], seconds=9.0)
    forward_z = body.world_from_body[:, 2, 2]  # stage +z points at the cameras
    assert forward_z[0] > 0.95 and forward_z.min() < -0.95 and forward_z[-1] > 0.9


def test_walk_travels_and_turns_both_ways():
    body = play(["walk"], seconds=12.0)
    pelvis = body.joints_in_world_mm[:, J["PELVIS"]]
    assert np.sum(np.linalg.norm(np.diff(pelvis[:, [0, 2]], axis=0), axis=-1)) > 8000
    heading = np.unwrap(np.arctan2(body.world_from_body[:, 0, 2], body.world_from_body[:, 2, 2]))
    turn_rate = np.diff(heading)
    assert turn_rate.max() > 0.01 and turn_rate.min() < -0.01


def test_sequences_blend_without_jumps():
    body = play(["walk", "squat", "hands_chest"], seconds=15.0)
    speed = np.linalg.norm(np.diff(body.joints_in_world_mm, axis=0), axis=-1) * FPS / 1000
    assert speed.max() < 8.0


def test_motions_are_deterministic_per_seed_and_vary_between_seeds():
    a, b, c = play(["squat"], seed=3), play(["squat"], seed=3), play(["squat"], seed=4)
    np.testing.assert_array_equal(a.joints_in_world_mm, b.joints_in_world_mm)
    assert np.abs(a.joints_in_world_mm - c.joints_in_world_mm).max() > 10


def test_unknown_motion_is_refused_with_the_list():
    with pytest.raises(InputValueError, match="unknown; expected one of"):
        play(["moonwalk"])


def test_piecewise_min_jerk_holds_each_target_and_moves_smoothly():
    t_s = np.linspace(0.0, 10.0, 1001)
    starts, lengths = np.array([1.0, 4.0, 7.0]), np.array([1.0, 2.0, 0.5])
    targets = np.array([[0.0], [10.0], [-5.0], [3.0]])
    v = motion.piecewise_min_jerk(t_s, starts, lengths, targets)[:, 0]
    at = lambda s: v[int(round(s * 100))]  # noqa: E731
    assert at(0.5) == 0.0 and at(2.5) == 10.0 and at(6.5) == -5.0 and at(9.0) == 3.0
    assert at(1.5) == pytest.approx(5.0) and at(5.0) == pytest.approx(2.5)
    # no jumps: min-jerk peaks at 1.875 × the mean speed (8 over 0.5 s: 0.30 per 10 ms)
    assert np.abs(np.diff(v)).max() < 0.31


def test_freestyle_stays_in_range_and_reaches_varied_poses():
    t_s = np.arange(60 * FPS) / FPS
    ch = motion.sequence_channels(["freestyle"], t_s, np.random.default_rng(5))
    for name, (lo, hi) in motion.ARM_RANGES_DEG.items():
        for s, _ in motion.SIDES:
            deg = np.degrees(ch[f"{name}_{s}"])
            assert lo - 1e-9 <= deg.min() and deg.max() <= hi + 1e-9, name
            assert np.ptp(deg) > 0.6 * (hi - lo), name  # it explores the range, not one pose
    body = scene.play_channels(ch, STAGE, 1750.0)
    pos, frame = body.joints_in_world_mm, body.world_from_body
    above_head = pos[:, J["WRIST_RIGHT"], 1] < pos[:, J["HEAD"], 1] - 100
    behind = np.einsum("tx,tx->t", pos[:, J["WRIST_LEFT"]] - pos[:, J["SPINE_NAVEL"]], frame[:, :, 2]) < -100
    knee_up = pos[:, J["KNEE_LEFT"], 1] < pos[:, J["HIP_LEFT"], 1] + 150
    pelvis_drop = pos[:, J["PELVIS"], 1].max() - pos[:, J["PELVIS"], 1].min()
    assert above_head.any() and behind.any() and knee_up.any() and pelvis_drop > 200
    heading = np.unwrap(np.arctan2(frame[:, 0, 2], frame[:, 2, 2]))
    assert np.ptp(heading) > np.pi / 2  # it turns
