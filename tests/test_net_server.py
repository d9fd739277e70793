"""The fusion server in-process, fed crafted frames: faults it must survive and inputs it must refuse."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
import zmq
from net_helpers import PinnedScene, free_port
from skelfuse import _core
from skelfuse.net import FusionServer, ServerConfig, Subscriber, auth
from skelfuse.net.sources import SimScene

FPS = 30
PERIOD_US = 33_333


@pytest.fixture(scope="module")
def scene():
    return SimScene("paper3", people=1, seconds=4)


class Harness:
    """A server in a thread, a PUSH socket to feed it and a subscriber; everything stops by itself."""

    def __init__(self, scene, seconds: float, **config) -> None:
        self.scene = PinnedScene.from_now(scene)
        self.bind, self.pub = f"tcp://127.0.0.1:{free_port()}", f"tcp://127.0.0.1:{free_port()}"
        self.server = FusionServer(scene.rig, self.bind, self.pub, ServerConfig(**config))
        self.thread = threading.Thread(target=self.server.run, kwargs={"seconds": seconds}, daemon=True)
        self.push = zmq.Context.instance().socket(zmq.PUSH)
        self.push.setsockopt(zmq.LINGER, 0)
        self.push.connect(self.bind)
        self.sub = Subscriber(self.pub)
        self.sequence: dict[int, int] = {}
        self.received: list = []

    def __enter__(self) -> "Harness":
        self.thread.start()
        time.sleep(0.3)  # let the subscription reach the PUB socket
        return self

    def __exit__(self, *exc) -> None:
        self.thread.join(timeout=15)
        self.push.close()
        self.sub.close()

    def frame(self, k: int, n: int, *, clock_shift_us: int = 0, camera_id: int | None = None) -> bytes:
        device_us, ids, pos, conf = self.scene.camera_frame(k, n)
        cid = self.scene.rig.camera_ids[k] if camera_id is None else camera_id
        seq = self.sequence[cid] = self.sequence.get(cid, -1) + 1
        return _core.encode_wire_frame(cid, seq, device_us + clock_shift_us, time.time_ns() // 1000, pos, conf, ids)

    def play(self, frames: int, cameras=(0, 1, 2), extra=None, shift=None, token: bytes | None = None) -> None:
        """Send `frames` ticks in real time from now on; `cameras(i)` lists the cameras sending the
        i-th of them; `extra(n)` returns more raw messages per tick."""
        n0 = int(time.time() * 1e6 // PERIOD_US) + 1
        for n in range(n0, n0 + frames):
            wait = n * PERIOD_US / 1e6 - time.time()
            if wait > 0:
                time.sleep(wait)
            for k in cameras(n - n0) if callable(cameras) else cameras:
                data = self.frame(k, n, clock_shift_us=shift(k, n) if shift else 0)
                self.push.send_multipart([data] if token is None else [data, auth.tag(token, data)])
            for message in (extra(n) if extra else []):
                self.push.send_multipart(message)
            self.drain()

    def drain(self, timeout_ms: int = 0) -> None:
        while (m := self.sub.recv(timeout_ms)) is not None:
            self.received.append(m)


def test_malformed_flood_and_unknown_cameras_are_counted_and_fusion_goes_on(scene):
    rng = np.random.default_rng(0)
    with Harness(scene, seconds=2.5, queue_frames=4096) as h:
        def junk(n):
            garbage = [[rng.bytes(int(rng.integers(0, 600)))] for _ in range(20)]
            flipped = bytearray(h.frame(0, n))
            flipped[100] ^= 0x40  # checksum catches it
            device_us, ids, pos, conf = h.scene.camera_frame(2, n)
            kinect_v2 = _core.encode_wire_frame(2, 0, device_us - 1, 0, pos[:, :25], conf[:, :25], ids)  # wrong topology
            return garbage + [[bytes(flipped)], [kinect_v2], [h.frame(1, n, camera_id=77)]]

        h.play(45, extra=junk)
        h.drain(300)
    stats = h.server.stats
    assert stats.malformed == 45 * 22
    assert stats.unknown_camera == 45
    assert len(h.received) >= 40 and all(m.num_cameras == 3 for m in h.received[-30:])


def test_a_stalled_camera_degrades_to_fewer_views_and_rejoins(scene):
    with Harness(scene, seconds=3.0) as h:
        stalled = lambda i: (0, 1) if 20 <= i < 45 else (0, 1, 2)  # noqa: E731 - camera 2 away for 25 frames
        h.play(75, cameras=stalled)
        h.drain(300)
    used = [m.num_cameras for m in h.received]
    ticks = sorted(m.timestamp_us // PERIOD_US for m in h.received)
    assert 2 in used and 3 in used and used[-1] == 3
    # No tick is lost while camera 2 is away: every frame period in between has its fused frame.
    assert set(range(ticks[5], ticks[-1] + 1)) <= set(ticks)
    # Waited for camera 2 only until it was found absent, not on each of the 25 ticks it missed.
    assert 0 < h.server.stats.deadline_ticks < 25
    assert h.server.matcher.rebuilds >= 2  # out, back in


def test_a_camera_that_never_starts_is_not_waited_for(scene):
    with Harness(scene, seconds=2.0) as h:
        h.play(40, cameras=(0, 1))
        # While frames flow: once both stop, one of them is silent first and leaves the live set.
        live_while_sending = list(h.server.matcher.live)
        h.drain(300)
    assert len(h.received) >= 35 and all(m.num_cameras == 2 for m in h.received)
    assert h.server.stats.deadline_ticks <= 3  # not one per tick
    assert live_while_sending == [0, 1]


def test_full_queue_drops_the_oldest_frames_and_counts_them(scene):
    bind, pub = f"tcp://127.0.0.1:{free_port()}", f"tcp://127.0.0.1:{free_port()}"
    server = FusionServer(scene.rig, bind, pub, ServerConfig(queue_frames=10))
    push = zmq.Context.instance().socket(zmq.PUSH)
    push.connect(bind)
    try:
        server._ingest.start()  # the receiving thread alone: the loop is "stuck"
        n0 = int(time.time() * 1e6 // PERIOD_US)
        h = Harness.__new__(Harness)
        h.scene, h.sequence = PinnedScene(scene, n0), {}
        for n in range(n0, n0 + 100):
            push.send(h.frame(0, n))
        deadline = time.time() + 5
        while server._ingest.dropped < 90 and time.time() < deadline:
            time.sleep(0.01)
        server.step()
        cam = server.stats.cameras[scene.rig.camera_ids[0]]
        assert server.stats.ingest_dropped == 90
        assert cam.frames == 10 and cam.last_sequence == 99 and cam.lost == 0  # the newest 10 were kept
    finally:
        push.close(linger=0)
        server.close()


def test_unsynchronised_node_whose_clock_jumps_is_realigned(scene):
    jump_at = 40
    shift = lambda k, n: (3_000_000 if k == 2 else 0) + (5_000_000 if (k == 2 and n - h.n0 >= jump_at) else 0) + (-1_000_000 if k == 1 else 0)  # noqa: E731
    with Harness(scene, seconds=3.5, sync="unsynchronised") as h:
        h.n0 = int(time.time() * 1e6 // PERIOD_US) + 1
        h.play(90, shift=shift)
        h.drain(300)
    cams = h.server.stats.cameras
    assert cams[scene.rig.camera_ids[2]].clock_jumps == 1
    assert abs(cams[scene.rig.camera_ids[1]].offset_ms - 1000) < 5  # its clock reads 1 s early
    assert all(m.num_cameras == 3 for m in h.received[-20:])


def test_token_is_required_and_checked(scene):
    token = b"0123456789abcdef0123"
    with Harness(scene, seconds=2.0, token=token) as h:
        h.play(15)  # no tag: refused
        h.play(30, token=token)
        h.drain(300)
    assert h.server.stats.auth_failed == 45
    assert len(h.received) >= 25


def test_two_people_are_fused_separately_with_stable_ids(tmp_path):
    two = SimScene("paper3", people=2, seconds=4)
    record = tmp_path / "two.mcap"
    with Harness(two, seconds=2.5, record=str(record)) as h:
        h.play(50)
        h.drain(300)
    by_person: dict[int, list] = {}
    for m in h.received:
        by_person.setdefault(m.person_id, []).append(m)
    assert set(by_person) == {1, 2} and min(len(v) for v in by_person.values()) >= 30
    # Both people are recorded, each on its own track, as published.
    import skelfuse as sf

    recorded = sf.io.read_session(record).fused_people
    assert sorted(recorded) == [1, 2]
    for pid, messages in by_person.items():
        assert recorded[pid].timestamps_us.tolist() == [m.timestamp_us for m in messages]
        np.testing.assert_array_equal(recorded[pid].positions, np.nan_to_num(np.stack([m.positions for m in messages])))
    for messages in by_person.values():
        errors = [np.nanmean(np.linalg.norm(m.positions - h.scene.truth_in_world(m.timestamp_us // PERIOD_US), axis=-1), axis=-1) for m in messages]
        nearest = {int(np.argmin(e)) for e in errors}
        assert len(nearest) == 1  # always the same true person
        assert np.median([e.min() for e in errors]) < 80


def test_non_loopback_bind_without_token_is_refused(scene):
    import skelfuse as sf

    with pytest.raises(sf.InputValueError, match="not a loopback address"):
        FusionServer(scene.rig, "tcp://0.0.0.0:1", "tcp://127.0.0.1:2", ServerConfig())


def test_recording_keeps_frames_with_64_bit_sequence_numbers(scene, tmp_path):
    import skelfuse as sf

    path = tmp_path / "seq.mcap"
    server = FusionServer(scene.rig, f"tcp://127.0.0.1:{free_port()}", f"tcp://127.0.0.1:{free_port()}", ServerConfig(record=str(path)))
    try:
        n = int(time.time() * 1e6 // PERIOD_US)
        device_us, ids, pos, conf = scene.camera_frame(0, n)
        frame = _core.encode_wire_frame(scene.rig.camera_ids[0], 2**40 + 5, device_us, time.time_ns() // 1000, pos, conf, ids)
        server._accept([frame], time.time_ns() // 1000)
    finally:
        server.close()
    recorded = sf.io.read_session(path)
    assert recorded.num_frames() == 1 and server.stats.record_errors == 0
    assert recorded.frame_info[scene.rig.camera_ids[0]][0, 2] == 5  # (timestamp, host time, sequence mod 2^32)


def test_kinect_v2_topology_server_fuses_25_joints_and_refuses_32():
    import skelfuse as sf

    rig = SimScene("paper3", seconds=1).rig
    server = FusionServer(rig, f"tcp://127.0.0.1:{free_port()}", f"tcp://127.0.0.1:{free_port()}", ServerConfig(topology=sf.KINECT_V2_25))
    try:
        body_in_world = (np.random.default_rng(0).normal(0, 300, (25, 3)) + [0, -900, 0]).astype(np.float32)
        for k, cid in enumerate(rig.camera_ids):
            body = sf.transform_points(rig.camera_from_world()[k], body_in_world)[None]
            data = _core.encode_wire_frame(cid, 0, 1_000 + k, 0, body, np.full((1, 25), 2, np.uint8), np.ones(1, np.uint32))
            server._accept([data], time.time_ns() // 1000)
        v4 = _core.encode_wire_frame(rig.camera_ids[0], 1, 40_000, 0, np.zeros((1, 32, 3), np.float32), np.zeros((1, 32), np.uint8), np.ones(1, np.uint32))
        server._accept([v4], time.time_ns() // 1000)
        assert server.stats.malformed == 1
        tick = server.matcher.pop(None)
        assert tick is not None and len(tick[1]) == 3
        server._fuse_tick(*tick)
        (person,) = server.tracker.active.values()
        assert np.nanmax(np.abs(person.skeleton_in_world - body_in_world)) < 1.0  # three exact views agree
    finally:
        server.close()


def test_curve_lets_in_known_nodes_only(scene, tmp_path):
    import shutil

    from skelfuse.net import CaptureNode
    from skelfuse.net.curve import make_keys
    from skelfuse.net.sources import sim_source

    server_dir, node_dir = tmp_path / "server", tmp_path / "node"
    make_keys(server_dir, "server")
    known_public, known_secret = make_keys(node_dir, "known")
    _, stranger_secret = make_keys(node_dir, "stranger")
    (server_dir / "clients").mkdir()
    shutil.copy(known_public, server_dir / "clients")
    bind = f"tcp://127.0.0.1:{free_port()}"
    server = FusionServer(scene.rig, bind, f"tcp://127.0.0.1:{free_port()}", ServerConfig(curve_keys=str(server_dir)))
    thread = threading.Thread(target=server.run, kwargs={"seconds": 2.0}, daemon=True)
    thread.start()
    nodes = [
        CaptureNode(scene.rig.camera_ids[0], bind, curve=(str(known_secret), str(server_dir / "server.key"))),
        CaptureNode(scene.rig.camera_ids[1], bind, curve=(str(stranger_secret), str(server_dir / "server.key"))),
    ]
    runs = [threading.Thread(target=n.run, args=(sim_source(scene, k),), kwargs={"seconds": 1.2}) for k, n in enumerate(nodes)]
    for r in runs:
        r.start()
    for r in runs:
        r.join()
    thread.join(timeout=10)
    for n in nodes:
        n.close()
    frames = {cid: c.frames for cid, c in server.stats.cameras.items()}
    assert frames[scene.rig.camera_ids[0]] > 20 and frames[scene.rig.camera_ids[1]] == 0
    # Off loopback, CURVE stands in for the token.
    from skelfuse.net import auth

    auth.check_bind_allowed("tcp://0.0.0.0:5555", None, curve=True)


def test_a_person_first_seen_by_one_mirrored_view_is_not_fused_backwards(scene):
    """Nodes start one after another: the first ticks may hold a lone view the tracker mirrored."""
    import skelfuse as sf
    from skelfuse.net.association import mirror_permutation

    mirror = mirror_permutation(sf.K4ABT_32)
    server = FusionServer(scene.rig, f"tcp://127.0.0.1:{free_port()}", f"tcp://127.0.0.1:{free_port()}", ServerConfig())
    errors = []
    try:
        n0 = int(time.time() * 1e6 // PERIOD_US)
        pinned = PinnedScene(scene, n0)
        for i, n in enumerate(range(n0, n0 + 60)):
            for k in (0,) if i < 6 else (0, 1, 2):
                device_us, ids, pos, conf = pinned.camera_frame(k, n)
                if i < 6:
                    pos, conf = pos[:, mirror], conf[:, mirror]
                data = _core.encode_wire_frame(scene.rig.camera_ids[k], n - n0, device_us, 0, np.ascontiguousarray(pos), np.ascontiguousarray(conf), ids)
                server._accept([data], time.time_ns() // 1000)
            while (tick := server.matcher.pop(None)) is not None:
                server._fuse_tick(*tick)
                (person,) = server.tracker.active.values()
                errors.append(np.nanmean(np.linalg.norm(person.skeleton_in_world - pinned.truth_in_world(tick[0] // PERIOD_US)[0], axis=-1)))
    finally:
        server.close()
    assert np.median(errors[-30:]) < 60  # facing the right way (a backwards fusion is ~300 mm off)


def test_the_rigs_time_offsets_are_taken_off_before_matching(scene):
    """A camera whose data the skeleton calibration found late (the rig's time_offset_us) is matched
    that much earlier, and the matcher waits for it as much longer; a rig without offsets (the
    subordinates' depth delays alone) changes nothing."""
    import copy

    rig = copy.deepcopy(scene.rig)
    rig.cameras[1].residuals["time_offset_us"] = 66_667.0
    assert [c.depth_delay_us for c in scene.rig.cameras] == [0, 160, 320]  # the simulated rig's subordinates
    for r, want in [(scene.rig, [0, 0, 0]), (rig, [0, 66_667, 0])]:
        server = FusionServer(r, f"tcp://127.0.0.1:{free_port()}", f"tcp://127.0.0.1:{free_port()}", ServerConfig(sync="wired"))
        try:
            assert [server._matcher_time_us(k, 1_000_000) for k in range(3)] == [1_000_000 - w for w in want]
            assert server.matcher._options["deadline_us"] == ServerConfig(sync="wired").resolved().deadline_us + max(want) - min(want)
        finally:
            server.close()


def test_a_model_for_another_rig_is_refused_when_the_server_starts(scene):
    """Not when the first frames arrive: the server checks its method against the rig at start."""
    import skelfuse as sf

    rig = scene.rig
    n, m = rig.num_cameras * 32 * 4, 96
    weights = [np.zeros((m, n), np.float32)]
    other = rig.world_from_camera.copy()
    other[1, :3, 3] += 1000.0
    model = sf.FusionModel.from_arrays(weights, [np.zeros(m, np.float32)], camera_ids=rig.camera_ids, trained_rigs=[other],
                                       input_mean=np.zeros(n, np.float32), input_std=np.ones(n, np.float32),
                                       output_mean=np.zeros(m, np.float32), output_std=np.ones(m, np.float32))
    with pytest.raises(sf.ModelError, match="none of them"):
        FusionServer(rig, f"tcp://127.0.0.1:{free_port()}", f"tcp://127.0.0.1:{free_port()}", ServerConfig(method=model))


def test_people_time_out_when_every_camera_stops_and_the_status_says_since_when(scene):
    """Every camera stops: no tick comes to age the people, yet the count goes to 0 once they time
    out, and the status gives the age of the last camera frame and of the last fused frame."""
    from skelfuse.net.association import AssociationConfig

    with Harness(scene, seconds=3.0, association=AssociationConfig(lost_after_s=0.3)) as h:
        h.play(30)
        h.drain(100)
        stats = h.server.stats
        assert stats.people == 1
        sending = stats.as_dict(time.time())
        assert sending["frame_age_s"] < 0.3 and sending["fused_age_s"] < 0.3
        assert "no camera frame" not in stats.line(time.time())
        time.sleep(0.5)  # lost_after_s (0.3 s) plus the deadline: timed out, though no tick came
        assert stats.people == 0
        time.sleep(0.7)
        now = time.time()
        silent = stats.as_dict(now)
        assert silent["people"] == 0 and silent["frame_age_s"] > 1.1 and silent["fused_age_s"] > 1.1
        line = stats.line(now)
        assert "| 0 people" in line and "no camera frame for 1." in line, line
        assert stats.as_dict(now + 2)["frame_age_s"] == pytest.approx(silent["frame_age_s"] + 2)
        # The frames come back: the same person, re-identified, counted again.
        h.play(15)
        h.drain(100)
        assert stats.people == 1 and {m.person_id for m in h.received} == {1}


def test_status_line_before_any_frame_says_so(scene):
    from skelfuse.net.status import ServerStats

    stats = ServerStats(list(scene.rig.camera_ids))
    d = stats.as_dict(time.time())
    assert d["frame_age_s"] is None and d["fused_age_s"] is None and d["people"] == 0
    assert stats.line(time.time()).endswith("0 people | no camera frame yet")
