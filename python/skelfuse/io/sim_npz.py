"""Read the ``.npz`` that ``skelfuse simulate -o x.npz`` writes (:func:`skelfuse.cli.simulate.write_output`).

Arrays: ``positions`` float[T,K,J,3] (each camera's depth frame, mm), ``confidence`` uint8[T,K,J],
``timestamps_us`` int64[T,K], ``truth`` float[T,J,3] (world mm), ``body_ids`` int64[T,K],
``world_from_camera`` float[K,4,4], ``camera_ids`` int[K], ``rig_json`` and ``metadata_json`` (JSON
text). :func:`read_simulated_npz` gives the whole :class:`~skelfuse.session.Session` (truth and rig
included); :func:`npz_recordings` its cameras as ``{camera id: Recording}``.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import RecordingError
from ..session import MISSING_TIMESTAMP_US, Session
from .recording import Recording

#: The arrays :func:`write_simulated_npz` stores.
NPZ_KEYS = (
    "positions",
    "confidence",
    "timestamps_us",
    "truth",
    "body_ids",
    "world_from_camera",
    "camera_ids",
    "rig_json",
    "metadata_json",
)


def write_simulated_npz(path: str | os.PathLike[str], session: Session) -> None:
    """``session`` (simulated: with truth and a rig) as a compressed ``.npz`` of :data:`NPZ_KEYS`."""
    arrays = {
        "positions": session.positions,
        "confidence": session.confidence,
        "timestamps_us": session.timestamps_us,
        "truth": session.truth,
        "body_ids": session.body_ids,
        "world_from_camera": session.rig.world_from_camera,
        "camera_ids": np.asarray(session.rig.camera_ids),
        "rig_json": json.dumps(session.rig.to_dict()),
        "metadata_json": json.dumps(session.metadata),
    }
    np.savez_compressed(path, **arrays)


def read_simulated_npz(path: str | os.PathLike[str]) -> Session:
    """The simulated session of ``path`` (positions, confidence, timestamps, body ids, truth, rig)."""
    from .. import Rig

    path = Path(path)
    arrays = _load(path)
    try:
        rig = Rig.from_dict(json.loads(str(arrays["rig_json"])), source=f"{path}: rig_json")
        metadata = json.loads(str(arrays["metadata_json"]))
    except json.JSONDecodeError as e:
        raise RecordingError(f"{path}: rig_json/metadata_json: invalid JSON: {e.msg}") from None
    if not isinstance(metadata, dict):
        raise RecordingError(f"{path}: metadata_json: expected a JSON object")
    camera_ids = [int(i) for i in np.asarray(arrays["camera_ids"]).ravel()]
    if camera_ids != list(rig.camera_ids):
        raise RecordingError(f"{path}: camera_ids {camera_ids} differ from the rig's {list(rig.camera_ids)}")
    try:
        return Session(
            positions=arrays["positions"],
            confidence=arrays["confidence"],
            timestamps_us=arrays["timestamps_us"],
            rig=rig,
            truth=arrays["truth"],
            body_ids=arrays["body_ids"],
            metadata={**metadata, "format": "sim_npz", "file": str(path)},
        )
    except ValueError as e:
        raise RecordingError(f"{path}: {e}") from None


def npz_recordings(path: str | os.PathLike[str]) -> dict[str, Recording]:
    """``{str(camera id): Recording}`` of the simulated ``.npz`` (each in its depth frame, ticks
    where a camera had no frame left out)."""
    session = read_simulated_npz(path)
    return session_recordings(session, str(path))


def session_recordings(session: Session, source: str) -> dict[str, Recording]:
    """A matched session's cameras as recordings (one body row per present tick)."""
    out = {}
    for k, camera_id in enumerate(session.rig.camera_ids):
        present = session.timestamps_us[:, k] != MISSING_TIMESTAMP_US
        out[str(camera_id)] = Recording(
            timestamps_us=session.timestamps_us[present, k],
            body_ids=(
                np.full(int(present.sum()), -1) if session.body_ids is None else session.body_ids[present, k]
            ),
            positions=session.positions[present, k],
            confidence=session.confidence[present, k],
            orientations=None if session.orientations is None else session.orientations[present, k],
            topology=session.topology,
            metadata={"format": "sim_npz", "source": source, "camera": int(camera_id)},
        )
    return out


def _load(path: Path) -> dict[str, Any]:
    try:
        with np.load(path, allow_pickle=False) as npz:
            missing = [k for k in NPZ_KEYS if k not in npz.files]
            if missing:
                raise RecordingError(
                    f"{path}: not a skelfuse simulate .npz (missing {', '.join(missing)}; has {', '.join(npz.files)})"
                )
            return {k: npz[k] for k in NPZ_KEYS}
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as e:
        raise RecordingError(f"{path}: cannot read as .npz: {e}") from None
