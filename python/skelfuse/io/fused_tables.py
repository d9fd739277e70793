"""Read back the fused CSV and JSON of ``skelfuse export csv|json`` (:mod:`skelfuse.export.tabular`).

The layout is the exporter's (its constants and :func:`~skelfuse.export.tabular.csv_header` are used
here, not retyped). Both give a :class:`Recording` of one "camera" that is the fused person in the
**world frame** (mm): one row per exported frame with body id 0, ``metadata["frame"] == "world"``.

* Confidence: the exporter writes the fuser's float confidence (a level 0..3, possibly fractional,
  being a weighted mean of the cameras' levels). It is read as the nearest level,
  ``clip(rint(c), 0, 3)`` as uint8 (so 1.4 → LOW, 1.6 → MEDIUM); an empty/``null`` confidence or a
  joint without a position is 0 (NONE).
* Frames whose tick had no camera (timestamp ``-1``) are dropped (counted in
  ``metadata["frames_without_timestamp"]``); frames where no joint has a position are frames without
  a body (``empty_timestamps_us``).
* Orientation columns / ``orientations_wxyz`` (``--rotations``) become ``orientations`` (w, x, y, z,
  K4ABT convention, world frame).

Malformed files raise :class:`RecordingError` naming the file and the line (CSV) or JSON path.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import RecordingError
from ..export.tabular import (
    CSV_LEADING_COLUMNS,
    CSV_ORIENTATION_SUFFIXES,
    CSV_POSITION_SUFFIXES,
    JSON_FORMAT,
    JSON_VERSION,
    csv_header,
)
from ..session import MISSING_TIMESTAMP_US
from ._topology import topology_for_names
from .recording import Recording

#: What the header line of a fused CSV starts with (how :func:`~.formats.detect_format` tells it
#: from a K4ABT CSV, whose header is ``;``-separated ``timestamp;body_idx;...``).
CSV_HEADER_PREFIX = ",".join(CSV_LEADING_COLUMNS) + ","

#: Highest confidence level a Recording holds (HIGH).
MAX_LEVEL = 3


def confidence_levels(confidence: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """uint8 levels of the exporter's float confidence: nearest level 0..3, NaN or no position → 0."""
    c = np.asarray(confidence, np.float64)
    levels = np.clip(np.rint(np.nan_to_num(c, nan=0.0)), 0, MAX_LEVEL).astype(np.uint8)
    levels[~np.all(np.isfinite(positions), axis=-1)] = 0
    return levels


def read_fused_csv(path: str | os.PathLike[str]) -> Recording:
    """Read a fused CSV written by :func:`skelfuse.export.tabular.write_csv`."""
    path = Path(path)
    try:
        f = open(path, newline="", encoding="utf-8-sig")
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    with f:
        try:
            rows = csv.reader(f)
            header = next(rows, None)
            if header is None:
                raise RecordingError(f"{path}: empty file (expected a header line starting {CSV_HEADER_PREFIX!r})")
            names, with_quats = _header_joints(header, path)
            width = len(header)
            values: list[list[float]] = []
            for i, row in enumerate(rows):
                line = i + 2
                if len(row) != width:
                    raise RecordingError(
                        f"{path}: line {line}: expected {width} cells, got {len(row)} (truncated or corrupt row)"
                    )
                values.append(_numbers(row, header, path, line))
        except UnicodeDecodeError as e:
            raise RecordingError(f"{path}: cannot read as UTF-8 text: {e}") from None
        except csv.Error as e:
            raise RecordingError(f"{path}: line {rows.line_num}: {e}") from None
    j = len(names)
    table = np.asarray(values, np.float64).reshape(len(values), width)
    frames, ts = table[:, 0], table[:, 1]
    for col, name in ((frames, "frame"), (ts, "timestamp_us")):
        bad = ~np.isfinite(col) | (col != np.rint(col))
        if bad.any():
            line = int(np.argmax(bad)) + 2
            raise RecordingError(f"{path}: line {line}: {name} must be an integer, got {col[bad][0]!r}")
    block = table[:, 2 : 2 + 4 * j].reshape(-1, j, 4)
    quats = table[:, 2 + 4 * j :].reshape(-1, j, 4) if with_quats else None
    return _recording(
        ts.astype(np.int64), block[..., :3], block[..., 3], quats, names, path,
        {"format": "fused_csv"},
    )


