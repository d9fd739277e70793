"""A capture node: read frames from a source, encode them (Rust) and PUSH them to the server.

ZeroMQ reconnects by itself when the server restarts. Frames are never queued for a server that is
not there (``ZMQ_IMMEDIATE``) and at most ``queue_frames`` are queued for a slow one: a frame that
cannot be sent at once is dropped and counted (a late skeleton is worth less than the next one).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Iterable

import zmq

from .. import _core
from . import auth
from .sources import SourceFrame


@dataclass
class CaptureStats:
    """What a node did: frames sent, dropped (queue full / no server), and the last sequence number."""

    sent: int = 0
    dropped: int = 0
    sequence: int = -1
    started_s: float = field(default_factory=time.time)


class CaptureNode:
    """PUSH frames of camera ``camera_id`` to ``server`` (``tcp://HOST:PORT``).

    token: shared secret (bytes) when the server requires one (see :mod:`skelfuse.net.auth`);
    curve: (this node's ``.key_secret`` file, the server's public ``.key`` file) for a CURVE server.
    """

    def __init__(self, camera_id: int, server: str, *, token: bytes | None = None, curve: tuple[str, str] | None = None,
                 queue_frames: int = 30, context: zmq.Context | None = None) -> None:
        self.camera_id = int(camera_id)
        self.server = server
        self.token = token
        self.stats = CaptureStats()
        self._context = context or zmq.Context.instance()
        self._socket = self._context.socket(zmq.PUSH)
        for option, value in (
            (zmq.SNDHWM, queue_frames),
            (zmq.IMMEDIATE, 1),
            (zmq.LINGER, 0),
            (zmq.RECONNECT_IVL, 100),
            (zmq.RECONNECT_IVL_MAX, 1000),
        ):
            self._socket.setsockopt(option, value)
        if curve is not None:
            from .curve import apply_client

            apply_client(self._socket, *curve)
        self._socket.connect(server)

    def send(self, frame: SourceFrame) -> bool:
        """Encode and send one frame now; False (and counted) if it had to be dropped."""
        self.stats.sequence += 1
        payload = _core.encode_wire_frame(
            self.camera_id,
            self.stats.sequence,
            int(frame.device_timestamp_us),
            time.time_ns() // 1000,
            frame.positions,
            frame.confidence,
            frame.body_ids,
            frame.orientations,
        )
        parts = [payload] if self.token is None else [payload, auth.tag(self.token, payload)]
        try:
            self._socket.send_multipart(parts, flags=zmq.NOBLOCK, copy=False)
        except zmq.Again:
            self.stats.dropped += 1
            return False
        self.stats.sent += 1
        return True

    def run(self, source: Iterable[SourceFrame], *, seconds: float | None = None, stop: threading.Event | None = None, progress: bool = False) -> CaptureStats:
        """Send every frame of ``source`` at its time, until the source ends, ``seconds`` pass or ``stop`` is set."""
        end_s = None if seconds is None else time.time() + seconds
        stop = stop or threading.Event()
        bar = _progress(self.camera_id) if progress else None
        try:
            for frame in source:
                if frame.send_at_s is not None:
                    wait = frame.send_at_s - time.time()
                    if end_s is not None and frame.send_at_s > end_s:
                        break
                    if wait > 0 and stop.wait(wait):
                        break
                if stop.is_set() or (end_s is not None and time.time() > end_s):
                    break
                self.send(frame)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(sent=self.stats.sent, dropped=self.stats.dropped, refresh=False)
        finally:
            if bar is not None:
                bar.close()
        return self.stats

    def close(self) -> None:
        """Close the socket (unsent frames are discarded)."""
        self._socket.close(linger=0)


def _progress(camera_id: int):  # noqa: ANN202 - tqdm type
    from tqdm import tqdm

    return tqdm(desc=f"camera {camera_id}", unit="frame", total=None, mininterval=1.0)
