"""The fused frame the server publishes (PUB topic ``fused``); byte layout in ``docs/wire-format.md``."""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from ..errors import WireError

TOPIC = b"fused"
MAGIC = b"SKFF"
VERSION = 1
_HEADER = struct.Struct("<4sHHIHHqqq")
#: Most joints a fused frame may carry (as the camera frame).
MAX_JOINTS = 128


@dataclass
class FusedMessage:
    """One fused person at one tick.

    timestamp_us: tick time (µs; server clock, or the rig's device clock with wired sync).
    person_id: persistent person id (from 1). positions: float32[J,3] world mm. confidence: float32[J].
    num_cameras: views fused. publish_time_us / send_time_us: Unix-epoch µs when the server published
    it and when the earliest of its camera frames was sent (their difference is the end-to-end latency).
    """

    timestamp_us: int
    person_id: int
    positions: np.ndarray
    confidence: np.ndarray
    num_cameras: int
    publish_time_us: int
    send_time_us: int

    @property
    def latency_ms(self) -> float:
        """Capture-node send → server publish (ms); meaningful when the clocks agree (one host, NTP)."""
        return (self.publish_time_us - self.send_time_us) / 1000.0


def encode_fused(msg: FusedMessage) -> bytes:
    """The payload part of a fused frame."""
    positions = np.ascontiguousarray(msg.positions, dtype="<f4")
    confidence = np.ascontiguousarray(msg.confidence, dtype="<f4")
    j = positions.shape[0]
    header = _HEADER.pack(MAGIC, VERSION, j, msg.person_id, msg.num_cameras, 0, msg.timestamp_us, msg.publish_time_us, msg.send_time_us)
    return header + positions.tobytes() + confidence.tobytes()


def decode_fused(payload: bytes) -> FusedMessage:
    """Parse a fused frame; :class:`WireError` naming what is wrong."""
    if len(payload) < _HEADER.size:
        raise WireError(f"fused frame: {len(payload)} bytes, shorter than its {_HEADER.size}-byte header")
    magic, version, j, person_id, cams, _reserved, t_us, pub_us, send_us = _HEADER.unpack_from(payload)
    if magic != MAGIC:
        raise WireError(f"fused frame: bad magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise WireError(f"fused frame: version {version} is not supported (this skelfuse reads {VERSION})")
    if not 1 <= j <= MAX_JOINTS:
        raise WireError(f"fused frame: {j} joints, expected 1..{MAX_JOINTS}")
    expected = _HEADER.size + 16 * j
    if len(payload) != expected:
        raise WireError(f"fused frame: {len(payload)} bytes, expected {expected} for {j} joints")
    positions = np.frombuffer(payload, "<f4", 3 * j, _HEADER.size).reshape(j, 3).astype(np.float32)
    confidence = np.frombuffer(payload, "<f4", j, _HEADER.size + 12 * j).astype(np.float32)
    return FusedMessage(t_us, person_id, positions, confidence, cams, pub_us, send_us)
