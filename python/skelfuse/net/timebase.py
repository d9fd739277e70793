"""Which cameras' time can be matched: the per-camera time gate of the server.

A frame's time decides which tick it joins and when ticks are decided, so a camera whose time runs
away from the others' must not reach the matcher: one frame stamped an hour ahead would otherwise
become the newest tick, and every real tick after it would be "late".

:class:`SharedTime` compares each frame's time (on the matcher's base) with the other cameras' latest
admitted frames, carried forward by the time elapsed since they arrived: a frame further than the
threshold from their median (ahead or behind) is set aside. Only admitted frames count, so a camera
that ran away cannot move the reference. The others are those heard from within ``recent_us``; when
there are none (their frames stopped, or a flood made the ingest queue drop them), the others' last
admitted frames stay the reference for ``hold_us``: a camera alone that disagrees with the time the
cameras last agreed on (a stale stream, 10 s old) is set aside instead of becoming the reference that
the real cameras would then be set aside against. A camera with no other camera admitted within
``hold_us`` (the only one running, or every camera's clock reset at once) is taken as it is.

A reference is carried forward on its camera's clock estimate (wired: device time advances at the
replay's pace, which the estimate's drift holds) when its last admitted frame fitted that estimate,
else on the server clock; so nodes replaying at twice the pace agree with each other as well as live
ones. It also says which cameras' clock estimates can map "now" onto the matcher's base
(:meth:`SharedTime.now_us`): those whose last frame was admitted and fitted their estimate, so that a
frame that reset one camera's estimate cannot move the deadline clock.

:class:`TimeGate` keeps, per camera, whether it is admitted and why not, so that the server counts
every frame set aside and logs each episode once, when it starts and when it ends.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass

from .clock import ClockEstimator


#: How long the other cameras' last admitted frames stay the reference of a camera alone (µs): longer
#: than an ingest flood drops frames for (the chaos run's last 0.2–0.4 s), short enough that a rig
#: whose cameras' clocks all reset at once is taken again after it.
HOLD_US = 1_000_000


class SharedTime:
    """Per camera, the latest admitted frame (matcher time, arrival) and whether its clock agrees.

    ``on_device_clock``: the matcher's base is the cameras' device clock (wired), so a reference is
    carried forward on its camera's clock estimate; else it is the server clock."""

    def __init__(self, clocks: list[ClockEstimator], threshold_us: float, recent_us: int, hold_us: int = HOLD_US,
                 on_device_clock: bool = True) -> None:
        self._clocks = clocks
        self.threshold_us = threshold_us
        self.recent_us = recent_us
        self.hold_us = max(hold_us, recent_us)
        self.on_device_clock = on_device_clock
        self._latest: list[tuple[int, int] | None] = [None] * len(clocks)
        self._clock_fits = [False] * len(clocks)

    def refusal(self, k: int, time_us: int, arrival_us: int) -> str | None:
        """Why camera k's frame at ``time_us`` (matcher base) is off the others' time, or None."""
        reference = self._reference(k, arrival_us)
        if reference is None:
            return None
        reference_us, count, age_us = reference
        apart_ms = (time_us - reference_us) / 1000
        if abs(apart_ms) * 1000 <= self.threshold_us:
            return None
        side = "ahead of" if apart_ms > 0 else "behind"
        whose = (f"the other cameras' (median of {count})" if age_us <= self.recent_us else
                 f"the other cameras' last agreed time (median of {count}, last heard {age_us / 1e6:.2f} s ago, carried forward)")
        return f"its time is {abs(apart_ms):.1f} ms {side} {whose}, expected within {self.threshold_us / 1000:.0f} ms"

    def _reference(self, k: int, arrival_us: int) -> tuple[float, int, int] | None:
        """The median of the other cameras' latest admitted frames carried forward to ``arrival_us``,
        how many, and the age of the newest (µs): those that arrived within ``recent_us``, else within
        ``hold_us``; None when no other camera was admitted within ``hold_us``."""
        ages_us = {j: arrival_us - latest[1] for j, latest in enumerate(self._latest) if j != k and latest is not None}
        for window_us in (self.recent_us, self.hold_us):
            inside = [j for j, age_us in ages_us.items() if 0 <= age_us <= window_us]
            if inside:
                carried = [self._carried_us(j, arrival_us) for j in inside]
                return statistics.median(carried), len(inside), min(ages_us[j] for j in inside)
        return None

    def _carried_us(self, j: int, arrival_us: int) -> int:
        """Camera j's latest admitted time, carried forward to ``arrival_us`` (server clock)."""
        time_us, then_us = self._latest[j]  # type: ignore[misc]
        clock = self._clocks[j]
        if self.on_device_clock and self._clock_fits[j] and clock.ready:
            return time_us + clock.to_device_us(arrival_us) - clock.to_device_us(then_us)
        return time_us + (arrival_us - then_us)

    def admit(self, k: int, time_us: int, device_us: int, arrival_us: int) -> None:
        """Record camera k's admitted frame."""
        self._latest[k] = (time_us, arrival_us)
        self._clock_fits[k] = abs(self._clocks[k].error_us(device_us, arrival_us)) <= self.threshold_us

    def set_aside(self, k: int) -> None:
        """Camera k's frame was set aside, after its clock estimate took it (the estimate may have
        restarted on it): that estimate maps nothing until an admitted frame fits it again."""
        self._clock_fits[k] = False

    def now_us(self, server_us: int) -> int | None:
        """``server_us`` on the device clock: the median over the cameras whose estimate fits their
        last frame, which was admitted (None before any)."""
        mapped = [c.to_device_us(server_us) for c, fits in zip(self._clocks, self._clock_fits) if fits and c.ready]
        return int(statistics.median(mapped)) if mapped else None


#: Seconds between two log lines about one camera's frames being set aside: a sender that alternates
#: good and bad timestamps starts an episode every other frame, and is logged once per this period.
LOG_EVERY_S = 10.0


@dataclass
class GateState:
    """One camera's admission: ``reason`` is None while admitted, else why its frames are set aside."""

    reason: str | None = None
    set_aside: int = 0  # frames set aside so far
    episodes: int = 0  # times it was set aside
    logged_s: float | None = None  # when an episode's start was last logged
    logged_episode: bool = False  # whether the current episode's start was logged


class TimeGate:
    """Per camera: admitted, or set aside with a reason. ``verdict(k, reason, now_s)`` records one
    frame's outcome and returns the log line to write (else None): the start of an episode (at most
    once per :data:`LOG_EVERY_S` per camera) and, for a logged one, its end."""

    def __init__(self, names: list[str]) -> None:
        self.states = [GateState() for _ in names]
        self._names = names

    def verdict(self, k: int, reason: str | None, now_s: float) -> str | None:
        state = self.states[k]
        was, state.reason = state.reason, reason
        if reason is not None:
            state.set_aside += 1
            if was is None:
                return self._started(k, state, reason, now_s)
            return None
        if was is not None and state.logged_episode:
            state.logged_episode = False
            return f"{self._names[k]}: admitted again, its time agrees again ({state.set_aside} frames set aside in all)"
        return None

    def _started(self, k: int, state: GateState, reason: str, now_s: float) -> str | None:
        state.episodes += 1
        if state.logged_s is not None and now_s - state.logged_s < LOG_EVERY_S:
            return None
        state.logged_s, state.logged_episode = now_s, True
        return f"{self._names[k]}: frames set aside ({state.episodes} times so far): {reason}"

    def admitted(self, k: int) -> bool:
        """True while camera k's frames are taken."""
        return self.states[k].reason is None
