"""Live sinks: VMC over OSC to a real OSC server on loopback, LSL to an inlet on loopback, relay."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

import skelfuse as sf
from skelfuse.export import humanoid
from skelfuse.export.rotations import BodyAxes, rest_pose

Y_DOWN = BodyAxes.make(up=[0, -1, 0], forward=[0, 0, -1])


def _walk(frames: int = 5):
    session = sf.sim.simulate("paper3", "walk", seconds=frames / 30, fps=30, seed=4)
    fused, conf, _ = sf.Fuser(session.rig, "robust").fuse_batch(
        session.positions, session.confidence, with_confidence=True
    )
    return session, fused, conf


class _OscRecorder:
    """A python-osc UDP server on 127.0.0.1 (port 0) that records (address, args) of every message."""

    def __init__(self) -> None:
        from pythonosc import dispatcher, osc_server

        self.messages: list[tuple[str, tuple]] = []
        d = dispatcher.Dispatcher()
        d.set_default_handler(lambda address, *args: self.messages.append((address, args)))
        self.server = osc_server.ThreadingOSCUDPServer(("127.0.0.1", 0), d)
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def wait_for(self, count: int, timeout_s: float = 5.0) -> None:
        end = time.time() + timeout_s
        while len(self.messages) < count and time.time() < end:
            time.sleep(0.01)

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


def test_vmc_messages_have_the_protocols_addresses_and_types():
    pytest.importorskip("pythonosc")
    from skelfuse.export.vmc import VmcSink

    session, fused, conf = _walk(3)
    recorder = _OscRecorder()
    try:
        sink = VmcSink("127.0.0.1", recorder.port, rig=session.rig)
        unix_us = 1_800_000_000_000_000  # a live server's timestamps: Unix µs (2027)
        for t in range(3):
            assert sink.send(unix_us + 33_333 * t, 1, fused[t], conf[t])
        assert not sink.send(2_000_000, 2, fused[0], conf[0])  # another person: not this avatar
        per_frame = 1 + len(humanoid.UNITY_BONES) + 2
        recorder.wait_for(3 * per_frame)
        sink.close()
        recorder.wait_for(3 * per_frame + 1)
    finally:
        recorder.close()
    messages = recorder.messages
    assert len(messages) == 3 * per_frame + 1
    by_address: dict[str, list[tuple]] = {}
    for address, args in messages:
        by_address.setdefault(address, []).append(args)
    assert set(by_address) == {"/VMC/Ext/Root/Pos", "/VMC/Ext/Bone/Pos", "/VMC/Ext/OK", "/VMC/Ext/T"}
    for args in by_address["/VMC/Ext/Root/Pos"] + by_address["/VMC/Ext/Bone/Pos"]:
        assert len(args) == 8 and isinstance(args[0], str) and all(isinstance(v, float) for v in args[1:])
        assert abs(np.linalg.norm(args[4:8]) - 1.0) < 1e-5  # unit quaternion (x, y, z, w)
    bones = {args[0] for args in by_address["/VMC/Ext/Bone/Pos"]}
    assert bones == set(humanoid.UNITY_BONES.values())
    assert [a for a in by_address["/VMC/Ext/OK"]] == [(1,), (1,), (1,), (0,)]
    assert all(isinstance(a[0], int) for a in by_address["/VMC/Ext/OK"])
    times = [a[0] for a in by_address["/VMC/Ext/T"]]
    # The sender's relative time: it advances by the frame interval (not Unix seconds in a float32).
    assert all(isinstance(t, float) for t in times) and np.allclose(times, [0.0, 0.033333, 0.066666], atol=1e-6)
    hips = [a for a in by_address["/VMC/Ext/Bone/Pos"] if a[0] == "Hips"][0]
    assert 0.5 < hips[2] < 1.5  # the pelvis is ~1 m above the floor: Unity +y is up


def test_unity_rest_pose_is_identity_and_left_handed():
    """The T-pose maps to identity bone rotations (a VRM avatar's rest); a left arm lies along -x."""
    from skelfuse.export.rotations import RotationSolver
    from skelfuse.export.unity import HumanoidMap, UnityFrame

    pose = rest_pose(sf.K4ABT_32, Y_DOWN)
    g = RotationSolver(sf.K4ABT_32, Y_DOWN).solve_frame(pose)
    frame = UnityFrame(Y_DOWN)
    offsets = pose - pose[np.maximum(sf.K4ABT_32.parents, 0)]
    bones = HumanoidMap(sf.K4ABT_32, frame).bones(pose, g, offsets)
    for bone in bones:
        assert np.allclose(np.abs(bone.rotation_xyzw), [0, 0, 0, 1], atol=1e-5), bone.name
    names = list(sf.K4ABT_32.names)
    arm = frame.position_m(pose[names.index("ELBOW_LEFT")] - pose[names.index("SHOULDER_LEFT")])
    assert arm[0] < -0.25 and abs(arm[1]) < 1e-9  # Unity's humanoid: left is -x
    head = frame.position_m(pose[names.index("HEAD")] - pose[names.index("PELVIS")])
    assert head[1] > 0.5
    assert np.isclose(np.linalg.det(frame.unity_from_world), -1.0)  # handedness changes


def test_vmc_address_parsing():
    from skelfuse.export.vmc import parse_address

    assert parse_address("127.0.0.1:39540") == ("127.0.0.1", 39540)
    assert parse_address("localhost") == ("localhost", 39539)
    with pytest.raises(sf.InputValueError, match="HOST:PORT"):
        parse_address("127.0.0.1:notaport")


def test_lsl_inlet_on_loopback_receives_the_samples():
    pylsl = pytest.importorskip("pylsl")
    from skelfuse.export.lsl import LslSink, channel_labels

    session, fused, conf = _walk(4)
    name = f"skelfuse-test-{time.time_ns()}"
    sink = LslSink(name, rig=session.rig, with_rotations=True)
    try:
        streams = pylsl.resolve_byprop("name", name, timeout=3.0)
        if not streams:
            pytest.skip("liblsl could not resolve a stream on this host (multicast/loopback discovery blocked)")
        inlet = pylsl.StreamInlet(streams[0])
        inlet.open_stream(timeout=3.0)
        header = inlet.info().desc().child("channels").child("channel")
        assert header.child_value("label") == "PELVIS_X" and header.child_value("unit") == "millimeters"
        time.sleep(0.2)
        for t in range(4):
            sink.send(5_000_000 + 33_333 * t, 1, fused[t], conf[t])
        samples, stamps = [], []
        end = time.time() + 5.0
        while len(samples) < 4 and time.time() < end:
            sample, stamp = inlet.pull_sample(timeout=0.5)
            if sample is not None:
                samples.append(sample)
                stamps.append(stamp)
    finally:
        sink.close()
    assert len(samples) == 4
    labels = [label for label, _, _ in channel_labels(sf.K4ABT_32, with_rotations=True)]
    s = np.array(samples)
    assert s.shape[1] == len(labels) == 32 * 8 + 2
    xyz = s[:, : 32 * 4].reshape(4, 32, 4)
    assert np.allclose(xyz[..., :3], fused[:4], atol=1e-3) and np.allclose(xyz[..., 3], conf[:4])
    assert np.allclose(s[:, -1], 5.0 + 0.033333 * np.arange(4), atol=1e-6)  # tick time kept to the µs
    quats = s[:, 32 * 4 : 32 * 8].reshape(4, 32, 4)
    assert np.allclose(np.linalg.norm(quats, axis=-1), 1.0, atol=1e-6)
    assert np.all(np.diff(stamps) >= 0)


def test_relay_feeds_every_sink():
    from skelfuse.export.live import relay

    class Message:
        def __init__(self, t):
            self.timestamp_us, self.person_id = t, 1
            self.positions, self.confidence = np.zeros((32, 3), np.float32), np.ones(32, np.float32)

    class Subscriber:
        def __init__(self):
            self.queue = [Message(1), None, Message(2)]

        def recv(self, timeout_ms):
            return self.queue.pop(0)

    class Sink:
        def __init__(self):
            self.times = []

        def send(self, t, pid, p, c, rotations=None):
            self.times.append(t)

    class Failing(Sink):
        def send(self, t, pid, p, c, rotations=None):
            raise sf.InputValueError(f"bad frame {t}")

    sinks = [Sink(), Failing(), Sink()]
    failures: dict = {}
    assert relay(Subscriber(), sinks, frames=2, failures=failures) == 2
    assert sinks[0].times == sinks[2].times == [1, 2]  # the failing sink stops neither the others nor the stream
    assert [str(e) for e in failures[1]] == ["bad frame 1", "bad frame 2"]
    with pytest.raises(sf.InputValueError, match="bad frame 1"):
        relay(Subscriber(), [Failing()], frames=1)


def test_relay_from_a_fused_publisher_to_vmc():
    """The path ``skelfuse serve --vmc`` uses: fused frames on ZeroMQ PUB → Subscriber → relay → VmcSink
    → a real OSC server, all on loopback."""
    pytest.importorskip("pythonosc")
    import zmq

    from skelfuse.export.live import relay
    from skelfuse.export.vmc import VmcSink
    from skelfuse.net import Subscriber
    from skelfuse.net.published import TOPIC, FusedMessage, encode_fused

    pose = rest_pose(sf.K4ABT_32, Y_DOWN).astype(np.float32) + np.float32([0, -900, 2000])
    context = zmq.Context.instance()
    pub = context.socket(zmq.PUB)
    port = pub.bind_to_random_port("tcp://127.0.0.1")
    stop = threading.Event()

    def publish():
        t = 0
        while not stop.is_set():
            pub.send_multipart([TOPIC, encode_fused(FusedMessage(t, 1, pose, np.full(32, 2.0, np.float32), 3, 0, 0))])
            t += 33_333
            time.sleep(0.01)

    recorder = _OscRecorder()
    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    try:
        with Subscriber(f"tcp://127.0.0.1:{port}") as sub:
            sink = VmcSink("127.0.0.1", recorder.port)
            assert relay(sub, [sink], frames=3, timeout_ms=200) == 3
            sink.close()
        recorder.wait_for(3 * (len(humanoid.UNITY_BONES) + 3) + 1)
    finally:
        stop.set()
        thread.join()
        pub.close(linger=0)
        recorder.close()
    bones = [args for address, args in recorder.messages if address == "/VMC/Ext/Bone/Pos"]
    assert len(bones) == 3 * len(humanoid.UNITY_BONES)
    # A T-pose: every bone but the hips has the identity local rotation (a VRM avatar's rest).
    for args in bones:
        if args[0] != "Hips":
            assert np.allclose(np.abs(args[4:8]), [0, 0, 0, 1], atol=1e-4), args[0]


def test_relay_thread_runs_sinks_beside_a_publisher():
    import zmq

    from skelfuse.export.live import RelayThread
    from skelfuse.net.published import TOPIC, FusedMessage, encode_fused

    class Sink:
        def __init__(self):
            self.sent, self.closed = [], False

        def send(self, t, pid, p, c, rotations=None):
            self.sent.append(t)

        def close(self):
            self.closed = True

    context = zmq.Context.instance()
    pub = context.socket(zmq.PUB)
    port = pub.bind_to_random_port("tcp://127.0.0.1")
    sink = Sink()
    relay_thread = RelayThread(f"tcp://127.0.0.1:{port}", [sink]).start()
    try:
        end = time.time() + 5.0
        t = 0
        while len(sink.sent) < 3 and time.time() < end:
            pub.send_multipart(
                [
                    TOPIC,
                    encode_fused(FusedMessage(t, 1, np.zeros((32, 3), np.float32), np.ones(32, np.float32), 1, 0, 0)),
                ]
            )
            t += 1
            time.sleep(0.02)
    finally:
        summary = relay_thread.stop()
        pub.close(linger=0)
    assert len(sink.sent) >= 3 and sink.closed and sink.sent == sorted(sink.sent)
    assert summary.startswith(f"{len(sink.sent)} fused frames relayed to 1 output")


def test_sinks_wait_for_a_complete_first_frame():
    """A person whose first frames miss joints: VMC sends nothing and LSL NaN rotations until every
    joint has been seen once (that fixes the avatar's proportions and the body axes)."""
    pytest.importorskip("pythonosc")
    from skelfuse.export.live import LivePoses
    from skelfuse.export.vmc import VmcSink

    pose = rest_pose(sf.K4ABT_32, Y_DOWN) + [0, -900, 2000]
    partial = pose.copy()
    partial[sf.K4ABT_32.names.index("HAND_LEFT")] = np.nan
    poses = LivePoses(sf.K4ABT_32)
    assert poses.update(1, partial) is None
    filled, rotations, rest = poses.update(1, pose)
    held, _, _ = poses.update(1, partial)  # later gaps are held from the last frame
    assert np.allclose(held, pose)
    sink = VmcSink("127.0.0.1", 9)
    try:
        assert not sink.send(0, 1, partial, np.ones(32))
        assert sink.send(1, 1, pose, np.ones(32)) and sink.frames_sent == 1
    finally:
        sink.close()


def test_unity_bone_rotation_raises_the_left_arm_forward():
    """Semantics of the Unity conversion: a left arm lifted forward turns Unity's rest arm (-x) to +z."""
    from rotations_reference import minimal_rotation
    from skelfuse.export._quat import matrix_from_quat
    from skelfuse.export.rotations import RotationSolver
    from skelfuse.export.unity import HumanoidMap, UnityFrame

    names = list(sf.K4ABT_32.names)
    pose = rest_pose(sf.K4ABT_32, Y_DOWN)
    shoulder = names.index("SHOULDER_LEFT")
    lift = minimal_rotation(-Y_DOWN.right, Y_DOWN.forward)  # the person's left → the person's front
    for joint in ("ELBOW_LEFT", "WRIST_LEFT", "HAND_LEFT", "HANDTIP_LEFT", "THUMB_LEFT"):
        j = names.index(joint)
        pose[j] = pose[shoulder] + lift @ (rest_pose(sf.K4ABT_32, Y_DOWN)[j] - pose[shoulder])
    g = RotationSolver(sf.K4ABT_32, Y_DOWN).solve_frame(pose)
    offsets = pose - pose[np.maximum(sf.K4ABT_32.parents, 0)]
    bones = {b.name: b for b in HumanoidMap(sf.K4ABT_32, UnityFrame(Y_DOWN)).bones(pose, g, offsets)}
    x, y, z, w = bones["LeftUpperArm"].rotation_xyzw
    assert np.allclose(matrix_from_quat(np.array([w, x, y, z])) @ [-1, 0, 0], [0, 0, 1], atol=1e-6)
    assert np.allclose(bones["LeftLowerArm"].rotation_xyzw, [0, 0, 0, 1], atol=1e-6)  # elbow still straight


def test_start_outputs_builds_the_serve_sinks():
    pytest.importorskip("pythonosc")
    pytest.importorskip("pylsl")
    from skelfuse.export.live import start_outputs, subscriber_endpoint
    from skelfuse.export.lsl import LslSink
    from skelfuse.export.vmc import VmcSink

    assert subscriber_endpoint("tcp://0.0.0.0:5556") == "tcp://127.0.0.1:5556"
    assert subscriber_endpoint("tcp://*:7000") == "tcp://127.0.0.1:7000"
    assert start_outputs("tcp://127.0.0.1:5556") is None
    outputs = start_outputs("tcp://127.0.0.1:1", vmc="127.0.0.1:9", lsl=f"skelfuse-start-{time.time_ns()}")
    try:
        assert [type(s) for s in outputs.sinks] == [VmcSink, LslSink]
    finally:
        assert outputs.stop().startswith("0 fused frames relayed to 2 output(s)")
    with pytest.raises(sf.InputValueError, match="HOST:PORT"):
        start_outputs("tcp://127.0.0.1:1", vmc="nohost:")
