"""BVH parsing, forward kinematics (golden against SciPy's Euler rotations) and the K4ABT mapping."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import skelfuse as sf
from skelfuse.errors import RecordingError
from skelfuse.io import bvh_to_k4abt, read_bvh

CLIPS = {
    # file: (frames, frame rate, rig map) from mocap_bvh/MANIFEST.md
    "npybvh_example_cmu.bvh": (75, 120.0, "cmu"),
    "AV_8Walk_Meredith_HVHA_Rep1.bvh": (1064, 120.0, "pymo_walk"),
    "test_mocapbank.bvh": (455, 30.0, "mocapbank"),
    "test_freebvh.bvh": (69, 30.0, "mixamo"),
}

TINY = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
  JOINT Leg
  {
    OFFSET 3 0 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 -8 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.04
1 2 3 10 20 30 40 50 60 -15 25 35
0 0 0 0 0 0 0 0 0 0 0 0
"""


def test_tiny_clip_matches_scipy_euler_composition(tmp_path):
    (tmp_path / "tiny.bvh").write_text(TINY)
    clip = read_bvh(tmp_path / "tiny.bvh")
    assert clip.names == ["Hips", "Spine", "Spine_EndSite", "Leg", "Leg_EndSite"]
    assert list(clip.parents) == [-1, 0, 1, 0, 3]
    assert clip.frame_rate_hz == pytest.approx(25.0)
    pos, rot = clip.forward_kinematics()
    # Intrinsic rotations in channel order = upper-case SciPy sequences.
    r_hips = Rotation.from_euler("ZXY", [10, 20, 30], degrees=True).as_matrix()
    r_spine = Rotation.from_euler("ZXY", [40, 50, 60], degrees=True).as_matrix()
    r_leg = Rotation.from_euler("XYZ", [-15, 25, 35], degrees=True).as_matrix()
    root = np.array([1.0, 2, 3])
    np.testing.assert_allclose(pos[0, 0], root)
    np.testing.assert_allclose(pos[0, 1], root + r_hips @ [0, 10, 0])
    np.testing.assert_allclose(pos[0, 2], pos[0, 1] + r_hips @ r_spine @ [0, 5, 0])
    np.testing.assert_allclose(pos[0, 4], root + r_hips @ [3, 0, 0] + r_hips @ r_leg @ [0, -8, 0])
    np.testing.assert_allclose(rot[0, 1], r_hips @ r_spine, atol=1e-12)
    np.testing.assert_allclose(pos[1], clip.rest_positions())


@pytest.mark.parametrize("name", sorted(CLIPS))
def test_real_clips_map_onto_k4abt(shared_data, name):
    frames, rate, rig = CLIPS[name]
    clip = read_bvh(shared_data("mocap_bvh", name))
    assert clip.num_frames == frames
    assert clip.frame_rate_hz == pytest.approx(rate, rel=1e-3)
    motion = bvh_to_k4abt(clip, height_mm=1700.0)
    p = motion.positions_mm
    names = list(sf.K4ABT_32.names)
    assert motion.rig == rig and p.shape == (frames, 32, 3) and p.dtype == np.float32
    assert np.all(np.isfinite(p))
    # y-down world, floor at 0: everything is at or above the floor, the head is highest.
    assert p[..., 1].max() == pytest.approx(0.0, abs=1e-3)
    head, pelvis, foot = names.index("HEAD"), names.index("PELVIS"), names.index("FOOT_LEFT")
    assert np.all(p[:, head, 1] < p[:, pelvis, 1]) and np.all(p[:, pelvis, 1] < p[:, foot, 1])
    assert 1300 < -p[0, head, 1] < 1900, "a 1.7 m person"
    # No zero-length bones (normalisation needs a direction for every bone).
    bones = sf.K4ABT_32.bones
    lengths = np.linalg.norm(p[:, bones[:, 1]] - p[:, bones[:, 0]], axis=-1)
    assert lengths.min() > 10.0
    # Left is left: the left shoulder is on the person's left (facing forward, y down).
    left = p[:, names.index("SHOULDER_LEFT")] - p[:, names.index("SHOULDER_RIGHT")]
    forward = p[:, names.index("NOSE")] - p[:, head]
    up = np.array([0.0, -1.0, 0.0])
    assert np.mean(np.einsum("ti,ti->t", np.cross(up, forward), left) > 0) > 0.9  # left = up x forward
    # Directly mapped joints move rigidly: thigh length is constant (forward kinematics is right).
    thigh = np.linalg.norm(p[:, names.index("KNEE_LEFT")] - p[:, names.index("HIP_LEFT")], axis=-1)
    assert thigh.std() < 1e-3 * thigh.mean()


