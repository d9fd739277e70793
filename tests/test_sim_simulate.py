"""``sf.sim.simulate``: the session it returns, determinism, rigs, and bad arguments."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

import skelfuse as sf
from skelfuse.session import Session
from skelfuse.sim.skeleton import J

MEDIUM = 2


def test_session_shapes_and_dtypes():
    s = sf.sim.simulate(rig="paper3", motion="walk", seconds=2.0, fps=30, seed=0)
    assert isinstance(s, Session)
    assert s.positions.shape == (60, 3, 32, 3) and s.positions.dtype == np.float32
    assert s.confidence.shape == (60, 3, 32) and s.confidence.dtype == np.uint8
    assert s.timestamps_us.shape == (60, 3) and s.timestamps_us.dtype == np.int64
    assert s.truth.shape == (60, 32, 3) and s.truth.dtype == np.float32
    assert s.body_ids.shape == (60, 3)
    assert s.rig.num_cameras == 3 and s.topology.name == sf.K4ABT_32.name
    assert set(np.unique(s.confidence)) <= {0, 1, 2}
    assert np.all(np.isfinite(s.positions))
    assert s.metadata["motion"] == "walk" and s.metadata["seed"] == 0


def test_positions_are_in_the_camera_frames():
    """MEDIUM joints mapped back to the world with the rig land on the truth (tracker noise only)."""
    s = sf.sim.simulate("paper3", "arms", seconds=4.0, seed=1)
    for k in range(3):
        world = sf.transform_points(s.rig.world_from_camera[k], np.ascontiguousarray(s.positions[:, k]))
        medium = s.confidence[:, k] == MEDIUM
        err = np.linalg.norm(world - s.truth, axis=-1)[medium]
        assert np.median(err) < 30, (k, np.median(err))
        # the camera looks at the person: depth (+z) between 1 and 4 m
        z = s.positions[:, k, J["PELVIS"], 2][s.confidence[:, k, J["PELVIS"]] == MEDIUM]
        assert np.all((z > 1000) & (z < 4000))


def test_world_is_y_down_with_the_floor_at_zero():
    s = sf.sim.simulate("paper3", "squat", seconds=3.0, seed=0)
    assert s.truth[..., 1].max() <= 1e-3
    assert np.all(s.truth[:, J["HEAD"], 1] < s.truth[:, J["PELVIS"], 1])  # the head is above (smaller y)
    assert s.rig.world_frame == "floor" and sf.sim.FLOOR_Y_MM == 0.0


def test_same_seed_same_session_other_seed_other_session():
    a = sf.sim.simulate("ring:3", "walk,squat", seconds=4.0, seed=7, sync="unsynchronised")
    b = sf.sim.simulate("ring:3", "walk,squat", seconds=4.0, seed=7, sync="unsynchronised")
    c = sf.sim.simulate("ring:3", "walk,squat", seconds=4.0, seed=8, sync="unsynchronised")
    for name in ("positions", "confidence", "timestamps_us", "truth", "body_ids"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.positions, c.positions)


def test_motion_lists_and_strings_are_the_same():
    a = sf.sim.simulate("single", ["squat", "arms"], seconds=3.0, seed=0)
    b = sf.sim.simulate("single", "squat, arms", seconds=3.0, seed=0)
    np.testing.assert_array_equal(a.truth, b.truth)


def test_any_rig_works_and_the_person_stands_where_asked():
    rig = sf.Rig(np.stack([sf.rig.look_at([2000, -1200, 0], [0, -900, 0]), sf.rig.look_at([-2000, -1200, 0], [0, -900, 0])]))
    s = sf.sim.simulate(rig, "idle", seconds=1.0, seed=0)
    np.testing.assert_allclose(s.truth[0, J["PELVIS"], [0, 2]], [0, 0], atol=40)
    moved = sf.sim.simulate(rig, "idle", seconds=1.0, seed=0, stage_mm=(300.0, -200.0))
    np.testing.assert_allclose(moved.truth[0, J["PELVIS"], [0, 2]], [300, -200], atol=40)
    assert sf.sim.make_rig("dual_real").num_cameras == 2


def test_a_rig_whose_world_is_a_camera_frame_needs_its_floor():
    # world = camera 0's frame, a level camera 1 m above the floor looking at the person 2.5 m away
    rig = sf.Rig(np.stack([np.eye(4), sf.rig.look_at([2500, 0, 2500], [0, 100, 2500])]))
    s = sf.sim.simulate(rig, "idle", seconds=1.0, floor_y_mm=1000.0)
    assert 920 < s.truth[..., 1].max() <= 1000.0  # feet on that floor (joints sit above the soles)
    pelvis = s.truth[0, J["PELVIS"]]
    np.testing.assert_allclose(pelvis[[0, 2]], [0, 2500], atol=60)  # where the axes cross
    assert np.mean(s.confidence == MEDIUM) > 0.7


def test_fps_changes_the_tick_rate():
    s = sf.sim.simulate("single", "walk", seconds=2.0, fps=15, seed=0)
    assert s.num_frames == 30
    np.testing.assert_allclose(np.diff(s.timestamps_us[:, 0]), 66667, atol=12)


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"motion": "breakdance"}, sf.InputValueError, "unknown"),
        ({"motion": ""}, sf.InputValueError, "at least one"),
        ({"rig": 3}, sf.RigError, "rig"),
        ({"rig": "ring:99"}, sf.InputValueError, "1..10"),
        ({"seconds": 0.01}, sf.InputValueError, "seconds"),
        ({"fps": 0}, sf.InputValueError, "fps"),
        ({"height_mm": 300}, sf.InputValueError, "height"),
        ({"stage_mm": (1.0, float("nan"))}, sf.InputValueError, "stage_mm"),
        ({"floor_y_mm": float("inf")}, sf.InputValueError, "floor_y_mm"),
    ],
)
def test_bad_arguments_get_clear_errors(kwargs, error, match):
    with pytest.raises(error, match=match):
        sf.sim.simulate(**{"seconds": 1.0, **kwargs})


@settings(max_examples=15, deadline=None)
@given(
    st.sampled_from(["single", "dual_real", "paper3", "ring:4"]),
    st.lists(st.sampled_from(sf.sim.motion_names()), min_size=1, max_size=3),
    st.integers(0, 2**31 - 1),
    st.sampled_from(["wired", "unsynchronised"]),
    st.sampled_from([15, 30]),
)
# Found by hypothesis: a free-running camera whose first frame fell before its clock's zero.
@example("paper3", ["arms"], 6364069, "unsynchronised", 15)
def test_any_configuration_gives_a_consistent_session(rig, motions, seed, sync, fps):
    s = sf.sim.simulate(rig, motions, seconds=1.5, fps=fps, seed=seed, sync=sync)
    assert set(np.unique(s.confidence)) <= {0, 1, 2}
    assert np.all(np.isfinite(s.positions)) and np.all(np.isfinite(s.truth))
    assert s.truth[..., 1].max() <= 1e-3
    no_body = s.body_ids < 0
    np.testing.assert_array_equal(no_body, np.all(s.confidence == 0, axis=-1))
    dropped = s.timestamps_us < 0
    assert np.all(no_body[dropped])
    for k in range(s.num_cameras):
        ts = s.timestamps_us[~dropped[:, k], k]
        assert np.all(np.diff(ts) > 0)  # device time runs forwards
