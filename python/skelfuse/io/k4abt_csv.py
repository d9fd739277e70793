"""The K4ABT CSV format (``positions_3d.csv`` + ``orientations_3d.csv``): read and write.

Layout (``shared/data/azure_kinect_dual_bodytracking_csv/MANIFEST.md``): ``;``-separated, one header
row, one row per body per frame. Columns ``timestamp`` (device µs), ``body_idx``, then per joint
``NAME (c);NAME (x);NAME (y);NAME (z)`` (confidence level, mm in the depth frame). The orientation
file beside it has the same two leading columns and ``NAME (w);NAME (x);NAME (y);NAME (z)``.
Columns may come in any order; every joint of the topology must be present exactly once.

Numbers are parsed in one call by the Rust core's strict parser (``skelfuse_core::delimited``),
or NumPy's ``loadtxt`` with an extension built before it; both name the bad line and column.

Values the parser takes but no tracker writes are refused with a :class:`RecordingError` naming the
line and the column: a tracked joint (confidence LOW or MEDIUM) whose coordinate is ``nan``,
``inf`` or beyond ±1e6 mm (``1e39`` would become float32 inf), and a confidence that is not a level
0..3. The SDK writes a position for every joint, so such a value means a corrupt file: it is not
guessed away as NONE. A NONE joint may hold anything (its position is ignored by the contract).
"""

from __future__ import annotations

import io
import os
import re
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..errors import RecordingError
from ._topology import joint_indices, topology_for_names
from ._values import (
    EXPECTED_POSITION,
    blank_implausible_untracked,
    describe_point,
    first_index,
    implausible_tracked_joints,
)
from .recording import Recording

DELIMITER = b";"
TIMESTAMP_COLUMN = "timestamp"
BODY_COLUMN = "body_idx"
POSITION_FIELDS = ("c", "x", "y", "z")
ORIENTATION_FIELDS = ("w", "x", "y", "z")
_COLUMN = re.compile(r"^\s*(.+?)\s*\(\s*([a-zA-Z])\s*\)\s*$")


def read_k4abt_csv(path: str | os.PathLike[str], *, orientations: bool = True) -> Recording:
    """Read a K4ABT positions CSV (and the orientations CSV beside it, if present).

    ``path`` is the positions file or a folder holding ``positions_3d.csv``. The orientation file
    is found by replacing ``positions`` with ``orientations`` in the file name; its rows are joined to
    the positions rows on (timestamp, body id): a positions row without one gets NaN quaternions,
    and both counts are in ``metadata`` (``rows_without_orientation``, ``orientation_rows_unused``).
    Returns a :class:`Recording` (mm, depth-camera frame) with ``metadata["source"]`` set.
    """
    positions_path = _positions_path(Path(path))
    header, table, lines = _read_table(positions_path)
    topology, columns = _joint_columns(header, POSITION_FIELDS, positions_path)
    timestamps, body_ids = _leading_columns(header, table, positions_path, lines)
    confidence = _confidence(table[:, columns[:, 0]], positions_path, lines, header, columns[:, 0])
    positions_mm = table[:, columns[:, 1:]]
    _check_tracked_positions(positions_mm, confidence, positions_path, lines, header, columns[:, 1:])
    positions = blank_implausible_untracked(positions_mm, confidence).astype(np.float32)
    orientation_path = positions_path.with_name(positions_path.name.replace("positions", "orientations"))
    quats = None
    join_stats: dict[str, Any] = {}
    if orientations and orientation_path != positions_path and orientation_path.exists():
        quats, join_stats = _read_orientations(orientation_path, timestamps, body_ids, topology)
    return Recording(
        timestamps_us=timestamps,
        body_ids=body_ids,
        positions=positions,
        confidence=confidence,
        orientations=quats,
        topology=topology,
        metadata={
            "format": "k4abt_csv",
            "source": str(positions_path),
            "orientations_source": str(orientation_path) if quats is not None else None,
            "camera": positions_path.parent.name,
            **join_stats,
        },
    )


def _positions_path(path: Path) -> Path:
    if path.is_dir():
        path = path / "positions_3d.csv"
    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    return path


def _read_orientations(
    path: Path, timestamps: np.ndarray, body_ids: np.ndarray, topology: Any
) -> tuple[np.ndarray, dict[str, int]]:
    """float32[N,J,4] quaternions for the N positions rows (NaN where the file has no such row)."""
    header, table, lines = _read_table(path)
    o_topology, columns = _joint_columns(header, ORIENTATION_FIELDS, path)
    if list(o_topology.names) != list(topology.names):
        raise RecordingError(f"{path}: joints are those of {o_topology.name}, positions file has {topology.name}")
    o_timestamps, o_body_ids = _leading_columns(header, table, path, lines)
    # Real exports (set 01 master) have orientation rows for frames the positions file lacks:
    # join on (timestamp, body id) rather than on row number.
    row_of = {key: r for r, key in enumerate(zip(o_timestamps.tolist(), o_body_ids.tolist()))}
    rows = np.array([row_of.get(key, -1) for key in zip(timestamps.tolist(), body_ids.tolist())], np.int64)
    quats = np.full((len(rows), len(topology.names), 4), np.nan, np.float32)
    found = rows >= 0
    quats[found] = table[rows[found]][:, columns].astype(np.float32)
    stats = {
        "rows_without_orientation": int(np.sum(~found)),
        "orientation_rows_unused": len(row_of) - int(np.sum(found)),
    }
    return quats, stats


