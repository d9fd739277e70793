"""What live sinks share: per-person rotation state, and :func:`relay` from a fusion server.

A sink has ``send(timestamp_us, person_id, positions f32[J,3] world mm, confidence f32[J],
rotations=None)`` and ``close()``. :class:`LivePoses` turns each person's stream of fused positions
into continuous rotations (missing joints held from the last frame, one :class:`RotationSolver` per
person, body axes fixed from the person's first frame unless given).
"""

from __future__ import annotations

from typing import Any, Iterable

import numpy as np

from ..errors import ShapeError
from .rotations import BodyAxes, RotationSolver, estimate_up, rest_bones


class LivePoses:
    """Rotations frame by frame for several people: ``update(person_id, positions)`` →
    (filled positions float64[J,3], rest-relative rotations float64[J,3,3], rest bones float64[J,3]),
    or None while a person has not yet shown a frame with every joint (needed to fix the body axes
    and rest bone lengths)."""

    def __init__(self, topology: Any, axes: BodyAxes | None = None, rig: Any = None) -> None:
        self.topology = topology
        self.axes = axes
        self.rig = rig
        self._people: dict[int, dict[str, Any]] = {}

    def update(self, person_id: int, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        p = np.asarray(positions, dtype=np.float64)
        if p.shape != (len(self.topology.names), 3):
            raise ShapeError(f"expected positions of shape ({len(self.topology.names)}, 3), got {p.shape}")
        state = self._people.get(person_id)
        if state is None:
            if not np.all(np.isfinite(p)):
                return None
            state = self._start(person_id, p)
        p = self._held(state, p)
        rotations = state["solver"].solve_frame(p)
        return p, rotations, state["rest_bones"]

    def _start(self, person_id: int, p: np.ndarray) -> dict[str, Any]:
        axes = self.axes
        if axes is None:
            axes = BodyAxes.estimate(p[None], self.topology, self.rig)
            # One frame is a noisy up; snap it to an axis more readily than a session would.
            up = estimate_up(p[None], self.topology)
            axes = BodyAxes.make(up, axes.forward)
        state = {
            "solver": RotationSolver(self.topology, axes),
            "previous": None,
            "rest_bones": rest_bones(np.where(np.isfinite(p), p, np.nan)[None], self.topology, axes),
        }
        self._people[person_id] = state
        return state

    def _held(self, state: dict[str, Any], p: np.ndarray) -> np.ndarray:
        """Missing joints: the previous frame's offset from the parent (else the parent itself)."""
        parents = np.asarray(self.topology.parents)
        previous = state["previous"]
        out = p.copy()
        if np.isfinite(out).all():  # the usual tick: nothing to hold (and no per-joint loop)
            state["previous"] = out
            return out
        for j in state["solver"].order:
            if np.all(np.isfinite(out[j])):
                continue
            parent = parents[j]
            if parent < 0:
                out[j] = previous[j] if previous is not None else 0.0
            elif previous is not None:
                out[j] = out[parent] + previous[j] - previous[parent]
            else:
                out[j] = out[parent]
        state["previous"] = out
        return out


def relay(
    subscriber: Any,
    sinks: Iterable[Any],
    *,
    frames: int | None = None,
    timeout_ms: int = 1000,
    stop: Any = None,
    failures: dict[int, list] | None = None,
) -> int:
    """Feed fused frames from ``subscriber`` (``skelfuse.net.Subscriber``) to every sink until ``frames``
    frames went through or ``stop`` (a ``threading.Event``) is set; returns the frames relayed.

    A sink that fails on a frame (a skelfuse error, or the network: ``OSError``) does not stop the
    others or the next frames: with ``failures`` given, ``failures[i]`` collects sink i's errors;
    without it the error is raised.
    """
    from ..errors import SkelfuseError

    sinks = list(sinks)
    count = 0
    while (frames is None or count < frames) and not (stop is not None and stop.is_set()):
        msg = subscriber.recv(timeout_ms=timeout_ms)
        if msg is None:
            continue
        for i, sink in enumerate(sinks):
            try:
                sink.send(msg.timestamp_us, msg.person_id, msg.positions, msg.confidence)
            except (SkelfuseError, OSError) as e:
                if failures is None:
                    raise
                failures.setdefault(i, []).append(e)
        count += 1
    return count


class RelayThread:
    """Run :func:`relay` from a server's PUB ``endpoint`` to ``sinks`` on a daemon thread.

    ``start()`` connects and starts; ``stop()`` ends the loop, joins the thread, closes the sinks and
    returns a one-line summary (frames relayed, failures per sink). A sink's failures on single frames
    are counted, not fatal (:func:`relay`). What ``skelfuse serve --vmc/--lsl`` uses, so sinks run
    off the fusion loop's thread (they share the interpreter: a VMC frame costs ~0.12 ms, its
    rotations ~0.02 ms in the Rust core, ``benches/bench_export.py``).
    """

    def __init__(self, endpoint: str, sinks: Iterable[Any]) -> None:
        import threading

        self.endpoint = endpoint
        self.sinks = list(sinks)
        self.frames = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="skelfuse-sinks", daemon=True)
        self.error: BaseException | None = None
        self.failures: dict[int, list] = {}

    def _run(self) -> None:
        from ..net import Subscriber

        try:
            with Subscriber(self.endpoint) as sub:
                self.frames = relay(sub, self.sinks, timeout_ms=100, stop=self._stop, failures=self.failures)
        except Exception as e:  # reported by stop(), the thread must not die silently
            self.error = e

    def start(self) -> "RelayThread":
        self._thread.start()
        return self

    def stop(self) -> str:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for sink in self.sinks:
            sink.close()
        if self.error is not None:
            raise self.error
        parts = [f"{self.frames} fused frames relayed to {len(self.sinks)} output(s)"]
        for i, errors in sorted(self.failures.items()):
            parts.append(f"{type(self.sinks[i]).__name__}: {len(errors)} frames failed (last: {errors[-1]})")
        return "; ".join(parts)


def subscriber_endpoint(publish_endpoint: str) -> str:
    """Where a local subscriber connects to reach a PUB bound at ``publish_endpoint`` (a wildcard
    bind, ``tcp://*:P`` or ``tcp://0.0.0.0:P``, is reached on loopback)."""
    for wildcard in ("tcp://*:", "tcp://0.0.0.0:"):
        if publish_endpoint.startswith(wildcard):
            return "tcp://127.0.0.1:" + publish_endpoint[len(wildcard) :]
    return publish_endpoint


def start_outputs(
    publish_endpoint: str,
    *,
    vmc: str | None = None,
    lsl: str | None = None,
    rig: Any = None,
    topology: Any = None,
    fps: float = 30.0,
) -> RelayThread | None:
    """The outputs of ``skelfuse serve --vmc HOST:PORT --lsl NAME``: build the sinks and relay the
    server's fused frames to them from ``publish_endpoint`` on a thread; None when neither is asked."""
    sinks: list[Any] = []
    if vmc:
        from .vmc import VmcSink, parse_address

        host, port = parse_address(vmc)
        sinks.append(VmcSink(host, port, topology=topology, rig=rig))
    if lsl:
        from .lsl import LslSink

        sinks.append(LslSink(lsl, topology=topology, fps=fps, rig=rig))
    if not sinks:
        return None
    return RelayThread(subscriber_endpoint(publish_endpoint), sinks).start()
