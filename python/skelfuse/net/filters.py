"""The One-Euro filter (Casiez, Roussel, Vogel, CHI 2012) over fused skeletons, with its lag stated.

A first-order low-pass whose cutoff rises with speed: ``fc = min_cutoff_hz + beta · |ẋ|`` (ẋ in
mm/s, itself low-passed at ``derivative_cutoff_hz``). A first-order low-pass at cutoff fc delays a
signal moving at constant speed by ``τ = 1 / (2π fc)``; so the lag is large only when the joint is
nearly still (where it removes jitter and nobody sees the delay) and small when it moves. With the
defaults: τ ≈ 94 ms at rest, 27 ms at 0.25 m/s, 13 ms at 1 m/s, 4 ms at 4 m/s — :meth:`lag_s`
gives it for any speed and :attr:`OneEuroFilter.last_lag_s` the current worst joint's. A joint at
rest with 5 mm (1 σ) of jitter at 30 fps comes out with about 2 mm.

One deliberate difference from the paper's pseudo-code: the speed is the difference of consecutive
*raw* samples (the paper differentiates against the previous filtered value, which overstates the
speed by the lag itself), so the speed in the cutoff is the joint's real speed and the lag formula
above is exact for a steady motion (checked in ``tests/test_net_parts.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class OneEuroConfig:
    """Filter parameters (per coordinate)."""

    #: Cutoff at rest (Hz). 1.7 Hz keeps K4ABT's ~5 mm standing jitter below 1 mm without visible lag.
    min_cutoff_hz: float = 1.7
    #: Cutoff increase per mm/s of speed (Hz per mm/s). 0.01 doubles the cutoff at 0.17 m/s.
    beta_per_mm_s: float = 0.01
    #: Cutoff of the speed estimate (Hz); the original paper's 1 Hz.
    derivative_cutoff_hz: float = 1.0
    #: A gap longer than this restarts the filter (s), so a person coming back does not glide in.
    max_gap_s: float = 0.5

    def lag_s(self, speed_mm_s: float) -> float:
        """Steady-state delay (s) of a coordinate moving at ``speed_mm_s``."""
        return 1.0 / (2.0 * math.pi * (self.min_cutoff_hz + self.beta_per_mm_s * abs(speed_mm_s)))


def _alpha(cutoff_hz: np.ndarray | float, dt_s: float) -> np.ndarray | float:
    tau = 1.0 / (2.0 * np.pi * cutoff_hz)
    return 1.0 / (1.0 + tau / dt_s)


class OneEuroFilter:
    """One-Euro over an array of any shape (e.g. float32[J,3] mm); NaN entries pass through and restart."""

    def __init__(self, config: OneEuroConfig | None = None) -> None:
        self.config = config or OneEuroConfig()
        self._x: np.ndarray | None = None
        self._raw: np.ndarray | None = None
        self._dx: np.ndarray | None = None
        self._t_s: float | None = None
        self.last_lag_s = 0.0

    def reset(self) -> None:
        """Forget the state (the next sample passes through unchanged)."""
        self._x = self._raw = self._dx = self._t_s = None

    def __call__(self, x: np.ndarray, t_s: float) -> np.ndarray:
        """Filter sample ``x`` taken at time ``t_s`` (seconds, increasing); returns float32 like ``x``."""
        x = np.asarray(x, dtype=np.float64)
        if self._x is None or self._raw is None or self._dx is None or self._t_s is None or not (0.0 < t_s - self._t_s <= self.config.max_gap_s) or self._x.shape != x.shape:
            self._x, self._raw, self._dx, self._t_s, self.last_lag_s = x.copy(), x.copy(), np.zeros_like(x), t_s, 0.0
            return x.astype(np.float32)
        dt = t_s - self._t_s
        c = self.config
        # Entries that were NaN restart from the new value. The state is NaN exactly where the last
        # raw sample was (a NaN sample is passed through), so one mask serves the value and the speed.
        fresh = ~np.isfinite(self._raw)
        dx = np.where(fresh, 0.0, (x - self._raw) / dt)
        dx_hat = self._dx + _alpha(c.derivative_cutoff_hz, dt) * (dx - self._dx)
        cutoff = c.min_cutoff_hz + c.beta_per_mm_s * np.abs(dx_hat)
        x_hat = self._x + _alpha(cutoff, dt) * (x - self._x)
        x_hat = np.where(fresh | ~np.isfinite(x_hat), x, x_hat)
        self._x, self._raw, self._dx, self._t_s = x_hat, x, np.where(np.isfinite(dx_hat), dx_hat, 0.0), t_s
        # The lag 1 / (2π fc) is largest at the smallest cutoff (NaN cutoffs, of NaN samples, left out).
        slowest = np.fmin.reduce(cutoff, axis=None)
        self.last_lag_s = float(1.0 / (2 * np.pi * slowest)) if np.isfinite(slowest) else 0.0
        return x_hat.astype(np.float32)
