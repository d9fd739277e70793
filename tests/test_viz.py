"""The 3D view: scene contents (occlusion marks), matplotlib PNG/GIF, the rerun path with a stand-in
``rerun`` module (the real one is an optional 170 MB extra), and ``skelfuse view``."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

import skelfuse as sf
from skelfuse.cli import main
from skelfuse.viz import scene_from_fused_frames, scene_from_session


@pytest.fixture(scope="module")
def session():
    return sf.sim.simulate("paper3", "hands_behind_back", seconds=1.0, fps=30, seed=5)


@pytest.fixture(scope="module")
def scene(session):
    return scene_from_session(session)


def test_scene_marks_joints_no_camera_observed(session, scene):
    best = session.confidence.max(axis=1)
    assert np.array_equal(scene.occluded, (best < 2) | ~np.all(np.isfinite(scene.fused_mm), axis=-1))
    assert scene.views_mm.shape == session.positions.shape and len(scene.cameras_mm) == 3
    k0 = sf.transform_points(session.rig.world_from_camera[0], session.positions[:, 0])
    seen = session.confidence[:, 0] > 0
    assert np.allclose(scene.views_mm[:, 0][seen], k0[seen])
    assert np.allclose(scene.up, [0, -1, 0])


def test_png_and_gif(tmp_path, scene):
    from PIL import Image

    from skelfuse.viz.mpl import render_gif, render_png

    png, gif = tmp_path / "v.png", tmp_path / "v.gif"
    assert render_png(scene, png, frame=3) == 3
    assert Image.open(png).size == (700, 600)
    n = render_gif(scene, gif, every=10, progress=False)
    image = Image.open(gif)
    assert n == 3 and image.n_frames == 3
    with pytest.raises(sf.InputValueError, match="outside"):
        render_png(scene, png, frame=10_000)


class _FakeRerun(types.ModuleType):
    """Stands in for ``rerun``: records every log call (entity path, archetype name, payload)."""

    def __init__(self) -> None:
        super().__init__("rerun")
        self.logged: list[tuple[str, str, dict]] = []
        self.times: list[float] = []
        self.saved: list[str] = []
        archetype = lambda name: (lambda *a, **k: (name, a, k))  # noqa: E731
        for name in ("Points3D", "LineStrips3D", "Arrows3D"):
            setattr(self, name, archetype(name))
        self.ViewCoordinates = types.SimpleNamespace(
            RIGHT_HAND_Y_DOWN=("ViewCoordinates", ("Y_DOWN",), {}),
            RIGHT_HAND_Y_UP=None,
            RIGHT_HAND_Z_UP=None,
            RIGHT_HAND_Z_DOWN=None,
        )

    def init(self, application, spawn=False):
        self.application = application

    def save(self, path):
        self.saved.append(path)

    def set_time_seconds(self, timeline, seconds):
        self.times.append(seconds)

    def log(self, path, archetype, static=False):
        self.logged.append((path, archetype[0], {"args": archetype[1], **archetype[2]}))


def test_rerun_recording_with_a_stand_in_module(monkeypatch, scene):
    fake = _FakeRerun()
    monkeypatch.setitem(sys.modules, "rerun", fake)
    from skelfuse.viz.rerun_view import record

    assert record(scene, "out.rrd") == scene.num_frames
    assert fake.saved == ["out.rrd"] and len(fake.times) == scene.num_frames
    assert np.allclose(np.diff(fake.times), 1 / 30, atol=1e-3)
    paths = {p for p, _, _ in fake.logged}
    assert {"world", "world/fused/bones", "world/fused/joints", "world/fused/occluded", "world/views/0/joints"} <= paths
    assert {f"world/cameras/{c}" for c in scene.camera_ids} <= paths
    occluded = [k for p, _, k in fake.logged if p == "world/fused/occluded"]
    assert [len(k["args"][0]) for k in occluded] == list(scene.occluded.sum(axis=1))


def test_rerun_missing_is_a_clear_error(monkeypatch, scene):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun → ImportError
    from skelfuse.viz.rerun_view import record

    with pytest.raises(sf.InputValueError, match=r"pip install 'skelfuse\[viz\]'"):
        record(scene, "x.rrd")


def test_fused_frames_scene():
    p = np.zeros((2, 32, 3))
    p[:, 3] = [0, -500, 0]
    c = np.full((2, 32), 2.0)
    c[1, 7] = 1.0
    s = scene_from_fused_frames(p, c, np.array([0, 33_333]), sf.K4ABT_32)
    assert s.views_mm is None and s.occluded[1, 7] and s.occluded.sum() == 1


def test_cli_view_png(tmp_path, capsys):
    out = tmp_path / "view.png"
    assert main(["view", "sim:walk:1", "-o", str(out), "--frame", "5"]) == 0
    assert out.exists() and "frame 5 of 30" in capsys.readouterr().out
    assert main(["view", "sim:walk:1", "-o", str(tmp_path / "view.mp4")]) == 2
    assert main(["view"]) == 2
    # --rig takes a simulator rig's name, as the other commands do, and says what it takes otherwise.
    assert main(["view", "sim:walk:1", "--rig", "ring:4", "-o", str(out), "--frame", "5"]) == 0
    capsys.readouterr()
    assert main(["view", "sim:walk:1", "--rig", "paper9", "-o", str(out)]) == 2
    assert "expected a rig file (.json, from skelfuse calibrate) or a simulator rig name" in capsys.readouterr().err


def test_cli_view_live_from_a_publisher(tmp_path, capsys):
    """``skelfuse view --live`` against a ZeroMQ publisher on loopback sending the server's fused frames."""
    import threading
    import time

    import zmq

    from skelfuse.net.published import TOPIC, FusedMessage, encode_fused
    from skelfuse.export.rotations import BodyAxes, rest_pose

    pose = rest_pose(sf.K4ABT_32, BodyAxes.make([0, -1, 0], [0, 0, -1])).astype(np.float32) + [0, -900, 2000]
    context = zmq.Context.instance()
    pub = context.socket(zmq.PUB)
    port = pub.bind_to_random_port("tcp://127.0.0.1")
    stop = threading.Event()

    def publish():
        t = 0
        while not stop.is_set():
            msg = FusedMessage(t * 33_333, 1, pose, np.full(32, 2.0, np.float32), 3, 0, 0)
            pub.send_multipart([TOPIC, encode_fused(msg)])
            t += 1
            time.sleep(0.02)

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    out = tmp_path / "live.png"
    try:
        assert main(["view", "--live", f"tcp://127.0.0.1:{port}", "--seconds", "1.0", "-o", str(out)]) == 0
    finally:
        stop.set()
        thread.join()
        pub.close(linger=0)
    assert out.exists() and "wrote" in capsys.readouterr().out


