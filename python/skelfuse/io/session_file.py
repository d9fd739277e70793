"""The session file: a multi-camera recording in MCAP, append-only and readable after a crash.

Layout (``docs/session-format.md``): MCAP with profile ``skelfuse``, one Metadata record
``skelfuse.session`` right after the header (format version, topology, rig, free metadata), then one
message per camera frame (channel ``/camera/<id>/skeletons``, encoding ``skelfuse.camera_frame.v1``)
and per fused skeleton (``/fused``) or ground-truth skeleton (``/truth``, both
``skelfuse.fused_frame.v1``). Records are written unchunked and flushed one by one, so a file cut
off anywhere (power loss) still holds every record before the cut; :func:`read_session` reads up to
the last complete record and warns with :class:`TruncatedSessionWarning`.
"""

from __future__ import annotations

import io
import json
import os
import struct
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Iterator, Sequence

import numpy as np
from mcap import records as mcap_records
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

from ..errors import InputValueError, RecordingError, ShapeError
from ..session import Session
from . import _framecodec as codec
from ._topology import topology_by_name
from .recording import Recording

SESSION_FORMAT_VERSION = 1
PROFILE = "skelfuse"
SESSION_METADATA_NAME = "skelfuse.session"
FUSED_TOPIC = "/fused"
TRUTH_TOPIC = "/truth"
MCAP_MAGIC = b"\x89MCAP0\r\n"
_RECORD_PREFIX = struct.Struct("<BQ")
#: Largest record accepted (a chunk or a frame); larger lengths mean a corrupt file.
MAX_RECORD_BYTES = 256 * 2**20


class TruncatedSessionWarning(UserWarning):
    """A session file ends before its footer: it was not closed (crash, power loss, still being written)."""


def camera_topic(camera_id: int) -> str:
    """The channel topic of camera ``camera_id``'s frames."""
    return f"/camera/{camera_id}/skeletons"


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
        topic = camera_topic(int(camera_id))
        seq = self._next_sequence(topic) if sequence is None else int(sequence)
        frame = codec.CameraFrame(int(camera_id), seq, int(timestamp_us), int(host_timestamp_ns), ids, positions, confidence, orientations)
        self._append(topic, codec.CAMERA_FRAME_ENCODING, self._camera_schema, int(timestamp_us), codec.encode_camera_frame(frame), {"camera_id": str(int(camera_id))})

    def write_fused(self, timestamp_us: int, positions: np.ndarray, confidence: np.ndarray, num_cameras_used: int = 0, *, truth: bool = False) -> None:
        """Append one fused skeleton (world mm, float32[J,3]; confidence float32[J]); ``truth=True`` for ground truth."""
        positions = np.asarray(positions, np.float32)
        confidence = np.asarray(confidence, np.float32)
        self._check("positions", positions, (self.num_joints, 3))
        self._check("confidence", confidence, (self.num_joints,))
        topic = TRUTH_TOPIC if truth else FUSED_TOPIC
        payload = codec.encode_fused_frame(codec.FusedFrame(int(timestamp_us), int(num_cameras_used), positions, confidence))
        self._append(topic, codec.FUSED_FRAME_ENCODING, self._fused_schema, int(timestamp_us), payload, {})

    def write_recording(self, camera_id: int, recording: Recording) -> None:
        """Append every frame of ``recording`` (all bodies, empty frames too) as camera ``camera_id``."""
        if list(recording.topology.names) != list(self.topology.names):
            raise InputValueError(f"write_recording: recording has topology {recording.topology.name}, session has {self.topology.name}")
        starts = np.flatnonzero(np.r_[True, np.diff(recording.timestamps_us) != 0]) if recording.num_rows else np.zeros(0, int)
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
            raise ShapeError(f"SessionWriter: {name} must have shape {shape} for topology {self.topology.name}, got {array.shape}")

    def _next_sequence(self, topic: str) -> int:
        self._sequence[topic] = self._sequence.get(topic, -1) + 1
        return self._sequence[topic]

    def _append(self, topic: str, encoding: str, schema_id: int, timestamp_us: int, payload: bytes, channel_meta: dict[str, str]) -> None:
        if self._closed:
            raise InputValueError(f"{self.path}: session writer is closed")
        last = self._last_timestamp_us.get(topic)
        if last is not None and timestamp_us <= last:
            raise InputValueError(f"{self.path}: {topic}: timestamp {timestamp_us} us is not after the previous {last} us")
        if topic not in self._channels:
            self._channels[topic] = self._writer.register_channel(topic, encoding, schema_id, channel_meta)
        self._last_timestamp_us[topic] = timestamp_us
        log_time_ns = max(timestamp_us, 0) * 1000
        self._writer.add_message(self._channels[topic], log_time=log_time_ns, data=payload, publish_time=log_time_ns)
        self._sync()

    def _sync(self) -> None:
        self._writer.flush()
        if self._fsync:
            os.fsync(self._file.fileno())


