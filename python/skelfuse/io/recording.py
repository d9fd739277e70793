"""One camera's skeleton stream as read from a file: every body of every frame, with ids.

A :class:`Recording` is the per-camera unit every reader returns and the frame matcher consumes. It
has one *row* per body per frame (a frame with two people is two rows with the same timestamp), so
nothing a tracker reported is thrown away; :func:`main_person` reduces it to one row per frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..errors import RecordingError, ShapeError

#: Body id used when a source has no body ids (one body per frame).
UNKNOWN_BODY_ID = -1


@dataclass
class Recording:
    """N rows (one per body per frame) of one camera's skeletons.

    Attributes
    ----------
    timestamps_us: int64[N], device timestamps in microseconds, non-decreasing.
    body_ids: int64[N], tracker body id of each row (ids are per camera, not global).
    positions: float32[N,J,3], millimetres in the camera's depth frame (+x right, +y down, +z forward).
    confidence: uint8[N,J], SDK levels 0 NONE, 1 LOW, 2 MEDIUM.
    orientations: float32[N,J,4], unit quaternions w,x,y,z in the camera frame, or None.
    topology: the :class:`~skelfuse.Topology` of the J joints.
    metadata: where the data came from (``source``, ``format``, ``camera``, ...), JSON-able.
    empty_timestamps_us: int64[E], timestamps of frames in which no body was tracked.
    """

    timestamps_us: np.ndarray
    body_ids: np.ndarray
    positions: np.ndarray
    confidence: np.ndarray
    orientations: np.ndarray | None = None
    topology: Any = None
    metadata: dict[str, Any] = field(default_factory=dict)
    empty_timestamps_us: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def __post_init__(self) -> None:
        if self.topology is None:
            from .. import K4ABT_32

            self.topology = K4ABT_32
        self.timestamps_us = np.ascontiguousarray(self.timestamps_us, dtype=np.int64)
        self.body_ids = np.ascontiguousarray(self.body_ids, dtype=np.int64)
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float32)
        self.confidence = np.ascontiguousarray(self.confidence, dtype=np.uint8)
        self.empty_timestamps_us = np.ascontiguousarray(self.empty_timestamps_us, dtype=np.int64)
        n = self.timestamps_us.shape[0]
        j = len(self.topology.names)
        _expect_shape("timestamps_us", self.timestamps_us, (n,))
        _expect_shape("body_ids", self.body_ids, (n,))
        _expect_shape("positions", self.positions, (n, j, 3))
        _expect_shape("confidence", self.confidence, (n, j))
        if self.orientations is not None:
            self.orientations = np.ascontiguousarray(self.orientations, dtype=np.float32)
            _expect_shape("orientations", self.orientations, (n, j, 4))
        if n > 1 and np.any(np.diff(self.timestamps_us) < 0):
            i = int(np.argmax(np.diff(self.timestamps_us) < 0)) + 1
            raise RecordingError(
                f"{self.source}: timestamps go backwards at row {i} "
                f"({self.timestamps_us[i - 1]} us then {self.timestamps_us[i]} us)"
            )

    # ------------------------------------------------------------------ views
    @property
    def source(self) -> str:
        """The file this came from, or ``"<memory>"``."""
        return str(self.metadata.get("source", "<memory>"))

    @property
    def num_rows(self) -> int:
        """N, the number of (frame, body) rows."""
        return int(self.timestamps_us.shape[0])

    def __len__(self) -> int:
        return self.num_rows

    def frame_timestamps_us(self) -> np.ndarray:
        """int64[F]: the distinct timestamps of frames with at least one body, ascending."""
        return np.unique(self.timestamps_us)

    def all_frame_timestamps_us(self) -> np.ndarray:
        """int64[F+E]: every frame's timestamp, including frames with no body, ascending."""
        return np.unique(np.concatenate([self.timestamps_us, self.empty_timestamps_us]))

    def body_id_counts(self) -> dict[int, int]:
        """{body id: number of frames it was tracked in}."""
        ids, counts = np.unique(self.body_ids, return_counts=True)
        return {int(i): int(c) for i, c in zip(ids, counts)}

    def has_one_body_per_frame(self) -> bool:
        """True when no timestamp occurs twice (at most one body per frame)."""
        return self.num_rows < 2 or bool(np.all(np.diff(self.timestamps_us) > 0))

    def take(self, rows: np.ndarray) -> "Recording":
        """The recording restricted to ``rows`` (int indices or a bool mask over the N rows)."""
        rows = np.asarray(rows)
        if rows.dtype == bool:
            rows = np.flatnonzero(rows)
        kept_ts = set(self.timestamps_us[rows].tolist())
        lost = [t for t in np.unique(self.timestamps_us).tolist() if t not in kept_ts]
        empty = np.unique(np.concatenate([self.empty_timestamps_us, np.asarray(lost, np.int64)]))
        return replace(
            self,
            timestamps_us=self.timestamps_us[rows],
            body_ids=self.body_ids[rows],
            positions=self.positions[rows],
            confidence=self.confidence[rows],
            orientations=None if self.orientations is None else self.orientations[rows],
            metadata=dict(self.metadata),
            empty_timestamps_us=empty,
        )

    def equals(self, other: "Recording") -> bool:
        """Exact equality of every array (NaN equal to NaN) and of the topology's joint names."""
        same = (
            list(self.topology.names) == list(other.topology.names)
            and np.array_equal(self.timestamps_us, other.timestamps_us)
            and np.array_equal(self.body_ids, other.body_ids)
            and np.array_equal(self.positions, other.positions, equal_nan=True)
            and np.array_equal(self.confidence, other.confidence)
            and np.array_equal(self.empty_timestamps_us, other.empty_timestamps_us)
        )
        if (self.orientations is None) != (other.orientations is None):
            return False
        if self.orientations is not None:
            same = same and np.array_equal(self.orientations, other.orientations, equal_nan=True)
        return bool(same)


