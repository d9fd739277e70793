"""``skelfuse serve --vmc`` end to end on loopback: a simulated capture node, the server, and a real
OSC server receiving the avatar's bones."""

from __future__ import annotations

import threading
import time

import pytest
from net_helpers import free_port, skelfuse_process


def test_serve_sends_vmc_bones_to_an_osc_server():
    pytest.importorskip("pythonosc")
    from pythonosc import dispatcher, osc_server

    bones: list[str] = []
    d = dispatcher.Dispatcher()
    d.map("/VMC/Ext/Bone/Pos", lambda address, *args: bones.append(args[0]))
    osc = osc_server.ThreadingOSCUDPServer(("127.0.0.1", 0), d)
    threading.Thread(target=osc.serve_forever, daemon=True).start()
    ingest, publish = f"tcp://127.0.0.1:{free_port()}", f"tcp://127.0.0.1:{free_port()}"
    server = skelfuse_process(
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
        node = skelfuse_process(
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
