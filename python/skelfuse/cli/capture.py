"""``skelfuse capture``: one capture node — read a camera (or the simulator, or a file) and PUSH its frames."""

from __future__ import annotations

import argparse
import textwrap


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "capture",
        help="run a capture node: send one camera's skeletons (live, simulated or replayed) to a fusion server",
        description=textwrap.fill(
            "Send one camera's body-tracking frames to a 'skelfuse serve' fusion server over ZeroMQ (PUSH), "
            "one wire frame per camera frame (docs/wire-format.md). The node reconnects by itself when the "
            "server restarts; frames that cannot be sent at once are dropped and counted. Sources: 'sim' (the "
            "simulator in real time: nodes started with the same --rig, --motion, --seed and --people see the "
            "same people, each from its own camera), 'replay FILE' (a session .mcap or a recording, at the "
            "recorded pace or faster), 'k4a' (a live Azure Kinect through pykinect-azure)."
        ),
        epilog=(
            "Examples:\n"
            "  skelfuse capture --camera 0 --server tcp://127.0.0.1:5555 --source sim --rig paper3\n"
            "  skelfuse capture --camera 1 --server tcp://10.0.0.5:5555 --source replay session.mcap --token $TOKEN\n"
            "  skelfuse capture --camera 2 --server tcp://10.0.0.5:5555 --source k4a --device 0"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--camera", type=int, required=True, help="this camera's id in the rig (the id the server expects)")
    p.add_argument("--server", default="tcp://127.0.0.1:5555", help="the server's ingest endpoint (default %(default)s)")
    p.add_argument("--source", nargs="+", default=["sim"], metavar="SRC",
                   help="sim | replay FILE | k4a (default: sim)")
    p.add_argument("--token", default=None, help="shared token when the server requires one (default: $SKELFUSE_TOKEN)")
    p.add_argument("--curve-key", default=None, metavar="FILE", help="this node's CURVE key pair (.key_secret), for a server with --curve-keys")
    p.add_argument("--curve-server-key", default=None, metavar="FILE", help="the server's public CURVE key (server.key)")
    p.add_argument("--seconds", type=float, default=None, help="stop after this many seconds (default: run until Ctrl-C / end of file)")
    sim = p.add_argument_group("sim source")
    sim.add_argument("--rig", default="paper3", help="simulator rig name or rig JSON (default %(default)s)")
    sim.add_argument("--motion", default="walk", help="simulated motion (default %(default)s)")
    sim.add_argument("--seed", type=int, default=0, help="simulation seed (default %(default)s)")
    sim.add_argument("--people", type=int, default=1, help="simulated people, 1..4 (default %(default)s)")
    sim.add_argument("--fps", type=float, default=30.0, help="frame rate (default %(default)s)")
    sim.add_argument("--clock-offset-ms", type=float, default=0.0, help="make this node's device clock read late by this much (fault injection)")
    sim.add_argument("--clock-drift-ppm", type=float, default=0.0, help="make this node's device clock drift (fault injection)")
    rep = p.add_argument_group("replay source")
    rep.add_argument("--speed", type=float, default=1.0, help="replay speed; 0 = as fast as possible (default %(default)s)")
    rep.add_argument("--start-at", type=float, default=None,
                     help="Unix time to start the replay at (give all nodes the same); a node started after it joins at "
                          "the frame due now, the frames it missed are not sent")
    rep.add_argument("--anchor-us", type=int, default=None,
                     help="device timestamp sent at --start-at (default: the session's first; give all nodes the same when "
                          "replaying separate files); frames before it are not sent")
    rep.add_argument("--loop", action="store_true", help="replay the file forever")
    p.add_argument("--device", type=int, default=0, help="k4a source: device index (default %(default)s)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def make_source(args: argparse.Namespace):  # noqa: ANN201 - an iterator of SourceFrame
    """The frame iterator the arguments ask for."""
    from ..errors import InputValueError
    from ..net import resolve_rig
    from ..net import sources

    kind, rest = args.source[0], args.source[1:]
    if kind == "sim":
        rig = args.rig if not args.rig.endswith(".json") else resolve_rig(args.rig)
        scene = sources.SimScene(rig, args.motion, args.seed, args.fps, args.people)
        camera_index = scene.rig.index_of(args.camera)
        return sources.sim_source(scene, camera_index, clock_offset_us=int(args.clock_offset_ms * 1000), clock_drift_ppm=args.clock_drift_ppm)
    if kind == "replay":
        if len(rest) != 1:
            raise InputValueError("--source replay: expected one FILE, e.g. --source replay session.mcap")
        return sources.replay_source(rest[0], args.camera, speed=args.speed, start_s=args.start_at, anchor_us=args.anchor_us, loop=args.loop)
    if kind == "k4a":
        return sources.k4a_source(args.device)
    raise InputValueError(f"--source {kind!r}: expected sim, replay FILE or k4a")


def run(args: argparse.Namespace) -> int:
    import signal
    import sys
    import threading

    from ..net import CaptureNode, auth

    token = auth.resolve_token(args.token)
    source = make_source(args)
    if (args.curve_key is None) != (args.curve_server_key is None):
        from ..errors import InputValueError

        raise InputValueError("--curve-key and --curve-server-key go together (this node's key pair and the server's public key)")
    curve = (args.curve_key, args.curve_server_key) if args.curve_key else None
    node = CaptureNode(args.camera, args.server, token=token, curve=curve)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        stats = node.run(source, seconds=args.seconds, stop=stop, progress=not args.quiet)
    finally:
        node.close()
    print(f"camera {args.camera}: sent {stats.sent} frames, dropped {stats.dropped}", file=sys.stderr)
    return 0
