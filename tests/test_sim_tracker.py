"""The tracker's observation model: noise, LOW predictions, swaps, ids, drops, timestamps."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import skelfuse as sf
from skelfuse.session import MISSING_TIMESTAMP_US
from skelfuse.sim import simulate, timing, tracker
from skelfuse.sim.skeleton import J

NONE, LOW, MEDIUM = 0, 1, 2


def world_positions(session):
    """Each camera's joints mapped into the world with the core's transform."""
    out = np.empty_like(session.positions)
    for k in range(session.num_cameras):
        out[:, k] = sf.transform_points(session.rig.world_from_camera[k], np.ascontiguousarray(session.positions[:, k]))
    return out


@settings(max_examples=20, deadline=None)
@given(st.floats(0.02, 0.6), st.floats(1.5, 30.0), st.integers(0, 2**31 - 1))
def test_persistent_flags_have_the_asked_share_and_run_length(p, run, seed):
    flags = tracker.persistent_flags(np.random.default_rng(seed), np.full((20000, 4), p), run)
    assert flags.mean() == pytest.approx(p, abs=0.05 + 0.1 * p)
    starts = np.sum(flags[1:] & ~flags[:-1])
    assert flags.sum() / max(starts, 1) == pytest.approx(run, rel=0.35)


def test_ar1_noise_has_unit_variance_and_the_asked_autocorrelation():
    x = tracker.ar1(np.random.default_rng(0), (40000, 3), 0.8)
    assert x.std() == pytest.approx(1.0, abs=0.05)
    assert np.mean(x[1:] * x[:-1]) == pytest.approx(0.8, abs=0.03)


def test_medium_positions_are_the_truth_plus_smoothed_noise():
    s = simulate("paper3", "squat", seconds=10.0, seed=2)
    err = world_positions(s) - s.truth[:, None]
    medium = s.confidence == MEDIUM
    dist = np.linalg.norm(err, axis=-1)[medium]
    assert 5 < np.median(dist) < 40
    e = np.where(medium[..., None], err, 0.0)
    count = medium.sum(axis=0)[..., None]  # a joint never MEDIUM in a view has no mean to remove
    e = np.where(medium[..., None], e - e.sum(axis=0) / np.maximum(count, 1), np.nan)
    corr = np.nanmean(e[1:] * e[:-1]) / np.nanmean(e[1:] ** 2)
    assert corr > 0.6  # tracker smoothing: the noise is correlated over time


def test_reported_bones_keep_their_length_as_a_fitted_skeleton_does():
    """The real tracker's bones between two MEDIUM joints are a median 2.8 mm off their usual length;
    with noise drawn independently per joint they were 11 mm off."""
    s = simulate("paper3", "walk", seconds=10.0, seed=3)
    parents = np.asarray(sf.K4ABT_32.parents)[1:]
    for k in range(s.num_cameras):
        pos, conf = s.positions[:, k], s.confidence[:, k]
        tracked = (conf != tracker.NONE).any(axis=1)
        length = np.linalg.norm(pos[:, 1:] - pos[:, parents], axis=-1)
        true_length = np.linalg.norm(s.truth[:, 1:] - s.truth[:, parents], axis=-1)
        both = (conf[:, 1:] == MEDIUM) & (conf[:, parents] == MEDIUM) & tracked[:, None]
        off = np.abs(length - true_length)[both]
        assert 1.5 < np.median(off) < 4.0, (k, np.median(off))


def test_a_hidden_joint_between_seen_ones_is_bridged_not_held():
    """Hands crossed on the chest: a wrist hides behind the other forearm while its hand is seen.
    The LOW wrist sits near the truth (it was 285 mm off, held and relaxed to the rest pose)."""
    s = simulate("paper3", "hands_chest", seconds=20.0, seed=306)
    err = np.linalg.norm(world_positions(s) - s.truth[:, None], axis=-1)
    for side in ("LEFT", "RIGHT"):
        wrist, hand = J[f"WRIST_{side}"], J[f"HAND_{side}"]
        bridged = (s.confidence[:, :, wrist] == tracker.LOW) & (s.confidence[:, :, hand] == MEDIUM)
        assert bridged.sum() > 30, side
        assert np.median(err[:, :, wrist][bridged]) < 120, side


def test_noise_grows_with_distance():
    near = sf.Rig(np.stack([sf.rig.look_at([0, -1000, 1500], [0, -900, 0])]))
    far = sf.Rig(np.stack([sf.rig.look_at([0, -1000, 3500], [0, -900, 0])]))
    errs = []
    for rig in (near, far):
        s = simulate(rig, "idle", seconds=20.0, seed=1, stage_mm=(0.0, 0.0))
        medium = s.confidence[:, 0] == MEDIUM
        errs.append(np.median(np.linalg.norm(world_positions(s)[:, 0] - s.truth, axis=-1)[medium]))
    assert errs[1] > 1.3 * errs[0]


def test_low_positions_are_plausible_but_wrong_and_not_white_noise():
    s = simulate("ring:2", "hands_behind_back", seconds=14.0, seed=0)
    err = world_positions(s)[:, 0] - s.truth  # camera 0 (front) cannot see the hands
    low = s.confidence[:, 0, J["WRIST_LEFT"]] == LOW
    assert low.sum() > 60
    e = err[low, J["WRIST_LEFT"]]
    size = np.linalg.norm(e, axis=-1)
    assert 15 < np.median(size) < 400  # wrong, but an arm's length from the truth at most
    step = np.linalg.norm(np.diff(e, axis=0), axis=-1)
    assert np.median(step) < 0.3 * np.median(size)  # held/drifting, not redrawn each frame
    # the prediction stays attached to the body: the bone to the elbow keeps a plausible length
    pos = world_positions(s)[:, 0]
    forearm = np.linalg.norm(pos[low, J["WRIST_LEFT"]] - pos[low, J["ELBOW_LEFT"]], axis=-1)
    assert np.all((forearm > 100) & (forearm < 450))


def test_left_right_swaps_only_when_facing_away():
    s = simulate("ring:2", "turn", seconds=18.0, seed=3)
    assert s.metadata["swapped_share"] > 0.05
    # facing camera 0 (first seconds): its wrists are on the correct sides
    right_minus_left = s.positions[:30, 0, J["WRIST_RIGHT"], 0] - s.positions[:30, 0, J["WRIST_LEFT"], 0]
    assert np.all(right_minus_left < 0)  # the person's right is the camera's left (−x) when facing it


def test_body_ids_change_when_the_body_is_lost():
    ids = tracker.body_ids(np.array([[True], [True], [False], [True], [True]]), 0.0, np.random.default_rng(0))
    assert ids[:, 0].tolist() == [1, 1, -1, 2, 2]


def test_dropped_frames_are_missing_rows():
    model = tracker.TrackerModel.fitted()
    model.drop_share = 0.1
    s = simulate("paper3", "walk", seconds=10.0, seed=0, tracker=model)
    missing = s.timestamps_us == MISSING_TIMESTAMP_US
    assert 0.05 < missing.mean() < 0.15
    assert np.all(s.confidence[missing] == NONE)
    assert np.all(s.body_ids[missing] == -1)


def test_wired_timestamps_share_a_time_base_with_160us_depth_offsets():
    s = simulate("ring:4", "idle", seconds=4.0, seed=0)
    ts = s.timestamps_us.astype(np.int64)
    offsets = ts - ts[:, :1]
    np.testing.assert_allclose(np.median(offsets, axis=0), [0, 160, 320, 480], atol=12)  # 90 kHz: 11.1 µs steps
    np.testing.assert_allclose(np.diff(ts[:, 0]), 33333, atol=12)


def test_unsynchronised_timestamps_have_offsets_and_drift():
    capture, ts, _ = timing.capture_schedule(9000, 30.0, [0, 0, 0], "unsynchronised", np.random.default_rng(5))
    phase = capture - capture[:, :1]
    assert np.all(np.abs(phase) <= 1 / 60 + 1e-9)  # nearest frame: within half a period
    assert np.ptp(phase[:, 1]) > 1e-5 or np.ptp(phase[:, 2]) > 1e-5  # drift moves the phase
    assert np.abs(np.median(ts[:, 1] - ts[:, 0])) > 1000  # clocks not shared


def test_device_timestamps_are_90khz_ticks():
    np.testing.assert_array_equal(timing.device_timestamp_us(np.array([0.0, 1.0, 1 / 30])), [0, 1_000_000, 33333])


def test_bad_sync_and_bad_model_are_refused(tmp_path):
    with pytest.raises(sf.InputValueError, match="sync"):
        simulate("paper3", "walk", seconds=1.0, sync="ntp")
    path = tmp_path / "model.json"
    path.write_text('{"params": {"medium_noise_mm": 5, "warp_factor": 9}}')
    with pytest.raises(sf.InputValueError, match="warp_factor"):
        tracker.TrackerModel.load(path)
    path.write_text('{"params": {"noise_ar1": 1.5}}')
    with pytest.raises(sf.InputValueError, match="noise_ar1"):
        tracker.TrackerModel.load(path)


def test_model_round_trips_through_json(tmp_path):
    model = tracker.TrackerModel.fitted()
    model.save(tmp_path / "m.json", {"note": "test"})
    assert tracker.TrackerModel.load(tmp_path / "m.json") == model


def test_clock_metadata_predicts_the_device_timestamps():
    for sync in ("wired", "unsynchronised"):
        s = simulate("ring:3", "idle", seconds=20.0, seed=4, sync=sync)
        clocks = s.metadata["clocks"]
        tick_us = np.arange(s.num_frames) * 1e6 / 30
        for k in range(3):
            predicted = clocks["device_offset_us"][k] + clocks["device_rate"][k] * (tick_us - clocks["phase_us"][k])
            present = s.timestamps_us[:, k] >= 0
            # wired: the tick plus the depth delay; unsynchronised: the nearest frame, within half a
            # period; both quantised to 90 kHz ticks (11.1 µs)
            bound = 320 + 12 if sync == "wired" else 1e6 / 60 * 1.001 + 12
            assert np.max(np.abs(s.timestamps_us[present, k] - predicted[present])) <= bound
