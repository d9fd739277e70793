"""Which cameras' time can be matched: the per-camera time gate of the server.

A frame's time decides which tick it joins and when ticks are decided, so a camera whose time runs
away from the others' must not reach the matcher: one frame stamped an hour ahead would otherwise
become the newest tick, and every real tick after it would be "late".

:class:`SharedTime` compares each frame's time (on the matcher's base) with the other cameras' latest
admitted frames, carried forward by the server time elapsed since they arrived: a frame further than
the threshold from their median (ahead or behind) is set aside. Only admitted frames count, so a
camera that ran away cannot move the reference; a camera alone (no other camera heard from within
``recent_us``) is admitted. It does not depend on the replay speed: nodes replaying at twice the pace
agree with each other as well as live ones. It also says which cameras' clock estimates can map
"now" onto the matcher's base (:meth:`SharedTime.now_us`): those whose last admitted frame fitted
their estimate, so that a frame that reset one camera's estimate cannot move the deadline clock.

:class:`TimeGate` keeps, per camera, whether it is admitted and why not, so that the server counts
every frame set aside and logs each episode once, when it starts and when it ends.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass

from .clock import ClockEstimator


class SharedTime:
    """Per camera, the latest admitted frame (matcher time, arrival) and whether its clock agrees."""

    def __init__(self, clocks: list[ClockEstimator], threshold_us: float, recent_us: int) -> None:
        self._clocks = clocks
        self.threshold_us = threshold_us
        self.recent_us = recent_us
        self._latest: list[tuple[int, int] | None] = [None] * len(clocks)
        self._clock_fits = [False] * len(clocks)

    def refusal(self, k: int, time_us: int, arrival_us: int) -> str | None:
        """Why camera k's frame at ``time_us`` (matcher base) is off the others' time, or None."""
        others = [t + (arrival_us - a) for j, latest in enumerate(self._latest) if j != k and latest is not None
                  for t, a in [latest] if 0 <= arrival_us - a <= self.recent_us]
        if not others:
            return None
        apart_ms = (time_us - statistics.median(others)) / 1000
        if abs(apart_ms) * 1000 <= self.threshold_us:
            return None
        side = "ahead of" if apart_ms > 0 else "behind"
        return (f"its time is {abs(apart_ms):.1f} ms {side} the other cameras' (median of {len(others)}), "
                f"expected within {self.threshold_us / 1000:.0f} ms")

    def admit(self, k: int, time_us: int, device_us: int, arrival_us: int) -> None:
        """Record camera k's admitted frame."""
        self._latest[k] = (time_us, arrival_us)
        self._clock_fits[k] = abs(self._clocks[k].error_us(device_us, arrival_us)) <= self.threshold_us

    def now_us(self, server_us: int) -> int | None:
        """``server_us`` on the device clock: the median over the cameras whose estimate fits their
        last admitted frame (None before any)."""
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
