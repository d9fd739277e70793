"""Binary payloads of the session file's messages (little-endian, versioned by the channel encoding).

``skelfuse.camera_frame.v1`` — one camera frame with every body::

    offset size  field
    0      4     u32 camera_id
    4      4     u32 sequence            (capture node's frame counter; 0 if unknown)
    8      8     i64 timestamp_us        (device clock, centre of exposure)
    16     8     i64 host_timestamp_ns   (receiving host's clock; -1 if unknown)
    24     2     u16 num_joints J
    26     2     u16 num_bodies B
    28     1     u8  flags               (bit 0: orientations present; other bits 0)
    29     3     reserved, 0
    32     B ×   body: i64 body_id, f32[J,3] positions mm, [f32[J,4] orientations wxyz], u8[J] confidence

``skelfuse.fused_frame.v1`` — one fused (or ground-truth) skeleton in the world frame::

    0      8     i64 timestamp_us
    8      2     u16 num_joints J
    10     2     u16 num_cameras_used    (views that went into it; 0 if unknown)
    12     4     reserved, 0
    16     f32[J,3] positions mm (world), f32[J] confidence (0..3, fractional for fused joints)

Sizes are checked exactly: a payload of the wrong length is rejected, never half-read. Values are
checked as the wire decoder checks them: a confidence above 3 (HIGH), or a tracked joint (LOW or
above) whose position is not finite or beyond ±1e6 mm, raises :class:`RecordingError` naming the
record's byte offset, the body and the joint. A session is written from validated frames, so such a
value is a corrupt file; a NONE joint may hold anything.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from ..errors import RecordingError
from ._values import (
    EXPECTED_POSITION,
    MAX_CONFIDENCE_LEVEL,
    describe_point,
    first_index,
    implausible_tracked_joints,
)

CAMERA_FRAME_ENCODING = "skelfuse.camera_frame.v1"
FUSED_FRAME_ENCODING = "skelfuse.fused_frame.v1"
_CAMERA_HEADER = struct.Struct("<IIqqHHB3x")
_FUSED_HEADER = struct.Struct("<qHH4x")
FLAG_ORIENTATIONS = 1
MAX_JOINTS = 1024
MAX_BODIES = 64


@dataclass
class CameraFrame:
    """One decoded camera frame: B bodies of J joints."""

    camera_id: int
    sequence: int
    timestamp_us: int
    host_timestamp_ns: int
    body_ids: np.ndarray  # int64[B]
    positions: np.ndarray  # float32[B,J,3] mm, camera frame
    confidence: np.ndarray  # uint8[B,J]
    orientations: np.ndarray | None  # float32[B,J,4] wxyz


@dataclass
class FusedFrame:
    """One decoded fused/truth skeleton."""

    timestamp_us: int
    num_cameras_used: int
    positions: np.ndarray  # float32[J,3] mm, world frame
    confidence: np.ndarray  # float32[J]


def _body_dtype(num_joints: int, with_orientations: bool) -> np.dtype:
    fields = [("body_id", "<i8"), ("positions", "<f4", (num_joints, 3))]
    if with_orientations:
        fields.append(("orientations", "<f4", (num_joints, 4)))
    fields.append(("confidence", "u1", (num_joints,)))
    return np.dtype(fields)


def encode_camera_frame(frame: CameraFrame) -> bytes:
    """The v1 payload of ``frame`` (arrays are validated by the caller)."""
    num_bodies, num_joints = frame.confidence.shape
    with_orientations = frame.orientations is not None
    bodies = np.zeros(num_bodies, _body_dtype(num_joints, with_orientations))
    bodies["body_id"] = frame.body_ids
    bodies["positions"] = frame.positions
    bodies["confidence"] = frame.confidence
    if with_orientations:
        bodies["orientations"] = frame.orientations
    header = _CAMERA_HEADER.pack(
        frame.camera_id,
        frame.sequence,
        frame.timestamp_us,
        frame.host_timestamp_ns,
        num_joints,
        num_bodies,
        FLAG_ORIENTATIONS if with_orientations else 0,
    )
    return header + bodies.tobytes()


def decode_camera_frame(payload: bytes, where: str) -> CameraFrame:
    """Parse a v1 camera frame; :class:`RecordingError` naming ``where`` if it is malformed."""
    if len(payload) < _CAMERA_HEADER.size:
        raise RecordingError(
            f"{where}: camera frame of {len(payload)} bytes, shorter than its {_CAMERA_HEADER.size}-byte header"
        )
    camera_id, sequence, timestamp_us, host_ns, num_joints, num_bodies, flags = _CAMERA_HEADER.unpack_from(payload)
    if flags & ~FLAG_ORIENTATIONS:
        raise RecordingError(f"{where}: unknown flags 0x{flags:02x} in camera frame")
    if not 0 < num_joints <= MAX_JOINTS or num_bodies > MAX_BODIES:
        raise RecordingError(f"{where}: implausible camera frame ({num_joints} joints, {num_bodies} bodies)")
    dtype = _body_dtype(num_joints, bool(flags & FLAG_ORIENTATIONS))
    expected = _CAMERA_HEADER.size + num_bodies * dtype.itemsize
    if len(payload) != expected:
        raise RecordingError(
            f"{where}: camera frame with {num_bodies} bodies of {num_joints} joints must be {expected} bytes, got {len(payload)}"
        )
    bodies = np.frombuffer(payload, dtype, count=num_bodies, offset=_CAMERA_HEADER.size)
    _check_body_values(bodies["positions"], bodies["confidence"], camera_id, where)
    return CameraFrame(
        camera_id=camera_id,
        sequence=sequence,
        timestamp_us=timestamp_us,
        host_timestamp_ns=host_ns,
        body_ids=bodies["body_id"].astype(np.int64),
        positions=bodies["positions"].astype(np.float32),
        confidence=bodies["confidence"].astype(np.uint8),
        orientations=bodies["orientations"].astype(np.float32) if flags & FLAG_ORIENTATIONS else None,
    )


def _check_body_values(positions_mm: np.ndarray, confidence: np.ndarray, camera_id: int, where: str) -> None:
    """:class:`RecordingError` at the first confidence above HIGH or implausible tracked joint (float32[B,J,3], uint8[B,J])."""
    bad = first_index(confidence > MAX_CONFIDENCE_LEVEL)
    if bad is not None:
        b, j = bad
        raise RecordingError(
            f"{where}: camera {camera_id} body {b} joint {j}: confidence {int(confidence[b, j])}, "
            f"expected a level 0..{MAX_CONFIDENCE_LEVEL}"
        )
    bad = first_index(implausible_tracked_joints(positions_mm, confidence))
    if bad is not None:
        b, j = bad
        raise RecordingError(
            f"{where}: camera {camera_id} body {b} joint {j}: position {describe_point(positions_mm[b, j])} with "
            f"confidence {int(confidence[b, j])}: expected {EXPECTED_POSITION}"
        )


def encode_fused_frame(frame: FusedFrame) -> bytes:
    """The v1 payload of a fused skeleton."""
    num_joints = frame.positions.shape[0]
    header = _FUSED_HEADER.pack(frame.timestamp_us, num_joints, frame.num_cameras_used)
    return header + frame.positions.astype("<f4").tobytes() + frame.confidence.astype("<f4").tobytes()


def decode_fused_frame(payload: bytes, where: str) -> FusedFrame:
    """Parse a v1 fused frame; :class:`RecordingError` naming ``where`` if it is malformed."""
    if len(payload) < _FUSED_HEADER.size:
        raise RecordingError(
            f"{where}: fused frame of {len(payload)} bytes, shorter than its {_FUSED_HEADER.size}-byte header"
        )
    timestamp_us, num_joints, used = _FUSED_HEADER.unpack_from(payload)
    expected = _FUSED_HEADER.size + num_joints * 16
    if not 0 < num_joints <= MAX_JOINTS or len(payload) != expected:
        raise RecordingError(
            f"{where}: fused frame of {num_joints} joints must be {expected} bytes, got {len(payload)}"
        )
    values = np.frombuffer(payload, "<f4", offset=_FUSED_HEADER.size)
    return FusedFrame(
        timestamp_us=timestamp_us,
        num_cameras_used=used,
        positions=values[: num_joints * 3].reshape(num_joints, 3).astype(np.float32),
        confidence=values[num_joints * 3 :].astype(np.float32),
    )
