"""Accuracy of the mirrored-view fix across rigs, motions and seeds, and how it depends on when fusion starts.

    python benches/bench_mirror.py [--seconds 6] [--seeds 3] [--first-seed 0]

* every simulated motion on ``paper3``, ``ring:4`` and ``ring:8`` with a few seeds: the
  ``confidence`` fuser's mean joint error (mm) against the truth with and without the fix, the mean
  and the worst session, and the sessions where the fix does worse than no fix;
* the start-phase scan: the two-person ``paper3`` walk of the network tests (``SimScene``, seed 0 by default)
  fused for 50 frames from every second start frame of its ping-pong cycle, one fuser per person;
  prints the start frames where a person ends up fused with mirrored labels (median error > 80 mm).

Takes ~15 s. Nothing is asserted; docs/learning.md quotes the numbers.
"""

from __future__ import annotations

import argparse

import numpy as np
import skelfuse as sf
from skelfuse.net.sources import SimScene

RIGS = ("paper3", "ring:4", "ring:8")
#: Median error (mm) above which a person counts as fused with mirrored labels (right labels: ~20 mm).
LOCKED_MM = 80.0


def session_errors(seconds: float, seeds: range) -> list[tuple[str, str, int, float, float]]:
    """(rig, motion, seed, error with the fix, error without), mean joint error in mm."""
    rows = []
    for rig in RIGS:
        for motion in sf.sim.motion_names():
            for seed in seeds:
                s = sf.sim.simulate(rig, motion, seconds=seconds, seed=seed)
                errors = []
                for fix in (True, False):
                    fused = sf.Fuser(s.rig, "confidence", fix_mirrored=fix).fuse_batch(s.positions, s.confidence)
                    errors.append(float(np.nanmean(np.linalg.norm(fused - s.truth, axis=-1))))
                rows.append((rig, motion, seed, *errors))
    return rows


def start_phase_scan(seed: int, frames: int = 50) -> list[tuple[int, list[float]]]:
    """(start frame, median error per person) for every second start frame of the cycle."""
    scene = SimScene("paper3", people=2, seconds=4, seed=seed)
    j = scene.sessions[0].positions.shape[2]
    out = []
    for n0 in range(0, 2 * scene.num_frames - 2, 2):
        medians = []
        for person in range(2):
            fuser, errors = sf.Fuser(scene.rig, "robust"), []
            for n in range(n0, n0 + frames):
                positions = np.zeros((scene.rig.num_cameras, j, 3), np.float32)
                confidence = np.zeros((scene.rig.num_cameras, j), np.uint8)
                for k in range(scene.rig.num_cameras):
                    frame = scene.camera_frame(k, n)
                    if frame is not None and person + 1 in frame[1].tolist():
                        b = frame[1].tolist().index(person + 1)
                        positions[k], confidence[k] = frame[2][b], frame[3][b]
                fused = fuser.fuse(positions, confidence).positions
                errors.append(np.nanmean(np.linalg.norm(fused - scene.truth_in_world(n)[person], axis=-1)))
            medians.append(float(np.median(errors)))
        out.append((n0, medians))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=6.0, help="length of each simulated session (s)")
    parser.add_argument("--seeds", type=int, default=3, help="seeds per rig and motion")
    parser.add_argument("--first-seed", type=int, default=0, help="first simulator seed (also the scan scene's)")
    args = parser.parse_args()

    seeds = range(args.first_seed, args.first_seed + args.seeds)
    rows = session_errors(args.seconds, seeds)
    with_fix, without = np.array([r[3] for r in rows]), np.array([r[4] for r in rows])
    print(f"{len(rows)} sessions ({', '.join(RIGS)} x {len(sf.sim.motion_names())} motions x seeds {seeds.start}-{seeds.stop - 1}, {args.seconds:g} s, confidence fuser)")
    print(f"  mean error   with the fix {with_fix.mean():6.1f} mm   without {without.mean():6.1f} mm   (x{without.mean() / with_fix.mean():.2f})")
    worst = int(np.argmax(with_fix))
    print(f"  worst session with the fix {with_fix[worst]:6.1f} mm ({rows[worst][0]} {rows[worst][1]} seed {rows[worst][2]}; without {without[worst]:.1f} mm)")
    for rig, motion, seed, a, b in rows:
        if a > b:
            print(f"  fix worse than none: {rig:7s} {motion:18s} seed {seed}: {a:6.1f} vs {b:6.1f} mm")

    scan = start_phase_scan(args.first_seed)
    locked = [(n0, m) for n0, m in scan if max(m) > LOCKED_MM]
    print(f"start-phase scan, two-person paper3 walk (seed {args.first_seed}): {len(locked)} of {len(scan)} start frames lock a person mirrored")
    for n0, medians in locked:
        print(f"  start frame {n0:3d}: median error per person " + ", ".join(f"{m:.0f}" for m in medians) + " mm")
    fine = [max(m) for _, m in scan if max(m) <= LOCKED_MM]
    if fine:
        print(f"  the other starts: {min(fine):.0f}-{max(fine):.0f} mm")


if __name__ == "__main__":
    main()
