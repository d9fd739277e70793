"""``skelfuse train``: train the BP fusion network and write the model file."""

from __future__ import annotations

import argparse

from . import HelpFormatter
from ._sessions import SPEC_HELP, load_session


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "train",
        help="train the fusion network (the paper's BP network) on simulated or recorded sessions",
        description=(
            "Train the fusion network on sessions of one rig and write the safetensors model that "
            "'skelfuse serve' and skelfuse.Fuser load. Inputs are the same features live fusion computes "
            "(views in the world, normalised on the kinematic tree); targets are the truth (simulator), the "
            "mean of the views (the paper's), or the consensus of agreeing MEDIUM views with occlusion "
            "injected into the inputs (self-supervised, for real recordings). Shows the training and "
            "validation loss per epoch; stops when validation stops improving."
        ),
        epilog=(
            "Examples:\n  skelfuse train sim:walk:120:1 sim:arms+squat:120:2 sim:turn+reach:120:3 -o model.safetensors\n"
            "  skelfuse train set01.mcap set02.mcap --rig rig.json --target consensus -o model.safetensors"
        ),
        formatter_class=HelpFormatter,
    )
    p.add_argument("data", nargs="+", metavar="DATA", help=SPEC_HELP)
    p.add_argument("-o", "--output", required=True, help="model file to write (.safetensors)")
    p.add_argument(
        "--target",
        choices=("truth", "mean", "consensus"),
        default=None,
        help="what the network learns to output (default: truth when every session has it, else consensus)",
    )
    p.add_argument(
        "--rig", default=None, help="rig JSON (skelfuse calibrate) for sessions without one, and for sim: specs"
    )
    p.add_argument(
        "--sim-rig",
        default="paper3",
        help="named simulator rig for sim: specs without --rig (paper3, ring:N, dual_real)",
    )
    p.add_argument(
        "--hidden",
        default="128,128,128",
        help="hidden layer widths, comma-separated (default: the paper's three layers)",
    )
    p.add_argument(
        "--optimizer",
        choices=("adam", "sgd"),
        default="adam",
        help="adam (default) or sgd (the paper's; use --lr 0.01)",
    )
    p.add_argument("--lr", type=float, default=None, help="learning rate (default 1e-3 for adam, 0.01 for sgd)")
    p.add_argument("--batch-size", type=int, default=256, help="mini-batch size")
    p.add_argument("--epochs", type=int, default=100, help="most epochs")
    p.add_argument(
        "--patience", type=int, default=8, help="stop after this many epochs without a better validation loss"
    )
    p.add_argument("--weight-decay", type=float, default=0.0, help="L2 weight decay")
    p.add_argument(
        "--val-fraction", type=float, default=0.2, help="share of each session held out (last block) for validation"
    )
    p.add_argument(
        "--direct",
        action="store_true",
        help="the paper's network, which outputs the skeleton itself (default: a residual network that "
        "corrects a hand-made fusion of the views, which stays near that fusion on motions and rigs it never saw)",
    )
    p.add_argument(
        "--offset",
        choices=["world_robust", "world_level_mean", "level_mean", "robust"],
        default="world_robust",
        help="what a residual network corrects, fused from the world views and normalised as the hand-made "
        "fusers do: the robust fuser (default, ~1-3 us per frame for 3 cameras) or the confidence-level "
        "mean (~0.3 us); or the same fusions of the normalised views: level_mean (~0.1 us), robust (~3 us)",
    )
    p.add_argument(
        "--max-correction-mm",
        type=float,
        default=5.0,
        help="a residual network moves a joint at most this far (mm) from the fusion it corrects "
        "(default 5: all of its gain on simulated motions, little of its loss on real motion); 0 = no limit",
    )
    p.add_argument(
        "--input-frame",
        choices=["world", "body_v1"],
        default=None,
        help="the orientation the network sees the views in: body_v1 (each frame turned into the body's own "
        "frame, a geometry-free model for any rig of as many cameras; the default) or world (the rig's world; "
        "the model serves its training rigs only; the default with --direct, which measured worse in the body frame)",
    )
    p.add_argument("--no-augment", action="store_true", help="do not inject occlusion into the inputs")
    p.add_argument(
        "--augment-copies",
        type=int,
        default=None,
        help="occluded copies of every frame (default 1; 10 for --target consensus)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (initial weights, shuffling, augmentation)")
    p.add_argument("--plot", default=None, help="also write the loss curves as PNG")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json

    from tqdm import tqdm

    from ..errors import InputValueError
    from ..training import train
    from ..training.augment import OcclusionAugment

    try:
        hidden = tuple(int(h) for h in args.hidden.split(","))
    except ValueError:
        raise InputValueError(f"--hidden {args.hidden!r}: expected comma-separated integers like 128,128,128") from None
    sessions = [
        load_session(d, rig_path=args.rig, sim_rig=args.sim_rig)
        for d in tqdm(args.data, desc="loading sessions", unit="session")
    ]
    target = args.target or ("truth" if all(s.truth is not None for s in sessions) else "consensus")
    lr = args.lr if args.lr is not None else (1e-3 if args.optimizer == "adam" else 0.01)
    options = dict(
        optimizer=args.optimizer,
        lr=lr,
        batch_size=args.batch_size,
        max_epochs=args.epochs,
        patience=args.patience,
        weight_decay=args.weight_decay,
        val_fraction=args.val_fraction,
    )
    if args.direct:
        options["residual"] = False
    options["offset"] = args.offset
    if args.max_correction_mm < 0:
        raise InputValueError(f"--max-correction-mm: expected a limit >= 0 mm (0 = none), got {args.max_correction_mm}")
    options["max_correction_mm"] = args.max_correction_mm or None
    if args.no_augment:
        options["augment"] = None
    elif target != "consensus":
        options["augment"] = OcclusionAugment()
    if args.augment_copies is not None:
        options["augment_copies"] = args.augment_copies
    if args.input_frame is not None:
        options["input_frame"] = args.input_frame
    model = train(sessions, target=target, hidden=hidden, seed=args.seed, **options)
    model.save(args.output)
    record = json.loads(model.training)
    print(
        f"wrote {args.output}: {record['train_frames']} training / {record['val_frames']} validation frames, target {target}, "
        f"best epoch {record['best_epoch']} of {len(record['history'])}, validation RMSE {record['best_val_rmse_mm']:.1f} mm "
        f"per coordinate (normalised space), {sum(h['seconds'] for h in record['history']):.0f} s"
    )
    if args.plot:
        from ..evaluation.report import plot_loss_curves

        plot_loss_curves(record["history"], args.plot)
        print(f"wrote {args.plot}")
    return 0
