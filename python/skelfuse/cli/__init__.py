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
import warnings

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
        epilog=(
            "Run 'skelfuse COMMAND --help' for the options of one command. Exit status: 0 done; 2 a usage or "
            "input error (bad option, missing or unreadable file, data that cannot be used: one line says what "
            "was expected); 1 the system failed it (an OS error) or the reader of its output left; 3 done, but "
            "the result cannot be trusted (skelfuse calibrate: a poor rig, written; the warnings say why); 130 "
            "interrupted. --debug shows the traceback instead of the one line."
        ),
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
    say = _Messages(args.command)
    previous = warnings.showwarning
    if not args.debug:
        warnings.showwarning = say.warning
    try:
        return int(args.func(args) or 0)
    except SkelfuseError as e:
        if args.debug:
            raise
        say.line(f"error: {e}")
        return 2
    except KeyboardInterrupt:
        say.line("interrupted")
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
        say.line(f"error: {what}")
        return 1
    finally:
        warnings.showwarning = previous


class _Messages:
    """A command's errors and warnings, each one line of its own on stderr ("skelfuse CMD: ..."),
    written above any progress bar rather than onto its line; a warning said once however often
    it is raised."""

    def __init__(self, command: str) -> None:
        self.command = command
        self.warned: set[str] = set()

    def line(self, text: str) -> None:
        from tqdm import tqdm

        tqdm.write(f"skelfuse {self.command}: {' '.join(str(text).split())}", file=sys.stderr)

    def warning(self, message, category, filename, lineno, file=None, line=None) -> None:  # noqa: ARG002 (warnings' signature)
        text = f"warning: {message}"
        if text not in self.warned:
            self.warned.add(text)
            self.line(text)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
