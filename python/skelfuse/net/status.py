"""Health of a running server: per-camera rates, ages, drops and clock offsets; fused rate; latency.

:class:`ServerStats` is updated by the server loop and rendered as one status line
(:meth:`ServerStats.line`) or a JSON-able dict (:meth:`ServerStats.as_dict`, for ``--status-json``).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Latency samples kept for the percentiles (the last 30 s at 30 fps).
LATENCY_WINDOW = 900
#: Seconds over which rates are measured.
RATE_WINDOW_S = 2.0
#: Seconds without any camera frame after which the status line says so.
STALE_S = 1.0


class Rate:
    """Events per second over the last :data:`RATE_WINDOW_S` seconds."""

    def __init__(self) -> None:
        self._times: deque[float] = deque()

    def tick(self, now_s: float) -> None:
        self._times.append(now_s)

    def per_second(self, now_s: float) -> float:
        while self._times and now_s - self._times[0] > RATE_WINDOW_S:
            self._times.popleft()
        return len(self._times) / RATE_WINDOW_S


@dataclass
class CameraStats:
    """Counters of one camera (by rig id)."""

    camera_id: int
    frames: int = 0
    lost: int = 0  # sequence-number gaps: frames sent but never received
    rejected: int = 0  # timestamps not increasing (clock jumped back, duplicated frames)
    restarts: int = 0  # sequence numbers starting over: the node was restarted
    sequence_jumps: int = 0  # sequence gaps too large to be losses (the count restarted there)
    set_aside: int = 0  # frames whose time ran away from the camera's clock or the rig's (not matched)
    set_aside_reason: str | None = None  # why the last of them was set aside
    last_arrival_s: float | None = None
    last_sequence: int | None = None
    last_sequence_arrival_us: int = 0
    offset_ms: float = 0.0
    drift_ppm: float = 0.0
    clock_jumps: int = 0
    rate: Rate = field(default_factory=Rate)


class ServerStats:
    """Everything the status line shows, plus totals for tests and benchmarks."""

    def __init__(self, camera_ids: list[int]) -> None:
        self.cameras = {cid: CameraStats(cid) for cid in camera_ids}
        self.malformed = 0
        self.unknown_camera = 0
        self.auth_failed = 0
        self.ingest_dropped = 0
        self.record_errors = 0
        self.fused = 0
        self.ticks = 0
        self.deadline_ticks = 0
        self.late_ticks = 0
        self.people = 0
        self.reidentified = 0
        self.untracked_groups = 0  # groups of bodies beyond AssociationConfig.max_people: not tracked
        self.filter_lag_ms = 0.0
        self.last_fused_s: float | None = None  # server time of the last fused frame published
        self.overflowed: list[int] = [0] * len(camera_ids)
        self.late_frames: list[int] = [0] * len(camera_ids)  # per camera: came after their tick went out
        self.refused: dict[str, int] = {}  # frames refused at the door, by reason (net/door.py)
        self.fused_rate = Rate()
        self.latency_ms: deque[float] = deque(maxlen=LATENCY_WINDOW)
        self.server_ms: deque[float] = deque(maxlen=LATENCY_WINDOW)

    @staticmethod
    def _percentiles(values: deque[float]) -> tuple[float, float]:
        if not values:
            return float("nan"), float("nan")
        p50, p99 = np.percentile(np.fromiter(values, float), [50, 99])
        return float(p50), float(p99)

    def last_frame_s(self) -> float | None:
        """Server time at which the last camera frame (of any camera) arrived, or None."""
        times = [c.last_arrival_s for c in self.cameras.values() if c.last_arrival_s is not None]
        return max(times) if times else None

    def as_dict(self, now_s: float) -> dict[str, Any]:
        """A JSON-able snapshot. ``frame_age_s`` / ``fused_age_s``: seconds since the last camera
        frame arrived / since the last fused frame was published (None: none yet)."""
        lat50, lat99 = self._percentiles(self.latency_ms)
        srv50, srv99 = self._percentiles(self.server_ms)
        cams = {}
        for k, (cid, c) in enumerate(self.cameras.items()):
            cams[str(cid)] = {
                "frames": c.frames,
                "fps": c.rate.per_second(now_s),
                "age_ms": None if c.last_arrival_s is None else (now_s - c.last_arrival_s) * 1000,
                "lost": c.lost,
                "overflowed": self.overflowed[k],
                "rejected": c.rejected,
                "restarts": c.restarts,
                "sequence_jumps": c.sequence_jumps,
                "set_aside": c.set_aside,
                "set_aside_reason": c.set_aside_reason,
                "late_frames": self.late_frames[k],
                "offset_ms": c.offset_ms,
                "drift_ppm": c.drift_ppm,
                "clock_jumps": c.clock_jumps,
            }
        last_frame = self.last_frame_s()
        return {
            "cameras": cams,
            "frame_age_s": None if last_frame is None else now_s - last_frame,
            "fused_age_s": None if self.last_fused_s is None else now_s - self.last_fused_s,
            "fused": self.fused,
            "fused_fps": self.fused_rate.per_second(now_s),
            "ticks": self.ticks,
            "deadline_ticks": self.deadline_ticks,
            "late_ticks": self.late_ticks,
            "people": self.people,
            "reidentified": self.reidentified,
            "untracked_groups": self.untracked_groups,
            "latency_ms_p50": lat50,
            "latency_ms_p99": lat99,
            "server_ms_p50": srv50,
            "server_ms_p99": srv99,
            "filter_lag_ms": self.filter_lag_ms,
            "malformed": self.malformed,
            "unknown_camera": self.unknown_camera,
            "auth_failed": self.auth_failed,
            "refused": dict(self.refused),
            "ingest_dropped": self.ingest_dropped,
            "record_errors": self.record_errors,
        }

    def line(self, now_s: float) -> str:
        """One status line, e.g. ``cam0 30.0fps 12ms drop0 off+0.3ms | fused 30.0fps p50 3.1 p99 5.2ms | 1 person``."""
        d = self.as_dict(now_s)
        parts = []
        for cid, c in d["cameras"].items():
            age = "   -" if c["age_ms"] is None else f"{c['age_ms']:4.0f}ms"
            drops = c["lost"] + c["overflowed"] + c["rejected"] + c["set_aside"] + c["late_frames"]
            parts.append(f"cam{cid} {c['fps']:5.1f}fps {age} drop{drops} off{c['offset_ms']:+.1f}ms")
        bad = d["malformed"] + d["unknown_camera"] + d["auth_failed"] + sum(d["refused"].values())
        fused = (
            f"fused {d['fused_fps']:5.1f}fps latency p50 {d['latency_ms_p50']:.1f} p99 {d['latency_ms_p99']:.1f}ms "
            f"(server p99 {d['server_ms_p99']:.2f}ms, filter lag {d['filter_lag_ms']:.0f}ms)"
        )
        tail = f"{d['people']} {'person' if d['people'] == 1 else 'people'}" + (f" | refused {bad}" if bad else "")
        if d["ingest_dropped"]:
            tail += f" | queue dropped {d['ingest_dropped']}"
        if d["frame_age_s"] is None:
            tail += " | no camera frame yet"
        elif d["frame_age_s"] > STALE_S:
            tail += f" | no camera frame for {d['frame_age_s']:.1f}s"
        return " | ".join(parts + [fused, tail])
