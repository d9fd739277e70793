"""NTU RGB+D ``.skeleton`` files (Kinect v2, 25 joints; KINECT.md §2.2) → our mm and K4A axes.

The text layout: frame count; per frame a body count; per body a 10-value info line (bodyID,
clipedEdges, hand confidences/states, isRestricted, leanX, leanY, trackingState), the joint count
(25), and one line per joint: ``x y z depthX depthY colorX colorY qw qx qy qz trackingState``.

Kinect v2 camera space is x to the sensor's left, y up, z forward, metres. Our camera frame (K4A
depth convention) is x right, y down, z forward, mm: ``p = (-1000 x, -1000 y, 1000 z)``, a 180°
rotation about z, and orientations get the same rotation on the left: ``q' = q_z(180°) ⊗ q``
(KINECT.md §1.5). The sensors' origins differ by a few cm, which this does not model. Tracking
state maps onto confidence: NotTracked 0 → NONE, Inferred 1 → LOW, Tracked 2 → MEDIUM. The pixel
coordinates are dropped. NTU has no timestamps: frames are placed at ``frame_rate_hz`` (30).

A tracked joint (Inferred or Tracked) whose x, y or z is ``nan``, ``inf`` or beyond ±1 km raises
:class:`RecordingError` naming the line: Kinect v2 reports a position for every joint it tracks, so
such a value is a corrupt file, not a joint to guess away. NotTracked joints may hold anything.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import InputValueError, RecordingError
from ._values import (
    EXPECTED_POSITION,
    blank_implausible_untracked,
    describe_point,
    first_index,
    implausible_tracked_joints,
)
from .recording import Recording

NTU_FRAME_RATE_HZ = 30.0
BODY_INFO_FIELDS = 10
JOINT_FIELDS = 12
_UINT64 = 2**64


class _Lines:
    """Numbered non-empty lines of a text file, consumed front to back."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            text = path.read_text(encoding="ascii")
        except FileNotFoundError:
            raise RecordingError(f"{path}: no such file") from None
        except UnicodeDecodeError as e:
            raise RecordingError(f"{path}: byte {e.start}: not an ASCII .skeleton file") from None
        self.lines = [(n + 1, ln.split()) for n, ln in enumerate(text.splitlines()) if ln.strip()]
        self.next = 0

    def take(self, fields: int, what: str) -> tuple[int, list[str]]:
        if self.next >= len(self.lines):
            raise RecordingError(f"{self.path}: file ends where {what} was expected (truncated?)")
        number, tokens = self.lines[self.next]
        self.next += 1
        if len(tokens) != fields:
            raise RecordingError(f"{self.path}:{number}: {what}: expected {fields} values, got {len(tokens)}")
        return number, tokens

    def integer(self, what: str) -> int:
        number, (token,) = self.take(1, what)
        try:
            return int(token)
        except ValueError:
            raise RecordingError(f"{self.path}:{number}: {what}: {token!r} is not an integer") from None


