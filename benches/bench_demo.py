"""How long ``skelfuse demo`` takes, as a newcomer runs it: wall time of the default run (and of
``--full`` with ``--full``), each step's share, beside what the README promises.

    python benches/bench_demo.py [--full]

Run in a fresh temporary folder, through the console script, so it includes Python start-up and
imports. A measurement, not a test.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import skelfuse as sf

#: What the README says the default run takes (its Set up section).
README_CLAIM = "about 20 s on a 2-core machine"


def run(extra: list[str]) -> tuple[float, str]:
    folder = Path(tempfile.mkdtemp(prefix="skelfuse-demo-bench-"))
    try:
        t0 = time.perf_counter()
        done = subprocess.run([shutil.which("skelfuse") or sys.executable, *([] if shutil.which("skelfuse") else ["-m", "skelfuse.cli"]), "demo", *extra],
                              cwd=folder, capture_output=True, text=True, check=True)
        wall = time.perf_counter() - t0
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    steps = re.search(r"done in .*", done.stdout)
    return wall, steps.group(0) if steps else ""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--full", action="store_true", help="also time `skelfuse demo --full`")
    args = ap.parse_args()
    cpu = sf.cpu_features()
    print(f"CPU: {cpu['cpu']}, SIMD path {cpu['path']}; the README says the demo takes {README_CLAIM} (goal: <= 60 s)")
    for extra in [[], ["--full"]] if args.full else [[]]:
        wall, steps = run(extra)
        print(f"skelfuse demo {' '.join(extra)}: {wall:.1f} s wall ({steps})")


if __name__ == "__main__":
    main()
