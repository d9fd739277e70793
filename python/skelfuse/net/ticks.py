"""Ticks from live cameras: the streaming frame matcher over the cameras that are currently sending.

The matcher (:class:`skelfuse._core.StreamingMatcher`, shared with offline matching) waits for every
camera it knows, up to its deadline. A camera whose node died would then cost every later tick the
full deadline. :class:`LiveMatcher` therefore matches over the *live* cameras only: a camera silent
for ``absent_after_s`` is taken out, and put back with its next frame. Changing the set rebuilds the
matcher and moves the frames still waiting into the new one (none is lost or fused twice); so a
dead node costs the deadline on the ticks of ``absent_after_s`` only, then none. A camera the server
sets aside (its time ran away, :mod:`.timebase`) is taken out at once with :meth:`LiveMatcher.set_absent`.

Once a tick is out, its instant is decided: a frame that comes for it afterwards (a view that missed
the deadline by a fraction of a millisecond) is refused and counted (``late_frames``) instead of
forming a second, one-view tick of the same instant. "Its instant" is the tick's window, the anchor
(its earliest frame) plus the tolerance: ``decided_until_us``.
"""

from __future__ import annotations

import time
from typing import Any

from .. import _core


class LiveMatcher:
    """Match frames of the rig's cameras (indices 0..K-1) over the live ones.

    ``push(k, time_us, item)``; ``pop(now_us)`` → ``(time_us, [(k, item), ...])`` or None;
    ``update_live(now_s, last_arrival_s)`` takes silent cameras out. Times are µs on one time base.
    """

    def __init__(self, num_cameras: int, *, tolerance_us: int, deadline_us: int, max_pending: int, absent_after_s: float) -> None:
        self.num_cameras = num_cameras
        self._options = {"tolerance_us": tolerance_us, "deadline_us": deadline_us, "max_pending": max_pending}
        self.absent_after_s = absent_after_s
        self.live: list[int] = list(range(num_cameras))
        self._slot = {k: i for i, k in enumerate(self.live)}
        self._matcher = self._new(len(self.live))
        self._base_overflowed = [0] * num_cameras
        self._base_deadline_ticks = 0
        self.rebuilds = 0
        self._started_s = time.time()
        #: End of the last emitted tick's window: frames at or before it come too late.
        self.decided_until_us: int | None = None
        #: Frames per rig camera refused because their tick had gone out.
        self.late_frames = [0] * num_cameras

    def _new(self, cameras: int) -> Any:
        return _core.StreamingMatcher(cameras, **self._options)

    def push(self, k: int, time_us: int, item: Any) -> bool:
        """Add camera k's frame (a camera not live becomes live first); False (and counted in
        ``late_frames``) when its instant was decided already."""
        if k not in self._slot:
            self._set_live(sorted(self.live + [k]))  # even when late: its next frame is waited for
        if self.decided_until_us is not None and time_us <= self.decided_until_us:
            self.late_frames[k] += 1
            return False
        self._matcher.push(self._slot[k], time_us, (k, item))
        return True

    def pop(self, now_us: int | None) -> tuple[int, list[tuple[int, Any]]] | None:
        """The next decided tick: its time and the (camera, item) pairs present, or None."""
        tick = self._matcher.pop_tick(now_us=now_us)
        if tick is None:
            return None
        time_us, frames = tick
        present = [f for f in frames if f is not None]
        window_end_us = min(f[0] for f in present) + self._options["tolerance_us"]
        self.decided_until_us = window_end_us if self.decided_until_us is None else max(self.decided_until_us, window_end_us)
        return time_us, [f[1] for f in present]

    def set_absent(self, k: int) -> None:
        """Stop waiting for camera k now (its frames are set aside); its next frame puts it back.
        The last live camera stays."""
        if k in self._slot and len(self.live) > 1:
            self._set_live([j for j in self.live if j != k])

    def update_live(self, now_s: float, last_arrival_s: list[float | None]) -> None:
        """Take out cameras silent for ``absent_after_s`` (never the last live one); a camera never
        heard from counts as silent since this matcher was made (a node that was never started)."""
        silent = [k for k in self.live if now_s - (last_arrival_s[k] or self._started_s) > self.absent_after_s]
        if silent and len(silent) < len(self.live):
            self._set_live([k for k in self.live if k not in silent])

    def _set_live(self, live: list[int]) -> None:
        old, old_live = self._matcher, self.live
        self.live, self._slot = live, {k: i for i, k in enumerate(live)}
        self._matcher = self._new(len(live))
        while (tick := old.flush()) is not None:  # move waiting frames over, in time order
            for frame in tick[1]:
                if frame is not None and frame[1][0] in self._slot:
                    self._matcher.push(self._slot[frame[1][0]], frame[0], frame[1])
        self._fold_counts(old, old_live)
        self.rebuilds += 1

    def _fold_counts(self, matcher: Any, live: list[int]) -> None:
        """Keep the counts of a matcher about to be replaced."""
        counts = matcher.counts
        for slot, k in enumerate(live):
            self._base_overflowed[k] += counts["overflowed"][slot]
        self._base_deadline_ticks += counts["deadline_ticks"]

    @property
    def overflowed(self) -> list[int]:
        """Frames dropped per rig camera because its queue was full."""
        out = list(self._base_overflowed)
        for slot, c in enumerate(self._matcher.counts["overflowed"]):
            out[self.live[slot]] += c
        return out

    @property
    def deadline_ticks(self) -> int:
        """Ticks emitted by the deadline with some live camera missing."""
        return self._base_deadline_ticks + self._matcher.counts["deadline_ticks"]