def write_session(path: str | os.PathLike[str], session: Session, camera_ids: Sequence[int] | None = None, metadata: dict[str, Any] | None = None) -> None:
    """Write a matched :class:`Session` (one body per camera per tick; truth on ``/truth``)."""
    ids = list(camera_ids) if camera_ids is not None else (session.rig.camera_ids if session.rig is not None else list(range(session.num_cameras)))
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
                writer.write_fused(int(session.timestamps_us[t, present].min()), session.truth[t], np.full(session.truth.shape[1], 2.0, np.float32), truth=True)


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


# ====================================================================== reading
@dataclass
class FusedTrack:
    """Fused (or truth) skeletons of a session: timestamps_us int64[F], positions float32[F,J,3] world mm, confidence float32[F,J]."""

    timestamps_us: np.ndarray
    positions: np.ndarray
    confidence: np.ndarray
    num_cameras_used: np.ndarray


@dataclass
class SessionFile:
    """Everything a session file holds, frame by frame, before matching.

    ``cameras`` maps camera id → :class:`Recording` (all bodies); ``frame_info`` maps camera id →
    int64[F, 3] (timestamp_us, host_timestamp_ns, sequence) of every frame, empty ones included.
    ``truncated`` is True when the file ended before its footer; ``bytes_used`` is the offset of
    the end of the last complete record.
    """

    path: str
    format_version: int
    topology: Any
    rig: Any
    metadata: dict[str, Any]
    cameras: dict[int, Recording]
    frame_info: dict[int, np.ndarray]
    fused: FusedTrack | None
    truth: FusedTrack | None
    truncated: bool
    bytes_used: int
    library: str = ""
    warnings: list[str] = field(default_factory=list)

    @property
    def camera_ids(self) -> list[int]:
        """Camera ids in rig order when there is a rig, else ascending."""
        if self.rig is not None:
            return [i for i in self.rig.camera_ids if i in self.cameras] + sorted(set(self.cameras) - set(self.rig.camera_ids))
        return sorted(self.cameras)

    def num_frames(self) -> int:
        """Camera frames in the file (all cameras, empty frames included)."""
        return int(sum(len(v) for v in self.frame_info.values()))

    def to_session(self, tolerance_us: int | None = None, offsets_us: Sequence[int] | None = None, reference: int = 0, min_cameras: int = 1) -> Session:
        """Match the cameras' frames into a :class:`Session` (see :func:`~skelfuse.io.match_frames`).

        Cameras are in rig order; a rig with cameras missing from the file is dropped (the session
        keeps ``metadata["rig_dropped"]``). Without ``offsets_us``, the rig's per-camera
        ``depth_delay_us`` are used when it records any. Truth, if recorded, is attached where its timestamp
        equals a tick time.
        """
        from .matching import DEFAULT_TOLERANCE_US, match_frames

        ids = self.camera_ids
        if not ids:
            raise RecordingError(f"{self.path}: no camera frames to match")
        rig = self.rig if self.rig is not None and list(self.rig.camera_ids) == ids else None
        if offsets_us is None and rig is not None and any(c.depth_delay_us for c in rig.cameras):
            offsets_us = [int(c.depth_delay_us) for c in rig.cameras]
        session = match_frames(
            [self.cameras[i] for i in ids],
            tolerance_us=DEFAULT_TOLERANCE_US if tolerance_us is None else tolerance_us,
            offsets_us=offsets_us,
            reference=reference,
            min_cameras=min_cameras,
            rig=rig,
        )
        session.metadata.update({"camera_ids": ids, "source": self.path, "recorded": self.metadata})
        if self.rig is not None and rig is None:
            session.metadata["rig_dropped"] = f"rig cameras {self.rig.camera_ids} != cameras in file {ids}"
        if self.truth is not None:
            session.truth = _truth_at(self.truth, session.metadata["matching"]["tick_times_us"])
        return session


