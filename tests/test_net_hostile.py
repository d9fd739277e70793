"""Issue #22's hostile inputs to the live server: one frame must not stop, crash or take over fusion."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np
import pytest
import zmq
from net_helpers import PinnedScene, free_port
from skelfuse import _core
from skelfuse.net import FusionServer, ServerConfig, door
from skelfuse.net.association import AssociationConfig, Bodies, PersonTracker
from skelfuse.net.sources import SimScene
from skelfuse.net.ticks import LiveMatcher
from test_net_server import PERIOD_US, Harness

HOUR_US = 3_600 * 10**6
LIVE_MD = Path(__file__).resolve().parents[1] / "docs" / "live.md"


@pytest.fixture(scope="module")
def scene():
    return SimScene("paper3", people=1, seconds=4)


def fault_row(fault: str) -> str:
    """The row of docs/live.md's fault table that starts with ``fault``."""
    rows = [line for line in LIVE_MD.read_text().splitlines() if line.startswith(f"| {fault}")]
    assert len(rows) == 1, f"docs/live.md: expected one fault row '{fault}', got {rows}"
    return rows[0]


def recent_views(h: Harness, n: int = 15) -> list[int]:
    return [m.num_cameras for m in h.received[-n:]]


# ----------------------------------------------------------------------------- 1. time that runs away
def test_one_frame_stamped_ahead_is_set_aside_and_fusion_goes_on(scene, caplog):
    caplog.set_level(logging.WARNING, "skelfuse.net.server")
    with Harness(scene, seconds=2.6) as h:
        def forged(n):
            i = n - h.n0
            return [[h.frame(0, n, clock_shift_us=10**7)]] if i == 15 else [[h.frame(0, n, clock_shift_us=HOUR_US)]] if i == 30 else []

        h.n0 = int(time.time() * 1e6 // PERIOD_US) + 1
        h.play(60, extra=forged)
        h.drain(300)
    cam0 = h.server.stats.cameras[scene.rig.camera_ids[0]]
    assert cam0.set_aside == 2 and "ahead of the other cameras" in cam0.set_aside_reason
    after = [m for m in h.received if m.timestamp_us // PERIOD_US > h.n0 + 32]
    assert len(after) >= 20 and all(m.num_cameras == 3 for m in after)  # nobody waited, nothing late
    assert max(m.timestamp_us for m in h.received) < time.time() * 1e6  # no tick from the future
    assert h.server.stats.late_ticks == 0
    assert any("frames set aside" in r.message and "ahead of" in r.message for r in caplog.records)
    assert "set aside" in fault_row("a frame stamped far ahead or behind")


def test_a_stream_stamped_ahead_does_not_take_over_and_the_camera_comes_back(scene, caplog):
    caplog.set_level(logging.WARNING, "skelfuse.net.server")
    shift = lambda k, n: HOUR_US if (k == 0 and 15 <= n - h.n0 < 40) else 0  # noqa: E731
    with Harness(scene, seconds=2.8) as h:
        h.n0 = int(time.time() * 1e6 // PERIOD_US) + 1
        h.play(70, shift=shift)
        h.drain(300)
    during = [m for m in h.received if h.n0 + 18 <= m.timestamp_us // PERIOD_US < h.n0 + 40]
    assert len(during) >= 18 and all(m.num_cameras == 2 for m in during)  # the others' skeleton, not the sender's
    assert recent_views(h) == [3] * 15  # admitted again once its time agrees
    assert max(m.timestamp_us for m in h.received) < time.time() * 1e6
    messages = [r.message for r in caplog.records]
    assert sum("frames set aside (" in m for m in messages) == 1 and any("admitted again" in m for m in messages)


def test_a_wired_node_off_the_shared_clock_is_set_aside_not_fused_alone(scene):
    """+20 s on one node (firmware that did not reset a subordinate's clock) and a node whose clock
    jumps back 5 s: the other views are fused on time, never that node's 1-view frames."""
    shift = lambda k, n: 20_000_000 if k == 2 else (-5_000_000 if k == 1 and n - h.n0 >= 30 else 0)  # noqa: E731
    with Harness(scene, seconds=2.6) as h:
        h.n0 = int(time.time() * 1e6 // PERIOD_US) + 1
        h.play(60, shift=shift)
        h.drain(300)
    views = [m.num_cameras for m in h.received]
    assert len(views) >= 50 and set(views[-20:]) == {1} and set(views[5:25]) == {2}
    assert all(m.timestamp_us // PERIOD_US <= h.n0 + 60 for m in h.received)  # camera 0's time, not +20 s
    cams = h.server.stats.cameras
    assert cams[scene.rig.camera_ids[2]].set_aside >= 58 and cams[scene.rig.camera_ids[1]].set_aside >= 28
    assert h.server.stats.late_ticks == 0
    assert "wired" in fault_row("clock jump (NTP step, device reset)")


def test_unsynchronised_node_whose_clock_jumps_back_is_placed_again_after_a_few_frames(scene):
    shift = lambda k, n: -5_000_000 if k == 2 and n - h.n0 >= 25 else 0  # noqa: E731
    with Harness(scene, seconds=2.5, sync="unsynchronised") as h:
        h.n0 = int(time.time() * 1e6 // PERIOD_US) + 1
        h.play(60, shift=shift)
        h.drain(300)
    cam2 = h.server.stats.cameras[scene.rig.camera_ids[2]]
    assert cam2.clock_jumps == 1 and cam2.set_aside <= 5
    assert recent_views(h, 25) == [3] * 25


STALE_US = 10 * 10**6


def flood_script(n0: int, agree: int = 30, flood: int = 9, resume: int = 30) -> list[tuple[int, int, int]]:
    """(camera, frame n, device time shift) in arrival order: 3 cameras agree for ``agree`` frames;
    then for ``flood`` frames (0.3 s) the ingest queue drops cameras 0 and 1 while camera 2 delivers
    frames stamped 10 s in the past (the chaos run's stale flood); then all three resume."""
    script = [(k, n0 + i, 0) for i in range(agree) for k in range(3)]
    script += [(2, n0 + agree + i, -STALE_US) for i in range(flood)]
    return script + [(k, n0 + agree + flood + i, 0) for i in range(resume) for k in range(3)]


def test_a_camera_alone_during_a_flood_does_not_become_the_reference_with_stale_frames(scene, caplog):
    """The chaos run's finding: the flood left camera 2 alone (no other camera heard from for 0.1 s),
    its frames 10 s old were taken as they were and became the shared time, and the real cameras'
    frames were then set aside as 9 s ahead: the person came back under new ids. Scripted arrivals
    (1.5 ms after capture), straight into the server's admission: no timing involved."""
    caplog.set_level(logging.WARNING, "skelfuse.net.server")
    server = FusionServer(scene.rig, f"tcp://127.0.0.1:{free_port()}", f"tcp://127.0.0.1:{free_port()}", ServerConfig())
    n0 = 1_700_000_000_000_000 // PERIOD_US
    pinned = PinnedScene(scene, n0)
    ids = scene.rig.camera_ids
    sequence = [0, 0, 0]
    try:
        for k, n, shift_us in flood_script(n0):
            device_us, body_ids, pos, conf = pinned.camera_frame(k, n)
            arrival_us = n * PERIOD_US + 1_500 + 100 * k
            sequence[k] += 1
            server._accept([_core.encode_wire_frame(ids[k], sequence[k], device_us + shift_us, arrival_us, pos, conf, body_ids)], arrival_us)
    finally:
        server.close()
    cams = [server.stats.cameras[cid] for cid in ids]
    assert [c.set_aside for c in cams] == [0, 0, 9], [c.set_aside_reason for c in cams]
    assert [c.frames for c in cams] == [60, 60, 60] and [c.rejected for c in cams] == [0, 0, 0]
    assert "behind the other cameras' last agreed time" in cams[2].set_aside_reason
    messages = [r.message for r in caplog.records]
    assert any(f"camera {ids[2]}: frames set aside" in m for m in messages) and any(f"camera {ids[2]}: admitted again" in m for m in messages)
    assert "alone" in fault_row("a frame stamped far ahead or behind") and "last agreed" in fault_row("a frame stamped far ahead or behind")


def test_the_shared_time_holds_the_cameras_last_agreed_time_for_a_camera_alone():
    """SharedTime alone: a camera with no frame of its own before (a node restarted on a stale clock)
    and no other camera heard from for 0.1 s is compared with the others' last admitted frames, carried
    forward, for HOLD_US; only a camera with nobody admitted for that long is taken as it is."""
    from skelfuse.net.clock import ClockEstimator
    from skelfuse.net.timebase import HOLD_US, SharedTime

    shared = SharedTime([ClockEstimator() for _ in range(3)], threshold_us=100_000, recent_us=100_000)
    t0 = 1_700_000_000_000_000
    for i in range(30):
        for k in (0, 1):
            t = t0 + i * PERIOD_US
            assert shared.refusal(k, t, t + 1_500) is None
            shared._clocks[k].update(t, t + 1_500)
            shared.admit(k, t, t, t + 1_500)
    last_us = t0 + 29 * PERIOD_US + 1_500
    for age_us in (150_000, 500_000, HOLD_US - 1_000):
        now = last_us + age_us
        assert "behind the other cameras' last agreed time (median of 2" in shared.refusal(2, now - STALE_US, now)
        assert shared.refusal(2, now - 1_500, now) is None  # a real frame of camera 2 agrees
        assert shared.refusal(0, now - 1_500, now) is None  # and so does camera 0's own next one
    later = last_us + HOLD_US + 1_000
    assert shared.refusal(2, later - STALE_US, later) is None  # nobody admitted for HOLD_US: taken as it is


# ----------------------------------------------------------------------------- 2. values the pipeline cannot take
def test_timestamps_out_of_range_are_refused_at_the_door_and_the_recording_stays_readable(scene, tmp_path):
    import skelfuse as sf

    path = tmp_path / "hostile.mcap"
    server = FusionServer(scene.rig, f"tcp://127.0.0.1:{free_port()}", f"tcp://127.0.0.1:{free_port()}", ServerConfig(record=str(path)))
    cid = scene.rig.camera_ids[0]
    n0 = int(time.time() * 1e6 // PERIOD_US)
    pinned = PinnedScene(scene, n0)
    try:
        def send(seq: int, device_us: int | None = None, host_us: int | None = None) -> None:
            d, ids, pos, conf = pinned.camera_frame(0, n0 + seq)
            host = time.time_ns() // 1000 if host_us is None else host_us
            server._accept([_core.encode_wire_frame(cid, seq, d if device_us is None else device_us, host, pos, conf, ids)], time.time_ns() // 1000)

        send(0)
        send(1, device_us=2**63 - 1)
        send(2, host_us=2**63 - 1)
        send(3, device_us=-(2**63))
        send(4)
    finally:
        server.close()
    assert server.stats.refused == {door.DEVICE_TIMESTAMP_OUT_OF_RANGE: 2, door.HOST_TIMESTAMP_OUT_OF_RANGE: 1}
    assert server.stats.cameras[cid].frames == 2 and server.stats.record_errors == 0
    assert sf.io.read_session(path).num_frames() == 2  # both good frames, the file closed properly
    assert "refused" in fault_row("a timestamp the pipeline cannot hold")


def test_the_session_writer_refuses_an_unholdable_time_without_losing_what_it_wrote(tmp_path):
    import skelfuse as sf
    from skelfuse.io import SessionWriter

    path = tmp_path / "w.mcap"
    pos, conf = np.zeros((1, 32, 3), np.float32), np.full((1, 32), 2, np.uint8)
    with SessionWriter(path) as w:
        w.write_camera_frame(0, 1_000, pos, conf)
        for kwargs in ({"timestamp_us": 2**63 - 1}, {"timestamp_us": 2_000, "host_timestamp_ns": 2**63}):
            with pytest.raises(sf.InputValueError, match="out of range"):
                w.write_camera_frame(0, kwargs.pop("timestamp_us"), pos, conf, **kwargs)
        w.write_camera_frame(0, 3_000, pos, conf)  # the writer's state was not touched
    assert sf.io.read_session(path).num_frames() == 2


# ----------------------------------------------------------------------------- 3. message size
def test_messages_larger_than_the_largest_valid_frame_never_reach_the_server(scene):
    bind = f"tcp://127.0.0.1:{free_port()}"
    server = FusionServer(scene.rig, bind, f"tcp://127.0.0.1:{free_port()}", ServerConfig())
    assert server._pull.getsockopt(zmq.MAXMSGSIZE) == _core.WIRE_MAX_FRAME_BYTES == door.max_message_bytes(curve=False)
    assert door.max_message_bytes(curve=True) > door.max_message_bytes(curve=False)
    pushes = []
    try:
        server._ingest.start()
        for size in (_core.WIRE_MAX_FRAME_BYTES + 1, _core.WIRE_MAX_FRAME_BYTES):
            push = zmq.Context.instance().socket(zmq.PUSH)
            push.setsockopt(zmq.LINGER, 0)
            push.connect(bind)
            push.send(b"\0" * size)
            pushes.append(push)
        deadline = time.time() + 3
        while server.stats.malformed == 0 and time.time() < deadline:
            server.step()
            time.sleep(0.02)
        time.sleep(0.1)
        server.step()
        assert server.stats.malformed == 1  # the largest valid size got in (and was refused as bytes); the larger did not
    finally:
        for p in pushes:
            p.close(linger=0)
        server.close()
    assert "MAXMSGSIZE" in fault_row("oversized messages")


# ----------------------------------------------------------------------------- 4. split ticks
def test_a_view_that_misses_its_tick_is_dropped_and_counted_never_a_second_tick():
    m = LiveMatcher(3, tolerance_us=2_000, deadline_us=PERIOD_US, max_pending=64, absent_after_s=10.0)
    t = 1_000_000
    assert m.push(0, t, "a0") and m.push(1, t + 100, "a1")
    tick = m.pop(t + PERIOD_US)  # the deadline passed: camera 2 missing
    assert tick is not None and [k for k, _ in tick[1]] == [0, 1]
    assert not m.push(2, t + 200, "a2")  # 0.2 ms later: its instant was decided
    assert m.late_frames == [0, 0, 1] and m.pop(t + 2 * PERIOD_US) is None
    for k in range(3):
        assert m.push(k, t + PERIOD_US + 100 * k, f"b{k}")
    assert [k for k, _ in m.pop(None)[1]] == [0, 1, 2]  # and it joins the next one
    assert "dropped and counted" in fault_row("a view that misses its tick")


# ----------------------------------------------------------------------------- 5. counters and people
def test_a_spoofed_sequence_jump_is_counted_as_such_not_as_losses(scene):
    server = FusionServer(scene.rig, f"tcp://127.0.0.1:{free_port()}", f"tcp://127.0.0.1:{free_port()}", ServerConfig())
    cid = scene.rig.camera_ids[0]
    n0 = int(time.time() * 1e6 // PERIOD_US)
    try:
        for i, seq in enumerate([100, 101, 103, 10**9, 10**9 + 1, 104]):
            d, ids, pos, conf = scene.camera_frame(0, n0 + i)
            server._accept([_core.encode_wire_frame(cid, seq, d, time.time_ns() // 1000, pos, conf, ids)], time.time_ns() // 1000)
    finally:
        server.close()
    cam = server.stats.cameras[cid]
    assert (cam.lost, cam.sequence_jumps, cam.restarts) == (1, 1, 1)
    assert "sequence jump" in fault_row("spoofed sequence numbers")


def test_people_tracked_per_tick_are_bounded(scene):
    import skelfuse as sf

    config = AssociationConfig()
    tracker = PersonTracker(sf.K4ABT_32, config)
    rng = np.random.default_rng(0)
    base = np.asarray(scene.truth_in_world(0)[0], np.float32)
    for tick in range(10):
        joints = np.stack([base + [3_000.0 * b, 0, 0] + rng.normal(0, 5, base.shape) for b in range(16)]).astype(np.float32)
        bodies = Bodies(np.zeros(16, np.int64), np.arange(16), joints, np.full((16, 32), 2, np.uint8))
        assignments = tracker.associate_bodies(tick / 30, bodies)
        assert len(assignments) <= config.max_people
        for a in assignments:
            tracker.observe_fused(a.person_id, tick / 30, joints[a.views[0]])
    assert len(tracker.active) == config.max_people and tracker.untracked_groups == 10 * (16 - config.max_people)
    assert f"{config.max_people} people" in fault_row("a burst of fake bodies")
