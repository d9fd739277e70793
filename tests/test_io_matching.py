"""Frame matching: the real wired-sync pair, a NumPy nearest-neighbour reference, offsets, drops, streaming."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import skelfuse as sf
from skelfuse import _core
from skelfuse.errors import InputValueError, RecordingError
from skelfuse.io import Recording, main_person, match_frames, read_k4abt_csv

DUAL = "azure_kinect_dual_bodytracking_csv/bjarne_trial"
J = len(sf.K4ABT_32.names)


def _recording(timestamps_us, body_ids=None, z_mm=2000.0):
    n = len(timestamps_us)
    positions = np.zeros((n, J, 3), np.float32)
    positions[..., 2] = z_mm
    positions[:, :, 0] = np.arange(n)[:, None]  # row number in x, to check gathering
    return Recording(
        timestamps_us=np.asarray(timestamps_us, np.int64),
        body_ids=np.ones(n, np.int64) if body_ids is None else np.asarray(body_ids),
        positions=positions,
        confidence=np.full((n, J), 2, np.uint8),
    )


def test_real_set_01_every_master_frame_pairs_within_2ms(shared_data):
    master = read_k4abt_csv(shared_data(DUAL, "01_master"))
    sub = read_k4abt_csv(shared_data(DUAL, "01_sub"))
    session = match_frames([master, sub], tolerance_us=2_000)
    m = session.metadata["matching"]
    assert m["matched"] == [862, 862]
    assert m["unmatched"] == [0, 943 - 862]
    assert session.num_frames == 943 and session.num_cameras == 2
    both = np.all(session.timestamps_us >= 0, axis=1)
    dt = np.abs(session.timestamps_us[both, 1] - session.timestamps_us[both, 0])
    assert dt.max() <= 2_000
    assert abs(np.median(dt) - 967) <= 5, "MANIFEST: median |dt| 967 us"
    # Missing cameras are NONE with NaN positions and -1 timestamps.
    lonely = ~both
    assert np.all(session.confidence[lonely, 0] == 0)
    assert np.all(np.isnan(session.positions[lonely, 0]))
    assert np.all(session.timestamps_us[lonely, 0] == -1)
    np.testing.assert_array_equal(session.positions[both, 0], master.positions)


@pytest.mark.parametrize("set_id", ["02", "03"])
def test_real_sets_02_03_pair_almost_every_frame(shared_data, set_id):
    master = read_k4abt_csv(shared_data(DUAL, f"{set_id}_master"))
    sub = read_k4abt_csv(shared_data(DUAL, f"{set_id}_sub"))
    m = match_frames([master, sub]).metadata["matching"]
    assert m["matched"][0] >= 0.97 * min(master.num_rows, sub.num_rows)
    assert m["frames"] == [master.num_rows, sub.num_rows]


def _nearest_reference(a_us, b_us, tolerance_us):
    """Brute-force NumPy reference for two cameras: a's frame i pairs with b's nearest frame if within tolerance."""
    pairs = {}
    for i, t in enumerate(a_us):
        j = int(np.argmin(np.abs(b_us - t)))
        if abs(b_us[j] - t) <= tolerance_us:
            pairs[i] = j
    return pairs


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(2, 60),
    start_b=st.integers(-100_000, 100_000),
    offset=st.integers(-5_000, 5_000),
    seed=st.integers(0, 2**31),
)
def test_pairs_match_a_nearest_neighbour_reference(n, start_b, offset, seed):
    rng = np.random.default_rng(seed)
    period = 33_333
    a = np.arange(n) * period + rng.integers(-400, 400, n)
    b = start_b - start_b % period + offset + np.arange(n) * period + rng.integers(-400, 400, n)
    keep_a, keep_b = rng.random(n) > 0.2, rng.random(n) > 0.2
    keep_a[0] = keep_b[0] = True
    a, b = np.sort(a[keep_a]), np.sort(b[keep_b])
    ticks, idx, counts = _core.match_timestamps([a, b], tolerance_us=3_000, offsets_us=[0, offset])
    got = {int(i): int(j) for i, j in idx if i >= 0 and j >= 0}
    assert got == _nearest_reference(a, b - offset, 3_000)
    assert counts["frames"] == [len(a), len(b)]
    assert sum(counts["matched"]) + sum(counts["unmatched"]) == len(a) + len(b)


def test_offsets_pair_a_delayed_subordinate():
    a = _recording(np.arange(10) * 33_333)
    b = _recording(np.arange(10) * 33_333 + 16_000)  # 16 ms: no pairs without the offset
    assert match_frames([a, b]).metadata["matching"]["complete_ticks"] == 0
    s = match_frames([a, b], offsets_us=[0, 16_000])
    assert s.metadata["matching"]["complete_ticks"] == 10
    np.testing.assert_array_equal(s.timestamps_us[:, 1] - s.timestamps_us[:, 0], 16_000)


def test_dropped_frames_and_min_cameras():
    a = _recording(np.arange(6) * 33_333)
    b = _recording(np.delete(np.arange(6) * 33_333 + 500, [2, 4]))
    s = match_frames([a, b])
    assert s.num_frames == 6
    assert list(np.flatnonzero(s.timestamps_us[:, 1] < 0)) == [2, 4]
    # gathered rows land in the right ticks: x holds the row number of each camera's recording
    np.testing.assert_array_equal(s.positions[[0, 1, 3, 5], 1, 0, 0], [0, 1, 2, 3])
    s2 = match_frames([a, b], min_cameras=2)
    assert s2.num_frames == 4 and s2.metadata["matching"]["dropped"] == [2, 0]


def test_three_cameras_different_lengths():
    a = _recording(np.arange(5) * 33_333 + 10_000)
    b = _recording(np.arange(2, 9) * 33_333 + 10_700)
    c = _recording(np.arange(0, 3) * 33_333 + 9_100)
    s = match_frames([a, b, c])
    present = (s.timestamps_us >= 0).sum(axis=1)
    assert s.num_frames == 9
    assert list(present) == [2, 2, 3, 2, 2, 1, 1, 1, 1]


def test_several_bodies_are_reduced_to_the_main_person():
    ts = np.repeat(np.arange(4) * 33_333, 2)
    rec = _recording(ts, body_ids=[5, 9] * 4)
    rec.positions[rec.body_ids == 9, :, 2] = 1200.0  # body 9 is closer: it wins the tie
    main = main_person(rec)
    assert main.body_id_counts() == {9: 4}
    # Without a rig, camera 0's two bodies cannot be told apart from camera 1's one: refused,
    # unless the body to keep is named.
    other = _recording(np.arange(4) * 33_333 + 100)
    with pytest.raises(RecordingError, match=r"several people and no rig .*\[1\.0, 0\.0\].*body_ids="):
        match_frames([rec, other])
    s = match_frames([rec, other], body_ids=[9, None])
    assert np.all(s.body_ids[:, 0] == 9) and s.metadata["people"]["method"] == "body_ids"
    with pytest.raises(InputValueError, match=r"body_ids\[0\] = 4: <memory> has no body 4; its body ids .* are \{5: 4, 9: 4\}"):
        match_frames([rec, other], body_ids=[4, None])


def test_main_person_follows_a_new_id_when_the_old_one_is_gone():
    # Person tracked as id 1 for 5 frames, lost, re-found as id 2; a bystander (id 3) in 2 frames.
    ts = [0, 1, 2, 2, 3, 4, 5, 5, 6]
    ids = [1, 1, 1, 3, 1, 1, 2, 3, 2]
    main = main_person(_recording(np.asarray(ts) * 33_333, body_ids=ids))
    assert list(main.body_ids) == [1, 1, 1, 1, 1, 2, 2]
    assert main.metadata["main_person"] == [1, 2]


def test_bad_parameters_are_clear_errors():
    a = _recording(np.arange(5) * 33_333)
    with pytest.raises(InputValueError, match="not below half the frame period"):
        match_frames([a, a], tolerance_us=20_000)
    with pytest.raises(InputValueError, match="negative timestamp -5 us"):
        match_frames([a, _recording([-5, 33_000])])
    with pytest.raises(InputValueError, match="needs at least one recording"):
        match_frames([])
    with pytest.raises(InputValueError, match=r"offsets_us: expected 2 entries"):
        match_frames([a, a], offsets_us=[0])
    with pytest.raises(InputValueError, match="reference camera 5 is out of range"):
        match_frames([a, a], reference=5)
    with pytest.raises(RecordingError, match="camera 1: frame 2 has timestamp 10 us, not after"):
        _core.match_timestamps([np.array([0, 10]), np.array([0, 10, 10])])


def test_streaming_matcher_from_python():
    from skelfuse.io import streaming_matcher

    m = streaming_matcher(2, tolerance_us=2_000, deadline_us=50_000)
    m.push(0, 0, "a0")
    assert m.pop_tick() is None
    m.push(1, 900, {"frame": 0})
    time_us, frames = m.pop_tick()
    assert time_us == 0 and frames == [(0, "a0"), (900, {"frame": 0})]
    m.push(0, 33_333, "a1")
    assert m.pop_tick() is None
    time_us, frames = m.pop_tick(now_us=33_333 + 50_000)
    assert frames == [(33_333, "a1"), None]
    assert m.counts["deadline_ticks"] == 1 and m.num_pending == 0
    with pytest.raises(RecordingError, match="not after the previous"):
        m.push(0, 100, "late")
