"""``skelfuse simulate``: write a simulated multi-camera session (with ground truth) to a file."""

from __future__ import annotations

import argparse
import os

SUFFIXES = (".mcap", ".npz")


def register(subparsers: argparse._SubParsersAction) -> None:
    from ..sim.cameras import CAMERA_HEIGHT_MM, DEFAULT_DEPTH_MODE, DEPTH_MODES, RING_RADIUS_MM
    from ..sim.motion import motion_names

    p = subparsers.add_parser(
        "simulate",
        help="simulate K Azure Kinects tracking one person (with ground truth) and write the session",
        description=(
            "Simulate what several Azure Kinect body trackers report of one person: per-camera skeletons "
            "in each depth camera's frame (mm), K4ABT confidence levels (NONE/LOW/MEDIUM from field of view, "
            "range and self-occlusion), device timestamps, plus the ground truth in the world frame (y down, "
            "floor at y = 0). The tracker's noise, LOW predictions and confidence shares are fitted to a real "
            "dual Azure Kinect recording (docs/simulator.md)."
        ),
        epilog="Example: skelfuse simulate --rig paper3 --motion walk,squat --seconds 60 --seed 1 -o session.mcap",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--rig", default="paper3",
                   help="paper3 (three cameras around the person), ring:N, dual_real (the real dual recording's "
                        "geometry), single, or a rig JSON file (skelfuse calibrate's output)")
    p.add_argument("--motion", default="walk",
                   help=f"motion name, comma-separated names played in sequence, or a .bvh file; names: {', '.join(motion_names())}")
    p.add_argument("--seconds", type=float, default=10.0, help="length of the session (s)")
    p.add_argument("--fps", type=float, default=30.0, help="camera frame rate (the tracker runs at 5, 15 or 30)")
    p.add_argument("--seed", type=int, default=0, help="random seed: the same seed gives the same session")
    p.add_argument("--sync", choices=("wired", "unsynchronised"), default="wired",
                   help="wired: shared time base, 160 µs depth offsets; unsynchronised: per-camera clock offset and drift")
    p.add_argument("--height-mm", type=float, default=1750.0, help="the person's body height (mm)")
    p.add_argument("--depth-mode", choices=sorted(DEPTH_MODES), default=DEFAULT_DEPTH_MODE, help="depth mode of named rigs")
    p.add_argument("--radius-mm", type=float, default=RING_RADIUS_MM, help="named rigs: distance of the cameras from the person")
    p.add_argument("--camera-height-mm", type=float, default=CAMERA_HEIGHT_MM, help="named rigs: lens height above the floor")
    p.add_argument("--tilt-deg", type=float, default=None,
                   help="named rigs: pitch every camera down by this angle (default: aim at the body's centre)")
    p.add_argument("--floor-y-mm", type=float, default=None,
                   help="rig files: y of the floor in the rig's y-down world (default 0; e.g. 1000 when the world "
                        "is camera 0's frame and that camera is level, 1 m above the floor)")
    p.add_argument("--tracker", default=None, help="tracker model JSON (default: the one fitted to the real recording)")
    p.add_argument("-o", "--output", required=True, help="output file: .mcap (the session format) or .npz (plain arrays)")
    p.add_argument("--plot", default=None, help="also write a PNG: the rig from above and each camera's confidence over time")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ..errors import InputValueError
    from ..rig import Rig
    from ..sim import make_rig, simulate
    from ..sim.tracker import TrackerModel

    suffix = os.path.splitext(args.output)[1].lower()
    if suffix not in SUFFIXES:
        raise InputValueError(f"--output {args.output}: expected a file ending in {' or '.join(SUFFIXES)}")
    if args.rig.lower().endswith(".json"):
        rig = Rig.load(args.rig)
    else:
        rig = make_rig(args.rig, depth_mode_name=args.depth_mode, radius_mm=args.radius_mm,
                       camera_height_mm=args.camera_height_mm, tilt_down_deg=args.tilt_deg)
    tracker = TrackerModel.load(args.tracker) if args.tracker else None
    steps = ["simulate", "write"] + (["plot"] if args.plot else [])
    with tqdm(total=len(steps), desc="skelfuse simulate", unit="step") as bar:
        bar.set_postfix_str("simulating")
        session = simulate(rig, args.motion, seconds=args.seconds, fps=args.fps, seed=args.seed, sync=args.sync,
                           height_mm=args.height_mm, depth_mode=args.depth_mode, tracker=tracker,
                           floor_y_mm=args.floor_y_mm)
        bar.update()
        bar.set_postfix_str(f"writing {args.output}")
        write_output(session, args.output)
        bar.update()
        if args.plot:
            from ..sim.plots import plot_session

            bar.set_postfix_str(f"plotting {args.plot}")
            plot_session(session, args.plot)
            bar.update()
    shares = [float((session.confidence == level).mean()) for level in (0, 1, 2)]
    print(
        f"wrote {args.output}: {session.num_frames} ticks x {session.num_cameras} cameras, "
        f"NONE {100 * shares[0]:.1f} %, LOW {100 * shares[1]:.1f} %, MEDIUM {100 * shares[2]:.1f} %"
    )
    return 0


def write_output(session, path: str) -> None:
    """Write ``session`` as MCAP (``sf.io.write_session``) or as a plain ``.npz`` of its arrays."""
    if path.lower().endswith(".mcap"):
        from ..io import write_session

        write_session(path, session)
        return
    from ..io.sim_npz import write_simulated_npz

    write_simulated_npz(path, session)
