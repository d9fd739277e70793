"""BVH export: the file parses, forward kinematics reproduces the fused skeleton, bad input is refused."""

from __future__ import annotations

import numpy as np
import pytest

import skelfuse as sf
from skelfuse.export import fill_missing, solve_rotations
from skelfuse.export.bvh import bvh_from_world, euler_zxy_deg, rigid_fk_error_mm, write_bvh
from skelfuse.export._quat import matrix_from_quat
from skelfuse.io.bvh import _local_transform

NAMES = list(sf.K4ABT_32.names)


@pytest.fixture(scope="module")
def fused_walk():
    session = sf.sim.simulate("paper3", "walk", seconds=2.0, fps=30, seed=2)
    fused = sf.Fuser(session.rig, "robust").fuse_batch(session.positions, session.confidence)
    positions = fill_missing(fused, sf.K4ABT_32)
    return positions, solve_rotations(positions, sf.K4ABT_32, rig=session.rig)


def _fk_world_mm(path, rotations, units_per_mm):
    clip = sf.io.read_bvh(path)
    fk, _ = clip.forward_kinematics()
    index = [clip.names.index(n) for n in NAMES]
    return np.einsum("ji,tkj->tki", bvh_from_world(rotations), fk[:, index]) / units_per_mm, clip


def test_euler_matches_the_bvh_readers_convention():
    """Golden against the reader: Zrotation Xrotation Yrotation channels rebuild the matrix."""
    q = np.random.default_rng(5).normal(size=(40, 4))
    m = matrix_from_quat(q)
    rebuilt, _ = _local_transform(("Zrotation", "Xrotation", "Yrotation"), euler_zxy_deg(m), np.zeros(3))
    assert np.allclose(rebuilt, m, atol=1e-12)


@pytest.mark.parametrize("units,units_per_mm", [("cm", 0.1), ("mm", 1.0)])
def test_forward_kinematics_reproduces_fused_positions(tmp_path, fused_walk, units, units_per_mm):
    positions, rotations = fused_walk
    path = tmp_path / "walk.bvh"
    write_bvh(path, positions, rotations, frame_time_s=1 / 30, units=units)
    fk, clip = _fk_world_mm(path, rotations, units_per_mm)
    assert clip.num_frames == len(positions) and abs(clip.frame_rate_hz - 30) < 1e-4  # 8 decimals of frame time
    assert np.max(np.linalg.norm(fk - positions, axis=-1)) < 5.0  # the bound; measured ~0.001 mm


def test_rigid_layout_matches_its_predicted_error(tmp_path, fused_walk):
    """Root-only translations: FK lands where rigid_fk_error_mm says, and every joint's own bone
    keeps its fused direction (rotations carry the rest bones onto the fused ones)."""
    positions, rotations = fused_walk
    path = tmp_path / "rigid.bvh"
    write_bvh(path, positions, rotations, frame_time_s=1 / 30, translations="root")
    fk, clip = _fk_world_mm(path, rotations, 0.1)
    assert sum(len(c) for c in clip.channels) == 6 + 3 * (len(NAMES) - 1)
    assert np.allclose(np.linalg.norm(fk - positions, axis=-1), rigid_fk_error_mm(positions, rotations), atol=0.01)
    for child in ("SPINE_NAVEL", "ELBOW_LEFT", "WRIST_RIGHT", "KNEE_LEFT", "ANKLE_RIGHT"):
        c = NAMES.index(child)
        p = sf.K4ABT_32.parents[c]
        fused_dir = positions[:, c] - positions[:, p]
        fk_dir = fk[:, c] - fk[:, p]
        cos = np.sum(fused_dir * fk_dir, -1) / np.linalg.norm(fused_dir, axis=-1) / np.linalg.norm(fk_dir, axis=-1)
        assert np.min(cos) > np.cos(np.radians(0.1)), child  # 5-decimal file values


