"""``skelfuse demo``: the whole method on one laptop, no camera needed.

1. simulate the paper's three-camera rig watching a person through the paper's occlusion cases
   (hands behind the back and in front of the chest, reaching across the body, crossed legs,
   turning), with the body tracker's confidences, noise, predictions and left/right swaps;
2. calibrate the rig from the skeletons alone (no chessboard) and compare it with the true rig;
3. train the BP fusion network on those sessions (target: the simulator's truth);
4. evaluate every method — each camera alone, mean, confidence, robust, the network, the network
   with the One-Euro filter — on a session it was not trained on, and time ``fuse()``;
5. write a report: results.json, results.md and plots (loss curves, a hand's trajectory in each
   view and fused, per-joint errors, the most occluded frame from the front and the side with each
   view's guesses and their errors in mm).

``--live`` instead runs three simulated capture nodes, the fusion server and a subscriber on
loopback, with the server's status line.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

#: The paper's occlusion cases (Fig. 4-5) plus walking and turning, played in sequence.
DEMO_MOTIONS = ["walk", "hands_behind_back", "reach", "hands_chest", "cross_legs", "arms", "turn"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="simulate a 3-camera rig, calibrate, train the fusion network, evaluate every method, report",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--rig", default="paper3", help="simulator rig name (paper3, ring:N, dual_real) or rig file (default: paper3)")
    p.add_argument("--full", action="store_true", help="train on 900 s of motion for up to 100 epochs (about 1-1.5 min on 2 cores; the default trains on 300 s for up to 30)")
    p.add_argument("--train-seconds", type=float, default=None, help="simulated seconds to train on (default: 300 = 9,000 frames; 900 with --full)")
    p.add_argument("--epochs", type=int, default=None, help="most training epochs (default: 30; 100 with --full)")
    p.add_argument("--test-seconds", type=float, default=60.0, help="simulated seconds of the held-out test session (default: 60)")
    p.add_argument("--seed", type=int, default=0, help="random seed of everything (default: 0)")
    p.add_argument("-o", "--out", type=Path, default=Path("skelfuse-demo"), help="report folder (default: ./skelfuse-demo)")
    p.add_argument("--live", action="store_true", help="run the live system on loopback instead (capture nodes, server, subscriber)")
    p.add_argument("--live-seconds", type=float, default=10.0, help="how long --live runs (default: 10 s)")
    p.set_defaults(func=run)


#: The default run takes about 20 s on 2 cores; its network's MPJPE on the test session measured
#: 15.8 mm against 15.7 trained on twice the motion for twice the epochs. --full trains on three
#: times the motion for up to 100 epochs (the demo's default before).
QUICK = {"train_seconds": 300.0, "epochs": 30}
FULL = {"train_seconds": 900.0, "epochs": 100}


def run(args: argparse.Namespace) -> int:
    for key, value in (FULL if args.full else QUICK).items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    if args.live:
        from ..net.live_demo import run_live_demo

        run_live_demo(seconds=args.live_seconds, rig=args.rig, seed=args.seed)  # prints its own summary
        return 0
    return run_offline(args)


def in_rig_frame(session, rig, world_from_rig: np.ndarray):
    """``session`` with ``rig`` as its rig and the truth re-expressed in that rig's world.

    ``world_from_rig`` (float64[4,4]) maps the new rig's world into the session's old world.
    """
    from ..session import Session

    import skelfuse as sf

    rig_from_world = np.linalg.inv(world_from_rig)
    truth = None if session.truth is None else sf.transform_points(rig_from_world, session.truth)
    return Session(
        positions=session.positions, confidence=session.confidence, timestamps_us=session.timestamps_us,
        rig=rig, topology=session.topology, truth=truth, orientations=session.orientations,
        body_ids=session.body_ids, metadata=dict(session.metadata),
    )


def rig_errors(estimated, true_world_from_camera: np.ndarray) -> list[tuple[float, float]]:
    """Per camera, (rotation error °, translation error mm) of ``estimated`` against the truth, both
    expressed relative to camera 0."""
    true_rel = np.linalg.inv(true_world_from_camera[0]) @ true_world_from_camera
    est_rel = np.linalg.inv(estimated.world_from_camera[0]) @ estimated.world_from_camera
    out = []
    for t, e in zip(true_rel, est_rel):
        d = np.linalg.inv(t) @ e
        angle = np.degrees(np.arccos(np.clip((np.trace(d[:3, :3]) - 1) / 2, -1, 1)))
        out.append((float(angle), float(np.linalg.norm(d[:3, 3]))))
    return out


def time_fuse_us(fuser, session, frames: int = 500) -> float:
    """p50 µs of one ``fuse()`` call from Python, over the session's first ``frames`` frames (each
    frame's arrays picked out before the clock starts, after a warm-up pass: the call, not NumPy's
    indexing or a cold cache, as benches/bench_fuse.py times it)."""
    n = min(frames, session.num_frames)
    views = [(session.positions[t], session.confidence[t]) for t in range(n)]
    for positions, confidence in views[:100]:
        fuser.fuse(positions, confidence)
    ticks = np.empty(n)
    for t, (positions, confidence) in enumerate(views):
        t0 = time.perf_counter_ns()
        fuser.fuse(positions, confidence)
        ticks[t] = time.perf_counter_ns() - t0
    return float(np.median(ticks) / 1e3)


def run_offline(args: argparse.Namespace) -> int:
    import skelfuse as sf
    from tqdm import tqdm

    from ..evaluation import evaluate, write_report
    from ..evaluation.report import markdown_table
    from ..training import history_of

    started = time.perf_counter()
    steps: dict[str, float] = {}

    def step_done(name: str, since: float) -> float:
        now = time.perf_counter()
        steps[name] = now - since
        return now

    t = started
    session_seconds = 60.0
    n_train = max(1, int(round(args.train_seconds / session_seconds)))
    train = []
    for i in tqdm(range(n_train), desc="1/5 simulating", unit="session"):
        motions = DEMO_MOTIONS[i % len(DEMO_MOTIONS):] + DEMO_MOTIONS[: i % len(DEMO_MOTIONS)]
        train.append(sf.sim.simulate(rig=args.rig, motion=motions, seconds=session_seconds, seed=args.seed * 1000 + i + 1))
    test = sf.sim.simulate(rig=args.rig, motion=DEMO_MOTIONS, seconds=args.test_seconds, seed=args.seed * 1000 + 999)
    true_rig = train[0].rig
    t = step_done("simulating", t)

    print("2/5 calibrating the rig from the skeletons of the first session (no chessboard)…")
    calibrated = sf.calibration.calibrate_from_skeletons(train[0].positions, train[0].confidence, camera_ids=true_rig.camera_ids)
    errors = rig_errors(calibrated, true_rig.world_from_camera)
    for cam, (deg, mm) in zip(calibrated.camera_ids, errors):
        print(f"    camera {cam}: {deg:.2f}° and {mm:.1f} mm from the true rig")
    # The calibrated world is camera 0's frame: put the truth there too, so everything downstream
    # (training targets, evaluation) uses the calibrated rig, as it would with real cameras.
    world_from_calibrated = true_rig.world_from_camera[0] @ np.linalg.inv(calibrated.world_from_camera[0])
    train = [in_rig_frame(s, calibrated, world_from_calibrated) for s in train]
    test = in_rig_frame(test, calibrated, world_from_calibrated)
    t = step_done("calibrating", t)

    frames = sum(s.num_frames for s in train)
    print(f"3/5 training the BP network on {frames} frames ({n_train} sessions, at most {args.epochs} epochs)…")
    model = sf.training.train(train, target="truth", seed=args.seed, max_epochs=args.epochs)
    t = step_done("training", t)

    print(f"4/5 evaluating every method on a held-out session ({test.num_frames} frames)…")
    result, preds = evaluate(model, test, return_predictions=True)
    speed = {
        method: time_fuse_us(sf.Fuser(calibrated, model if method == "mlp" else method), test)
        for method in ("mean", "confidence", "robust", "mlp")
    }
    result["fuse_p50_us"] = speed
    result["calibration"] = {
        "camera_errors_deg_mm": errors,
        "residuals_mm": getattr(calibrated, "residuals_mm", None),
    }

    t = step_done("evaluating", t)

    print("5/5 writing the report…")
    args.out.mkdir(parents=True, exist_ok=True)
    paths = write_report(result, args.out, preds=preds, session=test, history=history_of(model))
    model.save(args.out / "model.safetensors")
    calibrated.save(args.out / "rig.json")
    step_done("report", t)

    print()
    print(markdown_table(result))
    print("fuse() p50 per frame from Python (µs): " + ", ".join(f"{m} {us:.1f}" for m, us in speed.items()))
    print(f"report: {', '.join(str(p) for p in paths.values())}; model {args.out / 'model.safetensors'}, rig {args.out / 'rig.json'}")
    print(f"done in {time.perf_counter() - started:.0f} s (" + ", ".join(f"{k} {v:.0f} s" for k, v in steps.items()) + ")"
          + ("" if args.full else "; --full trains on 900 s for up to 100 epochs"))
    return 0

