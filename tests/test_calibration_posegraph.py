"""Geometry helpers, robust fits and the pose graph: properties, OpenCV goldens, and a real 3-camera rig."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import skelfuse as sf
from skelfuse.calibration import geometry as g
from skelfuse.calibration.factory import load_registration_blob
from skelfuse.calibration.posegraph import Edge, require_connected, spanning_tree_poses
from skelfuse.calibration.robustfit import robust_fit

rotvecs = st.tuples(*[st.floats(-3.0, 3.0)] * 3)
translations = st.tuples(*[st.floats(-5000, 5000)] * 3)


@settings(max_examples=50, deadline=None)
@given(rotvecs, translations)
def test_invert_and_rotvec_round_trip(rv, t):
    m = g.make_transform(g.rotation_from_rotvec(rv), t)
    np.testing.assert_allclose(g.invert(m) @ m, np.eye(4), atol=1e-9)
    back = g.rotation_from_rotvec(g.rotvec_from_rotation(m[:3, :3]))
    np.testing.assert_allclose(back, m[:3, :3], atol=1e-7)


@settings(max_examples=30, deadline=None)
@given(rotvecs)
def test_rodrigues_matches_opencv(rv):
    """Golden: our Rodrigues formula against cv2.Rodrigues."""
    np.testing.assert_allclose(g.rotation_from_rotvec(rv), cv2.Rodrigues(np.array(rv, dtype=np.float64))[0], atol=1e-9)


def test_rotvec_near_180_degrees():
    for axis in ([1, 0, 0], [0, 1, 1], [1, -2, 0.5]):
        a = np.asarray(axis, float) / np.linalg.norm(axis)
        r = g.rotation_from_rotvec(a * (np.pi - 1e-8))
        assert g.rotation_angle_deg(g.rotation_from_rotvec(g.rotvec_from_rotation(r)) @ r.T) < 1e-4


@settings(max_examples=30, deadline=None)
@given(rotvecs, translations, st.integers(0, 10_000))
def test_kabsch_recovers_a_transform_exactly(rv, t, seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(0, 500, (20, 3))
    m = g.make_transform(g.rotation_from_rotvec(rv), t)
    est = g.weighted_kabsch(a, g.apply(m, a), rng.uniform(0.5, 2.0, 20))
    np.testing.assert_allclose(est, m, atol=1e-6)


def test_robust_fit_ignores_40_percent_outliers():
    rng = np.random.default_rng(3)
    a = rng.normal(0, 400, (500, 3))
    m = g.make_transform(g.rotation_from_rotvec([0.2, 1.0, -0.3]), [1000, -50, 400])
    b = g.apply(m, a) + rng.normal(0, 5, a.shape)
    bad = rng.random(500) < 0.4
    b[bad] += rng.normal(0, 600, (bad.sum(), 3))
    fit = robust_fit(a, b)
    deg, mm = g.transform_difference(fit.target_from_source, m)
    assert deg < 0.1 and mm < 3


def test_flip_transform_is_a_half_turn_about_the_board_centre():
    board = sf.calibration.Chessboard(9, 6, 15.0)
    f = board.flip_transform()
    np.testing.assert_allclose(f @ f, np.eye(4))
    pts = board.object_points()
    np.testing.assert_allclose(g.apply(f, pts), pts[board.reversed_ids()], atol=1e-12)


def test_spanning_tree_prefers_the_best_supported_edges():
    truth = [np.eye(4)] + [g.make_transform(g.rotation_from_rotvec([0, 0.3 * i, 0]), [500.0 * i, 0, 0]) for i in (1, 2)]
    good = [Edge(i, j, g.invert(truth[j]) @ truth[i], 100.0) for i, j in ((1, 0), (2, 1))]
    bad = Edge(2, 0, g.make_transform(np.eye(3), [9999, 0, 0]), 1.0)  # a poorly supported, wrong edge
    poses = spanning_tree_poses(3, good + [bad], 0)
    for k in range(3):
        np.testing.assert_allclose(poses[k], truth[k], atol=1e-9)


def test_disconnected_cameras_are_all_named():
    edges = [Edge(0, 1, np.eye(4), 1.0)]
    with pytest.raises(sf.CalibrationError, match=r"cameras 7, 9 share no observation with camera 3.*capture 7, 9"):
        require_connected(4, edges, 0, [3, 4, 7, 9], "capture {cameras}")


# ------------------------------------------------------------------- real rig (Skoltech, 3 Azure Kinects)
def sessions(shared_data):
    root = shared_data("azure_kinect_calibration", "multi_azure_3dev")
    return sorted(p for p in Path(root).iterdir() if p.is_dir() and p.name.startswith("2022"))


def test_real_rig_pose_graph_composes_in_the_right_order(shared_data):
    """cam1_from_cam9 chained through camera 2 equals the direct registration; the reverse order is off
    by ~148 mm (MANIFEST), the trap this guards against."""
    for s in sessions(shared_data):
        t12, t19, t29 = (load_registration_blob(s / p / "calibration_blob.json") for p in ("1-2", "1-9", "2-9"))
        # nodes 0, 1, 2 = devices 1, 2, 9; an Edge(a, b, b_from_a)
        poses = spanning_tree_poses(3, [Edge(1, 0, t12, 2.0), Edge(2, 1, t29, 2.0)], 0)
        deg, mm = g.transform_difference(poses[2], t19)
        assert deg < 0.01 and mm < 0.5
        _, wrong_mm = g.transform_difference(t29 @ t12, t19)
        assert wrong_mm > 100


def test_real_rig_sessions_agree(shared_data):
    """The same pair registered in three sessions agrees within ~4 mm / 0.3 deg (MANIFEST)."""
    per_pair = {
        p: [load_registration_blob(s / p / "calibration_blob.json") for s in sessions(shared_data)]
        for p in ("1-2", "1-9", "2-9")
    }
    for pair, poses in per_pair.items():
        mean = g.average_transforms(np.stack(poses))
        for m in poses:
            deg, mm = g.transform_difference(m, mean)
            assert deg < 0.3 and mm < 6, pair
    assert g.rotation_angle_deg(per_pair["2-9"][0][:3, :3]) == pytest.approx(46.0, abs=0.2)


def test_registration_blob_errors(tmp_path):
    with pytest.raises(sf.CalibrationError, match="not found"):
        load_registration_blob(tmp_path / "none.json")
    p = tmp_path / "one.json"
    p.write_text('{"CalibrationInformation": {"Cameras": [{}]}}')
    with pytest.raises(sf.CalibrationError, match="expected 2 cameras"):
        load_registration_blob(p)


def test_bundle_jacobians_match_central_differences():
    from skelfuse.calibration.bundle import Observation, jacobians, project

    intr = sf.calibration.CameraIntrinsics(
        np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]]),
        np.array([0.1, -0.2, 1e-3, -5e-4, 0.05, 0.01, 0, 0]),
        640,
        480,
    )
    board = sf.calibration.Chessboard(5, 4, 50.0)
    cam = g.make_transform(g.rotation_from_rotvec([0.1, -0.2, 0.05]), [30, -20, 100])
    brd = g.make_transform(g.rotation_from_rotvec([0.3, 0.1, -0.1]), [-100, -80, 1500])
    obs = Observation(0, 0, board.object_points(), np.zeros((board.num_corners, 2)))
    _, j_cam, j_board = jacobians(obs, intr, cam, brd)
    for which, analytic in (("cam", j_cam), ("board", j_board)):
        for i in range(6):
            d = np.zeros(6)
            d[i] = 1e-6 if i < 3 else 1e-4
            inc = [g.make_transform(g.rotation_from_rotvec(s * d[:3]), s * d[3:]) for s in (1, -1)]
            poses = [inc[k] @ cam @ brd if which == "cam" else cam @ inc[k] @ brd for k in (0, 1)]
            numeric = (project(intr, poses[0], obs.object_points) - project(intr, poses[1], obs.object_points)) / (
                2 * d[i]
            )
            np.testing.assert_allclose(analytic[:, i], numeric.reshape(-1), rtol=1e-4, atol=1e-4)
