"""Read the real dual Azure Kinect recording the simulator is fitted against.

The recording (``shared/data/azure_kinect_dual_bodytracking_csv``, see its MANIFEST) is one
``positions_3d.csv`` per camera: ``;``-separated, a header row, one row per body per frame with
``timestamp`` (device µs), ``body_idx`` and, per K4ABT joint, ``J (c);J (x);J (y);J (z)``
(confidence level, millimetres in that camera's depth frame).

This module holds the small NumPy loader the fit needs and the nearest-timestamp matcher; when
``skelfuse.io.read_k4abt_csv`` exists it is the general reader, this one stays the minimal
dependency of :mod:`skelfuse.sim.fit`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..errors import RecordingError

#: Columns per joint in positions_3d.csv: confidence, x, y, z.
COLUMNS_PER_JOINT = 4
#: Leading columns before the joints: timestamp, body_idx.
LEADING_COLUMNS = 2


@dataclass
class CameraStream:
    """One camera's body-tracking stream of one body.

    timestamps_us: int64[N] device timestamps; confidence: uint8[N,J]; positions: float32[N,J,3] mm
    in the camera's depth frame; joint_names: the J names of the header.
    """

    timestamps_us: np.ndarray
    confidence: np.ndarray
    positions: np.ndarray
    joint_names: list[str]


def read_positions_csv(path: str | os.PathLike[str], body_id: int | None = None) -> CameraStream:
    """Read a K4ABT ``positions_3d.csv`` (format above) into a :class:`CameraStream`.

    ``body_id`` selects one body (default: the most frequent). Raises :class:`RecordingError` naming
    the file and line when the header or a row is malformed.
    """
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as f:
            header = f.readline().rstrip("\r\n").split(";")
            rows = f.read().splitlines()
    except FileNotFoundError:
        raise RecordingError(f"{path}: file not found") from None
    joint_names = _joint_names_from_header(header, path)
    width = LEADING_COLUMNS + COLUMNS_PER_JOINT * len(joint_names)
    values = np.empty((len(rows), width), dtype=np.float64)
    for i, row in enumerate(rows):
        fields = row.split(";")
        if len(fields) != width:
            raise RecordingError(f"{path}: line {i + 2}: expected {width} fields, got {len(fields)}")
        try:
            values[i] = [float(x) for x in fields]
        except ValueError as e:
            raise RecordingError(f"{path}: line {i + 2}: {e}") from None
    if len(values) == 0:
        raise RecordingError(f"{path}: no data rows after the header")
    ids = values[:, 1].astype(np.int64)
    if body_id is None:
        uniq, counts = np.unique(ids, return_counts=True)
        body_id = int(uniq[np.argmax(counts)])
    values = values[ids == body_id]
    if len(values) == 0:
        raise RecordingError(f"{path}: no rows for body id {body_id}")
    joints = values[:, LEADING_COLUMNS:].reshape(len(values), len(joint_names), COLUMNS_PER_JOINT)
    conf = joints[:, :, 0]
    if np.any((conf < 0) | (conf > 3) | (conf != np.round(conf))):
        raise RecordingError(f"{path}: confidence columns must hold integers 0..3")
    return CameraStream(
        timestamps_us=values[:, 0].astype(np.int64),
        confidence=conf.astype(np.uint8),
        positions=joints[:, :, 1:].astype(np.float32),
        joint_names=joint_names,
    )


def _joint_names_from_header(header: list[str], path: str) -> list[str]:
    if header[:LEADING_COLUMNS] != ["timestamp", "body_idx"]:
        raise RecordingError(f"{path}: line 1: expected the header to start with 'timestamp;body_idx', got {header[:2]}")
    rest = header[LEADING_COLUMNS:]
    if len(rest) % COLUMNS_PER_JOINT:
        raise RecordingError(f"{path}: line 1: {len(rest)} joint columns is not a multiple of {COLUMNS_PER_JOINT}")
    names = []
    for j in range(0, len(rest), COLUMNS_PER_JOINT):
        base = rest[j].rsplit(" (", 1)[0]
        expected = [f"{base} ({a})" for a in "cxyz"]
        if rest[j : j + COLUMNS_PER_JOINT] != expected:
            raise RecordingError(f"{path}: line 1: expected columns {expected}, got {rest[j:j + COLUMNS_PER_JOINT]}")
        names.append(base)
    return names


def match_nearest(timestamps_a_us: np.ndarray, timestamps_b_us: np.ndarray, max_offset_us: int) -> tuple[np.ndarray, np.ndarray]:
    """Pair every frame of stream a with the nearest frame of b within ``max_offset_us``.

    Returns index arrays ``(ia, ib)`` (int64[M]); b frames may pair at most once (the closest wins).
    """
    a = np.asarray(timestamps_a_us, dtype=np.int64)
    b = np.asarray(timestamps_b_us, dtype=np.int64)
    if len(a) == 0 or len(b) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    order = np.argsort(b, kind="stable")
    bs = b[order]
    right = np.clip(np.searchsorted(bs, a), 0, len(bs) - 1)
    left = np.clip(right - 1, 0, len(bs) - 1)
    pick = np.where(np.abs(a - bs[left]) <= np.abs(a - bs[right]), left, right)
    offset = np.abs(a - bs[pick])
    ia = np.nonzero(offset <= max_offset_us)[0]
    ib = order[pick[ia]]
    if len(ia) == 0:
        return ia, ib
    # keep the closest a for each b
    keep = np.ones(len(ia), dtype=bool)
    by_b = np.lexsort((offset[ia], ib))
    dup = np.r_[False, ib[by_b][1:] == ib[by_b][:-1]]
    keep[by_b[dup]] = False
    return ia[keep], ib[keep]
