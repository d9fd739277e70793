"""CSV / JSON export (golden against pandas / json), and ``skelfuse export`` end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

import skelfuse as sf
from skelfuse.cli import main
from skelfuse.export.tabular import write_csv, write_json

NAMES = list(sf.K4ABT_32.names)


@pytest.fixture(scope="module")
def frames():
    rng = np.random.default_rng(7)
    positions = rng.normal(scale=500.0, size=(4, 32, 3)).astype(np.float32)
    positions[2, 5] = np.nan
    confidence = rng.integers(0, 3, size=(4, 32)).astype(np.float32)
    timestamps = np.array([0, 33_333, 66_666, 100_000], np.int64)
    quats = rng.normal(size=(4, 32, 4))
    quats /= np.linalg.norm(quats, axis=-1, keepdims=True)
    return positions, confidence, timestamps, quats


def test_csv_reads_back_in_pandas(tmp_path, frames):
    pd = pytest.importorskip("pandas")
    positions, confidence, timestamps, quats = frames
    path = tmp_path / "fused.csv"
    write_csv(path, positions, confidence, timestamps, sf.K4ABT_32, quats)
    table = pd.read_csv(path)
    assert len(table) == 4 and list(table["timestamp_us"]) == list(timestamps)
    xyz = table[[f"{n}_{c}_mm" for n in NAMES for c in "xyz"]].to_numpy().reshape(4, 32, 3)
    assert np.allclose(xyz, positions, atol=1e-3, equal_nan=True) and np.isnan(xyz[2, 5]).all()
    assert np.allclose(table[[f"{n}_confidence" for n in NAMES]].to_numpy(), confidence)
    assert np.allclose(
        table[[f"{n}_q{c}" for n in NAMES for c in "wxyz"]].to_numpy().reshape(4, 32, 4), quats, atol=1e-6
    )


def test_json_round_trip(tmp_path, frames):
    positions, confidence, timestamps, _ = frames
    path = tmp_path / "fused.json"
    write_json(path, positions, confidence, timestamps, sf.K4ABT_32, world_frame="floor", frame_rate_hz=30.0)
    doc = json.loads(path.read_text())
    assert doc["format"] == "skelfuse-fused" and doc["units"] == "mm" and doc["topology"]["joints"] == NAMES
    assert doc["frames"][2]["positions_mm"][5] is None
    back = np.array([[p if p is not None else [np.nan] * 3 for p in f["positions_mm"]] for f in doc["frames"]])
    assert np.allclose(back, positions, atol=1e-3, equal_nan=True)


def test_shape_errors_name_the_field(tmp_path, frames):
    positions, confidence, timestamps, _ = frames
    with pytest.raises(sf.ShapeError, match="confidence"):
        write_csv(tmp_path / "x.csv", positions, confidence[:, :5], timestamps, sf.K4ABT_32)


@pytest.mark.parametrize("fmt", ["bvh", "csv", "json"])
def test_cli_export_of_a_session_file(tmp_path, fmt, capsys):
    session = sf.sim.simulate("paper3", "walk", seconds=1.0, fps=30, seed=3)
    session_path = tmp_path / "walk.mcap"
    sf.io.write_session(session_path, session)
    out = tmp_path / f"walk.{fmt}"
    extra = ["--rotations"] if fmt != "bvh" else []
    assert main(["export", fmt, str(session_path), "-o", str(out), "--method", "confidence", *extra]) == 0
    assert "30 frames at 30.0 fps" in capsys.readouterr().out
    if fmt == "bvh":
        clip = sf.io.read_bvh(out)
        assert clip.num_frames == 30 and "PELVIS" in clip.names
    elif fmt == "json":
        assert len(json.loads(out.read_text())["frames"]) == 30


def test_cli_export_refuses_a_non_session(tmp_path, capsys):
    bad = tmp_path / "x.txt"
    bad.write_text("hello")
    assert main(["export", "csv", str(bad), "-o", str(tmp_path / "o.csv")]) == 2
    assert "expected a .mcap session file" in capsys.readouterr().err
