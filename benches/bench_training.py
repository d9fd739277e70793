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

Absolute times on a shared machine drift; ratios much less. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import time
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

    ref = MLPRegressor(hidden_layer_sizes=(128, 128, 128), activation="logistic", solver="adam", learning_rate_init=1e-3, batch_size=256,
                       alpha=0.0, random_state=0)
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
    print(f"  simulate {t1 - t0:6.1f} s | features (Rust) + augmentation {t2 - t1:6.1f} s | training {t3 - t2:6.1f} s "
          f"({len(history)} epochs, {np.mean([h['seconds'] for h in history]):.2f} s/epoch) | total {t3 - t0:6.1f} s")
    best = min(history, key=lambda h: h["val_loss"])
    print(f"  best epoch {best['epoch']}: validation RMSE {best['val_rmse_mm']:.1f} mm per coordinate; "
          f"goal < 300 s for training: {'met' if t3 - t2 < 300 else 'NOT met'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=20000, help="training frames for the per-epoch timings")
    ap.add_argument("--epochs", type=int, default=3, help="epochs timed per contender")
    ap.add_argument("--full", action="store_true", help="also the 100k-frame end-to-end run (several minutes)")
    ap.add_argument("--full-frames", type=int, default=100_000)
    args = ap.parse_args()
    data = training_data(args.frames)
    stats = Standardisation.of(data)
    x, y, m = stats.inputs(data.features), stats.outputs(data.targets), data.mask
    n = len(x)
    print(f"{n} frames, {x.shape[1]} → 128·128·128 → {y.shape[1]}, Adam, batch 256 (ms per 1000 frames per epoch)")
    rows = [("ours, NumPy, 1 BLAS thread", time_ours(x, y, m, args.epochs, 1)),
            ("ours, NumPy, default BLAS threads", time_ours(x, y, m, args.epochs, None)),
            ("scikit-learn MLPRegressor.partial_fit, 1 thread", time_sklearn(x, y, args.epochs, 1))]
    base = rows[0][1]
    for name, t in rows:
        print(f"  {name:50s} {1000 * t / n * 1000:8.1f} ms   ×{t / base:5.2f} vs ours")
    sub = slice(0, min(n, 5000))
    t_sgd = time_ours(x[sub], y[sub], m[sub], 1, 1, batch=1, optimizer="sgd", lr=0.01)
    print(f"  {'plain SGD, batch 1 (the paper), 1 thread':50s} {1000 * t_sgd / len(x[sub]) * 1000:8.1f} ms   ×{t_sgd / len(x[sub]) / (base / n):5.2f} vs ours")
    if args.full:
        full_run(args.full_frames)


if __name__ == "__main__":
    main()
