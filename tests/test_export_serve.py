"""``skelfuse serve --vmc`` end to end on loopback: a simulated capture node, the server, and a real
OSC server receiving the avatar's bones."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time

import pytest


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _skelfuse(*args: str) -> subprocess.Popen:
    main = "import sys; from skelfuse.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.Popen([sys.executable, "-c", main, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def test_serve_sends_vmc_bones_to_an_osc_server():
    pytest.importorskip("pythonosc")
    from pythonosc import dispatcher, osc_server

    bones: list[str] = []
    d = dispatcher.Dispatcher()
    d.map("/VMC/Ext/Bone/Pos", lambda address, *args: bones.append(args[0]))
    osc = osc_server.ThreadingOSCUDPServer(("127.0.0.1", 0), d)
    threading.Thread(target=osc.serve_forever, daemon=True).start()
    ingest, publish = f"tcp://127.0.0.1:{_free_port()}", f"tcp://127.0.0.1:{_free_port()}"
    server = _skelfuse(
        "serve",
        "--rig",
        "single",
        "--bind",
        ingest,
        "--publish",
        publish,
        "--seconds",
        "6",
        "--quiet",
        "--vmc",
        f"127.0.0.1:{osc.server_address[1]}",
    )
    node = None
    try:
        time.sleep(1.0)  # the server binds before the node connects
        node = _skelfuse(
            "capture",
            "--camera",
            "0",
            "--server",
            ingest,
            "--source",
            "sim",
            "--rig",
            "single",
            "--seconds",
            "3",
            "--quiet",
        )
        end = time.time() + 15
        while "LeftUpperArm" not in bones and time.time() < end:
            time.sleep(0.1)
    finally:
        for p in (node, server):
            if p is not None:
                p.terminate()
                p.wait(timeout=10)
        osc.shutdown()
        osc.server_close()
    assert "Hips" in bones and "LeftUpperArm" in bones, server.stderr.read().decode()[-2000:]
