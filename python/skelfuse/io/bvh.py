"""BVH motion capture: parse, forward kinematics, and a K4ABT 32-joint skeleton for the simulator.

BVH (Biovision Hierarchy): ``HIERARCHY`` with ``ROOT``/``JOINT``/``End Site`` blocks, each with an
``OFFSET`` to its parent and (not End Sites) a ``CHANNELS`` line, then ``MOTION`` with ``Frames:``,
``Frame Time:`` and one line of channel values per frame in hierarchy order. Rotations are Euler
angles in degrees applied in the order the CHANNELS line lists them (``Zrotation Xrotation
Yrotation`` → R = Rz·Rx·Ry, column vectors). A joint with position channels uses them as its
translation instead of its OFFSET (the exporters of the clips in ``shared/data/mocap_bvh`` write
the root's absolute position there). Units are the exporter's; files are Y-up.

:func:`bvh_to_k4abt` maps a clip onto the 32 K4ABT joints (:mod:`skelfuse.io.bvh_k4abt`).

Numbers: every OFFSET and motion value must be finite and within ±:data:`MAX_BVH_VALUE`, and
``Frame Time`` within [:data:`MIN_FRAME_TIME_S`, :data:`MAX_FRAME_TIME_S`]; anything else (``nan``,
``inf``, ``1e39``, ``Frame Time: inf``, which made every timestamp INT64_MIN) raises
:class:`RecordingError` naming the line. BVH has no confidence (every joint is tracked), so no
value can be set aside as NONE: a bad number is a corrupt file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import RecordingError
from ._values import finite_within

_AXES = {"X": 0, "Y": 1, "Z": 2}
_CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
#: Suffix given to End Site pseudo-joints: ``<parent name><END_SUFFIX>``.
END_SUFFIX = "_EndSite"
#: Deepest joint nesting the reader takes (a body is about 30 levels deep; far below Python's stack).
MAX_DEPTH = 200
#: Largest |value| of an OFFSET or motion channel, file units or degrees. 1e6 is a kilometre in the
#: millimetres of the smallest unit exporters use and far beyond any capture volume in cm, inches
#: or m; angles beyond it are garbage too. It keeps every value far inside float32 after scaling.
MAX_BVH_VALUE = 1e6
#: Frame Time range, s: up to 10 kHz (the readers' highest frame rate) and down to one frame a minute.
MIN_FRAME_TIME_S = 1e-4
MAX_FRAME_TIME_S = 60.0


@dataclass
class BvhClip:
    """A parsed BVH file.

    names: joint names in hierarchy order (End Sites named ``<parent>_EndSite``); parents int[J]
    (root -1); offsets float64[J,3] (file units); channels: per joint the tuple of its channel
    names; frame_time_s; motion float64[T, C] (C = total channels), degrees and file units.
    """

    path: str
    names: list[str]
    parents: np.ndarray
    offsets: np.ndarray
    channels: list[tuple[str, ...]]
    frame_time_s: float
    motion: np.ndarray

    @property
    def num_frames(self) -> int:
        """T."""
        return int(self.motion.shape[0])

    @property
    def frame_rate_hz(self) -> float:
        """1 / frame time."""
        return 1.0 / self.frame_time_s

    def index(self, name: str) -> int:
        """Index of joint ``name``; :class:`RecordingError` if absent."""
        try:
            return self.names.index(name)
        except ValueError:
            raise RecordingError(f"{self.path}: no joint named {name!r}") from None

    def forward_kinematics(self) -> tuple[np.ndarray, np.ndarray]:
        """Global joint positions float64[T,J,3] (file units, file axes) and rotations float64[T,J,3,3]."""
        num_frames, num_joints = self.num_frames, len(self.names)
        positions = np.zeros((num_frames, num_joints, 3))
        rotations = np.zeros((num_frames, num_joints, 3, 3))
        column = 0
        for j, parent in enumerate(self.parents):
            values = self.motion[:, column : column + len(self.channels[j])]
            column += len(self.channels[j])
            local_rotation, translation = _local_transform(self.channels[j], values, self.offsets[j])
            if parent < 0:
                rotations[:, j] = local_rotation
                positions[:, j] = translation
            else:
                rotations[:, j] = rotations[:, parent] @ local_rotation
                positions[:, j] = positions[:, parent] + np.einsum("tij,tj->ti", rotations[:, parent], translation)
        return positions, rotations

    def rest_positions(self) -> np.ndarray:
        """float64[J,3]: joint positions with every rotation zero and the root at the origin."""
        positions = np.zeros((len(self.names), 3))
        for j, parent in enumerate(self.parents):
            if parent >= 0:
                positions[j] = positions[parent] + self.offsets[j]
        return positions


def _local_transform(
    channels: tuple[str, ...], values: np.ndarray, offset: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    num_frames = values.shape[0]
    rotation = np.broadcast_to(np.eye(3), (num_frames, 3, 3)).copy()
    translation = np.broadcast_to(offset, (num_frames, 3)).copy()
    for c, channel in enumerate(channels):
        axis = _AXES[channel[0]]
        if channel.endswith("position"):
            translation[:, axis] = values[:, c]
        else:
            rotation = rotation @ _axis_rotation(axis, np.radians(values[:, c]))
    return rotation, translation


def _axis_rotation(axis: int, angle_rad: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    m = np.zeros((len(angle_rad), 3, 3))
    i, k = (axis + 1) % 3, (axis + 2) % 3  # cyclic, so every axis gets a right-handed rotation
    m[:, axis, axis] = 1.0
    m[:, i, i], m[:, i, k], m[:, k, i], m[:, k, k] = c, -s, s, c
    return m


def read_bvh(path: str | os.PathLike[str]) -> BvhClip:
    """Parse a BVH file; malformed input raises :class:`RecordingError` naming the line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig", errors="strict")
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except UnicodeDecodeError as e:
        raise RecordingError(f"{path}: byte {e.start}: not UTF-8 text") from None
    return _Parser(path, text).parse()


