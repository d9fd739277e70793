"""The simulator's LOW model against the real dual rigs: how far LOW guesses are, how that grows with
their age, how long joints stay LOW, and the whole-body mirror."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import skelfuse as sf
from skelfuse.sim import lowfit, tracker
from skelfuse.sim.skeleton import J

DUAL = "azure_kinect_dual_bodytracking_csv"


def _real_summary(shared_data, rig: str, sets: tuple[str, ...]) -> dict:
    from skelfuse.evaluation.realdata import read_real_set

    root = shared_data(DUAL, rig)
    sessions = [read_real_set(root / f"{s}_master" / "positions_3d.csv", root / f"{s}_sub" / "positions_3d.csv") for s in sets]
    return lowfit.summarize(lowfit.pool([lowfit.session_low_stats(s) for s in sessions]))


def _sim_summary(rig: str, seconds: float) -> dict:
    model = tracker.TrackerModel.fitted(rig)
    return lowfit.summarize(lowfit.session_low_stats(sf.sim.simulate("dual_real", "squat", seconds=seconds, seed=7, tracker=model)))


def test_arne_flywheel_low_guesses_look_like_the_real_ones(shared_data):
    real = _real_summary(shared_data, "arne_flywheel", ("01", "05"))  # ~4,500 one-LOW cases
    sim = _sim_summary("arne_flywheel", 40.0)
    assert sim["n_one_low"] > 1000
    assert sim["one_low_median_mm"] == pytest.approx(real["one_low_median_mm"], rel=0.25)
    assert sim["first_frame_median_mm"] == pytest.approx(real["first_frame_median_mm"], rel=0.25)
    # the guess gets worse the longer the joint is lost, in the simulator as in the real sets
    assert sim["old_median_mm"] == pytest.approx(real["old_median_mm"], rel=0.3)
    assert sim["old_median_mm"] > 1.5 * sim["first_frame_median_mm"]
    assert sim["run_mean_frames"] == pytest.approx(real["run_mean_frames"], rel=0.35)
    assert sim["run_single_share"] == pytest.approx(real["run_single_share"], abs=0.12)
    assert real["share_low"] / 2 < sim["share_low"] < real["share_low"] * 2
    # the joints the real tracker loses most are the ones the simulated one loses most
    assert len(set(sim["joint_share_low"]) & set(real["joint_share_low"])) >= 6


def test_bjarne_trial_low_guesses_look_like_the_real_ones(shared_data):
    real = _real_summary(shared_data, "bjarne_trial", ("01", "02", "03"))  # ~450 one-LOW cases
    sim = _sim_summary("bjarne_trial", 60.0)
    assert sim["n_one_low"] > 100
    assert sim["one_low_median_mm"] == pytest.approx(real["one_low_median_mm"], rel=0.3)
    assert sim["first_frame_median_mm"] == pytest.approx(real["first_frame_median_mm"], rel=0.3)
    assert sim["run_mean_frames"] == pytest.approx(real["run_mean_frames"], rel=0.5)
    assert real["share_low"] / 3 < sim["share_low"] < real["share_low"] * 3


def test_a_view_that_takes_the_back_for_the_front_mirrors_the_whole_body():
    """Turning in front of two cameras: most frames where the views disagree on left and right,
    they disagree on where the face points too (a label swap alone kept the face; the rest are
    frames where the back view's face is a LOW guess or the turn puts the face across both)."""
    whole_body = dataclasses.replace(tracker.TrackerModel.fitted(), whole_body_mirrors=True)
    s = sf.sim.simulate("ring:2", "turn", seconds=18.0, seed=3, tracker=whole_body)
    counts = lowfit.session_low_stats(s)["mirror"]
    assert counts["crossed"] > 50
    assert counts["whole_body"] >= 0.6 * counts["crossed"]


def test_mirror_whole_body_reflects_the_face_and_swaps_the_labels():
    s = sf.sim.simulate("single", "walk", seconds=1.0, seed=0)
    pos = s.positions.astype(np.float64)
    conf = s.confidence.copy()
    swapped = np.ones(pos.shape[:2], dtype=bool)
    out, _ = tracker.mirror_whole_body(pos, conf, swapped)
    # left and right swap sides; the nose moves to the other side of the head, the pelvis stays
    np.testing.assert_allclose(out[:, :, J["PELVIS"]], pos[:, :, J["PELVIS"]], atol=1e-6)
    hips = pos[:, :, J["HIP_LEFT"]] - pos[:, :, J["HIP_RIGHT"]]
    hips_out = out[:, :, J["HIP_LEFT"]] - out[:, :, J["HIP_RIGHT"]]
    assert np.all(np.sum(hips * hips_out, -1) < 0)
    face = pos[:, :, J["NOSE"]] - pos[:, :, J["HEAD"]]
    face_out = out[:, :, J["NOSE"]] - out[:, :, J["HEAD"]]
    forward = np.cross(hips, pos[:, :, J["SPINE_CHEST"]] - pos[:, :, J["PELVIS"]])
    assert np.all(np.sum(face * forward, -1) * np.sum(face_out * forward, -1) < 0)
    # a proper body: bone lengths kept
    for j in (J["ELBOW_LEFT"], J["KNEE_RIGHT"]):
        p = sf.K4ABT_32.parents[j]
        twin = tracker.mirror_index()
        bone = np.linalg.norm(pos[:, :, twin[j]] - pos[:, :, twin[p]], axis=-1)
        np.testing.assert_allclose(np.linalg.norm(out[:, :, j] - out[:, :, p], axis=-1), bone, atol=1e-6)


def test_two_geometric_mixture_recovers_its_laws():
    rng = np.random.default_rng(0)
    runs = np.concatenate([rng.geometric(1 / 1.3, 6000), rng.geometric(1 / 12.0, 1500)])
    short, long_, time_long = lowfit.two_geometric_mixture(runs)
    assert short == pytest.approx(1.3, rel=0.15)
    assert long_ == pytest.approx(12.0, rel=0.15)
    assert time_long == pytest.approx(1500 * 12 / (6000 * 1.3 + 1500 * 12), abs=0.05)


def test_age_and_run_lengths_count_frames_since_medium():
    conf = np.array([[2], [1], [1], [2], [1], [0], [1]], dtype=np.uint8)
    assert lowfit.age_frames(conf)[:, 0].tolist() == [0, 1, 2, 0, 1, 2, 3]
    assert lowfit.run_lengths(conf == 1).tolist() == [2, 1, 1]


def test_a_rig_without_a_fit_is_refused_with_the_fitted_ones_listed():
    with pytest.raises(sf.InputValueError, match="arne_flywheel"):
        tracker.TrackerModel.fitted("no_such_rig")
    assert tracker.TrackerModel.fitted("arne_flywheel").low_long_share > 0
