"""Fit the tracker model to the real dual Azure Kinect recording, and show how close it comes.

``fit_to_recording(recording_dir)`` reads the master/subordinate ``positions_3d.csv`` of each set,
matches frames by nearest timestamp, fits the subordinate into the master with a trimmed Kabsch and
measures the two-view statistics of :mod:`skelfuse.sim.stats`. Some parameters are read off the
recording directly (per-joint noise factors, run lengths, the drop rate); the rest are adjusted by
fixed-point iteration until a simulated ``dual_real`` rig doing squats reproduces the real numbers:

===========================  ======================================================
parameter                    matched to
===========================  ======================================================
``medium_noise_mm``          median MEDIUM–MEDIUM disagreement (with the factors: per joint)
``noise_ar1``                lag-1 autocorrelation of the disagreement
``depth_noise_factor``       disagreement along the optical axes ÷ across them
``joint_noise_factor``       per-joint median disagreement / overall median (read off, then
                             iterated: a joint inherits its parent's noise along the bone)
``bone_length_noise_mm``     median deviation of MEDIUM bones from their usual length (direct)
``low_error_mm``             median disagreement where one view is LOW
``low_joint_share``,         share of LOW (flicker added when geometry hides too little,
``occluder_radius_scale``    capsules thinned when it hides too much)
``hand_none_slope``          share of NONE (the SDK's far-hand NONE)
``hand_tip_none_ratio``      NONE share of hand tips and thumbs / of hands (direct)
``hand_none_frames``,        mean run lengths of hand NONE and of LOW (direct)
``low_flicker_frames``
``drop_share``               timestamp gaps of more than 1.5 frame periods (direct)
===========================  ======================================================
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import RecordingError
from . import realdata, stats
from .skeleton import JOINT_NAMES, PARENTS, J
from .tracker import FLICKER_JOINTS, HAND_JOINTS, LOW, NONE, TrackerModel

DEFAULT_SETS = ("01", "02", "03")
#: Largest |Δt| for two frames to count as the same tick (wired sync: ~1 ms apart in the recording).
MATCH_TOLERANCE_US = 5000
#: Simulated seconds per fit round, and rounds of the fixed-point iteration.
FIT_SECONDS, FIT_ROUNDS = 150.0, 6
#: Per-joint noise factors are only read off joints with at least this many MEDIUM–MEDIUM samples.
MIN_JOINT_SAMPLES = 200
#: Median of |x| for x ~ N(0, 1): turns a median absolute deviation into a σ.
HALF_NORMAL_MEDIAN = 0.6745


@dataclass
class RecordingStats:
    """The real recording's numbers: pooled two-view statistics and the directly read parameters."""

    pooled: stats.TwoViewStats
    per_joint_median_mm: np.ndarray
    bone_length_median_mm: float
    hand_none_share: float
    tip_none_ratio: float
    hand_none_run_frames: float
    low_run_frames: float
    drop_share: float


def load_pairs(recording_dir: str | os.PathLike[str], sets: tuple[str, ...] = DEFAULT_SETS) -> list[tuple[realdata.CameraStream, realdata.CameraStream]]:
    """(master, subordinate) streams of each set under ``recording_dir`` (``NN_master`` / ``NN_sub`` folders)."""
    root = Path(recording_dir)
    pairs = []
    for s in sets:
        m, b = root / f"{s}_master" / "positions_3d.csv", root / f"{s}_sub" / "positions_3d.csv"
        for p in (m, b):
            if not p.exists():
                raise RecordingError(f"{p}: not found (expected {s}_master/ and {s}_sub/ with positions_3d.csv)")
        pairs.append((realdata.read_positions_csv(m), realdata.read_positions_csv(b)))
    return pairs