class _Parser:
    def __init__(self, path: Path, text: str) -> None:
        self.path = path
        self.lines = text.splitlines()
        self.tokens = [(n + 1, t) for n, line in enumerate(self.lines) for t in line.split()]
        self.pos = 0
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[list[float]] = []
        self.channels: list[tuple[str, ...]] = []
        self.depth = 0

    def fail(self, message: str, line: int | None = None) -> RecordingError:
        if line is None:
            line = self.tokens[min(self.pos, len(self.tokens) - 1)][0] if self.tokens else 1
        return RecordingError(f"{self.path}:{line}: {message}")

    def next(self, what: str) -> tuple[int, str]:
        if self.pos >= len(self.tokens):
            raise self.fail(f"file ends where {what} was expected (truncated?)", len(self.lines))
        token = self.tokens[self.pos]
        self.pos += 1
        return token

    def expect(self, word: str) -> None:
        line, token = self.next(repr(word))
        if token != word:
            raise self.fail(f"expected {word!r}, got {token!r}", line)

    def number(self, what: str) -> float:
        line, token = self.next(what)
        try:
            value = float(token)
        except ValueError:
            raise self.fail(f"{what}: {token!r} is not a number", line) from None
        if not finite_within(value, MAX_BVH_VALUE):
            raise self.fail(f"{what}: expected a finite number within ±{MAX_BVH_VALUE:g}, got {token!r}", line)
        return value

    def parse(self) -> BvhClip:
        self.expect("HIERARCHY")
        self.expect("ROOT")
        self.joint(parent=-1)
        if not self.names:
            raise self.fail("no joints in HIERARCHY")
        self.expect("MOTION")
        self.expect("Frames:")
        line, token = self.next("frame count")
        if not (token.isascii() and token.isdigit()):
            raise self.fail(f"Frames: {token!r} is not a frame count", line)
        num_frames = int(token)
        self.expect("Frame")
        self.expect("Time:")
        line, token = self.next("frame time")
        frame_time = _frame_time_s(token)
        if frame_time is None:
            raise self.fail(
                f"Frame Time: expected seconds in [{MIN_FRAME_TIME_S:g}, {MAX_FRAME_TIME_S:g}] "
                f"(10 kHz to one frame a minute), got {token!r}",
                line,
            )
        motion = self.motion(num_frames)
        return BvhClip(
            str(self.path),
            self.names,
            np.asarray(self.parents, np.int64),
            np.asarray(self.offsets),
            self.channels,
            frame_time,
            motion,
        )

    def joint(self, parent: int) -> None:
        if self.depth >= MAX_DEPTH:
            raise self.fail(f"joints nested more than {MAX_DEPTH} deep (a body has about 30 levels): not a skeleton")
        self.depth += 1
        try:
            self._joint(parent)
        finally:
            self.depth -= 1

    def _joint(self, parent: int) -> None:
        line, name = self.next("joint name")
        index = len(self.names)
        if name in self.names:
            raise self.fail(f"joint name {name!r} appears twice", line)
        self.names.append(name)
        self.parents.append(parent)
        self.expect("{")
        self.expect("OFFSET")
        self.offsets.append([self.number("OFFSET x"), self.number("OFFSET y"), self.number("OFFSET z")])
        self.expect("CHANNELS")
        self.channels.append(self.channel_list())
        while True:
            line, token = self.next("JOINT, End Site or '}'")
            if token == "}":
                return
            if token == "JOINT":
                self.joint(index)
            elif token == "End":
                self.expect("Site")
                self.end_site(index)
            else:
                raise self.fail(f"expected JOINT, End Site or '}}', got {token!r}", line)

    def channel_list(self) -> tuple[str, ...]:
        line, token = self.next("channel count")
        if not (token.isascii() and token.isdigit()) or int(token) > 6:
            raise self.fail(f"CHANNELS count must be 0..6, got {token!r}", line)
        channels = []
        for _ in range(int(token)):
            line, channel = self.next("channel name")
            if channel not in _CHANNELS:
                raise self.fail(f"unknown channel {channel!r} (expected one of {', '.join(_CHANNELS)})", line)
            channels.append(channel)
        return tuple(channels)

    def end_site(self, parent: int) -> None:
        line = self.tokens[self.pos - 1][0]
        name = self.names[parent] + END_SUFFIX
        if name in self.names:
            raise self.fail(f"joint {self.names[parent]!r} has two End Sites", line)
        self.names.append(name)
        self.parents.append(parent)
        self.expect("{")
        self.expect("OFFSET")
        self.offsets.append([self.number("OFFSET x"), self.number("OFFSET y"), self.number("OFFSET z")])
        self.expect("}")
        self.channels.append(())

    def motion(self, num_frames: int) -> np.ndarray:
        num_channels = sum(len(c) for c in self.channels)
        first_line = self.tokens[self.pos][0] if self.pos < len(self.tokens) else len(self.lines) + 1
        rows = [(n + 1, ln.split()) for n, ln in enumerate(self.lines) if n + 1 >= first_line and ln.strip()]
        if len(rows) != num_frames:
            raise self.fail(
                f"Frames: says {num_frames}, the MOTION section has {len(rows)} lines (truncated?)", first_line
            )
        for i, (line, row) in enumerate(rows):
            if len(row) != num_channels:
                raise self.fail(f"motion frame {i}: expected {num_channels} channel values, got {len(row)}", line)
        try:
            motion = np.array([row for _, row in rows], dtype=np.float64).reshape(num_frames, num_channels)
        except ValueError:
            for i, (line, row) in enumerate(rows):
                for value in row:
                    try:
                        float(value)
                    except ValueError:
                        raise self.fail(f"motion frame {i}: {value!r} is not a number", line) from None
            raise
        self.check_motion_values(motion, rows)
        return motion

    def check_motion_values(self, motion: np.ndarray, rows: list[tuple[int, list[str]]]) -> None:
        bad = np.argwhere(~finite_within(motion, MAX_BVH_VALUE))
        if bad.size:
            i, c = (int(v) for v in bad[0])
            raise self.fail(
                f"motion frame {i}, channel {c + 1}: expected a finite number within ±{MAX_BVH_VALUE:g}, "
                f"got {rows[i][1][c]!r}",
                rows[i][0],
            )


def _frame_time_s(token: str) -> float | None:
    """The Frame Time in seconds, or None when it is no number or outside the allowed range."""
    try:
        value = float(token)
    except ValueError:
        return None
    return value if MIN_FRAME_TIME_S <= value <= MAX_FRAME_TIME_S else None
