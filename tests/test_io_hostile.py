"""Hostile files get the errors the docs promise (RecordingError, RigError, InputValueError: all
SkelfuseError), naming the file and the place, never a bare OverflowError, RecursionError,
ValueError or ZeroDivisionError (issue 22, item 7)."""

from __future__ import annotations

import json
import warnings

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


# ----------------------------------------------------------------------------- issue 22, item A: silent garbage
# Decision: a tracked joint (confidence >= LOW) with a position that is NaN, inf or beyond ±1e6 mm
# (1e39 is float32 inf) is a corrupt file: RecordingError naming the file and the line (CSV, NTU,
# BVH), the JSON path (offline JSON) or the byte offset (session). Only where the format itself
# writes "no position" as null and stores no confidence (the SDK's JSON) is the joint set to NONE,
# with a RecordingWarning naming the first place. NONE joints may hold anything.
GARBAGE = ["nan", "inf", "-inf", "1e39"]
J32 = len(sf.K4ABT_32.names)


def k4abt_csv_with(tmp_path, cell: str, confidence: int = 2) -> object:
    """A two-row K4ABT CSV whose second row has ``cell`` as SHOULDER_LEFT (x) and that confidence."""
    rec = sf.io.Recording(
        timestamps_us=[0, 33_333], body_ids=[1, 1], positions=np.ones((2, J32, 3)), confidence=np.full((2, J32), 2)
    )
    sf.io.write_k4abt_csv(rec, tmp_path / "positions_3d.csv")
    header, first, second = (tmp_path / "positions_3d.csv").read_text().splitlines()
    shoulder = 2 + 4 * sf.K4ABT_32.names.index("SHOULDER_LEFT")
    cells = second.split(";")
    cells[shoulder], cells[shoulder + 1] = str(confidence), cell
    (tmp_path / "positions_3d.csv").write_text("\n".join([header, first, ";".join(cells)]) + "\n")
    return tmp_path / "positions_3d.csv"


@pytest.mark.parametrize("cell", GARBAGE)
def test_csv_tracked_joint_with_garbage_names_line_and_joint(tmp_path, cell):
    path = k4abt_csv_with(tmp_path, cell)
    with pytest.raises(sf.RecordingError, match=r"positions_3d.csv:3: joint SHOULDER_LEFT \(columns \d+-\d+\): position \(.*\) mm "
                       r"with confidence 2: expected a finite position within ±1e\+06 mm"):
        sf.io.read_k4abt_csv(path)


@pytest.mark.parametrize("cell", GARBAGE)
def test_csv_none_joint_may_hold_anything_and_reads_as_nan(tmp_path, cell):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no float32 overflow warning either
        rec = sf.io.read_k4abt_csv(k4abt_csv_with(tmp_path, cell, confidence=0))
    joint = sf.K4ABT_32.names.index("SHOULDER_LEFT")
    assert rec.confidence[1, joint] == 0 and np.isnan(rec.positions[1, joint]).all()


def offline_json_with(tmp_path, value, *, stored_confidence: bool) -> object:
    body = {"body_id": 1, "joint_positions": [[1.0, 2.0, 3.0]] * J32, "joint_orientations": [[1.0, 0, 0, 0]] * J32}
    if stored_confidence:
        body["joint_confidences"] = [2] * J32
    body["joint_positions"] = [list(p) for p in body["joint_positions"]]
    body["joint_positions"][4][1] = value
    doc = {"frames": [{"timestamp_usec": 0, "num_bodies": 1, "bodies": [body]}], "joint_names": list(sf.K4ABT_32.names)}
    (tmp_path / "o.json").write_text(json.dumps(doc))
    return tmp_path / "o.json"


