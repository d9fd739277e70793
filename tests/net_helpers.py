"""Helpers of the network tests: a free loopback port and the CLI in a child process."""

from __future__ import annotations

import socket
import subprocess
import sys

#: Runs ``skelfuse`` from the installed package in a child interpreter (no console script needed).
CLI_MAIN = "import sys; from skelfuse.cli import main; sys.exit(main(sys.argv[1:]))"


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def skelfuse_process(*args: str) -> subprocess.Popen:
    """``skelfuse ARGS`` in the background; stdout dropped, stderr kept for the failure message."""
    return subprocess.Popen([sys.executable, "-c", CLI_MAIN, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