def test_cli_view_live_into_rerun(monkeypatch, tmp_path, capsys):
    """``skelfuse view --live ... -o x.rrd`` logs each received frame to rerun as it arrives."""
    import threading
    import time

    import zmq

    from skelfuse.export.rotations import BodyAxes, rest_pose
    from skelfuse.net.published import TOPIC, FusedMessage, encode_fused

    fake = _FakeRerun()
    monkeypatch.setitem(sys.modules, "rerun", fake)
    pose = rest_pose(sf.K4ABT_32, BodyAxes.make([0, -1, 0], [0, 0, -1])).astype(np.float32)
    pub = zmq.Context.instance().socket(zmq.PUB)
    port = pub.bind_to_random_port("tcp://127.0.0.1")
    stop = threading.Event()

    def publish():
        t = 0
        while not stop.is_set():
            confidence = np.full(32, 2.0, np.float32)
            confidence[9] = 1.0  # one predicted joint
            pub.send_multipart([TOPIC, encode_fused(FusedMessage(t, 1, pose, confidence, 3, 0, 0))])
            t += 33_333
            time.sleep(0.02)

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    try:
        out = str(tmp_path / "live.rrd")
        assert main(["view", "--live", f"tcp://127.0.0.1:{port}", "--seconds", "0.8", "-o", out]) == 0
    finally:
        stop.set()
        thread.join()
        pub.close(linger=0)
    assert fake.saved == [out]
    occluded = [k["args"][0] for p, _, k in fake.logged if p == "world/fused/occluded"]
    assert occluded and all(len(points) == 1 for points in occluded)
    assert fake.times[0] == 0.0 and all(b > a for a, b in zip(fake.times, fake.times[1:]))
