"""The simulator: multi-camera Azure Kinect body-tracking streams with ground truth.

``simulate(rig="paper3", motion="walk", seconds=10.0, fps=30, seed=0, sync="wired")`` returns a
:class:`skelfuse.session.Session` exactly shaped like a real matched recording (per-camera skeletons in
the cameras' depth frames, K4ABT confidence levels, device timestamps) plus the truth in the world
frame (y down, floor at y = 0, millimetres). ``make_rig(name)`` builds the named rigs; the observation
model (:mod:`.tracker`) is fitted to the real dual recording by :func:`skelfuse.sim.fit.fit_to_recording`.
See ``docs/simulator.md``.
"""

from __future__ import annotations

import importlib
import importlib.util

from .cameras import DEPTH_MODES, FLOOR_Y_MM, DepthMode, make_rig
from .motion import motion_names
from .pipeline import simulate
from .tracker import TrackerModel

__all__ = ["simulate", "make_rig", "motion_names", "TrackerModel", "DepthMode", "DEPTH_MODES", "FLOOR_Y_MM"]

# sim/chessboard.py belongs to the calibration work (rendered chessboard images, OpenCV); it is
# imported on first use, and only if it exists.
_HAS_CHESSBOARD = importlib.util.find_spec(f"{__name__}.chessboard") is not None
if _HAS_CHESSBOARD:
    __all__.append("chessboard")


def __getattr__(name: str):
    if name == "chessboard" and _HAS_CHESSBOARD:
        return importlib.import_module(f"{__name__}.chessboard")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
