"""Masked-joint completion on every real dual Azure Kinect set, per rig and pooled.

    python benches/bench_realdata.py [--network] [--json out.json] [--data FOLDER]

A thin caller of ``skelfuse.evaluation.evaluate_real_sets`` (the same as ``skelfuse evaluate --real
FOLDER [--network]``). For each set of ``../shared/data/azure_kinect_dual_bodytracking_csv``
(``bjarne_trial`` 01–11, one rig; ``arne_flywheel`` 01, 02, 04–09, another subject and rig): match
the two cameras' frames, calibrate the pair from the skeletons themselves (nothing of the set's rig
is given), and run the real-data test (``skelfuse.evaluation.real_data_test``): wherever one camera
sees a joint MEDIUM and the other only guesses it LOW, the MEDIUM value is hidden and every method's
fused joint is compared with it. Printed per set, per rig and pooled over both (case-weighted), each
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

from skelfuse.evaluation import evaluate_real_sets, real_sets_markdown

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "azure_kinect_dual_bodytracking_csv"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--network", action="store_true", help="also train the network leave-one-rig-out (minutes)")
    ap.add_argument("--json", default=None, help="write the results here")
    ap.add_argument("--data", default=str(DATA), help="the folder of rig folders of NN_master/NN_sub sets")
    args = ap.parse_args()
    if not Path(args.data).exists():
        raise SystemExit(f"real data not found: {args.data}")
    t0 = time.perf_counter()
    results = evaluate_real_sets(args.data, network=args.network, progress=True)
    print(real_sets_markdown(results))
    print(f"{time.perf_counter() - t0:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
