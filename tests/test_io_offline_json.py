"""offline_processor JSON: write → read identity, the SDK layout, confidence filling, bad files."""

from __future__ import annotations

import json

import numpy as np
import pytest

import skelfuse as sf
from skelfuse.errors import RecordingError
from skelfuse.io import Recording, read_k4abt_csv, read_offline_json, write_offline_json

J = len(sf.K4ABT_32.names)


def _recording(n=4):
    rng = np.random.default_rng(3)
    rec = Recording(
        timestamps_us=np.array([10, 10, 33_343, 66_676][:n]),
        body_ids=np.array([1, 2, 1, 1][:n]),
        positions=rng.normal(0, 800, (n, J, 3)).astype(np.float32),
        confidence=rng.integers(0, 3, (n, J)).astype(np.uint8),
        orientations=rng.normal(0, 1, (n, J, 4)).astype(np.float32),
        empty_timestamps_us=np.array([100_009]),
    )
    rec.positions[min(2, n - 1), 5] = np.nan  # a joint without a position is NONE (DESIGN §3)
    rec.confidence[min(2, n - 1), 5] = 0
    return rec


def test_write_read_is_the_identity(tmp_path):
    rec = _recording()
    write_offline_json(rec, tmp_path / "out.json")
    back = read_offline_json(tmp_path / "out.json")
    assert back.equals(rec)
    assert back.metadata["confidence"] == "stored"


def test_real_csv_recording_round_trips(shared_data, tmp_path):
    rec = read_k4abt_csv(shared_data("azure_kinect_and_vicon_examples", "azure_positions.csv"))
    write_offline_json(rec, tmp_path / "real.json")
    assert read_offline_json(tmp_path / "real.json").equals(rec)


def test_sdk_layout_without_confidence_is_filled(tmp_path):
    rec = _recording()
    write_offline_json(rec, tmp_path / "sdk.json", include_confidence=False, sdk_version="1.1.2", source_file="x.mkv")
    doc = json.loads((tmp_path / "sdk.json").read_text())
    assert sorted(doc) == ["bone_list", "frames", "joint_names", "k4abt_sdk_version", "source_file"]
    assert doc["joint_names"] == list(sf.K4ABT_32.names)
    assert len(doc["bone_list"]) == J - 1
    frame0 = doc["frames"][0]
    assert sorted(frame0) == ["bodies", "frame_id", "num_bodies", "timestamp_usec"]
    assert frame0["num_bodies"] == 2 and sorted(frame0["bodies"][0]) == [
        "body_id",
        "joint_orientations",
        "joint_positions",
    ]
    assert doc["frames"][-1]["bodies"] == [], "frames without bodies are kept"
    assert doc["frames"][1]["bodies"][0]["joint_positions"][5] == [None, None, None], "NaN -> null"
    with pytest.warns(sf.RecordingWarning, match=r"1 joint\(s\) have a null position .* set to NONE \(first: .*sdk.json: frames\[1\]\.bodies\[0\]\.joint_positions\[5\]\)"):
        back = read_offline_json(tmp_path / "sdk.json")
    assert back.confidence[2, 5] == 0, "null position in a file without confidences: NONE, said in a warning"
    back.confidence[2, 5] = 2
    assert np.all(back.confidence == 2), "no confidence in the SDK format: MEDIUM is filled in"
    assert "filled with 2" in back.metadata["confidence"]
    assert back.metadata["k4abt_sdk_version"] == "1.1.2"
    with pytest.warns(sf.RecordingWarning):
        assert np.sum(read_offline_json(tmp_path / "sdk.json", fill_confidence=1).confidence != 1) == 1


def test_joint_names_in_another_order_are_reordered(tmp_path):
    rec = _recording(1)
    write_offline_json(rec, tmp_path / "a.json")
    doc = json.loads((tmp_path / "a.json").read_text())
    perm = np.random.default_rng(0).permutation(J)
    doc["joint_names"] = [doc["joint_names"][i] for i in perm]
    for frame in doc["frames"]:
        for body in frame["bodies"]:
            for key in ("joint_positions", "joint_orientations", "joint_confidences"):
                body[key] = [body[key][i] for i in perm]
    (tmp_path / "a.json").write_text(json.dumps(doc))
    assert read_offline_json(tmp_path / "a.json").equals(rec)


def _edit(tmp_path, change):
    write_offline_json(_recording(), tmp_path / "e.json")
    doc = json.loads((tmp_path / "e.json").read_text())
    change(doc)
    (tmp_path / "e.json").write_text(json.dumps(doc, indent=4))
    return tmp_path / "e.json"


@pytest.mark.parametrize(
    "change,message",
    [
        (
            lambda d: d["frames"][1]["bodies"][0]["joint_positions"].pop(),
            r"frames\[1\]\.bodies\[0\]\.joint_positions: expected 32 entries of 3 numbers, got shape \(31, 3\)",
        ),
        (
            lambda d: d["frames"][2].__setitem__("timestamp_usec", 5),
            r"frames\[2\]\.timestamp_usec: 5 is not after the previous frame's 33343",
        ),
        (lambda d: d["frames"][0].__setitem__("num_bodies", 3), r"frames\[0\]: num_bodies is 3 but 'bodies' has 2"),
        (
            lambda d: d["joint_names"].__setitem__(4, "COLLARBONE_LEFT"),
            r"joint_names: unknown joint name 'COLLARBONE_LEFT'",
        ),
        (
            lambda d: d["frames"][0]["bodies"][1].pop("body_id"),
            r"frames\[0\]\.bodies\[1\]\.body_id: expected an integer, got None",
        ),
        (
            lambda d: d["frames"][0]["bodies"][0]["joint_orientations"][0].__setitem__(0, "w"),
            r"joint_orientations: expected 32 entries of 4 numbers",
        ),
        (lambda d: d.__setitem__("frames", {}), r"'frames' must be a list, got dict"),
    ],
    ids=["short-joints", "time-back", "num-bodies", "unknown-joint", "no-body-id", "not-a-number", "frames-not-list"],
)
def test_bad_structure_names_the_json_path(tmp_path, change, message):
    with pytest.raises(RecordingError, match=message):
        read_offline_json(_edit(tmp_path, change))


def test_syntax_error_names_line_and_column(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('{\n  "frames": [\n    {"bodies": [}\n  ]\n}\n')
    with pytest.raises(RecordingError, match=r"broken.json:3:17: invalid JSON"):
        read_offline_json(path)
