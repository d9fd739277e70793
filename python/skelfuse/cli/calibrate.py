"""``skelfuse calibrate``: put every camera in one world frame (chessboard, skeletons) or check a rig."""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

import numpy as np

from ..errors import InputValueError

#: Exit status of a calibration written but not to be trusted (documented in ``skelfuse --help``).
EXIT_UNTRUSTED = 3

_EXAMPLES = """examples:
  skelfuse calibrate chessboard --board 9x6 --square-mm 15 --camera 0=cam0/ --camera 1=cam1/ \\
      --factory 0=cam0/calibration.json --factory 1=cam1/calibration.json -o rig.json
  skelfuse calibrate chessboard --charuco 14x9 --square-mm 39.68 --marker-mm 29.76 --camera 1=a/ --camera 2=b/ -o rig.json
  skelfuse calibrate skeletons data/01_master data/01_sub -o rig.json --plot rig.png
  skelfuse calibrate skeletons session.mcap --floor -o rig.json
  skelfuse calibrate check --rig rig.json session.mcap
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "calibrate",
        help="put every camera in one world frame: from a chessboard/ChArUco board or from the people; check for drift",
        description=(
            "Calibrate a multi-camera rig and write the rig file (JSON) that 'skelfuse serve' and sf.Rig.load read. "
            "Poses are of the depth cameras (where body tracking puts the joints), in millimetres; the world is "
            "the first camera's depth frame unless --world says otherwise."
        ),
        epilog=_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="method", metavar="METHOD")
    _add_chessboard(sub)
    _add_skeletons(sub)
    _add_check(sub)
    p.set_defaults(func=lambda args: (p.print_help(), 1)[1])


# ----------------------------------------------------------------------------- chessboard
def _add_chessboard(sub: argparse._SubParsersAction) -> None:
    c = sub.add_parser(
        "chessboard",
        help="from synchronised images of a printed chessboard or ChArUco board",
        description=(
            "Detect the board in every camera's images (images with the same file name were taken at the same "
            "moment), solve each board pose, resolve the chessboard's 180 degree ambiguity, chain cameras that "
            "never saw the board together through the others, and refine everything by bundle adjustment. "
            "Blurred, partial and too oblique views are skipped and listed."
        ),
        epilog=_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    c.add_argument("--board", metavar="COLSxROWS", help="chessboard INNER corners, e.g. 9x6 for a 10x7-square board")
    c.add_argument("--charuco", metavar="SXxSY", help="ChArUco board squares, e.g. 14x9 (instead of --board)")
    c.add_argument("--square-mm", type=float, required=True, help="side of one square in mm, as printed")
    c.add_argument("--marker-mm", type=float, help="ChArUco marker side in mm")
    c.add_argument("--dictionary", default="DICT_5X5_250", help="ChArUco ArUco dictionary (default DICT_5X5_250)")
    c.add_argument(
        "--camera", action="append", required=True, metavar="ID=DIR", help="a camera id and its image folder (repeat)"
    )
    c.add_argument(
        "--factory",
        action="append",
        default=[],
        metavar="ID=JSON",
        help="the camera's factory calibration (device JSON or pyk4a dump): colour intrinsics, colour->depth extrinsics, serial",
    )
    _add_sync_role(c)
    c.add_argument(
        "--images",
        choices=("color", "ir"),
        default="color",
        help="which camera took the images: colour (default) or the depth camera's IR (then no colour->depth step)",
    )
    c.add_argument("--color-resolution", default="720P", help="colour mode the images were taken in (default 720P)")
    c.add_argument("--depth-mode", default="NFOV_UNBINNED", help="depth mode of IR images (default NFOV_UNBINNED)")
    c.add_argument(
        "--world",
        choices=("camera", "board"),
        default="camera",
        help="world frame: first camera's depth frame or the board",
    )
    c.add_argument(
        "--detector",
        choices=("sb", "classic"),
        default="sb",
        help="chessboard detector (default sb: findChessboardCornersSB)",
    )
    c.add_argument("-o", "--output", required=True, help="rig file to write (JSON)")
    c.add_argument("--plot", help="PNG picture of the rig (default: OUTPUT with .png)")
    c.set_defaults(func=run_chessboard)


def run_chessboard(args: argparse.Namespace) -> int:
    from ..calibration import CharucoBoard, Chessboard, calibrate_chessboard, load_factory_calibration
    from ..calibration.report import chessboard_summary, plot_rig
    from ..errors import CalibrationError

    if bool(args.board) == bool(args.charuco):
        raise CalibrationError("give exactly one of --board COLSxROWS (chessboard) or --charuco SXxSY")
    if args.board:
        cols, rows = _grid(args.board, "--board")
        board = Chessboard(cols, rows, args.square_mm)
    else:
        sx, sy = _grid(args.charuco, "--charuco")
        if args.marker_mm is None:
            raise CalibrationError("--charuco needs --marker-mm (the printed marker side)")
        board = CharucoBoard(sx, sy, args.square_mm, args.marker_mm, args.dictionary)
    folders = {int(k): v for k, v in (_pair(s, "--camera") for s in args.camera)}
    factory = {
        int(k): load_factory_calibration(v, color_resolution=args.color_resolution, depth_mode=args.depth_mode)
        for k, v in (_pair(s, "--factory") for s in args.factory)
    }
    unknown = sorted(set(factory) - set(folders))
    if unknown:
        raise CalibrationError(f"--factory given for camera(s) {unknown} that have no --camera folder")
    ir = args.images == "ir"
    result = calibrate_chessboard(
        folders,
        board,
        # IR images come from the depth camera itself: its intrinsics, and no colour->depth step
        intrinsics={k: (f.depth if ir else f.color) for k, f in factory.items()},
        depth_from_color={} if ir else {k: f.depth_from_color for k, f in factory.items()},
        serials={k: f.serial for k, f in factory.items() if f.serial},
        sync_roles=_sync_roles(args.sync_role),
        world=args.world,
        detector=args.detector,
        progress=True,
    )
    result.rig.save(args.output)
    plot = args.plot or str(Path(args.output).with_suffix(".png"))
    plot_rig(result.rig, plot, result.world_from_board, board.object_points())
    print(chessboard_summary(result))
    missing = sorted(set(folders) - set(factory))
    if missing:
        print(
            f"  note: camera(s) {missing} had no --factory calibration: intrinsics were estimated from the images"
            + ("" if args.images == "ir" else " and the poses are of the colour cameras, not the depth cameras")
        )
    print(f"wrote {args.output} and {plot}")
    return 0


# ----------------------------------------------------------------------------- skeletons
def _add_skeletons(sub: argparse._SubParsersAction) -> None:
    s = sub.add_parser(
        "skeletons",
        help="from a person moving in view of the cameras (no target needed)",
        description=(
            "Fit every camera pair's shared MEDIUM-confidence joints with an outlier-robust rigid fit (RANSAC, then "
            "trimmed Kabsch), excluding frames where one view swapped left and right, estimating time offsets of "
            "unsynchronised cameras, and chaining cameras through a pose graph. INPUTS is one session (.mcap) or "
            "one recording per camera (K4ABT CSV folder/file, offline_processor JSON), the first being camera 0. "
            "A rig that cannot be trusted (views still disagreeing by a median over 60 mm or a p90 over 150 mm, a "
            "good real fit being 22-33 / 50-77 mm; or fewer than 90 shared ticks) is written, with a warning per "
            "reason, and the exit status is 3."
        ),
        epilog=_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    s.add_argument("inputs", nargs="+", metavar="SESSION_OR_RECORDINGS")
    s.add_argument("-o", "--output", required=True, help="rig file to write (JSON)")
    s.add_argument("--tolerance-us", type=int, default=8_000, help="frame matching tolerance, µs (default 8000)")
    s.add_argument(
        "--max-offset-frames", type=int, default=10, help="search time offsets up to this many frames (0: synchronised)"
    )
    _add_sync_role(s)
    s.add_argument("--floor", action="store_true", help="floor-aligned world frame (z up) from the feet")
    s.add_argument(
        "--gravity",
        metavar="X,Y,Z",
        default=None,
        help="with --floor: gravity in the first camera's depth frame, as 'skelfuse devices --imu SERIAL' prints it "
        "(then the feet only fix the floor's height)",
    )
    s.add_argument("--plot", help="PNG picture of the rig (default: OUTPUT with .png)")
    s.set_defaults(func=run_skeletons)


def _vector(text: str, option: str) -> np.ndarray:
    """``X,Y,Z`` → float64[3]; an :class:`InputValueError` naming ``option`` otherwise."""
    try:
        v = np.array([float(p) for p in text.split(",")], np.float64)
    except ValueError:
        v = np.zeros(0)
    if v.shape != (3,) or not np.isfinite(v).all():
        raise InputValueError(f"{option}: expected three numbers X,Y,Z (e.g. 0.02,0.99,-0.12), got {text!r}")
    return v


def run_skeletons(args: argparse.Namespace) -> int:
    from ..calibration import calibrate_from_skeletons, floor_frame
    from ..calibration.report import plot_rig, rig_summary

    roles = _sync_roles(args.sync_role)
    gravity = _vector(args.gravity, "--gravity") if args.gravity else None
    if gravity is not None and not args.floor:
        raise InputValueError("--gravity sets the floor frame's up direction: give it with --floor")
    session, ids = _load_session(args.inputs, args.tolerance_us)
    t, k = session.positions.shape[:2]
    print(f"matched {t} ticks of {k} cameras {ids}; fitting ...")
    period_us = _frame_period_us(session)
    rig = calibrate_from_skeletons(
        session.positions,
        session.confidence,
        topology=session.topology,
        camera_ids=ids,
        max_offset_frames=args.max_offset_frames,
        frame_period_us=period_us,
    )
    if args.floor:
        rig = floor_frame(rig, session.positions, session.confidence, topology=session.topology, gravity_in_camera=gravity)
    for cid, role in roles.items():
        rig.cameras[rig.index_of(cid)].sync_role = role
    rig.save(args.output)
    plot = args.plot or str(Path(args.output).with_suffix(".png"))
    plot_rig(rig, plot)
    print(rig_summary(rig))
    print(f"wrote {args.output} and {plot}")
    if rig.residuals.get("trusted") is False:
        _say_untrusted(f"the rig in {args.output} cannot be trusted (the warnings say why)")
        return EXIT_UNTRUSTED
    return 0


# ----------------------------------------------------------------------------- check (drift)
def _add_check(sub: argparse._SubParsersAction) -> None:
    c = sub.add_parser(
        "check",
        help="has a camera moved since calibration? (compares the cameras' skeletons in the rig's world)",
        description="Report which cameras of RIG disagree with the others on live or recorded skeletons, and by how much.",
        epilog=_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    c.add_argument("inputs", nargs="+", metavar="SESSION_OR_RECORDINGS")
    c.add_argument("--rig", required=True, help="the rig file to check")
    c.add_argument("--tolerance-us", type=int, default=8_000, help="frame matching tolerance, µs")
    c.set_defaults(func=run_check)


def run_check(args: argparse.Namespace) -> int:
    from ..calibration import check_drift
    from ..rig import Rig

    rig = Rig.load(args.rig)
    session, _ids = _load_session(args.inputs, args.tolerance_us)
    report = check_drift(rig, session.positions, session.confidence)
    print(report.summary())
    if report.rig_problems:
        _say_untrusted(f"{args.rig} was a poor calibration: this check cannot tell which camera moved")
        return EXIT_UNTRUSTED
    return 1 if report.moved else 0


def _say_untrusted(text: str) -> None:
    print(f"skelfuse calibrate: {text}; exit status {EXIT_UNTRUSTED}", file=sys.stderr)


# ----------------------------------------------------------------------------- helpers
SYNC_ROLES = ("master", "subordinate", "standalone")


def _add_sync_role(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--sync-role",
        action="append",
        default=[],
        metavar="ID=ROLE",
        help=f"record a camera's sync role in the rig file ({', '.join(SYNC_ROLES)}; repeat)",
    )


def _sync_roles(items: list[str]) -> dict[int, str]:
    from ..errors import CalibrationError

    out = {}
    for text in items:
        key, _, role = text.partition("=")
        if not key.strip().isdigit() or role not in SYNC_ROLES:
            raise CalibrationError(
                f"--sync-role: expected ID=ROLE with ROLE one of {', '.join(SYNC_ROLES)}, got {text!r}"
            )
        out[int(key)] = role
    return out


def _load_session(inputs: list[str], tolerance_us: int):
    from tqdm import tqdm

    from .. import io
    from ..errors import CalibrationError
    from ..io.formats import detect_format, read_recordings

    if len(inputs) == 1 and detect_format(inputs[0]) == "session":
        f = io.read_session(inputs[0])
        return f.to_session(tolerance_us=tolerance_us, min_cameras=2), f.camera_ids
    if len(inputs) < 2:
        raise CalibrationError("give one session (.mcap) or at least two recordings (one per camera)")
    recs = []
    for path in tqdm(inputs, desc="reading recordings", unit="file"):
        found = read_recordings(path)
        if len(found) != 1:
            raise CalibrationError(f"{path}: holds {len(found)} cameras; give one recording per camera or one session")
        recs.append(next(iter(found.values())))
    return io.match_frames(recs, tolerance_us=tolerance_us, min_cameras=2), list(range(len(recs)))


def _frame_period_us(session) -> float | None:
    import numpy as np

    ts = session.timestamps_us[:, 0]
    ts = ts[ts >= 0]
    return float(np.median(np.diff(ts))) if len(ts) > 2 else None


def _grid(text: str, flag: str) -> tuple[int, int]:
    from ..errors import CalibrationError

    m = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", text or "")
    if not m:
        raise CalibrationError(f"{flag}: expected COLSxROWS like 9x6, got {text!r}")
    return int(m.group(1)), int(m.group(2))


def _pair(text: str, flag: str) -> tuple[str, str]:
    from ..errors import CalibrationError

    key, sep, value = text.partition("=")
    if not sep or not key.strip().isdigit() or not value:
        raise CalibrationError(f"{flag}: expected ID=PATH with an integer camera id, got {text!r}")
    if not os.path.exists(value):
        raise CalibrationError(f"{flag} {text}: {value} does not exist")
    return key.strip(), value
