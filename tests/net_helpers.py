"""Helpers of the network tests: a free loopback port, the CLI in a child process, a simulated
scene pinned to one moment of its motion."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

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


class PinnedScene:
    """A :class:`~skelfuse.net.sources.SimScene` whose motion is at simulated frame ``start`` at
    wall frame ``n0``, so a test sees the same motion whenever it runs.

    The scene itself plays frame ``n % cycle`` at wall frame n, so an unpinned test would start at a
    different moment of the motion each run; some moments are ones where the mirrored-view fix,
    starting without history, settles on the mirrored labelling (docs/learning.md, limits) — a
    known limit, not what these tests check. Device timestamps stay on the wall clock.
    """

    def __init__(self, scene, n0: int, start: int = 0) -> None:
        cycle = 2 * scene.num_frames - 2
        self.scene, self.rig, self.shift = scene, scene.rig, (start - n0) % cycle

    @classmethod
    def from_now(cls, scene, start: int = 0) -> PinnedScene:
        """Pinned at the current wall frame."""
        return cls(scene, int(time.time() * 1e6 // scene.period_us), start)

    def camera_frame(self, k: int, n: int):
        """:meth:`SimScene.camera_frame` of wall frame n (None if dropped)."""
        frame = self.scene.camera_frame(k, n + self.shift)
        if frame is None:
            return None
        device_us, ids, positions, confidence = frame
        return device_us - self.shift * self.scene.period_us, ids, positions, confidence

    def truth_in_world(self, n: int):
        """:meth:`SimScene.truth_in_world` of wall frame n."""
        return self.scene.truth_in_world(n + self.shift)
