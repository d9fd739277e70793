"""Every file format by name: what ``skelfuse info`` and ``skelfuse convert`` use.

A file is read into ``{camera label: Recording}`` (one entry for single-camera formats, one per
camera for session files). Formats are recognised by extension, folders as K4ABT CSV folders:

======================  ==========================  =============
format                  file                        read / write
======================  ==========================  =============
``session``             ``*.mcap``                  read + write
``k4abt_csv``           ``*.csv`` or a folder        read + write
``offline_json``        ``*.json``                  read + write
``ntu_skeleton``        ``*.skeleton``              read
``bvh``                 ``*.bvh``                   read (mapped onto K4ABT, world frame)
``fused_csv``           ``*.csv`` (``skelfuse       read (world frame, one fused "camera")
                        export csv``)
``fused_json``          ``*.json`` (``skelfuse      read (world frame, one fused "camera")
                        export json``)
``sim_npz``             ``*.npz`` (``skelfuse       read (its cameras; truth and rig via
                        simulate -o x.npz``)        :func:`~.sim_npz.read_simulated_npz`)
======================  ==========================  =============

A ``.csv`` file whose header line starts ``frame,timestamp_us,`` is a fused CSV (a K4ABT CSV's is
``;``-separated ``timestamp;body_idx;...``); a ``.json`` file whose top-level ``"format"`` is
``"skelfuse-fused"`` is a fused JSON. Only the first few KiB are read to tell them apart.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputValueError
from .recording import Recording

READABLE = ("session", "k4abt_csv", "offline_json", "ntu_skeleton", "bvh", "fused_csv", "fused_json", "sim_npz")
WRITABLE = ("session", "k4abt_csv", "offline_json")
_SUFFIXES = {
    ".mcap": "session",
    ".csv": "k4abt_csv",
    ".json": "offline_json",
    ".skeleton": "ntu_skeleton",
    ".bvh": "bvh",
    ".npz": "sim_npz",
}
#: Bytes read from the start of a .csv / .json file to tell its layout.
SNIFF_BYTES = 4096


def detect_format(path: str | os.PathLike[str]) -> str:
    """The format name of ``path`` (see the module table); :class:`InputValueError` if unknown.

    By extension, except that an existing ``.csv`` / ``.json`` is sniffed (its first
    :data:`SNIFF_BYTES`) for the fused export's layout."""
    fmt = _format_by_name(path)
    p = Path(path)
    if fmt in ("k4abt_csv", "offline_json") and p.is_file():
        try:
            with open(p, "rb") as f:
                head = f.read(SNIFF_BYTES)
        except OSError:
            return fmt
        if fmt == "k4abt_csv" and _is_fused_csv(head):
            return "fused_csv"
        if fmt == "offline_json" and _is_fused_json(head):
            return "fused_json"
    return fmt


def _format_by_name(path: str | os.PathLike[str]) -> str:
    """The format ``path``'s name says (folders and suffix-less names: K4ABT CSV)."""
    p = Path(path)
    if p.is_dir() or p.suffix == "":
        return "k4abt_csv"
    fmt = _SUFFIXES.get(p.suffix.lower())
    if fmt is None:
        raise InputValueError(
            f"{p}: unknown file type {p.suffix!r} (known: {', '.join(sorted(_SUFFIXES))} or a CSV folder)"
        )
    return fmt


def _is_fused_csv(head: bytes) -> bool:
    from .fused_tables import CSV_HEADER_PREFIX

    return head.lstrip(b"\xef\xbb\xbf").startswith(CSV_HEADER_PREFIX.encode())


def _is_fused_json(head: bytes) -> bool:
    """True when the top-level ``"format"`` key among the keys fully inside ``head`` is the fused one."""
    from ..export.tabular import JSON_FORMAT

    keys = _top_level_items(head.decode("utf-8", errors="ignore").lstrip("\ufeff"))
    return keys.get("format") == JSON_FORMAT


def _top_level_items(text: str) -> dict[str, Any]:
    """The top-level ``key: value`` pairs of a JSON object that lie wholly in ``text`` (its start),
    stopping at the first value cut off (e.g. the long ``frames`` list)."""
    import json
    import re

    decoder = json.JSONDecoder()
    space = re.compile(r"\s*")

    def skip_space(at: int) -> int:
        m = space.match(text, at)
        assert m is not None  # r"\s*" matches anywhere
        return m.end()

    out: dict[str, Any] = {}
    i = skip_space(0)
    if not text.startswith("{", i):
        return out
    i += 1
    try:
        while True:
            i = skip_space(i)
            if text.startswith("}", i):
                return out
            key, i = decoder.raw_decode(text, i)
            i = skip_space(i)
            if not isinstance(key, str) or not text.startswith(":", i):
                return out
            i = skip_space(i + 1)
            value, i = decoder.raw_decode(text, i)
            out[key] = value
            i = skip_space(i)
            if not text.startswith(",", i):
                return out
            i += 1
    except (ValueError, RecursionError):
        return out


