"""Writing the session file (``docs/session-format.md``): one flushed MCAP record per frame.

:class:`SessionWriter` appends camera frames (every body), fused and ground-truth skeletons to an
unchunked MCAP file and flushes after each one, so whatever was written survives a crash of the
writing process (``fsync=True``: also a power loss). :func:`write_session` writes a matched
:class:`~skelfuse.session.Session`. Reading is :mod:`skelfuse.io.session_file`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, BinaryIO, Sequence

import numpy as np
from mcap.writer import CompressionType, Writer

from ..errors import InputValueError, ShapeError
from ..session import Session
from . import _framecodec as codec
from .recording import Recording

SESSION_FORMAT_VERSION = 1
#: Timestamps the file can hold: MCAP log times are u64 nanoseconds (µs × 1000), the payloads' i64.
MAX_TIMESTAMP_US = (2**63 - 1) // 1000
MIN_TIMESTAMP_US = -(2**63) // 1000
PROFILE = "skelfuse"
SESSION_METADATA_NAME = "skelfuse.session"
FUSED_TOPIC = "/fused"
TRUTH_TOPIC = "/truth"


def camera_topic(camera_id: int) -> str:
    """The channel topic of camera ``camera_id``'s frames."""
    return f"/camera/{camera_id}/skeletons"


def person_topic(person_id: int) -> str:
    """The channel topic of person ``person_id``'s fused skeletons (live recordings of several people)."""
    return f"/fused/person/{person_id}"


def _topology_doc(topology: Any) -> dict[str, Any]:
    return {"name": topology.name, "names": list(topology.names), "parents": [int(p) for p in topology.parents]}