@pytest.mark.parametrize("stored_confidence", [True, False])
@pytest.mark.parametrize(
    "value, message",
    [
        (True, r"frames\[0\]\.bodies\[0\]\.joint_positions\[4\]\[1\]: expected a number or null, got true"),
        ("12", r"frames\[0\]\.bodies\[0\]\.joint_positions\[4\]\[1\]: expected a number or null, got \"12\""),
        (float("inf"), r"frames\[0\]\.bodies\[0\]\.joint_positions\[4\]: expected a finite position .* got \(1, inf, 3\) mm"),
        (1e39, r"frames\[0\]\.bodies\[0\]\.joint_positions\[4\]: expected a finite position .* got \(1, 1e\+39, 3\) mm"),
        (10**400, r"frames\[0\]\.bodies\[0\]\.joint_positions: expected 32 entries of 3 numbers"),
    ],
    ids=["true", "string", "inf", "1e39", "int-beyond-float"],
)
def test_offline_json_garbage_on_a_tracked_joint_names_the_json_path(tmp_path, value, message, stored_confidence):
    with pytest.raises(sf.RecordingError, match=r"o.json: " + message):
        sf.io.read_offline_json(offline_json_with(tmp_path, value, stored_confidence=stored_confidence))


def test_offline_json_null_position(tmp_path):
    # stored confidence says MEDIUM but there is no position: the file contradicts itself
    with pytest.raises(sf.RecordingError, match=r"joint_positions\[4\]: expected a finite position .* got null in .* stored confidence 2"):
        sf.io.read_offline_json(offline_json_with(tmp_path, None, stored_confidence=True))
    # the SDK stores no confidence: null is its NaN, the joint becomes NONE, and a warning says where
    with pytest.warns(sf.RecordingWarning, match=r"o.json: 1 joint\(s\) have a null position .* set to NONE \(first: .*joint_positions\[4\]\)"):
        rec = sf.io.read_offline_json(offline_json_with(tmp_path, None, stored_confidence=False))
    assert rec.confidence[0, 4] == 0 and (rec.confidence[0, :4] == 2).all()


def ntu_file(path, x_token: str, tracking_state: int = 2) -> None:
    joints = [" ".join(["0.1", "0.2", "3.0"] + ["0"] * 4 + ["1", "0", "0", "0"] + ["2"])] * 25
    joints[3] = " ".join([x_token, "0.2", "3.0"] + ["0"] * 4 + ["1", "0", "0", "0"] + [str(tracking_state)])
    path.write_text("\n".join(["1", "1", "7 0 1 2 1 2 0 0.1 -0.2 2", "25", *joints]) + "\n")


@pytest.mark.parametrize("token", GARBAGE)
def test_ntu_tracked_joint_with_garbage_names_the_line(tmp_path, token):
    ntu_file(tmp_path / "g.skeleton", token)
    with pytest.raises(sf.RecordingError, match=r"g.skeleton:8: joint 3 \(trackingState 2\): position .* expected a finite position"):
        sf.io.read_ntu_skeleton(tmp_path / "g.skeleton")
    ntu_file(tmp_path / "n.skeleton", token, tracking_state=0)  # NotTracked: may hold anything
    assert sf.io.read_ntu_skeleton(tmp_path / "n.skeleton").confidence[0, 3] == 0


def bvh_text(frame_time: str = "0.033", motion: str = "0 0 0 0 0 0 0 0 0", offset: str = "0 1 0") -> str:
    return "\n".join([
        "HIERARCHY", "ROOT a", "{", "OFFSET 0 0 0", "CHANNELS 3 Xposition Yposition Zposition",
        "JOINT b", "{", f"OFFSET {offset}", "CHANNELS 3 Zrotation Xrotation Yrotation",
        "JOINT c", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Xrotation Yrotation",
        "End Site", "{", "OFFSET 0 1 0", "}", "}", "}", "}",
        "MOTION", "Frames: 1", f"Frame Time: {frame_time}", motion,
    ]) + "\n"  # fmt: skip


@pytest.mark.parametrize("token", GARBAGE)
def test_bvh_garbage_numbers_name_the_line(tmp_path, token):
    path = tmp_path / "g.bvh"
    path.write_text(bvh_text(motion=f"0 0 0 0 {token} 0 0 0 0"))
    with pytest.raises(sf.RecordingError, match=rf"g.bvh:24: motion frame 0, channel 5: expected a finite number within ±1e\+06, got '{token}'"):
        sf.io.read_bvh(path)
    path.write_text(bvh_text(offset=f"0 {token} 0"))
    with pytest.raises(sf.RecordingError, match=rf"g.bvh:8: OFFSET y: expected a finite number within ±1e\+06, got '{token}'"):
        sf.io.read_bvh(path)


