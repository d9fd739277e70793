"""Calibration from skeletons on hostile input (issue 22, items B-D): clips too short for the time
offset search, results that cannot be trusted (a warning from the API, exit status 3 from the CLI),
and the topology of the data rather than a 32-joint default."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from test_calibration_skeletons import DUAL, load_dual_set, observe, ring_rig, walking_person

import skelfuse as sf
from skelfuse.calibration import CalibrationWarning
from skelfuse.calibration.quality import MIN_TRUSTED_FRAMES
from skelfuse.cli import main

calibrate = sf.calibration.calibrate_from_skeletons


def two_views(ticks: int, seed: int = 0, joints: int = 32):
    rng = np.random.default_rng(seed)
    return observe(walking_person(rng, ticks, joints), ring_rig(2), rng)


# ----------------------------------------------------------------------------- B: short clips
# Decision: the time offset search shrinks to what the clip allows (every candidate lag keeps half
# the clip and 10 ticks overlapping), with a CalibrationWarning; a clip under 10 ticks is a
# CalibrationError saying what to record.
def test_clip_shorter_than_a_pair_needs_is_a_clear_error():
    with pytest.raises(sf.CalibrationError, match=r"the clip has 8 ticks; calibration needs at least 10 .*\(record"):
        calibrate(*two_views(8), max_offset_frames=10)


@pytest.mark.parametrize("ticks, searched", [(10, r"not searched \(cameras taken as synchronised\)"), (15, r"searched up to ±5 ticks")])
def test_clip_as_short_as_the_offset_search_shrinks_the_search_and_says_so(ticks, searched):
    with pytest.warns(CalibrationWarning, match=rf"the clip has {ticks} ticks: time offsets {searched} instead of ±10"):
        rig = calibrate(*two_views(ticks), max_offset_frames=10)
    assert rig.residuals["trusted"] is False  # and so few ticks are never trusted (item C)
    assert abs(rig.residuals["time_offset_frames"]["1"]) <= 5


@pytest.mark.parametrize("bad", [-1, 2.5, True])
def test_offset_search_bound_must_be_a_whole_number_of_ticks(bad):
    with pytest.raises(sf.InputValueError, match="max_offset_frames: expected a whole number of ticks >= 0"):
        calibrate(*two_views(100), max_offset_frames=bad)


# ----------------------------------------------------------------------------- C: poor results
def test_a_good_real_calibration_is_trusted_without_a_warning(shared_data):
    with warnings.catch_warnings():
        warnings.simplefilter("error", sf.SkelfuseWarning)
        rig = calibrate(*load_dual_set(shared_data, "01"))
    assert rig.residuals["trusted"] is True and rig.residuals["warnings"] == []


def test_recordings_of_different_moments_are_a_poor_calibration(shared_data):
    """01_master with 02_sub (the hostile tester's kind of mistake): the fit converges, its views do not agree."""
    d = shared_data(DUAL, "bjarne_trial")
    recs = [sf.io.read_k4abt_csv(d / n / "positions_3d.csv", orientations=False) for n in ("01_master", "02_sub")]
    session = sf.io.match_frames(recs, tolerance_us=8_000, min_cameras=2)
    with pytest.warns(CalibrationWarning, match=r"poor calibration: after the fit the cameras' views disagree by a median \d+ mm") as caught:
        rig = calibrate(session.positions, session.confidence, topology=session.topology)
    assert rig.residuals["trusted"] is False and rig.residuals["median_mm"] > 60
    assert any("at the edge of the search" in str(w.message) for w in caught)
    assert rig.residuals["warnings"]


def test_few_shared_ticks_are_not_trusted():
    with pytest.warns(CalibrationWarning, match=rf"cameras 0 and 1 share only 40 ticks .* trusted from {MIN_TRUSTED_FRAMES}"):
        rig = calibrate(*two_views(40), max_offset_frames=0)
    assert rig.residuals["trusted"] is False


def test_a_camera_that_disagrees_with_the_others_is_named():
    rng = np.random.default_rng(5)
    pos, conf = observe(walking_person(rng, 400), ring_rig(3), rng)
    pos[:, 2] = np.roll(pos[:, 2], 150, axis=0)  # camera 2's recording is of other moments
    with pytest.warns(CalibrationWarning) as caught:
        rig = calibrate(pos, conf, max_offset_frames=0)
    messages = [str(w.message) for w in caught]
    assert any(m.startswith("camera 2 disagrees with the others by a median") for m in messages), messages
    assert not any(m.startswith(("camera 0 disagrees", "camera 1 disagrees")) for m in messages), messages
    assert rig.residuals["trusted"] is False


def test_cli_writes_a_poor_rig_exits_3_and_check_does_not_blame_a_camera(shared_data, tmp_path, capsys):
    d = shared_data(DUAL, "bjarne_trial")
    rig_path = tmp_path / "poor.json"
    assert main(["calibrate", "skeletons", str(d / "01_master"), str(d / "02_sub"), "-o", str(rig_path)]) == 3
    err = capsys.readouterr().err
    assert "warning: poor calibration" in err and "cannot be trusted" in err and "exit status 3" in err
    rig = sf.Rig.load(rig_path)
    assert rig.residuals["trusted"] is False and rig.residuals["warnings"]
    assert main(["calibrate", "check", "--rig", str(rig_path), str(d / "03_master"), str(d / "03_sub")]) == 3
    captured = capsys.readouterr()
    assert captured.out.startswith("the rig was a poor calibration") and "cannot tell which camera moved" in captured.err


# ----------------------------------------------------------------------------- D: the data's topology
def test_kinect_v2_data_gets_its_own_topology_and_its_swap_check():
    rng = np.random.default_rng(2)
    pos, conf = observe(walking_person(rng, 300, joints=25), ring_rig(2), rng, noise_mm=5)
    perm = sf.calibration.skeletons.mirror_permutation(sf.KINECT_V2_25, 25)
    assert (perm != np.arange(25)).sum() == 20  # 10 left/right pairs
    swapped = np.arange(0, 300, 4)
    pos[swapped, 1] = pos[swapped, 1][:, perm]
    for topology in (None, sf.KINECT_V2_25):  # None: the known topology with 25 joints
        rig = calibrate(pos, conf, topology=topology)
        assert rig.residuals["swapped_frames_excluded"] >= 0.9 * len(swapped)


def test_a_topology_of_another_joint_count_is_refused():
    pos, conf = two_views(100, joints=25)
    with pytest.raises(sf.TopologyError, match=r"topology: k4abt_32 has 32 joints but positions have 25; pass the data's own topology"):
        calibrate(pos, conf, topology=sf.K4ABT_32)
    rig = sf.Rig(ring_rig(2))
    with pytest.raises(sf.TopologyError, match="has 32 joints but positions have 25"):
        sf.calibration.floor_frame(rig, pos, conf, topology=sf.K4ABT_32)
