"""Hostile files get the errors the docs promise (RecordingError, RigError, InputValueError: all
SkelfuseError), naming the file and the place, never a bare OverflowError, RecursionError,
ValueError or ZeroDivisionError (issue 22, item 7)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import skelfuse as sf


def test_offline_json_timestamp_beyond_64_bits(tmp_path):
    path = tmp_path / "big.json"
    path.write_text(json.dumps({"frames": [{"timestamp_usec": 2**70, "frame_id": 0, "num_bodies": 0, "bodies": []}],
                                "joint_names": list(sf.K4ABT_32.names)}))
    with pytest.raises(sf.RecordingError, match=r"big.json: frames\[0\].timestamp_usec: \d+ does not fit a 64-bit integer"):
        sf.io.read_offline_json(path)


def bvh(path, depth: int, frames: str = "1") -> None:
    lines = ["HIERARCHY", "ROOT j0", "{", "OFFSET 0 0 0", "CHANNELS 3 Xposition Yposition Zposition"]
    for i in range(1, depth):
        lines += [f"JOINT j{i}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    lines += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * depth
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: 0.033", " ".join(["0"] * (3 + 3 * (depth - 1)))]
    path.write_text("\n".join(lines) + "\n")


def test_bvh_nested_thousands_deep_and_a_frame_count_that_is_no_number(tmp_path):
    bvh(tmp_path / "deep.bvh", 5000)
    with pytest.raises(sf.RecordingError, match=r"deep.bvh:\d+: joints nested more than 200 deep"):
        sf.io.read_bvh(tmp_path / "deep.bvh")
    bvh(tmp_path / "ok.bvh", 3)
    assert sf.io.read_bvh(tmp_path / "ok.bvh").motion.shape == (1, 9)
    bvh(tmp_path / "sq.bvh", 3, frames="²")
    with pytest.raises(sf.RecordingError, match="Frames: '²' is not a frame count"):
        sf.io.read_bvh(tmp_path / "sq.bvh")


def test_rig_file_with_a_delay_that_is_no_number(tmp_path):
    d = sf.Rig(np.eye(4)[None]).to_dict()
    for bad in ["x", True, float("nan"), 1e30]:
        d["cameras"][0]["depth_delay_us"] = bad
        (tmp_path / "rig.json").write_text(json.dumps(d))
        with pytest.raises(sf.RigError, match=r"cameras\[0\].depth_delay_us: expected microseconds"):
            sf.Rig.load(tmp_path / "rig.json")
    d["cameras"][0]["depth_delay_us"] = 160
    (tmp_path / "rig.json").write_text(json.dumps(d))
    assert sf.Rig.load(tmp_path / "rig.json").cameras[0].depth_delay_us == 160


def test_ntu_frame_rate_of_zero(tmp_path):
    with pytest.raises(sf.InputValueError, match=r"frame_rate_hz: expected a frame rate in \(0, 10000\] Hz, got 0"):
        sf.io.read_ntu_skeleton(tmp_path / "x.skeleton", frame_rate_hz=0)