class SessionWriter:
    """Write a session file frame by frame; every frame is on disk when the call returns.

    Parameters
    ----------
    path: the ``.mcap`` file to create (overwritten).
    rig: the :class:`~skelfuse.Rig` of the cameras, or None (not calibrated yet).
    topology: the joints' topology (default K4ABT 32).
    metadata: free JSON-able metadata (operator, subject, software versions...).
    fsync: also ``os.fsync`` after every frame (survives power loss, not just a crash; slower).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        rig: Any = None,
        topology: Any = None,
        metadata: dict[str, Any] | None = None,
        fsync: bool = False,
    ) -> None:
        from .. import K4ABT_32

        self.path = Path(path)
        self.topology = topology if topology is not None else K4ABT_32
        self.num_joints = len(self.topology.names)
        self._fsync = fsync
        self._file: BinaryIO = open(self.path, "wb")
        self._writer = Writer(self._file, use_chunking=False, compression=CompressionType.NONE)
        self._writer.start(profile=PROFILE, library=f"skelfuse-io session v{SESSION_FORMAT_VERSION}")
        self._writer.add_metadata(
            SESSION_METADATA_NAME,
            {
                "format_version": str(SESSION_FORMAT_VERSION),
                "topology": json.dumps(_topology_doc(self.topology)),
                "rig": json.dumps(rig.to_dict() if rig is not None else None),
                "metadata": json.dumps(metadata or {}),
            },
        )
        self._camera_schema = self._writer.register_schema(
            codec.CAMERA_FRAME_ENCODING, "skelfuse-binary", (codec.__doc__ or "").encode()
        )
        self._fused_schema = self._writer.register_schema(
            codec.FUSED_FRAME_ENCODING, "skelfuse-binary", (codec.__doc__ or "").encode()
        )
        self._channels: dict[str, int] = {}
        self._last_timestamp_us: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._closed = False
        self._sync()

    # ------------------------------------------------------------------ writing
    def write_camera_frame(
        self,
        camera_id: int,
        timestamp_us: int,
        positions: np.ndarray,
        confidence: np.ndarray,
        body_ids: Sequence[int] | np.ndarray | None = None,
        orientations: np.ndarray | None = None,
        *,
        host_timestamp_ns: int = -1,
        sequence: int | None = None,
    ) -> None:
        """Append one camera frame with B bodies (B may be 0).

        positions float32[B,J,3] (or [J,3] for one body) mm in the camera's depth frame; confidence
        uint8[B,J]; body_ids int[B] (default 0..B-1); orientations float32[B,J,4] wxyz or None.
        Timestamps of one camera must strictly increase (:class:`InputValueError`).
        """
        positions = np.asarray(positions, np.float32)
        confidence = np.asarray(confidence, np.uint8)
        if positions.ndim == 2:
            positions, confidence = positions[None], confidence[None]
            orientations = None if orientations is None else np.asarray(orientations)[None]
        num_bodies = positions.shape[0]
        self._check("positions", positions, (num_bodies, self.num_joints, 3))
        self._check("confidence", confidence, (num_bodies, self.num_joints))
        if orientations is not None:
            orientations = np.asarray(orientations, np.float32)
            self._check("orientations", orientations, (num_bodies, self.num_joints, 4))
        ids = np.arange(num_bodies, dtype=np.int64) if body_ids is None else np.asarray(body_ids, np.int64)
        self._check("body_ids", ids, (num_bodies,))
        if num_bodies > codec.MAX_BODIES:
            raise InputValueError(f"write_camera_frame: {num_bodies} bodies, at most {codec.MAX_BODIES}")
        _check_time("timestamp_us", int(timestamp_us))
        if not -(2**63) <= int(host_timestamp_ns) < 2**63:
            raise InputValueError(f"SessionWriter: host_timestamp_ns out of range: {host_timestamp_ns}, expected an i64 (ns)")
        topic = camera_topic(int(camera_id))
        seq = self._next_sequence(topic) if sequence is None else int(sequence)
        frame = codec.CameraFrame(
            int(camera_id), seq, int(timestamp_us), int(host_timestamp_ns), ids, positions, confidence, orientations
        )
        self._append(
            topic,
            codec.CAMERA_FRAME_ENCODING,
            self._camera_schema,
            int(timestamp_us),
            codec.encode_camera_frame(frame),
            {"camera_id": str(int(camera_id))},
        )

    def write_fused(
        self,
        timestamp_us: int,
        positions: np.ndarray,
        confidence: np.ndarray,
        num_cameras_used: int = 0,
        *,
        truth: bool = False,
        person_id: int | None = None,
    ) -> None:
        """Append one fused skeleton (world mm, float32[J,3]; confidence float32[J]); ``truth=True`` for
        ground truth; ``person_id`` (≥ 1) to put it on that person's own track (:func:`person_topic`)."""
        if person_id is not None and (truth or int(person_id) < 1):
            raise InputValueError(f"SessionWriter: person_id must be >= 1 and not given for truth, got {person_id} (truth={truth})")
        positions = np.asarray(positions, np.float32)
        confidence = np.asarray(confidence, np.float32)
        self._check("positions", positions, (self.num_joints, 3))
        self._check("confidence", confidence, (self.num_joints,))
        _check_time("timestamp_us", int(timestamp_us))
        topic, channel_meta = TRUTH_TOPIC if truth else FUSED_TOPIC, {}
        if person_id is not None:
            topic, channel_meta = person_topic(int(person_id)), {"person_id": str(int(person_id))}
        payload = codec.encode_fused_frame(
            codec.FusedFrame(int(timestamp_us), int(num_cameras_used), positions, confidence)
        )
        self._append(topic, codec.FUSED_FRAME_ENCODING, self._fused_schema, int(timestamp_us), payload, channel_meta)

    def write_recording(self, camera_id: int, recording: Recording) -> None:
        """Append every frame of ``recording`` (all bodies, empty frames too) as camera ``camera_id``."""
        if list(recording.topology.names) != list(self.topology.names):
            raise InputValueError(
                f"write_recording: recording has topology {recording.topology.name}, session has {self.topology.name}"
            )
        starts = (
            np.flatnonzero(np.r_[True, np.diff(recording.timestamps_us) != 0])
            if recording.num_rows
            else np.zeros(0, int)
        )
        bounds = np.r_[starts, recording.num_rows]
        frames = [(int(recording.timestamps_us[a]), a, b) for a, b in zip(bounds[:-1], bounds[1:])]
        frames += [(int(t), 0, 0) for t in recording.empty_timestamps_us]
        for timestamp_us, a, b in sorted(frames):
            self.write_camera_frame(
                camera_id,
                timestamp_us,
                recording.positions[a:b],
                recording.confidence[a:b],
                recording.body_ids[a:b],
                None if recording.orientations is None else recording.orientations[a:b],
            )

    def close(self) -> None:
        """Write the MCAP summary and footer and close the file (the file is valid without them)."""
        if not self._closed:
            self._closed = True
            self._writer.finish()
            self._file.close()

    def __enter__(self) -> "SessionWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ------------------------------------------------------------------ internals
    def _check(self, name: str, array: np.ndarray, shape: tuple[int, ...]) -> None:
        if array.shape != shape:
            raise ShapeError(
                f"SessionWriter: {name} must have shape {shape} for topology {self.topology.name}, got {array.shape}"
            )

    def _next_sequence(self, topic: str) -> int:
        self._sequence[topic] = self._sequence.get(topic, -1) + 1
        return self._sequence[topic]

    def _append(
        self, topic: str, encoding: str, schema_id: int, timestamp_us: int, payload: bytes, channel_meta: dict[str, str]
    ) -> None:
        if self._closed:
            raise InputValueError(f"{self.path}: session writer is closed")
        last = self._last_timestamp_us.get(topic)
        if last is not None and timestamp_us <= last:
            raise InputValueError(
                f"{self.path}: {topic}: timestamp {timestamp_us} us is not after the previous {last} us"
            )
        _check_time("timestamp_us", timestamp_us)  # checked before anything is written or remembered
        if topic not in self._channels:
            self._channels[topic] = self._writer.register_channel(topic, encoding, schema_id, channel_meta)
        log_time_ns = max(timestamp_us, 0) * 1000
        self._writer.add_message(self._channels[topic], log_time=log_time_ns, data=payload, publish_time=log_time_ns)
        self._last_timestamp_us[topic] = timestamp_us
        self._sync()

    def _sync(self) -> None:
        self._writer.flush()
        if self._fsync:
            os.fsync(self._file.fileno())