def recording_stats(pairs: list[tuple[realdata.CameraStream, realdata.CameraStream]]) -> RecordingStats:
    """Two-view statistics pooled over the sets, plus what is read off the streams directly."""
    pa, ca, pb, cb = [], [], [], []
    for master, sub in pairs:
        ia, ib = realdata.match_nearest(master.timestamps_us, sub.timestamps_us, MATCH_TOLERANCE_US)
        pa.append(master.positions[ia]); ca.append(master.confidence[ia])  # noqa: E702
        pb.append(sub.positions[ib]); cb.append(sub.confidence[ib])  # noqa: E702
    per_set = [stats.two_view_stats(*v) for v in zip(pa, ca, pb, cb)]
    pooled = _pool(per_set, [np.concatenate(x) for x in (ca, cb)])
    streams = [s for pair in pairs for s in pair]
    return RecordingStats(
        pooled=pooled,
        per_joint_median_mm=_per_joint_median(pa, ca, pb, cb, per_set),
        bone_length_median_mm=_bone_length_median(streams),
        hand_none_share=_far_hand_none_share(streams),
        tip_none_ratio=_tip_none_ratio(streams),
        hand_none_run_frames=_mean_run([s.confidence[:, [J[n] for h in HAND_JOINTS.values() for n in h[:1]]] == NONE for s in streams]),
        low_run_frames=_mean_run([s.confidence == LOW for s in streams]),
        drop_share=_drop_share(streams),
    )


def session_stats(session) -> stats.TwoViewStats:
    """Two-view statistics of cameras 0 and 1 of a (simulated) session."""
    return stats.two_view_stats(*_first_two_views(session))


def _first_two_views(session) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    return session.positions[:, 0], session.confidence[:, 0], session.positions[:, 1], session.confidence[:, 1]


def fit_to_recording(recording_dir: str | os.PathLike[str], *, sets: tuple[str, ...] = DEFAULT_SETS, seconds: float = FIT_SECONDS,
                     rounds: int = FIT_ROUNDS, seed: int = 0, progress: bool = False) -> tuple[TrackerModel, dict]:
    """Fit :class:`TrackerModel` to the recording; returns (model, report with real and simulated summaries)."""
    from .pipeline import simulate

    real = recording_stats(load_pairs(recording_dir, sets))
    target = real.pooled.summary
    model = TrackerModel()
    overall = target["medium_median_mm"]
    factors = np.where(np.isfinite(real.per_joint_median_mm), real.per_joint_median_mm / overall, 1.0)
    model.joint_noise_factor = [float(f) for f in factors]
    model.bone_length_noise_mm = real.bone_length_median_mm / HALF_NORMAL_MEDIAN
    model.hand_tip_none_ratio = real.tip_none_ratio
    model.hand_none_frames = real.hand_none_run_frames
    model.low_flicker_frames = max(real.low_run_frames, 1.0)
    model.drop_share = real.drop_share
    history = []
    steps = range(rounds)
    if progress:
        from tqdm import tqdm

        steps = tqdm(steps, desc="fitting the tracker model", unit="round")
    for r in steps:
        session = simulate("dual_real", "squat", seconds=seconds, seed=seed + r, tracker=model)
        sim_stats = session_stats(session)
        sim = sim_stats.summary
        history.append({"params": dataclasses.asdict(model), "sim": sim})
        # σ of each joint = medium_noise_mm × its factor: every joint's median disagreement is matched
        # on its own (joints with too few samples follow the pooled median), then the factors are
        # rescaled to a median of 1 with medium_noise_mm taking the scale.
        pa, ca, pb, cb = _first_two_views(session)
        sim_joints = _per_joint_median([pa], [ca], [pb], [cb], [sim_stats])
        step = np.clip(real.per_joint_median_mm / sim_joints, 0.7, 1.4)
        step = np.where(np.isfinite(step), step, target["medium_median_mm"] / sim["medium_median_mm"])
        factors = np.asarray(model.joint_noise_factor) * step
        model.medium_noise_mm *= float(np.median(factors))
        model.joint_noise_factor = [float(f) for f in factors / np.median(factors)]
        model.noise_ar1 = float(np.clip(model.noise_ar1 + 0.8 * (target["lag1_autocorr"] - sim["lag1_autocorr"]), 0.0, 0.97))
        if np.isfinite(target["depth_axis_ratio"]) and np.isfinite(sim["depth_axis_ratio"]):
            depth_step = float(np.clip(target["depth_axis_ratio"] / sim["depth_axis_ratio"], 0.8, 1.25))
            model.depth_noise_factor = float(np.clip(model.depth_noise_factor * depth_step, 0.5, 3.0))
        if np.isfinite(sim["one_low_median_mm"]):
            excess = lambda s: max(s["one_low_median_mm"] - s["medium_median_mm"], 1.0)  # noqa: E731
            model.low_error_mm *= float(np.clip(np.sqrt(excess(target) / excess(sim)), 0.7, 1.4))
        # one share for the extremities here; sim.lowfit then fits each joint's own share
        flicker = [J[n] for n in FLICKER_JOINTS]
        share = float(np.clip(np.mean(np.asarray(model.low_joint_share)[flicker]) + (target["share_low"] - sim["share_low"]) * len(JOINT_NAMES) / len(FLICKER_JOINTS), 0.0, 0.2))
        model.low_joint_share = [share if j in flicker else 0.0 for j in range(len(JOINT_NAMES))]
        if share == 0.0 and sim["share_low"] > target["share_low"]:
            # geometry alone hides more than the real tracker loses: it sees through thinner cover
            model.occluder_radius_scale *= float(np.clip(np.sqrt(target["share_low"] / sim["share_low"]), 0.7, 1.0))
        model.hand_none_slope *= float(np.clip(target["share_none"] / max(sim["share_none"], 1e-4), 0.5, 2.0))
    final = session_stats(simulate("dual_real", "squat", seconds=seconds, seed=seed + rounds, tracker=model))
    report = {
        "recording": os.fspath(recording_dir),
        "sets": list(sets),
        "fitted": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "real": target,
        "simulated": final.summary,
        "rounds": history,
    }
    return model, report


