"""The Bandai Namco motion dataset (shared/data/mocap_bvh_bandai_namco, CC BY-NC 4.0, read in place):
its K4ABT map, the simulator on its clips, maps of one's own, the error for a skeleton no map fits,
and the training recipe that mixes its clips with procedural motions."""

from __future__ import annotations

import re

import numpy as np
import pytest

import skelfuse as sf
from skelfuse.io import bvh_to_k4abt
from skelfuse.io.bvh_k4abt import BANDAI_NAMCO, as_rig_map

DATA = "mocap_bvh_bandai_namco"
NAMES = list(sf.K4ABT_32.names)
INDEX = {n: i for i, n in enumerate(NAMES)}
PARENT = {int(b): int(a) for a, b in sf.K4ABT_32.bones}
CLIPS = [
    ("dataset-1", "dataset-1_walk_normal_001.bvh"),
    ("dataset-1", "dataset-1_run_active_001.bvh"),
    ("dataset-1", "dataset-1_bow_normal_001.bvh"),
    ("dataset-1", "dataset-1_bye_happy_001.bvh"),
    ("dataset-2", "dataset-2_walk_normal_001.bvh"),
    ("dataset-2", "dataset-2_raise-up-left-hand_normal_001.bvh"),
]
#: The one bone off by more than 40 %: the skeleton's shoulder joints are 20 cm apart (the K4ABT
#: reference's 37 cm), its clavicle bone 57 mm against 142-154 mm (measured on all 235 clips).
NARROW = {"SHOULDER_LEFT", "SHOULDER_RIGHT"}
STAND_INS = ("HANDTIP_LEFT", "THUMB_LEFT", "HANDTIP_RIGHT", "THUMB_RIGHT")


@pytest.mark.parametrize("folder,name", CLIPS)
def test_bandai_clips_map_onto_k4abt(shared_data, folder, name):
    motion = bvh_to_k4abt(shared_data(DATA, folder, name), height_mm=1750.0)
    p = motion.positions_mm.astype(np.float64)
    assert motion.rig == "bandai_namco" and p.shape[1:] == (32, 3) and np.all(np.isfinite(p))
    assert motion.frame_rate_hz == pytest.approx(30.0, rel=1e-3)
    assert motion.stand_ins == STAND_INS
    # Bone lengths: within 40 % of the K4ABT reference (units: cm scaled to a 1.75 m person).
    ref = np.asarray(sf.K4ABT_32.reference_bone_lengths_mm)
    for j in range(1, 32):
        length = np.median(np.linalg.norm(p[:, j] - p[:, PARENT[j]], axis=-1))
        low, high = (0.3, 0.5) if NAMES[j] in NARROW else (0.6, 1.4)
        assert low * ref[j] < length < high * ref[j], (NAMES[j], length, ref[j])
    # Upright: head above the pelvis (y down) in every frame, the feet at the floor. The head is 1.40-1.45 m
    # up (the skeleton's trunk is short for its legs; the simulator gives the body its own proportions).
    assert np.all(p[:, INDEX["HEAD"], 1] < p[:, INDEX["PELVIS"], 1])
    assert p[..., 1].max() == pytest.approx(0.0, abs=1e-3)
    feet = p[:, [INDEX["FOOT_LEFT"], INDEX["FOOT_RIGHT"]], 1].max(axis=1)
    assert np.median(feet) > -60.0, "one foot is on the floor most of the time"
    assert 1300 < np.median(-p[:, INDEX["HEAD"], 1]) < 1900
    # Not mirrored: the left shoulder and hip are on the person's left (up x face forward), where the
    # head is level enough for the face to say where forward is (a deep bow points it at the floor).
    forward = p[:, INDEX["NOSE"]] - p[:, INDEX["HEAD"]]
    level = np.hypot(forward[:, 0], forward[:, 2]) > 0.7 * np.linalg.norm(forward, axis=-1)
    assert level.mean() > 0.5
    left = np.cross([0.0, -1.0, 0.0], forward)
    for a, b in (("SHOULDER_LEFT", "SHOULDER_RIGHT"), ("HIP_LEFT", "HIP_RIGHT")):
        assert np.mean(np.einsum("ti,ti->t", left, p[:, INDEX[a]] - p[:, INDEX[b]])[level] > 0) > 0.95, a


def test_left_hand_is_the_one_raised(shared_data):
    """Labels not swapped: in raise-up-left-hand the left wrist goes above the head, the right stays low."""
    p = bvh_to_k4abt(shared_data(DATA, "dataset-2", "dataset-2_raise-up-left-hand_normal_001.bvh")).positions_mm
    above_head = p[:, INDEX["HEAD"], 1] - p[:, [INDEX["WRIST_LEFT"], INDEX["WRIST_RIGHT"]], 1].T  # > 0: wrist higher
    assert above_head[0].max() > 50.0 and above_head[1].max() < -300.0


