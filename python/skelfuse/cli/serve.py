"""``skelfuse serve``: the fusion server — match, associate, fuse, filter, publish, record."""

from __future__ import annotations

import argparse
import textwrap


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "serve",
        help="run the fusion server: fuse the capture nodes' skeletons live and publish them",
        description=textwrap.fill(
            "Receive capture nodes' frames (ZeroMQ PULL), decode and validate them (malformed frames are "
            "counted and dropped, unknown cameras refused), align clocks, group the cameras' frames into ticks "
            "(a tick is fused when every camera arrived or the deadline passed), associate bodies into people "
            "with persistent ids, fuse each person, filter (One-Euro) and publish fused skeletons (ZeroMQ PUB, "
            "read them with skelfuse.net.Subscriber). A status line shows per-camera fps, frame age, drops and "
            "clock offset, the fused fps and the latency p50/p99. Binds loopback only unless a token is given."
        ),
        epilog=(
            "Examples:\n"
            "  skelfuse serve --rig paper3\n"
            "  skelfuse serve --rig rig.json --model model.safetensors --record session.mcap\n"
            "  SKELFUSE_TOKEN=... skelfuse serve --rig rig.json --bind tcp://0.0.0.0:5555 --sync unsynchronised"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--rig", required=True, help="rig JSON file, or a simulator rig name (paper3, ring:N, dual_real, single)")
    p.add_argument("--bind", default="tcp://127.0.0.1:5555", help="ingest endpoint capture nodes connect to (default %(default)s)")
    p.add_argument("--publish", default="tcp://127.0.0.1:5556", help="endpoint fused frames are published on (default %(default)s)")
    p.add_argument("--model", default=None, help="fusion model (.safetensors) made by skelfuse train; default: --method")
    p.add_argument("--method", default="robust", choices=("mean", "confidence", "robust"), help="hand-made fuser when no --model (default %(default)s)")
    p.add_argument("--topology", default="k4abt_32", choices=("k4abt_32", "kinect_v2_25"),
                   help="joints the capture nodes send: Azure Kinect / Femto (32) or Kinect v2 (25) (default %(default)s)")
    p.add_argument("--record", default=None, help="record raw camera frames and the fused output to this session file (.mcap)")
    p.add_argument("--sync", default="wired", choices=("wired", "unsynchronised"),
                   help="wired: cameras share the device clock (daisy chain); unsynchronised: estimate each node's clock offset and drift")
    p.add_argument("--fps", type=float, default=30.0, help="camera frame rate (default %(default)s)")
    p.add_argument("--deadline-ms", type=float, default=None, help="fuse a tick with the views it has after this long (default: one frame period)")
    p.add_argument("--no-filter", action="store_true", help="publish unfiltered fused skeletons (no One-Euro)")
    p.add_argument("--token", default=None, help="shared token capture nodes must present (default: $SKELFUSE_TOKEN); required off loopback")
    p.add_argument("--curve-keys", default=None, metavar="DIR",
                   help="encrypt and authenticate the ingest socket with ZeroMQ CURVE: DIR/server.key_secret and the "
                        "allowed nodes' public keys in DIR/clients/*.key (make them with skelfuse.net.curve.make_keys)")
    p.add_argument("--seconds", type=float, default=None, help="stop after this many seconds (default: run until Ctrl-C)")
    p.add_argument("--status-json", default=None, help="also write the status as JSON to this file every second")
    p.add_argument("--quiet", action="store_true", help="no status line")
    p.add_argument("--vmc", default=None, metavar="HOST:PORT",
                   help="also drive a VR avatar: VMC protocol over OSC/UDP (receivers listen on 39539)")
    p.add_argument("--lsl", default=None, metavar="NAME",
                   help="also publish a Lab Streaming Layer stream NAME (type Mocap; needs skelfuse[lsl])")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import signal
    import threading

    from .. import K4ABT_32, KINECT_V2_25
    from ..net import FusionServer, ServerConfig, auth, resolve_rig

    rig = resolve_rig(args.rig)
    method = args.method
    if args.model:
        from .. import FusionModel

        method = FusionModel.load(args.model)
    config = ServerConfig(
        fps=args.fps,
        sync=args.sync,
        deadline_us=None if args.deadline_ms is None else int(args.deadline_ms * 1000),
        method=method,
        topology={"k4abt_32": K4ABT_32, "kinect_v2_25": KINECT_V2_25}[args.topology],
        token=auth.resolve_token(args.token),
        curve_keys=args.curve_keys,
        record=args.record,
        filter=None if args.no_filter else ServerConfig().filter,
    )
    server = FusionServer(rig, args.bind, args.publish, config)
    _quiet_garbage_collector()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    from ..export.live import start_outputs

    outputs = start_outputs(args.publish, vmc=args.vmc, lsl=args.lsl, rig=rig, topology=config.topology, fps=args.fps)
    try:
        server.run(seconds=args.seconds, stop=stop, status_json=args.status_json, status_line=not args.quiet)
    finally:
        if outputs is not None:
            print(outputs.stop())
    return 0


def _quiet_garbage_collector() -> None:
    """Move everything allocated at start-up out of the collector's sight and collect young objects
    less often, so that collections over the imported modules do not add pauses to the frame loop
    (a process-wide setting, hence here and not in FusionServer)."""
    import gc

    gc.collect()
    gc.freeze()
    gc.set_threshold(20_000, 20, 100)