def read_ntu_skeleton(path: str | os.PathLike[str], *, frame_rate_hz: float = NTU_FRAME_RATE_HZ) -> Recording:
    """Read an NTU RGB+D ``.skeleton`` file into a :class:`Recording` of topology ``KINECT_V2_25``."""
    from .. import KINECT_V2_25

    if isinstance(frame_rate_hz, bool) or not isinstance(frame_rate_hz, (int, float)) or not 0 < frame_rate_hz <= 10_000:
        raise InputValueError(f"frame_rate_hz: expected a frame rate in (0, 10000] Hz, got {frame_rate_hz!r}")
    path = Path(path)
    lines = _Lines(path)
    num_joints = len(KINECT_V2_25.names)
    num_frames = lines.integer("frame count")
    if num_frames < 0:
        raise RecordingError(f"{path}:1: negative frame count {num_frames}")
    period_us = 1e6 / frame_rate_hz
    timestamps, ids, joints, empty, joint_lines = [], [], [], [], []
    for frame in range(num_frames):
        ts = int(round(frame * period_us))
        num_bodies = lines.integer(f"body count of frame {frame}")
        if num_bodies < 0:
            raise RecordingError(f"{path}: frame {frame}: negative body count {num_bodies}")
        if num_bodies == 0:
            empty.append(ts)
        for body in range(num_bodies):
            where = f"frame {frame} body {body}"
            number, info = lines.take(BODY_INFO_FIELDS, f"{where} info line")
            ids.append(_body_id(info[0], path, number))
            count = lines.integer(f"{where} joint count")
            if count != num_joints:
                raise RecordingError(
                    f"{path}:{lines.lines[lines.next - 1][0]}: {where}: {count} joints, Kinect v2 has {num_joints}"
                )
            rows = [lines.take(JOINT_FIELDS, f"{where} joint {j}") for j in range(num_joints)]
            joints.append(_numbers(rows, path))
            joint_lines.append([number for number, _ in rows])
            timestamps.append(ts)
    if lines.next != len(lines.lines):
        raise RecordingError(
            f"{path}:{lines.lines[lines.next][0]}: unexpected data after the {num_frames} frames the header announced"
        )
    table = np.stack(joints) if joints else np.zeros((0, num_joints, JOINT_FIELDS))
    lines_of_joints = np.asarray(joint_lines, np.int64).reshape(-1, num_joints)
    return _recording(table, lines_of_joints, timestamps, ids, empty, path, frame_rate_hz)


def _body_id(token: str, path: Path, number: int) -> int:
    try:
        value = int(token)
    except ValueError:
        raise RecordingError(f"{path}:{number}: bodyID {token!r} is not an integer") from None
    if not -(2**63) <= value < _UINT64:
        raise RecordingError(f"{path}:{number}: bodyID {value} does not fit 64 bits")
    return value - _UINT64 if value >= 2**63 else value  # Kinect ids are uint64: keep the bits


def _numbers(rows: list[tuple[int, list[str]]], path: Path) -> np.ndarray:
    try:
        return np.array([tokens for _, tokens in rows], dtype=np.float64)
    except ValueError:
        for number, tokens in rows:
            for t in tokens:
                try:
                    float(t)
                except ValueError:
                    raise RecordingError(f"{path}:{number}: {t!r} is not a number") from None
        raise


def _check_tracked_positions(table: np.ndarray, joint_lines: np.ndarray, path: Path) -> None:
    """:class:`RecordingError` at the line of the first tracked joint whose x y z (m) is implausible."""
    positions_mm = table[..., 0:3] * 1000.0
    bad = first_index(implausible_tracked_joints(positions_mm, table[..., 11]))
    if bad is None:
        return
    n, j = bad
    raise RecordingError(
        f"{path}:{joint_lines[n, j]}: joint {j} (trackingState {int(table[n, j, 11])}): position "
        f"{describe_point(positions_mm[n, j])} (x y z in m × 1000): expected {EXPECTED_POSITION}"
    )


def _recording(
    table: np.ndarray,
    joint_lines: np.ndarray,
    timestamps: list[int],
    ids: list[int],
    empty: list[int],
    path: Path,
    rate: float,
) -> Recording:
    from .. import KINECT_V2_25

    xyz_m = table[..., 0:3]
    positions = xyz_m * np.array([-1000.0, -1000.0, 1000.0])
    w, x, y, z = (table[..., 7 + i] for i in range(4))
    orientations = np.stack([-z, -y, x, w], axis=-1)  # q_z(180°) ⊗ (w, x, y, z)
    state = table[..., 11]
    if not np.all(np.isin(state, (0, 1, 2))):
        raise RecordingError(
            f"{path}: joint trackingState must be 0, 1 or 2, found {sorted(set(np.unique(state)) - {0, 1, 2})}"
        )
    _check_tracked_positions(table, joint_lines, path)
    return Recording(
        timestamps_us=np.asarray(timestamps, np.int64),
        body_ids=np.asarray(ids, np.int64),
        positions=blank_implausible_untracked(positions, state),
        confidence=state.astype(np.uint8),
        orientations=orientations,
        topology=KINECT_V2_25,
        metadata={
            "format": "ntu_skeleton",
            "source": str(path),
            "frame_rate_hz": rate,
            "axes": "converted from Kinect v2 (x left, y up, m)",
        },
        empty_timestamps_us=np.asarray(empty, np.int64),
    )
