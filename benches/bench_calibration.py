"""Calibration speed, side by side with the OpenCV / plain-NumPy equivalents, on the real data.

    python benches/bench_calibration.py [--repeat 3]

* board detection per image: ``findChessboardCornersSB`` (our default) vs the classic detector;
* two-camera extrinsics from the same detections and fixed intrinsics: our pose graph + bundle
  adjustment (NumPy LM) vs ``cv2.stereoCalibrate(CALIB_FIX_INTRINSIC)`` (they reach the same optimum,
  see tests/test_calibration_chessboard.py);
* skeleton calibration of the real dual recording (set 01): ``calibrate_from_skeletons`` (RANSAC,
  trimmed Kabsch, swap detection, lag search) vs one plain Kabsch on the same joints.

Prints the best of ``--repeat`` times and the ratios (absolute times drift on shared machines).
Nothing here is asserted: this is a measurement, not a test.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

import skelfuse as sf
from skelfuse.calibration.chessboard import calibrate_from_detections, detect_image_sets
from skelfuse.calibration.geometry import weighted_kabsch
from skelfuse.calibration.stereo import _calibrate_from_detections

DATA = Path(__file__).resolve().parent.parent.parent / "shared" / "data"


def best_of(repeat: int, fn) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    folder = DATA / "chessboard_stereo_ximea_9x6"
    board = sf.calibration.Chessboard(9, 6, 24.0)
    left = [str(p) for p in sorted(folder.glob("left*.jpg"))]
    right = [str(p) for p in sorted(folder.glob("right*.jpg"))]
    grey = cv2.imread(left[0], cv2.IMREAD_GRAYSCALE)

    t_sb = best_of(args.repeat, lambda: sf.calibration.detect(grey, board, "sb"))
    t_classic = best_of(args.repeat, lambda: sf.calibration.detect(grey, board, "classic"))
    print(
        f"detect one 640x512 image: SB {t_sb * 1e3:.1f} ms, classic {t_classic * 1e3:.1f} ms, ratio {t_sb / t_classic:.2f}"
    )

    dets = detect_image_sets({0: left, 1: right}, board)
    intr = {c: _calibrate_from_detections([d for d in dets[c].values() if d.ok], False, "bench")[0] for c in (0, 1)}
    keys = sorted(k for k in dets[0] if dets[0][k].ok and dets[1][k].ok)

    def opencv() -> None:
        cv2.stereoCalibrate(
            [dets[0][k].object_points.astype(np.float32) for k in keys],
            [dets[0][k].image_points.astype(np.float32) for k in keys],
            [dets[1][k].image_points.astype(np.float32) for k in keys],
            intr[0].camera_matrix,
            intr[0].dist_coeffs,
            intr[1].camera_matrix,
            intr[1].dist_coeffs,
            (640, 512),
            flags=cv2.CALIB_FIX_INTRINSIC,
        )

    t_ours = best_of(args.repeat, lambda: calibrate_from_detections(dets, board, intrinsics=intr))
    t_cv = best_of(args.repeat, opencv)
    print(
        f"2-camera extrinsics, {len(keys)} pairs: ours {t_ours * 1e3:.0f} ms, cv2.stereoCalibrate {t_cv * 1e3:.0f} ms, "
        f"ratio {t_ours / t_cv:.1f}"
    )

    d = DATA / "azure_kinect_dual_bodytracking_csv" / "bjarne_trial"
    recs = [sf.io.read_k4abt_csv(d / f"01_{r}" / "positions_3d.csv", orientations=False) for r in ("master", "sub")]
    s = sf.io.match_frames(recs, tolerance_us=8_000, min_cameras=2)
    m = (s.confidence[:, 0] >= 2) & (s.confidence[:, 1] >= 2)
    src, dst = s.positions[:, 1][m].astype(np.float64), s.positions[:, 0][m].astype(np.float64)
    t_skel = best_of(args.repeat, lambda: sf.calibration.calibrate_from_skeletons(s.positions, s.confidence))
    t_kabsch = best_of(args.repeat, lambda: weighted_kabsch(src, dst))
    print(
        f"skeleton calibration, {len(s.positions)} ticks ({m.sum()} joint pairs): ours {t_skel * 1e3:.0f} ms, "
        f"plain Kabsch {t_kabsch * 1e3:.1f} ms, ratio {t_skel / t_kabsch:.0f}"
    )


if __name__ == "__main__":
    main()