def _check_time(name: str, value_us: int) -> None:
    """Refuse a time the file cannot hold, before the writer's state or the file changes."""
    if not MIN_TIMESTAMP_US <= value_us <= MAX_TIMESTAMP_US:
        raise InputValueError(f"SessionWriter: {name} out of range: {value_us} us, expected {MIN_TIMESTAMP_US}..{MAX_TIMESTAMP_US} us (what i64 nanoseconds hold)")


def write_session(
    path: str | os.PathLike[str],
    session: Session,
    camera_ids: Sequence[int] | None = None,
    metadata: dict[str, Any] | None = None,
) -> None:
    """Write a matched :class:`Session` (one body per camera per tick; truth on ``/truth``)."""
    ids = (
        list(camera_ids)
        if camera_ids is not None
        else (session.rig.camera_ids if session.rig is not None else list(range(session.num_cameras)))
    )
    meta = {**_jsonable_metadata(session.metadata), **(metadata or {})}
    with SessionWriter(path, rig=session.rig, topology=session.topology, metadata=meta) as writer:
        for t in range(session.num_frames):
            present = session.timestamps_us[t] >= 0
            for k in np.flatnonzero(present):
                body = [] if session.body_ids is None else [session.body_ids[t, k]]
                writer.write_camera_frame(
                    ids[k],
                    int(session.timestamps_us[t, k]),
                    session.positions[t, k],
                    session.confidence[t, k],
                    body or None,
                    None if session.orientations is None else session.orientations[t, k],
                )
            if session.truth is not None and present.any():
                writer.write_fused(
                    int(session.timestamps_us[t, present].min()),
                    session.truth[t],
                    np.full(session.truth.shape[1], 2.0, np.float32),
                    truth=True,
                )


def _jsonable_metadata(metadata: dict[str, Any]) -> dict[str, Any]:
    """Metadata with numpy arrays turned into lists (matching counts carry arrays)."""

    def conv(v: Any) -> Any:
        if isinstance(v, np.ndarray):
            return v.tolist()
        if isinstance(v, dict):
            return {str(k): conv(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        if isinstance(v, np.generic):
            return v.item()
        return v

    return conv(metadata)
