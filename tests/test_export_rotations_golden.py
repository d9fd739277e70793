"""Golden: the Rust core's rotation solver (``skelfuse_core::rotations`` behind
``skelfuse.export.rotations.RotationSolver``) reproduces the former NumPy solver
(tests/rotations_reference.py) on simulated, fused sessions — several motions, with fused K4ABT
orientations and without, with missing joints — and on random sequences; plus the properties the
outputs rely on (unit quaternions, no sign flip between frames, swing exact) and the checks at the
extension's boundary.

Tolerance: :data:`TOLERANCE` on every rotation-matrix entry and quaternion component. The two
implementations do the same float64 operations in a different order (nalgebra vs NumPy), so they
agree to rounding: the largest difference measured over these tests is ~1e-14.
"""

from __future__ import annotations

import numpy as np
import pytest
import rotations_reference as ref
from hypothesis import given, settings
from hypothesis import strategies as st

import skelfuse as sf
from skelfuse import _core
from skelfuse.export import humanoid
from skelfuse.export._quat import continuous, matrix_from_quat, quat_from_matrix
from skelfuse.export.rotations import (
    BodyAxes,
    RotationSolver,
    fill_missing,
    fuse_orientations,
    k4abt_frames,
    rest_pose,
    solve_rotations,
)

#: Largest allowed difference between core and reference, per matrix entry / quaternion component.
TOLERANCE = 1e-9
TOPOLOGY = sf.K4ABT_32
NAMES = list(TOPOLOGY.names)
Y_DOWN = BodyAxes.make(up=[0, -1, 0], forward=[0, 0, -1])
MOTIONS = ["walk", "turn", "squat", "reach", "arms", "cross_legs"]


def quaternion_difference(a: np.ndarray, b: np.ndarray) -> float:
    """Largest component difference of two quaternion arrays, q and -q being the same rotation."""
    return float(np.minimum(np.abs(a - b).max(-1), np.abs(a + b).max(-1)).max())


def assert_matches(core: np.ndarray, reference: np.ndarray, topology=TOPOLOGY, axes=None) -> None:
    assert core.shape == reference.shape and core.dtype == np.float64
    assert np.abs(core - reference).max() <= TOLERANCE, np.abs(core - reference).max()
    q_core, q_ref = quat_from_matrix(core), ref.quat_from_matrix(reference)
    assert quaternion_difference(q_core, q_ref) <= TOLERANCE
    if axes is not None and topology is TOPOLOGY:
        k_core = continuous(quat_from_matrix(k4abt_frames(core, topology, axes)))
        k_ref = ref.continuous(ref.quat_from_matrix(k4abt_frames(reference, topology, axes)))
        assert np.abs(k_core - k_ref).max() <= TOLERANCE


