"""End to end on loopback: real processes (3 simulated capture nodes, the server) and a subscriber.

One node is killed midway and restarted; the server is killed with -9 while recording.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
import warnings

import numpy as np
import pytest
import skelfuse as sf
from net_helpers import free_port, skelfuse_process
from skelfuse.net import Subscriber
from skelfuse.net.sources import SimScene

PERIOD_US = 33_333
SIM_SECONDS = 20.0  # the capture CLI's default scene length; the test's scene must be the same


def capture(camera: int, server: str, seconds: float) -> subprocess.Popen:
    return skelfuse_process("capture", "--camera", str(camera), "--server", server, "--source", "sim", "--rig", "paper3", "--seed", "3", "--seconds", str(seconds), "--quiet")


def collect_with_restart(sub: Subscriber, kill, restart, *, before: int = 30, down_s: float = 1.0, after: int = 30, timeout_s: float = 30.0) -> tuple[list, int, int]:
    """Receive fused frames; kill a node once `before` 3-view frames came, restart it `down_s` later,
    stop once `after` 3-view frames came after the restart. Returns (frames, kill index, restart index)."""
    out, end = [], time.time() + timeout_s
    killed_at = restarted_at = None
    full = 0
    while time.time() < end:
        m = sub.recv(100)
        if m is None:
            continue
        out.append(m)
        full += m.num_cameras == 3
        if killed_at is None and full >= before:
            kill()
            killed_at, kill_time, full = len(out), time.time(), 0
        elif killed_at is not None and restarted_at is None and time.time() - kill_time >= down_s:
            restart()
            restarted_at, full = len(out), 0
        elif restarted_at is not None and full >= after:
            break
    assert restarted_at is not None and full >= after, f"timed out: {len(out)} fused frames, {full} with 3 views after the restart"
    return out, killed_at, restarted_at


@pytest.fixture(scope="module")
def scene():
    return SimScene("paper3", seed=3, seconds=SIM_SECONDS)


def test_three_nodes_one_killed_and_restarted(tmp_path, scene):
    bind, pub = f"tcp://127.0.0.1:{free_port()}", f"tcp://127.0.0.1:{free_port()}"
    record, status = tmp_path / "live.mcap", tmp_path / "status.json"
    server = skelfuse_process("serve", "--rig", "paper3", "--bind", bind, "--publish", pub, "--record", str(record), "--status-json", str(status), "--seconds", "40", "--quiet")
    nodes = {k: capture(k, bind, 40) for k in range(3)}
    procs = [server, *nodes.values()]
    try:
        with Subscriber(pub) as sub:
            def restart():
                nodes[1] = capture(1, bind, 40)
                procs.append(nodes[1])

            received, killed_at, restarted_at = collect_with_restart(sub, lambda: nodes[1].send_signal(signal.SIGKILL), restart)
        server.send_signal(signal.SIGTERM)  # a clean stop: the recording is closed
        server.wait(timeout=20)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    assert server.returncode == 0, server.stderr.read().decode()[-2000:]
    assert len(received) > 100
    used = np.array([m.num_cameras for m in received])
    ticks = np.array([m.timestamp_us // PERIOD_US for m in received])
    # Fused frames keep coming: 2 views while node 1 is dead (within one tick of the kill), 3 after
    # it is back; no tick is missing anywhere.
    # (A view may also miss a tick when the machine is overloaded, hence "<= 2" and shares.)
    assert (used[killed_at + 1 : restarted_at] <= 2).all() and (used[killed_at + 1 : restarted_at] == 2).mean() > 0.8
    assert (used[restarted_at:] == 2).sum() >= 10 and (used[-10:] == 3).mean() >= 0.8
    missing = sorted(set(range(ticks[0], ticks[-1] + 1)) - set(ticks.tolist()))
    assert not missing, (missing, [int(t - ticks[0]) for t in missing], killed_at, restarted_at, json.loads(status.read_text()))
    assert {m.person_id for m in received} == {1}

    # The nodes simulated what this process simulates (same code, same seed): else the comparison
    # below would measure two different scenes, not the server.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        recorded = sf.io.read_session(record).cameras[0]
    for row in range(0, len(recorded.timestamps_us), 25):
        n = int(recorded.timestamps_us[row] // PERIOD_US)
        np.testing.assert_array_equal(recorded.positions[row], scene.camera_frame(0, n)[2][0], err_msg="node and test scenes differ")

    # Accuracy against the simulator's truth stays within the fuser's bound: the same fuser and
    # filter run offline on the same frames with every view (the live server loses views, not precision).
    # Left/right labelling is the fuser's own business (its mirrored-view fix, tested with the fuser)
    # and depends on its history, which live and offline runs start at different ticks: score both
    # label-agnostically, per frame the better of the skeleton and its mirror image.
    from skelfuse.net.association import mirror_permutation

    mirror = mirror_permutation(sf.K4ABT_32)
    live = np.array([label_agnostic_error(m.positions, scene.truth_in_world(t)[0], mirror) for m, t in zip(received, ticks)])
    offline = offline_errors(scene, ticks, without_camera_1=used == 2, mirror=mirror)
    assert np.median(live) <= 1.15 * np.median(offline) + 5.0, (np.median(live), np.median(offline))

    # Nothing lost in the recording: every frame the server accepted, and every fused frame.
    stats = json.loads(status.read_text())
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a cleanly stopped server leaves a closed file
        session = sf.io.read_session(record)
    for cid, info in session.frame_info.items():
        assert len(info) == stats["cameras"][str(cid)]["frames"]
    assert stats["cameras"]["1"]["restarts"] == 1
    assert len(session.fused.timestamps_us) == stats["fused"]
    assert set(ticks.tolist()) <= set((session.fused.timestamps_us // PERIOD_US).tolist())


def label_agnostic_error(positions: np.ndarray, truth: np.ndarray, mirror: np.ndarray) -> float:
    """Mean joint error (mm) of the skeleton or of its left/right mirror image, whichever is smaller."""
    return min(float(np.nanmean(np.linalg.norm(p - truth, axis=-1))) for p in (positions, positions[mirror]))


def offline_errors(scene: SimScene, ticks: np.ndarray, without_camera_1: np.ndarray, mirror: np.ndarray) -> np.ndarray:
    """Error of the same fuser and filter on the same ticks and views (camera 1 left out where it was dead)."""
    from skelfuse.one_euro import OneEuroFilter

    fuser, filt, errors = sf.Fuser(scene.rig, "robust"), OneEuroFilter(), []
    for n, drop_1 in zip(ticks.tolist(), without_camera_1.tolist()):
        pos = np.zeros((3, 32, 3), np.float32)
        conf = np.zeros((3, 32), np.uint8)
        for k in (0, 2) if drop_1 else (0, 1, 2):
            frame = scene.camera_frame(k, n)
            if frame is not None and len(frame[1]):
                pos[k], conf[k] = frame[2][0], frame[3][0]
        fused = filt(fuser.fuse(pos, conf).positions, n * PERIOD_US / 1e6)
        errors.append(label_agnostic_error(fused, scene.truth_in_world(n)[0], mirror))
    return np.array(errors)


def test_server_killed_with_sigkill_while_recording_leaves_a_readable_file(tmp_path):
    bind, pub = f"tcp://127.0.0.1:{free_port()}", f"tcp://127.0.0.1:{free_port()}"
    record = tmp_path / "crash.mcap"
    server = skelfuse_process("serve", "--rig", "paper3", "--bind", bind, "--publish", pub, "--record", str(record), "--seconds", "20", "--quiet")
    nodes = [capture(k, bind, 20) for k in range(3)]
    try:
        deadline = time.time() + 15
        while time.time() < deadline and (not record.exists() or record.stat().st_size < 100_000):
            time.sleep(0.1)
        server.send_signal(signal.SIGKILL)
        server.wait(timeout=10)
    finally:
        for p in [server, *nodes]:
            if p.poll() is None:
                p.kill()
                p.wait()
    with pytest.warns(sf.io.TruncatedSessionWarning):
        session = sf.io.read_session(record)
    assert session.truncated and session.num_frames() > 30
    assert session.fused is not None and len(session.fused.timestamps_us) > 10
    assert session.bytes_used <= os.path.getsize(record)


def test_live_demo_runs_and_scores_against_the_truth():
    from skelfuse.net.live_demo import run_live_demo

    summary = run_live_demo(2.0, people=2, status_line=False)
    assert summary["people"] == [1, 2] and summary["fused_frames"] > 80  # 2 s × 30 fps × 2 people = 120
    # (left/right labels are the fuser's mirrored-view decision, scored by the fuser's own tests)
    assert all(err < 80 for err in summary["median_error_any_labels_mm"].values()), summary
    assert summary["server"]["malformed"] == 0
