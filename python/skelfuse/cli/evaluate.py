"""``skelfuse evaluate``: every fuser against the truth (and the real-data test), as JSON, Markdown and plots."""

from __future__ import annotations

import argparse

from ._sessions import SPEC_HELP, load_session


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="measure every fuser (single cameras, mean, confidence, robust, mlp, mlp+filter, and a residual model's offset alone) against the truth, or on a folder of real recordings (--real)",
        description=(
            "Fuse sessions with every method and measure the errors: MPJPE overall, per joint group, on joints "
            "occluded in at least one / in every view, bone-length error, jitter and left/right swap rate. "
            "Sessions with truth (simulated) are compared with it; sessions without (real recordings) get the "
            "real-data test: where one camera sees a joint MEDIUM and another LOW, the MEDIUM value is hidden "
            "and each method's error against it is reported beside the error of trusting the LOW view. "
            "Writes results.json, results.md and PNG plots (loss curves, a hand's trajectory, per-joint errors, "
            "the most occluded frame: truth, fused and each view's guesses, the worst joints' errors in mm) into the output folder.\n\n"
            "--real FOLDER measures a folder of real dual Azure Kinect recordings instead (rig folders of "
            "NN_master/NN_sub sets, each with the Body Tracking SDK's positions_3d.csv, as "
            "azure_kinect_dual_bodytracking_csv; or one rig folder): every set is calibrated from its own "
            "skeletons (nothing of its rig is given), and wherever one camera sees a joint MEDIUM (observed) "
            "and the other only guesses it LOW, the MEDIUM value is hidden and each method's answer is "
            "compared with it (masked-joint completion). Printed and written per set, per rig and pooled: "
            "mean error in mm and ÷ trusting the LOW guess, for trusting LOW and holding the joint's last "
            "observed value (baselines that learn nothing), robust without its memory across frames, and "
            "mean, confidence and robust. --network also trains the network self-supervised "
            "(target consensus) on each rig's sets in turn and tests it on the other rigs' (leave one rig out); "
            "a model records its training rigs and is refused for another rig (reported as refused, with the "
            "reason: that is the correct answer). Nothing is tuned to these sets here: the fusers' and the "
            "trainer's defaults are measured as they are (the memory's settings were chosen once on "
            "bjarne_trial, arne_flywheel held out: docs/learning.md)."
        ),
        epilog=(
            "Examples:\n"
            "  skelfuse evaluate --model model.safetensors --session sim:walk_in_place:20:99 -o report/\n"
            "  skelfuse evaluate --real azure_kinect_dual_bodytracking_csv/ --network -o real-report/"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--model", default=None, help="model file (.safetensors) from skelfuse train; without it only the baselines run"
    )
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--session", nargs="+", metavar="SESSION", help=SPEC_HELP)
    what.add_argument(
        "--real",
        default=None,
        metavar="FOLDER",
        help="a folder of real dual recordings (rig folders of NN_master/NN_sub sets): the masked-joint "
        "completion test per set, per rig and pooled (instead of --session)",
    )
    p.add_argument("--rig", default=None, help="rig JSON for sessions without one (and for sim: specs); not with --real")
    p.add_argument("--sim-rig", default="paper3", help="named simulator rig for sim: specs without --rig")
    p.add_argument("-o", "--output", default="evaluation", help="output folder")
    net = p.add_argument_group("with --real --network (leave one rig out; default: the trainer's settings)")
    net.add_argument(
        "--network",
        action="store_true",
        help="also train the network on each rig's sets in turn and test it on the other rigs' (minutes)",
    )
    net.add_argument("--epochs", type=int, default=None, help="most training epochs (default: the trainer's, 100)")
    net.add_argument("--hidden", default=None, help="hidden layer widths, comma-separated (default: the trainer's, 128,128,128)")
    net.add_argument(
        "--augment-copies", type=int, default=None, help="occluded copies of every frame (default: the trainer's for consensus, 10)"
    )
    net.add_argument(
        "--input-frame",
        choices=["world", "body_v1"],
        default=None,
        help="the network's input orientation (default: the trainer's, body_v1, geometry-free; "
        "world models are refused on the other rig, and reported so)",
    )
    net.add_argument("--seed", type=int, default=0, help="random seed of the training (default 0)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    if args.real is not None:
        return run_real(args)
    from ..errors import InputValueError

    if args.network:
        raise InputValueError("--network: only with --real FOLDER (leave one rig out on real recordings)")

    from .. import _core
    from ..evaluation import evaluate, merge, real_data_test, write_report
    from ..evaluation.report import markdown_table, real_data_markdown, unscored_note
    from ..training import history_of

    model = _core.FusionModel.load(args.model) if args.model else None
    results, real, last = [], [], None
    for spec in tqdm(args.session, desc="evaluating", unit="session"):
        session = load_session(spec, rig_path=args.rig, sim_rig=args.sim_rig)
        if session.truth is not None:
            result, preds = evaluate(model, session, return_predictions=True)
            results.append(result)
            last = (preds, session)
        else:
            real.append(real_data_test(session, model))
    merged = merge(results) if results else {"session": {"frames": 0}, "methods": {}}
    real_merged = _merge_real(real) if real else None
    preds, session = last if last else (None, None)
    if results:
        paths = write_report(
            merged,
            args.output,
            preds=preds,
            session=session,
            history=history_of(model) if model else None,
            real=real_merged,
        )
        print(markdown_table(merged))
        note = unscored_note(merged)
        if note:
            print(note)
    else:
        paths = _write_real_only(real_merged, args.output)
    if real_merged:
        print(real_data_markdown(real_merged))
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def _merge_real(reals: list[dict]) -> dict:
    """Case-weighted average of several real-data tests."""
    import numpy as np

    cases = np.asarray([r["cases"] for r in reals], float)
    methods = {}
    for name in reals[0]["methods"]:
        methods[name] = {
            k: (
                float(np.average([r["methods"][name][k] for r in reals], weights=cases))
                if all(r["methods"][name][k] is not None for r in reals)
                else None
            )
            for k in reals[0]["methods"][name]
        }
    low = methods["trust LOW view"]["mean_mm"]
    for m in methods.values():
        m["ratio_to_low"] = m["mean_mm"] / low if m["mean_mm"] is not None and low else None
    return {"cases": int(cases.sum()), "frames": int(sum(r["frames"] for r in reals)), "methods": methods}


def _write_real_only(real: dict, out_dir: str) -> dict:
    import json
    from pathlib import Path

    from ..evaluation.report import real_data_markdown

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps({"real_data_test": real}, indent=2) + "\n")
    (out / "results.md").write_text("# skelfuse evaluation\n\n" + real_data_markdown(real))
    return {"json": out / "results.json", "markdown": out / "results.md"}