def read_recordings(path: str | os.PathLike[str]) -> dict[str, Recording]:
    """Read any supported file into ``{camera label: Recording}``."""
    from . import bvh_to_k4abt, read_k4abt_csv, read_ntu_skeleton, read_offline_json, read_session
    from .fused_tables import read_fused_csv, read_fused_json
    from .sim_npz import npz_recordings

    fmt = detect_format(path)
    label = Path(path).stem if not Path(path).is_dir() else Path(path).name
    if fmt == "session":
        session = read_session(path)
        return {str(camera_id): session.cameras[camera_id] for camera_id in session.camera_ids}
    if fmt == "k4abt_csv":
        return {label: read_k4abt_csv(path)}
    if fmt == "offline_json":
        return {label: read_offline_json(path)}
    if fmt == "ntu_skeleton":
        return {label: read_ntu_skeleton(path)}
    if fmt == "fused_csv":
        return {label: read_fused_csv(path)}
    if fmt == "fused_json":
        return {label: read_fused_json(path)}
    if fmt == "sim_npz":
        return npz_recordings(path)
    return {label: _bvh_recording(bvh_to_k4abt(path), str(path))}


def read_any(path: str | os.PathLike[str]) -> Recording:
    """The one camera's :class:`Recording` of any supported file; a session must hold one camera."""
    recordings = read_recordings(path)
    if len(recordings) != 1:
        raise InputValueError(
            f"{path}: holds {len(recordings)} cameras ({', '.join(recordings)}); use read_recordings or read_session"
        )
    return next(iter(recordings.values()))


def _bvh_recording(motion: Any, source: str) -> Recording:
    """A K4ABT motion as a recording: every joint MEDIUM, timestamps from the frame rate, world frame."""
    num_frames, num_joints, _ = motion.positions_mm.shape
    return Recording(
        timestamps_us=np.round(np.arange(num_frames) * 1e6 / motion.frame_rate_hz).astype(np.int64),
        body_ids=np.zeros(num_frames, np.int64),
        positions=motion.positions_mm,
        confidence=np.full((num_frames, num_joints), 2, np.uint8),
        metadata={
            "format": "bvh",
            "source": source,
            "rig": motion.rig,
            "frame": "y-down world, not a camera frame",
            "frame_rate_hz": motion.frame_rate_hz,
        },
    )


def write_recordings(path: str | os.PathLike[str], recordings: dict[str, Recording], *, rig: Any = None) -> None:
    """Write ``recordings`` to ``path`` in the format its name says.

    A session takes any number of cameras (labels that are integers become the camera ids, others
    are numbered 0..K-1 in order); the other formats hold one camera.
    """
    from .k4abt_csv import write_k4abt_csv
    from .offline_json import write_offline_json
    from .session_file import SessionWriter

    fmt = _format_by_name(path)  # the name decides: overwriting a fused .csv writes K4ABT CSV
    if fmt not in WRITABLE:
        raise InputValueError(f"{path}: cannot write format {fmt} (writable: {', '.join(WRITABLE)})")
    if not recordings:
        raise InputValueError(f"{path}: nothing to write")
    if fmt == "session":
        ids = _camera_ids(list(recordings))
        topology = next(iter(recordings.values())).topology
        with SessionWriter(
            path, rig=rig, topology=topology, metadata={"converted_from": [r.source for r in recordings.values()]}
        ) as writer:
            for camera_id, rec in zip(ids, recordings.values()):
                writer.write_recording(camera_id, rec)
        return
    if len(recordings) != 1:
        raise InputValueError(
            f"{path}: format {fmt} holds one camera, got {len(recordings)} ({', '.join(recordings)}); choose one with --camera"
        )
    (rec,) = recordings.values()
    if fmt == "k4abt_csv":
        target = Path(path)
        if target.is_dir() or target.suffix == "":
            target.mkdir(parents=True, exist_ok=True)
            target = target / "positions_3d.csv"
        write_k4abt_csv(rec, target)
    else:
        write_offline_json(rec, path)


def _camera_ids(labels: list[str]) -> list[int]:
    if all(label.isdigit() for label in labels) and len(set(labels)) == len(labels):
        return [int(label) for label in labels]
    return list(range(len(labels)))
