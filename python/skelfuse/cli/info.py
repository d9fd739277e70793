"""``skelfuse info``: what is in a recording, session or model file, at a glance."""

from __future__ import annotations

import argparse
import json
import sys


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "info",
        help="show cameras, frames, duration, bodies, confidence shares, frame rate and timestamp gaps of a file",
        description=(
            "Summarise a recording: per camera the number of frames (and frames without a body), the "
            "duration and frame rate from the device timestamps, timestamp gaps (intervals longer than "
            "1.5x the median: dropped frames), the tracked body ids, and the share of joints at each "
            "confidence level (NONE / LOW / MEDIUM / HIGH). Session files (.mcap) also show the rig, "
            "fused and truth tracks, whether the file was closed, and how the cameras' frames pair up. "
            "Reads .mcap sessions, K4ABT CSV (file or folder), offline_processor .json, NTU .skeleton, .bvh, "
            "the fused .csv / .json of skelfuse export and the .npz of skelfuse simulate. "
            "A fusion model (.safetensors) shows its rig, network, output offset and training."
        ),
        epilog="Example: skelfuse info ../shared/data/azure_kinect_dual_bodytracking_csv/bjarne_trial/01_master",
    )
    p.add_argument("file", nargs="?", help="the file (or K4ABT CSV folder) to describe")
    p.add_argument(
        "--cpu",
        action="store_true",
        help="show this CPU, the SIMD paths it runs and the one the kernels use (SKELFUSE_SIMD=portable|avx2|avx512 picks one)",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON instead of text")
    p.add_argument(
        "--plot",
        metavar="PNG",
        default=None,
        help="also write a plot: frame intervals and confidence over time per camera",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..io.formats import detect_format, read_recordings
    from ..io.summary import format_summary, summarize

    if args.cpu:
        return _cpu_info(args)
    if args.file is None:
        print("skelfuse info: error: give a FILE to describe, or --cpu", file=sys.stderr)
        return 2
    if str(args.file).endswith(".safetensors"):
        return _model_info(args)

    recordings = read_recordings(args.file)
    report = {
        "file": args.file,
        "format": detect_format(args.file),
        "cameras": {k: summarize(r) for k, r in recordings.items()},
    }
    if report["format"] == "session":
        report["session"] = _session_report(args.file)
    if args.json:
        print(json.dumps(report, indent=2, default=str))
    else:
        print(f"{args.file}: {report['format']}, {len(recordings)} camera(s)")
        for label, summary in report["cameras"].items():
            print(format_summary(label, summary))
        if "session" in report:
            for key, value in report["session"].items():
                print(f"{key:>12}  {value}")
    if args.plot:
        _plot(recordings, args.plot)
        print(f"plot written to {args.plot}")
    return 0


def _cpu_info(args: argparse.Namespace) -> int:
    from .. import cpu_features

    cpu = cpu_features()
    if args.json:
        print(json.dumps(cpu, indent=2))
        return 0
    print(f"cpu        {cpu['cpu']} ({cpu['arch']})")
    print(f"supported  {', '.join(cpu['supported'])}")
    print(f"running    {cpu['path']}" + ("  (SKELFUSE_SIMD unset: the best this CPU has)" if not cpu["requested"] else f"  (SKELFUSE_SIMD={cpu['requested']})"))
    return 0


def _session_report(path: str) -> dict[str, object]:
    from ..io import read_session

    f = read_session(path)
    out: dict[str, object] = {
        "version": f.format_version,
        "closed": "no: file was cut off, read up to byte %d" % f.bytes_used if f.truncated else "yes",
        "rig": repr(f.rig) if f.rig is not None else "none (not calibrated)",
        "fused": f"{len(f.fused.timestamps_us)} frames" if f.fused is not None else "none",
        "truth": f"{len(f.truth.timestamps_us)} frames" if f.truth is not None else "none",
        "metadata": json.dumps(f.metadata)[:200],
    }
    if len(f.cameras) > 1:
        m = f.to_session().metadata["matching"]
        out["matching"] = (
            f"{m['ticks']} ticks ({m['complete_ticks']} with every camera) at ±{m['tolerance_us']} us; "
            f"matched {m['matched']}, unmatched {m['unmatched']} per camera"
        )
    return out


def _plot(recordings: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (ax_dt, ax_conf) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    t0 = min(int(r.all_frame_timestamps_us()[0]) for r in recordings.values() if len(r.all_frame_timestamps_us()))
    for label, rec in recordings.items():
        ts = rec.all_frame_timestamps_us()
        ax_dt.plot((ts[1:] - t0) / 1e6, np.diff(ts) / 1000, ".", ms=3, label=f"camera {label}")
        if rec.num_rows:
            medium = (rec.confidence >= 2).mean(axis=1)
            ax_conf.plot((rec.timestamps_us - t0) / 1e6, medium * 100, lw=1, label=f"camera {label}")
    ax_dt.set_ylabel("frame interval (ms)")
    ax_dt.set_title("timestamp gaps: points above the main line are dropped frames")
    ax_conf.set_ylabel("joints >= MEDIUM (%)")
    ax_conf.set_xlabel("time since first frame (s)")
    ax_conf.set_ylim(-5, 105)
    for ax in (ax_dt, ax_conf):
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def offset_description(model) -> str:
    """``world_robust_v1 (level weights [...], inlier distance 50 mm, 4 iterations)``, or just the name."""
    if model.offset_level_weights is None:
        return model.output_offset
    settings = [f"level weights {[round(w, 3) for w in model.offset_level_weights]}"]
    if model.offset_iterations is not None:
        settings.append(f"inlier distance {model.offset_inlier_distance_mm:g} mm, {model.offset_iterations} iterations")
    if model.max_correction_mm is not None:
        settings.append(f"corrections at most {model.max_correction_mm:g} mm")
    return f"{model.output_offset} ({', '.join(settings)})"


def rigs_description(model) -> str:
    """Which rigs a model serves, in words."""
    trained = f"trained on {model.distinct_trained_rigs} rig(s) ({len(model.trained_rigs)} calibration(s))"
    if model.geometry_free:
        cameras = len(model.camera_ids)
        return f"{trained}; geometry-free (fed in the body's frame): any rig of {cameras} cameras is taken, any ids and poses"
    if model.trained_rigs:
        return f"{trained}; a Fuser refuses a rig none of them is (a camera turned > 10° or moved > 300 mm)"
    return "not recorded (a file from before trained_rigs): any rig of these camera ids is taken"


def model_report(model) -> dict[str, object]:
    """What a fusion model is for and how it was trained (the file's metadata and training JSON)."""
    from ..training import history_of

    record = json.loads(model.training or "{}")
    history = history_of(model)
    return {
        "topology": model.topology,
        "camera_ids": list(model.camera_ids),
        "network": f"{model.num_inputs} -> {' -> '.join(map(str, model.hidden))} -> {model.num_outputs} "
        f"(sigmoid hidden, linear output), {model.multiply_adds} multiply-adds per frame",
        "feature_layout": model.feature_layout,
        "input_frame": model.input_frame,
        "rigs": rigs_description(model),
        "output_offset": offset_description(model),
        "target": record.get("target"),
        "train_frames": record.get("train_frames"),
        "epochs": len(history),
        "best_val_rmse_mm": None if record.get("best_val_rmse_mm") is None else round(float(record["best_val_rmse_mm"]), 1),
    }


def _model_info(args: argparse.Namespace) -> int:
    from .. import FusionModel

    report = {"file": args.file, "format": "model", **model_report(FusionModel.load(args.file))}
    if args.json:
        print(json.dumps(report, indent=2, default=str))
    else:
        print(f"{args.file}: fusion model")
        for key, value in report.items():
            if key not in ("file", "format"):
                print(f"{key:>16}  {value}")
    if args.plot:
        print("--plot: nothing to plot for a model (its loss curves: skelfuse train --plot)")
    return 0
