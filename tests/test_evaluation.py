"""Tests of the evaluation: metrics on known cases, the One-Euro filter, reports, the CLI, real data."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import skelfuse as sf
from skelfuse.cli import main as cli_main
from skelfuse.evaluation import (
    OneEuroConfig,
    bone_length_error,
    evaluate,
    hidden_cases,
    jitter,
    joint_groups,
    one_euro,
    real_data_test,
    sequence_metrics,
    swap_rate,
    write_report,
)

NAMES = list(sf.K4ABT_32.names)
DUAL = "azure_kinect_dual_bodytracking_csv/bjarne_trial"


@pytest.fixture(scope="module")
def walk():
    return sf.sim.simulate("paper3", "walk", seconds=4, seed=3)


def test_groups_cover_every_joint_once():
    for topology in (sf.K4ABT_32, sf.KINECT_V2_25):
        groups = joint_groups(list(topology.names))
        joined = np.sort(np.concatenate(list(groups.values())))
        np.testing.assert_array_equal(joined, np.arange(topology.num_joints))
    g = joint_groups(NAMES)
    assert {NAMES[i] for i in g["hands"]} >= {"HAND_LEFT", "WRIST_RIGHT", "THUMB_LEFT", "HANDTIP_RIGHT"}
    assert {NAMES[i] for i in g["feet"]} == {"FOOT_LEFT", "FOOT_RIGHT"}


def test_the_twin_table_is_an_involution_that_swaps_sides():
    m = np.asarray(sf.K4ABT_32.twins)
    np.testing.assert_array_equal(m[m], np.arange(32))
    assert NAMES[m[NAMES.index("HAND_LEFT")]] == "HAND_RIGHT" and m[0] == 0


def test_metrics_of_known_errors(walk):
    truth = walk.truth
    shifted = truth + np.array([3.0, 4.0, 0.0], np.float32)  # every joint 5 mm off, bones unchanged
    m = sequence_metrics(shifted, truth, walk.confidence, sf.K4ABT_32)
    assert m["mpjpe_mm"] == pytest.approx(5.0, abs=1e-4)
    assert all(v == pytest.approx(5.0, abs=1e-4) for v in m["groups_mm"].values())
    assert m["bone_length_error_mm"] == pytest.approx(0.0, abs=1e-3)
    assert m["jitter_mm"] == pytest.approx(jitter(truth), abs=1e-3)
    assert m["swap_rate"] == 0.0 and m["coverage"] == 1.0
    mirrored = truth[:, np.asarray(sf.K4ABT_32.twins)]
    assert swap_rate(mirrored, truth, sf.K4ABT_32) == 1.0
    half = truth.copy()
    half[::2] = mirrored[::2]
    assert swap_rate(half, truth, sf.K4ABT_32) == pytest.approx(0.5, abs=0.01)


def test_missing_estimates_are_left_out_and_counted(walk):
    pred = walk.truth + 10.0 / np.sqrt(3)
    pred[:, 9] = np.nan
    m = sequence_metrics(pred.astype(np.float32), walk.truth, walk.confidence, sf.K4ABT_32)
    assert m["mpjpe_mm"] == pytest.approx(10.0, abs=1e-3)
    assert m["coverage"] == pytest.approx(31 / 32)
    assert m["per_joint_mm"]["HANDTIP_LEFT"] is None


def test_bone_length_error_of_a_stretched_skeleton(walk):
    truth = walk.truth.astype(np.float64)
    root = truth[:, :1]
    stretched = root + 1.1 * (truth - root)
    lengths = np.linalg.norm(truth[:, 1:] - truth[:, np.asarray(sf.K4ABT_32.parents)[1:]], axis=-1)
    assert bone_length_error(stretched, truth, np.asarray(sf.K4ABT_32.parents)) == pytest.approx(
        0.1 * lengths.mean(), rel=1e-6
    )


def test_one_euro_keeps_constants_and_smooths_noise():
    rng = np.random.default_rng(0)
    still = np.full((90, 4, 3), 100.0, np.float32)
    np.testing.assert_allclose(one_euro(still, 30.0), still, atol=1e-4)
    noisy = still + rng.normal(0, 5.0, still.shape).astype(np.float32)
    out = one_euro(noisy, 30.0)
    assert np.abs(out[30:] - 100).mean() < 0.5 * np.abs(noisy[30:] - 100).mean()
    assert jitter(out) < 0.3 * jitter(noisy)


def test_one_euro_follows_a_step_and_restarts_after_gaps():
    x = np.zeros((60, 1, 3), np.float32)
    x[20:] = 500.0
    x[40:43] = np.nan
    out = one_euro(x, 30.0, OneEuroConfig())
    assert abs(out[39, 0, 0] - 500.0) < 5.0  # converged within 2/3 s
    assert np.isnan(out[40:43]).all() and out[43, 0, 0] == pytest.approx(500.0)
    with pytest.raises(sf.ShapeError):
        one_euro(np.zeros((5, 3)), 30.0)
    with pytest.raises(sf.InputValueError):
        one_euro(x, 0.0)


@settings(max_examples=20, deadline=None)
@given(st.floats(-2000, 2000), st.floats(0.2, 5.0), st.integers(0, 10_000))
def test_one_euro_stays_within_the_input_range(offset, cutoff, seed):
    rng = np.random.default_rng(seed)
    x = (offset + rng.normal(0, 50, (40, 2, 3))).astype(np.float32)
    out = one_euro(x, 30.0, OneEuroConfig(min_cutoff_hz=cutoff))
    assert out.min() >= x.min() - 1e-2 and out.max() <= x.max() + 1e-2


def test_evaluate_runs_every_method_and_fusers_beat_the_worst_camera(walk):
    result = evaluate(None, walk)
    names = set(result["methods"])
    assert names == {"camera 0", "camera 1", "camera 2", "mean", "confidence", "robust", "confidence, no mirror fix", "confidence, no hand prior"}
    cams = [result["methods"][f"camera {k}"]["mpjpe_mm"] for k in range(3)]
    for m in ("mean", "confidence", "robust"):
        r = result["methods"][m]
        assert r["mpjpe_mm"] < max(cams)
        assert r["mpjpe_occluded_any_mm"] >= r["mpjpe_visible_all_mm"]  # occlusion makes it harder
        assert 0.0 <= r["swap_rate"] <= 1.0
    json.dumps(result)  # JSON-able


def test_a_residual_models_offset_alone_is_the_model_without_corrections(walk):
    """``mlp offset alone`` is the model with its output layer zeroed: the level mean of the views
    (normalised views, or world views as the confidence fuser with the offset's weights fuses them,
    the same numbers in normalised space); a direct model has none."""
    from test_fuser import random_model

    def residual_model(output_offset: str):
        return sf.FusionModel.from_arrays(
            *random_model(np.random.default_rng(5), walk.rig)[1:3], camera_ids=walk.rig.camera_ids,
            input_mean=np.zeros(384, np.float32), input_std=np.ones(384, np.float32),
            output_mean=np.zeros(96, np.float32), output_std=np.ones(96, np.float32),
            output_offset=output_offset, offset_level_weights=[0, 0.05, 1, 1])

    residual = residual_model("views_level_mean_v1")
    result, preds = evaluate(residual, walk, cameras=False, without_mirror_fix=False, without_hand_prior=False, return_predictions=True)
    assert set(result["methods"]) == {"mean", "confidence", "robust", "mlp", "mlp+filter", "mlp offset alone"}
    assert not np.allclose(preds["mlp offset alone"], preds["mlp"], equal_nan=True), "the random network corrects"
    from skelfuse.evaluation.report import markdown_table

    gain = result["methods"]["mlp"]["mpjpe_mm"] - result["methods"]["mlp offset alone"]["mpjpe_mm"]
    assert f"The network's corrections: {gain:+.1f} mm overall" in markdown_table(result)
    alone = residual.offset_only()
    assert alone.offset_level_weights == residual.offset_level_weights and alone.output_offset == residual.output_offset
    features = sf.Fuser(walk.rig, residual).features(walk.positions, walk.confidence)
    np.testing.assert_allclose(alone.forward(features), sf._core.views_level_mean(features, [0, 0.05, 1, 1], 32), atol=1e-3)
    world_alone = residual_model("world_level_mean_v1").offset_only()
    # (without the memory, which a hand-made fusion puts in before normalising, the network after its rebuild)
    got = sf.Fuser(walk.rig, world_alone, memory=False).fuse_batch(walk.positions, walk.confidence, with_confidence=True)[2]
    want = sf.Fuser(walk.rig, "confidence", weights=[0, 0.05, 1, 1], memory=False).fuse_batch(walk.positions, walk.confidence, with_confidence=True)[2]
    np.testing.assert_allclose(got, want, atol=1e-3)
    direct = random_model(np.random.default_rng(6), walk.rig)[0]
    assert direct.offset_only() is None
    assert "mlp offset alone" not in evaluate(direct, walk, cameras=False, without_mirror_fix=False, without_hand_prior=False)["methods"]


def test_mirror_fix_removes_left_right_swaps_of_walking_away():
    """The simulated tracker mirrors views that see the back (the whole body, reflected and
    relabelled); the Rust fix must undo (nearly) all. Unfixed, a mirrored view averaged with the
    others leaves a skeleton that fits the truth neither as labelled nor mirrored, so it shows in
    the error, not in the swap rate."""
    session = sf.sim.simulate("paper3", "walk", seconds=8, seed=11)
    assert session.metadata["swapped_share"] > 0.1
    result = evaluate(None, session, cameras=False)
    fixed, raw = result["methods"]["confidence"], result["methods"]["confidence, no mirror fix"]
    assert fixed["swap_rate"] <= 0.02
    assert fixed["mpjpe_mm"] < 0.5 * raw["mpjpe_mm"]
    fuser = sf.Fuser(session.rig, "confidence")
    flags = []
    for t in range(session.num_frames):
        fuser.fuse(session.positions[t], session.confidence[t])
        flags.append(fuser.mirrored_views)
    share = float(np.mean(flags))
    assert abs(share - session.metadata["swapped_share"]) < 0.1, (share, session.metadata["swapped_share"])


def test_evaluate_refuses_sessions_without_truth(walk):
    no_truth = walk.slice(0, 10)
    no_truth.truth = None
    with pytest.raises(sf.InputValueError, match="no truth"):
        evaluate(None, no_truth)
    with pytest.raises(sf.InputValueError, match="FusionModel"):
        evaluate(42, walk)


def test_report_writes_json_markdown_and_plots(walk, tmp_path):
    model = sf.training.train([walk], hidden=(16, 16, 16), progress=False, max_epochs=2)
    result, preds = evaluate(model, walk, return_predictions=True)
    paths = write_report(result, tmp_path, preds=preds, session=walk, history=sf.training.history_of(model))
    for key in ("json", "markdown", "loss_curves", "hand_trajectory", "occluded_pose", "per_joint_error"):
        assert paths[key].exists() and paths[key].stat().st_size > 500, key
    md = paths["markdown"].read_text()
    assert "| mlp+filter |" in md and "÷ confidence" in md
    assert json.loads(paths["json"].read_text())["methods"]["mlp"]["mpjpe_mm"] > 0


def test_cli_train_then_evaluate(tmp_path, capsys):
    model = tmp_path / "m.safetensors"
    assert (
        cli_main(
            [
                "train",
                "sim:arms:6:1",
                "sim:walk:6:2",
                "-o",
                str(model),
                "--hidden",
                "16,16,16",
                "--epochs",
                "2",
                "--plot",
                str(tmp_path / "loss.png"),
            ]
        )
        == 0
    )
    assert model.exists() and (tmp_path / "loss.png").exists()
    out = tmp_path / "report"
    assert cli_main(["evaluate", "--model", str(model), "--session", "sim:squat:4:9", "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| mlp |" in printed and (out / "results.json").exists()
    robust = tmp_path / "robust.safetensors"
    assert cli_main(["train", "sim:freestyle:6:3", "-o", str(robust), "--hidden", "8", "--epochs", "1", "--offset", "robust"]) == 0
    assert sf.FusionModel.load(robust).output_offset == "views_robust_v1"
    capsys.readouterr()
    assert cli_main(["train", "nonsense.txt", "-o", str(model)]) == 2
    assert "expected a .mcap session file" in capsys.readouterr().err


def test_hidden_cases_pick_one_medium_reference_per_joint():
    conf = np.full((3, 3, 4), 2, np.uint8)
    conf[0, 1, 2] = 1  # camera 1 LOW, cameras 0 and 2 MEDIUM → one case, reference camera 0
    conf[2, 0, 0] = 1
    t, j, km, kl = hidden_cases(conf)
    assert list(zip(t, j, km, kl)) == [(0, 2, 0, 1), (2, 0, 1, 0)]


def load_dual(shared_data, name: str):
    recs = [
        sf.io.read_k4abt_csv(shared_data(DUAL, f"{name}_{side}", "positions_3d.csv"), orientations=False)
        for side in ("master", "sub")
    ]
    session = sf.io.match_frames(recs, tolerance_us=8_000, min_cameras=2)
    session.rig = sf.calibration.calibrate_from_skeletons(session.positions, session.confidence)
    return session


def test_real_dual_recording_hidden_medium_test(shared_data):
    """Issue 6 §5 on the real recording: hide MEDIUM joints that the other camera sees LOW."""
    session = load_dual(shared_data, "01")
    result = real_data_test(session)
    forgetful = real_data_test(session, fuser_options={"memory": False})
    assert result["cases"] > 50
    low = result["methods"]["trust LOW view"]
    assert 10.0 < low["mean_mm"] < 300.0  # LOW predictions are off by centimetres, not metres
    for m in ("mean", "confidence", "robust"):
        r, without = result["methods"][m], forgetful["methods"][m]
        assert r["coverage"] > 0.9 and r["ratio_to_low"] is not None
        # With two cameras and the MEDIUM one hidden, the hand-made fusers without memory can only
        # follow the LOW view; with it, they keep the joint's bone where the views last showed it.
        assert 0.5 < without["ratio_to_low"] < 2.0
        assert r["ratio_to_low"] < 0.85 * without["ratio_to_low"], (r, without)


def test_cli_evaluate_runs_the_real_data_test_on_a_recorded_session(shared_data, tmp_path, capsys):
    session = load_dual(shared_data, "02")
    path = tmp_path / "real.mcap"
    sf.io.write_session(path, session)
    out = tmp_path / "report"
    assert cli_main(["evaluate", "--session", str(path), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "Real-data test" in printed and "trust LOW view" in printed
    real = json.loads((out / "results.json").read_text())["real_data_test"]
    assert real["cases"] > 50 and set(real["methods"]) == {"trust LOW view", "hold last seen", "robust, no memory", "mean", "confidence", "robust"}


def test_real_data_self_supervised_network_beats_trusting_the_low_view(shared_data):
    """Issue 6 §5 with the network: trained on real set 02 (consensus target, paired occlusion), tested
    on set 01 with the same calibration; it must rebuild hidden MEDIUM joints better than the LOW view
    and, without the memory across frames, than the hand-made fusers (which can then only follow the
    LOW view here). With the memory the hand-made fusers beat it (docs/learning.md)."""
    train_set, test_set = load_dual(shared_data, "02"), load_dual(shared_data, "01")
    test_set.rig = train_set.rig
    model = sf.training.train(
        [train_set], target="consensus", seed=0, progress=False, augment_copies=5, max_epochs=25, hidden=(64, 64, 64),
        residual=False,  # the direct network: the one that rebuilds a lost joint from the rest of its view
    )
    methods = real_data_test(test_set, model, fuser_options={"memory": False})["methods"]
    assert methods["mlp"]["ratio_to_low"] < 0.8
    assert methods["mlp"]["mean_mm"] < min(methods[m]["mean_mm"] for m in ("mean", "confidence", "robust"))


def test_cli_evaluate_of_a_clip_says_which_joints_it_leaves_unscored(shared_data, tmp_path, capsys):
    clip = shared_data("mocap_bvh", "test_mocapbank.bvh")
    out = tmp_path / "report"
    assert cli_main(["evaluate", "--session", f"sim:{clip}:3:0", "-o", str(out)]) == 0
    note = "Not scored (stand-ins: the motion does not record them): THUMB_LEFT, THUMB_RIGHT"
    assert note + "." in capsys.readouterr().out
    assert note + "." in (out / "results.md").read_text()
    per_joint = json.loads((out / "results.json").read_text())["methods"]["robust"]["per_joint_mm"]
    assert per_joint["THUMB_LEFT"] is None and per_joint["HANDTIP_LEFT"] > 0
    # Merged with a session that records every joint, the note says in how many sessions.
    assert cli_main(["evaluate", "--session", f"sim:{clip}:3:0", "sim:walk:3:0", "-o", str(out)]) == 0
    assert note + " in 1 of 2 sessions." in capsys.readouterr().out


def test_hold_last_seen_is_the_latest_observed_mean():
    """The baseline that learns nothing: per joint the mean of the MEDIUM views of the latest frame
    that had any, NaN before the first."""
    from skelfuse.evaluation.realdata import hold_last_seen

    views = np.arange(4 * 2 * 1 * 3, dtype=np.float32).reshape(4, 2, 1, 3)
    conf = np.array([[[0], [1]], [[2], [2]], [[0], [1]], [[0], [2]]], np.uint8)
    held = hold_last_seen(views, conf)
    assert np.isnan(held[0]).all()
    np.testing.assert_array_equal(held[1, 0], views[1, :, 0].mean(axis=0))
    np.testing.assert_array_equal(held[2, 0], held[1, 0])
    np.testing.assert_array_equal(held[3, 0], views[3, 1, 0])
