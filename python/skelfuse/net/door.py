"""What the server refuses at the door, before a frame reaches the pipeline.

Three limits, each derived from where its fact lives:

* **message size**: no ZeroMQ message part may be larger than the wire format's largest valid frame
  (:data:`skelfuse._core.WIRE_MAX_FRAME_BYTES`, from the core's own constants), plus CURVE's per-message
  envelope when the socket is encrypted (:data:`.curve.CURVE_MESSAGE_OVERHEAD_BYTES`). ZeroMQ checks it
  (``zmq.MAXMSGSIZE``) while receiving, before authentication, and disconnects a peer that sends more:
  an unauthenticated sender cannot make the server hold more than that per message;
* **timestamps**: the wire carries any i64, but the pipeline computes with them — the clock estimator in
  float64 (exact up to 2^53), the session file in nanoseconds (i64: ×1000 must fit). A device or host
  timestamp outside ±:data:`TIMESTAMP_LIMIT_US` is refused with a counted reason;
* **positions**: the wire carries any finite float32 (±3.4e38), but the session file the server records
  to holds tracked joints within ±:data:`~skelfuse.io._values.MAX_COORDINATE_MM` only (1 km; its reader
  refuses the file otherwise), and no person stands a kilometre away: a frame with a tracked joint
  beyond it is refused with a counted reason, before it is recorded or fused.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import _core
from ..io._values import MAX_COORDINATE_MM, implausible_tracked_joints
from .auth import TAG_BYTES
from .curve import CURVE_MESSAGE_OVERHEAD_BYTES

#: Largest |timestamp| in µs the pipeline takes: 2^53 µs (285 years) is exact in float64 and, in ns,
#: still fits an i64 (9.0e18 < 9.2e18).
TIMESTAMP_LIMIT_US = 2**53

#: Reasons a frame is refused at the door (keys of ``ServerStats.refused``).
DEVICE_TIMESTAMP_OUT_OF_RANGE = "device_timestamp_out_of_range"
HOST_TIMESTAMP_OUT_OF_RANGE = "host_timestamp_out_of_range"
POSITION_OUT_OF_RANGE = "position_out_of_range"


def max_message_bytes(curve: bool) -> int:
    """The largest ZeroMQ message part the ingest socket accepts (bytes): a frame or its token tag,
    plus CURVE's envelope on an encrypted socket."""
    largest_part = max(_core.WIRE_MAX_FRAME_BYTES, TAG_BYTES)
    return largest_part + (CURVE_MESSAGE_OVERHEAD_BYTES if curve else 0)


def timestamp_refusal(frame: dict[str, Any]) -> tuple[str, str] | None:
    """None when the decoded frame's timestamps fit the pipeline, else (reason key, message)."""
    for key, reason in (("device_timestamp_us", DEVICE_TIMESTAMP_OUT_OF_RANGE), ("host_timestamp_us", HOST_TIMESTAMP_OUT_OF_RANGE)):
        value = int(frame[key])
        if not -TIMESTAMP_LIMIT_US < value < TIMESTAMP_LIMIT_US:
            return reason, f"camera {frame['camera_id']}: {key} {value}: expected |value| < 2^53 us ({TIMESTAMP_LIMIT_US})"
    return None


def position_refusal(frame: dict[str, Any]) -> tuple[str, str] | None:
    """None when every tracked joint of the decoded frame lies within ±MAX_COORDINATE_MM, else
    (reason key, message naming the first one)."""
    bad = implausible_tracked_joints(frame["positions"], frame["confidence"])
    if not bad.any():
        return None
    b, j = (int(i) for i in np.argwhere(bad)[0])
    point = frame["positions"][b, j].tolist()
    return POSITION_OUT_OF_RANGE, (f"camera {frame['camera_id']}: body {b} joint {j} at {point} mm with confidence "
                                   f"{int(frame['confidence'][b, j])}: expected a tracked joint within ±{MAX_COORDINATE_MM:g} mm")
