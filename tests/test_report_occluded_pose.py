"""``occluded_pose.png``: the frame, the occluded joints and the errors it labels (the data, not pixels)."""

from __future__ import annotations

import numpy as np
import pytest

import skelfuse as sf
from skelfuse.evaluation.evaluate import evaluate
from skelfuse.evaluation.report import occluded_pose_data, plot_occluded_pose, write_report

NAMES = list(sf.K4ABT_32.names)
J = len(NAMES)


def _three_frames():
    """Frame 1: camera 1 guesses WRIST_LEFT (LOW, 200 mm off) and loses HAND_LEFT (NONE); the fused
    answer is 30 and 50 mm off there. Frame 2: camera 0 lost the whole body — a dropout, not occlusion."""
    rng = np.random.default_rng(0)
    truth = rng.normal(0, 300, (3, J, 3))
    confidence = np.full((3, 2, J), 2, np.uint8)
    confidence[1, 1, NAMES.index("WRIST_LEFT")] = 1
    confidence[1, 1, NAMES.index("HAND_LEFT")] = 0
    confidence[2, 0] = 0
    fused = truth.copy()
    fused[1, NAMES.index("WRIST_LEFT"), 0] += 30.0
    fused[1, NAMES.index("HAND_LEFT"), 1] += 50.0
    cam0, cam1 = truth + 5.0 / np.sqrt(3), truth.copy()
    cam1[1, NAMES.index("WRIST_LEFT"), 2] += 200.0
    cam1[1, NAMES.index("HAND_LEFT")] = np.nan
    cam0[2] = np.nan
    preds = {"camera 7": cam0, "camera 9": cam1, "confidence": truth + 1.0, "robust": fused}
    return preds, truth, confidence


def test_the_data_is_the_most_occluded_frame_and_its_worst_joints():
    preds, truth, confidence = _three_frames()
    d = occluded_pose_data(preds, truth, confidence, NAMES)
    assert d.frame == 1  # not frame 2, where camera 7 lost the body
    assert d.fused == "robust" and d.views == ["camera 7", "camera 9"]
    assert d.occluded == ["WRIST_LEFT", "HAND_LEFT"]
    assert d.highlighted == ["HAND_LEFT", "WRIST_LEFT"]  # largest fused error first
    assert d.errors_mm["HAND_LEFT"] == {"robust": 50.0, "camera 7": 5.0, "camera 9": None}
    assert d.errors_mm["WRIST_LEFT"] == {"robust": 30.0, "camera 7": 5.0, "camera 9": 200.0}
    assert d.levels["WRIST_LEFT"] == {"camera 7": "MEDIUM", "camera 9": "LOW"}
    assert d.levels["HAND_LEFT"]["camera 9"] == "NONE"
    assert occluded_pose_data(preds, truth, confidence, NAMES, top=1).highlighted == ["HAND_LEFT"]


def test_plot_draws_and_returns_what_it_shows(tmp_path):
    preds, truth, confidence = _three_frames()
    path = tmp_path / "occluded_pose.png"
    d = plot_occluded_pose(preds, truth, confidence, np.asarray(sf.K4ABT_32.parents), path, fps=30.0)
    assert path.stat().st_size > 10_000 and d.highlighted == ["HAND_LEFT", "WRIST_LEFT"]


@pytest.fixture(scope="module")
def walk():
    return sf.sim.simulate("paper3", "walk", seconds=3.0, fps=30, seed=1)


def test_the_report_writes_the_plot_of_the_frame_it_picks(walk, tmp_path):
    result, preds = evaluate(None, walk, return_predictions=True)
    paths = write_report(result, tmp_path, preds=preds, session=walk)
    assert paths["occluded_pose"].stat().st_size > 10_000
    d = occluded_pose_data(preds, walk.measured_truth(), walk.confidence, NAMES)
    assert d.fused == "robust" and d.views == [f"camera {c}" for c in walk.rig.camera_ids]
    assert 1 <= len(d.highlighted) <= 3 and set(d.highlighted) <= set(d.occluded)
    fused_errors = [d.errors_mm[n]["robust"] for n in d.highlighted]
    assert all(e is not None and e > 0 for e in fused_errors) and fused_errors == sorted(fused_errors, reverse=True)
    others = [d.errors_mm[n]["robust"] for n in d.occluded if n not in d.highlighted]
    assert all(e is None or e <= fused_errors[-1] for e in others)
    # Every occluded joint is LOW or NONE in some camera that tracks the body in that frame.
    for n in d.occluded:
        assert any(level in ("LOW", "NONE") for level in d.levels[n].values())