def _truth_at(truth: FusedTrack, tick_times_us: np.ndarray) -> np.ndarray:
    out = np.full((len(tick_times_us), truth.positions.shape[1], 3), np.nan, np.float32)
    where = np.searchsorted(truth.timestamps_us, tick_times_us)
    where = np.clip(where, 0, max(len(truth.timestamps_us) - 1, 0))
    hit = (len(truth.timestamps_us) > 0) & (truth.timestamps_us[where] == tick_times_us)
    out[hit] = truth.positions[where[hit]]
    return out


def read_session(path: str | os.PathLike[str]) -> SessionFile:
    """Read a session file. A file cut off mid-write is read up to its last complete record, with a
    :class:`TruncatedSessionWarning`; anything else malformed raises :class:`RecordingError`
    naming the byte offset."""
    reader = _SessionReader(str(path))
    return reader.read()


class _SessionReader:
    def __init__(self, path: str) -> None:
        self.path = path
        self.library = ""
        self.session_meta: dict[str, str] | None = None
        self.schemas: dict[int, Any] = {}
        self.channels: dict[int, Any] = {}
        self.frames: dict[int, list[codec.CameraFrame]] = {}
        self.fused: dict[str, list[codec.FusedFrame]] = {FUSED_TOPIC: [], TRUTH_TOPIC: []}
        self.truncated = False
        self.bytes_used = 0
        self.warnings: list[str] = []

    def read(self) -> SessionFile:
        try:
            with open(self.path, "rb") as f:
                self._scan(f)
        except OSError as e:
            raise RecordingError(f"{self.path}: cannot read: {e}") from None
        if self.session_meta is None:
            raise RecordingError(
                f"{self.path}: no {SESSION_METADATA_NAME!r} metadata record"
                + (" (file truncated before it was complete)" if self.truncated else " (not a skelfuse session)")
            )
        return self._build()

    # -------------------------------------------------------------- record scan
    def _scan(self, f: BinaryIO) -> None:
        size = os.fstat(f.fileno()).st_size
        magic = f.read(len(MCAP_MAGIC))
        if magic != MCAP_MAGIC:
            if MCAP_MAGIC.startswith(magic):
                self._truncate(0, size, "inside the file magic")
                return
            raise RecordingError(f"{self.path}: byte 0: not an MCAP file (magic {magic[:8]!r})")
        offset = len(MCAP_MAGIC)
        while True:
            prefix = f.read(_RECORD_PREFIX.size)
            if len(prefix) < _RECORD_PREFIX.size:
                self.bytes_used = offset
                if prefix:
                    self._truncate(offset, size, "inside a record header")
                else:
                    self._truncate(offset, size, "before the footer")
                return
            opcode, length = _RECORD_PREFIX.unpack(prefix)
            if length > MAX_RECORD_BYTES:
                if offset + _RECORD_PREFIX.size + length > size:
                    self._truncate(offset, size, f"inside a record claiming {length} bytes")
                    return
                raise RecordingError(f"{self.path}: byte {offset}: record of {length} bytes exceeds the {MAX_RECORD_BYTES}-byte limit")
            body = f.read(length)
            if len(body) < length:
                self._truncate(offset, size, f"inside a {_opcode_name(opcode)} record ({len(body)} of {length} bytes)")
                return
            end = offset + _RECORD_PREFIX.size + length
            if self._record(opcode, body, offset):
                self.bytes_used = end
                trailer = f.read(len(MCAP_MAGIC))
                if trailer != MCAP_MAGIC:
                    self.warnings.append(f"byte {end}: footer not followed by the closing magic")
                return
            self.bytes_used = end
            offset = end

    def _truncate(self, offset: int, size: int, where: str) -> None:
        self.truncated = True
        self.bytes_used = offset
        message = (
            f"{self.path}: file ends at byte {size} {where} (record at byte {offset}): it was not closed "
            f"(crash or still being written); read everything up to byte {offset}"
        )
        self.warnings.append(message)
        warnings.warn(message, TruncatedSessionWarning, stacklevel=5)

    def _record(self, opcode: int, body: bytes, offset: int) -> bool:
        """Handle one complete record; True when it was the footer."""
        where = f"{self.path}: byte {offset} ({_opcode_name(opcode)} record)"
        try:
            if opcode == Opcode.FOOTER:
                return True
            if opcode == Opcode.HEADER:
                header = mcap_records.Header.read(_stream(body))
                if header.profile != PROFILE:
                    raise RecordingError(f"{where}: MCAP profile {header.profile!r}, expected {PROFILE!r} (not a skelfuse session)")
                self.library = header.library
            elif opcode == Opcode.METADATA:
                meta = mcap_records.Metadata.read(_stream(body))
                if meta.name == SESSION_METADATA_NAME and self.session_meta is None:
                    self.session_meta = meta.metadata
            elif opcode == Opcode.SCHEMA:
                schema = mcap_records.Schema.read(_stream(body))
                self.schemas[schema.id] = schema
            elif opcode == Opcode.CHANNEL:
                channel = mcap_records.Channel.read(_stream(body))
                self.channels[channel.id] = channel
            elif opcode == Opcode.MESSAGE:
                self._message(mcap_records.Message.read(_stream(body), len(body)), where)
            elif opcode == Opcode.CHUNK:
                self._chunk(mcap_records.Chunk.read(_stream(body)), where)
            # Indexes, statistics, summary offsets and data end carry nothing we need.
        except RecordingError:
            raise
        except Exception as e:  # the mcap record parsers raise struct/Unicode/EOF errors on garbage
            raise RecordingError(f"{where}: malformed record: {type(e).__name__}: {e}") from None
        return False

    def _chunk(self, chunk: Any, where: str) -> None:
        if chunk.uncompressed_size > MAX_RECORD_BYTES:
            raise RecordingError(f"{where}: chunk claims {chunk.uncompressed_size} uncompressed bytes")
        for record in breakup_chunk(chunk, validate_crc=True):
            if isinstance(record, mcap_records.Schema):
                self.schemas[record.id] = record
            elif isinstance(record, mcap_records.Channel):
                self.channels[record.id] = record
            elif isinstance(record, mcap_records.Message):
                self._message(record, where)

    def _message(self, message: Any, where: str) -> None:
        channel = self.channels.get(message.channel_id)
        if channel is None:
            raise RecordingError(f"{where}: message on channel {message.channel_id}, which was never announced")
        if channel.message_encoding == codec.CAMERA_FRAME_ENCODING:
            frame = codec.decode_camera_frame(message.data, where)
            frames = self.frames.setdefault(frame.camera_id, [])
            if frames and frame.timestamp_us <= frames[-1].timestamp_us:
                raise RecordingError(
                    f"{where}: camera {frame.camera_id} timestamp {frame.timestamp_us} us is not after the previous {frames[-1].timestamp_us} us"
                )
            frames.append(frame)
        elif channel.message_encoding == codec.FUSED_FRAME_ENCODING and channel.topic in self.fused:
            self.fused[channel.topic].append(codec.decode_fused_frame(message.data, where))
        # Messages of other encodings (a future version's extra channels) are skipped.

    # -------------------------------------------------------------- assembly
    def _build(self) -> SessionFile:
        assert self.session_meta is not None
        where = f"{self.path}: {SESSION_METADATA_NAME} metadata"
        try:
            version = int(self.session_meta.get("format_version", "0"))
            topology_doc = json.loads(self.session_meta["topology"])
            rig_doc = json.loads(self.session_meta.get("rig", "null"))
            metadata = json.loads(self.session_meta.get("metadata", "{}"))
        except (KeyError, ValueError) as e:
            raise RecordingError(f"{where}: missing or malformed field ({type(e).__name__}: {e})") from None
        if not 1 <= version <= SESSION_FORMAT_VERSION:
            raise RecordingError(f"{where}: format version {version}, this skelfuse reads 1..{SESSION_FORMAT_VERSION}")
        topology = _topology_from_doc(topology_doc, where)
        rig = None
        if rig_doc is not None:
            from ..rig import Rig

            try:
                rig = Rig.from_dict(rig_doc, source=where)
            except Exception as e:
                raise RecordingError(f"{where}: invalid rig: {e}") from None
        cameras, info = {}, {}
        for camera_id, frames in self.frames.items():
            cameras[camera_id], info[camera_id] = _camera_recording(camera_id, frames, topology, self.path)
        return SessionFile(
            path=self.path,
            format_version=version,
            topology=topology,
            rig=rig,
            metadata=metadata,
            cameras=cameras,
            frame_info=info,
            fused=_track(self.fused[FUSED_TOPIC], topology, where),
            truth=_track(self.fused[TRUTH_TOPIC], topology, where),
            truncated=self.truncated,
            bytes_used=self.bytes_used,
            library=self.library,
            warnings=self.warnings,
        )