def test_bad_arguments_are_refused(tmp_path, fused_walk):
    positions, rotations = fused_walk
    with pytest.raises(sf.InputValueError, match="translations"):
        write_bvh(tmp_path / "x.bvh", positions, rotations, frame_time_s=0.03, translations="some")
    with pytest.raises(sf.InputValueError, match="units"):
        write_bvh(tmp_path / "x.bvh", positions, rotations, frame_time_s=0.03, units="inch")
    nan = positions.copy()
    nan[0, 0] = np.nan
    with pytest.raises(sf.InputValueError, match="finite"):
        write_bvh(tmp_path / "x.bvh", nan, rotations, frame_time_s=0.03)


def _kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """4×4 rigid transform taking points src onto dst (least squares, no reflection)."""
    cs, cd = src.mean(0), dst.mean(0)
    u, _, vt = np.linalg.svd((src - cs).T @ (dst - cd))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = r, cd - r @ cs
    return m


def test_real_dual_recording_exports_continuously(tmp_path, shared_data):
    """The real two-camera recording (with the SDK's orientations), fused and exported: FK of the BVH
    reproduces it, and no long bone's rotation jumps by more than 45° between frames."""
    from skelfuse.export._quat import rotation_angle_deg
    from skelfuse.export.fused import fuse_session

    base = shared_data("azure_kinect_dual_bodytracking_csv", "bjarne_trial")
    recordings = [sf.io.read_k4abt_csv(base / f"01_{role}" / "positions_3d.csv") for role in ("master", "sub")]
    session = sf.io.match_frames(recordings, tolerance_us=2000).slice(0, 300)
    both = (session.confidence[:, 0] >= 2) & (session.confidence[:, 1] >= 2)
    sub_to_master = _kabsch(session.positions[:, 1][both].astype(float), session.positions[:, 0][both].astype(float))
    session.rig = sf.Rig(np.stack([np.eye(4), sub_to_master]))
    fused = fuse_session(session, "confidence")
    rotations = fused.rotations()
    g = rotations.rest_relative
    long = [
        NAMES.index(n)
        for n in ("PELVIS", "SPINE_CHEST", "NECK", "SHOULDER_LEFT", "ELBOW_RIGHT", "HIP_LEFT", "KNEE_RIGHT")
    ]
    assert rotation_angle_deg(g[1:], g[:-1])[:, long].max() < 45.0
    path = tmp_path / "real.bvh"
    write_bvh(path, fused.filled(), rotations, frame_time_s=fused.frame_time_s)
    fk, clip = _fk_world_mm(path, rotations, 0.1)
    assert abs(clip.frame_rate_hz - 30.0) < 0.5
    assert np.max(np.linalg.norm(fk - fused.filled(), axis=-1)) < 5.0


def test_kinect_v2_topology_exports_too(tmp_path):
    """Topologies are data: a Kinect v2 (NTU) skeleton gets rotations and a BVH through the K4ABT
    aliases; a rigidly turned T-pose gives that rotation everywhere."""
    from skelfuse.export._quat import matrix_from_quat, rotation_angle_deg
    from skelfuse.export.rotations import BodyAxes, RotationSolver, rest_pose

    v2 = sf.KINECT_V2_25
    axes = BodyAxes.make([0, -1, 0], [0, 0, -1])
    turn = matrix_from_quat(np.array([0.9, 0.1, -0.3, 0.2]))
    pose = rest_pose(v2, axes) @ turn.T + [100, -900, 2500]
    g = RotationSolver(v2, axes).solve_frame(pose)
    assert rotation_angle_deg(g, np.broadcast_to(turn, g.shape)).max() < 1e-4
    seq = np.stack([pose, pose + [5, 0, 0]]).astype(np.float32)
    rotations = solve_rotations(seq, v2, axes)
    path = tmp_path / "v2.bvh"
    write_bvh(path, seq, rotations, frame_time_s=1 / 30)
    clip = sf.io.read_bvh(path)
    fk, _ = clip.forward_kinematics()
    index = [clip.names.index(n) for n in v2.names]
    back = np.einsum("ji,tkj->tki", bvh_from_world(rotations), fk[:, index]) * 10
    assert np.max(np.linalg.norm(back - seq, axis=-1)) < 5.0
