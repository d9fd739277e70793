"""Reading the session file (``docs/session-format.md``), also when it was cut off mid-write.

:func:`read_session` walks the MCAP records itself (no index needed): a file that ends before its
footer (crash, power loss, still being written) is read up to its last complete record with a
:class:`TruncatedSessionWarning`; anything malformed in a complete record raises
:class:`~skelfuse.errors.RecordingError` naming the byte offset. :meth:`SessionFile.to_session`
matches the cameras into a :class:`~skelfuse.session.Session`. Writing is
:mod:`skelfuse.io.session_writer` (re-exported here).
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

from ..errors import RecordingError, RecordingWarning
from ..session import TRUTH_STAND_INS, Session
from . import _framecodec as codec
from .recording import Recording
from .session_writer import (
    FUSED_TOPIC,
    PROFILE,
    SESSION_FORMAT_VERSION,
    SESSION_METADATA_NAME,
    TRUTH_TOPIC,
    SessionWriter,
    camera_topic,
    person_topic,
    write_session,
)

MCAP_MAGIC = b"\x89MCAP0\r\n"
_RECORD_PREFIX = struct.Struct("<BQ")
#: Largest record accepted (a chunk or a frame); larger lengths mean a corrupt file.
MAX_RECORD_BYTES = 256 * 2**20

__all__ = [
    "SessionFile",
    "FusedTrack",
    "TruncatedSessionWarning",
    "read_session",
    "SessionWriter",
    "write_session",
    "camera_topic",
    "person_topic",
]


class TruncatedSessionWarning(RecordingWarning):
    """A session file ends before its footer: it was not closed (crash, power loss, still being written)."""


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
    ``fused_people`` maps person id → that person's :class:`FusedTrack` (a live recording of several
    people); ``fused`` is the ``/fused`` track, or without one the lowest person id's skeleton at
    each timestamp (what live recordings held before they had a track per person).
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
    fused_people: dict[int, FusedTrack] = field(default_factory=dict)

    @property
    def camera_ids(self) -> list[int]:
        """Camera ids in rig order when there is a rig, else ascending."""
        if self.rig is not None:
            return [i for i in self.rig.camera_ids if i in self.cameras] + sorted(
                set(self.cameras) - set(self.rig.camera_ids)
            )
        return sorted(self.cameras)

    def num_frames(self) -> int:
        """Camera frames in the file (all cameras, empty frames included)."""
        return int(sum(len(v) for v in self.frame_info.values()))

    def to_session(
        self,
        tolerance_us: int | None = None,
        offsets_us: Sequence[int] | None = None,
        reference: int = 0,
        min_cameras: int = 1,
        *,
        person: int | None = None,
        body_ids: Sequence[int | None] | None = None,
    ) -> Session:
        """Match the cameras' frames into a :class:`Session` (see :func:`~skelfuse.io.match_frames`).

        With several people, the file's rig (when it covers the cameras) associates them by world
        position; ``person`` and ``body_ids`` choose who is kept, as in ``match_frames``.

        Cameras are in rig order; a rig with cameras missing from the file is dropped (the session
        keeps ``metadata["rig_dropped"]``). Without ``offsets_us``, the rig's
        :meth:`~skelfuse.Rig.matching_offsets_us` are used (its depth delays and the time offsets
        the skeleton calibration measured) when it records any. Truth, if recorded, is attached at the ticks with a truth
        frame within the tolerance (nearest one).
        """
        from .matching import DEFAULT_TOLERANCE_US, match_frames

        ids = self.camera_ids
        if not ids:
            raise RecordingError(f"{self.path}: no camera frames to match")
        rig = self.rig if self.rig is not None and list(self.rig.camera_ids) == ids else None
        session = match_frames(
            [self.cameras[i] for i in ids],
            tolerance_us=DEFAULT_TOLERANCE_US if tolerance_us is None else tolerance_us,
            offsets_us=offsets_us,
            reference=reference,
            min_cameras=min_cameras,
            rig=rig,
            person=person,
            body_ids=body_ids,
        )
        session.metadata.update({"camera_ids": ids, "source": self.path, "recorded": self.metadata})
        if self.rig is not None and rig is None:
            session.metadata["rig_dropped"] = f"rig cameras {self.rig.camera_ids} != cameras in file {ids}"
        if self.truth is not None:
            session.truth = _truth_at(
                self.truth, session.metadata["matching"]["tick_times_us"], session.metadata["matching"]["tolerance_us"]
            )
            stand_ins = self.metadata.get(TRUTH_STAND_INS, [])
            if not (isinstance(stand_ins, list) and all(isinstance(n, str) for n in stand_ins)):
                raise RecordingError(f"{self.path}: metadata {TRUTH_STAND_INS!r}: expected a list of joint names, got {stand_ins!r:.80}")
            session.metadata[TRUTH_STAND_INS] = stand_ins
        return session


def _truth_at(truth: FusedTrack, tick_times_us: np.ndarray, tolerance_us: int) -> np.ndarray:
    """float32[T,J,3]: the truth frame nearest each tick time, if within ``tolerance_us``; else NaN."""
    out = np.full((len(tick_times_us), truth.positions.shape[1], 3), np.nan, np.float32)
    if len(truth.timestamps_us) == 0:
        return out
    right = np.clip(np.searchsorted(truth.timestamps_us, tick_times_us), 1, len(truth.timestamps_us) - 1)
    left = right - 1 if len(truth.timestamps_us) > 1 else right * 0
    candidates = np.stack([left, np.minimum(right, len(truth.timestamps_us) - 1)])
    distance = np.abs(truth.timestamps_us[candidates] - tick_times_us)
    nearest = candidates[np.argmin(distance, axis=0), np.arange(len(tick_times_us))]
    hit = np.abs(truth.timestamps_us[nearest] - tick_times_us) <= tolerance_us
    out[hit] = truth.positions[nearest[hit]]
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
        self.people: dict[int, list[codec.FusedFrame]] = {}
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
                raise RecordingError(
                    f"{self.path}: byte {offset}: record of {length} bytes exceeds the {MAX_RECORD_BYTES}-byte limit"
                )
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
                    raise RecordingError(
                        f"{where}: MCAP profile {header.profile!r}, expected {PROFILE!r} (not a skelfuse session)"
                    )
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
        elif channel.message_encoding == codec.FUSED_FRAME_ENCODING and "person_id" in channel.metadata:
            person_id = _person_id(channel, where)
            self.people.setdefault(person_id, []).append(codec.decode_fused_frame(message.data, where))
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
        if not isinstance(metadata, dict):
            raise RecordingError(f"{where}: field 'metadata': expected a JSON object, got {type(metadata).__name__}")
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
            fused=_track(self.fused[FUSED_TOPIC] or _lowest_person_at_each_time(self.people), topology, where),
            truth=_track(self.fused[TRUTH_TOPIC], topology, where),
            truncated=self.truncated,
            bytes_used=self.bytes_used,
            library=self.library,
            warnings=self.warnings,
            fused_people={pid: track for pid in sorted(self.people) if (track := _track(self.people[pid], topology, where))},
        )


def _stream(body: bytes) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(body))


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower()
    except ValueError:
        return f"unknown (opcode 0x{opcode:02x})"


def _topology_from_doc(doc: Any, where: str) -> Any:
    """The built-in topology of that name (names must agree), or a user topology rebuilt from the file."""
    from .. import Topology
    from ._topology import known_topologies

    if not isinstance(doc, dict) or not isinstance(doc.get("name"), str) or not isinstance(doc.get("names"), list):
        raise RecordingError(f"{where}: topology must be an object with 'name' and 'names'")
    for topology in known_topologies():
        if topology.name == doc["name"]:
            if list(topology.names) != list(doc["names"]):
                raise RecordingError(f"{where}: topology {doc['name']} joint names differ from this skelfuse's")
            return topology
    try:
        return Topology(doc["name"], [str(n) for n in doc["names"]], [int(p) for p in doc.get("parents", [])])
    except Exception as e:  # TopologyError, or a TypeError/ValueError from malformed fields
        raise RecordingError(f"{where}: invalid topology {doc['name']!r}: {e}") from None


def _camera_recording(
    camera_id: int, frames: list[codec.CameraFrame], topology: Any, path: str
) -> tuple[Recording, np.ndarray]:
    num_joints = len(topology.names)
    for f in frames:
        if f.positions.shape[1:] != (num_joints, 3):
            raise RecordingError(
                f"{path}: camera {camera_id} frame at {f.timestamp_us} us has {f.positions.shape[1]} joints, topology {topology.name} has {num_joints}"
            )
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
        orientations=(
            cat([f.orientations for f in with_bodies], (num_joints, 4), np.float32) if with_orientations else None
        ),
        topology=topology,
        metadata={"format": "skelfuse_session", "source": path, "camera_id": camera_id},
        empty_timestamps_us=np.array([f.timestamp_us for f in frames if not len(f.body_ids)], np.int64),
    )
    info = np.array([[f.timestamp_us, f.host_timestamp_ns, f.sequence] for f in frames], np.int64).reshape(-1, 3)
    return recording, info


def _person_id(channel: Any, where: str) -> int:
    """The person id of a person track's channel (its ``person_id`` metadata, an integer >= 1)."""
    text = channel.metadata["person_id"]
    if not text.isdigit() or int(text) < 1 or channel.topic != person_topic(int(text)):
        raise RecordingError(f"{where}: channel {channel.topic!r} has person_id {text!r}; expected an integer >= 1 on the topic /fused/person/<person_id>")
    return int(text)


def _lowest_person_at_each_time(people: dict[int, list[codec.FusedFrame]]) -> list[codec.FusedFrame]:
    """Per timestamp, the frame of the lowest person id that has one, in time order."""
    at: dict[int, codec.FusedFrame] = {}
    for pid in sorted(people, reverse=True):  # lower ids overwrite
        for frame in people[pid]:
            at[frame.timestamp_us] = frame
    return [at[t] for t in sorted(at)]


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
