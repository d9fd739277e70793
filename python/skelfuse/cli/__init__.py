"""The ``skelfuse`` command line.

Each sub-command lives in its own module of this package and exposes ``register(subparsers)``,
which adds its parser and sets ``func`` (called with the parsed arguments; returns the exit code).
Modules are listed in ``COMMANDS`` in the order ``--help`` shows them.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: (module name, one-line summary) of every sub-command, in --help order.
COMMANDS: list[tuple[str, str]] = [
    ("demo", "simulate a 3-camera rig, fuse it with every method and report errors and speed"),
    ("simulate", "simulate K Azure Kinects tracking one person (with ground truth) and write the session"),
    ("devices", "list Azure Kinect / Femto cameras, check sync cables, save factory calibration, read IMU tilt"),
    ("info", "show cameras, frames, duration, bodies, confidence shares, frame rate and timestamp gaps of a file"),
    ("convert", "convert recordings between K4ABT CSV, offline_processor JSON, NTU, BVH and .mcap sessions"),
    ("calibrate", "put every camera in one world frame (chessboard, ChArUco or skeletons) and check a rig for drift"),
    ("train", "train the fusion network (the paper's BP network) on simulated or recorded sessions"),
    ("evaluate", "measure every fuser (single cameras, mean, confidence, robust, mlp, mlp+filter) against the truth"),
    ("capture", "run a capture node: send one camera's skeletons (live, simulated or replayed) to a fusion server"),
    ("serve", "run the fusion server: fuse the capture nodes' skeletons live and publish them"),
    ("export", "fuse a session and write the fused skeleton as BVH (Blender, avatars), CSV or JSON"),
    ("view", "3D view of the cameras, each camera's skeleton and the fused one (PNG, GIF or rerun), from a session or live"),
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="skelfuse",
        description=(
            "Fuse the skeletons that several Azure Kinect / Orbbec Femto cameras track of one person "
            "into one reliable skeleton. Positions are millimetres; camera frames are the depth "
            "camera's (+x right, +y down, +z forward)."
        ),
        epilog="Run 'skelfuse COMMAND --help' for the options of one command.",
    )
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"skelfuse {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, _summary in COMMANDS:
        importlib.import_module(f".{name}", __name__).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``skelfuse`` console script."""
    from ..errors import SkelfuseError

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except SkelfuseError as e:
        print(f"skelfuse {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"skelfuse {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