def knock_out(fused: np.ndarray, seed: int) -> np.ndarray:
    """Fused positions with joints missing (NaN): random single frames, spans of a hand and a foot,
    and one joint never seen at all."""
    rng = np.random.default_rng(seed)
    out = fused.copy()
    t, j = out.shape[:2]
    out[rng.random((t, j)) < 0.05] = np.nan
    out[t // 4 : t // 2, NAMES.index("HAND_LEFT")] = np.nan
    out[t // 3 :, NAMES.index("FOOT_RIGHT")] = np.nan
    out[:, NAMES.index("EAR_LEFT")] = np.nan
    return out


def camera_orientations(session, truth_frames: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """What K4ABT would report: per camera float32[T,K,J,4] quaternions in the camera's frame (the
    truth's K4ABT frames with ~5° of noise per view, one view mirrored — turned 180° — for a third
    of the frames) and a confidence uint8[T,K,J] with some joints below MEDIUM."""
    rng = np.random.default_rng(seed)
    t, j = truth_frames.shape[:2]
    k = session.rig.num_cameras
    camera_from_world = np.transpose(np.asarray(session.rig.world_from_camera)[:, :3, :3], (0, 2, 1))
    noise = rng.normal(scale=0.045, size=(t, k, j, 3))  # rotation vectors, ~2.6° per axis
    angle = np.linalg.norm(noise, axis=-1, keepdims=True)
    q_noise = np.concatenate([np.cos(angle / 2), np.sin(angle / 2) * noise / angle], axis=-1)
    in_world = np.einsum("tkjab,tjbc->tkjac", matrix_from_quat(q_noise), truth_frames)
    flip = matrix_from_quat(np.array([0.0, 0.0, 0.0, 1.0]))  # 180° about z
    in_world[: t // 3, k - 1] = flip @ in_world[: t // 3, k - 1]
    in_camera = np.einsum("kab,tkjbc->tkjac", camera_from_world, in_world)
    confidence = np.where(rng.random((t, k, j)) < 0.8, 2, 1).astype(np.uint8)
    return ref.quat_from_matrix(in_camera).astype(np.float32), confidence


@pytest.fixture(scope="module", params=MOTIONS)
def fused_session(request):
    motion = request.param
    seed = MOTIONS.index(motion)
    session = sf.sim.simulate("paper3", motion, seconds=3.0, fps=30, seed=seed)
    fused = sf.Fuser(session.rig, "robust").fuse_batch(session.positions, session.confidence)
    return session, knock_out(fused, seed), seed


def test_core_reproduces_the_reference_on_fused_sessions(fused_session):
    session, fused, _ = fused_session
    assert np.isnan(fused).any()
    rotations = solve_rotations(fused, TOPOLOGY, rig=session.rig)
    reference = ref.solve_sequence(fused, TOPOLOGY, rotations.axes)
    assert_matches(rotations.rest_relative, reference, axes=rotations.axes)


def test_core_reproduces_the_reference_with_fused_orientations(fused_session):
    session, fused, seed = fused_session
    axes = BodyAxes.estimate(fill_missing(fused, TOPOLOGY), TOPOLOGY, session.rig)
    truth = k4abt_frames(ref.solve_sequence(session.truth, TOPOLOGY, axes), TOPOLOGY, axes)
    quats, confidence = camera_orientations(session, truth, seed)
    frames, mask = fuse_orientations(quats, confidence, session.rig.world_from_camera)
    assert mask.any() and not mask.all()
    rotations = solve_rotations(fused, TOPOLOGY, axes, orientations_world=frames, orientation_mask=mask)
    reference = ref.solve_sequence(fused, TOPOLOGY, axes, frames, mask)
    assert_matches(rotations.rest_relative, reference, axes=axes)
    # The orientations did change the answer (they are not silently ignored).
    plain = solve_rotations(fused, TOPOLOGY, axes).rest_relative
    assert np.abs(plain - rotations.rest_relative).max() > 0.1


def test_frame_by_frame_with_a_reset_matches_the_reference(fused_session):
    """The live path: one solve_frame per tick on held positions, the track lost (reset) half way."""
    session, fused, _ = fused_session
    filled = fill_missing(fused, TOPOLOGY).astype(np.float64)
    axes = BodyAxes.estimate(filled, TOPOLOGY, session.rig)
    core, reference = RotationSolver(TOPOLOGY, axes), ref.ReferenceRotationSolver(TOPOLOGY, axes)
    for t, frame in enumerate(filled):
        if t == len(filled) // 2:
            core.reset()
            reference.reset()
        g_core, g_ref = core.solve_frame(frame), reference.solve_frame(frame)
        assert np.abs(g_core - g_ref).max() <= TOLERANCE, t


def _random_sequence(seed: int, topology, axes: BodyAxes, frames: int) -> np.ndarray:
    """float64[T,J,3]: the rest pose turning smoothly about a random axis, joints jittered by 30 mm,
    the left forearm bending and straightening (so the upper arm's bend plane comes and goes)."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    speed = rng.uniform(0.02, 0.15)  # rad per frame
    base = rest_pose(topology, axes)
    names = humanoid.canonical_names(topology)
    out = np.empty((frames, len(names), 3))
    for t in range(frames):
        pose = base.copy()
        if "ELBOW_LEFT" in names:
            e = names.index("ELBOW_LEFT")
            bend = ref.axis_angle(axes.up, 1.2 * max(0.0, np.sin(0.4 * t + seed)))
            hand = [i for i, n in enumerate(names) if n.endswith("_LEFT") and n.split("_")[0] in ("WRIST", "HAND", "HANDTIP", "THUMB")]
            pose[hand] = pose[e] + (pose[hand] - pose[e]) @ bend.T
        turn = ref.axis_angle(axis, speed * t)
        out[t] = pose @ turn.T + rng.normal(scale=30.0, size=pose.shape) + [0.0, -900.0, 2500.0]
    return out


WORLDS = {"y-down": Y_DOWN, "z-up": BodyAxes.make(up=[0, 0, 1], forward=[0, 1, 0])}


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from(["K4ABT_32", "KINECT_V2_25"]), st.sampled_from(sorted(WORLDS)), st.booleans())
def test_core_reproduces_the_reference_on_random_sequences(seed, topology_name, world, with_orientations):
    topology, axes = getattr(sf, topology_name), WORLDS[world]
    positions = _random_sequence(seed, topology, axes, frames=12)
    frames = mask = None
    if with_orientations and topology is TOPOLOGY:
        rng = np.random.default_rng(seed + 1)
        q = rng.normal(size=positions.shape[:2] + (4,))
        frames = matrix_from_quat(q)  # arbitrary orientations: the 45° gate keeps some, drops others
        mask = rng.random(positions.shape[:2]) < 0.5
    core = RotationSolver(topology, axes).solve_sequence(positions, frames, mask)
    reference = ref.ReferenceRotationSolver(topology, axes)
    expected = np.stack(
        [reference.solve_frame(p, None if frames is None else frames[t], None if mask is None else mask[t]) for t, p in enumerate(positions)]
    )
    assert_matches(core, expected, topology, axes)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_quaternions_are_unit_and_keep_their_hemisphere(seed):
    """A smooth motion's K4ABT quaternions are unit and never change sign between frames."""
    positions = _random_sequence(seed, TOPOLOGY, Y_DOWN, frames=30)
    q = solve_rotations(positions, TOPOLOGY, Y_DOWN).k4abt_quaternions()
    assert np.allclose(np.linalg.norm(q.astype(np.float64), axis=-1), 1.0, atol=1e-6)
    assert np.all(np.sum(q[1:] * q[:-1], axis=-1) > 0), "quaternions changed hemisphere between frames"


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_swing_carries_each_rest_bone_onto_the_bone_in_a_sequence(seed):
    """Over a sequence too (where the previous frame steers the twist), G[j] maps joint j's rest
    bone direction exactly onto its current bone."""
    positions = _random_sequence(seed, TOPOLOGY, Y_DOWN, frames=8)
    solver = RotationSolver(TOPOLOGY, Y_DOWN)
    g = solver.solve_sequence(positions)
    for j, seg in enumerate(solver.segment):
        if seg is not None:
            bone = positions[:, seg[1]] - positions[:, seg[0]]
            bone /= np.linalg.norm(bone, axis=-1, keepdims=True)
            assert np.allclose(g[:, j] @ solver.rest_direction[j], bone, atol=1e-9), NAMES[j]


def test_quaternion_conversion_matches_the_reference_in_every_branch():
    """Shepperd's four branches (trace > 0, and each diagonal entry largest) and the continuity."""
    rng = np.random.default_rng(7)
    q = rng.normal(size=(400, 4))
    q[:100, 0] *= 10  # large w: trace > 0
    for axis in (1, 2, 3):  # large x, y or z: trace < 0, that diagonal entry largest
        q[100 * axis : 100 * (axis + 1), axis] *= 10
    m = matrix_from_quat(q)
    assert quaternion_difference(quat_from_matrix(m), ref.quat_from_matrix(m)) < 1e-12
    assert np.all(quat_from_matrix(m)[:, 0] >= 0)
    seq = ref.quat_from_matrix(m).reshape(100, 4, 4)
    assert np.abs(continuous(seq) - ref.continuous(seq)).max() == 0.0
    # One step of a live stream (the LSL sink): the previous sample's hemisphere, as continuous().
    previous = -ref.quat_from_matrix(m[:32])
    step = ref.continuous(np.stack([previous, ref.quat_from_matrix(m[32:64])]))[1]
    assert np.abs(quat_from_matrix(m[32:64], previous) - step).max() < 1e-12


def test_the_extension_checks_its_inputs():
    solver = RotationSolver(TOPOLOGY, Y_DOWN)._core
    pose = rest_pose(TOPOLOGY, Y_DOWN)
    with pytest.raises(sf.ShapeError, match="float64"):
        solver.solve_frame(pose.astype(np.float32))
    with pytest.raises(sf.ShapeError, match=r"\(T, 32, 3\)"):
        solver.solve_sequence(pose)
    with pytest.raises(sf.ShapeError, match=r"\(32, 3, 3\)"):
        solver.solve_frame(pose, np.zeros((32, 3)), np.ones(32, bool))
    with pytest.raises(sf.ShapeError, match="bool"):
        solver.solve_frame(pose, np.zeros((32, 3, 3)), np.ones(32))
    with pytest.raises(sf.InputValueError, match="together"):
        solver.solve_frame(pose, np.zeros((32, 3, 3)))
    with pytest.raises(sf.ShapeError, match="T=2 frames"):
        solver.solve_sequence(np.stack([pose, pose]), np.zeros((3, 32, 3, 3)), np.ones((3, 32), bool))
    bad = np.stack([pose, pose])
    bad[1, 4] = np.nan
    with pytest.raises(sf.InputValueError, match="finite.*joint 4.*frame 1"):
        solver.solve_sequence(bad)
    with pytest.raises(sf.InputValueError, match="out of range"):
        _core.RotationSolver([-1, 0], [None, None], [(0, "diff", [0, 5], [1.0, 0.0, 0.0])], [0, 1, 0], [0, 0, 1])
    with pytest.raises(sf.InputValueError, match="'diff', 2 joints"):
        _core.RotationSolver([-1, 0], [None, None], [(0, "diff", [0, 1, 1], [1.0, 0.0, 0.0])], [0, 1, 0], [0, 0, 1])
    with pytest.raises(sf.InputValueError, match="tree"):
        _core.RotationSolver([1, 0], [None, None], [], [0, 1, 0], [0, 0, 1])
    with pytest.raises(sf.ShapeError, match=r"\(\.\.\., 3, 3\)"):
        _core.quaternions_from_matrices(np.zeros((4, 3)))
