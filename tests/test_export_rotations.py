"""Joint rotations: exact on rigid motions of the rest pose, continuous on a simulated turning session,
K4ABT axes right-handed and consistent with the real recordings' orientations."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import skelfuse as sf
from skelfuse.export import humanoid
from skelfuse.export._quat import matrix_from_quat, quat_from_matrix, rotation_angle_deg
from skelfuse.export.rotations import BodyAxes, RotationSolver, estimate_up, fill_missing, rest_pose, solve_rotations

TOPOLOGY = sf.K4ABT_32
NAMES = list(TOPOLOGY.names)
Y_DOWN = BodyAxes.make(up=[0, -1, 0], forward=[0, 0, -1])
#: Joints on bones of 200 mm or more (torso, upper arms, forearms, thighs, shins, feet): their
#: rotations must never jump between frames by more than LONG_BONE_JUMP_DEG at 30 fps. The hands'
#: short bones (~100 mm) carry the simulated tracker's ~20 mm jitter as real 30-40° swings.
LONG_BONES = [
    "PELVIS",
    "SPINE_NAVEL",
    "SPINE_CHEST",
    "NECK",
    "HEAD",
    "SHOULDER_LEFT",
    "SHOULDER_RIGHT",
    "ELBOW_LEFT",
    "ELBOW_RIGHT",
    "HIP_LEFT",
    "HIP_RIGHT",
    "KNEE_LEFT",
    "KNEE_RIGHT",
    "ANKLE_LEFT",
    "ANKLE_RIGHT",
]
LONG_BONE_JUMP_DEG = 45.0


@pytest.fixture(scope="module")
def turning():
    session = sf.sim.simulate("paper3", "turn", seconds=4.0, fps=30, seed=1)
    fused = sf.Fuser(session.rig, "robust").fuse_batch(session.positions, session.confidence)
    return session, fused


def test_k4abt_axes_are_right_handed_rotations():
    for name, axes in humanoid.K4ABT_AXES.items():
        assert np.allclose(axes.T @ axes, np.eye(3)), name
        assert np.isclose(np.linalg.det(axes), 1.0), name
    assert set(humanoid.K4ABT_AXES) == set(NAMES)


def test_quaternion_round_trip():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    assert np.allclose(quat_from_matrix(matrix_from_quat(q)), q, atol=1e-12)


def _random_rotation(seed: int) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=4)
    return matrix_from_quat(q / np.linalg.norm(q))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(-3000, 3000), st.floats(-3000, 3000))
def test_rigidly_moved_rest_pose_gives_that_rotation_everywhere(seed, x_mm, z_mm):
    """A T-pose turned by R and moved: every joint's rest-relative rotation is R (swing and twist)."""
    rotation = _random_rotation(seed)
    pose = rest_pose(TOPOLOGY, Y_DOWN) @ rotation.T + np.array([x_mm, -900.0, z_mm])
    g = RotationSolver(TOPOLOGY, Y_DOWN).solve_frame(pose)
    assert np.max(rotation_angle_deg(g, np.broadcast_to(rotation, g.shape))) < 1e-4


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_each_joint_rotation_carries_its_rest_bone_onto_the_bone(seed):
    """Swing: G[j] maps the rest direction of joint j's own bone onto the current bone exactly."""
    rng = np.random.default_rng(seed)
    pose = rest_pose(TOPOLOGY, Y_DOWN) + rng.normal(scale=40.0, size=(len(NAMES), 3))
    solver = RotationSolver(TOPOLOGY, Y_DOWN)
    g = solver.solve_frame(pose)
    for j, seg in enumerate(solver.segment):
        if seg is None:
            continue
        bone = pose[seg[1]] - pose[seg[0]]
        assert np.allclose(g[j] @ solver.rest_direction[j], bone / np.linalg.norm(bone), atol=1e-9), NAMES[j]


def test_rotations_continuous_over_a_turning_session(turning):
    session, fused = turning
    rotations = solve_rotations(fused, TOPOLOGY, rig=session.rig)
    g = rotations.rest_relative
    jumps = rotation_angle_deg(g[1:], g[:-1])  # [T-1, J] degrees between consecutive frames
    long = [NAMES.index(n) for n in LONG_BONES]
    assert jumps[:, long].max() < LONG_BONE_JUMP_DEG, dict(zip(LONG_BONES, jumps[:, long].max(0).round(1)))
    q = rotations.k4abt_quaternions()
    assert np.all(np.sum(q[1:] * q[:-1], axis=-1) > 0), "quaternions changed hemisphere between frames"
    truth = solve_rotations(session.truth, TOPOLOGY, rotations.axes)
    # On the noiseless truth nothing jumps at all (the person turns at most ~150°/s).
    assert rotation_angle_deg(truth.rest_relative[1:], truth.rest_relative[:-1]).max() < 10.0
    # The body's facing follows the truth: the pelvis rotation is within 20° of the truth's (median).
    pelvis = NAMES.index("PELVIS")
    assert np.median(rotation_angle_deg(g[:, pelvis], truth.rest_relative[:, pelvis])) < 20.0


def test_twist_holds_the_previous_frame_when_the_reference_degenerates():
    """A straight arm has no bend plane: its upper-arm twist keeps the last bent frame's."""
    solver = RotationSolver(TOPOLOGY, Y_DOWN)
    pose = rest_pose(TOPOLOGY, Y_DOWN)
    e, w = NAMES.index("ELBOW_LEFT"), NAMES.index("WRIST_LEFT")
    bent = pose.copy()
    forearm = np.linalg.norm(pose[w] - pose[e])
    bent[w : w + 4] += pose[e] + np.array([0, 0, -forearm]) - pose[w]  # forearm forward, hand follows
    g_bent = solver.solve_frame(bent)
    g_straight = solver.solve_frame(pose)
    s = NAMES.index("SHOULDER_LEFT")
    assert rotation_angle_deg(g_bent[s], g_straight[s]) < 1e-6