def _read_table(path: Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Header names, float64[N, C] cells, and the 1-based line number of every row."""
    raw = path.read_bytes()
    end = raw.find(b"\n")
    first = raw if end < 0 else raw[:end]
    if not first.strip():
        raise RecordingError(f"{path}:1: empty file, expected a header row")
    try:
        header = [h.strip() for h in first.decode("utf-8-sig").split(";")]
    except UnicodeDecodeError as e:
        raise RecordingError(f"{path}:1: header is not UTF-8 text (byte {e.start})") from None
    body = b"" if end < 0 else raw[end + 1 :]
    return header, *parse_numeric_rows(body, len(header), first_line=2, source=str(path))


def parse_numeric_rows(body: bytes, columns: int, first_line: int, source: str) -> tuple[np.ndarray, np.ndarray]:
    """float64[N, columns] and int64[N] line numbers of ``;``-separated numeric lines (blank lines skipped).

    Uses the Rust parser of the core (``skelfuse_core::delimited``, ~5x NumPy's loadtxt) when the
    extension has it, else NumPy; both raise the same :class:`RecordingError` (line, column).
    """
    from .. import _core

    if hasattr(_core, "parse_delimited_f64"):
        return _core.parse_delimited_f64(body, ";", columns, first_line, source)
    return _parse_numeric_rows_numpy(body, columns, first_line, source)


def _parse_numeric_rows_numpy(body: bytes, columns: int, first_line: int, source: str) -> tuple[np.ndarray, np.ndarray]:
    numbered = [(first_line + i, ln.rstrip(b"\r")) for i, ln in enumerate(body.split(b"\n")) if ln.strip()]
    for n, ln in numbered:
        if ln.count(DELIMITER) + 1 != columns:
            raise RecordingError(f"{source}: line {n}: expected {columns} fields, got {ln.count(DELIMITER) + 1}")
    lines = np.array([n for n, _ in numbered], dtype=np.int64)
    if not numbered:
        return np.zeros((0, columns)), lines
    try:
        cells = np.loadtxt(io.BytesIO(b"\n".join(ln for _, ln in numbered)), delimiter=";", comments=None, ndmin=2)
    except ValueError:
        _raise_bad_cell(numbered, source)
    return cells.reshape(len(numbered), columns), lines


def _raise_bad_cell(numbered: Sequence[tuple[int, bytes]], source: str) -> None:
    for n, ln in numbered:
        for col, token in enumerate(ln.split(DELIMITER)):
            try:
                float(token)
            except ValueError:
                shown = token[:40].decode("utf-8", "replace").strip()
                raise RecordingError(f'{source}: line {n}, column {col + 1}: "{shown}" is not a number') from None
    raise RecordingError(f"{source}: unparseable numbers")  # unreachable: NumPy and float() agree


def _joint_columns(header: Sequence[str], fields: Sequence[str], path: Path) -> tuple[Any, np.ndarray]:
    """The topology of the joint columns and int[J, len(fields)] column indices in topology order."""
    found: dict[str, dict[str, int]] = {}
    for col, name in enumerate(header):
        if name in (TIMESTAMP_COLUMN, BODY_COLUMN):
            continue
        m = _COLUMN.match(name)
        if not m or m.group(2).lower() not in fields:
            raise RecordingError(
                f"{path}:1: column {col + 1} {name!r} is neither {TIMESTAMP_COLUMN!r}, {BODY_COLUMN!r} nor "
                f"'JOINT (f)' with f in {'/'.join(fields)}"
            )
        joint, f = m.group(1), m.group(2).lower()
        if f in found.setdefault(joint, {}):
            raise RecordingError(f"{path}:1: column {name!r} appears twice")
        found[joint][f] = col
    if not found:
        raise RecordingError(f"{path}:1: header has no joint columns")
    names = list(found)
    topology = topology_for_names(names, f"{path}:1")
    index = joint_indices(names, topology, f"{path}:1")
    missing = [topology.names[j] for j in range(len(topology.names)) if j not in index]
    if missing:
        raise RecordingError(
            f"{path}:1: topology {topology.name} has {len(topology.names)} joints, header has "
            f"{len(names)}; missing: {', '.join(missing)}"
        )
    columns = np.zeros((len(topology.names), len(fields)), np.int64)
    for joint, j in zip(names, index):
        absent = [f for f in fields if f not in found[joint]]
        if absent:
            raise RecordingError(
                f"{path}:1: joint {joint} lacks column(s) {', '.join(f'{joint} ({f})' for f in absent)}"
            )
        columns[j] = [found[joint][f] for f in fields]
    return topology, columns


def _leading_columns(
    header: Sequence[str], table: np.ndarray, path: Path, lines: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    for name in (TIMESTAMP_COLUMN, BODY_COLUMN):
        if name not in header:
            raise RecordingError(f"{path}:1: missing column {name!r}")
    raw_ts = table[:, header.index(TIMESTAMP_COLUMN)]
    raw_ids = table[:, header.index(BODY_COLUMN)]
    for name, raw in ((TIMESTAMP_COLUMN, raw_ts), (BODY_COLUMN, raw_ids)):
        bad = np.flatnonzero(~np.isfinite(raw) | (raw != np.round(raw)) | (np.abs(raw) > 2.0**62))
        if bad.size:
            raise RecordingError(f"{path}:{lines[bad[0]]}: {name} {float(raw[bad[0]])!r} is not an integer")
    timestamps = raw_ts.astype(np.int64)
    back = np.flatnonzero(np.diff(timestamps) < 0)
    if back.size:
        r = int(back[0]) + 1
        raise RecordingError(
            f"{path}:{lines[r]}: timestamp {timestamps[r]} us is earlier than the previous row's {timestamps[r - 1]} us"
        )
    return timestamps, raw_ids.astype(np.int64)


def _confidence(raw: np.ndarray, path: Path, lines: np.ndarray, header: Sequence[str], cols: np.ndarray) -> np.ndarray:
    bad = np.argwhere(~np.isin(raw, (0.0, 1.0, 2.0, 3.0)))
    if bad.size:
        r, j = bad[0]
        raise RecordingError(
            f"{path}:{lines[r]}: column {header[cols[j]]!r}: confidence {float(raw[r, j])!r} is not a level 0..3"
        )
    return raw.astype(np.uint8)


def _check_tracked_positions(
    positions_mm: np.ndarray, confidence: np.ndarray, path: Path, lines: np.ndarray, header: Sequence[str], cols: np.ndarray
) -> None:
    """:class:`RecordingError` at the first tracked joint whose position float64[N,J,3] is implausible."""
    bad = first_index(implausible_tracked_joints(positions_mm, confidence))
    if bad is None:
        return
    r, j = bad
    match = _COLUMN.match(header[cols[j][0]])
    joint = match.group(1) if match else header[cols[j][0]]
    raise RecordingError(
        f"{path}:{lines[r]}: joint {joint} (columns {cols[j].min() + 1}-{cols[j].max() + 1}): position {describe_point(positions_mm[r, j])} with confidence "
        f"{int(confidence[r, j])}: expected {EXPECTED_POSITION}"
    )


def write_k4abt_csv(recording: Recording, path: str | os.PathLike[str]) -> None:
    """Write ``recording`` as a positions CSV and, if it has orientations, the orientations CSV beside it.

    ``path`` names the positions file; the orientation file's name replaces ``positions`` by
    ``orientations`` (or appends ``_orientations``). Values are written with 6 decimals (the
    precision of the SDK exports), so a round trip is exact to 1e-6 mm, not bit-exact.
    """
    path = Path(path)
    names = list(recording.topology.names)
    lead = np.stack([recording.timestamps_us, recording.body_ids], axis=1)
    conf = recording.confidence[..., None].astype(np.float64)
    pos = np.concatenate([conf, recording.positions.astype(np.float64)], axis=2)
    _write_table(path, names, POSITION_FIELDS, lead, pos, int_fields=1)
    if recording.orientations is not None:
        o_name = path.name.replace("positions", "orientations")
        o_path = path.with_name(o_name if o_name != path.name else path.stem + "_orientations" + path.suffix)
        _write_table(o_path, names, ORIENTATION_FIELDS, lead, recording.orientations.astype(np.float64), int_fields=0)


def _write_table(
    path: Path, names: Sequence[str], fields: Sequence[str], lead: np.ndarray, values: np.ndarray, int_fields: int
) -> None:
    header = [TIMESTAMP_COLUMN, BODY_COLUMN] + [f"{n} ({f})" for n in names for f in fields]
    n, j, f = values.shape
    formats = ["%d", "%d"] + (["%d"] * int_fields + ["%.6f"] * (f - int_fields)) * j
    table = np.concatenate([lead.astype(np.float64), values.reshape(n, j * f)], axis=1)
    with open(path, "w", newline="\n") as out:
        out.write(";".join(header) + "\n")
        if n:
            np.savetxt(out, table, fmt=formats, delimiter=";")
