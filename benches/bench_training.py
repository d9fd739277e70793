"""Side-by-side benchmark of training the fusion network, in one process.

    python benches/bench_training.py [--frames 20000] [--epochs 3] [--full]

* time per epoch on the same standardised data (K=3, J=32: 384 → 128·128·128 → 96, sigmoid, Adam,
  batch 256) of: ours (NumPy, BLAS limited to 1 thread), ours with BLAS's default threads, and
  scikit-learn's ``MLPRegressor.partial_fit`` (same architecture, solver, batch); printed as ms per
  1000 frames and ratios;
* plain SGD as the paper runs it (batch 1, lr 0.01): time per epoch;
* with ``--full``: the goal "training the default network on 100k frames takes under 5 minutes"
  end to end — simulate ~100k training frames (50k frames + one occluded copy), compute the features
  in Rust, train with the defaults until early stopping; prints each stage's seconds.

* with ``--goals``: the issue's goals, measured on sessions whose motions or seeds were not trained
  on — train the default network on ~100k simulated frames (paper3 rig), evaluate every method on
  held-out motions (walk_in_place, hands_behind_back), on trained motions with new seeds and on the
  real motion-capture clips of ``../shared/data/mocap_bvh`` played by the simulator (each group also
  at four other simulator seeds, to show how far a few sessions' ratio moves with the draw); then the
  real-data test on the real dual recording with a network trained for that rig (simulated on the
  calibrated real geometry) and one trained self-supervised (``consensus``) on real sets 01+02,
  tested on set 03. Writes ``--out`` (JSON + Markdown + plots). Takes ~4–10 minutes.

Absolute times on a shared machine drift; ratios much less. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
import warnings

import numpy as np

import skelfuse as sf
from skelfuse.training import Network, TrainConfig
from skelfuse.training.network import make_optimizer
from skelfuse.training.trainer import Standardisation, blas_threads, run_epoch

MOTIONS = ["walk", "arms", "squat", "turn", "reach", "cross_legs", "hands_chest", "idle"]


def training_data(frames: int, seed: int = 0):
    per = max(frames // (2 * len(MOTIONS) * 30), 2)
    sessions = [sf.sim.simulate("paper3", m, seconds=per, seed=seed + i) for i, m in enumerate(MOTIONS)]
    config = TrainConfig(val_fraction=0.1)
    train, _ = sf.training.build_datasets(sessions, "truth", config)
    return train


def time_ours(x, y, m, epochs: int, threads, batch: int = 256, optimizer: str = "adam", lr: float = 1e-3) -> float:
    config = TrainConfig(batch_size=batch, optimizer=optimizer, lr=lr)
    rng = np.random.default_rng(0)
    net = Network.initialised([x.shape[1], *config.hidden, y.shape[1]], rng)
    opt = make_optimizer(optimizer, lr)
    with blas_threads(threads):
        start = time.perf_counter()
        for _ in range(epochs):
            run_epoch(net, opt, x, y, m, config, rng)
    return (time.perf_counter() - start) / epochs


def time_sklearn(x, y, epochs: int, threads) -> float:
    from sklearn.neural_network import MLPRegressor

    ref = MLPRegressor(
        hidden_layer_sizes=(128, 128, 128),
        activation="logistic",
        solver="adam",
        learning_rate_init=1e-3,
        batch_size=256,
        alpha=0.0,
        random_state=0,
    )
    with blas_threads(threads), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        start = time.perf_counter()
        for _ in range(epochs):
            ref.partial_fit(x, y)
    return (time.perf_counter() - start) / epochs


def full_run(frames: int) -> None:
    t0 = time.perf_counter()
    seconds = frames / 2 / 30 / len(MOTIONS) / 0.8  # one occluded copy per frame, 20 % held out
    sessions = [sf.sim.simulate("paper3", m, seconds=seconds, seed=100 + i) for i, m in enumerate(MOTIONS)]
    t1 = time.perf_counter()
    config = TrainConfig()
    train, val = sf.training.build_datasets(sessions, "truth", config)
    t2 = time.perf_counter()
    with blas_threads(config.blas_threads):
        net, stats, history = sf.training.fit(train, val, config, progress=True)
    t3 = time.perf_counter()
    print(f"\n--full: {len(train)} training + {len(val)} validation frames")
    print(
        f"  simulate {t1 - t0:6.1f} s | features (Rust) + augmentation {t2 - t1:6.1f} s | training {t3 - t2:6.1f} s "
        f"({len(history)} epochs, {np.mean([h['seconds'] for h in history]):.2f} s/epoch) | total {t3 - t0:6.1f} s"
    )
    best = min(history, key=lambda h: h["val_loss"])
    print(
        f"  best epoch {best['epoch']}: validation RMSE {best['val_rmse_mm']:.1f} mm per coordinate; "
        f"goal < 300 s for training: {'met' if t3 - t2 < 300 else 'NOT met'}"
    )


HELD_OUT_MOTIONS = ["walk_in_place", "hands_behind_back"]
SEEN_MOTIONS = ["walk", "arms", "squat", "turn", "reach"]
DUAL = "azure_kinect_dual_bodytracking_csv/bjarne_trial"
DATA_DIR = Path(__file__).resolve().parents[2] / "shared" / "data"


def training_sessions(rig, frames: int, motions: list[str], seed: int, freestyle_share: float = 0.0, **kw):
    """Sessions of single motions and of random motion sequences, plus ``freestyle_share`` of the
    frames as sessions of the random-pose ``freestyle`` motion, totalling about ``frames`` frames.

    The recipe is :func:`skelfuse.training.recipes.simulated_sessions`: ``motions`` may also hold
    ``.bvh`` clips or folders of them (real motion capture, one session per clip; ``real_share=``
    sets their share of the frames). Names alone give the sessions this bench always trained on."""
    from skelfuse.training.recipes import simulated_sessions

    return simulated_sessions(rig, frames, motions, seed, freestyle_share, **kw)


def ratio_line(name: str, merged: dict) -> str:
    m = merged["methods"]
    mlp, conf = m["mlp"], m["confidence"]
    return (
        f"  {name:34s} mlp/confidence overall {mlp['mpjpe_mm'] / conf['mpjpe_mm']:.2f} (goal <= 0.85), "
        f"occluded in >=1 view {mlp['mpjpe_occluded_any_mm'] / conf['mpjpe_occluded_any_mm']:.2f} (goal <= 0.7); "
        f"mlp {mlp['mpjpe_mm']:.1f} mm vs confidence {conf['mpjpe_mm']:.1f}, robust {m['robust']['mpjpe_mm']:.1f}"
    )


def simulated_goals(out, frames: int, freestyle_share: float = 0.0) -> dict:
    from skelfuse.evaluation import evaluate, merge, write_report
    from skelfuse.evaluation.report import markdown_table

    t0 = time.perf_counter()
    # The choreographies alone: with the trust region (max_correction_mm) they measured better on the
    # held-out and trained motions than half random poses, and 0.01 worse on real motion capture
    # (three training seeds, docs/learning.md); --freestyle-share trains with them.
    sessions = training_sessions("paper3", int(frames / 2 / 0.8), MOTIONS, seed=10, freestyle_share=freestyle_share)
    t1 = time.perf_counter()
    model = sf.training.train(sessions, target="truth", seed=0)
    t2 = time.perf_counter()
    model.save(out / "model_paper3.safetensors")
    record = __import__("json").loads(model.training)
    print(
        f"trained on {record['train_frames']} frames ({len(sessions)} sessions, simulated in {t1 - t0:.0f} s): "
        f"{t2 - t1:.0f} s including features, {len(record['history'])} epochs, best val RMSE {record['best_val_rmse_mm']:.1f} mm"
    )
    groups = {
        "held-out motions": [(m, 900 + i) for i, m in enumerate(HELD_OUT_MOTIONS)],
        "trained motions, new seeds": [(m, 500 + i) for i, m in enumerate(SEEN_MOTIONS)],
    }
    # Real human motion, never trained on: the motion-capture clips of ../shared/data played by the simulator.
    clips = sorted((DATA_DIR / "mocap_bvh").glob("*.bvh"))
    if clips:
        groups["real motion capture (BVH)"] = [(str(c), 700 + i) for i, c in enumerate(clips)]
    summary = {"train_seconds": t2 - t1, "train_frames": record["train_frames"], "epochs": len(record["history"])}
    for name, specs in groups.items():
        results, last = [], None
        for motion, seed in specs:
            session = sf.sim.simulate("paper3", motion, seconds=20, seed=seed)
            r, preds = evaluate(model, session, return_predictions=True)
            results.append(r)
            last = (preds, session)
        merged = merge(results)
        folder = out / "".join(c if c.isalnum() else "_" for c in name).strip("_")
        write_report(merged, folder, preds=last[0], session=last[1], history=record["history"])
        print(f"\n## {name}\n")
        print(markdown_table(merged))
        print(ratio_line(name, merged))
        spread = seed_spread(model, specs)
        print(
            f"  {'':34s} the same motions at {len(spread)} other simulator seeds (+10, +20, ...): occluded "
            + " ".join(f"{r['occluded']:.3f}" for r in spread)
            + f", mean {np.mean([r['occluded'] for r in spread]):.3f}; overall mean {np.mean([r['overall'] for r in spread]):.3f}"
        )
        summary[name] = {**merged, "other_seeds": spread}
    return summary


def seed_spread(model, specs, shifts=(10, 20, 30, 40)) -> list[dict]:
    """mlp ÷ confidence (overall, occluded in >= 1 view) of the group ``specs`` played again at each
    seed + shift: how much a group of a few sessions' ratio moves with the simulator's draw. Session
    means weighted by frames, as :func:`skelfuse.evaluation.merge` does."""
    from skelfuse.evaluation.metrics import mean_where, occlusion_masks

    out = []
    for shift in shifts:
        sums = {"mlp": np.zeros(2), "confidence": np.zeros(2)}
        for motion, seed in specs:
            session = sf.sim.simulate("paper3", motion, seconds=20, seed=seed + shift)
            truth, occluded = session.measured_truth(), occlusion_masks(session.confidence)[0]
            for name, method in (("mlp", model), ("confidence", "confidence")):
                error = np.linalg.norm(sf.Fuser(session.rig, method).fuse_batch(session.positions, session.confidence) - truth, axis=-1)
                sums[name] += len(session) * np.array([mean_where(error), mean_where(error, occluded)])
        overall, occluded = sums["mlp"] / sums["confidence"]
        out.append({"shift": shift, "overall": float(overall), "occluded": float(occluded)})
    return out


def floor_rig(real_rig):
    """The calibrated real rig (world = master's depth frame) re-expressed in the simulator's world for
    the real geometry (dual_real: floor at y = 0, y down), so the simulator can train a network for it."""
    from skelfuse.rig import Rig

    sim_rig = sf.sim.make_rig("dual_real")
    world_from_master = sim_rig.world_from_camera[0]
    return Rig(
        np.einsum("ab,kbc->kac", world_from_master, real_rig.world_from_camera),
        camera_ids=list(real_rig.camera_ids),
        metadata={"sim": sim_rig.metadata["sim"]},
    )


def real_sessions(data_dir):
    sessions = {}
    for name in ("01", "02", "03"):
        recs = [
            sf.io.read_k4abt_csv(f"{data_dir}/{DUAL}/{name}_{side}/positions_3d.csv", orientations=False)
            for side in ("master", "sub")
        ]
        sessions[name] = sf.io.match_frames(recs, tolerance_us=8_000, min_cameras=2)
    rig = floor_rig(sf.calibration.calibrate_from_skeletons(sessions["01"].positions, sessions["01"].confidence))
    for s in sessions.values():
        s.rig = rig
    return sessions, rig


def real_goals(out, data_dir, frames: int) -> dict:
    from skelfuse.evaluation import real_data_test
    from skelfuse.evaluation.report import real_data_markdown

    sessions, rig = real_sessions(data_dir)
    sim_model = sf.training.train(
        training_sessions(rig, frames, ["squat", "arms", "reach", "idle", "walk_in_place", "hands_chest"], seed=40),
        target="truth",
        seed=0,
    )
    sim_model.save(out / "model_dual_sim.safetensors")
    summary = {}
    runs = [("network trained on the simulated real rig", sim_model, name) for name in ("01", "02", "03")]
    for name in ("01", "02", "03"):  # leave one set out: self-supervised on the other two
        others = [sessions[o] for o in ("01", "02", "03") if o != name]
        model = sf.training.train(others, target="consensus", seed=0, progress=False)
        model.save(out / f"model_dual_consensus_without_{name}.safetensors")
        runs.append(("network trained on the two other real sets (consensus)", model, name))
    for label, model, name in runs:
        r = real_data_test(sessions[name], model)
        summary[f"{label}, set {name}"] = r
        print(f"\n### Real set {name}, {label}\n")
        print(real_data_markdown(r))
    for label in dict.fromkeys(label for label, _, _ in runs):
        parts = [v for k, v in summary.items() if k.startswith(label)]
        cases = sum(p["cases"] for p in parts)
        mean = {m: sum(p["methods"][m]["mean_mm"] * p["cases"] for p in parts) / cases for m in parts[0]["methods"]}
        print(
            f"  {label}: all sets, {cases} cases: "
            + ", ".join(f"{m} {v:.1f} mm (×{v / mean['trust LOW view']:.2f})" for m, v in mean.items())
        )
        summary[f"{label}, all sets"] = {"cases": cases, "mean_mm": mean}
    return summary


def goals(out_dir: str, frames: int, freestyle_share: float = 0.0) -> None:
    import json

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = {"simulated": simulated_goals(out, frames, freestyle_share)}
    if (DATA_DIR / DUAL).exists():
        summary["real"] = real_goals(out, DATA_DIR, frames // 3)
    (out / "goals.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    print(f"\nwrote {out / 'goals.json'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=20000, help="training frames for the per-epoch timings")
    ap.add_argument("--epochs", type=int, default=3, help="epochs timed per contender")
    ap.add_argument("--full", action="store_true", help="also the 100k-frame end-to-end run (several minutes)")
    ap.add_argument("--full-frames", type=int, default=100_000)
    ap.add_argument("--goals", action="store_true", help="measure the issue's goals (several minutes)")
    ap.add_argument("--out", default="goals_report", help="output folder of --goals")
    ap.add_argument("--freestyle-share", type=float, default=0.0, help="share of --goals' training frames of random poses (freestyle)")
    args = ap.parse_args()
    if args.goals:
        goals(args.out, args.full_frames, args.freestyle_share)
        return
    data = training_data(args.frames)
    stats = Standardisation.of(data)
    x, y, m = stats.inputs(data.features), stats.outputs(data.targets), data.mask
    n = len(x)
    print(f"{n} frames, {x.shape[1]} → 128·128·128 → {y.shape[1]}, Adam, batch 256 (ms per 1000 frames per epoch)")
    rows = [
        ("ours, NumPy, 1 BLAS thread", time_ours(x, y, m, args.epochs, 1)),
        ("ours, NumPy, default BLAS threads", time_ours(x, y, m, args.epochs, None)),
        ("scikit-learn MLPRegressor.partial_fit, 1 thread", time_sklearn(x, y, args.epochs, 1)),
    ]
    base = rows[0][1]
    for name, t in rows:
        print(f"  {name:50s} {1000 * t / n * 1000:8.1f} ms   ×{t / base:5.2f} vs ours")
    sub = slice(0, min(n, 5000))
    t_sgd = time_ours(x[sub], y[sub], m[sub], 1, 1, batch=1, optimizer="sgd", lr=0.01)
    print(
        f"  {'plain SGD, batch 1 (the paper), 1 thread':50s} {1000 * t_sgd / len(x[sub]) * 1000:8.1f} ms   ×{t_sgd / len(x[sub]) / (base / n):5.2f} vs ours"
    )
    if args.full:
        full_run(args.full_frames)


if __name__ == "__main__":
    main()