def run_real(args: argparse.Namespace) -> int:
    """``--real FOLDER``: the masked-joint completion test on every real set, per rig, pooled and
    (``--network``) leave one rig out; prints the tables, writes results.md and results.json."""
    import json
    from pathlib import Path

    from .. import _core
    from ..errors import InputValueError
    from ..evaluation import evaluate_real_sets, real_sets_markdown

    if args.rig is not None:
        raise InputValueError("--rig: not with --real (every real set is calibrated from its own skeletons)")
    options = {}
    trains = (args.epochs, args.hidden, args.augment_copies, args.input_frame)
    if args.network or any(v is not None for v in trains):
        if not args.network:
            raise InputValueError("--epochs, --hidden, --augment-copies and --input-frame train the network: only with --network")
        if args.input_frame is not None:
            options["input_frame"] = args.input_frame
        if args.epochs is not None:
            options["max_epochs"] = args.epochs
        if args.hidden is not None:
            try:
                options["hidden"] = tuple(int(h) for h in args.hidden.split(","))
            except ValueError:
                raise InputValueError(f"--hidden {args.hidden!r}: expected comma-separated integers like 128,128,128") from None
        if args.augment_copies is not None:
            options["augment_copies"] = args.augment_copies
    model = _core.FusionModel.load(args.model) if args.model else None
    results = evaluate_real_sets(args.real, network=args.network, model=model, seed=args.seed, progress=True, **options)
    if args.model:
        results["model"]["file"] = str(args.model)
    text = real_sets_markdown(results)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (out / "results.md").write_text(text)
    print(text)
    print(f"wrote {out / 'results.md'}, {out / 'results.json'}")
    return 0
