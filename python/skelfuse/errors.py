"""The exception hierarchy of skelfuse.

Every error skelfuse raises on purpose is a :class:`SkelfuseError`. Errors about a bad shape, dtype
or value are also :class:`ValueError`, so generic code that catches ``ValueError`` keeps working.
The Rust extension raises these same classes (it imports this module), so a caller never has to
know on which side of the boundary a check was made.

Every warning skelfuse issues on purpose is a :class:`SkelfuseWarning` (a :class:`UserWarning`):
something was read or computed, but not as the user would assume (a joint set to NONE, a calibration
whose residuals say it cannot be trusted). ``warnings.simplefilter("error", SkelfuseWarning)`` turns
all of them into errors.
"""

from __future__ import annotations


class SkelfuseError(Exception):
    """Base class of every error skelfuse raises on purpose."""


class ShapeError(SkelfuseError, ValueError):
    """An array has the wrong shape, dtype or memory layout."""


class InputValueError(SkelfuseError, ValueError):
    """An input has the right shape but a value that is not allowed (NaN, inf, out of range)."""


class TopologyError(SkelfuseError, ValueError):
    """A skeleton topology is not a tree with one root, or does not match the data."""


class RigError(SkelfuseError, ValueError):
    """A rig (camera poses) is invalid, or does not match the data or the model."""


class ModelError(SkelfuseError):
    """A fusion model file is corrupt, of an unknown version, or made for another rig/topology."""


class RecordingError(SkelfuseError):
    """A recording or session file is malformed; the message names the file and the place."""


class CalibrationError(SkelfuseError):
    """Calibration could not produce a trustworthy result; the message says what to do."""


class WireError(SkelfuseError):
    """A network frame is malformed, truncated, of an unknown version or fails its checksum."""


class DeviceError(SkelfuseError):
    """A camera could not be found, opened or talked to."""


class SkelfuseWarning(UserWarning):
    """Base class of every warning skelfuse issues on purpose."""


class RecordingWarning(SkelfuseWarning):
    """A recording was read, but something in it was changed or dropped; the message names the file and the place."""


__all__ = [
    "SkelfuseError",
    "ShapeError",
    "InputValueError",
    "TopologyError",
    "RigError",
    "ModelError",
    "RecordingError",
    "CalibrationError",
    "WireError",
    "DeviceError",
    "SkelfuseWarning",
    "RecordingWarning",
]
