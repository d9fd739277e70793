"""Floor-aligned world frame: from the feet (RANSAC plane) or from an IMU gravity vector."""

from __future__ import annotations

import numpy as np
import pytest

import skelfuse as sf
from skelfuse.calibration.geometry import apply, invert
from skelfuse.calibration.world import floor_frame
from skelfuse.rig import look_at

FEET = [sf.K4ABT_32.names.index(n) for n in ("FOOT_LEFT", "FOOT_RIGHT")]


def scene(rng, ticks=200):
    """Truth world z-up, floor z = 0; two cameras 1.5 m high looking down at a walking person."""
    world_from_camera = np.stack(
        [
            look_at([0, -3000, 1500], [0, 0, 800], up=(0, 0, 1)),
            look_at([2500, -1500, 1500], [0, 0, 800], up=(0, 0, 1)),
        ]
    )
    j = len(sf.K4ABT_32.names)
    people = np.zeros((ticks, j, 3))
    for t in range(ticks):
        centre = np.array([800 * np.sin(0.03 * t), 600 * np.cos(0.02 * t), 0.0])
        people[t] = centre + rng.normal(0, [150, 150, 1], (j, 3)) + [0, 0, 900]
        people[t, FEET] = (
            centre + [[-120, 0, 60], [120, 0, 60]] + rng.normal(0, 5, (2, 3))
        )  # feet 60 mm above the floor
        if t % 5 == 0:
            people[t, FEET[0], 2] += 250  # a lifted foot now and then
    pos = np.stack([apply(invert(m), people) for m in world_from_camera], axis=1).astype(np.float32)
    conf = np.full(pos.shape[:3], 2, np.uint8)
    # the rig as calibration gives it: world = camera 0's frame
    rig = sf.Rig(np.stack([invert(world_from_camera[0]) @ m for m in world_from_camera]))
    return world_from_camera, rig, pos, conf


def test_floor_from_the_feet():
    rng = np.random.default_rng(0)
    truth, rig, pos, conf = scene(rng)
    floor = floor_frame(rig, pos, conf)
    assert floor.world_frame == "floor"
    for k in range(2):
        # height above the plane of the foot joints (60 mm above the true floor)
        assert floor.world_from_camera[k][2, 3] == pytest.approx(1500 - 60, abs=10)
        up_in_cam = floor.world_from_camera[k][:3, :3].T @ [0, 0, 1]
        true_up = truth[k][:3, :3].T @ [0, 0, 1]
        assert np.degrees(np.arccos(np.clip(up_in_cam @ true_up, -1, 1))) < 0.5
    assert floor.world_from_camera[0][:2, 3] == pytest.approx([0, 0], abs=1e-6)
    assert floor.residuals["floor"]["rms_mm"] < 15


def test_floor_with_imu_gravity():
    rng = np.random.default_rng(1)
    truth, rig, pos, conf = scene(rng)
    gravity_in_cam0 = truth[0][:3, :3].T @ [0, 0, -1.0]
    floor = floor_frame(rig, pos, conf, gravity_in_camera=gravity_in_cam0 * 9.81)
    up_in_cam1 = floor.world_from_camera[1][:3, :3].T @ [0, 0, 1]
    assert up_in_cam1 == pytest.approx(truth[1][:3, :3].T @ [0, 0, 1], abs=1e-6)
    assert floor.residuals["floor"]["gravity_given"]


def test_feet_in_one_spot_cannot_define_a_floor():
    rng = np.random.default_rng(2)
    _, rig, pos, conf = scene(rng, ticks=50)
    pos[:] = pos[:1]  # nobody moves
    with pytest.raises(sf.CalibrationError, match="too small an area"):
        floor_frame(rig, pos, conf)


def test_real_squat_recording_is_refused_as_a_floor(shared_data):
    """The subject squats in place: his feet are two spots, a line, so no floor plane (clear error)."""
    d = shared_data("azure_kinect_dual_bodytracking_csv", "bjarne_trial")
    recs = [sf.io.read_k4abt_csv(d / f"01_{r}" / "positions_3d.csv", orientations=False) for r in ("master", "sub")]
    s = sf.io.match_frames(recs, tolerance_us=8_000, min_cameras=2)
    rig = sf.calibration.calibrate_from_skeletons(s.positions, s.confidence)
    with pytest.raises(sf.CalibrationError, match="walking around the room, or give the IMU.s gravity .gravity_in_camera; on the command line --gravity X,Y,Z"):
        floor_frame(rig, s.positions, s.confidence)
    # with gravity known, the feet only set the height of the floor
    gravity_in_master = np.array([0.0, 1.0, 0.0])  # assume the master stands level (no IMU in this data)
    floor = floor_frame(rig, s.positions, s.confidence, gravity_in_camera=gravity_in_master)
    assert 500 < floor.world_from_camera[0][2, 3] < 3000
