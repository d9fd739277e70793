"""Evaluation reports: JSON, a Markdown table and the plots a person would rather look at.

* ``loss_curves.png`` — training and validation loss per epoch (the paper's Fig. 7);
* ``hand_trajectory.png`` — a hand's height and sideways position over time in each view, fused by
  each method and the truth (the paper's Fig. 6);
* ``per_joint_error.png`` — error bars per joint for the main methods;
* ``occluded_pose.png`` — a 3D snapshot of the frame with the most occluded joints.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..session import TRUTH_STAND_INS
from .metrics import occlusion_masks

#: Methods drawn in the per-joint and 3D plots (when present), with their colours.
MAIN_METHODS = {"confidence": "tab:orange", "robust": "tab:green", "mlp": "tab:red", "mlp+filter": "tab:purple"}
TABLE_COLUMNS = [
    ("MPJPE", "mpjpe_mm"),
    ("occl. ≥1 view", "mpjpe_occluded_any_mm"),
    ("occl. all", "mpjpe_occluded_all_mm"),
    ("bone len.", "bone_length_error_mm"),
    ("jitter", "jitter_mm"),
    ("swap rate", "swap_rate"),
    ("coverage", "coverage"),
]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _fmt(v, key: str = "") -> str:
    if v is None:
        return "–"
    if key in ("swap_rate", "coverage"):
        return f"{100 * v:.1f} %"
    return f"{v:.1f}"


def markdown_table(result: dict, baseline: str = "confidence") -> str:
    """The methods × metrics table (mm), with each method's MPJPE ratios to ``baseline``."""
    methods = result["methods"]
    base = methods.get(baseline, {})
    header = ["method"] + [c for c, _ in TABLE_COLUMNS] + [f"÷ {baseline} (all / occl.)"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for name, m in methods.items():
        ratio = "–"
        if (
            base.get("mpjpe_mm")
            and m.get("mpjpe_mm") is not None
            and base.get("mpjpe_occluded_any_mm")
            and m.get("mpjpe_occluded_any_mm") is not None
        ):
            ratio = f"{m['mpjpe_mm'] / base['mpjpe_mm']:.2f} / {m['mpjpe_occluded_any_mm'] / base['mpjpe_occluded_any_mm']:.2f}"
        lines.append("| " + " | ".join([name] + [_fmt(m.get(k), k) for _, k in TABLE_COLUMNS] + [ratio]) + " |")
    learned = _what_the_network_adds(methods)
    if learned:
        lines += ["", learned]
    groups = list(next(iter(methods.values()))["groups_mm"])
    lines += [
        "",
        "Per joint group, MPJPE mm:",
        "",
        "| method | " + " | ".join(groups) + " |",
        "|" + "---|" * (len(groups) + 1),
    ]
    for name, m in methods.items():
        lines.append("| " + " | ".join([name] + [_fmt(m["groups_mm"][g]) for g in groups]) + " |")
    return "\n".join(lines) + "\n"


def _what_the_network_adds(methods: dict) -> str | None:
    """One line: a residual network's MPJPE against its offset alone (its corrections' worth), or None."""
    mlp, alone = methods.get("mlp"), methods.get("mlp offset alone")
    keys = ("mpjpe_mm", "mpjpe_occluded_any_mm")
    if not mlp or not alone or any(mlp.get(k) is None or alone.get(k) is None for k in keys):
        return None
    gain = [mlp[k] - alone[k] for k in keys]
    return (f"The network's corrections: {gain[0]:+.1f} mm overall, {gain[1]:+.1f} mm on joints occluded in a view "
            "(mlp against mlp offset alone; negative is better).")


def plot_loss_curves(history: list[dict], path) -> None:
    """Training and validation loss (standardised MSE, log scale) and validation RMSE (mm) per epoch."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    if history:
        epochs = [h["epoch"] for h in history]
        ax.semilogy(epochs, [h["train_loss"] for h in history], label="training loss")
        ax.semilogy(epochs, [h["val_loss"] for h in history], label="validation loss")
        ax2 = ax.twinx()
        ax2.plot(epochs, [h["val_rmse_mm"] for h in history], "k:", label="validation RMSE (mm)")
        ax2.set_ylabel("validation RMSE per coordinate (mm)")
        ax2.legend(loc="upper center")
    else:
        ax.text(0.5, 0.5, "no training history in this model", ha="center", transform=ax.transAxes)
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (standardised targets)")
    ax.set_title("Training of the fusion network")
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_hand_trajectory(
    preds: dict, truth: np.ndarray, names: list[str], fps: float, path, joint: str = "HAND_LEFT"
) -> None:
    """The hand's world x (sideways) and y (height, down) over time, per view, per method, truth."""
    plt = _pyplot()
    j = names.index(joint) if joint in names else 0
    t = np.arange(len(truth)) / fps
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for axis, ax, label in ((0, axes[0], "x (mm)"), (1, axes[1], "y (mm, down)")):
        for name, p in preds.items():
            if name.startswith("camera"):
                ax.plot(t, p[:, j, axis], lw=0.7, alpha=0.6, label=name)
        for name, colour in MAIN_METHODS.items():
            if name in preds:
                ax.plot(t, preds[name][:, j, axis], lw=1.3, color=colour, label=name)
        ax.plot(t, truth[:, j, axis], "k--", lw=1.2, label="truth")
        ax.set_ylabel(label)
    axes[0].set_title(f"{names[j]}: each view and fused, against the truth")
    axes[1].set_xlabel("time (s)")
    axes[0].legend(ncol=4, fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_per_joint(result: dict, names: list[str], path) -> None:
    """Horizontal bars of the MPJPE per joint for the main methods."""
    plt = _pyplot()
    methods = [m for m in MAIN_METHODS if m in result["methods"]]
    fig, ax = plt.subplots(figsize=(8, 0.28 * len(names) + 1.5))
    width = 0.8 / max(len(methods), 1)
    y = np.arange(len(names))
    for i, m in enumerate(methods):
        vals = [result["methods"][m]["per_joint_mm"].get(n) or 0.0 for n in names]
        ax.barh(y + i * width, vals, height=width, color=MAIN_METHODS[m], label=m)
    ax.set_yticks(y + 0.4 - width / 2, names, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("MPJPE (mm)")
    ax.set_title("Error per joint")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def most_occluded_frame(confidence: np.ndarray) -> int:
    occ_any, _ = occlusion_masks(confidence)
    return int(np.argmax(occ_any.sum(axis=1)))


def plot_occluded_pose(preds: dict, truth: np.ndarray, confidence: np.ndarray, parents: np.ndarray, path) -> None:
    """3D skeletons (world, y down drawn up) at the frame with the most occluded joints."""
    plt = _pyplot()
    t = most_occluded_frame(confidence)
    occ_any, _ = occlusion_masks(confidence[t : t + 1])
    fig = plt.figure(figsize=(7, 7))
    ax = fig.add_subplot(projection="3d")
    draw = [("truth", truth[t], "k")] + [
        (m, preds[m][t], c) for m, c in MAIN_METHODS.items() if m in preds and m != "mlp+filter"
    ]
    for name, p, colour in draw:
        for child, parent in enumerate(parents):
            if parent >= 0:
                seg = p[[parent, child]]
                ax.plot(
                    seg[:, 0],
                    seg[:, 2],
                    -seg[:, 1],
                    color=colour,
                    lw=2 if name == "truth" else 1.2,
                    label=name if child == 1 else None,
                )
    occ = np.nonzero(occ_any[0])[0]
    ax.scatter(
        truth[t, occ, 0], truth[t, occ, 2], -truth[t, occ, 1], color="k", marker="x", s=30, label="occluded in ≥1 view"
    )
    centre = np.nanmean(truth[t], axis=0)
    half = 0.55 * float(np.nanmax(np.nanmax(truth[t], axis=0) - np.nanmin(truth[t], axis=0)))
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[2] - half, centre[2] + half)
    ax.set_zlim(-centre[1] - half, -centre[1] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("z (mm)")
    ax.set_zlabel("up (mm)")
    ax.set_title(f"Frame {t}: {len(occ)} joints occluded in at least one view")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def unscored_note(result: dict) -> str | None:
    """Which joints some session of ``result`` (one, or merged) leaves unscored — the truth's
    stand-ins, joints its motion does not record — as a sentence; None where every joint is scored."""
    info = result.get("session", {})
    sessions = info.get("sessions", [info])
    counts: dict[str, int] = {}
    for s in sessions:
        for name in s.get(TRUTH_STAND_INS, []):
            counts[name] = counts.get(name, 0) + 1
    if not counts:
        return None
    by_count: dict[int, list[str]] = {}
    for name, c in sorted(counts.items()):
        by_count.setdefault(c, []).append(name)
    where = "" if len(sessions) == 1 else " in {} of {} sessions"
    parts = [", ".join(names) + where.format(c, len(sessions)) for c, names in sorted(by_count.items())]
    return f"Not scored (stand-ins: the motion does not record them): {'; '.join(parts)}."


def write_report(
    result: dict,
    out_dir,
    *,
    preds: dict | None = None,
    session=None,
    history: list[dict] | None = None,
    real: dict | None = None,
) -> dict[str, Path]:
    """Write ``results.json``, ``results.md`` and the plots into ``out_dir``; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "results.json", "markdown": out / "results.md"}
    payload = dict(result)
    if real is not None:
        payload["real_data_test"] = real
    paths["json"].write_text(json.dumps(payload, indent=2) + "\n")
    md = ["# skelfuse evaluation", "", f"{result['session'].get('frames')} frames.", "", markdown_table(result)]
    note = unscored_note(result)
    if note:
        md += ["", note]
    if real is not None:
        md += ["", real_data_markdown(real)]
    paths["markdown"].write_text("\n".join(md))
    if history is not None:
        paths["loss_curves"] = out / "loss_curves.png"
        plot_loss_curves(history, paths["loss_curves"])
    if preds is not None and session is not None and session.truth is not None:
        from .. import _core

        topology = session.topology or _core.K4ABT_32
        names = list(topology.names)
        from .evaluate import session_fps

        truth = session.measured_truth()
        paths["hand_trajectory"] = out / "hand_trajectory.png"
        plot_hand_trajectory(preds, truth, names, session_fps(session), paths["hand_trajectory"])
        paths["occluded_pose"] = out / "occluded_pose.png"
        plot_occluded_pose(preds, truth, session.confidence, np.asarray(topology.parents), paths["occluded_pose"])
        paths["per_joint_error"] = out / "per_joint_error.png"
        plot_per_joint(result, names, paths["per_joint_error"])
    return {k: Path(os.fspath(v)) for k, v in paths.items()}


def real_data_markdown(real: dict) -> str:
    lines = [
        f"## Real-data test: {real['cases']} hidden MEDIUM joints in {real['frames']} frames",
        "",
        "| method | mean error mm | median mm | ÷ trusting LOW |",
        "|---|---|---|---|",
    ]
    for name, m in real["methods"].items():
        lines.append(
            f"| {name} | {_fmt(m['mean_mm'])} | {_fmt(m['median_mm'])} | {m['ratio_to_low']:.2f} |"
            if m["ratio_to_low"] is not None
            else f"| {name} | – | – | – |"
        )
    return "\n".join(lines) + "\n"
