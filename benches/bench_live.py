"""Load benchmark of the live system on loopback: the server as its own process, fed in real time.

    python benches/bench_live.py [--seconds 20]

Two scenarios (the issue asks for 60 s each; the default here is shorter because this machine has 2
cores shared with other work — pass ``--seconds 60`` for the full run):

* ``ring:8``: 8 cameras × 30 fps × 2 people;
* ``paper3@120``: 3 cameras at 120 fps, 1 person.

One load-generator thread in this process plays every camera of the simulated rig in real time
(one PUSH socket per camera, as separate capture nodes would have; on 2 cores, 8 node processes
would measure the scheduler more than the server), and a subscriber here receives the fused
frames. Reported per scenario:

* end-to-end latency, capture send → fused publish, p50 / p99 (ms; one host, one clock);
* server time beyond the matcher's wait: last frame of a complete tick received → its fused
  frames published, p50 / p99 (ms) — the issue's goal is p99 ≤ 2 ms;
* server CPU (% of one core, from /proc), frames sent / accepted / lost (queue, sequence gaps,
  refused), ticks expected vs fused.

Ratios printed: server p99 against the 2 ms goal and against the frame period (the budget).
Nothing here is asserted: it is a measurement, not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
import zmq

from skelfuse import _core
from skelfuse.net import Subscriber
from skelfuse.net.sources import SimScene

GOAL_SERVER_P99_MS = 2.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process (s), from /proc."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def generate(scene: SimScene, bind: str, seconds: float, stop: threading.Event, sent: list[int]) -> None:
    """Send every camera's frames at their real times for `seconds` (one socket per camera)."""
    context = zmq.Context.instance()
    sockets = []
    for _ in scene.rig.camera_ids:
        s = context.socket(zmq.PUSH)
        s.setsockopt(zmq.SNDHWM, 1000)
        s.setsockopt(zmq.LINGER, 0)
        s.connect(bind)
        sockets.append(s)
    period_s = scene.period_us / 1e6
    n0 = int(time.time() / period_s) + 1
    n_end = n0 + int(seconds / period_s)
    try:
        for n in range(n0, n_end):
            wait = n * period_s - time.time()
            if wait > 0 and stop.wait(wait):
                break
            for k, cid in enumerate(scene.rig.camera_ids):
                frame = scene.camera_frame(k, n)
                if frame is None:
                    continue
                device_us, ids, pos, conf = frame
                # Sequence numbers count frames sent (a frame the simulated camera dropped is not a network loss).
                data = _core.encode_wire_frame(cid, sent[k], device_us, time.time_ns() // 1000, pos, conf, ids)
                sockets[k].send(data, copy=False)
                sent[k] += 1
    finally:
        for s in sockets:
            s.close()


def run_scenario(name: str, rig: str, fps: float, people: int, seconds: float) -> dict:
    scene = SimScene(rig, "walk", 0, fps, people)
    bind, publish = f"tcp://127.0.0.1:{free_port()}", f"tcp://127.0.0.1:{free_port()}"
    status_path = os.path.join(tempfile.mkdtemp(prefix="bench_live_"), "status.json")
    main = "import sys; from skelfuse.cli import main; sys.exit(main(sys.argv[1:]))"
    server = subprocess.Popen(
        [sys.executable, "-c", main, "serve", "--rig", rig, "--fps", str(fps), "--bind", bind, "--publish", publish,
         "--status-json", status_path, "--seconds", str(seconds + 6), "--quiet"],
        stdout=subprocess.DEVNULL,
    )
    sent = [0] * scene.rig.num_cameras
    latency: list[float] = []
    try:
        time.sleep(2.0)  # server start-up (imports)
        with Subscriber(publish, queue_frames=100_000) as sub:
            time.sleep(0.3)
            stop = threading.Event()
            gen = threading.Thread(target=generate, args=(scene, bind, seconds, stop, sent), daemon=True)
            cpu0, wall0 = cpu_seconds(server.pid), time.time()
            gen.start()
            idle_after_end = 0
            while idle_after_end < 3:  # until the generator ended and nothing came for 3 × 100 ms
                m = sub.recv(100)
                if m is not None:
                    latency.append(m.latency_ms)
                elif not gen.is_alive():
                    idle_after_end += 1
            cpu = (cpu_seconds(server.pid) - cpu0) / (time.time() - wall0)
        server.wait(timeout=seconds + 30)
    finally:
        if server.poll() is None:
            server.kill()
            server.wait()
    status = json.loads(open(status_path).read())
    cams = status["cameras"].values()
    accepted = sum(c["frames"] for c in cams)
    lost = sum(c["lost"] + c["overflowed"] + c["rejected"] for c in cams) + status["ingest_dropped"]
    ticks_expected = int(seconds * fps)
    return {
        "name": name,
        "cameras": scene.rig.num_cameras,
        "fps": fps,
        "people": people,
        "seconds": seconds,
        "latency_p50": float(np.percentile(latency, 50)) if latency else float("nan"),
        "latency_p99": float(np.percentile(latency, 99)) if latency else float("nan"),
        "server_p50": status["server_ms_p50"],
        "server_p99": status["server_ms_p99"],
        "cpu_percent": 100 * cpu,
        "sent": sum(sent),
        "accepted": accepted,
        "lost": lost,
        "not_received": sum(sent) - accepted,
        "ticks_expected": ticks_expected,
        "fused_messages": status["fused"],
        "subscriber_received": len(latency),
        "deadline_ticks": status["deadline_ticks"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="length of each scenario (the issue: 60)")
    args = parser.parse_args()
    results = [
        run_scenario("ring:8 x 30 fps x 2 people", "ring:8", 30.0, 2, args.seconds),
        run_scenario("paper3 @ 120 fps x 1 person", "paper3", 120.0, 1, args.seconds),
    ]
    print(f"\nlive load benchmark, {args.seconds:.0f} s per scenario, loopback, {os.cpu_count()} cores (shared)\n")
    head = f"{'scenario':30s} {'e2e p50':>8s} {'e2e p99':>8s} {'srv p50':>8s} {'srv p99':>8s} {'p99/goal':>8s} {'p99/period':>10s} {'CPU %':>6s} {'sent':>7s} {'lost':>5s} {'fused':>7s}"
    print(head)
    for r in results:
        period_ms = 1000 / r["fps"]
        print(
            f"{r['name']:30s} {r['latency_p50']:8.2f} {r['latency_p99']:8.2f} {r['server_p50']:8.2f} {r['server_p99']:8.2f} "
            f"{r['server_p99'] / GOAL_SERVER_P99_MS:8.2f} {r['server_p99'] / period_ms:10.3f} {r['cpu_percent']:6.1f} "
            f"{r['sent']:7d} {r['lost'] + r['not_received']:5d} {r['fused_messages']:7d}"
        )
    print("\n(ms; e2e = capture send -> fused publish; srv = last frame of a complete tick received -> published;")
    print(" lost = queue drops + sequence gaps + refused + sent but never accepted; fused = fused frames published, one per person per tick)")
    print(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
