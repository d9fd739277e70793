"""The Body Tracking SDK ``offline_processor`` JSON (KINECT.md §3): read and write.

The SDK writes ``{"bone_list", "frames": [{"bodies": [{"body_id", "joint_orientations" (w,x,y,z),
"joint_positions" (mm, depth frame)}], "frame_id", "num_bodies", "timestamp_usec"}], "joint_names",
"k4abt_sdk_version", "source_file"}``. **It stores no confidence levels.** On reading, every joint
gets ``fill_confidence`` (default 2 = MEDIUM, "observed": LOW joints are < 0.5 % of the real K4ABT
recordings we have, so MEDIUM is the right guess for almost every joint, and it is a guess —
``metadata["confidence"]`` says so). :func:`write_offline_json` writes the SDK layout and, unless
told not to, one extra key per body, ``"joint_confidences"`` (ignored by other readers, read back
here), so a skelfuse write → read is the identity.

Numbers the reader refuses or changes (the JSON path names the place; ``json`` keeps no lines):

* an entry of ``joint_positions`` / ``joint_orientations`` that is neither a number nor ``null``
  (``true``, ``"12"``, a list) → :class:`RecordingError`: no writer puts those there;
* a tracked joint whose position is ``Infinity``, ``-Infinity`` or beyond ±1e6 mm (``1e39`` is
  float32 inf) → :class:`RecordingError`: a position that cannot be, not a missing one;
* ``null`` (or ``NaN``) in a tracked joint's position: with stored ``joint_confidences`` the file
  contradicts itself → :class:`RecordingError`; without them (every SDK file) ``null`` is how JSON
  writes the NaN of a joint that has no position, and the confidence was our guess, so the joint
  is set to NONE with a :class:`~skelfuse.RecordingWarning` that counts them and names the first.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import RecordingError, RecordingWarning
from ._topology import joint_indices, topology_for_names
from ._values import (
    EXPECTED_POSITION,
    MAX_COORDINATE_MM,
    blank_implausible_untracked,
    describe_point,
    first_index,
    implausible_tracked_joints,
)
from .recording import Recording

#: Confidence given to every joint of a file that stores none (2 = MEDIUM, "observed").
DEFAULT_FILL_CONFIDENCE = 2
CONFIDENCE_KEY = "joint_confidences"


def read_offline_json(path: str | os.PathLike[str], *, fill_confidence: int = DEFAULT_FILL_CONFIDENCE) -> Recording:
    """Read an offline_processor JSON file into a :class:`Recording` (mm, depth-camera frame).

    Joints are put in topology order by ``joint_names`` (K4ABT 32 if absent). Confidence comes from
    ``joint_confidences`` when present (files written by skelfuse), else ``fill_confidence``.
    Structural problems raise :class:`RecordingError` naming the file and the JSON path
    (``frames[12].bodies[0].joint_positions``); syntax errors name line and column.
    """
    path = Path(path)
    if not 0 <= fill_confidence <= 3:
        raise RecordingError(f"read_offline_json: fill_confidence must be a level 0..3, got {fill_confidence}")
    doc = _load(path)
    names = doc.get("joint_names")
    if names is None:
        from .. import K4ABT_32

        topology, order = K4ABT_32, np.arange(len(K4ABT_32.names))
    else:
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise RecordingError(f"{path}: joint_names must be a list of strings")
        topology = topology_for_names(names, f"{path}: joint_names")
        order = np.asarray(joint_indices(names, topology, f"{path}: joint_names"))
        if len(names) != len(topology.names) or len(set(order.tolist())) != len(names):
            raise RecordingError(
                f"{path}: joint_names has {len(names)} names, topology {topology.name} needs each of its {len(topology.names)} once"
            )
    frames = doc.get("frames")
    if not isinstance(frames, list):
        raise RecordingError(f"{path}: 'frames' must be a list, got {type(frames).__name__}")
    rows = _Rows(len(order))
    stored_confidence = None
    previous_ts = None
    for i, frame in enumerate(frames):
        where = f"{path}: frames[{i}]"
        ts = _int_field(frame, "timestamp_usec", where)
        if previous_ts is not None and ts <= previous_ts:
            raise RecordingError(f"{where}.timestamp_usec: {ts} is not after the previous frame's {previous_ts}")
        previous_ts = ts
        bodies = frame.get("bodies")
        if not isinstance(bodies, list):
            raise RecordingError(f"{where}.bodies: expected a list, got {type(bodies).__name__}")
        if "num_bodies" in frame and _int_field(frame, "num_bodies", where) != len(bodies):
            raise RecordingError(f"{where}: num_bodies is {frame['num_bodies']} but 'bodies' has {len(bodies)}")
        if not bodies:
            rows.empty.append(ts)
        for b, body in enumerate(bodies):
            has_conf = rows.add(ts, body, f"{where}.bodies[{b}]", fill_confidence)
            if stored_confidence is None:
                stored_confidence = has_conf
            elif stored_confidence != has_conf:
                raise RecordingError(f"{where}.bodies[{b}]: {CONFIDENCE_KEY} present in some bodies but not in others")
    _warn_joints_set_to_none(rows.set_to_none, path)
    inverse = np.argsort(order)  # file column -> topology joint
    recording = rows.build(topology, inverse)
    recording.metadata.update(
        {
            "format": "offline_json",
            "source": str(path),
            "k4abt_sdk_version": doc.get("k4abt_sdk_version"),
            "source_file": doc.get("source_file"),
            "confidence": "stored" if stored_confidence else f"not stored by the SDK: filled with {fill_confidence}",
        }
    )
    return recording


def _load(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise RecordingError(f"{path}: cannot read as UTF-8 text: {e}") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise RecordingError(f"{path}:{e.lineno}:{e.colno}: invalid JSON: {e.msg}") from None
    except RecursionError:
        raise RecordingError(f"{path}: JSON nested too deeply") from None
    if not isinstance(doc, dict):
        raise RecordingError(f"{path}: expected a JSON object at the top, got {type(doc).__name__}")
    return doc


def _warn_joints_set_to_none(places: list[str], path: Path) -> None:
    if places:
        warnings.warn(
            f"{path}: {len(places)} joint(s) have a null position and no stored confidence: set to NONE "
            f"(first: {places[0]})",
            RecordingWarning,
            stacklevel=3,
        )


def _int_field(obj: Any, key: str, where: str) -> int:
    if not isinstance(obj, dict):
        raise RecordingError(f"{where}: expected an object, got {type(obj).__name__}")
    value = obj.get(key)
    if isinstance(value, bool) or not isinstance(value, int):
        raise RecordingError(f"{where}.{key}: expected an integer, got {value!r}")
    if not -(2**63) <= value < 2**63:
        raise RecordingError(f"{where}.{key}: {value} does not fit a 64-bit integer (microseconds)")
    return value


class _Rows:
    """Accumulates bodies; arrays are made once at the end."""

    def __init__(self, num_joints: int) -> None:
        self.num_joints = num_joints
        self.timestamps: list[int] = []
        self.ids: list[int] = []
        self.positions: list[Any] = []
        self.orientations: list[Any] = []
        self.confidence: list[Any] = []
        self.empty: list[int] = []
        #: JSON paths of joints whose null position made them NONE (file without confidences).
        self.set_to_none: list[str] = []

    def add(self, ts: int, body: Any, where: str, fill: int) -> bool:
        body_id = _int_field(body, "body_id", where)
        positions = self._array(body, "joint_positions", 3, where)
        self.orientations.append(self._array(body, "joint_orientations", 4, where))
        has_conf = CONFIDENCE_KEY in body
        if has_conf:
            conf = self._array(body, CONFIDENCE_KEY, 0, where)
            if not np.all(np.isin(conf, (0, 1, 2, 3))):
                raise RecordingError(f"{where}.{CONFIDENCE_KEY}: values must be levels 0..3")
        else:
            conf = self._filled_confidence(positions, fill, where)
        _check_tracked_positions(positions, conf, f"{where}.joint_positions")
        self.positions.append(blank_implausible_untracked(positions, conf))
        self.confidence.append(conf)
        self.timestamps.append(ts)
        self.ids.append(body_id)
        return has_conf

    def _filled_confidence(self, positions_mm: np.ndarray, fill: int, where: str) -> np.ndarray:
        """``fill`` for every joint, NONE for those whose position is null (NaN)."""
        conf = np.full(self.num_joints, fill)
        missing = np.isnan(positions_mm).any(axis=1)
        if fill > 0 and missing.any():
            conf[missing] = 0
            self.set_to_none += [f"{where}.joint_positions[{j}]" for j in np.flatnonzero(missing)]
        return conf

    def _array(self, body: dict[str, Any], key: str, width: int, where: str) -> np.ndarray:
        value = body.get(key)
        shape = (self.num_joints, width) if width else (self.num_joints,)
        try:
            array = np.array(value, dtype=np.float64) if value is not None else None
        except (TypeError, ValueError, OverflowError):
            array = None
        if array is None or array.shape != shape:
            got = "missing" if value is None else f"shape {getattr(array, 'shape', '?')}"
            raise RecordingError(f"{where}.{key}: expected {shape[0]} entries of {width or 1} numbers, got {got}")
        _check_entry_types(value if width else [value], f"{where}.{key}")
        return array

    def build(self, topology: Any, inverse: np.ndarray) -> Recording:
        j = self.num_joints

        def stack(items: list[Any], shape: tuple[int, ...]) -> np.ndarray:
            return np.stack(items)[:, inverse] if items else np.zeros((0, *shape))

        return Recording(
            timestamps_us=np.asarray(self.timestamps, np.int64),
            body_ids=np.asarray(self.ids, np.int64),
            positions=stack(self.positions, (j, 3)),
            confidence=stack(self.confidence, (j,)),
            orientations=stack(self.orientations, (j, 4)),
            topology=topology,
            empty_timestamps_us=np.asarray(self.empty, np.int64),
        )


def _check_entry_types(rows: list[Any], where: str) -> None:
    """:class:`RecordingError` at the first entry that is not a number or null (``true``, ``"12"``).

    NumPy would read ``true`` as 1.0 and ``"12"`` as 12.0: a JSON writer never puts those in a
    number array, so they are a corrupt (or hand-edited) file, not data."""
    for i, row in enumerate(rows):
        for c, v in enumerate(row):
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
                raise RecordingError(f"{where}[{i}][{c}]: expected a number or null, got {json.dumps(v)[:40]}")


def _check_tracked_positions(positions_mm: np.ndarray, confidence: np.ndarray, where: str) -> None:
    """:class:`RecordingError` at the first tracked joint whose position float64[J,3] is implausible."""
    bad = first_index(implausible_tracked_joints(positions_mm, confidence))
    if bad is None:
        return
    (j,) = bad
    point = positions_mm[j]
    if np.isnan(point).any():
        got = f"null in {describe_point(point)} with stored confidence {int(confidence[j])}"
    else:
        got = f"{describe_point(point)} (beyond ±{MAX_COORDINATE_MM:g} mm, or infinite)"
    raise RecordingError(f"{where}[{j}]: expected {EXPECTED_POSITION}, got {got}")


def write_offline_json(
    recording: Recording,
    path: str | os.PathLike[str],
    *,
    include_confidence: bool = True,
    sdk_version: str = "skelfuse",
    source_file: str | None = None,
) -> None:
    """Write ``recording`` in the offline_processor layout (4-space indent, keys sorted as the SDK's
    nlohmann::json writes them). ``frame_id`` counts the frames written. NaN coordinates become
    ``null`` (JSON has no NaN) and read back as NaN. Orientations missing from the recording are
    written as the identity quaternion (1, 0, 0, 0). ``bone_list`` is the topology's (parent,
    child) bones; the SDK sample's list differs for the face and the spine order (KINECT.md §1.1),
    and no reader uses it."""
    names = list(recording.topology.names)
    all_ts = recording.all_frame_timestamps_us()
    starts = {int(t): i for i, t in reversed(list(enumerate(recording.timestamps_us.tolist())))}
    frames = []
    for frame_id, ts in enumerate(all_ts.tolist()):
        bodies = []
        row = starts.get(ts)
        while row is not None and row < recording.num_rows and recording.timestamps_us[row] == ts:
            bodies.append(_body_doc(recording, row, include_confidence))
            row += 1
        frames.append({"bodies": bodies, "frame_id": frame_id, "num_bodies": len(bodies), "timestamp_usec": ts})
    doc = {
        "bone_list": [[names[int(p)], names[int(c)]] for p, c in recording.topology.bones],
        "frames": frames,
        "joint_names": names,
        "k4abt_sdk_version": sdk_version,
        "source_file": source_file if source_file is not None else str(recording.metadata.get("source", "")),
    }
    Path(path).write_text(json.dumps(doc, indent=4, sort_keys=True, allow_nan=False))


def _body_doc(recording: Recording, row: int, include_confidence: bool) -> dict[str, Any]:
    quats = (
        recording.orientations[row]
        if recording.orientations is not None
        else np.tile([1.0, 0, 0, 0], (len(recording.topology.names), 1))
    )
    doc: dict[str, Any] = {
        "body_id": int(recording.body_ids[row]),
        "joint_orientations": _finite_lists(quats),
        "joint_positions": _finite_lists(recording.positions[row]),
    }
    if include_confidence:
        doc[CONFIDENCE_KEY] = recording.confidence[row].astype(int).tolist()
    return doc


def _finite_lists(values: np.ndarray) -> list[list[float | None]]:
    # float32 -> Python float is exact, so the JSON text round-trips to the same float32.
    return [[None if math.isnan(v) else v for v in row] for row in values.astype(np.float64).tolist()]
