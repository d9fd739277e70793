"""``skelfuse simulate``: arguments, the files it writes, and its errors."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

import skelfuse as sf
from skelfuse.cli import simulate as cli_simulate


def run(argv):
    parser = argparse.ArgumentParser(prog="skelfuse")
    cli_simulate.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["simulate", *argv])
    return args.func(args)


def test_help_explains_rigs_motions_and_outputs(capsys):
    with pytest.raises(SystemExit):
        run(["--help"])
    text = capsys.readouterr().out
    for word in ("paper3", "ring:N", "dual_real", "squat", "cross_legs", ".mcap", ".npz", "unsynchronised"):
        assert word in text


def test_writes_npz_and_a_plot(tmp_path, capsys):
    out, png = tmp_path / "s.npz", tmp_path / "s.png"
    assert run(["--rig", "paper3", "--motion", "walk,squat", "--seconds", "3", "--seed", "1", "-o", str(out), "--plot", str(png)]) == 0
    data = np.load(out)
    assert data["positions"].shape == (90, 3, 32, 3)
    expected = sf.sim.simulate("paper3", "walk,squat", seconds=3.0, seed=1)
    np.testing.assert_array_equal(data["positions"], expected.positions)
    assert sf.Rig.from_dict(json.loads(str(data["rig_json"]))).num_cameras == 3
    assert png.stat().st_size > 10_000
    assert "90 ticks x 3 cameras" in capsys.readouterr().out


def test_writes_the_mcap_session_format(tmp_path):
    if not hasattr(sf.io, "read_session"):
        pytest.skip("sf.io.read_session not available")
    out = tmp_path / "s.mcap"
    assert run(["--rig", "dual_real", "--motion", "squat", "--seconds", "2", "-o", str(out)]) == 0
    session = sf.io.read_session(out).to_session()
    expected = sf.sim.simulate("dual_real", "squat", seconds=2.0)
    assert session.num_cameras == 2 and session.truth is not None
    for k in range(2):
        # the same frames come back: look each written frame up by its device timestamp
        by_time = {int(t): i for i, t in enumerate(session.timestamps_us[:, k]) if t >= 0}
        written = [i for i, t in enumerate(expected.timestamps_us[:, k]) if int(t) in by_time]
        assert len(written) >= 0.9 * expected.num_frames
        back = np.stack([session.positions[by_time[int(expected.timestamps_us[i, k])], k] for i in written])
        conf = np.stack([session.confidence[by_time[int(expected.timestamps_us[i, k])], k] for i in written])
        np.testing.assert_array_equal(conf, expected.confidence[written, k])
        seen = conf > 0
        np.testing.assert_allclose(back[seen], expected.positions[written, k][seen], atol=1e-3)


def test_rig_file_and_tracker_file(tmp_path):
    rig_path, model_path, out = tmp_path / "rig.json", tmp_path / "model.json", tmp_path / "s.npz"
    sf.sim.make_rig("ring:2").save(rig_path)
    model = sf.sim.TrackerModel.fitted()
    model.drop_share = 0.2
    model.save(model_path)
    assert run(["--rig", str(rig_path), "--tracker", str(model_path), "--seconds", "3", "-o", str(out)]) == 0
    assert (np.load(out)["timestamps_us"] < 0).mean() > 0.1


def test_bad_output_suffix_is_refused(tmp_path):
    with pytest.raises(sf.InputValueError, match=r"\.mcap or \.npz"):
        run(["-o", str(tmp_path / "s.csv")])