def plot_comparison(real: stats.TwoViewStats, sim: stats.TwoViewStats, path: str | os.PathLike[str]) -> None:
    """PNG: real vs simulated disagreement histograms (MEDIUM–MEDIUM, one view LOW) and confidence shares."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for ax, key, title in ((axes[0], "medium_mm", "both views MEDIUM"), (axes[1], "one_low_mm", "one view LOW, the other MEDIUM")):
        r, s = getattr(real, key), getattr(sim, key)
        top = np.quantile(np.concatenate([r, s]), 0.98) if len(r) + len(s) else 1.0
        bins = np.linspace(0, top, 40)
        ax.hist(r, bins=bins, density=True, alpha=0.55, label=f"real (median {np.median(r):.1f} mm, n={len(r)})")
        ax.hist(s, bins=bins, density=True, alpha=0.55, label=f"simulated (median {np.median(s):.1f} mm, n={len(s)})")
        ax.set_xlabel("disagreement between the two views after a rigid fit (mm)")
        ax.set_title(title)
        ax.legend(fontsize=8)
    levels = np.arange(3)
    axes[2].bar(levels - 0.2, 100 * (real.shares_a + real.shares_b) / 2, 0.4, label="real")
    axes[2].bar(levels + 0.2, 100 * (sim.shares_a + sim.shares_b) / 2, 0.4, label="simulated")
    axes[2].set_yscale("log")
    axes[2].set_xticks(levels, ["NONE", "LOW", "MEDIUM"])
    axes[2].set_ylabel("share of joint samples (%)")
    axes[2].set_title("confidence levels")
    axes[2].legend(fontsize=8)
    fig.suptitle("Simulated dual_real rig (squats) vs the real dual Azure Kinect recording")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------------------------ helpers
def _pool(per_set: list[stats.TwoViewStats], confidences: list[np.ndarray]) -> stats.TwoViewStats:
    pooled = stats.TwoViewStats(
        a_from_b=per_set[0].a_from_b,
        medium_mm=np.concatenate([s.medium_mm for s in per_set]),
        one_low_mm=np.concatenate([s.one_low_mm for s in per_set]),
        shares_a=stats.confidence_shares(confidences[0]),
        shares_b=stats.confidence_shares(confidences[1]),
        lag1_autocorr=float(np.mean([s.lag1_autocorr for s in per_set])),
        depth_axis_ratio=float(np.nanmean([s.depth_axis_ratio for s in per_set])),
    )
    pooled.summary = stats.summarize(pooled)
    return pooled


def _per_joint_median(pa, ca, pb, cb, per_set) -> np.ndarray:
    dists: list[list[np.ndarray]] = [[] for _ in JOINT_NAMES]
    for a, c_a, b, c_b, st in zip(pa, ca, pb, cb, per_set):
        m = st.a_from_b
        d = np.linalg.norm(a - (b @ m[:3, :3].T + m[:3, 3]), axis=-1)
        both = (c_a == stats.MEDIUM) & (c_b == stats.MEDIUM)
        for j in range(len(JOINT_NAMES)):
            dists[j].append(d[both[:, j], j])
    out = np.full(len(JOINT_NAMES), np.nan)
    for j, parts in enumerate(dists):
        v = np.concatenate(parts)
        if len(v) >= MIN_JOINT_SAMPLES:
            out[j] = np.median(v)
    return out


def _bone_length_median(streams: list[realdata.CameraStream]) -> float:
    """Median |length − that bone's median length| (mm) over bones between two MEDIUM joints, per stream."""
    parents = np.asarray(PARENTS)
    deviations = []
    for s in streams:
        lengths = np.linalg.norm(s.positions[:, 1:] - s.positions[:, parents[1:]], axis=-1)
        both = (s.confidence[:, 1:] == stats.MEDIUM) & (s.confidence[:, parents[1:]] == stats.MEDIUM)
        for b in range(lengths.shape[1]):
            v = lengths[both[:, b], b]
            if len(v):
                deviations.append(np.abs(v - np.median(v)))
    return float(np.median(np.concatenate(deviations))) if deviations else float("nan")


