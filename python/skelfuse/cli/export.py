"""``skelfuse export``: fuse a session and write it as BVH (avatars, Blender), CSV or JSON."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "export",
        help="fuse a session and write the fused skeleton as BVH (Blender, avatars), CSV or JSON",
        description=(
            "Fuse every tick of a session (a .mcap session file or sim:MOTION[:SECONDS[:SEED]]) with --method "
            "or --model and write the fused skeleton. bvh: joint rotations that stay continuous over time, "
            "Y-up, the person's rest pose a T-pose facing +z; by default every joint carries its offset too so "
            "forward kinematics reproduces the fused positions exactly (--translations root for the classic "
            "rotation-only layout avatar retargeting wants). csv/json: world positions in mm, per-joint "
            "confidence, and with --rotations each joint's K4ABT-convention orientation quaternion (w, x, y, z)."
        ),
        epilog=(
            "Examples:\n"
            "  skelfuse export bvh session.mcap -o take1.bvh\n"
            "  skelfuse export bvh sim:walk:10 -o walk.bvh --translations root --units m\n"
            "  skelfuse export csv session.mcap -o fused.csv --model model.safetensors --rotations\n"
            "  skelfuse export json session.mcap -o fused.json"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("format", choices=("bvh", "csv", "json"), help="output format")
    p.add_argument("session", help="session file (.mcap) or sim:MOTION[:SECONDS[:SEED]]")
    p.add_argument("-o", "--output", required=True, help="output file")
    p.add_argument(
        "--method",
        default="robust",
        choices=("mean", "confidence", "robust"),
        help="fuser when no --model (default %(default)s)",
    )
    p.add_argument("--model", default=None, help="fusion model (.safetensors) from skelfuse train")
    p.add_argument("--rig", default=None, help="rig JSON replacing the session's")
    p.add_argument(
        "--translations",
        default="all",
        choices=("all", "root"),
        help="bvh: position channels on every joint (exact positions, default) or on the root only",
    )
    p.add_argument(
        "--units",
        default="cm",
        choices=("mm", "cm", "m"),
        help="bvh length unit (default %(default)s; Blender: cm with scale 0.01, or m)",
    )
    p.add_argument("--rotations", action="store_true", help="csv/json: add each joint's orientation quaternion")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ..export.fused import fuse_session
    from ._sessions import load_session

    steps = tqdm(total=3, desc="export", unit="step")
    session = load_session(args.session, rig_path=args.rig)
    method = args.method
    if args.model:
        from .. import FusionModel

        method = FusionModel.load(args.model)
    steps.set_postfix_str("fusing")
    fused = fuse_session(session, method)
    steps.update()
    rotations = fused.rotations() if args.format == "bvh" or args.rotations else None
    steps.set_postfix_str("writing")
    steps.update()
    if args.format == "bvh":
        from ..export.bvh import rigid_fk_error_mm, write_bvh

        filled = fused.filled()
        write_bvh(
            args.output,
            filled,
            rotations,
            frame_time_s=fused.frame_time_s,
            translations=args.translations,
            units=args.units,
        )
        note = ""
        if args.translations == "root":
            err = rigid_fk_error_mm(filled, rotations)
            note = f"; rigid layout: joints land {float(err.mean()):.1f} mm (mean) / {float(err.max()):.1f} mm (max) from the fused positions"
    else:
        from ..export.tabular import write_csv, write_json

        quats = None if rotations is None else rotations.k4abt_quaternions()
        if args.format == "csv":
            write_csv(args.output, fused.positions, fused.confidence, fused.timestamps_us, fused.topology, quats)
        else:
            write_json(
                args.output,
                fused.positions,
                fused.confidence,
                fused.timestamps_us,
                fused.topology,
                quats,
                world_frame=getattr(fused.rig, "world_frame", "unknown"),
                frame_rate_hz=1.0 / fused.frame_time_s,
            )
        note = ""
    steps.update()
    steps.close()
    missing = float(100 * (~(fused.positions == fused.positions).all(axis=-1)).mean())
    print(
        f"wrote {args.output}: {len(fused.positions)} frames at {1 / fused.frame_time_s:.1f} fps, "
        f"{missing:.1f}% of joints unseen by any camera{note}"
    )
    return 0
