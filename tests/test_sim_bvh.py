"""BVH-driven simulation on the real motion-capture clips of shared/data/mocap_bvh."""

from __future__ import annotations

import numpy as np
import pytest

import skelfuse as sf
from skelfuse.sim import bvh as sim_bvh
from skelfuse.sim.skeleton import PARENTS, J, rest_offsets_mm

CLIPS = ["AV_8Walk_Meredith_HVHA_Rep1.bvh", "npybvh_example_cmu.bvh", "test_freebvh.bvh", "test_mocapbank.bvh"]


@pytest.mark.parametrize("clip", CLIPS)
def test_real_clip_drives_a_valid_session(shared_data, clip):
    path = shared_data("mocap_bvh", clip)
    s = sf.sim.simulate("paper3", path, seconds=6.0, seed=0)
    assert s.positions.shape == (180, 3, 32, 3) and np.all(np.isfinite(s.truth))
    assert s.truth[..., 1].max() <= 1.0  # nobody below the floor (y down, floor at 0)
    height = -s.truth[:, J["HEAD"], 1].min()
    assert 1450 < height < 1900  # scaled to a 1.75 m person (HEAD is below the crown)
    pelvis = s.truth[:, J["PELVIS"]]
    assert np.max(np.hypot(pelvis[:, 0], pelvis[:, 2])) < 1600  # stays on the stage, in view
    # every camera tracks the person most of the time, and the views are mostly MEDIUM overall
    assert np.mean(s.confidence == 2) > 0.5
    assert s.metadata["motion"].endswith(clip)


def test_walk_clip_moves_and_placement_is_rigid(shared_data):
    path = shared_data("mocap_bvh", "AV_8Walk_Meredith_HVHA_Rep1.bvh")
    s = sf.sim.simulate("paper3", path, seconds=6.0, seed=0)  # shorter than the clip: no cross-fade
    pelvis = s.truth[:, J["PELVIS"]]
    assert np.sum(np.linalg.norm(np.diff(pelvis[:, [0, 2]], axis=0), axis=-1)) > 2000
    # the body is the simulator's skeleton: every bone has its length at the session's height ...
    parents = np.asarray(PARENTS)
    bones = s.truth[:, 1:] - s.truth[:, parents[1:]]
    lengths = np.linalg.norm(bones, axis=-1)
    expected = np.linalg.norm(rest_offsets_mm(s.metadata["height_mm"]), axis=-1)[1:]
    np.testing.assert_allclose(lengths, np.broadcast_to(expected, lengths.shape), rtol=1e-4)
    # ... and the clip's bone directions: placing it on the stage only turns it about the vertical,
    # so the angle between two bones is the clip's at the same instant (frame 0: no interpolation)
    clip = sf.io.bvh_to_k4abt(path).positions_mm.astype(np.float64)
    clip_bones = clip[:1, 1:] - clip[:1, parents[1:]]
    unit = lambda b: b / np.linalg.norm(b, axis=-1, keepdims=True)  # noqa: E731
    a, b = unit(bones[:1]), unit(clip_bones)
    np.testing.assert_allclose(np.einsum("tbx,tcx->tbc", a, a), np.einsum("tbx,tcx->tbc", b, b), atol=1e-4)


def test_long_sessions_loop_the_clip_smoothly(shared_data):
    path = shared_data("mocap_bvh", "test_freebvh.bvh")  # 2.3 s
    s = sf.sim.simulate("single", path, seconds=8.0, seed=0)
    speed = np.linalg.norm(np.diff(s.truth, axis=0), axis=-1) * 30 / 1000
    assert speed.max() < 10.0  # the cross-fade leaves no teleport


def test_body_frames_follow_the_hips():
    right = np.zeros((1, 32, 3))
    right[0, J["HIP_RIGHT"]] = [-100, 0, 0]  # the person's right at world −x: facing +z
    right[0, J["HIP_LEFT"]] = [100, 0, 0]
    frame = sim_bvh.body_frames(right)[0]
    np.testing.assert_allclose(frame[:, 2], [0, 0, -1])  # forward = right × down
    np.testing.assert_allclose(frame @ frame.T, np.eye(3), atol=1e-12)


def test_bad_bvh_path_is_a_recording_error(tmp_path):
    bad = tmp_path / "broken.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n")
    with pytest.raises(sf.RecordingError, match="broken.bvh"):
        sf.sim.simulate("single", str(bad), seconds=1.0)


def test_stand_in_joints_are_not_scored_nor_learned(shared_data):
    from skelfuse.evaluation import evaluate
    from skelfuse.training.datasets import session_targets

    s = sf.sim.simulate("paper3", shared_data("mocap_bvh", "test_mocapbank.bvh"), seconds=3.0, seed=0)
    stand_ins = ["THUMB_LEFT", "THUMB_RIGHT"]
    assert s.metadata["truth_stand_ins"] == stand_ins
    idx = [J[n] for n in stand_ins]
    measured = s.measured_truth()
    assert np.all(np.isnan(measured[:, idx])) and np.all(np.isfinite(s.truth)), "the body stays whole"
    others = np.setdiff1d(np.arange(32), idx)
    np.testing.assert_array_equal(measured[:, others], s.truth[:, others])
    result = evaluate(None, s)
    assert result["session"]["truth_stand_ins"] == stand_ins
    for metrics in result["methods"].values():
        assert metrics["per_joint_mm"]["THUMB_LEFT"] is None and metrics["per_joint_mm"]["HAND_LEFT"] is not None
    _, mask = session_targets(s, "truth", sf.K4ABT_32)
    mask = mask.reshape(len(s), 32, 3)
    assert not mask[:, idx].any() and mask[:, others].all()
    # A built-in motion records every joint.
    walk = sf.sim.simulate("paper3", "walk", seconds=1.0, seed=0)
    assert walk.metadata["truth_stand_ins"] == [] and np.array_equal(walk.measured_truth(), walk.truth)


def test_unknown_stand_in_names_are_refused():
    s = sf.sim.simulate("paper3", "walk", seconds=1.0, seed=0)
    s.metadata["truth_stand_ins"] = ["THUMB_LEFT", "TAIL"]
    with pytest.raises(sf.errors.InputValueError, match=r"expected joint names of k4abt_32, got \['TAIL'\]"):
        s.measured_truth()