def test_hand_follows_the_recorded_wrist(shared_data):
    """HAND comes from the wrist's rotation, not the forearm's line: waving bends it off that line."""
    p = bvh_to_k4abt(shared_data(DATA, "dataset-1", "dataset-1_bye_normal_001.bvh")).positions_mm.astype(np.float64)
    for side in ("LEFT", "RIGHT"):
        forearm = p[:, INDEX[f"WRIST_{side}"]] - p[:, INDEX[f"ELBOW_{side}"]]
        hand = p[:, INDEX[f"HAND_{side}"]] - p[:, INDEX[f"WRIST_{side}"]]
        cos = np.einsum("ti,ti->t", forearm, hand) / np.linalg.norm(forearm, axis=-1) / np.linalg.norm(hand, axis=-1)
        bend = np.degrees(np.arccos(np.clip(cos, -1, 1)))
        assert bend.max() - bend.min() > 3.0, side
        np.testing.assert_allclose(np.linalg.norm(hand, axis=-1), 105.0, rtol=1e-3)


def test_simulate_a_bandai_clip(shared_data):
    path = shared_data(DATA, "dataset-1", "dataset-1_walk_normal_001.bvh")
    s = sf.sim.simulate("paper3", path, seconds=2.0, seed=0)
    assert s.truth.shape == (60, 32, 3) and np.all(np.isfinite(s.truth)) and np.all(np.isfinite(s.positions))
    assert s.truth[..., 1].max() <= 1.0
    assert 1450 < -s.truth[:, INDEX["HEAD"], 1].min() < 1900
    assert s.metadata["truth_stand_ins"] == list(STAND_INS)
    assert np.mean(s.confidence == 2) > 0.5


def renamed(text: str, mapping: dict[str, str]) -> str:
    for old, new in mapping.items():
        text = re.sub(rf"\b{re.escape(old)}\b", new, text)
    return text


def test_unknown_skeleton_error_lists_missing_joints_and_how_to_map(shared_data, tmp_path):
    text = shared_data(DATA, "dataset-2", "dataset-2_raise-up-left-hand_normal_001.bvh").read_text()
    path = tmp_path / "renamed.bvh"
    path.write_text(renamed(text, {"UpperArm_L": "Arm_L", "LowerArm_L": "Forearm_L", "Toes_R": "Ball_R"}))
    with pytest.raises(sf.RecordingError) as err:
        bvh_to_k4abt(path)
    message = str(err.value)
    assert "renamed.bvh: no K4ABT name map fits this BVH skeleton" in message
    assert "Closest, bandai_namco: K4ABT joints not found: SHOULDER_LEFT (no joint 'UpperArm_L')" in message
    assert "ELBOW_LEFT (no joint 'LowerArm_L')" in message and "FOOT_RIGHT (no joint 'Toes_R')" in message
    assert "WRIST_LEFT" not in message.split("The clip's joints")[0], "the wrist is still found"
    assert "Arm_L" in message, "the clip's own joint names are listed"
    assert "rig_map=" in message and "RigMap" in message
    # The simulator raises the same error.
    with pytest.raises(sf.RecordingError, match="K4ABT joints not found: SHOULDER_LEFT"):
        sf.sim.simulate("single", str(path), seconds=1.0)