def _expect_shape(name: str, array: np.ndarray, shape: tuple[int, ...]) -> None:
    if array.shape != shape:
        raise ShapeError(f"Recording.{name}: expected shape {shape}, got {array.shape}")


def main_person(recording: Recording) -> Recording:
    """Reduce ``recording`` to one body per frame: the main person.

    In every frame the body kept is the one whose id was tracked in the most frames of the whole
    recording; ties go to the body closer to the camera (smaller median root depth z). When the
    tracker loses the person and gives them a new id, the new id takes over in the frames where the
    old one is absent. Frames keep their order; the result has ``metadata["main_person"]`` = the
    ids kept, most frames first.
    """
    if recording.num_rows == 0 or recording.has_one_body_per_frame():
        out = replace(recording, metadata=dict(recording.metadata))
        out.metadata["main_person"] = sorted(recording.body_id_counts())
        return out
    ids, inverse, counts = np.unique(recording.body_ids, return_inverse=True, return_counts=True)
    median_depth = np.array([_median_root_depth_mm(recording.positions[inverse == i]) for i in range(len(ids))])
    # Rank: most frames first, then closest; rank 0 is the best body.
    order = np.lexsort((median_depth, -counts))
    rank_of_id = np.empty(len(ids), np.int64)
    rank_of_id[order] = np.arange(len(ids))
    row_rank = rank_of_id[inverse]
    # Stable sort rows by (timestamp, rank); the first row of each timestamp is the winner.
    rows = np.lexsort((row_rank, recording.timestamps_us))
    ts_sorted = recording.timestamps_us[rows]
    first = np.ones(len(rows), bool)
    first[1:] = ts_sorted[1:] != ts_sorted[:-1]
    kept = np.sort(rows[first])
    out = recording.take(kept)
    kept_ids = out.body_id_counts()
    out.metadata["main_person"] = sorted(kept_ids, key=lambda i: -kept_ids[i])
    return out


def _median_root_depth_mm(positions: np.ndarray) -> float:
    """Median z of the root joint over the rows given (inf when it is never finite)."""
    z = positions[:, 0, 2].astype(np.float64)
    z = z[np.isfinite(z)]
    return float(np.median(z)) if z.size else float("inf")