def read_fused_json(path: str | os.PathLike[str]) -> Recording:
    """Read a fused JSON written by :func:`skelfuse.export.tabular.write_json`."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except UnicodeDecodeError as e:
        raise RecordingError(f"{path}: cannot read as UTF-8 text: {e}") from None
    except json.JSONDecodeError as e:
        raise RecordingError(f"{path}:{e.lineno}:{e.colno}: invalid JSON: {e.msg}") from None
    if not isinstance(doc, dict) or doc.get("format") != JSON_FORMAT:
        raise RecordingError(f"{path}: not a fused JSON (expected \"format\": {JSON_FORMAT!r} at the top)")
    version = doc.get("version")
    if not isinstance(version, int) or version > JSON_VERSION:
        raise RecordingError(f"{path}: version: expected an integer <= {JSON_VERSION}, got {version!r}")
    if doc.get("units", "mm") != "mm":
        raise RecordingError(f"{path}: units: expected 'mm', got {doc.get('units')!r}")
    topo = doc.get("topology")
    names = topo.get("joints") if isinstance(topo, dict) else None
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise RecordingError(f"{path}: topology.joints: expected a list of joint names")
    frames = doc.get("frames")
    if not isinstance(frames, list):
        raise RecordingError(f"{path}: frames: expected a list, got {type(frames).__name__}")
    j = len(names)
    ts = np.zeros(len(frames), np.int64)
    positions = np.full((len(frames), j, 3), np.nan)
    confidence = np.full((len(frames), j), np.nan)
    with_quats = bool(frames) and isinstance(frames[0], dict) and "orientations_wxyz" in frames[0]
    quats = np.full((len(frames), j, 4), np.nan) if with_quats else None
    for t, frame in enumerate(frames):
        where = f"{path}: frames[{t}]"
        if not isinstance(frame, dict):
            raise RecordingError(f"{where}: expected an object, got {type(frame).__name__}")
        value = frame.get("timestamp_us")
        if not isinstance(value, int) or isinstance(value, bool):
            raise RecordingError(f"{where}.timestamp_us: expected an integer, got {value!r}")
        ts[t] = value
        positions[t] = _json_rows(frame.get("positions_mm"), j, 3, f"{where}.positions_mm")
        confidence[t] = _json_rows(frame.get("confidence"), j, 0, f"{where}.confidence")
        if with_quats:
            if "orientations_wxyz" not in frame:
                raise RecordingError(f"{where}: orientations_wxyz missing (the first frame has it)")
            quats[t] = _json_rows(frame["orientations_wxyz"], j, 4, f"{where}.orientations_wxyz")
    extra = {"format": "fused_json", "world_frame": doc.get("world_frame"), "frame_rate_hz": doc.get("frame_rate_hz")}
    return _recording(ts, positions, confidence, quats, names, path, extra)


# ----------------------------------------------------------------------------- helpers
def _header_joints(header: list[str], path: Path) -> tuple[list[str], bool]:
    """The joint names of a fused CSV header and whether it has orientation columns."""
    if header[: len(CSV_LEADING_COLUMNS)] != list(CSV_LEADING_COLUMNS):
        raise RecordingError(
            f"{path}: line 1: not a fused CSV (expected the header to start {CSV_HEADER_PREFIX!r}, "
            f"got {','.join(header[:2])!r})"
        )
    first = CSV_POSITION_SUFFIXES[0]
    names = [h[: -len(first)] for h in header if h.endswith(first)]
    with_quats = len(header) == len(CSV_LEADING_COLUMNS) + len(names) * (
        len(CSV_POSITION_SUFFIXES) + len(CSV_ORIENTATION_SUFFIXES)
    )
    expected = csv_header(names, with_quats)
    if header != expected:
        k = next((i for i, (a, b) in enumerate(zip(header, expected)) if a != b), min(len(header), len(expected)))
        got = header[k] if k < len(header) else "end of line"
        want = expected[k] if k < len(expected) else "end of line"
        raise RecordingError(f"{path}: line 1, column {k + 1}: expected {want!r}, got {got!r}")
    if not names:
        raise RecordingError(f"{path}: line 1: no joint columns ('<JOINT>{first}')")
    return names, with_quats


def _numbers(row: list[str], header: list[str], path: Path, line: int) -> list[float]:
    try:
        return [float(c) if c else np.nan for c in row]
    except ValueError:
        for k, c in enumerate(row):
            try:
                float(c) if c else None
            except ValueError:
                raise RecordingError(
                    f"{path}: line {line}, column {k + 1} ({header[k]}): {c!r} is not a number"
                ) from None
        raise  # pragma: no cover


def _json_rows(value: Any, count: int, width: int, where: str) -> np.ndarray:
    """``count`` entries, each null or ``width`` numbers (width 0: a number), as floats (null → NaN)."""
    if not isinstance(value, list) or len(value) != count:
        got = f"{len(value)} entries" if isinstance(value, list) else type(value).__name__
        raise RecordingError(f"{where}: expected a list of {count} entries, got {got}")
    out = np.full((count, width) if width else (count,), np.nan)
    for i, v in enumerate(value):
        if v is None:
            continue
        if width == 0:
            if not _is_number(v):
                raise RecordingError(f"{where}[{i}]: expected a number or null, got {v!r}")
            out[i] = v
        else:
            if not isinstance(v, list) or len(v) != width or not all(_is_number(x) for x in v):
                raise RecordingError(f"{where}[{i}]: expected null or {width} numbers, got {v!r}")
            out[i] = v
    return out


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _recording(
    ts: np.ndarray,
    positions: np.ndarray,
    confidence: np.ndarray,
    quats: np.ndarray | None,
    names: list[str],
    path: Path,
    extra: dict[str, Any],
) -> Recording:
    topology = topology_for_names(names, str(path))
    if list(names) != list(topology.names):
        raise RecordingError(
            f"{path}: joints must be those of {topology.name} in its order "
            f"({len(names)} given, {len(topology.names)} expected)"
        )
    timed = ts != MISSING_TIMESTAMP_US
    seen = timed & np.isfinite(positions).all(axis=-1).any(axis=-1)
    if np.any(np.diff(ts[timed]) < 0):
        i = int(np.argmax(np.diff(ts[timed]) < 0)) + 1
        frame = int(np.flatnonzero(timed)[i])
        raise RecordingError(f"{path}: frame {frame}: timestamp {int(ts[timed][i])} us goes backwards")
    return Recording(
        timestamps_us=ts[seen],
        body_ids=np.zeros(int(seen.sum()), np.int64),
        positions=positions[seen],
        confidence=confidence_levels(confidence[seen], positions[seen]),
        orientations=None if quats is None else quats[seen],
        topology=topology,
        empty_timestamps_us=ts[timed & ~seen],
        metadata={
            **extra,
            "source": str(path),
            "camera": "fused",
            "frame": "world",
            "frames_without_timestamp": int((~timed).sum()),
        },
    )