@pytest.mark.parametrize("frame_time", ["inf", "nan", "0", "-0.033", "1e-300", "1e9"])
def test_bvh_frame_time_out_of_range_names_the_line(tmp_path, frame_time):
    (tmp_path / "t.bvh").write_text(bvh_text(frame_time=frame_time))
    with pytest.raises(sf.RecordingError, match=rf"t.bvh:23: Frame Time: expected seconds in \[0.0001, 60\] .* got '{frame_time}'"):
        sf.io.read_bvh(tmp_path / "t.bvh")
    (tmp_path / "ok.bvh").write_text(bvh_text(frame_time="0.0083333"))
    assert sf.io.read_bvh(tmp_path / "ok.bvh").frame_rate_hz == pytest.approx(120.0, rel=1e-4)


def session_with_one_frame(tmp_path, positions: np.ndarray, confidence: np.ndarray):
    """A valid one-frame session file, and the byte offset of the frame's payload in it."""
    from skelfuse.io import _framecodec as codec

    path = tmp_path / "s.mcap"
    with sf.io.SessionWriter(path) as writer:
        writer.write_camera_frame(0, 1_000, positions, confidence, [1])
    payload = codec.encode_camera_frame(codec.CameraFrame(0, 0, 1_000, -1, np.array([1]), positions[None], confidence[None], None))
    raw = path.read_bytes()
    offset = raw.find(payload[codec._CAMERA_HEADER.size :])  # the bodies (the header's sequence number may differ)
    assert offset > 0
    return path, bytearray(raw), offset


def test_session_with_confidence_nine_or_a_nan_on_a_tracked_joint_names_the_byte(tmp_path):
    positions = np.full((J32, 3), 1000.0, np.float32)
    path, raw, bodies = session_with_one_frame(tmp_path, positions, np.full(J32, 2, np.uint8))
    confidence_at = bodies + 8 + J32 * 12  # body_id, positions, then the confidences
    raw[confidence_at + 7] = 9
    path.write_bytes(bytes(raw))
    with pytest.raises(sf.RecordingError, match=r"s.mcap: byte \d+ \(message record\): camera 0 body 0 joint 7: confidence 9, expected a level 0..3"):
        sf.io.read_session(path)
    raw[confidence_at + 7] = 2
    raw[bodies + 8 + 7 * 12 : bodies + 8 + 7 * 12 + 4] = np.float32(np.nan).tobytes()
    path.write_bytes(bytes(raw))
    with pytest.raises(sf.RecordingError, match=r"byte \d+ \(message record\): camera 0 body 0 joint 7: position \(nan, 1000, 1000\) mm with confidence 2"):
        sf.io.read_session(path)
    raw[confidence_at + 7] = 0  # NONE: a NaN there is the contract's "no position"
    path.write_bytes(bytes(raw))
    assert sf.io.read_session(path).cameras[0].confidence[0, 7] == 0


@pytest.mark.parametrize("translation_mm", [1e30, -2e5, float("inf")])
def test_rig_translation_beyond_100_m_is_refused(tmp_path, translation_mm):
    pose = np.eye(4)
    pose[0, 3] = translation_mm
    with pytest.raises(sf.RigError, match=r"world_from_camera\[0\]: (translation .* mm: expected millimetres within ±100000|contains NaN or inf)"):
        sf.Rig(pose[None])
    d = sf.Rig(np.eye(4)[None]).to_dict()
    d["cameras"][0]["world_from_camera"][0][3] = translation_mm if np.isfinite(translation_mm) else 1e300
    (tmp_path / "rig.json").write_text(json.dumps(d))
    with pytest.raises(sf.RigError, match=r"rig.json: cameras\[0\]\.world_from_camera: translation .* expected millimetres within ±100000"):
        sf.Rig.load(tmp_path / "rig.json")
