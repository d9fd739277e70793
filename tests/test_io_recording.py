"""Recording: validation, row selection, equality, and main_person's invariants (property-based)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import skelfuse as sf
from skelfuse.errors import RecordingError, ShapeError
from skelfuse.io import Recording, main_person

J = len(sf.K4ABT_32.names)


def _rec(ts, ids, z=None):
    n = len(ts)
    pos = np.zeros((n, J, 3), np.float32)
    pos[:, :, 2] = 2000.0 if z is None else np.asarray(z, np.float32)[:, None]
    return Recording(np.asarray(ts), np.asarray(ids), pos, np.full((n, J), 2, np.uint8))


def test_shapes_and_time_order_are_checked():
    with pytest.raises(ShapeError, match=r"Recording.positions: expected shape \(2, 32, 3\), got \(2, 31, 3\)"):
        Recording(np.zeros(2), np.zeros(2), np.zeros((2, 31, 3)), np.zeros((2, 32)))
    with pytest.raises(ShapeError, match="orientations"):
        Recording(np.zeros(1), np.zeros(1), np.zeros((1, J, 3)), np.zeros((1, J)), orientations=np.zeros((1, J, 3)))
    with pytest.raises(RecordingError, match=r"timestamps go backwards at row 2 \(20 us then 10 us\)"):
        _rec([0, 20, 10], [1, 1, 1])


def test_take_keeps_frames_it_empties_as_empty_frames():
    rec = _rec([0, 0, 10, 20], [1, 2, 1, 1])
    sub = rec.take(rec.body_ids == 2)
    assert list(sub.timestamps_us) == [0]
    assert list(sub.empty_timestamps_us) == [10, 20]
    assert list(sub.all_frame_timestamps_us()) == list(rec.all_frame_timestamps_us())
    assert not sub.equals(rec) and rec.equals(rec.take(np.arange(4)))


@settings(max_examples=80, deadline=None)
@given(
    frames=st.lists(st.lists(st.integers(1, 5), min_size=0, max_size=3, unique=True), min_size=1, max_size=30),
    seed=st.integers(0, 1000),
)
def test_main_person_keeps_one_body_in_every_frame_that_had_one(frames, seed):
    ts = [t * 33_333 for t, ids in enumerate(frames) for _ in ids]
    ids = [i for f in frames for i in f]
    z = np.random.default_rng(seed).uniform(500, 4000, len(ids))
    rec = _rec(ts, ids, z)
    main = main_person(rec)
    assert main.has_one_body_per_frame()
    np.testing.assert_array_equal(main.timestamps_us, np.unique(rec.timestamps_us))
    counts = rec.body_id_counts()
    for t, body in zip(main.timestamps_us, main.body_ids):
        present = rec.body_ids[rec.timestamps_us == t]
        assert counts[int(body)] == max(counts[int(b)] for b in present), "the longest-tracked body present wins"
