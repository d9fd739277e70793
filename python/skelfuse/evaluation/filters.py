"""The One-Euro filter (Casiez, Roussel & Vogel 2012) over fused skeleton sequences, in NumPy.

An adaptive low-pass filter per coordinate: its cut-off rises with the speed, so slow motion is
smoothed (less jitter) and fast motion follows with little lag. At rest its lag is about
``1 / (2π min_cutoff_hz)`` seconds (≈ 0.11 s with the defaults); while moving at 1 m/s it is about
``1 / (2π (min_cutoff_hz + beta_per_mm · 1000))``. Vectorised over joints, looped over time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputValueError, ShapeError


@dataclass(frozen=True)
class OneEuro:
    """Filter settings; speeds in mm/s."""

    #: Cut-off at rest (Hz): lower = smoother and more lag.
    min_cutoff_hz: float = 1.5
    #: How fast the cut-off rises with speed (Hz per mm/s).
    beta_per_mm: float = 0.01
    #: Cut-off of the speed estimate (Hz).
    derivative_cutoff_hz: float = 1.0

    def lag_at_rest_s(self) -> float:
        return 1.0 / (2.0 * np.pi * self.min_cutoff_hz)


def smoothing(cutoff_hz: np.ndarray | float, dt_s: float) -> np.ndarray:
    """The exponential smoothing factor for a cut-off frequency and time step."""
    tau = 1.0 / (2.0 * np.pi * np.asarray(cutoff_hz))
    return 1.0 / (1.0 + tau / dt_s)


def one_euro(positions: np.ndarray, fps: float, config: OneEuro = OneEuro()) -> np.ndarray:
    """Filter ``positions`` float32[T, J, 3] (mm) sampled at ``fps`` → float32[T, J, 3].

    A joint that goes missing (NaN) stays NaN and restarts the filter when it comes back.
    """
    if positions.ndim != 3 or positions.shape[-1] != 3:
        raise ShapeError(f"positions: expected shape (T, J, 3), got {positions.shape}")
    if not fps > 0:
        raise InputValueError(f"fps: expected > 0, got {fps}")
    dt = 1.0 / fps
    x = positions.astype(np.float64)
    out = np.full_like(x, np.nan)
    prev = np.full(x.shape[1:], np.nan)
    speed = np.zeros(x.shape[1:])
    a_d = smoothing(config.derivative_cutoff_hz, dt)
    for t in range(len(x)):
        cur = x[t]
        fresh = ~np.isfinite(prev) & np.isfinite(cur)
        raw_speed = np.where(fresh, 0.0, (cur - prev) / dt)
        speed = np.where(fresh, 0.0, speed + a_d * (raw_speed - speed))
        norm = np.linalg.norm(np.nan_to_num(speed), axis=-1, keepdims=True)
        a = smoothing(config.min_cutoff_hz + config.beta_per_mm * norm, dt)
        filtered = np.where(fresh, cur, prev + a * (cur - prev))
        filtered = np.where(np.isfinite(cur), filtered, np.nan)
        out[t] = filtered
        prev = filtered
        speed = np.where(np.isfinite(cur), speed, 0.0)
    return out.astype(np.float32)
