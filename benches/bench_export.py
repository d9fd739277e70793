"""Output costs per frame, side by side with the fusion they follow: is a live 30 fps stream affordable?

Run: ``python benches/bench_export.py [--seconds 4] [--repeat 3]``. On a simulated 3-camera walk,
prints the per-frame time of: fusing (Rust ``Fuser.fuse_batch``), joint rotations
(``solve_rotations``, the Rust core; ``bench_rotations.py`` compares it with the former NumPy code), one VMC bundle (solve + encode + UDP send to a closed loopback port),
one LSL sample (if pylsl is installed), and writing the BVH; then each one's ratio to fusing and
to the 33.3 ms frame budget at 30 fps. Times are the best of ``--repeat`` runs.
"""

from __future__ import annotations

import argparse
import os
import tempfile

from timing import best_of  # benches/timing.py, beside this script

FRAME_BUDGET_MS = 1000.0 / 30.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    import skelfuse as sf
    from skelfuse.export import fill_missing, solve_rotations
    from skelfuse.export.bvh import write_bvh

    session = sf.sim.simulate("paper3", "walk", seconds=args.seconds, fps=30, seed=0)
    n = session.num_frames
    fuser = sf.Fuser(session.rig, "robust")
    fused, conf, _ = fuser.fuse_batch(session.positions, session.confidence, with_confidence=True)
    filled = fill_missing(fused, sf.K4ABT_32)
    rows: list[tuple[str, float]] = []
    rows.append(
        (
            "fuse (robust, Rust)",
            best_of(args.repeat, lambda: fuser.fuse_batch(session.positions, session.confidence)) / n,
        )
    )
    rotations = solve_rotations(filled, sf.K4ABT_32, rig=session.rig)
    rows.append(
        ("joint rotations", best_of(args.repeat, lambda: solve_rotations(filled, sf.K4ABT_32, rig=session.rig)) / n)
    )
    try:
        from skelfuse.export.vmc import VmcSink

        def vmc() -> None:
            sink = VmcSink("127.0.0.1", 9, rig=session.rig)  # port 9 (discard): nobody listens
            for t in range(n):
                sink.send(t * 33_333, 1, fused[t], conf[t])
            sink.close()

        rows.append(("VMC bundle (solve + send)", best_of(args.repeat, vmc) / n))
    except sf.InputValueError as e:
        print(f"VMC skipped: {e}")
    try:
        from skelfuse.export.lsl import LslSink

        sink = LslSink(f"bench-{os.getpid()}", rig=session.rig)
        rows.append(
            ("LSL sample", best_of(args.repeat, lambda: [sink.send(t, 1, fused[t], conf[t]) for t in range(n)]) / n)
        )
        sink.close()
    except sf.InputValueError as e:
        print(f"LSL skipped: {e}")
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "bench.bvh")
        rows.append(
            ("BVH write", best_of(args.repeat, lambda: write_bvh(path, filled, rotations, frame_time_s=1 / 30)) / n)
        )
    fuse_s = rows[0][1]
    print(f"{n} frames of a 3-camera walk; per frame:")
    print(f"{'step':28s} {'ms/frame':>10s} {'x fuse':>8s} {'% of 30 fps budget':>20s}")
    for name, seconds in rows:
        ms = seconds * 1e3
        print(f"{name:28s} {ms:10.3f} {seconds / fuse_s:8.1f} {100 * ms / FRAME_BUDGET_MS:19.1f}%")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
