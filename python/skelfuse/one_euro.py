"""The One-Euro filter (Casiez, Roussel, Vogel, CHI 2012) over fused skeletons, with its lag stated.

One filter for the live server (a sample per tick) and the evaluation (whole sequences): the Rust
core's ``skelfuse_core::one_euro``, which documents the method.

A first-order low-pass per coordinate whose cutoff rises with speed: ``fc = min_cutoff_hz + beta ·
|ẋ|`` (ẋ in mm/s, itself low-passed at ``derivative_cutoff_hz``). A first-order low-pass at cutoff fc
delays a signal moving at constant speed by ``τ = 1 / (2π fc)``; so the lag is large only when the
joint is nearly still (where it removes jitter and nobody sees the delay) and small when it moves.
With the defaults: τ ≈ 94 ms at rest, 24 ms at 0.25 m/s, 7 ms at 1 m/s, 2 ms at 4 m/s —
:meth:`OneEuroConfig.lag_s` gives it for any speed and :attr:`OneEuroFilter.last_lag_s` the current
worst coordinate's. A joint at rest with 5 mm (1 σ) of jitter at 30 fps comes out with about 2.4 mm.

One deliberate difference from the paper's pseudo-code: the speed is the difference of consecutive
*raw* samples (the paper differentiates against the previous filtered value, which overstates the
speed by the lag itself), so the speed in the cutoff is the joint's real speed and the lag formula
above is exact for a steady motion (checked in ``tests/test_net_parts.py``).

A NaN coordinate passes through and restarts from its next finite value; a gap longer than
``max_gap_s``, time going backwards or a sample of another shape restarts the whole filter.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from . import _core
from .errors import InputValueError, ShapeError


@dataclass(frozen=True)
class OneEuroConfig:
    """Filter parameters (per coordinate)."""

    #: Cutoff at rest (Hz). 1.7 Hz keeps K4ABT's ~5 mm standing jitter at about 2.4 mm with ~94 ms of lag.
    min_cutoff_hz: float = 1.7
    #: Cutoff increase per mm/s of speed (Hz per mm/s). 0.02 doubles the cutoff at 85 mm/s; 0.01
    #: lagged real walking motion by enough to cost 38 % MPJPE, 0.02 costs 19 %, and 0.03 would no
    #: longer halve the jitter at rest (docs/learning.md).
    beta_per_mm_s: float = 0.02
    #: Cutoff of the speed estimate (Hz); the original paper's 1 Hz.
    derivative_cutoff_hz: float = 1.0
    #: A gap longer than this restarts the filter (s), so a person coming back does not glide in.
    max_gap_s: float = 0.5

    def lag_s(self, speed_mm_s: float = 0.0) -> float:
        """Steady-state delay (s) of a coordinate moving at ``speed_mm_s`` (at rest by default)."""
        return 1.0 / (2.0 * math.pi * (self.min_cutoff_hz + self.beta_per_mm_s * abs(speed_mm_s)))


class OneEuroFilter:
    """One-Euro over samples of one shape (e.g. float32[J,3] mm), a sample per call."""

    def __init__(self, config: OneEuroConfig | None = None) -> None:
        self.config = config or OneEuroConfig()
        self._filter = _core.OneEuroFilter(**asdict(self.config))

    def __call__(self, x: np.ndarray, t_s: float) -> np.ndarray:
        """Filter sample ``x`` taken at time ``t_s`` (seconds, increasing); returns float32 like ``x``."""
        return self._filter(np.asarray(x, dtype=np.float32), float(t_s))

    def reset(self) -> None:
        """Forget the state (the next sample passes through unchanged)."""
        self._filter.reset()

    @property
    def last_lag_s(self) -> float:
        """Lag (s) of the slowest-filtered coordinate of the last sample (0 after a restart)."""
        return self._filter.last_lag_s


def one_euro(positions: np.ndarray, fps: float, config: OneEuroConfig | None = None) -> np.ndarray:
    """Filter a sequence ``positions`` float32[T, J, 3] (mm) sampled at ``fps`` → float32[T, J, 3].

    A joint that goes missing (NaN) stays NaN and restarts the filter when it comes back.
    """
    positions = np.asarray(positions)
    if positions.ndim != 3 or positions.shape[-1] != 3:
        raise ShapeError(f"positions: expected shape (T, J, 3), got {positions.shape}")
    if not fps > 0:
        raise InputValueError(f"fps: expected > 0, got {fps}")
    timestamps_s = (np.arange(len(positions)) / float(fps)).tolist()
    f = _core.OneEuroFilter(**asdict(config or OneEuroConfig()))
    return f.filter_sequence(np.ascontiguousarray(positions, np.float32), timestamps_s)