def test_map_of_ones_own(shared_data, tmp_path):
    text = shared_data(DATA, "dataset-2", "dataset-2_raise-up-left-hand_normal_001.bvh").read_text()
    path = tmp_path / "renamed.bvh"
    path.write_text(renamed(text, {"UpperArm_L": "Arm_L", "LowerArm_L": "Forearm_L"}))
    reference = bvh_to_k4abt(shared_data(DATA, "dataset-2", "dataset-2_raise-up-left-hand_normal_001.bvh"))
    # A RigMap: the built-in one with the two names changed gives the same positions.
    joints = {**BANDAI_NAMCO.joints, "SHOULDER_LEFT": "Arm_L", "ELBOW_LEFT": "Forearm_L"}
    own = bvh_to_k4abt(path, rig_map=BANDAI_NAMCO.__class__(**{**BANDAI_NAMCO.__dict__, "name": "mine", "joints": joints}))
    assert own.rig == "mine"
    np.testing.assert_array_equal(own.positions_mm, reference.positions_mm)
    # A dict K4ABT name -> BVH joint works on a skeleton whose zero pose stands: the tiny mixamo-like
    # clip of test_io_bvh with renamed joints; the hands become stand-ins.
    clip_path = shared_data("mocap_bvh", "test_freebvh.bvh")
    names = {"Hips": "root", "LeftArm": "l_arm", "LeftForeArm": "l_forearm"}
    text = clip_path.read_text(encoding="utf-8-sig").replace("mixamorig:", "")
    mine = tmp_path / "mine.bvh"
    mine.write_text(renamed(text, names))
    base = bvh_to_k4abt(clip_path)
    mapping = {k4: names.get(bvh, bvh) for k4, bvh in sf.io.RIG_MAPS[1].joints.items()}
    for k4 in ("HAND_LEFT", "HANDTIP_LEFT", "THUMB_LEFT", "HAND_RIGHT", "HANDTIP_RIGHT", "THUMB_RIGHT"):
        del mapping[k4]
    mapping["HEAD"] = ("lerp", "Head", "HeadTop_End", 0.5)
    rig = as_rig_map(mapping, name="mine")
    assert rig.stand_ins == ("HAND_LEFT", "HANDTIP_LEFT", "THUMB_LEFT", "HAND_RIGHT", "HANDTIP_RIGHT", "THUMB_RIGHT")
    with pytest.raises(sf.RecordingError, match="K4ABT joints not found"):
        bvh_to_k4abt(mine)  # no built-in map knows 'root'
    out = bvh_to_k4abt(mine, rig_map=mapping)
    assert out.stand_ins == rig.stand_ins
    body = [INDEX[n] for n in NAMES if n not in rig.stand_ins]
    np.testing.assert_allclose(out.positions_mm[:, body], base.positions_mm[:, body], atol=1e-3)
    s = sf.sim.simulate("single", str(mine), seconds=1.0, seed=0, rig_map=mapping)
    assert np.all(np.isfinite(s.truth)) and s.metadata["truth_stand_ins"] == list(rig.stand_ins)
    # A map that does not fit names what it lacks; a bad dict is refused up front.
    with pytest.raises(sf.RecordingError, match=r"rig map mine2 does not fit .*NECK \(no joint 'Nope'\)"):
        bvh_to_k4abt(mine, rig_map=as_rig_map({**mapping, "NECK": "Nope"}, name="mine2"))
    with pytest.raises(sf.errors.InputValueError, match=r"\['TAIL'\] are not K4ABT joint names"):
        bvh_to_k4abt(mine, rig_map={**mapping, "TAIL": "Hips"})
    with pytest.raises(sf.errors.InputValueError, match="only a .bvh motion takes a rig map"):
        sf.sim.simulate("single", "walk", seconds=1.0, rig_map=mapping)


def test_training_recipe_mixes_real_clips(shared_data):
    from skelfuse.training.recipes import bandai_namco_split, simulated_sessions

    folder = shared_data(DATA)
    train, held_out = bandai_namco_split(folder)
    assert len(train) + len(held_out) == 235 and len(held_out) == 47
    assert not set(train) & set(held_out)
    assert all("_guide_" in c or "_raise-up-left-hand_" in c or "_old_" in c or "_elderly_" in c for c in held_out)
    clips = [c for c in train if c.endswith(("walk_normal_001.bvh", "bow_happy_001.bvh"))]
    assert len(clips) == 3  # dataset-1 and dataset-2 walks, the dataset-1 bow
    sessions = simulated_sessions("single", 600, ["walk", "squat", *clips], seed=3, real_share=0.5)
    assert [s.metadata["motion"] for s in sessions] == ["walk", "squat", *clips]
    frames = [len(s) for s in sessions]
    assert frames[:2] == [150, 150] and frames[2:] == [100, 100, 100]
    assert sessions[2].metadata["truth_stand_ins"] == list(STAND_INS)
    # The clip's stand-ins are not learned; the recorded joints are.
    from skelfuse.training.datasets import session_targets

    _, mask = session_targets(sessions[2], "truth", sf.K4ABT_32)
    mask = mask.reshape(len(sessions[2]), 32, 3)
    assert not mask[:, [INDEX[n] for n in STAND_INS]].any() and mask[:, INDEX["HAND_LEFT"]].all()
    assert len(sf.training.from_session(sessions[2], "truth")) == 100
    # A folder counts as its clips; names alone are the recipe as before (no clip sessions).
    d2 = simulated_sessions("single", 140, [folder / "dataset-2"], seed=0)
    assert len(d2) == 70 and all(len(s) == 2 for s in d2)
    names_only = simulated_sessions("single", 120, ["walk", "squat", "idle"], seed=1)
    assert [s.metadata["motion"] for s in names_only][:3] == ["walk", "squat", "idle"] and len(names_only) == 6


def test_dict_map_on_a_skeleton_whose_zero_pose_does_not_stand(shared_data):
    """A dict cannot say how the Bandai zero pose stands: refused with what to give instead."""
    path = shared_data(DATA, "dataset-2", "dataset-2_walk_normal_001.bvh")
    with pytest.raises(sf.RecordingError, match="does not stand upright.*stature= and head_axes="):
        bvh_to_k4abt(path, rig_map=dict(BANDAI_NAMCO.joints))
