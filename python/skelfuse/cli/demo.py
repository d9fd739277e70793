"""``skelfuse demo``: the whole method on one laptop, no camera needed.

Simulates the paper's three-camera rig watching a person through the paper's occlusion cases
(hands behind the back and in front of the chest, reaching across the body, crossed legs, turning),
fuses every frame with every method, and prints the error against the simulator's truth and the
cost of one ``fuse()`` call.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

#: The paper's occlusion cases (Fig. 4-5) plus walking and turning, played in sequence.
DEMO_MOTIONS = ["walk", "hands_behind_back", "reach", "hands_chest", "cross_legs", "turn"]
HAND_MADE = ("mean", "confidence", "robust")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="simulate a 3-camera rig, fuse it with every method and report errors and speed",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--rig", default="paper3", help="simulator rig name or rig file (default: paper3, the paper's layout)")
    p.add_argument("--seconds", type=float, default=20.0, help="length of the simulated session (default: 20 s)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the simulation (default: 0)")
    p.add_argument("--out", type=Path, default=None, help="write demo.json and demo.png (error per method) into this folder")
    p.set_defaults(func=run)


def occluded_mask(confidence: np.ndarray) -> np.ndarray:
    """bool[T,J]: joints at most LOW in at least one camera (uint8[T,K,J] in)."""
    return np.any(confidence < 2, axis=1)


def mpjpe_mm(fused: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean per-joint position error (mm) over finite joints, optionally only where ``mask``."""
    err = np.linalg.norm(fused - truth, axis=-1)
    ok = np.isfinite(err) if mask is None else np.isfinite(err) & mask
    return float(err[ok].mean()) if ok.any() else float("nan")


def time_fuse_us(fuser, positions: np.ndarray, confidence: np.ndarray, frames: int = 300) -> tuple[float, float]:
    """p50 µs of one ``fuse()`` call (over ``frames`` frames) and µs/frame of ``fuse_batch``."""
    n = min(frames, len(positions))
    ticks = []
    for t in range(n):
        t0 = time.perf_counter_ns()
        fuser.fuse(positions[t], confidence[t])
        ticks.append(time.perf_counter_ns() - t0)
    t0 = time.perf_counter_ns()
    fuser.fuse_batch(positions, confidence)
    batch_us = (time.perf_counter_ns() - t0) / 1e3 / len(positions)
    return float(np.median(ticks) / 1e3), batch_us


def single_camera_errors(session) -> dict[str, dict[str, float]]:
    """Error of trusting one camera alone (all its joints above NONE), per camera."""
    import skelfuse as sf

    out = {}
    occ = occluded_mask(session.confidence)
    for k, cam in enumerate(session.rig.camera_ids):
        world = sf.transform_points(session.rig.world_from_camera[k], session.positions[:, k])
        seen = session.confidence[:, k] > 0
        world = np.where(seen[..., None], world, np.nan)
        out[f"camera {cam} alone"] = {
            "mpjpe_mm": mpjpe_mm(world, session.truth),
            "occluded_mpjpe_mm": mpjpe_mm(world, session.truth, occ),
        }
    return out


def run(args: argparse.Namespace) -> int:
    import skelfuse as sf
    from tqdm import tqdm

    steps = tqdm(total=2 + len(HAND_MADE), desc="demo", unit="step", leave=False)
    steps.set_postfix_str("simulating")
    session = sf.sim.simulate(rig=args.rig, motion=DEMO_MOTIONS, seconds=args.seconds, fps=30, seed=args.seed)
    steps.update()
    T, K, J, _ = session.positions.shape
    occ = occluded_mask(session.confidence)
    results: dict[str, dict[str, float]] = single_camera_errors(session)
    steps.update()
    for method in HAND_MADE:
        steps.set_postfix_str(f"fusing: {method}")
        fuser = sf.Fuser(session.rig, method)
        fused = fuser.fuse_batch(session.positions, session.confidence)
        p50_us, batch_us = time_fuse_us(sf.Fuser(session.rig, method), session.positions, session.confidence)
        results[method] = {
            "mpjpe_mm": mpjpe_mm(fused, session.truth),
            "occluded_mpjpe_mm": mpjpe_mm(fused, session.truth, occ),
            "fuse_p50_us": p50_us,
            "fuse_batch_us_per_frame": batch_us,
        }
        steps.update()
    steps.close()

    levels = np.bincount(session.confidence.ravel(), minlength=3)[:3] / session.confidence.size
    print(
        f"skelfuse demo: {K} cameras ({args.rig}), {T} frames at 30 fps of {', '.join(DEMO_MOTIONS)}; "
        f"joints NONE {levels[0]:.1%}, LOW {levels[1]:.1%}, MEDIUM {levels[2]:.1%}; "
        f"{occ.mean():.1%} of joints occluded in at least one view"
    )
    print(format_table(results))
    if args.out is not None:
        write_report(args.out, results)
        print(f"report: {args.out / 'demo.json'}, {args.out / 'demo.png'}")
    return 0


def format_table(results: dict[str, dict[str, float]]) -> str:
    """A Markdown table of the results (errors in mm, times in µs)."""
    cols = [("mpjpe_mm", "MPJPE mm"), ("occluded_mpjpe_mm", "occluded MPJPE mm"),
            ("fuse_p50_us", "fuse() p50 µs"), ("fuse_batch_us_per_frame", "batch µs/frame")]
    lines = ["| method | " + " | ".join(c[1] for c in cols) + " |", "|---|" + "---:|" * len(cols)]
    for name, r in results.items():
        cells = [f"{r[k]:.1f}" if k in r and np.isfinite(r[k]) else "–" for k, _ in cols]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_report(out: Path, results: dict[str, dict[str, float]]) -> None:
    """demo.json and a bar chart demo.png of the errors per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    (out / "demo.json").write_text(json.dumps(results, indent=2) + "\n")
    names = list(results)
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.bar(x - 0.2, [results[n]["mpjpe_mm"] for n in names], 0.4, label="all joints")
    ax.bar(x + 0.2, [results[n]["occluded_mpjpe_mm"] for n in names], 0.4, label="joints occluded in ≥ 1 view")
    ax.set_xticks(x, names, rotation=20, ha="right")
    ax.set_ylabel("MPJPE vs truth (mm)")
    ax.set_title("skelfuse demo: error of each method")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "demo.png", dpi=120)
    plt.close(fig)
