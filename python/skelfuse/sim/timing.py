"""When each camera captures, and the device timestamps it stamps (KINECT.md §4.3, §4.5).

* ``wired``: one time base. Every camera captures at the master's ticks, each subordinate's depth
  delayed by its ``depth_delay_us`` (160 µs steps by default, so the lasers interleave); the device
  clocks were zeroed together at start.
* ``unsynchronised``: each camera free-runs: its own capture phase within a frame, its own clock
  offset and a clock drift (device clocks drift by ~100 ppm against each other; SDK issue #1384
  reports 373 ms over 16 min against wall time). A tick pairs the master's frame with each camera's
  frame nearest in time, as a frame matcher would.

Device timestamps are the 90 kHz PTS converted to µs (``ticks · 100 / 9``, truncated).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputValueError

SYNC_MODES = ("wired", "unsynchronised")
#: Device clock rate: 90 kHz ticks.
PTS_HZ = 90_000
#: Spread of the per-camera clock drift (ppm, 1 sigma) and range of the clock offsets (s) when
#: unsynchronised. The offset is at least a few frames, so a camera whose first frame falls half a
#: period before the master's still has a positive device time (negative marks a dropped frame).
DRIFT_PPM_SIGMA = 100.0
CLOCK_OFFSET_S = (0.2, 30.0)
#: Device time at which the shared clock of a wired rig starts counting before the first tick (s).
WIRED_START_S = (0.2, 2.0)


def device_timestamp_us(device_time_s: np.ndarray) -> np.ndarray:
    """int64 µs of the device's 90 kHz PTS for device times in seconds."""
    ticks = np.floor(np.asarray(device_time_s) * PTS_HZ).astype(np.int64)
    return ticks * 100 // 9


def capture_schedule(t_count: int, fps: float, depth_delay_us: list[int], sync: str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, dict[str, list[float]]]:
    """(capture times float64[T,K] in simulation seconds, device timestamps int64[T,K] µs, clocks).

    Simulation time 0 is the master's first tick; the truth is sampled at ``n / fps``. ``clocks``
    holds per camera ``device_offset_us``, ``device_rate`` and ``phase_us`` with
    device time = offset + rate · (simulation time − phase) — the ground truth for clock estimation.
    """
    k_count = len(depth_delay_us)
    n = np.arange(t_count, dtype=np.float64)[:, None]
    period = 1.0 / fps
    if sync == "wired":
        capture = n * period + np.asarray(depth_delay_us, dtype=np.float64)[None, :] * 1e-6
        start = rng.uniform(*WIRED_START_S)
        clocks = _clocks(np.full(k_count, start), np.ones(k_count), np.zeros(k_count))
        return capture, device_timestamp_us(start + capture), clocks
    if sync in ("unsynchronised", "unsynchronized", "none"):
        phase = np.r_[0.0, rng.uniform(0, period, k_count - 1)]
        rate = np.r_[1.0, 1 + DRIFT_PPM_SIGMA * 1e-6 * rng.standard_normal(k_count - 1)]
        offset = rng.uniform(*CLOCK_OFFSET_S, k_count)
        frame = np.round((n * period - phase) * rate / period)
        capture = frame * period / rate + phase
        return capture, device_timestamp_us(offset + frame * period), _clocks(offset, rate, phase)
    raise InputValueError(f"sync {sync!r}: expected one of {SYNC_MODES}")


def _clocks(offset_s: np.ndarray, rate: np.ndarray, phase_s: np.ndarray) -> dict[str, list[float]]:
    return {"device_offset_us": (offset_s * 1e6).tolist(), "device_rate": rate.tolist(), "phase_us": (phase_s * 1e6).tolist()}
