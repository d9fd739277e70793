"""Masked-joint completion on every real dual Azure Kinect set, per rig and pooled.

    python benches/bench_realdata.py [--network] [--json out.json]

For each set of ``../shared/data/azure_kinect_dual_bodytracking_csv`` (``bjarne_trial`` 01–11, one
rig; ``arne_flywheel`` 01, 02, 04–09, another subject and rig): match the two cameras' frames,
calibrate the pair from the skeletons themselves (``calibrate_from_skeletons``: nothing of the set's
rig is given), and run the real-data test (``skelfuse.evaluation.real_data_test``): wherever one
camera sees a joint MEDIUM and the other only guesses it LOW, the MEDIUM value is hidden and every
method's fused joint is compared with it. Printed per rig and pooled over both (case-weighted), each
method's mean error in mm and its ratio to trusting the LOW guess, beside the baselines that learn
nothing (trusting LOW; holding the joint's last observed value) and ``robust`` without its memory.

``--network`` also trains the network leave-one-rig-out (self-supervised, ``target="consensus"``, on
every set of one rig, each with its own calibration) and tests it on the other rig's sets, both ways
(a model refuses a rig none of its training rigs is: that is printed as such).
Nothing here is tuned to these sets: it measures the defaults.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import skelfuse as sf
from skelfuse.evaluation import real_data_test

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "azure_kinect_dual_bodytracking_csv"
RIGS = ("bjarne_trial", "arne_flywheel")


def real_sets(data: Path = DATA) -> dict[tuple[str, str], object]:
    """{(rig, set): Session} with each set calibrated from its own skeletons."""
    sessions = {}
    for rig in RIGS:
        for master in sorted((data / rig).glob("*_master")):
            name = master.name.split("_")[0]
            recs = [sf.io.read_k4abt_csv(data / rig / f"{name}_{side}" / "positions_3d.csv", orientations=False) for side in ("master", "sub")]
            session = sf.io.match_frames(recs, tolerance_us=8_000, min_cameras=2)
            session.rig = sf.calibration.calibrate_from_skeletons(session.positions, session.confidence)
            sessions[(rig, name)] = session
    return sessions


def pooled(results: list[dict]) -> dict[str, dict]:
    """Case-weighted mean error and ratio to trusting LOW of each method over several tests."""
    cases = sum(r["cases"] for r in results)
    out = {}
    for method in results[0]["methods"]:
        mean = sum(r["methods"][method]["mean_mm"] * r["cases"] for r in results) / cases
        low = sum(r["methods"]["trust LOW view"]["mean_mm"] * r["cases"] for r in results) / cases
        out[method] = {"mean_mm": mean, "ratio_to_low": mean / low}
    return {"cases": cases, "methods": out}


def table(title: str, summary: dict) -> str:
    lines = [f"### {title}: {summary['cases']} hidden MEDIUM joints", "", "| method | mean error mm | ÷ trusting LOW |", "|---|---:|---:|"]
    for name, m in summary["methods"].items():
        lines.append(f"| {name} | {m['mean_mm']:.1f} | {m['ratio_to_low']:.3f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--network", action="store_true", help="also train the network leave-one-rig-out (minutes)")
    ap.add_argument("--json", default=None, help="write the results here")
    args = ap.parse_args()
    if not DATA.exists():
        raise SystemExit(f"real data not found: {DATA}")
    t0 = time.perf_counter()
    sessions = real_sets()
    print(f"{len(sessions)} real sets read and calibrated from their skeletons in {time.perf_counter() - t0:.0f} s")
    per_set = {key: real_data_test(s) for key, s in sessions.items()}
    summary = {}
    for rig in RIGS:
        summary[rig] = pooled([r for (g, _), r in per_set.items() if g == rig])
        print(table(f"{rig} (hand-made fusers, defaults)", summary[rig]))
    summary["pooled"] = pooled(list(per_set.values()))
    print(table("both rigs pooled (hand-made fusers, defaults)", summary["pooled"]))
    if args.network:
        for train_rig, test_rig in (RIGS, RIGS[::-1]):
            t1 = time.perf_counter()
            model = sf.training.train([s for (g, _), s in sessions.items() if g == train_rig], target="consensus", seed=0, progress=False)
            key = f"network trained on {train_rig}, tested on {test_rig}"
            try:
                tests = [real_data_test(s, model) for (g, _), s in sessions.items() if g == test_rig]
            except sf.ModelError as refused:  # the network's inputs are bound to its training rigs
                summary[key] = {"refused": str(refused)}
                print(f"### {key}: refused ({time.perf_counter() - t1:.0f} s)\n\n{refused}\n")
                continue
            summary[key] = pooled(tests)
            print(table(f"{key} ({time.perf_counter() - t1:.0f} s)", summary[key]))
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
