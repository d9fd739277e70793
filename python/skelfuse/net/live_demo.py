"""``skelfuse demo --live``: the live system on one machine — three simulated capture nodes (real
processes), the fusion server with its status line, and a subscriber that scores the fused skeletons
against the simulator's truth."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
from typing import Any

import numpy as np

#: Longest wait (s) for the capture nodes to start (import, simulate their scene) and the first fused frame.
STARTUP_TIMEOUT_S = 30.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start_node(camera_id: int, bind: str, rig: str, motion: str, seed: int, people: int, seconds: float) -> subprocess.Popen:
    main = "import sys; from skelfuse.cli import main; sys.exit(main(sys.argv[1:]))"
    args = ["capture", "--camera", str(camera_id), "--server", bind, "--source", "sim", "--rig", rig, "--motion", motion,
            "--seed", str(seed), "--people", str(people), "--seconds", str(seconds), "--quiet"]
    return subprocess.Popen([sys.executable, "-c", main, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def run_live_demo(seconds: float = 10.0, *, rig: str = "paper3", motion: str = "walk", seed: int = 0, people: int = 1,
                  method: str = "robust", status_line: bool = True) -> dict[str, Any]:
    """Run the live system on loopback for ``seconds`` after the first fused frame; return a summary.

    The summary: fused frames received, people seen, per-person median error (mm, mean over joints)
    against the simulator's truth (and the same ignoring left/right labels, i.e. the better of the
    skeleton and its mirror image: how much is the fuser's mirrored-view decision), end-to-end latency p50/p99 (ms, node send → server publish) and
    the server's final status (:meth:`~skelfuse.net.status.ServerStats.as_dict`).
    """
    from . import FusionServer, ServerConfig, Subscriber
    from .association import mirror_permutation
    from .sources import SimScene

    scene = SimScene(rig, motion, seed, 30.0, people)
    bind, publish = f"tcp://127.0.0.1:{_free_port()}", f"tcp://127.0.0.1:{_free_port()}"
    server = FusionServer(scene.rig, bind, publish, ServerConfig(method=method))
    stop = threading.Event()
    thread = threading.Thread(target=server.run, kwargs={"stop": stop, "status_line": status_line}, daemon=True)
    thread.start()
    node_seconds = seconds + STARTUP_TIMEOUT_S  # bounded: nodes stop by themselves even if this process dies
    nodes = [_start_node(cid, bind, rig, motion, seed, people, node_seconds) for cid in scene.rig.camera_ids]
    errors: dict[int, list[float]] = {}
    errors_any_labels: dict[int, list[float]] = {}
    mirror = mirror_permutation(server.topology)
    latency: list[float] = []
    try:
        with Subscriber(publish) as sub:
            end = time.time() + STARTUP_TIMEOUT_S
            while time.time() < end:
                m = sub.recv(200)
                if m is None:
                    continue
                if not latency:
                    end = time.time() + seconds  # the clock starts with the first fused frame
                truth = scene.truth_in_world(scene.frame_index(m.timestamp_us))
                errors.setdefault(m.person_id, []).append(_error_mm(m.positions, truth))
                errors_any_labels.setdefault(m.person_id, []).append(min(_error_mm(m.positions, truth), _error_mm(m.positions[mirror], truth)))
                latency.append(m.latency_ms)
    finally:
        stop.set()
        thread.join(timeout=10)
        for node in nodes:
            if node.poll() is None:
                node.terminate()
            node.wait(timeout=10)
    status = server.stats.as_dict(time.time())
    summary = {
        "fused_frames": sum(len(v) for v in errors.values()),
        "people": sorted(errors),
        "median_error_mm": {pid: float(np.median(v)) for pid, v in errors.items()},
        "median_error_any_labels_mm": {pid: float(np.median(v)) for pid, v in errors_any_labels.items()},
        "latency_ms_p50": float(np.percentile(latency, 50)) if latency else float("nan"),
        "latency_ms_p99": float(np.percentile(latency, 99)) if latency else float("nan"),
        "server": status,
    }
    if status_line:
        _print_summary(summary)
    return summary


def _error_mm(positions: np.ndarray, people_in_world: np.ndarray) -> float:
    """Mean joint error (mm) against the nearest true person."""
    return min(float(np.nanmean(np.linalg.norm(positions - t, axis=-1))) for t in people_in_world)


def _print_summary(summary: dict[str, Any]) -> None:
    print(f"\nlive demo: {summary['fused_frames']} fused frames of {len(summary['people'])} "
          f"{'person' if len(summary['people']) == 1 else 'people'}; end-to-end latency p50 "
          f"{summary['latency_ms_p50']:.1f} ms, p99 {summary['latency_ms_p99']:.1f} ms")
    for pid, err in summary["median_error_mm"].items():
        any_labels = summary["median_error_any_labels_mm"][pid]
        print(f"  person {pid}: median error {err:.1f} mm against the simulator's truth ({any_labels:.1f} mm ignoring left/right labels)")
