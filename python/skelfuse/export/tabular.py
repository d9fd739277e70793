"""CSV and JSON export of fused skeletons, for spreadsheets, gait tools and quick scripts.

**CSV** (one row per frame, header first): ``frame, timestamp_us``, then per joint
``<JOINT>_x_mm, <JOINT>_y_mm, <JOINT>_z_mm, <JOINT>_confidence`` (world frame, empty cells where the
joint is missing), and with rotations ``<JOINT>_qw, _qx, _qy, _qz`` (K4ABT-convention orientation in
the world). **JSON**: ``{"format": "skelfuse-fused", "version": 1, "units": "mm", "world_frame",
"topology": {"name", "joints", "parents"}, "frame_rate_hz", "frames": [{"timestamp_us",
"positions_mm": [[x, y, z] | null, ...], "confidence": [...], "orientations_wxyz": [...]?}]}``.
"""

from __future__ import annotations

import csv
import json
import os
from typing import Any

import numpy as np

from ..errors import ShapeError

JSON_FORMAT = "skelfuse-fused"
JSON_VERSION = 1
#: Decimal places written for millimetres (0.001 mm) and for unitless values.
MM_DECIMALS = 3
UNIT_DECIMALS = 6
#: CSV layout (what :func:`write_csv` writes and ``skelfuse.io.fused_tables`` reads): the leading
#: columns, then per joint ``<JOINT><suffix>`` for each position suffix, then (with rotations) per
#: joint each orientation suffix.
CSV_LEADING_COLUMNS = ("frame", "timestamp_us")
CSV_POSITION_SUFFIXES = ("_x_mm", "_y_mm", "_z_mm", "_confidence")
CSV_ORIENTATION_SUFFIXES = ("_qw", "_qx", "_qy", "_qz")


def csv_header(joint_names: Any, orientations: bool = False) -> list[str]:
    """The header row of a fused CSV of ``joint_names`` (with quaternion columns when ``orientations``)."""
    header = list(CSV_LEADING_COLUMNS)
    for name in joint_names:
        header += [f"{name}{suffix}" for suffix in CSV_POSITION_SUFFIXES]
    if orientations:
        header += [f"{name}{suffix}" for name in joint_names for suffix in CSV_ORIENTATION_SUFFIXES]
    return header


def _check(positions: np.ndarray, confidence: np.ndarray, timestamps_us: np.ndarray, topology: Any, quats: Any) -> None:
    t, j = len(timestamps_us), len(topology.names)
    if positions.shape != (t, j, 3):
        raise ShapeError(f"fused positions: expected shape {(t, j, 3)}, got {positions.shape}")
    if confidence.shape != (t, j):
        raise ShapeError(f"fused confidence: expected shape {(t, j)}, got {confidence.shape}")
    if quats is not None and quats.shape != (t, j, 4):
        raise ShapeError(f"orientations: expected shape {(t, j, 4)}, got {quats.shape}")


def write_csv(
    path: str | os.PathLike[str],
    positions: np.ndarray,
    confidence: np.ndarray,
    timestamps_us: np.ndarray,
    topology: Any,
    orientations_wxyz: np.ndarray | None = None,
) -> None:
    """Write T fused frames: positions float[T,J,3] world mm (NaN = missing), confidence float[T,J],
    timestamps_us int[T], optional orientations float[T,J,4]."""
    positions, confidence = np.asarray(positions), np.asarray(confidence)
    timestamps_us = np.asarray(timestamps_us)
    _check(positions, confidence, timestamps_us, topology, orientations_wxyz)
    header = csv_header(topology.names, orientations_wxyz is not None)
    with open(os.fspath(path), "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for t in range(len(timestamps_us)):
            row: list[Any] = [t, int(timestamps_us[t])]
            for j in range(len(topology.names)):
                row += [_cell(v, MM_DECIMALS) for v in positions[t, j]] + [_cell(confidence[t, j], UNIT_DECIMALS)]
            if orientations_wxyz is not None:
                row += [_cell(v, UNIT_DECIMALS) for v in orientations_wxyz[t].ravel()]
            writer.writerow(row)


def _cell(value: float, decimals: int) -> str:
    return "" if not np.isfinite(value) else f"{float(value):.{decimals}f}"


def write_json(
    path: str | os.PathLike[str],
    positions: np.ndarray,
    confidence: np.ndarray,
    timestamps_us: np.ndarray,
    topology: Any,
    orientations_wxyz: np.ndarray | None = None,
    *,
    world_frame: str = "unknown",
    frame_rate_hz: float | None = None,
) -> None:
    """Write the same as :func:`write_csv` as one JSON document (missing joints are ``null``)."""
    positions, confidence = np.asarray(positions), np.asarray(confidence)
    timestamps_us = np.asarray(timestamps_us)
    _check(positions, confidence, timestamps_us, topology, orientations_wxyz)
    frames = []
    for t in range(len(timestamps_us)):
        frame: dict[str, Any] = {
            "timestamp_us": int(timestamps_us[t]),
            "positions_mm": [
                None if not np.all(np.isfinite(p)) else [round(float(v), MM_DECIMALS) for v in p] for p in positions[t]
            ],
            "confidence": [round(float(c), UNIT_DECIMALS) if np.isfinite(c) else None for c in confidence[t]],
        }
        if orientations_wxyz is not None:
            frame["orientations_wxyz"] = [[round(float(v), UNIT_DECIMALS) for v in q] for q in orientations_wxyz[t]]
        frames.append(frame)
    doc = {
        "format": JSON_FORMAT,
        "version": JSON_VERSION,
        "units": "mm",
        "world_frame": world_frame,
        "topology": {
            "name": topology.name,
            "joints": list(topology.names),
            "parents": [int(p) for p in topology.parents],
        },
        "frame_rate_hz": frame_rate_hz,
        "frames": frames,
    }
    with open(os.fspath(path), "w", encoding="utf-8") as f:
        json.dump(doc, f, separators=(",", ":"))
