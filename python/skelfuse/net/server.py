"""The fusion server: PULL camera frames, match them in time, fuse each person, PUBlish.

The loop, step by step (one :meth:`FusionServer.step` per wake-up):

1. **ingest** (own thread): receive from the PULL socket into a bounded queue; when it is full the
   oldest frame is dropped and counted, so memory stays bounded however fast frames come;
2. **accept**: check the token tag, decode and validate in Rust (malformed: counted, dropped), refuse
   cameras not in the rig and timestamps the pipeline cannot compute with (:mod:`.door`), count
   sequence gaps (a jump beyond what the time since the last frame allows restarts the count),
   update the node's clock estimate, set aside the frames of a camera whose time ran away from its
   clock or (wired) from the rig's shared clock (:mod:`.timebase`), and push the frame into the
   streaming frame matcher (:class:`skelfuse._core.StreamingMatcher`) on the common
   time base — the rig's device clock for wired sync, the server clock (through each node's
   offset/drift estimate) otherwise; record the raw frame;
3. **match**: pop every tick that is complete, or whose latency deadline (default one frame period)
   has passed on the server clock: a stalled or dead node delays fusion by at most the deadline,
   and once silent for ``absent_after_s`` it is not waited for at all (:mod:`.ticks`);
4. **fuse**: associate bodies across views into people, fuse each person with its own fuser
   (views it lacks are NONE rows), filter (One-Euro), publish and record. Fused frames go out in
   time order: a tick made of frames that arrived after a later tick was fused (a node lagging by
   more than the deadline) is counted (``late_ticks``) and not fused.
"""

from __future__ import annotations

import json
import logging
import math
import os
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zmq

from .. import _core
from ..errors import InputValueError, WireError
from ..one_euro import OneEuroConfig, OneEuroFilter
from . import auth, door
from .association import AssociationConfig, Bodies, PersonTracker
from .clock import ClockConfig, ClockEstimator
from .published import TOPIC, FusedMessage, encode_fused
from .recorder import Recorder
from .status import ServerStats
from .ticks import LiveMatcher
from .timebase import SharedTime, TimeGate

log = logging.getLogger(__name__)

#: A sequence gap counts as lost frames only up to what the camera could have sent since its last
#: frame arrived, at twice the nominal rate, plus one second of frames; a larger jump (a spoofed or
#: corrupted sequence number) restarts the count and is counted as a ``sequence_jump``.
SEQUENCE_RATE_MARGIN = 2.0
SEQUENCE_SLACK_S = 1.0