def _stream(body: bytes) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(body))


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower()
    except ValueError:
        return f"unknown (opcode 0x{opcode:02x})"


def _topology_from_doc(doc: Any, where: str) -> Any:
    if not isinstance(doc, dict) or not isinstance(doc.get("name"), str) or not isinstance(doc.get("names"), list):
        raise RecordingError(f"{where}: topology must be an object with 'name' and 'names'")
    topology = topology_by_name(doc["name"], where)
    if list(topology.names) != list(doc["names"]):
        raise RecordingError(f"{where}: topology {doc['name']} joint names differ from this skelfuse's")
    return topology


def _camera_recording(camera_id: int, frames: list[codec.CameraFrame], topology: Any, path: str) -> tuple[Recording, np.ndarray]:
    num_joints = len(topology.names)
    for f in frames:
        if f.positions.shape[1:] != (num_joints, 3):
            raise RecordingError(f"{path}: camera {camera_id} frame at {f.timestamp_us} us has {f.positions.shape[1]} joints, topology {topology.name} has {num_joints}")
    with_bodies = [f for f in frames if len(f.body_ids)]
    counts = [len(f.body_ids) for f in with_bodies]
    with_orientations = bool(with_bodies) and all(f.orientations is not None for f in with_bodies)

    def cat(arrays: list[np.ndarray], shape: tuple[int, ...], dtype: Any) -> np.ndarray:
        return np.concatenate(arrays) if arrays else np.zeros((0, *shape), dtype)

    recording = Recording(
        timestamps_us=np.repeat([f.timestamp_us for f in with_bodies], counts).astype(np.int64),
        body_ids=cat([f.body_ids for f in with_bodies], (), np.int64),
        positions=cat([f.positions for f in with_bodies], (num_joints, 3), np.float32),
        confidence=cat([f.confidence for f in with_bodies], (num_joints,), np.uint8),
        orientations=cat([f.orientations for f in with_bodies], (num_joints, 4), np.float32) if with_orientations else None,
        topology=topology,
        metadata={"format": "skelfuse_session", "source": path, "camera_id": camera_id},
        empty_timestamps_us=np.array([f.timestamp_us for f in frames if not len(f.body_ids)], np.int64),
    )
    info = np.array([[f.timestamp_us, f.host_timestamp_ns, f.sequence] for f in frames], np.int64).reshape(-1, 3)
    return recording, info


def _track(frames: list[codec.FusedFrame], topology: Any, where: str) -> FusedTrack | None:
    if not frames:
        return None
    num_joints = len(topology.names)
    if any(f.positions.shape[0] != num_joints for f in frames):
        raise RecordingError(f"{where}: fused frames must have {num_joints} joints")
    return FusedTrack(
        timestamps_us=np.array([f.timestamp_us for f in frames], np.int64),
        positions=np.stack([f.positions for f in frames]),
        confidence=np.stack([f.confidence for f in frames]),
        num_cameras_used=np.array([f.num_cameras_used for f in frames], np.int64),
    )


def iter_record_offsets(path: str | os.PathLike[str]) -> Iterator[int]:
    """Byte offsets where each MCAP record of a file ends (for tests and repair tools)."""
    data = Path(path).read_bytes()
    offset = len(MCAP_MAGIC)
    while offset + _RECORD_PREFIX.size <= len(data):
        _, length = _RECORD_PREFIX.unpack_from(data, offset)
        offset += _RECORD_PREFIX.size + length
        if offset > len(data):
            return
        yield offset
