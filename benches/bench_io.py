"""Reading and matching the three real dual-camera sets, side by side with pandas.read_csv.

Run: ``python benches/bench_io.py`` (needs ../shared/data and pandas). Prints per set the time to
read both cameras' CSVs (positions + orientations) with ``skelfuse.io.read_k4abt_csv`` and with
``pandas.read_csv`` of the same files (parsing only, no validation or array assembly), the time to
match the two cameras, and to write + read the pair as an .mcap session; then the ratios.
Times are the best of ``--repeat`` runs (shared machines drift; ratios are what to compare).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from timing import best_of  # benches/timing.py, beside this script

ROOT = Path(__file__).resolve().parent.parent
DUAL = ROOT.parent / "shared" / "data" / "azure_kinect_dual_bodytracking_csv" / "bjarne_trial"
FILES = ("positions_3d.csv", "orientations_3d.csv")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    import pandas as pd

    from skelfuse.io import SessionWriter, match_frames, read_k4abt_csv, read_session

    if not DUAL.exists():
        print(f"real data not found: {DUAL}", file=sys.stderr)
        return 1
    from skelfuse import _core

    parser_name = (
        "Rust core (skelfuse_core::delimited)"
        if hasattr(_core, "parse_delimited_f64")
        else "NumPy loadtxt fallback (extension built before the Rust parser)"
    )
    print(f"CSV number parser: {parser_name}")
    rows = []
    for set_id in ("01", "02", "03"):
        folders = [DUAL / f"{set_id}_master", DUAL / f"{set_id}_sub"]
        size_mb = sum((f / n).stat().st_size for f in folders for n in FILES) / 1e6
        ours = best_of(args.repeat, lambda: [read_k4abt_csv(f) for f in folders])
        theirs = best_of(args.repeat, lambda: [pd.read_csv(f / n, sep=";") for f in folders for n in FILES])
        recordings = [read_k4abt_csv(f) for f in folders]
        match = best_of(args.repeat, lambda: match_frames(recordings))
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "s.mcap"

            def write() -> None:
                with SessionWriter(path) as w:
                    for k, r in enumerate(recordings):
                        w.write_recording(k, r)

            write_s = best_of(args.repeat, write)
            read_s = best_of(args.repeat, lambda: read_session(path))
        rows.append((set_id, size_mb, ours, theirs, match, write_s, read_s))
    print(
        f"{'set':>4} {'MB':>5} {'skelfuse read':>14} {'pandas read_csv':>16} {'ratio':>6} {'match':>8} {'mcap write':>11} {'mcap read':>10}"
    )
    for set_id, mb, ours, theirs, match, write_s, read_s in rows:
        print(
            f"{set_id:>4} {mb:5.1f} {ours * 1e3:11.1f} ms {theirs * 1e3:13.1f} ms {ours / theirs:6.2f} "
            f"{match * 1e3:5.2f} ms {write_s * 1e3:8.1f} ms {read_s * 1e3:7.1f} ms"
        )
    total_ours = sum(r[2] for r in rows)
    total_pd = sum(r[3] for r in rows)
    print(
        f"all three sets: skelfuse {total_ours * 1e3:.0f} ms vs pandas {total_pd * 1e3:.0f} ms (x{total_ours / total_pd:.2f}); "
        f"matching {sum(r[4] for r in rows) * 1e3:.1f} ms"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