def _far_hand_none_share(streams: list[realdata.CameraStream]) -> float:
    hands = [J[h[0]] for h in HAND_JOINTS.values()]
    return float(np.mean([max(np.mean(s.confidence[:, j] == NONE) for j in hands) for s in streams]))


def _tip_none_ratio(streams: list[realdata.CameraStream]) -> float:
    num = den = 0.0
    for s in streams:
        for hand, tip, thumb in HAND_JOINTS.values():
            hand_none = s.confidence[:, J[hand]] == NONE
            den += 2 * hand_none.sum()
            num += np.sum(hand_none & (s.confidence[:, J[tip]] == NONE)) + np.sum(hand_none & (s.confidence[:, J[thumb]] == NONE))
    return float(num / den) if den else 0.5


def _mean_run(flags: list[np.ndarray]) -> float:
    lengths: list[np.ndarray] = []
    for f in flags:
        f2 = f.reshape(len(f), -1).astype(np.int8)
        edges = np.diff(np.vstack([np.zeros((1, f2.shape[1]), np.int8), f2, np.zeros((1, f2.shape[1]), np.int8)]), axis=0)
        for col in range(f2.shape[1]):
            starts, ends = np.nonzero(edges[:, col] == 1)[0], np.nonzero(edges[:, col] == -1)[0]
            lengths.extend(ends - starts)
    return float(np.mean(lengths)) if lengths else 1.0


def _drop_share(streams: list[realdata.CameraStream]) -> float:
    missing = frames = 0
    for s in streams:
        d = np.diff(s.timestamps_us)
        period = np.median(d)
        lost = int(np.sum(np.round(d[d > 1.5 * period] / period) - 1))
        missing += lost
        frames += len(s.timestamps_us) + lost
    return missing / frames if frames else 0.0


def main(argv: list[str] | None = None) -> int:
    """``python -m skelfuse.sim.fit RECORDING_DIR``: fit, write ``tracker_fit.json`` and the comparison PNG."""
    import argparse
    import json

    from .pipeline import simulate
    from .tracker import FIT_FILE

    parser = argparse.ArgumentParser(prog="python -m skelfuse.sim.fit", description=__doc__.split("\n\n")[0])
    parser.add_argument("recording_dir", help="folder with NN_master/ and NN_sub/ positions_3d.csv (the real dual recording)")
    parser.add_argument("--out", default=os.fspath(FIT_FILE), help="where to write the fitted model (JSON)")
    parser.add_argument("--png", default="docs/img/sim_vs_real.png", help="side-by-side histograms")
    args = parser.parse_args(argv)
    model, report = fit_to_recording(args.recording_dir, progress=True)
    provenance = {k: v for k, v in report.items() if k != "rounds"}
    model.save(args.out, provenance)
    real = recording_stats(load_pairs(args.recording_dir)).pooled
    sim = session_stats(simulate("dual_real", "squat", seconds=FIT_SECONDS, seed=1000, tracker=model))
    Path(args.png).parent.mkdir(parents=True, exist_ok=True)
    plot_comparison(real, sim, args.png)
    print(json.dumps({"real": report["real"], "simulated": sim.summary}, indent=2))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
