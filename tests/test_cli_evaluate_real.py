"""``skelfuse evaluate --real``: masked-joint completion on a folder of real dual recordings, per rig,
pooled and leave one rig out (``skelfuse.evaluation.evaluate_real_sets`` and its parts).

The real sets are read in place: a test folder links to two or three of them (never a copy)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import skelfuse as sf
from skelfuse.cli import main as cli_main
from skelfuse.evaluation import find_real_sets, pooled, read_real_set, real_data_test
from skelfuse.evaluation.realdata import LOW_METHOD

DUAL = "azure_kinect_dual_bodytracking_csv"
#: Short sets: bjarne_trial 01 (862 frames, 141 cases) and 04, arne_flywheel 01 (1336 frames, 2006 cases).
SETS = {"bjarne_trial": ("01", "04"), "arne_flywheel": ("01",)}
TINY = ["--epochs", "3", "--hidden", "32,32", "--augment-copies", "2"]


@pytest.fixture
def real_folder(shared_data, tmp_path):
    """A folder of rig folders whose set folders are links to the shared real sets."""
    root = tmp_path / "real"
    for rig, names in SETS.items():
        (root / rig).mkdir(parents=True)
        for name in names:
            for side in ("master", "sub"):
                (root / rig / f"{name}_{side}").symlink_to(shared_data(DUAL, rig, f"{name}_{side}"))
    return root


def test_find_real_sets_pairs_master_and_sub_per_rig(tmp_path):
    for rig, names in {"rig_a": ("02", "01"), "rig_b": ("07",)}.items():
        for name in names:
            for side in ("master", "sub"):
                (tmp_path / rig / f"{name}_{side}").mkdir(parents=True)
                (tmp_path / rig / f"{name}_{side}" / "positions_3d.csv").write_text("")
    (tmp_path / "notes").mkdir()
    found = find_real_sets(tmp_path)
    assert list(found) == ["rig_a", "rig_b"] and list(found["rig_a"]) == ["01", "02"]
    assert found["rig_b"]["07"] == (tmp_path / "rig_b/07_master/positions_3d.csv", tmp_path / "rig_b/07_sub/positions_3d.csv")
    # One rig folder on its own is one rig.
    assert list(find_real_sets(tmp_path / "rig_b")) == ["rig_b"]


def test_a_folder_without_sets_or_with_half_a_set_is_an_error_naming_it(tmp_path):
    with pytest.raises(sf.InputValueError, match=r"empty.*no real sets found.*NN_master and NN_sub"):
        (tmp_path / "empty").mkdir()
        find_real_sets(tmp_path / "empty")
    with pytest.raises(sf.InputValueError, match="not a folder"):
        find_real_sets(tmp_path / "missing")
    (tmp_path / "rig" / "03_master").mkdir(parents=True)
    with pytest.raises(sf.InputValueError, match=r"rig: set 03 has no 03_sub folder"):
        find_real_sets(tmp_path)
    (tmp_path / "rig" / "03_sub").mkdir()
    with pytest.raises(sf.InputValueError, match=r"03_master: no positions_3d.csv"):
        find_real_sets(tmp_path)


def test_pooled_weights_every_set_by_its_cases():
    def result(cases, low, robust, coverage=1.0):
        return {
            "cases": cases,
            "frames": cases,
            "methods": {
                LOW_METHOD: {"mean_mm": low, "ratio_to_low": 1.0, "coverage": 1.0},
                "robust": {"mean_mm": robust, "ratio_to_low": robust / low, "coverage": coverage},
            },
        }

    out = pooled({"a": result(100, 50.0, 10.0), "b": result(300, 100.0, 40.0), "c": {"skipped": "no case"}})
    assert out["cases"] == 400 and out["sets"] == 2
    assert out["methods"][LOW_METHOD]["mean_mm"] == pytest.approx(87.5)
    assert out["methods"]["robust"]["mean_mm"] == pytest.approx(32.5)
    assert out["methods"]["robust"]["ratio_to_low"] == pytest.approx(32.5 / 87.5)
    # A set's mean is over the cases it answered: weighted by those.
    half = pooled([result(100, 50.0, 10.0, coverage=0.5), result(100, 50.0, 40.0)])
    assert half["methods"]["robust"]["mean_mm"] == pytest.approx(30.0) and half["methods"]["robust"]["coverage"] == 0.75
    assert pooled([{"refused": "another rig"}]) is None


def test_cli_evaluate_real_per_rig_pooled_and_leave_one_rig_out(real_folder, tmp_path, capsys):
    out = tmp_path / "report"
    assert cli_main(["evaluate", "--real", str(real_folder), "--network", *TINY, "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    results = json.loads((out / "results.json").read_text())
    assert (out / "results.md").read_text().strip() in printed
    assert list(results["rigs"]) == ["arne_flywheel", "bjarne_trial"]
    # Each set: its own skeleton calibration (the rigs' known poses, MANIFEST: ≈ 39° and 48°) and
    # the same figures as the real-data test run on it directly.
    per_set = []
    for rig, names in SETS.items():
        for name in names:
            s = results["rigs"][rig]["sets"][name]
            cam = s["calibration"]["cameras"][0]
            assert abs(cam["rotation_deg"] - (38.7 if rig == "arne_flywheel" else 48.4)) < 2, cam
            folder = real_folder / rig
            direct = real_data_test(read_real_set(folder / f"{name}_master/positions_3d.csv", folder / f"{name}_sub/positions_3d.csv"))
            assert s["test"]["cases"] == direct["cases"]
            assert s["test"]["methods"]["robust"]["mean_mm"] == pytest.approx(direct["methods"]["robust"]["mean_mm"])
            per_set.append(direct)
    both = results["pooled"]
    assert both["cases"] == sum(d["cases"] for d in per_set) and both["sets"] == 3
    assert list(both["methods"]) == [LOW_METHOD, "hold last seen", "robust, no memory", "mean", "confidence", "robust"]
    low = np.average([d["methods"][LOW_METHOD]["mean_mm"] for d in per_set], weights=[d["cases"] for d in per_set])
    assert both["methods"][LOW_METHOD]["mean_mm"] == pytest.approx(low)
    assert both["methods"]["robust"]["ratio_to_low"] < both["methods"]["hold last seen"]["ratio_to_low"] < 1
    assert "## Both rigs pooled: %d hidden MEDIUM joints in 3 sets" % both["cases"] in printed
    # Leave one rig out: both ways; the geometry-free network (the default for real recordings) is
    # taken on the other rig, tested beside every method, and measured on the unmasked frames too.
    loro = results["leave_one_rig_out"]
    assert [(e["trained_on"], e["tested_on"]) for e in loro] == [("arne_flywheel", "bjarne_trial"), ("bjarne_trial", "arne_flywheel")]
    for e in loro:
        assert e["epochs"] == 3 and e["train_sets"] == list(SETS[e["trained_on"]])
        assert e["refused"] == {} and e["pooled"]["sets"] == len(SETS[e["tested_on"]])
        assert list(e["pooled"]["methods"])[-1] == "mlp" and e["pooled"]["methods"]["mlp"]["coverage"] == 1.0
        unmasked = e["pooled"]["unmasked"]
        assert unmasked["observations"] > 1000 and 0 < unmasked["robust_mm"] < 60 and 0 < unmasked["mlp_mm"] < 3 * unmasked["robust_mm"]
        assert f"trained on {e['trained_on']}" in printed
    assert ": refused" not in printed and printed.count("Nothing hidden") == 2


def test_cli_evaluate_real_a_world_frame_network_is_refused_on_the_other_rig(real_folder, tmp_path, capsys):
    """A network fed in the world's orientation is bound to its training rig: on the other it is
    refused, with why, and reported so (no figures)."""
    out = tmp_path / "report"
    assert cli_main(["evaluate", "--real", str(real_folder), "--network", "--input-frame", "world", *TINY, "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    for e in json.loads((out / "results.json").read_text())["leave_one_rig_out"]:
        assert e["pooled"] is None and set(e["refused"]) == set(SETS[e["tested_on"]])
        message = next(iter(e["refused"].values()))
        assert "rig" in message and "turned" in message and message in printed
    assert printed.count(": refused") == 2


def test_cli_evaluate_real_help_says_what_is_measured(capsys):
    with pytest.raises(SystemExit):
        cli_main(["evaluate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--real FOLDER" in text and "MEDIUM (observed)" in text and "only guesses it LOW" in text
    assert "Nothing is tuned to these sets" in text and "leave one rig out" in text and "refused" in text


def test_cli_evaluate_real_options_that_do_not_fit_are_errors(real_folder, tmp_path, capsys):
    one_rig = real_folder / "bjarne_trial"
    assert cli_main(["evaluate", "--real", str(one_rig), "--network", "-o", str(tmp_path / "o")]) == 2
    assert "at least two rig folders" in capsys.readouterr().err
    assert cli_main(["evaluate", "--real", str(one_rig), "--epochs", "3", "-o", str(tmp_path / "o")]) == 2
    assert "only with --network" in capsys.readouterr().err
    assert cli_main(["evaluate", "--real", str(one_rig), "--rig", "rig.json", "-o", str(tmp_path / "o")]) == 2
    assert "calibrated from its own skeletons" in capsys.readouterr().err