def test_fill_missing_carries_offsets_from_the_parent():
    pose = rest_pose(TOPOLOGY, Y_DOWN)
    seq = np.stack([pose, pose + [10, 0, 0], pose + [20, 0, 0]]).astype(np.float32)
    seq[1, NAMES.index("HAND_LEFT")] = np.nan
    seq[:, NAMES.index("EAR_RIGHT")] = np.nan
    filled = fill_missing(seq, TOPOLOGY)
    assert np.all(np.isfinite(filled))
    assert np.allclose(filled[1, NAMES.index("HAND_LEFT")], pose[NAMES.index("HAND_LEFT")] + [10, 0, 0], atol=1e-3)
    assert np.allclose(filled[:, NAMES.index("EAR_RIGHT")], filled[:, NAMES.index("HEAD")])


def test_estimate_up_snaps_y_down_and_z_up_worlds():
    pose = rest_pose(TOPOLOGY, Y_DOWN)[None]
    assert np.allclose(estimate_up(pose, TOPOLOGY), [0, -1, 0])
    z_up = pose @ np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]]).T  # y-down → z-up
    assert np.allclose(estimate_up(z_up, TOPOLOGY), [0, 0, 1])


def test_bad_input_is_refused():
    solver = RotationSolver(TOPOLOGY, Y_DOWN)
    with pytest.raises(sf.ShapeError, match=r"\(32, 3\)"):
        solver.solve_frame(np.zeros((31, 3)))
    with pytest.raises(sf.InputValueError, match="finite"):
        solver.solve_frame(np.full((32, 3), np.nan))
    with pytest.raises(sf.InputValueError, match="parallel"):
        BodyAxes.make([0, 1, 0], [0, 2, 0])


def test_k4abt_orientations_match_the_real_recording(shared_data):
    """Golden: the SDK's own joint orientations (real dual recording) agree with the K4ABT-convention
    frames we compute from the same skeleton's positions, within 20° (median) on the torso, arms and
    legs. (Hands, ankles, feet and face are looser: the SDK's hand twist is noisy and its ankle
    frame leans ~30° towards the foot; they are not checked.)"""
    folder = shared_data("azure_kinect_dual_bodytracking_csv", "bjarne_trial", "01_master")
    recording = sf.io.read_k4abt_csv(folder / "positions_3d.csv")
    if recording.orientations is None:
        pytest.skip("the recording reader gives no orientations")
    positions = recording.positions.reshape(-1, 32, 3)[:300]
    sdk = recording.orientations.reshape(-1, 32, 4)[:300]
    ok = np.all(np.isfinite(positions), axis=(1, 2)) & np.all(np.isfinite(sdk), axis=(1, 2))
    positions, sdk = positions[ok], sdk[ok]
    axes = BodyAxes.estimate(positions, TOPOLOGY)
    ours = solve_rotations(positions, TOPOLOGY, axes).k4abt_matrices()
    theirs = matrix_from_quat(sdk)
    checked = ["PELVIS", "SPINE_NAVEL", "SPINE_CHEST", "NECK", "HIP_LEFT", "HIP_RIGHT", "KNEE_LEFT", "KNEE_RIGHT"]
    checked += [f"{j}_{side}" for j in ("CLAVICLE", "SHOULDER", "ELBOW") for side in ("LEFT", "RIGHT")]
    for name in checked:
        j = NAMES.index(name)
        angle = np.median(rotation_angle_deg(ours[:, j], theirs[:, j]))
        assert angle < 20.0, f"{name}: median {angle:.1f}° from the SDK's orientation"


def test_fused_sdk_orientations_steer_the_twist(shared_data):
    """Given the SDK's orientations (fused from one camera here), the forearm's twist follows them:
    the elbow and wrist frames come closer to the SDK's than from positions alone."""
    from skelfuse.export import fuse_orientations

    folder = shared_data("azure_kinect_dual_bodytracking_csv", "bjarne_trial", "01_master")
    recording = sf.io.read_k4abt_csv(folder / "positions_3d.csv")
    positions = recording.positions.reshape(-1, 32, 3)[:300]
    sdk = recording.orientations.reshape(-1, 32, 4)[:300]
    confidence = recording.confidence.reshape(-1, 32)[:300]
    ok = np.all(np.isfinite(positions), axis=(1, 2)) & np.all(np.isfinite(sdk), axis=(1, 2))
    positions, sdk, confidence = positions[ok], sdk[ok], confidence[ok]
    fused, mask = fuse_orientations(sdk[:, None], confidence[:, None], np.eye(4)[None])
    assert np.median(rotation_angle_deg(fused[mask], matrix_from_quat(sdk)[mask])) < 1e-6  # one view: itself
    axes = BodyAxes.estimate(positions, TOPOLOGY)
    plain = solve_rotations(positions, TOPOLOGY, axes).k4abt_matrices()
    steered = solve_rotations(
        positions, TOPOLOGY, axes, orientations_world=fused, orientation_mask=mask
    ).k4abt_matrices()
    theirs = matrix_from_quat(sdk)
    for name in ("ELBOW_LEFT", "ELBOW_RIGHT", "WRIST_LEFT", "WRIST_RIGHT"):
        j = NAMES.index(name)
        before = np.median(rotation_angle_deg(plain[:, j], theirs[:, j]))
        after = np.median(rotation_angle_deg(steered[:, j], theirs[:, j]))
        assert after < before and after < 25.0, f"{name}: {before:.1f}° → {after:.1f}°"
