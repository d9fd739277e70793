"""Simulator speed: how many times faster than real time, per rig size and per pipeline step.

    python benches/bench_sim.py [--seconds 30] [--repeats 3]

The target (issue 5) is ≥ 10× real time for three cameras. Times are the best of ``--repeats`` runs,
because shared machines drift; the ratios between rows are what to compare.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import skelfuse as sf
from skelfuse.sim import cameras, occlusion, pipeline as sim_module, timing
from skelfuse.sim.tracker import TrackerModel, observe

FPS = 30.0


def best_of(repeats: int, fn) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def bench_rigs(seconds: float, repeats: int) -> None:
    print(f"simulate(motion='walk,squat,hands_behind_back', seconds={seconds:g}) — real-time factor (higher is better)")
    print(f"{'rig':>10} {'cameras':>8} {'wall s':>8} {'x real time':>12} {'vs paper3':>10}")
    rows = []
    for rig in ("single", "dual_real", "paper3", "ring:4", "ring:6", "ring:8"):
        wall = best_of(repeats, lambda: sf.sim.simulate(rig, "walk,squat,hands_behind_back", seconds=seconds, seed=0))
        rows.append((rig, cameras.make_rig(rig).num_cameras, wall))
    paper3 = next(w for r, _, w in rows if r == "paper3")
    for rig, k, wall in rows:
        print(f"{rig:>10} {k:>8} {wall:>8.3f} {seconds / wall:>12.1f} {paper3 / wall:>10.2f}")
    verdict = "meets" if seconds / paper3 >= 10 else "MISSES"
    print(f"paper3: {seconds / paper3:.1f}x real time — {verdict} the 10x target\n")


def bench_steps(seconds: float, repeats: int) -> None:
    """Where the time goes for paper3: the steps of simulate(), timed one by one."""
    rig = cameras.make_rig("paper3")
    modes, stage = cameras.rig_setup(rig)
    model = TrackerModel.fitted()
    t_s = np.arange(int(seconds * FPS)) / FPS
    rng = lambda: np.random.default_rng(0)  # noqa: E731
    body = sim_module.body_motion("walk,squat,hands_behind_back", t_s, stage, 1750.0, rng())
    capture, _, _ = timing.capture_schedule(len(t_s), FPS, [0, 160, 320], "wired", rng())
    obs = sim_module.observation_inputs(body, rig, modes, capture, FPS, 1750.0, model)
    steps = {
        "motion + forward kinematics": lambda: sim_module.body_motion("walk,squat,hands_behind_back", t_s, stage, 1750.0, rng()),
        "  of which: ray casting": lambda: occlusion.occluded(body.joints_in_world_mm, rig.camera_positions_mm(), 1750.0),
        "all observation inputs": lambda: sim_module.observation_inputs(body, rig, modes, capture, FPS, 1750.0, model),
        "tracker model (observe)": lambda: observe(obs, model, FPS, rng()),
    }
    times = {name: best_of(repeats, fn) for name, fn in steps.items()}
    total = times["motion + forward kinematics"] + times["all observation inputs"] + times["tracker model (observe)"]
    print(f"paper3, {seconds:g} s simulated — time per step")
    print(f"{'step':>30} {'wall ms':>9} {'share':>7} {'x real time':>12}")
    for name, wall in times.items():
        print(f"{name:>30} {1000 * wall:>9.1f} {wall / total:>7.0%} {seconds / wall:>12.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="simulated seconds per run")
    parser.add_argument("--repeats", type=int, default=3, help="runs per measurement (the best is kept)")
    args = parser.parse_args()
    bench_rigs(args.seconds, args.repeats)
    bench_steps(args.seconds, args.repeats)


if __name__ == "__main__":
    main()
