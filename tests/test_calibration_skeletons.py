"""Calibration from skeletons (no target) and the drift check: synthetic truth, real dual recording, errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import skelfuse as sf
from skelfuse.calibration.geometry import apply, invert, make_transform, rotation_angle_deg, rotation_from_rotvec
from skelfuse.rig import look_at

DUAL = "azure_kinect_dual_bodytracking_csv"
#: Expected master_from_sub on the real recording (issue 4): ~48.4 deg, (1217, -5, 510) mm.
EXPECTED_DEG, EXPECTED_T_MM = 48.4, np.array([1217.0, -5.0, 510.0])


# ----------------------------------------------------------------------------- synthetic data
def walking_person(rng: np.random.Generator, ticks: int, joints: int = 32) -> np.ndarray:
    """float64[T,J,3] world mm: a body-sized joint cloud walking and turning 2-4 m from the origin."""
    body = rng.normal(0, [180, 450, 120], size=(joints, 3))
    out = np.empty((ticks, joints, 3))
    for t in range(ticks):
        yaw = 0.02 * t
        r = rotation_from_rotvec([0, yaw, 0]) @ rotation_from_rotvec(0.3 * np.sin([0.05 * t, 0, 0.07 * t]))
        centre = np.array([600 * np.sin(0.01 * t), 0, 3000 + 500 * np.cos(0.013 * t)])
        out[t] = body @ r.T + centre
    return out


def observe(world: np.ndarray, world_from_camera: np.ndarray, rng, noise_mm=10.0):
    """positions float32[T,K,J,3] (camera frames) and confidence uint8[T,K,J] (all MEDIUM)."""
    cams = [apply(invert(m), world) + rng.normal(0, noise_mm, world.shape) for m in world_from_camera]
    pos = np.stack(cams, axis=1).astype(np.float32)
    return pos, np.full(pos.shape[:3], 2, dtype=np.uint8)


def ring_rig(k: int, radius_mm: float = 3000.0) -> np.ndarray:
    """K cameras on a half ring around (0, 0, 3000) looking at it; camera 0 at the origin."""
    target = np.array([0.0, 0.0, 3000.0])
    poses = []
    for i in range(k):
        a = np.radians(-60 + 120 * i / max(k - 1, 1))
        eye = target + radius_mm * np.array([np.sin(a), -0.1, -np.cos(a)])
        poses.append(look_at(eye, target))
    poses = np.stack(poses)
    return np.stack([invert(poses[0]) @ p for p in poses])  # world = camera 0


def assert_rig_close(rig, truth, deg=0.3, mm=10.0):
    for k in range(len(truth)):
        d = rig.world_from_camera[k]
        assert rotation_angle_deg(d[:3, :3] @ truth[k][:3, :3].T) < deg, k
        assert np.linalg.norm(d[:3, 3] - truth[k][:3, 3]) < mm, k


def test_two_cameras_recover_the_truth_with_outliers():
    rng = np.random.default_rng(0)
    truth = ring_rig(2)
    pos, conf = observe(walking_person(rng, 300), truth, rng)
    bad = rng.random(pos.shape[:3]) < 0.1  # 10 % of joints off by decimetres (occlusion, mistracking)
    pos[bad] += rng.normal(0, 300, (bad.sum(), 3)).astype(np.float32)
    # the robust fit ignores them, but a tenth of the observed joints half a metre apart is no tracker
    # to trust: the residuals' p90 says so (issue 22 C)
    with pytest.warns(sf.calibration.CalibrationWarning, match=r"median 2\d mm \(p90 4\d\d mm\)"):
        rig = sf.calibration.calibrate_from_skeletons(pos, conf)
    assert rig.residuals["trusted"] is False
    assert isinstance(rig, sf.Rig) and rig.method == "skeletons"
    assert_rig_close(rig, truth, deg=0.2, mm=5.0)
    assert rig.residuals_mm == rig.residuals["median_mm"] and 10 < rig.residuals_mm < 25


def test_low_confidence_joints_are_not_used():
    rng = np.random.default_rng(1)
    truth = ring_rig(2)
    pos, conf = observe(walking_person(rng, 200), truth, rng, noise_mm=5)
    low = rng.random(conf.shape) < 0.3
    pos[low] += 500.0
    conf[low] = 1  # LOW: predicted, not observed
    assert_rig_close(sf.calibration.calibrate_from_skeletons(pos, conf), truth, deg=0.1, mm=3.0)


def test_left_right_swapped_frames_are_detected_and_excluded():
    rng = np.random.default_rng(2)
    truth = ring_rig(2)
    pos, conf = observe(walking_person(rng, 300), truth, rng, noise_mm=5)
    perm = sf.calibration.skeletons.mirror_permutation(sf.K4ABT_32, 32)
    swapped = np.arange(0, 300, 4)
    pos[swapped, 1] = pos[swapped, 1][:, perm]
    rig = sf.calibration.calibrate_from_skeletons(pos, conf)
    assert rig.residuals["swapped_frames_excluded"] >= 0.9 * len(swapped)
    assert rig.residuals["swapped_frames_excluded"] <= len(swapped) + 3
    assert_rig_close(rig, truth, deg=0.1, mm=3.0)


def late_camera_rig():
    """A 2-camera rig whose camera 1 delivers each moment 4 ticks late, calibrated from skeletons."""
    rng = np.random.default_rng(3)
    truth = ring_rig(2)
    pos, conf = observe(walking_person(rng, 400), truth, rng, noise_mm=5)
    late = 4  # camera 1 delivers each moment 4 ticks late
    pos[late:, 1] = pos[:-late, 1].copy()
    conf[:late, 1] = 0
    rig = sf.calibration.calibrate_from_skeletons(pos, conf, max_offset_frames=8, frame_period_us=33333)
    return pos, conf, rig, late, truth


def test_time_offset_is_estimated_and_compensated():
    _, _, rig, late, truth = late_camera_rig()
    assert rig.residuals["time_offset_frames"]["1"] == pytest.approx(late, abs=0.3)
    assert rig.cameras[1].residuals["time_offset_us"] == pytest.approx(late * 33333, abs=0.3 * 33333)
    assert_rig_close(rig, truth, deg=0.1, mm=3.0)


def test_the_measured_time_offset_is_applied_to_sessions_recordings_and_the_rig_file(tmp_path):
    """What the calibration measured of time is used: a matched session (or one without timestamps)
    is realigned by whole ticks, recordings are matched with the offsets, and the rig file keeps them."""
    from skelfuse.session import Session

    pos, conf, rig, late, _ = late_camera_rig()
    t = len(pos)
    aligned = Session(positions=pos, confidence=conf, timestamps_us=np.full((t, 2), -1, np.int64), rig=rig).aligned_in_time()
    assert aligned.metadata["time_alignment"] == {"shift_frames": [0, late]}
    np.testing.assert_array_equal(aligned.positions[: t - 2 * late, 1], pos[late : t - late, 1])
    assert (aligned.confidence[t - late :, 1] == 0).all() and np.isnan(aligned.positions[t - late :, 1]).all()
    # Recordings matched with the rig: camera 1's frame of an instant is paired with camera 0's.
    ticks = np.arange(t, dtype=np.int64) * 33333
    recs = [sf.io.Recording(ticks.copy(), np.zeros(t, np.int64), pos[:, k].copy(), conf[:, k].copy()) for k in range(2)]
    matched = sf.io.match_frames(recs, tolerance_us=8000, rig=rig)
    assert matched.metadata["matching"]["offsets_us"][1] == pytest.approx(late * 33333, abs=0.3 * 33333)
    both = (matched.confidence[:, 0] > 0).any(axis=1) & (matched.confidence[:, 1] > 0).any(axis=1)
    np.testing.assert_array_equal(matched.timestamps_us[both, 1] - matched.timestamps_us[both, 0], late * 33333)
    # The rig file keeps them; a rig without a measurement has none.
    rig.save(tmp_path / "rig.json")
    np.testing.assert_allclose(sf.Rig.load(tmp_path / "rig.json").matching_offsets_us(), rig.matching_offsets_us())
    assert sf.Rig(rig.world_from_camera).matching_offsets_us() is None
    with pytest.raises(sf.ShapeError, match="one per camera"):
        aligned.aligned_in_time([1, 2, 3])


def test_pose_graph_connects_cameras_that_never_see_the_person_together():
    """Cameras 0 and 3 never see the person at the same tick; 1 and 2 link them."""
    rng = np.random.default_rng(4)
    truth = ring_rig(4)
    pos, conf = observe(walking_person(rng, 400), truth, rng, noise_mm=5)
    conf[:200, 3] = 0
    conf[200:, 0] = 0
    late = 3  # camera 3 also runs 3 ticks late: its offset must be found through cameras 1 and 2
    pos[late:, 3] = pos[:-late, 3].copy()
    conf[:late, 3] = 0
    rig = sf.calibration.calibrate_from_skeletons(pos, conf, max_offset_frames=5)
    pairs = {(p["a"], p["b"]) for p in rig.residuals["pairs"]}
    assert (0, 3) not in pairs and (0, 1) in pairs
    assert rig.residuals["time_offset_frames"]["3"] == pytest.approx(late, abs=0.3)
    assert all(abs(rig.residuals["time_offset_frames"][k]) < 0.3 for k in ("1", "2"))
    assert_rig_close(rig, truth, deg=0.1, mm=3.0)


def test_disconnected_camera_names_it_and_says_what_to_do():
    rng = np.random.default_rng(5)
    pos, conf = observe(walking_person(rng, 100), ring_rig(3), rng)
    conf[:, 2] = 0
    with pytest.raises(sf.CalibrationError, match=r"camera 12 .*record a person moving where camera\(s\) 12"):
        sf.calibration.calibrate_from_skeletons(pos, conf, camera_ids=[10, 11, 12])


@settings(max_examples=8, deadline=None)
@given(
    rotvec=st.tuples(*[st.floats(-2.0, 2.0)] * 3),
    t=st.tuples(*[st.floats(-3000, 3000)] * 3),
    seed=st.integers(0, 1000),
)
def test_any_rigid_pose_is_recovered(rotvec, t, seed):
    rng = np.random.default_rng(seed)
    truth = np.stack([np.eye(4), make_transform(rotation_from_rotvec(rotvec), t)])
    pos, conf = observe(walking_person(rng, 100), truth, rng, noise_mm=3)
    rig = sf.calibration.calibrate_from_skeletons(pos, conf, max_offset_frames=0)
    # statistical error of the fit (4 mm noise per joint pair, ~250 mm spread): ~0.02 deg at 1 sigma;
    # hypothesis hunts for unlucky seeds, so the bound leaves room for 5 sigma
    assert_rig_close(rig, truth, deg=0.15, mm=10.0)
    # where it matters, on the person (the camera origin is metres away, so tiny rotation noise moves
    # it by millimetres): camera 1's joints land within 2 mm RMS of where the true pose puts them
    joints = pos[:, 1].reshape(-1, 3).astype(np.float64)
    moved = apply(rig.world_from_camera[1], joints) - apply(truth[1], joints)
    assert np.sqrt(np.mean(np.sum(moved**2, axis=1))) < 2.5


def test_bad_shapes_are_refused():
    pos = np.zeros((10, 2, 32, 3), np.float32)
    with pytest.raises(sf.ShapeError, match=r"\(T, K, J\)"):
        sf.calibration.calibrate_from_skeletons(pos, np.zeros((10, 2, 31), np.uint8))
    with pytest.raises(sf.ShapeError, match="at least 2 cameras"):
        sf.calibration.calibrate_from_skeletons(pos[:, :1], np.zeros((10, 1, 32), np.uint8))
    with pytest.raises(sf.ShapeError, match="uint8"):
        sf.calibration.calibrate_from_skeletons(pos, np.zeros((10, 2, 32), np.int32))
    with pytest.raises(sf.CalibrationError, match="nothing to calibrate"):
        sf.calibration.calibrate_from_skeletons(pos, np.zeros((10, 2, 32), np.uint8))


# ----------------------------------------------------------------------------- drift
def test_drift_check_names_the_camera_that_moved():
    rng = np.random.default_rng(6)
    truth = ring_rig(3)
    rig = sf.Rig(truth, [0, 1, 2], method="test", residuals={"median_mm": 10.0})
    world = walking_person(rng, 150)
    pos, conf = observe(world, truth, rng, noise_mm=5)
    assert sf.calibration.check_drift(rig, pos, conf).moved == []
    bumped = truth.copy()
    bumped[2] = truth[2] @ make_transform(rotation_from_rotvec(np.radians([0, 3.0, 0])), [40, 0, 0])
    pos, conf = observe(world, bumped, rng, noise_mm=5)
    report = sf.calibration.check_drift(rig, pos, conf)
    assert report.moved == [2] and not report.ambiguous
    cam = report.cameras[2]
    assert cam.moved_deg == pytest.approx(3.0, abs=0.2)
    expected_mm = np.linalg.norm(bumped[2][:3, 3] - truth[2][:3, 3])
    assert cam.moved_mm == pytest.approx(expected_mm, abs=5.0)
    assert "camera 2 moved" in report.summary()


def test_drift_with_two_cameras_is_ambiguous():
    rng = np.random.default_rng(7)
    truth = ring_rig(2)
    rig = sf.Rig(truth, method="test")
    bumped = truth.copy()
    bumped[1] = truth[1] @ make_transform(np.eye(3), [100, 0, 0])
    pos, conf = observe(walking_person(rng, 100), bumped, rng, noise_mm=5)
    report = sf.calibration.check_drift(rig, pos, conf)
    assert report.ambiguous and set(report.moved) == {0, 1}
    with pytest.raises(sf.RigError, match="2 cameras but the rig has 3"):
        sf.calibration.check_drift(sf.Rig(ring_rig(3)), pos, conf)


# ----------------------------------------------------------------------------- real recording
def load_dual_set(shared_data, name: str):
    """Matched (positions, confidence) of master (camera 0) and sub (camera 1) of one set."""
    master = shared_data(DUAL, "bjarne_trial", f"{name}_master", "positions_3d.csv")
    sub = shared_data(DUAL, "bjarne_trial", f"{name}_sub", "positions_3d.csv")
    recs = [sf.io.read_k4abt_csv(master, orientations=False), sf.io.read_k4abt_csv(sub, orientations=False)]
    session = sf.io.match_frames(recs, tolerance_us=8_000, min_cameras=2)
    return session.positions, session.confidence


@pytest.fixture(scope="module")
def dual_rigs(shared_data):
    return {
        name: sf.calibration.calibrate_from_skeletons(*load_dual_set(shared_data, name)) for name in ("01", "02", "03")
    }


@pytest.mark.parametrize("name", ["01", "02", "03"])
def test_real_dual_recording_matches_the_known_extrinsics(dual_rigs, name):
    rig = dual_rigs[name]
    master_from_sub = rig.world_from_camera[1]
    assert rotation_angle_deg(master_from_sub[:3, :3]) == pytest.approx(EXPECTED_DEG, abs=0.5)
    np.testing.assert_allclose(master_from_sub[:3, 3], EXPECTED_T_MM, atol=10.0)
    assert rig.residuals_mm <= 23.0
    # wired sync: no time offset
    assert abs(rig.residuals["time_offset_frames"]["1"]) < 0.5


def test_real_sets_agree_with_each_other(dual_rigs):
    poses = [dual_rigs[n].world_from_camera[1] for n in ("01", "02", "03")]
    for a in poses:
        for b in poses:
            assert rotation_angle_deg(a[:3, :3] @ b[:3, :3].T) < 0.5
            assert np.linalg.norm(a[:3, 3] - b[:3, 3]) < 10.0


def test_real_rig_round_trips_through_the_rig_file(dual_rigs, tmp_path):
    rig = dual_rigs["01"]
    rig.save(tmp_path / "rig.json")
    back = sf.Rig.load(tmp_path / "rig.json")
    np.testing.assert_allclose(back.world_from_camera, rig.world_from_camera)
    assert back.residuals["median_mm"] == pytest.approx(rig.residuals_mm)
    assert back.method == "skeletons"
