"""skelfuse: fuse the skeletons several depth cameras track of one person into one skeleton.

Conventions (see ``docs/ARCHITECTURE.md``):

* positions are ``float32[..., J, 3]`` in **millimetres**; confidence is ``uint8[..., J]`` with the
  Body Tracking SDK's levels (0 NONE, 1 LOW, 2 MEDIUM, 3 HIGH);
* batch axes come first: ``[T, K, J, 3]`` = frames × cameras × joints × xyz;
* a camera frame is the Azure Kinect depth camera's (+x right, +y down, +z forward); transforms are
  named ``world_from_camera``.

The per-frame work runs in Rust (``skelfuse._core``); this package adds set-up, learning and glue.
Sub-packages (``skelfuse.io``, ``skelfuse.calibration``, ``skelfuse.sim``, ``skelfuse.training``,
``skelfuse.evaluation``, ``skelfuse.net``) are imported on first use.
"""

from __future__ import annotations

import importlib
from typing import Any

from . import errors
from ._core import (
    KINECT_V2_25,
    K4ABT_32,
    FusedFrame,
    Fuser,
    FusionModel,
    Topology,
    check_simd,
    cpu_features,
    denormalize,
    estimate_bone_lengths,
    mlp_features,
    normalize,
    transform_points,
)
from .errors import (
    CalibrationError,
    DeviceError,
    InputValueError,
    ModelError,
    RecordingError,
    RigError,
    ShapeError,
    RecordingWarning,
    SkelfuseError,
    SkelfuseWarning,
    TopologyError,
    WireError,
)
from .devices import devices
from .rig import Rig

__version__ = importlib.import_module("._core", __name__).__version__

# SKELFUSE_SIMD names a path this CPU lacks, or none at all: say so now, not at the first fuse().
check_simd()

_SUBPACKAGES = ("io", "calibration", "sim", "training", "evaluation", "net", "export")


def __getattr__(name: str) -> Any:
    # Sub-packages pull in OpenCV, ZeroMQ, matplotlib...: import them only when asked for.
    if name in _SUBPACKAGES:
        module = importlib.import_module(f".{name}", __name__)
        globals()[name] = module
        return module
    raise AttributeError(f"module 'skelfuse' has no attribute {name!r}")


def __dir__() -> list[str]:
    # The public surface: __all__, the sub-packages and the version; not what this file imports.
    return sorted({*__all__, *_SUBPACKAGES, "__version__"})


__all__ = [
    "K4ABT_32",
    "KINECT_V2_25",
    "Topology",
    "transform_points",
    "normalize",
    "denormalize",
    "estimate_bone_lengths",
    "mlp_features",
    "cpu_features",
    "Rig",
    "devices",
    "Fuser",
    "FusedFrame",
    "FusionModel",
    "errors",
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
