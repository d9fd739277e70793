"""``skelfuse convert``: between K4ABT CSV, offline_processor JSON, NTU, BVH and the session format."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..io.recording import Recording


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "convert",
        help="convert recordings between K4ABT CSV, offline_processor JSON, NTU .skeleton, BVH and .mcap sessions",
        description=(
            "Read one or more recordings and write them in the format OUT's name says: .mcap (a session, "
            "any number of cameras: several inputs become cameras 0, 1, ... in the order given), .json "
            "(offline_processor layout plus per-joint confidence) or .csv / a folder (K4ABT CSV: positions "
            "and orientations). NTU .skeleton, .bvh, skelfuse export's fused .csv/.json (one world-frame "
            "\"camera\") and skelfuse simulate's .npz (its cameras; not its truth or rig) are read-only. "
            "BVH clips are mapped onto the 32 "
            "K4ABT joints in a y-down world frame. Every body of every frame is kept."
        ),
        epilog=(
            "Examples:\n"
            "  skelfuse convert data/01_master data/01_sub set01.mcap\n"
            "  skelfuse convert set01.mcap --camera 1 sub.json\n"
            "  skelfuse convert walk.bvh walk.mcap"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("inputs", nargs="+", metavar="IN", help="input file(s) or K4ABT CSV folder(s)")
    p.add_argument("output", metavar="OUT", help="output file: .mcap, .json, .csv, or a folder for CSV")
    p.add_argument("--camera", default=None, help="keep only this camera label (as 'skelfuse info' shows it)")
    p.add_argument("--rig", default=None, help="rig JSON to store in an .mcap output (skelfuse calibrate's output)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ..errors import InputValueError
    from ..io.formats import read_recordings, write_recordings
    from ..rig import Rig

    recordings: dict[str, Recording] = {}
    for path in tqdm(args.inputs, desc="reading", unit="file", disable=len(args.inputs) < 2):
        for label, rec in read_recordings(path).items():
            key = label if label not in recordings else f"{label}_{len(recordings)}"
            recordings[key] = rec
    if len(args.inputs) > 1:
        recordings = {str(i): rec for i, rec in enumerate(recordings.values())}
    if args.camera is not None:
        if args.camera not in recordings:
            raise InputValueError(f"--camera {args.camera}: not in the input (cameras: {', '.join(recordings)})")
        recordings = {args.camera: recordings[args.camera]}
    rig = Rig.load(args.rig) if args.rig else None
    write_recordings(args.output, recordings, rig=rig)
    rows = sum(r.num_rows for r in recordings.values())
    print(f"wrote {len(recordings)} camera(s), {rows} body rows to {args.output}")
    return 0
