"""What a simulated camera can see: segment distances, self-occlusion, field of view and range."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import skelfuse as sf
from skelfuse.sim import cameras, occlusion, simulate
from skelfuse.sim.skeleton import J

NONE, LOW, MEDIUM = 0, 1, 2
vec = st.lists(st.floats(-1000, 1000), min_size=3, max_size=3).map(np.array)


@settings(max_examples=60, deadline=None)
@given(vec, vec, vec, vec)
def test_segment_distance_matches_dense_sampling(p1, q1, p2, q2):
    """Golden: brute force over 400×400 points of both segments bounds the closed form from above.

    Tolerance 0.1 mm: nearly parallel segments (sin² of the angle < 1e-9) take the parallel branch,
    exact to ~3e-5 × length — far below the tens of mm of a capsule radius.
    """
    if np.linalg.norm(q1 - p1) < 1 or np.linalg.norm(q2 - p2) < 1:
        return
    s = np.linspace(0, 1, 400)[:, None]
    a, b = p1 + s * (q1 - p1), p2 + s * (q2 - p2)
    brute = np.min(np.linalg.norm(a[:, None] - b[None], axis=-1))
    got = float(occlusion.segment_distance(p1, q1, p2, q2))
    step = (np.linalg.norm(q1 - p1) + np.linalg.norm(q2 - p2)) / 399
    assert got <= brute + 0.1
    assert brute - got <= step


def test_segment_distance_of_parallel_and_crossing_segments():
    o = np.zeros(3)
    x = np.array([1.0, 0, 0])
    assert occlusion.segment_distance(o, x * 10, o + [0, 5, 0], x * 10 + [0, 5, 0]) == pytest.approx(5.0)
    assert occlusion.segment_distance(np.array([-5.0, 0, 0]), np.array([5.0, 0, 0]), np.array([0, -5.0, 3]), np.array([0, 5.0, 3])) == pytest.approx(3.0)


def test_joint_behind_the_torso_is_low_for_the_camera_it_hides_from_and_medium_for_the_other():
    # ring:2: camera 0 in front of the person, camera 1 behind; hands held behind the back
    s = simulate("ring:2", "hands_behind_back", seconds=7.0, seed=0)
    held = slice(int(2.5 * 30), int(4.5 * 30))
    for wrist in ("WRIST_LEFT", "WRIST_RIGHT"):
        front, back = s.confidence[held, 0, J[wrist]], s.confidence[held, 1, J[wrist]]
        assert np.mean(front == LOW) > 0.9, wrist
        assert np.mean(back == MEDIUM) > 0.9, wrist
    # and the nose the other way round
    assert np.mean(s.confidence[held, 0, J["NOSE"]] == MEDIUM) > 0.9
    assert np.mean(s.confidence[held, 1, J["NOSE"]] == LOW) > 0.9


def test_ray_casting_against_a_torso_directly():
    rest = simulate("single", "idle", seconds=0.1).truth.astype(np.float64)
    pelvis = rest[0, J["PELVIS"]]
    front, back = pelvis + [0, -300, 2500], pelvis + [0, -300, -2500]
    hidden = occlusion.occluded(rest[:1], np.stack([front, back]), 1750.0)
    # from behind, the nose is hidden by the head; from the front the nose is visible
    assert not hidden[0, 0, J["NOSE"]] and hidden[0, 1, J["NOSE"]]
    # joints inside the torso are seen through its surface from both sides
    assert not hidden[0, :, J["SPINE_CHEST"]].any()


def test_out_of_range_joints_are_none():
    far = sf.Rig(np.stack([sf.rig.look_at([0, -1000, 4500], [0, -900, 0])]))
    s = simulate(far, "idle", seconds=1.0, seed=0)  # 4.5 m: beyond NFOV unbinned's 3.86 m
    assert np.all(s.confidence == NONE)
    binned = simulate(far, "idle", seconds=1.0, seed=0, depth_mode="NFOV_2X2BINNED")  # reaches 5.46 m
    assert np.mean(binned.confidence != NONE) > 0.9


def test_joints_outside_the_field_of_view_are_none():
    # a camera 1 m in front at chest height, NFOV: the feet fall below the 32.5° half-angle
    rig = sf.Rig(np.stack([sf.rig.look_at([0, -1300, 1000], [0, -1300, 0])]))
    s = simulate(rig, "idle", seconds=1.0, seed=0)
    assert np.all(s.confidence[:, 0, J["FOOT_LEFT"]] == NONE)
    assert np.all(s.confidence[:, 0, J["SPINE_CHEST"]] == MEDIUM)


def test_in_view_of_depth_modes():
    nfov, wfov = cameras.depth_mode("NFOV_UNBINNED"), cameras.depth_mode("wfov_2x2binned")
    pts = np.array([[0, 0, 2000], [0, 0, 400], [0, 0, 4000], [2000 * np.tan(np.radians(40)), 0, 2000], [0, 0, -2000.0]])
    np.testing.assert_array_equal(cameras.in_view(pts, nfov), [True, False, False, False, False])
    np.testing.assert_array_equal(cameras.in_view(pts, wfov), [True, True, False, True, False])


def test_named_rigs():
    paper3 = cameras.make_rig("paper3")
    assert paper3.num_cameras == 3 and paper3.world_frame == "floor"
    centres = paper3.camera_positions_mm()
    np.testing.assert_allclose(np.hypot(centres[:, 0], centres[:, 2]), cameras.RING_RADIUS_MM)
    np.testing.assert_allclose(centres[:, 1], -cameras.CAMERA_HEIGHT_MM)
    assert [c.depth_delay_us for c in paper3.cameras] == [0, 160, 320]
    assert cameras.make_rig("ring:5").num_cameras == 5
    dual = cameras.make_rig("dual_real")
    rel = np.linalg.inv(dual.world_from_camera[0]) @ dual.world_from_camera[1]
    angle = np.degrees(np.arccos((np.trace(rel[:3, :3]) - 1) / 2))
    assert angle == pytest.approx(48, abs=1.5)
    assert np.linalg.norm(rel[:3, 3]) == pytest.approx(1320, abs=30)
    assert dual.cameras[1].depth_delay_us == 967  # as measured between the recording's cameras


@pytest.mark.parametrize("name", ["ring:0", "ring:x", "hexagon", "ring:11"])
def test_bad_rig_names_are_refused(name):
    with pytest.raises(sf.InputValueError, match="rig"):
        cameras.make_rig(name)


def test_bad_depth_mode_is_refused():
    with pytest.raises(sf.InputValueError, match="depth mode"):
        cameras.make_rig("paper3", depth_mode_name="PASSIVE_IR")


def test_mounting_height_and_tilt():
    rig = cameras.make_rig("ring:2", camera_height_mm=2200.0, tilt_down_deg=25.0, radius_mm=3000.0)
    centres = rig.camera_positions_mm()
    np.testing.assert_allclose(centres[:, 1], -2200.0)
    axis = rig.world_from_camera[:, :3, 2]
    np.testing.assert_allclose(np.degrees(np.arcsin(axis[:, 1])), 25.0, atol=1e-9)  # +y is down
    np.testing.assert_allclose(np.hypot(centres[:, 0], centres[:, 2]), 3000.0)
    with pytest.raises(sf.InputValueError, match="tilt"):
        cameras.make_rig("paper3", tilt_down_deg=95.0)