@dataclass
class ServerConfig:
    """How the server runs. Times in microseconds unless named otherwise."""

    #: Nominal camera rate (fps); sets the default deadline.
    fps: float = 30.0
    #: ``wired``: cameras share a device time base (daisy chain); ``unsynchronised``: per-node clocks.
    sync: str = "wired"
    #: Emit a tick with the views that arrived once its anchor is this old (default one frame period).
    deadline_us: int | None = None
    #: Largest spread within one tick (default 2 ms wired, a third of a frame period unsynchronised,
    #: where offset estimates carry network jitter).
    tolerance_us: int | None = None
    #: Fusion method name or a FusionModel.
    method: Any = "robust"
    #: The joints' topology (a :class:`~skelfuse.Topology`; None = K4ABT 32). Frames with another
    #: joint count are refused as malformed.
    topology: Any = None
    #: Frames buffered between the socket and the loop (drop-oldest beyond it). 2 s at 8 × 30 fps.
    queue_frames: int = 512
    #: Frames per camera the matcher holds before dropping the oldest (a stalled camera's backlog).
    max_pending: int = 64
    #: A camera silent this long (s) is no longer waited for (see :mod:`.ticks`); 0.1 s = 3 frames at 30 fps.
    absent_after_s: float = 0.1
    #: Shared token (bytes) required from capture nodes, or None.
    token: bytes | None = None
    #: Directory of CURVE keys for the ingest socket (see :mod:`.curve`), or None.
    curve_keys: str | None = None
    #: Session file to record raw frames and the fused output to, or None.
    record: str | None = None
    filter: OneEuroConfig | None = field(default_factory=OneEuroConfig)
    association: AssociationConfig = field(default_factory=AssociationConfig)
    clock: ClockConfig = field(default_factory=ClockConfig)
    #: Longest sleep between wake-ups when nothing arrives (s): bounds how late a deadline tick is.
    idle_wait_s: float = 0.001

    def resolved(self) -> "ServerConfig":
        """A copy with the defaults that depend on ``fps`` and ``sync`` filled in (and checked)."""
        if self.sync not in ("wired", "unsynchronised"):
            raise InputValueError(f"sync: expected 'wired' or 'unsynchronised', got {self.sync!r}")
        if not 1 <= self.fps <= 240:
            raise InputValueError(f"fps: expected 1..240, got {self.fps}")
        period_us = int(round(1e6 / self.fps))
        tolerance = self.tolerance_us if self.tolerance_us is not None else (2_000 if self.sync == "wired" else period_us // 3)
        deadline = self.deadline_us if self.deadline_us is not None else period_us
        if deadline < tolerance:
            raise InputValueError(f"deadline ({deadline} us) must be at least the tolerance ({tolerance} us)")
        from dataclasses import replace

        return replace(self, tolerance_us=tolerance, deadline_us=deadline)


#: Views a person's first fused frame must have (fewer when fewer cameras are live) for the fuser's
#: history to start from it (see FusionServer._settle), and how long to wait for them at most (s):
#: a rig whose other nodes never start settles on what it has.
SETTLE_VIEWS = 3
SETTLE_TIMEOUT_S = 2.0
def now_us() -> int:
    """Server clock: Unix time in µs."""
    return time.time_ns() // 1000


class _Ingest(threading.Thread):
    """Receive messages into a bounded deque (drop-oldest, counted)."""

    def __init__(self, socket: zmq.Socket, maxlen: int, wake: threading.Event) -> None:
        super().__init__(name="skelfuse-ingest", daemon=True)
        self.socket, self.wake = socket, wake
        self.queue: deque[tuple[list[bytes], int]] = deque()
        self.maxlen = maxlen
        self.dropped = 0
        self.lock = threading.Lock()
        self.stop = threading.Event()

    def run(self) -> None:
        poller = zmq.Poller()
        poller.register(self.socket, zmq.POLLIN)
        while not self.stop.is_set():
            if not poller.poll(50):
                continue
            while True:
                try:
                    parts = self.socket.recv_multipart(flags=zmq.NOBLOCK)
                except zmq.Again:
                    break
                except zmq.ZMQError:
                    return  # socket closed at shutdown
                with self.lock:
                    if len(self.queue) >= self.maxlen:
                        self.queue.popleft()
                        self.dropped += 1
                    self.queue.append((parts, now_us()))
            self.wake.set()

    def take_all(self) -> list[tuple[list[bytes], int]]:
        with self.lock:
            items = list(self.queue)
            self.queue.clear()
        return items


@dataclass
class _Track:
    """Per-person state on the server: its fuser, its filter, and whether the fuser's history
    (bone lengths, mirrored-view decisions) rests on several views yet."""

    fuser: Any
    filter: OneEuroFilter | None
    settled: bool = False
    first_seen_s: float | None = None


class FusionServer:
    """Serve fused skeletons of ``rig``'s cameras; see the module doc.

    bind: PULL endpoint capture nodes connect to; publish: PUB endpoint subscribers connect to.
    Both must be loopback unless ``config.token`` is set.
    """

    def __init__(self, rig: Any, bind: str, publish: str, config: ServerConfig | None = None, *, context: zmq.Context | None = None) -> None:
        self.rig = rig
        self.config = (config or ServerConfig()).resolved()
        auth.check_bind_allowed(bind, self.config.token, curve=self.config.curve_keys is not None)
        auth.check_bind_allowed(publish, self.config.token)
        self.topology = self.config.topology if self.config.topology is not None else _core.K4ABT_32
        self.num_joints = len(self.topology.names)
        # Everything a person's fuser will check, checked now (a model of another rig or topology):
        # a server that starts fine must not fail when the first frames arrive.
        _core.Fuser(rig, self.config.method, topology=self.topology)
        self.stats = ServerStats(list(rig.camera_ids))
        self._index = {cid: k for k, cid in enumerate(rig.camera_ids)}
        self._clocks = [ClockEstimator(self.config.clock) for _ in rig.camera_ids]
        self._shared_time = SharedTime(self._clocks, self.config.clock.jump_threshold_us, int(self.config.absent_after_s * 1e6),
                                       on_device_clock=self.config.sync == "wired")
        self._gate = TimeGate([f"camera {cid}" for cid in rig.camera_ids])
        # Per camera, how late its data runs (the lag the rig's skeleton calibration measured):
        # taken off before matching. Not the sub-millisecond depth delays, which the matcher's
        # tolerance absorbs: taking them off moved tick times off the reference camera's.
        offsets = rig.time_offsets_us()
        self._time_offsets_us = [0] * rig.num_cameras if offsets is None else [int(round(o)) for o in offsets]
        self._last_matcher_us: list[int | None] = [None] * rig.num_cameras
        self._last_tick_us: int | None = None
        # How far behind "now" ticks are decided: the deadline, and as much longer as a camera's data
        # runs late (it reaches its ticks that much later). People are timed out only up to there.
        self._decided_lag_us = self.config.deadline_us + max(self._time_offsets_us) - min(self._time_offsets_us)
        self._counted_people: set[int] = set()  # the people of the last tick, as counted in stats.people
        self.matcher = LiveMatcher(
            rig.num_cameras,
            tolerance_us=self.config.tolerance_us,
            deadline_us=self._decided_lag_us,
            max_pending=self.config.max_pending,
            absent_after_s=self.config.absent_after_s,
        )
        self.tracker = PersonTracker(self.topology, self.config.association)
        self._tracks: dict[int, _Track] = {}
        self._context = context or zmq.Context.instance()
        self._pull = self._context.socket(zmq.PULL)
        self._pull.setsockopt(zmq.RCVHWM, self.config.queue_frames)
        # Before authentication and before anything is held: no part larger than a valid frame.
        self._pull.setsockopt(zmq.MAXMSGSIZE, door.max_message_bytes(curve=self.config.curve_keys is not None))
        self._pull.setsockopt(zmq.LINGER, 0)
        self._curve = None
        if self.config.curve_keys is not None:
            from .curve import CurveServer

            self._curve = CurveServer(self._context, self.config.curve_keys)
            self._curve.apply(self._pull)
        self._pull.bind(bind)
        self._pub = self._context.socket(zmq.PUB)
        self._pub.setsockopt(zmq.SNDHWM, 1000)
        self._pub.setsockopt(zmq.LINGER, 0)
        self._pub.bind(publish)
        self._wake = threading.Event()
        self._ingest = _Ingest(self._pull, self.config.queue_frames, self._wake)
        self._recorder = self._open_recorder()
        self._closed = False

    # ------------------------------------------------------------------ running
    def run(self, seconds: float | None = None, stop: threading.Event | None = None, status_every_s: float = 1.0, status_json: str | None = None, status_line: bool = False) -> ServerStats:
        """Serve until ``seconds`` pass or ``stop`` is set; returns the stats (the server is then closed)."""
        stop = stop or threading.Event()
        end_s = None if seconds is None else time.time() + seconds
        next_status = time.time() + status_every_s
        self._ingest.start()
        try:
            while not stop.is_set() and (end_s is None or time.time() < end_s):
                self._wake.wait(self.config.idle_wait_s)
                self._wake.clear()
                self.step()
                if time.time() >= next_status:
                    next_status += status_every_s
                    self._report(status_json, status_line)
        finally:
            self._report(status_json, status_line)
            if status_line:
                print(flush=True)
            self.close()
        return self.stats

    def step(self) -> int:
        """Accept everything that arrived, then fuse every decided tick; returns the ticks fused."""
        for parts, arrival_us in self._ingest.take_all():
            self._accept(parts, arrival_us)
        self.stats.ingest_dropped = self._ingest.dropped
        done = 0
        self.matcher.update_live(time.time(), [c.last_arrival_s for c in self.stats.cameras.values()])
        reference_now = self._matcher_now_us()
        while (tick := self.matcher.pop(reference_now)) is not None:
            if self._last_tick_us is not None and tick[0] <= self._last_tick_us:
                self.stats.late_ticks += 1  # frames that came after their tick went out: not fused backwards in time
                continue
            self._last_tick_us = tick[0]
            self._fuse_tick(*tick)
            done += 1
        if not done:
            self._expire_people()
        self.stats.overflowed = self.matcher.overflowed
        self.stats.late_frames = self.matcher.late_frames
        self.stats.deadline_ticks = self.matcher.deadline_ticks
        return done

    def close(self) -> None:
        """Stop the ingest thread, close sockets and the session file."""
        if self._closed:
            return
        self._closed = True
        self._ingest.stop.set()
        if self._ingest.is_alive():
            self._ingest.join(timeout=1.0)
        self._pull.close(linger=0)
        self._pub.close(linger=0)
        if self._curve is not None:
            self._curve.close()
        if self._recorder is not None:
            self._recorder.close()

    # ------------------------------------------------------------------ accept
    def _accept(self, parts: list[bytes], arrival_us: int) -> None:
        frame_bytes = self._authenticated(parts)
        if frame_bytes is None:
            return
        try:
            frame = _core.decode_wire_frame(frame_bytes)
        except WireError:
            self.stats.malformed += 1
            return
        k = self._index.get(frame["camera_id"])
        if k is None:
            self.stats.unknown_camera += 1
            return
        if frame["num_joints"] != self.num_joints:
            self.stats.malformed += 1  # a node with another topology: valid bytes, wrong content
            return
        refusal = door.timestamp_refusal(frame) or door.position_refusal(frame)
        if refusal is not None:
            self._refuse(*refusal)
            return
        cam = self.stats.cameras[frame["camera_id"]]
        self._count_sequence(cam, frame["sequence"], arrival_us)
        t_us = self._admit_time(k, frame["device_timestamp_us"], arrival_us)
        if t_us is None:
            return
        self._last_matcher_us[k] = t_us
        cam.last_arrival_s = arrival_us / 1e6  # live, even when this frame is late for its tick
        if not self.matcher.push(k, t_us, (frame, arrival_us)):
            return  # its tick went out already: counted in late_frames, never a second tick
        cam.frames += 1
        cam.rate.tick(arrival_us / 1e6)
        if self._recorder is not None:
            self._recorder.camera_frame(frame)
            self.stats.record_errors = self._recorder.errors

    def _refuse(self, reason: str, message: str) -> None:
        """Count a frame refused at the door; log the first of each reason."""
        count = self.stats.refused.get(reason, 0) + 1
        self.stats.refused[reason] = count
        if count == 1:
            log.warning("frame refused: %s (further ones are counted in refused[%r])", message, reason)

    def _admit_time(self, k: int, device_us: int, arrival_us: int) -> int | None:
        """Update camera k's clock; the frame's matcher time when it agrees with the other cameras'
        and comes after the camera's last frame, else None: set aside (counted, logged once per
        episode; the camera is not waited for) or rejected (a duplicate). Only a frame returned here
        moves the shared time."""
        clock = self._clocks[k]
        clock.update(device_us, arrival_us)
        cam = self.stats.cameras[self.rig.camera_ids[k]]
        cam.offset_ms, cam.drift_ppm, cam.clock_jumps = clock.offset_us / 1000, clock.drift_ppm, clock.jumps
        t_us = self._matcher_time_us(k, device_us)
        reason = self._shared_time.refusal(k, t_us, arrival_us)
        was_admitted = self._gate.admitted(k)
        line = self._gate.verdict(k, reason, arrival_us / 1e6)
        if line is not None:
            log.warning(line)
        if reason is not None:
            self._set_aside(k, cam, reason, was_admitted)
            return None
        last = self._last_matcher_us[k]
        if last is not None and t_us <= last:
            cam.rejected += 1  # a duplicate, or a clock that went back within the jump threshold
            return None
        self._shared_time.admit(k, t_us, device_us, arrival_us)
        return t_us

    def _set_aside(self, k: int, cam: Any, reason: str, was_admitted: bool) -> None:
        """Count camera k's frame set aside; stop waiting for the camera when it was admitted until now."""
        cam.set_aside += 1
        cam.set_aside_reason = reason
        self._shared_time.set_aside(k)
        if was_admitted:
            self.matcher.set_absent(k)  # the others never wait for it

    def _authenticated(self, parts: list[bytes]) -> bytes | None:
        token = self.config.token
        if token is None:
            if len(parts) == 1:
                return parts[0]
        elif len(parts) == 2 and auth.verify(token, parts[0], parts[1]):
            return parts[0]
        self.stats.auth_failed += 1
        return None

    def _count_sequence(self, cam: Any, sequence: int, arrival_us: int) -> None:
        """Count the frames lost in a sequence gap, a node restart, or a jump too large to be losses."""
        if cam.last_sequence is not None:
            gap = sequence - cam.last_sequence - 1
            if gap < 0:
                cam.restarts += 1  # numbering started over
            elif gap > self._plausible_gap(arrival_us - cam.last_sequence_arrival_us):
                cam.sequence_jumps += 1  # not losses: the count restarts from here
                if cam.sequence_jumps == 1:
                    log.warning("camera %d: sequence number jumped from %d to %d, expected at most %d frames lost since its last frame; "
                                "counting restarts (further jumps are counted in sequence_jumps)",
                                cam.camera_id, cam.last_sequence, sequence, self._plausible_gap(arrival_us - cam.last_sequence_arrival_us))
            else:
                cam.lost += gap
        cam.last_sequence, cam.last_sequence_arrival_us = sequence, arrival_us

    def _plausible_gap(self, elapsed_us: int) -> int:
        """The most frames a camera can have sent unseen in ``elapsed_us`` (see SEQUENCE_RATE_MARGIN)."""
        return math.ceil((max(elapsed_us, 0) / 1e6 * SEQUENCE_RATE_MARGIN + SEQUENCE_SLACK_S) * self.config.fps)

    def _matcher_time_us(self, k: int, device_us: int) -> int:
        """The frame's time on the matcher's base: the device clock (wired) or the server clock, less
        the camera's data lag from the rig (:meth:`~skelfuse.Rig.time_offsets_us`)."""
        if self.config.sync == "wired":
            return int(device_us) - self._time_offsets_us[k]
        return self._clocks[k].to_server_us(device_us) - self._time_offsets_us[k]

    def _matcher_now_us(self) -> int | None:
        """The server's 'now' on the matcher's time base, for deadlines; None before any frame."""
        server_now = now_us()
        if self.config.sync == "unsynchronised":
            return server_now
        return self._shared_time.now_us(server_now)

    # ------------------------------------------------------------------ fuse
    def _fuse_tick(self, time_us: int, frames: list[tuple[int, Any]]) -> None:
        self.stats.ticks += 1
        present = [(k, frame, arrival) for k, (frame, arrival) in frames]
        t_s = time_us / 1e6
        assignments = self.tracker.associate_bodies(t_s, self._bodies(present))
        decoded = {k: frame for k, frame, _ in present}
        send_us = min(frame["host_timestamp_us"] for _, frame, _ in present)
        last_arrival_us = max(arrival for _, _, arrival in present)
        complete = len(present) == len(self.matcher.live)
        for a in sorted(assignments, key=lambda a: a.person_id):
            track = self._track(a.person_id)
            self._settle(track, len(a.views), t_s)
            positions = np.zeros((self.rig.num_cameras, self.num_joints, 3), np.float32)
            confidence = np.zeros((self.rig.num_cameras, self.num_joints), np.uint8)
            for k, body in a.views.items():
                positions[k] = decoded[k]["positions"][body]
                confidence[k] = decoded[k]["confidence"][body]
            fused = track.fuser.fuse(positions, confidence)
            self.tracker.observe_fused(a.person_id, t_s, fused.positions)
            if not a.confirmed:
                continue
            out = fused.positions if track.filter is None else track.filter(fused.positions, t_s)
            if track.filter is not None:
                self.stats.filter_lag_ms = track.filter.last_lag_s * 1000
            publish_us = now_us()
            msg = FusedMessage(time_us, a.person_id, out, fused.confidence, len(a.views), publish_us, send_us)
            self._pub.send_multipart([TOPIC, encode_fused(msg)], copy=False)
            self._count_published(publish_us, send_us, last_arrival_us if complete else None)
            if self._recorder is not None:
                self._recorder.fused(time_us, a.person_id, out, fused.confidence, len(a.views))
                self.stats.record_errors = self._recorder.errors
        self._counted_people = {a.person_id for a in assignments if a.confirmed}
        self.stats.people = len(self._counted_people)
        self.stats.reidentified = self.tracker.reidentified
        self.stats.untracked_groups = self.tracker.untracked_groups
        self._forget_tracks()

    def _expire_people(self) -> None:
        """Without a tick, time the people out once every camera has been silent: when every camera
        has stopped there are no ticks, and the people of the last one would be counted for as long
        as the silence lasts. The silence is measured on the server's clock (since the last frame
        arrived, less the deadline), and added to the last tick's time, the tracker's time base: so
        a clock estimate still settling at start-up can time nobody out early."""
        if self._last_tick_us is None or not self._counted_people:
            return
        arrivals = [c.last_arrival_s for c in self.stats.cameras.values() if c.last_arrival_s is not None]
        if not arrivals:
            return
        silent_s = now_us() / 1e6 - max(arrivals) - self._decided_lag_us / 1e6
        if silent_s <= 0:
            return
        self.tracker.expire(self._last_tick_us / 1e6 + silent_s)
        self._counted_people &= self.tracker.active.keys()
        self.stats.people = len(self._counted_people)
        self._forget_tracks()

    def _bodies(self, present: list[tuple[int, dict[str, Any], int]]) -> Bodies:
        """Every body of the tick in the world frame (one transform per camera), in camera order."""
        cameras: list[int] = []
        bodies: list[int] = []
        joints, confidence = [], []
        for k, frame, _ in present:
            n = len(frame["body_ids"])
            if n:
                cameras += [k] * n
                bodies += range(n)
                joints.append(_core.transform_points(self.rig.world_from_camera[k], frame["positions"]))
                confidence.append(frame["confidence"])
        if not cameras:
            return Bodies.from_observations([], self.num_joints)
        return Bodies(np.array(cameras, np.int64), np.array(bodies, np.int64), np.concatenate(joints), np.concatenate(confidence))

    def _track(self, person_id: int) -> _Track:
        track = self._tracks.get(person_id)
        if track is None:
            fuser = _core.Fuser(self.rig, self.config.method, topology=self.topology)
            track = _Track(fuser, None if self.config.filter is None else OneEuroFilter(self.config.filter))
            self._tracks[person_id] = track
        return track

    def _settle(self, track: _Track, views: int, t_s: float) -> None:
        """Restart a person's fuser at its first tick with every camera of the rig (three are enough),
        or after ``SETTLE_TIMEOUT_S`` with what there is.

        The fuser carries history: the mirrored-view fix follows the previous frames' facing. Begun
        on one or two views while the nodes start one after the other, it can keep the person facing
        backwards for good (a lone view the tracker mirrored cannot be told from a correct one); with
        all views it starts from their agreement.
        """
        if track.settled:
            return
        if track.first_seen_s is None:
            track.first_seen_s = t_s
        if views >= min(SETTLE_VIEWS, self.rig.num_cameras) or t_s - track.first_seen_s > SETTLE_TIMEOUT_S:
            track.fuser.reset()
            track.settled = True

    def _forget_tracks(self) -> None:
        known = set(self.tracker.active) | set(self.tracker.lost)
        for pid in [pid for pid in self._tracks if pid not in known]:
            del self._tracks[pid]

    def _count_published(self, publish_us: int, send_us: int, last_arrival_us: int | None) -> None:
        self.stats.fused += 1
        self.stats.last_fused_s = publish_us / 1e6
        self.stats.fused_rate.tick(publish_us / 1e6)
        self.stats.latency_ms.append((publish_us - send_us) / 1000)
        if last_arrival_us is not None:
            self.stats.server_ms.append((publish_us - last_arrival_us) / 1000)

    # ------------------------------------------------------------------ record
    def _open_recorder(self) -> Recorder | None:
        if self.config.record is None:
            return None
        time_base = "device" if self.config.sync == "wired" else "server_unix_us"
        meta = {"source": "skelfuse serve", "sync": self.config.sync, "fps": self.config.fps, "fused_time_base": time_base}
        return Recorder(self.config.record, self.rig, self.topology, meta)

    # ------------------------------------------------------------------ status
    def _report(self, status_json: str | None, status_line: bool) -> None:
        now_s = time.time()
        if status_line:
            print("\r" + self.stats.line(now_s) + "   ", end="", flush=True)
        if status_json:
            tmp = f"{status_json}.tmp"
            with open(tmp, "w") as f:
                json.dump(self.stats.as_dict(now_s), f, allow_nan=True)
            os.replace(tmp, status_json)
