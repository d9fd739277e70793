"""``skelfuse evaluate``: every fuser against the truth (and the real-data test), as JSON, Markdown and plots."""

from __future__ import annotations

import argparse

from ._sessions import SPEC_HELP, load_session


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="measure every fuser (single cameras, mean, confidence, robust, mlp, mlp+filter, and a residual model's offset alone) against the truth",
        description=(
            "Fuse sessions with every method and measure the errors: MPJPE overall, per joint group, on joints "
            "occluded in at least one / in every view, bone-length error, jitter and left/right swap rate. "
            "Sessions with truth (simulated) are compared with it; sessions without (real recordings) get the "
            "real-data test: where one camera sees a joint MEDIUM and another LOW, the MEDIUM value is hidden "
            "and each method's error against it is reported beside the error of trusting the LOW view. "
            "Writes results.json, results.md and PNG plots (loss curves, a hand's trajectory, per-joint errors, "
            "the most occluded frame: truth, fused and each view's guesses, the worst joints' errors in mm) into the output folder."
        ),
        epilog="Example: skelfuse evaluate --model model.safetensors --session sim:walk_in_place:20:99 -o report/",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--model", default=None, help="model file (.safetensors) from skelfuse train; without it only the baselines run"
    )
    p.add_argument("--session", nargs="+", required=True, metavar="SESSION", help=SPEC_HELP)
    p.add_argument("--rig", default=None, help="rig JSON for sessions without one (and for sim: specs)")
    p.add_argument("--sim-rig", default="paper3", help="named simulator rig for sim: specs without --rig")
    p.add_argument("-o", "--output", default="evaluation", help="output folder")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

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
