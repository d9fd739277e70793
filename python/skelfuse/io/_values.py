"""Plausibility of the numbers a reader hands on: positions of tracked joints and confidence levels.

The contract (DESIGN §3, and the fuser's own check): a joint whose confidence is NONE has no position
(NaN by convention; whatever a file holds there is ignored), every other joint has a finite position
in millimetres. The readers check this where they can still say *where* a bad value is (file and
line, JSON path or byte offset); without it a NaN, an ``inf`` or a ``1e39`` (beyond float32, so inf
once stored) on a tracked joint is read without a word and fails much later in the fuser, which
no longer knows the file.
"""

from __future__ import annotations

import numpy as np

#: Largest |coordinate| of a tracked joint, mm (1 km). The Azure Kinect's depth range ends below
#: 6 m and a multi-camera rig spans a room; a value beyond this is a corrupt file, not a person.
#: It is also far inside float32 (3.4e38), so a value that passes is stored exactly as read.
MAX_COORDINATE_MM = 1e6
#: Highest K4ABT confidence level (3 HIGH, which SDK 1.x never reports).
MAX_CONFIDENCE_LEVEL = 3
#: What a reader's error says it expected of a tracked joint's position.
EXPECTED_POSITION = f"a finite position within ±{MAX_COORDINATE_MM:g} mm (only a NONE joint may lack one)"


def finite_within(values: np.ndarray, limit: float) -> np.ndarray:
    """bool[...]: each value is finite and |value| <= ``limit`` (NaN compares false: not within)."""
    with np.errstate(invalid="ignore"):
        return np.abs(np.asarray(values, dtype=np.float64)) <= limit


def implausible_tracked_joints(positions_mm: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    """bool[..., J]: joints tracked (confidence >= LOW) whose position float[..., J, 3] is not
    finite or lies beyond ±:data:`MAX_COORDINATE_MM`."""
    plausible = finite_within(positions_mm, MAX_COORDINATE_MM).all(axis=-1)
    return (np.asarray(confidence) > 0) & ~plausible


def first_index(mask: np.ndarray) -> tuple[int, ...] | None:
    """Index of the first True of ``mask`` in C order, or None when there is none."""
    hits = np.argwhere(mask)
    return tuple(int(i) for i in hits[0]) if hits.size else None


def describe_point(point: np.ndarray) -> str:
    """``(12.5, nan, 1e+39) mm``: a position as an error message shows it."""
    return "(" + ", ".join(f"{float(v):.6g}" for v in np.asarray(point, dtype=np.float64)) + ") mm"


def blank_implausible_untracked(positions_mm: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    """``positions_mm`` float64[..., J, 3] with NaN (the contract's "no position") on NONE joints whose
    position is not finite or beyond ±:data:`MAX_COORDINATE_MM`: such a value means nothing there, and
    storing a 1e39 as float32 would only make an inf (with NumPy's overflow warning)."""
    plausible = finite_within(positions_mm, MAX_COORDINATE_MM).all(axis=-1)
    blank = (np.asarray(confidence) == 0) & ~plausible
    if not blank.any():
        return positions_mm
    out = np.array(positions_mm, dtype=np.float64)
    out[blank] = np.nan
    return out