def test_bad_bvh_names_the_line(tmp_path):
    cases = {
        "truncated-motion": (TINY.rsplit("\n", 2)[0] + "\n", r":28: Frames: says 2, the MOTION section has 1 lines"),
        "bad-channel": (
            TINY.replace("Zrotation Xrotation Yrotation\n  JOINT", "Zrotation Xrotation Wrotation\n  JOINT"),
            r":5: unknown channel 'Wrotation'",
        ),
        "short-row": (TINY.replace("-15 25 35", "-15 25"), r":28: motion frame 0: expected 12 channel values, got 11"),
        "bad-number": (TINY.replace("OFFSET 3 0 0", "OFFSET 3 zero 0"), r":17: OFFSET y: 'zero' is not a number"),
        "cut-hierarchy": (TINY[:120], r"file ends where"),
        "no-hierarchy": ("MOTION\n", r":1: expected 'HIERARCHY', got 'MOTION'"),
    }
    for name, (text, message) in cases.items():
        (tmp_path / f"{name}.bvh").write_text(text)
        with pytest.raises(RecordingError, match=message):
            read_bvh(tmp_path / f"{name}.bvh")


def test_unknown_rig_is_refused(tmp_path):
    (tmp_path / "tiny.bvh").write_text(TINY)
    with pytest.raises(RecordingError, match="no K4ABT name map fits this BVH skeleton; tried cmu"):
        bvh_to_k4abt(tmp_path / "tiny.bvh")


def test_face_offsets_are_the_simulators_skeleton():
    """One face geometry for retargeted clips and the simulated body (head frame: forward, up, left)."""
    from skelfuse.io.bvh_k4abt import FACE_OFFSETS_MM
    from skelfuse.sim import skeleton

    rest = skeleton.rest_offsets_mm(skeleton.REFERENCE_HEIGHT_MM)
    for name, (fwd, up, left) in FACE_OFFSETS_MM.items():
        x, y, z = rest[skeleton.J[name]]  # body frame: +x right, +y down, +z forward
        np.testing.assert_allclose((z, -y, -x), (fwd, up, left), atol=1e-9, err_msg=name)


@pytest.mark.parametrize("name", sorted(CLIPS))
def test_retargeted_face_is_where_the_real_tracker_puts_it(shared_data, name):
    """HEAD → NOSE / EYE / EAR distances of a retargeted clip match the real dual recording's medians."""
    names = list(sf.K4ABT_32.names)
    real = sf.io.read_k4abt_csv(shared_data("azure_kinect_dual_bodytracking_csv", "bjarne_trial", "01_master", "positions_3d.csv"))
    rp, rc = np.asarray(real.positions, np.float64), np.asarray(real.confidence)
    p = bvh_to_k4abt(read_bvh(shared_data("mocap_bvh", name)), height_mm=1750.0).positions_mm.astype(np.float64)
    head = names.index("HEAD")
    for joint in ("NOSE", "EYE_LEFT", "EAR_RIGHT"):
        j = names.index(joint)
        seen = (rc[:, head] >= 2) & (rc[:, j] >= 2)
        real_mm = np.median(np.linalg.norm(rp[seen, j] - rp[seen, head], axis=-1))
        clip_mm = np.median(np.linalg.norm(p[:, j] - p[:, head], axis=-1))
        assert clip_mm == pytest.approx(real_mm, rel=0.1), (joint, clip_mm, real_mm)


STAND_INS = {"mocapbank": ("THUMB_LEFT", "THUMB_RIGHT"), "pymo_walk": ("HANDTIP_LEFT", "HANDTIP_RIGHT")}


@pytest.mark.parametrize("name", sorted(CLIPS))
def test_joints_the_clip_does_not_record_are_named_stand_ins(shared_data, name):
    motion = bvh_to_k4abt(shared_data("mocap_bvh", name))
    assert motion.stand_ins == STAND_INS.get(motion.rig, ())
    names = list(sf.K4ABT_32.names)
    p = motion.positions_mm.astype(np.float64)
    for side in ("LEFT", "RIGHT"):
        wrist, hand, tip, thumb = (p[:, names.index(f"{j}_{side}")] for j in ("WRIST", "HAND", "HANDTIP", "THUMB"))
        # Why they are stand-ins: the rule puts them on the hand's own line, where no thumb is and
        # no finger tip need be; a recorded thumb leaves that line.
        direction = (tip - wrist) / np.linalg.norm(tip - wrist, axis=-1, keepdims=True)
        off = thumb - wrist
        off_line = np.linalg.norm(off - np.sum(off * direction, -1, keepdims=True) * direction, axis=-1)
        hand_off = hand - wrist
        hand_off_line = np.linalg.norm(hand_off - np.sum(hand_off * direction, -1, keepdims=True) * direction, axis=-1)
        if motion.rig == "mocapbank":
            assert off_line.max() < 1e-3, "mocapbank's thumb rule is on the line to the finger tips"
        elif motion.rig == "pymo_walk":
            assert hand_off_line.max() < 1e-3, "pymo's hand tip extends the wrist-hand line"
        else:
            assert np.median(off_line) > 10.0, f"{motion.rig} records the thumb off the hand's line"
