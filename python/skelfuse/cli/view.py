"""``skelfuse view``: look at a session or a running server in 3D (PNG, GIF or rerun)."""

from __future__ import annotations

import argparse
import os
import time


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "view",
        help="3D view of the cameras, each camera's skeleton and the fused one (PNG, GIF or rerun), from a session or live",
        description=(
            "Draw the cameras, each camera's skeleton (thin, one colour per camera) and the fused skeleton (black), "
            "with the fused joints no camera observed marked as occluded (red). From a session file (fused with "
            "--method or --model) or live from a running 'skelfuse serve' (--live ENDPOINT; the server publishes "
            "fused skeletons only, so live views show the fused skeleton). The output's extension picks the "
            "renderer: .png one frame, .gif an animation (both matplotlib, always available), .rrd a rerun "
            "recording (needs the optional extra: pip install 'skelfuse[viz]'); --spawn opens the rerun viewer."
        ),
        epilog=(
            "Examples:\n"
            "  skelfuse view session.mcap -o session.gif\n"
            "  skelfuse view sim:squat:5 -o squat.png --frame 60\n"
            "  skelfuse view session.mcap --spawn                      (rerun viewer)\n"
            "  skelfuse view --live tcp://127.0.0.1:5556 --seconds 10 -o live.gif"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("session", nargs="?", help="session file (.mcap) or sim:MOTION[:SECONDS[:SEED]]")
    p.add_argument(
        "--live", metavar="ENDPOINT", default=None, help="attach to a server's PUB endpoint instead of a session"
    )
    p.add_argument(
        "-o", "--output", default=None, help="output .png, .gif or .rrd (default: view.gif, or none with --spawn)"
    )
    p.add_argument("--spawn", action="store_true", help="open the rerun viewer (needs rerun-sdk)")
    p.add_argument(
        "--method",
        default="robust",
        choices=("mean", "confidence", "robust"),
        help="fuser when no --model (default %(default)s)",
    )
    p.add_argument("--model", default=None, help="fusion model (.safetensors)")
    p.add_argument("--rig", default=None, help="rig JSON or simulator rig name (paper3, ring:N, dual_real); replaces the session's; live: draws the cameras")
    p.add_argument("--frame", type=int, default=None, help=".png: the frame to draw (default the middle one)")
    p.add_argument("--every", type=int, default=None, help=".gif: draw every N-th frame (default: at most 90 frames)")
    p.add_argument("--seconds", type=float, default=10.0, help="--live: how long to watch (default %(default)s s)")
    p.set_defaults(func=run)


def _kind(output: str | None, spawn: bool) -> str:
    from ..errors import InputValueError

    if output is None:
        return "rerun" if spawn else "gif"
    ext = os.path.splitext(output)[1].lower()
    kinds = {".png": "png", ".gif": "gif", ".rrd": "rerun"}
    if ext not in kinds:
        raise InputValueError(f"--output {output}: expected a .png, .gif or .rrd file")
    return kinds[ext]


def run(args: argparse.Namespace) -> int:
    from ..errors import InputValueError

    if (args.session is None) == (args.live is None):
        raise InputValueError("give either a SESSION or --live ENDPOINT (not both)")
    kind = _kind(args.output, args.spawn)
    output = args.output or ("view.gif" if kind == "gif" else None)
    if args.live:
        scene = _watch(args, kind, output)
    else:
        from ._sessions import load_session
        from ..viz import scene_from_session

        session = load_session(args.session, rig_path=args.rig)
        method = args.method
        if args.model:
            from .. import FusionModel

            method = FusionModel.load(args.model)
        scene = scene_from_session(session, method)
    if scene is None:
        return 0
    title = os.path.basename(args.session or args.live)
    if kind == "png":
        from ..viz.mpl import render_png

        t = render_png(scene, output, args.frame, title=title)
        print(f"wrote {output} (frame {t} of {scene.num_frames})")
    elif kind == "gif":
        from ..viz.mpl import render_gif

        n = render_gif(scene, output, args.every, title=title)
        print(f"wrote {output} ({n} frames of {scene.num_frames})")
    else:
        from ..viz.rerun_view import record

        n = record(scene, output, spawn=args.spawn)
        print(f"logged {n} frames to rerun" + (f" ({output})" if output else ""))
    return 0


def _watch(args: argparse.Namespace, kind: str, output: str | None):
    """Receive fused frames for ``--seconds``; with rerun, log them as they come (returns None), else
    return a scene of them for a PNG/GIF."""
    import numpy as np
    from tqdm import tqdm

    from .. import K4ABT_32
    from ..net import Subscriber
    from ..viz import scene_from_fused_frames
    from ._sessions import rig_from_arg

    rig = rig_from_arg(args.rig) if args.rig else None
    rr = None
    if kind == "rerun":
        from ..viz.rerun_view import _view_coordinates, import_rerun, log_cameras, log_frame

        rr = import_rerun()
        rr.init("skelfuse live", spawn=args.spawn)
        if output:
            rr.save(output)
    frames: list = []
    end = time.time() + args.seconds
    t0_us = None
    with Subscriber(args.live) as sub, tqdm(desc=f"watching {args.live}", unit="frame") as bar:
        while time.time() < end:
            msg = sub.recv(timeout_ms=200)
            if msg is None:
                continue
            bar.update()
            if rr is not None:
                one = scene_from_fused_frames(
                    msg.positions[None], msg.confidence[None], np.array([msg.timestamp_us]), K4ABT_32, rig
                )
                if t0_us is None:
                    t0_us = msg.timestamp_us
                    _view_coordinates(rr, one.up)
                    log_cameras(rr, one)
                log_frame(rr, one, 0, t0_us)
            else:
                frames.append(msg)
    if rr is not None:
        return None
    if not frames:
        from ..errors import InputValueError

        raise InputValueError(
            f"no fused frames arrived from {args.live} in {args.seconds} s (is 'skelfuse serve' running there?)"
        )
    person = frames[0].person_id
    frames = [m for m in frames if m.person_id == person]
    return scene_from_fused_frames(
        np.stack([m.positions for m in frames]),
        np.stack([m.confidence for m in frames]),
        np.array([m.timestamp_us for m in frames]),
        K4ABT_32,
        rig,
    )
