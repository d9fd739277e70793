"""Evaluation reports: JSON, a Markdown table and the plots a person would rather look at.

* ``loss_curves.png`` — training and validation loss per epoch (the paper's Fig. 7);
* ``hand_trajectory.png`` — a hand's height and sideways position over time in each view, fused by
  each method and the truth (the paper's Fig. 6);
* ``per_joint_error.png`` — error bars per joint for the main methods;
* ``occluded_pose.png`` — the frame with the most occluded joints, front and side: the truth, the
  fused skeleton and each camera's guesses, the occluded joints ringed, the worst labelled with their
  errors in mm (:func:`occluded_pose_data` picks what is shown).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..session import TRUTH_STAND_INS
from .metrics import LOW, occlusion_masks

#: Methods drawn in the per-joint and 3D plots (when present), with their colours.
MAIN_METHODS = {"confidence": "tab:orange", "robust": "tab:green", "mlp": "tab:red", "mlp+filter": "tab:purple"}
#: What the methods table measures, said once above it (results.md, `skelfuse evaluate`, the demo).
TABLE_LEGEND = (
    "Errors in mm against the truth, in the world frame. MPJPE: the mean 3D distance of a fused joint "
    "from the true one, over every joint of every frame; occl. ≥1 view / occl. all: the same over the "
    "joints occluded in at least one / in every camera; bone len.: mean |fused − true| bone length; "
    "jitter: mean ‖p[t+1] − 2p[t] + p[t−1]‖; swap rate: frames whose limbs fit the truth better "
    "mirrored; coverage: joints with an answer. Last column: MPJPE ÷ the confidence fuser's "
    "(all joints / occluded in ≥1 view)."
)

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
    legend = TABLE_LEGEND.replace("the confidence fuser's", f"`{baseline}`'s")
    lines = [legend, "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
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
        "Per joint group, MPJPE (mm, against the truth):",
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
        ax2.set_ylabel("validation RMSE per x/y/z coordinate (mm)\nof the normalised skeleton, not MPJPE")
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


#: The fused skeleton drawn in ``occluded_pose.png``: the first of these the predictions hold.
OCCLUDED_POSE_FUSED = ("mlp", "robust", "confidence", "mean")
#: Colours of the camera views in ``occluded_pose.png`` (cycled).
VIEW_COLOURS = ("tab:blue", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")
#: Confidence level names (K4ABT), as the plot's table spells a view's state of a joint.
LEVELS = ("NONE", "LOW", "MEDIUM", "HIGH")


@dataclass
class OccludedPose:
    """What ``occluded_pose.png`` shows (:func:`occluded_pose_data`).

    frame: the frame with the most joints occluded (LOW or NONE) in a view that tracks the body there
    (:func:`occluded_in_a_tracking_view`: a view that lost the whole body occludes nothing). fused: the
    fused method drawn. views: the camera views drawn (prediction names, ``camera <id>``), in the
    order of the session's cameras. occluded: the joints occluded in such a view in that frame.
    highlighted: up to ``top`` of them, largest fused error first — the ones labelled. errors_mm:
    joint → {fused method or view → distance from the truth in mm, None where there is no guess
    (a view's NONE) or no truth}, for every occluded joint. levels: joint → {view → the view's
    confidence level name, ``NONE`` (no guess), ``LOW`` (the tracker's guess), ``MEDIUM``}.
    """

    frame: int
    fused: str | None
    views: list[str]
    occluded: list[str]
    highlighted: list[str]
    errors_mm: dict[str, dict[str, float | None]]
    levels: dict[str, dict[str, str]]


def occluded_in_a_tracking_view(confidence: np.ndarray) -> np.ndarray:
    """bool[T,J]: the joint is LOW or NONE in a view that tracks the body in that frame (some joint
    MEDIUM or better there) — occluded, not a view that lost the whole body."""
    confidence = np.asarray(confidence)
    tracking = (confidence > LOW).any(axis=2, keepdims=True)
    return ((confidence <= LOW) & tracking).any(axis=1)


def _joint_names(names, num_joints: int) -> list[str]:
    if names is not None:
        return list(names)
    from .. import _core

    k4abt = list(_core.K4ABT_32.names)
    return k4abt if len(k4abt) == num_joints else [f"joint {j}" for j in range(num_joints)]


def occluded_pose_data(
    preds: dict, truth: np.ndarray, confidence: np.ndarray, names=None, *, top: int = 3
) -> OccludedPose:
    """The frame ``occluded_pose.png`` draws and what it labels: see :class:`OccludedPose`.

    preds: method or view name → float[T,J,3] world mm (as :func:`~.evaluate.predictions`); truth
    float[T,J,3]; confidence uint8[T,K,J] of the K views (``camera <id>`` predictions, in order).
    """
    truth = np.asarray(truth, np.float64)
    names = _joint_names(names, truth.shape[1])
    hidden = occluded_in_a_tracking_view(confidence)
    t = int(np.argmax(hidden.sum(axis=1)))
    occluded = [int(j) for j in np.flatnonzero(hidden[t])]
    fused = next((m for m in OCCLUDED_POSE_FUSED if m in preds), None)
    if fused is None:
        fused = next((m for m in preds if not m.startswith("camera ")), None)
    views = [m for m in preds if m.startswith("camera ")][: confidence.shape[1]]

    def error(p: np.ndarray, j: int) -> float | None:
        d = float(np.linalg.norm(np.asarray(p[t, j], np.float64) - truth[t, j]))
        return round(d, 1) if np.isfinite(d) else None

    series = ([fused] if fused else []) + views
    errors = {names[j]: {m: error(preds[m], j) for m in series} for j in occluded}
    levels = {
        names[j]: {v: LEVELS[min(int(confidence[t, k, j]), len(LEVELS) - 1)] for k, v in enumerate(views)}
        for j in occluded
    }
    ranked = sorted(
        occluded,
        key=lambda j: -1.0 if fused is None or errors[names[j]][fused] is None else errors[names[j]][fused],
        reverse=True,
    )
    return OccludedPose(t, fused, views, [names[j] for j in occluded], [names[j] for j in ranked[:top]], errors, levels)


def _error_label(data: OccludedPose, joint: str) -> str:
    """``JOINT`` then one line per series: ``fused (robust) 54 mm``, ``camera 2 (LOW) 202 mm``."""
    lines = [joint]
    for m in ([data.fused] if data.fused else []) + data.views:
        e = data.errors_mm[joint].get(m)
        level = data.levels[joint].get(m)
        name = f"fused ({m})" if m == data.fused else f"{m} ({level})"
        lines.append(f"{name}: " + ("no guess" if e is None else f"{e:.0f} mm"))
    return "\n".join(lines)


def plot_occluded_pose(
    preds: dict, truth: np.ndarray, confidence: np.ndarray, parents: np.ndarray, path, *, names=None, fps=None
) -> OccludedPose:
    """The frame with the most occluded joints, from the front (x, height) and the side (z, height):
    the truth, the fused skeleton, each camera's view (its guesses), the occluded joints ringed, the
    worst of them labelled with their errors in mm, and a table of those errors. Returns the data drawn."""
    plt = _pyplot()
    data = occluded_pose_data(preds, truth, confidence, names)
    names = _joint_names(names, np.asarray(truth).shape[1])
    index = {n: j for j, n in enumerate(names)}
    t = data.frame
    occ = [index[n] for n in data.occluded]
    worst = [index[n] for n in data.highlighted]
    skeletons = [("truth", np.asarray(truth)[t], "k", 3.0, "-")]
    if data.fused:
        # Always green: red is the occluded joints' rings (and the mlp's colour elsewhere).
        skeletons.append((f"fused ({data.fused})", preds[data.fused][t], "tab:green", 2.0, "-"))
    view_colour = {v: VIEW_COLOURS[i % len(VIEW_COLOURS)] for i, v in enumerate(data.views)}
    for v in data.views:
        skeletons.append((f"{v} (its guesses)", preds[v][t], view_colour[v], 1.3, "--"))

    fig = plt.figure(figsize=(12, 9))
    grid = fig.add_gridspec(3, 2, height_ratios=(3.2, 0.35, 1.0))
    panels = [
        (fig.add_subplot(grid[0, 0]), 0, "world x (mm)", "front"),
        (fig.add_subplot(grid[0, 1]), 2, "world z (mm)", "side"),
    ]
    truth_t = np.asarray(truth, np.float64)[t]
    for ax, axis, xlabel, label in panels:
        for name, p, colour, lw, style in skeletons:
            p = np.asarray(p, np.float64)
            for child, parent in enumerate(parents):
                if parent >= 0:
                    seg = p[[parent, child]]
                    ax.plot(seg[:, axis], -seg[:, 1], style, color=colour, lw=lw, alpha=0.9 if lw > 1.5 else 0.75,
                            label=name if child == 1 else None, zorder=3 if lw > 1.5 else 2)
        ax.scatter(truth_t[occ, axis], -truth_t[occ, 1], s=110, facecolors="none", edgecolors="red", linewidths=1.8,
                   zorder=5, label="occluded joint (truth)")
        for j in worst:
            # Where each guess of the worst joints is, joined to the truth.
            for name, p, colour, _, _ in skeletons[1:]:
                q = np.asarray(p, np.float64)[j]
                if np.all(np.isfinite(q)):
                    ax.plot([truth_t[j, axis], q[axis]], [-truth_t[j, 1], -q[1]], ":", color=colour, lw=1.2, zorder=4)
                    ax.scatter([q[axis]], [-q[1]], marker="x" if name.startswith("camera") else "o", color=colour,
                               s=40, zorder=6)
        # Labels in the margins beside the body (left of it for joints left of its centre), top to
        # bottom in the joints' order of height, so they cover neither the skeletons nor each other.
        centre = float(np.nanmedian(truth_t[:, axis]))
        for left in (True, False):
            side = sorted((j for j in worst if (truth_t[j, axis] < centre) == left), key=lambda j: truth_t[j, 1])
            for slot, j in enumerate(side):
                text = names[j] if axis == 2 else _error_label(data, names[j])
                ax.annotate(text, (truth_t[j, axis], -truth_t[j, 1]),
                            xytext=(0.02 if left else 0.98, 0.97 - slot * 0.3), textcoords="axes fraction",
                            ha="left" if left else "right", va="top",
                            fontsize=8, color="darkred", zorder=7,
                            bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "darkred", "alpha": 0.9},
                            arrowprops={"arrowstyle": "->", "color": "darkred", "lw": 0.9})
        ax.set_xlabel(xlabel)
        ax.set_ylabel("height (mm, world −y)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.set_title(f"{label}: world {xlabel.split()[1]} against height", fontsize=10)
    from matplotlib.lines import Line2D

    handles, labels = panels[0][0].get_legend_handles_labels()
    handles += [
        Line2D([], [], ls=":", marker="x", color="0.3", ms=6, label="a view's guess of a labelled joint"),
        Line2D([], [], ls=":", marker="o", color="0.3", ms=5, label="the fused answer for it"),
    ]
    legend_ax = fig.add_subplot(grid[1, :])
    legend_ax.axis("off")
    legend_ax.legend(handles=handles, fontsize=8, loc="center", ncol=4, frameon=False)

    table_ax = fig.add_subplot(grid[2, :])
    table_ax.axis("off")
    columns = ([f"fused ({data.fused})"] if data.fused else []) + data.views
    rows, cells = [], []
    for n in data.highlighted:
        rows.append(n)
        row = []
        for m in ([data.fused] if data.fused else []) + data.views:
            e = data.errors_mm[n].get(m)
            cell = "no truth" if e is None and m == data.fused else ("no guess" if e is None else f"{e:.0f} mm")
            if m in data.levels[n]:
                cell += f" ({data.levels[n][m]})"
            row.append(cell)
        cells.append(row)
    if cells:
        table = table_ax.table(cellText=cells, rowLabels=rows, colLabels=columns, loc="center", cellLoc="center")
        table.auto_set_font_size(False)
        table.set_fontsize(9)
        table.scale(1, 1.4)
        table_ax.set_title(
            "Distance from the truth of the worst occluded joints, with each view's confidence level "
            "(NONE: no guess; LOW: the tracker's guess of a joint it cannot see; MEDIUM: seen)",
            fontsize=9,
        )
    else:
        table_ax.text(0.5, 0.5, "no joint is occluded in any view", ha="center", va="center")
    when = f" (t = {t / fps:.2f} s)" if fps else ""
    fig.suptitle(
        f"Frame {t}{when}, the one with the most occluded joints: {len(occ)} occluded in a view that tracks the body.\n"
        f"Truth (black), fused{f' by {data.fused}' if data.fused else ''} and each camera's view; "
        "red rings: occluded joints; labelled: the largest fused errors",
        fontsize=11,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return data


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
        plot_occluded_pose(
            preds, truth, session.confidence, np.asarray(topology.parents), paths["occluded_pose"],
            names=names, fps=session_fps(session),
        )
        paths["per_joint_error"] = out / "per_joint_error.png"
        plot_per_joint(result, names, paths["per_joint_error"])
    return {k: Path(os.fspath(v)) for k, v in paths.items()}


def real_data_markdown(real: dict) -> str:
    lines = [
        f"## Real-data test: {real['cases']} hidden MEDIUM joints in {real['frames']} frames",
        "",
        "Where one camera sees a joint MEDIUM and another only guesses it (LOW), the MEDIUM value is hidden "
        "from the fusers; error in mm of each method's answer against that hidden value (no truth in a real "
        "recording), mean and median over the cases, and the mean ÷ trusting the LOW guess.",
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
