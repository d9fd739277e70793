"""Capture sources (simulator, replay, Azure Kinect), the CLI entry points, and a replay of the real
dual Azure Kinect recording through capture nodes and the server."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
import types

import numpy as np
import pytest
import skelfuse as sf
from net_helpers import CLI_MAIN, free_port
from skelfuse.net import Subscriber
from skelfuse.net.sources import ReplayWarning, SimScene, k4a_source, replay_source, sim_source


def test_sim_scene_ping_pong_is_continuous_and_cameras_share_the_frame_clock():
    scene = SimScene("paper3", seconds=2, people=2)
    T = scene.num_frames
    indices = [scene.sim_index(n) for n in range(3 * T)]
    assert max(abs(np.diff(indices))) == 1  # never jumps from the end back to the start
    steps = np.array([np.abs(scene.truth_in_world(n + 1) - scene.truth_in_world(n)).max() for n in range(3 * T)])
    turning = [n for n in range(3 * T) if indices[n] in (0, T - 1)]
    assert steps[turning].max() <= steps.max() and steps[turning].max() < 3 * np.median(steps)  # no jump there
    n = 12345
    stamps = [scene.camera_frame(k, n)[0] for k in range(3) if scene.camera_frame(k, n) is not None]
    assert max(stamps) - min(stamps) < 2_000 and all(s // scene.period_us == n for s in stamps)
    frame = scene.camera_frame(0, n)
    assert frame[1].tolist() == [1, 2] and np.isfinite(frame[2]).all()


def test_sim_source_paces_from_now_with_clock_faults():
    scene = SimScene("paper3", seconds=2)
    start = time.time()
    frames = [f for _, f in zip(range(5), sim_source(scene, 1, clock_offset_us=5_000_000, clock_drift_ppm=100.0, start_s=start))]
    assert all(f.send_at_s > start for f in frames)
    assert all(abs(f.device_timestamp_us - f.send_at_s * 1e6 - 5_000_000) < 2_000 for f in frames)


def test_replay_source_plays_every_frame_of_a_session_at_its_pace(tmp_path):
    session = sf.sim.simulate("paper3", seconds=1.0, seed=4)
    path = tmp_path / "s.mcap"
    sf.io.write_session(path, session)
    cid = session.rig.camera_ids[2]
    frames = list(replay_source(path, cid, speed=0))
    expected = session.timestamps_us[:, 2][session.timestamps_us[:, 2] >= 0]
    assert [f.device_timestamp_us for f in frames] == expected.tolist()
    assert all(f.send_at_s is None for f in frames)
    paced = list(replay_source(path, cid, speed=2.0, start_s=time.time() + 100.0))  # a past start joins late (below)
    assert paced[-1].send_at_s - paced[0].send_at_s == pytest.approx((expected[-1] - expected[0]) / 2e6)
    looped = [f.device_timestamp_us for _, f in zip(range(2 * len(expected)), replay_source(path, cid, speed=0, loop=True))]
    assert np.all(np.diff(looped) > 0)
    with pytest.raises(sf.RecordingError, match="no camera 99"):
        next(replay_source(path, 99))


@pytest.fixture(scope="module")
def replay_file(tmp_path_factory):
    """A 3 s simulated session and camera 0's timestamps in it."""
    session = sf.sim.simulate("paper3", seconds=3.0, seed=4)
    path = tmp_path_factory.mktemp("replay") / "s.mcap"
    sf.io.write_session(path, session)
    ts = session.timestamps_us[:, 0]
    return path, session.rig.camera_ids[0], ts[ts >= 0], int(session.timestamps_us[session.timestamps_us >= 0].min())


def _assert_one_clock(frames, expected, start_s, anchor_us):
    """Device timestamps are the file's, in order, from the first frame sent on (no jump), each
    sent at start_s + (timestamp - anchor)."""
    sent = np.array([f.device_timestamp_us for f in frames])
    np.testing.assert_array_equal(sent, expected[expected >= sent[0]][:len(sent)])
    np.testing.assert_allclose([f.send_at_s - start_s for f in frames], (sent - anchor_us) / 1e6, atol=1e-5)


def test_replay_started_late_joins_at_the_frame_due_now(replay_file):
    """--start-at in the past (a node started late): the frames already due are not sent in a burst
    with the file's first timestamps; the replay joins where its clock is, and says so."""
    path, cid, expected, first_us = replay_file
    start_s = time.time() - 1.0
    with pytest.warns(ReplayWarning, match=r"due to start 1\.\d s ago: it joins at the frame due now"):
        replay = replay_source(path, cid, start_s=start_s)
        first = next(replay)
        joined_s = time.time()
        frames = [first, *replay]
    now = time.time()
    assert frames[0].send_at_s >= now - 0.1 and frames[0].send_at_s - now < 0.05  # due now, not 1 s ago
    # The frame due when it joined: a second in, plus however long a busy machine took to get there.
    assert first_us + 1_000_000 - 34_000 <= frames[0].device_timestamp_us <= first_us + (joined_s - start_s) * 1e6 + 34_000
    _assert_one_clock(frames, expected, start_s, first_us)
    assert len(frames) < len(expected) - 25
    # Past the end of the file: nothing is left to send; refused, or the loop's next round.
    with pytest.raises(sf.InputValueError, match="nothing is left to send.*--loop"):
        next(replay_source(path, cid, start_s=time.time() - 10))
    with pytest.warns(ReplayWarning):
        looped = [f for _, f in zip(range(40), replay_source(path, cid, start_s=time.time() - 10, loop=True))]
    assert looped[0].send_at_s >= time.time() - 0.1 and np.all(np.diff([f.device_timestamp_us for f in looped]) > 0)
    assert looped[0].device_timestamp_us > expected[-1]  # a later round


