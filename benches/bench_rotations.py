"""Joint rotations per frame: the former NumPy solver against the Rust core, side by side.

Run: ``python benches/bench_rotations.py [--seconds 4] [--repeat 5]``. On a fused simulated 3-camera
walk (K4ABT, 32 joints), times per frame, best of ``--repeat`` runs:

* ``solve_frame``: one call per frame, as a live sink does (``LivePoses`` → ``RotationSolver``);
* ``solve_frame + fused orientations``: the same with every joint's K4ABT orientation given;
* ``sequence``: a whole session (``solve_rotations``: the core solves it in one call);
* ``live update``: ``LivePoses.update`` (hold missing joints + solve), what ``serve --vmc`` runs per
  person per tick;
* ``K4ABT quaternions``: ``JointRotations.k4abt_quaternions`` (matrices → continuous quaternions).

The reference is tests/rotations_reference.py (the NumPy code as it was before the move), so both
columns run in this process on the same data. Prints each one's ratio reference / core.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from timing import best_of  # benches/timing.py, beside this script

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    import numpy as np
    import rotations_reference as ref

    import skelfuse as sf
    from skelfuse.export import live
    from skelfuse.export.rotations import BodyAxes, RotationSolver, fill_missing, k4abt_frames, solve_rotations

    topology = sf.K4ABT_32
    session = sf.sim.simulate("paper3", "walk", seconds=args.seconds, fps=30, seed=0)
    fused = sf.Fuser(session.rig, "robust").fuse_batch(session.positions, session.confidence)
    filled = fill_missing(fused, topology).astype(np.float64)
    n = len(filled)
    axes = BodyAxes.estimate(filled, topology, session.rig)
    rotations = solve_rotations(filled, topology, axes)
    orientations = k4abt_frames(rotations.rest_relative, topology, axes)
    mask = np.ones(filled.shape[:2], dtype=bool)

    def per_frame(solver_class, with_orientations: bool):
        def run() -> None:
            solver = solver_class(topology, axes)
            for t in range(n):
                if with_orientations:
                    solver.solve_frame(filled[t], orientations[t], mask[t])
                else:
                    solver.solve_frame(filled[t])

        return run

    def live_update(solver_class):
        def run() -> None:
            original = live.RotationSolver
            live.RotationSolver = solver_class
            try:
                poses = live.LivePoses(topology, axes)
                for t in range(n):
                    poses.update(1, fused[t])
            finally:
                live.RotationSolver = original

        return run

    def quaternions_reference() -> None:
        ref.continuous(ref.quat_from_matrix(k4abt_frames(rotations.rest_relative, topology, axes)))

    rows = [
        ("solve_frame", per_frame(ref.ReferenceRotationSolver, False), per_frame(RotationSolver, False)),
        (
            "solve_frame + orientations",
            per_frame(ref.ReferenceRotationSolver, True),
            per_frame(RotationSolver, True),
        ),
        (
            "sequence (solve_rotations)",
            lambda: ref.solve_sequence(filled, topology, axes),
            lambda: solve_rotations(filled, topology, axes),
        ),
        ("live update (hold + solve)", live_update(ref.ReferenceRotationSolver), live_update(RotationSolver)),
        ("K4ABT quaternions", quaternions_reference, rotations.k4abt_quaternions),
    ]
    print(f"{n} frames of a fused 3-camera walk, {len(topology.names)} joints; per frame, best of {args.repeat}:")
    print(f"{'step':30s} {'NumPy ms':>10s} {'core ms':>10s} {'ratio':>8s}")
    for name, reference, core in rows:
        reference_ms = best_of(args.repeat, reference) / n * 1e3
        core_ms = best_of(args.repeat, core) / n * 1e3
        print(f"{name:30s} {reference_ms:10.4f} {core_ms:10.4f} {reference_ms / core_ms:7.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
