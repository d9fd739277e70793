"""The ``skelfuse`` command line.

Each sub-command lives in its own module of this package and exposes ``register(subparsers)``,
which adds its parser and sets ``func`` (called with the parsed arguments; returns the exit code).
Modules are listed in ``COMMANDS`` in the order ``--help`` shows them.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

#: Module of every sub-command, in --help order (each module's ``register`` holds its help text).
COMMANDS: list[str] = [
    "demo",
    "simulate",
    "devices",
    "info",
    "convert",
    "calibrate",
    "train",
    "evaluate",
    "capture",
    "serve",
    "export",
    "view",
]


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Descriptions and epilogs as written, and each option's default after its help (where the
    help does not say it already and there is one)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        help_text = action.help or ""
        if action.default in (None, False, argparse.SUPPRESS) or "default" in help_text:
            return help_text
        return super()._get_help_string(action)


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
    parser.add_argument("--debug", action="store_true", help="show the Python traceback of an error instead of one line")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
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
        if args.debug:
            raise
        print(f"skelfuse {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"skelfuse {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of the output left (`skelfuse info X | head`): stop quietly. Python would
        # report the pipe again when it flushes stdout at exit, so stdout goes to /dev/null first.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except OSError as e:
        if args.debug:
            raise
        what = f"{e.strerror}: {e.filename}" if e.filename else str(e)
        print(f"skelfuse {args.command}: error: {what}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
