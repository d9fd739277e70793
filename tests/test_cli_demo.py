"""``skelfuse demo`` end to end through the console script, on a short simulation."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys


def skelfuse_command() -> list[str]:
    exe = shutil.which("skelfuse")
    return [exe] if exe else [sys.executable, "-m", "skelfuse.cli"]


def test_help_explains_every_command():
    out = subprocess.run([*skelfuse_command(), "--help"], capture_output=True, text=True, check=True).stdout
    for command in ("demo", "simulate", "calibrate", "train", "evaluate", "serve", "capture", "info", "convert", "devices"):
        assert command in out, command
    demo = subprocess.run([*skelfuse_command(), "demo", "--help"], capture_output=True, text=True, check=True).stdout
    assert "calibrate" in demo and "--train-seconds" in demo


def test_demo_runs_the_whole_pipeline(tmp_path):
    out_dir = tmp_path / "report"
    proc = subprocess.run(
        [*skelfuse_command(), "demo", "--train-seconds", "60", "--test-seconds", "10", "-o", str(out_dir)],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    for step in ("1/5", "2/5 calibrating", "3/5 training", "4/5 evaluating", "5/5 writing"):
        assert step in proc.stdout + proc.stderr, step
    assert "| mlp |" in proc.stdout and "| robust |" in proc.stdout
    result = json.loads((out_dir / "results.json").read_text())
    methods = result["methods"]
    # The fused skeleton beats the best single camera, whatever the (short) training did.
    best_camera = min(m["mpjpe_mm"] for name, m in methods.items() if name.startswith("camera"))
    assert methods["robust"]["mpjpe_mm"] < best_camera
    # Calibration from skeletons found the simulated rig.
    for deg, mm in result["calibration"]["camera_errors_deg_mm"]:
        assert deg < 1.0 and mm < 20.0
    for name in ("model.safetensors", "rig.json", "loss_curves.png", "hand_trajectory.png"):
        assert (out_dir / name).stat().st_size > 0, name
