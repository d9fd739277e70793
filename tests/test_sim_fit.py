"""The simulator against the real dual recording: statistics, the loader, the Kabsch fit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import skelfuse as sf
from skelfuse.errors import RecordingError
from skelfuse.sim import fit, realdata, stats
from skelfuse.sim.skeleton import JOINT_NAMES

DUAL = "azure_kinect_dual_bodytracking_csv"
#: Statistics of the real recording (shared/data/README.md): median 22–23 mm, one view LOW 46–64 mm.
REAL_MEDIUM_MEDIAN_MM = (22.0, 23.0)
REAL_ONE_LOW_MEDIAN_MM = (46.0, 64.0)


@pytest.fixture(scope="module")
def simulated_dual():
    """One minute of the dual_real rig doing squats with the fitted model (~0.5 s to make)."""
    return fit.session_stats(sf.sim.simulate("dual_real", "squat", seconds=60.0, seed=0)).summary


@pytest.fixture(scope="module")
def real_dual(shared_data):
    root = shared_data(DUAL, "bjarne_trial")
    return fit.recording_stats(fit.load_pairs(root, ("01",)))


def test_the_real_recording_gives_the_published_numbers(real_dual):
    s = real_dual.pooled.summary
    assert REAL_MEDIUM_MEDIAN_MM[0] <= s["medium_median_mm"] <= REAL_MEDIUM_MEDIAN_MM[1]
    assert s["medium_p90_mm"] == pytest.approx(50, abs=3)
    assert s["rotation_deg"] == pytest.approx(48, abs=1)
    assert REAL_ONE_LOW_MEDIAN_MM[0] <= s["one_low_median_mm"] <= REAL_ONE_LOW_MEDIAN_MM[1]


def test_simulated_medium_disagreement_matches_reality_within_20_percent(simulated_dual):
    real = np.mean(REAL_MEDIUM_MEDIAN_MM)
    assert simulated_dual["medium_median_mm"] == pytest.approx(real, rel=0.2)
    assert simulated_dual["medium_p90_mm"] == pytest.approx(50.0, rel=0.2)


def test_simulated_one_view_low_disagreement_is_in_the_real_range(simulated_dual):
    assert simulated_dual["n_one_low"] > 100
    assert REAL_ONE_LOW_MEDIAN_MM[0] <= simulated_dual["one_low_median_mm"] <= REAL_ONE_LOW_MEDIAN_MM[1]


def test_simulated_confidence_shares_match_reality(simulated_dual, real_dual):
    real = real_dual.pooled.summary  # set 01: NONE 2.5 %, LOW 0.25 %, MEDIUM 97.2 %
    assert simulated_dual["share_medium"] == pytest.approx(real["share_medium"], abs=0.015)
    assert simulated_dual["share_none"] == pytest.approx(real["share_none"], rel=0.5)
    assert real["share_low"] / 2.5 <= simulated_dual["share_low"] <= real["share_low"] * 2.5


def _anisotropic_disagreement(factor: float, angle_deg: float, seed: int = 0):
    """Two views ``angle_deg`` apart about the vertical, each with noise σ (1, 1, factor) in its own frame."""
    rng = np.random.default_rng(seed)
    t = np.radians(angle_deg)
    a_from_b = np.eye(4)
    a_from_b[:3, :3] = [[np.cos(t), 0, np.sin(t)], [0, 1, 0], [-np.sin(t), 0, np.cos(t)]]
    scale = np.array([10.0, 10.0, 10.0 * factor])
    noise_a = rng.standard_normal((2000, 4, 3)) * scale
    noise_b = (rng.standard_normal((2000, 4, 3)) * scale) @ a_from_b[:3, :3].T
    return noise_a - noise_b, np.ones((2000, 4), bool), a_from_b


@pytest.mark.parametrize("angle_deg", [48.0, 90.0, 3.0])
def test_depth_axis_ratio_tells_noise_along_the_optical_axes_from_noise_across(angle_deg):
    ratios = [stats.depth_axis_ratio(*_anisotropic_disagreement(f, angle_deg)) for f in (0.6, 1.0, 1.5, 2.0)]
    assert ratios == sorted(ratios)  # monotone in the true factor
    assert ratios[1] == pytest.approx(1.0, abs=0.05)  # isotropic noise reads isotropic
    assert ratios[0] < 0.85 and ratios[3] > 1.4  # biased towards 1 by the trimming, never across it


def test_depth_axis_ratio_is_nan_without_enough_samples():
    diff, valid, a_from_b = _anisotropic_disagreement(1.0, 48.0)
    assert np.isnan(stats.depth_axis_ratio(diff[:50], valid[:50], a_from_b))


def test_simulated_noise_shape_matches_reality(shared_data, simulated_dual):
    # all three sets: the real trackers disagree less along their optical axes than across them
    real = fit.recording_stats(fit.load_pairs(shared_data(DUAL, "bjarne_trial"))).pooled.summary
    assert real["depth_axis_ratio"] == pytest.approx(0.85, abs=0.05)
    assert simulated_dual["depth_axis_ratio"] == pytest.approx(real["depth_axis_ratio"], abs=0.08)


def test_fit_recovers_the_real_statistics(shared_data, tmp_path):
    root = shared_data(DUAL, "bjarne_trial")
    model, report = fit.fit_to_recording(root, sets=("01",), seconds=30.0, rounds=3)
    sim, real = report["simulated"], report["real"]
    assert sim["medium_median_mm"] == pytest.approx(real["medium_median_mm"], rel=0.15)
    assert len(model.joint_noise_factor) == len(JOINT_NAMES)
    assert max(model.joint_noise_factor) > 1.5  # hands are noisier than the trunk in the real data
    assert sim["depth_axis_ratio"] == pytest.approx(real["depth_axis_ratio"], abs=0.1)
    assert 3.0 < model.bone_length_noise_mm < 5.0  # read off: the real bones hold within a median 2.8 mm
    png = tmp_path / "cmp.png"
    fit.plot_comparison(fit.recording_stats(fit.load_pairs(root, ("01",))).pooled, fit.session_stats(sf.sim.simulate("dual_real", "squat", seconds=10.0, tracker=model)), png)
    assert png.stat().st_size > 10_000


def test_loader_matches_the_general_reader(shared_data):
    path = shared_data(DUAL, "bjarne_trial", "01_master", "positions_3d.csv")
    mine = realdata.read_positions_csv(path)
    assert mine.positions.shape == (862, 32, 3) and mine.joint_names == list(JOINT_NAMES)
    reader = getattr(sf.io, "read_k4abt_csv", None)
    if reader is None:
        pytest.skip("sf.io.read_k4abt_csv not available")
    rec = reader(path, orientations=False)
    np.testing.assert_array_equal(np.asarray(rec.timestamps_us).ravel()[: len(mine.timestamps_us)], mine.timestamps_us)


@pytest.mark.parametrize(
    "text, match",
    [
        ("time;body_idx\n", "line 1"),
        ("timestamp;body_idx;PELVIS (c);PELVIS (x);PELVIS (y)\n", "line 1"),
        ("timestamp;body_idx;PELVIS (c);PELVIS (x);PELVIS (y);PELVIS (z)\n1;1;2;0;0\n", "line 2: expected 6 fields"),
        ("timestamp;body_idx;PELVIS (c);PELVIS (x);PELVIS (y);PELVIS (z)\n1;1;2;0;0;zz\n", "line 2"),
        ("timestamp;body_idx;PELVIS (c);PELVIS (x);PELVIS (y);PELVIS (z)\n1;1;7;0;0;0\n", "confidence"),
        ("timestamp;body_idx;PELVIS (c);PELVIS (x);PELVIS (y);PELVIS (z)\n", "no data rows"),
    ],
)
def test_loader_errors_name_file_and_line(tmp_path, text, match):
    path = tmp_path / "positions_3d.csv"
    path.write_text(text)
    with pytest.raises(RecordingError, match=match) as info:
        realdata.read_positions_csv(path)
    assert str(path) in str(info.value)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_trimmed_kabsch_recovers_a_rigid_transform_despite_outliers(seed):
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    src = rng.normal(0, 500, (200, 3))
    dst = src @ q.T + rng.normal(0, 1000, 3) + rng.normal(0, 2, (200, 3))
    dst[:20] += rng.normal(0, 400, (20, 3))  # 10 % gross outliers
    m = stats.trimmed_kabsch(src, dst)
    np.testing.assert_allclose(m[:3, :3], q, atol=5e-3)
    np.testing.assert_allclose(m[:3, 3], dst[20:].mean(0) - q @ src[20:].mean(0), atol=3)


def test_kabsch_refuses_too_few_points():
    with pytest.raises(sf.InputValueError, match="at least 3"):
        stats.kabsch(np.zeros((2, 3)), np.zeros((2, 3)))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 10**7), min_size=1, max_size=50, unique=True), st.lists(st.integers(0, 10**7), min_size=1, max_size=50, unique=True))
def test_match_nearest_pairs_each_frame_with_its_nearest_within_tolerance(a, b):
    a, b = np.array(sorted(a)), np.array(sorted(b))
    ia, ib = realdata.match_nearest(a, b, 5000)
    assert len(set(ib.tolist())) == len(ib)  # every b frame used once
    for i, j in zip(ia, ib):
        assert abs(a[i] - b[j]) <= 5000
        assert abs(a[i] - b[j]) == np.min(np.abs(a[i] - b))  # the nearest b frame
    # an a frame is left out only if none is near enough or its nearest b went to a closer a
    for i in set(range(len(a))) - set(ia.tolist()):
        j = int(np.argmin(np.abs(a[i] - b)))
        assert abs(a[i] - b[j]) > 5000 or j in ib.tolist()
