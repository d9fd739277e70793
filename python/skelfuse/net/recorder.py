"""What the server records: every accepted camera frame and the fused output, into a session file.

A thin layer over :class:`skelfuse.io.SessionWriter` (append-only MCAP, flushed per record, so a
``kill -9`` loses nothing written): it turns decoded wire frames into session records and counts,
rather than raises, what the session format cannot hold in order (a node whose clock went back), so
that recording never stops fusion. Every published person's fused skeletons go to that person's
own track (``/fused/person/<id>``); the reader's ``fused`` is the lowest person id's at each tick.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InputValueError, RecordingError

#: The session format stores 32-bit sequence numbers (the wire carries 64): they wrap there.
SESSION_SEQUENCE_MODULUS = 2**32


class Recorder:
    """Record to ``path`` (``.mcap``); ``errors`` counts records the file could not take."""

    def __init__(self, path: str, rig: Any, topology: Any, metadata: dict[str, Any]) -> None:
        from ..io import SessionWriter

        self._writer = SessionWriter(path, rig=rig, topology=topology, metadata=metadata)
        self.errors = 0

    def camera_frame(self, frame: dict[str, Any]) -> None:
        """Record a decoded wire frame (all its bodies)."""
        self._write(
            self._writer.write_camera_frame,
            frame["camera_id"],
            frame["device_timestamp_us"],
            frame["positions"],
            frame["confidence"],
            frame["body_ids"].astype(np.int64),
            frame["orientations"],
            host_timestamp_ns=frame["host_timestamp_us"] * 1000,
            sequence=frame["sequence"] % SESSION_SEQUENCE_MODULUS,
        )

    def fused(self, time_us: int, person_id: int, positions: np.ndarray, confidence: np.ndarray, num_cameras: int) -> None:
        """Record one fused skeleton of ``person_id`` (world mm; joints nobody saw are stored as 0)."""
        self._write(self._writer.write_fused, time_us, np.nan_to_num(positions), confidence, num_cameras, person_id=person_id)

    def _write(self, method: Any, *args: Any, **kwargs: Any) -> None:
        try:
            method(*args, **kwargs)
        except (InputValueError, RecordingError):
            self.errors += 1  # e.g. timestamps that went back: not recordable in order

    def close(self) -> None:
        """Write the file's summary and footer."""
        self._writer.close()