def test_replay_clock_starts_at_the_anchor(replay_file):
    """--anchor-us after the file's start: the frames before it are not sent (they were due before
    --start-at and used to go out at once); the first frame sent is the anchor's, at --start-at."""
    path, cid, expected, first_us = replay_file
    anchor_us = int(expected[30])
    start_s = time.time() + 5.0
    with pytest.warns(ReplayWarning, match="the 30 frames before the anchor"):
        frames = list(replay_source(path, cid, start_s=start_s, anchor_us=anchor_us))
    assert frames[0].device_timestamp_us == anchor_us and frames[0].send_at_s == pytest.approx(start_s)
    _assert_one_clock(frames, expected, start_s, anchor_us)
    assert len(frames) == len(expected) - 30
    with pytest.raises(sf.InputValueError, match="after the last frame"):
        next(replay_source(path, cid, anchor_us=int(expected[-1]) + 1))


def test_replay_node_started_late_sends_on_one_clock(replay_file):
    """`skelfuse capture --source replay F --start-at T` with T already past: every frame that goes
    out is sent at its time (arrival − device timestamp stays put), timestamps in the file's order."""
    import zmq
    from skelfuse import _core

    path, cid, expected, first_us = replay_file
    bind = f"tcp://127.0.0.1:{free_port()}"
    pull = zmq.Context.instance().socket(zmq.PULL)
    pull.setsockopt(zmq.LINGER, 0)
    pull.bind(bind)
    node = subprocess.Popen([sys.executable, "-W", "default", "-c", CLI_MAIN, "capture", "--camera", str(cid), "--server", bind,
                             "--source", "replay", str(path), "--start-at", str(time.time() - 0.3), "--seconds", "1.2", "--quiet"],
                            stderr=subprocess.PIPE, text=True)
    got = []
    try:
        while pull.poll(3000):
            frame = _core.decode_wire_frame(pull.recv())
            got.append((frame["device_timestamp_us"], time.time_ns() // 1000))
    finally:
        pull.close()
        _, err = node.communicate(timeout=20)
    assert node.returncode == 0, err
    assert "joins at the frame due now" in err
    device = np.array([d for d, _ in got])
    assert len(got) > 20 and device[0] - first_us > 300_000  # not the file's first frame
    np.testing.assert_array_equal(device, expected[expected >= device[0]][:len(device)])
    lag = np.array([a - d for d, a in got])
    assert lag.max() - lag.min() < 60_000, lag - lag.min()  # no burst: all on one clock


def test_k4a_source_says_what_to_install():
    try:
        import pykinect_azure  # noqa: F401
    except ImportError:
        with pytest.raises(sf.DeviceError, match="pip install pykinect-azure"):
            k4a_source(0)
    else:
        pytest.skip("pykinect-azure is installed: needs a camera")


class FakePyKinect:
    """A scripted stand-in for the pykinect-azure module (no camera here): the calls the k4a source
    makes, with body frames built from a simulated camera's frames and the library's joint objects
    (``position``/``orientation`` with x, y, z, w attributes and ``confidence_level``)."""

    K4A_DEPTH_MODE_NFOV_UNBINNED = 2

    def __init__(self, frames, fail_start: bool = False) -> None:
        self.frames, self.fail_start, self.calls = list(frames), fail_start, []
        self.default_configuration = types.SimpleNamespace(depth_mode=None)

    def initialize_libraries(self, track_body: bool = False) -> None:
        self.calls.append(("initialize_libraries", track_body))

    def start_device(self, device_index: int = 0, config=None):
        if self.fail_start:
            raise Exception("Failed to open device!")  # what the library raises
        self.calls.append(("start_device", device_index, config.depth_mode))
        return types.SimpleNamespace(update=lambda: None)

    def start_body_tracker(self):
        frames = iter(self.frames)
        return types.SimpleNamespace(update=lambda: FakeBodyFrame(*next(frames)))


class FakeBodyFrame:
    """A pykinect-azure body frame of one simulated camera frame."""

    def __init__(self, device_us, ids, positions, confidence) -> None:
        self.device_us, self.ids, self.positions, self.confidence = device_us, ids, positions, confidence

    def get_num_bodies(self) -> int:
        return len(self.ids)

    def get_body_id(self, i: int) -> int:
        return int(self.ids[i])

    def get_body(self, i: int):
        xyz = lambda v: types.SimpleNamespace(x=float(v[0]), y=float(v[1]), z=float(v[2]))  # noqa: E731
        joint = lambda p, c: types.SimpleNamespace(  # noqa: E731
            position=xyz(p), orientation=types.SimpleNamespace(w=1.0, x=0.0, y=0.0, z=0.0), confidence_level=int(c)
        )
        return types.SimpleNamespace(joints=[joint(p, c) for p, c in zip(self.positions[i], self.confidence[i])])

    def get_device_timestamp_usec(self) -> int:
        return int(self.device_us)


def test_k4a_source_reads_the_body_tracker_through_pykinect():
    from skelfuse.net.sources import _k4a_frames

    scene = SimScene("paper3", people=2, seconds=2)
    frames = [scene.camera_frame(1, n) for n in range(100, 104)]
    fake = FakePyKinect(frames)
    got = [f for _, f in zip(range(4), _k4a_frames(fake, 1))]
    assert fake.calls == [("initialize_libraries", True), ("start_device", 1, fake.K4A_DEPTH_MODE_NFOV_UNBINNED)]
    for (device_us, ids, pos, conf), f in zip(frames, got):
        assert f.device_timestamp_us == device_us and f.body_ids.tolist() == list(ids)
        np.testing.assert_allclose(f.positions, pos, atol=1e-3)
        np.testing.assert_array_equal(f.confidence, conf)
        assert f.orientations.shape == (len(ids), 32, 4) and np.all(f.orientations[..., 0] == 1.0)
    with pytest.raises(sf.DeviceError, match="could not start the camera.*Failed to open device"):
        next(_k4a_frames(FakePyKinect([], fail_start=True), 0))


def test_cli_help_and_bad_source():
    for command in ("capture", "serve"):
        out = subprocess.run([sys.executable, "-c", CLI_MAIN, command, "--help"], capture_output=True, text=True, timeout=60)
        assert out.returncode == 0 and "--server" in out.stdout or "--bind" in out.stdout
    out = subprocess.run([sys.executable, "-c", CLI_MAIN, "capture", "--camera", "0", "--source", "webcam"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "expected sim, replay FILE or k4a" in out.stderr


def test_real_dual_recording_replayed_through_nodes_and_server(shared_data, tmp_path):
    """Set 01 of the real master+subordinate recording, replayed by two capture nodes in real time."""
    d = shared_data("azure_kinect_dual_bodytracking_csv", "bjarne_trial")
    files = [d / f"01_{r}" / "positions_3d.csv" for r in ("master", "sub")]
    recs = [sf.io.read_k4abt_csv(f, orientations=False) for f in files]
    matched = sf.io.match_frames(recs, tolerance_us=8_000, min_cameras=2)
    rig = sf.calibration.calibrate_from_skeletons(matched.positions, matched.confidence)
    rig_path = tmp_path / "dual.json"
    rig.save(rig_path)
    bind, pub = f"tcp://127.0.0.1:{free_port()}", f"tcp://127.0.0.1:{free_port()}"
    server = subprocess.Popen([sys.executable, "-c", CLI_MAIN, "serve", "--rig", str(rig_path), "--bind", bind, "--publish", pub, "--seconds", "30", "--quiet"])
    # Both nodes start together at the later file's first frame (the earlier one's head is not sent).
    start_at = time.time() + 3.0
    anchor_us = max(int(r.timestamps_us[0]) for r in recs)
    nodes = [
        subprocess.Popen([sys.executable, "-c", CLI_MAIN, "capture", "--camera", str(cid), "--server", bind, "--source", "replay", str(f),
                          "--start-at", str(start_at), "--anchor-us", str(anchor_us), "--seconds", "8", "--quiet"])
        for cid, f in zip(rig.camera_ids, files)
    ]
    received = []
    try:
        with Subscriber(pub) as sub:
            end = start_at + 5.5
            while time.time() < end:
                m = sub.recv(200)
                if m is not None:
                    received.append(m)
    finally:
        for p in [*nodes, server]:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
            p.wait(timeout=20)
    assert len(received) > 60
    used = np.array([m.num_cameras for m in received if m.timestamp_us >= anchor_us])
    assert len(used) > 60 and (used == 2).mean() > 0.9  # the real streams are frame-synchronous (median 967 us apart)
    # The fused skeleton lies between the views: close to the master's own view of the torso.
    master = recs[0]
    errors = []
    for m in received:
        row = np.searchsorted(master.timestamps_us, m.timestamp_us)
        if row < len(master.timestamps_us) and master.timestamps_us[row] == m.timestamp_us:
            seen = master.confidence[row] >= 2
            world = sf.transform_points(rig.world_from_camera[0], master.positions[row])
            errors.append(np.nanmedian(np.linalg.norm(m.positions[seen] - world[seen], axis=-1)))
    assert len(errors) > 30 and np.median(errors) < 60.0, np.median(errors)
