"""``Subscriber``: receive the fused skeletons a ``skelfuse serve`` publishes."""

from __future__ import annotations

from typing import Any

import zmq

from .published import TOPIC, FusedMessage, decode_fused


class Subscriber:
    """Subscribe to a fusion server's PUB endpoint, e.g. ``Subscriber("tcp://127.0.0.1:5556")``.

    ``recv(timeout_ms)`` returns the next :class:`~skelfuse.net.published.FusedMessage` (timestamp_us,
    person_id, positions float32[J,3] world mm, confidence float32[J], ...) or None when nothing
    arrived in time. A malformed message raises :class:`~skelfuse.WireError`. Frames published
    before the subscription reached the server are not seen (ZeroMQ PUB/SUB semantics); a slow
    subscriber loses the oldest frames beyond ``queue_frames`` rather than growing without bound.
    """

    def __init__(self, endpoint: str, *, queue_frames: int = 1000, context: zmq.Context | None = None) -> None:
        self.endpoint = endpoint
        self._context = context or zmq.Context.instance()
        self._socket = self._context.socket(zmq.SUB)
        self._socket.setsockopt(zmq.RCVHWM, queue_frames)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.setsockopt(zmq.SUBSCRIBE, TOPIC)
        self._socket.connect(endpoint)
        self._poller = zmq.Poller()
        self._poller.register(self._socket, zmq.POLLIN)

    def recv(self, timeout_ms: int = 1000) -> FusedMessage | None:
        """The next fused frame, or None after ``timeout_ms`` milliseconds without one."""
        if not self._poller.poll(timeout_ms):
            return None
        parts = self._socket.recv_multipart(copy=True)
        if len(parts) != 2:
            from ..errors import WireError

            raise WireError(f"fused message from {self.endpoint}: expected 2 parts (topic, frame), got {len(parts)}")
        return decode_fused(parts[1])

    def close(self) -> None:
        """Close the socket."""
        self._socket.close(linger=0)

    def __enter__(self) -> "Subscriber":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
