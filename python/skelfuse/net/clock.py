"""Per-node clock offset and drift: map a camera's device timestamps onto the server's clock.

Capture PCs without wired sync have unrelated clocks, and a device clock drifts by tens of ms per
minute against the host (Sensor-SDK #1384: 373 ms after 16 min). Every frame gives one sample
``arrival_us - device_us`` = offset + drift·t + network delay, where the delay is always >= 0 and
usually near its minimum. So the *lower envelope* of those samples is the clock relation: the
estimator keeps the minimum of each block of frames and fits a line through the block minima (least
squares over the window), which tracks offset and drift without being pulled up by delay spikes.

A clock that jumps (NTP step, device reset) shows as residuals far from the fit. A jump *backwards
in delay* (a frame arriving before the fit says it was captured) is impossible without a jump, so it
resets the estimate at once; residuals far *above* the fit must persist for ``confirm_frames`` in a
row (else they are network stalls) before the estimate resets.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass



@dataclass
class ClockConfig:
    """How the clock relation is estimated. Times in microseconds."""

    #: Frames per block whose minimum delay is one envelope point (10 = 1/3 s at 30 fps: enough for
    #: one undelayed frame per block on a quiet network).
    block_frames: int = 10
    #: Envelope points kept (30 blocks = 10 s at 30 fps: long enough to see drift, short enough to follow it).
    window_blocks: int = 30
    #: A residual further than this from the fit is a candidate clock jump (100 ms: far above LAN
    #: jitter, far below the jumps NTP steps make).
    jump_threshold_us: int = 100_000
    #: Consecutive late residuals needed to accept a forward jump (a network stall is shorter).
    confirm_frames: int = 5


class ClockEstimator:
    """Offset and drift of one node's device clock against the server's clock.

    ``update(device_us, arrival_us)`` per frame; ``to_server_us(device_us)`` maps a device timestamp
    onto the server clock (the estimate includes the minimum network delay, which is what latency
    deadlines need); ``offset_us`` and ``drift_ppm`` describe the relation; ``jumps`` counts resets.
    """

    def __init__(self, config: ClockConfig | None = None) -> None:
        self.config = config or ClockConfig()
        self._points: deque[tuple[float, float]] = deque(maxlen=self.config.window_blocks)
        self._block_min: tuple[float, float] | None = None
        self._block_count = 0
        self._late_run = 0
        self._fit: tuple[float, float, float] | None = None  # (t0_us, offset_at_t0_us, slope)
        self.jumps = 0
        self.samples = 0

    def update(self, device_us: int, arrival_us: int) -> None:
        """Add one frame: its device timestamp and the server clock when it arrived (µs)."""
        residual = float(arrival_us - device_us)
        if self._fit is not None and self._is_jump(device_us, residual):
            self._reset()
        self.samples += 1
        if self._block_min is None or residual < self._block_min[1]:
            self._block_min = (float(device_us), residual)
        self._block_count += 1
        if self._block_count >= self.config.block_frames:
            assert self._block_min is not None
            self._points.append(self._block_min)
            self._block_min, self._block_count = None, 0
            self._fit = self._fit_line()
        elif self._fit is None:
            self._fit = self._fit_line()  # a first estimate from the first frame on

    def error_us(self, device_us: int, arrival_us: int) -> float:
        """How far a frame is from the estimate (µs): > 0 late, < 0 early (0 before any estimate)."""
        return float(arrival_us - device_us) - self._predict(float(device_us)) if self._fit is not None else 0.0

    def _is_jump(self, device_us: int, residual: float) -> bool:
        error = residual - self._predict(float(device_us))
        if error < -self.config.jump_threshold_us:
            return True
        if error > self.config.jump_threshold_us:
            self._late_run += 1
            return self._late_run >= self.config.confirm_frames
        self._late_run = 0
        return False

    def _reset(self) -> None:
        self._points.clear()
        self._block_min, self._block_count, self._late_run, self._fit = None, 0, 0, None
        self.jumps += 1

    def _fit_line(self) -> tuple[float, float, float]:
        """Least-squares line through the envelope points (closed blocks + the open block's minimum)."""
        pts = list(self._points) + ([self._block_min] if self._block_min else [])
        t0 = max(p[0] for p in pts)
        dts = [p[0] - t0 for p in pts]
        ys = [p[1] for p in pts]
        n = len(pts)
        mean_t, mean_y = sum(dts) / n, sum(ys) / n
        var_t = sum((t - mean_t) ** 2 for t in dts)
        if n < 3 or var_t <= 0:
            return t0, min(ys), 0.0
        slope = sum((t - mean_t) * (y - mean_y) for t, y in zip(dts, ys)) / var_t
        intercept = mean_y - slope * mean_t
        # Lower envelope: move the line down so that no envelope point is below it.
        intercept += min(0.0, min(y - (intercept + slope * t) for t, y in zip(dts, ys)))
        return t0, intercept, slope

    def _predict(self, device_us: float) -> float:
        if self._fit is None:
            return 0.0
        t0, offset, slope = self._fit
        return offset + slope * (device_us - t0)

    @property
    def ready(self) -> bool:
        """True once a frame has been seen since the last reset."""
        return self._fit is not None

    @property
    def offset_us(self) -> float:
        """Server clock minus device clock at the newest envelope point (µs; includes the minimum delay)."""
        return self._fit[1] if self._fit is not None else 0.0

    @property
    def drift_ppm(self) -> float:
        """How fast the offset changes: µs per second of device time (ppm)."""
        return self._fit[2] * 1e6 if self._fit is not None else 0.0

    def to_server_us(self, device_us: int) -> int:
        """The server-clock time of device timestamp ``device_us`` (µs)."""
        return int(round(device_us + self._predict(float(device_us))))

    def to_device_us(self, server_us: int) -> int:
        """Inverse of :meth:`to_server_us` (µs)."""
        if self._fit is None:
            return int(server_us)
        t0, offset, slope = self._fit
        return int(round((server_us - offset + slope * t0) / (1.0 + slope)))
