"""``skelfuse info`` and ``skelfuse convert`` end to end on real files."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from skelfuse.cli import convert, info
from skelfuse.errors import InputValueError
from skelfuse.io import read_k4abt_csv, read_offline_json, read_session

DUAL = "azure_kinect_dual_bodytracking_csv/bjarne_trial"


def run(*argv):
    parser = argparse.ArgumentParser(prog="skelfuse")
    sub = parser.add_subparsers(dest="command")
    info.register(sub)
    convert.register(sub)
    args = parser.parse_args([str(a) for a in argv])
    return args.func(args)


def test_convert_two_csv_folders_to_a_session_and_back(shared_data, tmp_path, capsys):
    master, sub = shared_data(DUAL, "01_master"), shared_data(DUAL, "01_sub")
    assert run("convert", master, sub, tmp_path / "s.mcap") == 0
    f = read_session(tmp_path / "s.mcap")
    assert f.camera_ids == [0, 1]
    assert f.cameras[1].equals(read_k4abt_csv(sub))
    assert run("convert", tmp_path / "s.mcap", "--camera", "1", tmp_path / "sub.json") == 0
    assert read_offline_json(tmp_path / "sub.json").equals(f.cameras[1])
    assert run("convert", tmp_path / "sub.json", tmp_path / "csvdir") == 0
    back = read_k4abt_csv(tmp_path / "csvdir")
    np.testing.assert_allclose(back.positions, f.cameras[1].positions, atol=1e-6)
    with pytest.raises(InputValueError, match="holds one camera, got 2"):
        run("convert", tmp_path / "s.mcap", tmp_path / "both.json")
    with pytest.raises(InputValueError, match="cannot write format bvh"):
        run("convert", tmp_path / "sub.json", tmp_path / "x.bvh")


def test_info_reports_frames_gaps_and_matching(shared_data, tmp_path, capsys):
    run("convert", shared_data(DUAL, "01_master"), shared_data(DUAL, "01_sub"), tmp_path / "s.mcap")
    capsys.readouterr()
    assert run("info", tmp_path / "s.mcap", "--json", "--plot", tmp_path / "info.png") == 0
    out = capsys.readouterr().out
    report = json.loads(out[: out.rindex("}") + 1])
    cam0, cam1 = report["cameras"]["0"], report["cameras"]["1"]
    assert cam0["frames"] == 862 and cam1["frames"] == 943
    assert cam0["frame_rate_hz"] == pytest.approx(30.0, abs=0.05)
    assert cam1["gaps"] == 1 and cam1["largest_gap_us"] > 60_000, "one dropped subordinate frame"
    assert sum(cam0["confidence_share"].values()) == pytest.approx(1.0)
    assert "matched [862, 862]" in report["session"]["matching"]
    assert (tmp_path / "info.png").stat().st_size > 10_000


def test_info_on_bvh_and_text_output(shared_data, capsys):
    assert run("info", shared_data("mocap_bvh", "npybvh_example_cmu.bvh")) == 0
    out = capsys.readouterr().out
    assert "frames      75" in out and "120.00 Hz" in out


def test_read_any_by_file_name(shared_data, tmp_path):
    from skelfuse.io import read_any

    rec = read_any(shared_data(DUAL, "01_sub"))
    assert rec.num_rows == 943
    run("convert", shared_data(DUAL, "01_master"), shared_data(DUAL, "01_sub"), tmp_path / "s.mcap")
    with pytest.raises(InputValueError, match="holds 2 cameras"):
        read_any(tmp_path / "s.mcap")
    with pytest.raises(InputValueError, match=r"unknown file type '.txt'"):
        read_any(tmp_path / "notes.txt")


def test_info_describes_a_fusion_model(tmp_path, capsys):
    import skelfuse as sf

    session = sf.sim.simulate("paper3", "arms", seconds=3, seed=2)
    model = sf.training.train([session], target="truth", hidden=(16, 8), seed=0, progress=False, max_epochs=2)
    model.save(tmp_path / "m.safetensors")
    assert run("info", tmp_path / "m.safetensors", "--json") == 0
    report = json.loads(capsys.readouterr().out)
    assert report["format"] == "model" and report["camera_ids"] == list(session.rig.camera_ids)
    assert report["network"].startswith("384 -> 16 -> 8 -> 96") and report["epochs"] == 2
    assert report["output_offset"].startswith("world_robust_v1") and report["target"] == "truth"
    assert report["input_frame"] == "body_v1"
    assert report["rigs"] == "trained on 1 rig(s) (1 calibration(s)); geometry-free (fed in the body's frame): any rig of 3 cameras is taken, any ids and poses"
    robust = sf.training.train([session], target="truth", hidden=(16, 8), seed=0, progress=False, max_epochs=1, offset="robust", input_frame="world")
    robust.save(tmp_path / "r.safetensors")
    assert run("info", tmp_path / "r.safetensors", "--json") == 0
    described = json.loads(capsys.readouterr().out)
    assert described["rigs"].startswith("trained on 1 rig(s) (1 calibration(s)); a Fuser refuses a rig none of them is")
    described = described["output_offset"]
    assert described == "views_robust_v1 (level weights [0.0, 0.25, 0.6, 1.0], inlier distance 50 mm, 4 iterations, corrections at most 5 mm)"
    (tmp_path / "bad.safetensors").write_bytes(b"not a model")
    with pytest.raises(sf.ModelError, match="safetensors"):
        run("info", tmp_path / "bad.safetensors")


def test_a_reader_that_leaves_and_a_missing_file_get_one_line_not_a_traceback(tmp_path):
    """``skelfuse info X | head``: the pipe closes early and the command stops quietly (exit 1, no
    traceback); a file that is not there is one line naming it; ``--debug`` shows the traceback."""
    import os
    import subprocess
    import sys

    import skelfuse as sf

    path = tmp_path / "s.mcap"
    sf.io.write_session(path, sf.sim.simulate("paper3", "walk", seconds=1, seed=0))
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the first line
    try:
        done = subprocess.run([sys.executable, "-m", "skelfuse.cli", "info", str(path), "--json"], stdout=write_end,
                              stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write_end)
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    missing = subprocess.run([sys.executable, "-m", "skelfuse.cli", "info", str(tmp_path / "none.mcap")], capture_output=True, text=True, timeout=120)
    assert missing.returncode != 0 and "Traceback" not in missing.stderr
    assert missing.stderr.count("\n") == 1 and "none.mcap" in missing.stderr
    debug = subprocess.run([sys.executable, "-m", "skelfuse.cli", "--debug", "info", str(tmp_path / "none.mcap")], capture_output=True, text=True, timeout=120)
    assert "Traceback" in debug.stderr


def test_warnings_and_errors_are_one_line_each_and_a_warning_is_said_once(monkeypatch, capsys):
    import warnings

    import skelfuse as sf
    from skelfuse import cli
    from skelfuse.cli import info as info_cli

    def warns_then_fails(args):
        for _ in range(2):
            warnings.warn("the board is seen\nface-on in every image", UserWarning, stacklevel=1)
        raise sf.InputValueError("bad\nthing")

    monkeypatch.setattr(info_cli, "run", warns_then_fails)
    assert cli.main(["info", "--cpu"]) == 2
    err = capsys.readouterr().err
    assert err == "skelfuse info: warning: the board is seen face-on in every image\nskelfuse info: error: bad thing\n", err
