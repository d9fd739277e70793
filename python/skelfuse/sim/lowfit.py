"""Fit the tracker's LOW model to real dual recordings, and measure how close the simulator comes.

The statistics (:func:`low_stats`) are computed the same way on a real set and on a simulated
session: the second view is mapped into the first with a trimmed Kabsch on joints both call MEDIUM
(:mod:`skelfuse.sim.stats`, nothing taken from a calibration), and where one view is LOW and the
other MEDIUM the distance between them is how far the LOW guess is from where the other camera sees
the joint. It is summarised overall and by the guess's *age* (frames since that view last had the
joint MEDIUM: 1 is the first LOW frame), together with the LOW run lengths, each joint's LOW share,
and the frames where the views disagree on the body's left and right or on where it faces (a
whole-body mirror). :func:`fit_low_model` adjusts the LOW parameters of a :class:`TrackerModel` by
fixed-point iteration until a simulated ``dual_real`` rig doing squats reproduces them:

===============================  ======================================================
parameter                        matched to
===============================  ======================================================
``low_joint_share`` (32)         each joint's LOW share (the ray casting's own LOW and the
                                 limb lost below a lost joint counted)
``low_flicker_frames``,          read off: a mixture of two geometric laws fitted to the
``low_long_frames``,             real LOW run lengths (EM): mean of each, and the share of
``low_long_share``               LOW time in the long one
``low_error_mm``                 median distance on a guess's first LOW frame
``low_drift_mm_per_sqrt_s``      median distance at ages ≥ ``OLD_AGE_FRAMES``
``medium_noise_mm``              median MEDIUM–MEDIUM distance (the scale only; the
                                 per-joint factors stay those of :mod:`skelfuse.sim.fit`)
===============================  ======================================================

``python -m skelfuse.sim.lowfit DATA_ROOT`` refits every rig under ``DATA_ROOT`` (read with
:func:`skelfuse.evaluation.realdata.read_real_sets`) and writes ``tracker_fit.json`` (the default
rig) and ``tracker_fit_<rig>.json`` (the others), each with the real and simulated numbers.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import os

import numpy as np

from .._core import LOW, MEDIUM, NONE
from . import stats
from .skeleton import JOINT_NAMES, J, mirror_index
from .tracker import DEFAULT_FIT_RIG, TrackerModel, fit_file

#: Age bins of a LOW guess (frames since the view last had the joint MEDIUM, inclusive bounds).
AGE_BINS = ((1, 1), (2, 3), (4, 7), (8, 15), (16, 10**5))
#: A guess this many frames old or more counts as "old" for the drift's fit.
OLD_AGE_FRAMES = 4
#: Simulated seconds per fit round, and rounds of the fixed-point iteration.
FIT_SECONDS, FIT_ROUNDS = 120.0, 8
#: Age given to a LOW guess of a joint the view never had MEDIUM (left out of the age bins).
NEVER_SEEN = 10**6
#: Joints whose left/right labels and front/back a whole-body mirror flips (hips, shoulders).
TORSO_PAIRS = ("HIP_LEFT", "HIP_RIGHT", "SHOULDER_LEFT", "SHOULDER_RIGHT")
#: Fewer one-LOW cases this old and the rig cannot pin the drift: it takes another rig's (bjarne_trial
#: has 88, arne_flywheel 7,300; the drift is the tracker's, not the rig's).
MIN_OLD_SAMPLES = 1000
#: Largest step of one fit round on a multiplicative parameter (keeps the iteration stable).
STEP_LIMITS = (0.6, 1.6)


def low_stats(positions: np.ndarray, confidence: np.ndarray) -> dict:
    """LOW statistics of one two-view session: positions float32[T,2,J,3] mm (each in its own
    camera frame), confidence uint8[T,2,J]. Returns raw arrays: ``one_low_mm`` and ``age_frames``
    (per one-LOW sample), ``medium_mm``, ``runs_frames`` (lengths of LOW runs in both views),
    ``low_count`` int[J] and ``tracked_frames`` (view-frames with a body), ``mirror`` counts."""
    pos = np.asarray(positions, np.float64)
    conf = np.asarray(confidence)
    a, b = pos[:, 0], pos[:, 1]
    both = (conf[:, 0] == MEDIUM) & (conf[:, 1] == MEDIUM)
    a_from_b = stats.trimmed_kabsch(b[both], a[both])
    b = b @ a_from_b[:3, :3].T + a_from_b[:3, 3]
    views = np.stack([a, b], axis=1)
    dist = np.linalg.norm(a - b, axis=-1)
    one_low, ages, runs = [], [], []
    tracked = (conf != NONE).any(axis=-1)  # [T,2]
    for k in range(2):
        ck, co = conf[:, k], conf[:, 1 - k]
        m = (ck == LOW) & (co == MEDIUM)
        one_low.append(dist[m])
        ages.append(age_frames(ck)[m])
        runs.append(run_lengths(ck[tracked[:, k]] == LOW))
    low_count = sum(((conf[:, k] == LOW) & tracked[:, k, None]).sum(axis=0) for k in range(2))
    return {
        "one_low_mm": np.concatenate(one_low),
        "age_frames": np.concatenate(ages),
        "medium_mm": dist[both],
        "runs_frames": np.concatenate(runs),
        "low_count": low_count,
        "tracked_frames": int(tracked.sum()),
        "mirror": mirror_counts(views, conf),
    }


def age_frames(confidence: np.ndarray) -> np.ndarray:
    """int64[T,J] frames since the joint was last MEDIUM in this view (0 when MEDIUM now; ``NEVER_SEEN`` before the first)."""
    t = np.arange(len(confidence))[:, None]
    last = np.maximum.accumulate(np.where(confidence == MEDIUM, t, -1), axis=0)
    return np.where(last >= 0, t - last, NEVER_SEEN)


def run_lengths(flags: np.ndarray) -> np.ndarray:
    """int64[N] lengths of the runs of True along axis 0 of bool[T,J], every column."""
    f = np.asarray(flags).astype(np.int8)
    pad = np.zeros((1, f.shape[1]), np.int8)
    edges = np.diff(np.vstack([pad, f, pad]), axis=0)
    starts = np.nonzero(edges.T == 1)
    ends = np.nonzero(edges.T == -1)
    return (ends[1] - starts[1]).astype(np.int64)  # both sorted by column then time


def mirror_counts(views_mm: np.ndarray, confidence: np.ndarray) -> dict:
    """Frames where the two views (float64[T,2,J,3], one frame) disagree on the body: ``crossed`` —
    each view's hips and shoulders lie nearer the other view's opposite-side joints (a left/right
    swap); ``whole_body`` — crossed and the face (nose − head, horizontal) pointing the other way too
    (a tracker that took the back for the front); ``frames`` — frames with those joints not NONE."""
    idx = [J[n] for n in TORSO_PAIRS]
    twins = mirror_index()[idx]
    a, b = views_mm[:, 0], views_mm[:, 1]
    good = (confidence[:, :, idx] != NONE).all(axis=(1, 2))
    same = np.linalg.norm(a[:, idx] - b[:, idx], axis=-1).mean(-1)
    cross = np.linalg.norm(a[:, idx] - b[:, twins], axis=-1).mean(-1)
    crossed = good & (cross < same)
    face_a, face_b = (v[:, J["NOSE"]] - v[:, J["HEAD"]] for v in (a, b))
    up = np.cross(a[:, J["HIP_LEFT"]] - a[:, J["HIP_RIGHT"]], a[:, J["SPINE_CHEST"]] - a[:, J["PELVIS"]])  # a forward axis
    flipped = np.sum(face_a * up, -1) * np.sum(face_b * up, -1) < 0
    return {"frames": int(good.sum()), "crossed": int(crossed.sum()), "whole_body": int((crossed & flipped).sum())}


def pool(per_session: list[dict]) -> dict:
    """One :func:`low_stats` dict from several sessions'."""
    out = {k: np.concatenate([s[k] for s in per_session]) for k in ("one_low_mm", "age_frames", "medium_mm", "runs_frames")}
    out["low_count"] = sum(s["low_count"] for s in per_session)
    out["tracked_frames"] = sum(s["tracked_frames"] for s in per_session)
    out["mirror"] = {k: sum(s["mirror"][k] for s in per_session) for k in per_session[0]["mirror"]}
    return out


def summarize(raw: dict) -> dict:
    """Headline numbers of :func:`low_stats` (mm, frames, shares), JSON-ready."""
    def q(x, p):
        return float(np.quantile(x, p)) if len(x) else float("nan")

    d, age, runs = raw["one_low_mm"], raw["age_frames"], raw["runs_frames"]
    by_age = {}
    for lo, hi in AGE_BINS:
        m = (age >= lo) & (age <= hi)
        by_age[f"{lo}-{hi}" if hi < 10**5 else f"{lo}+"] = {"n": int(m.sum()), "median_mm": q(d[m], 0.5), "p90_mm": q(d[m], 0.9)}
    old = (age >= OLD_AGE_FRAMES) & (age < NEVER_SEEN)
    share = raw["low_count"] / max(raw["tracked_frames"], 1)
    top = np.argsort(-share)[:8]
    return {
        "n_one_low": int(len(d)),
        "one_low_median_mm": q(d, 0.5),
        "one_low_p90_mm": q(d, 0.9),
        "first_frame_median_mm": by_age["1-1"]["median_mm"],
        "old_median_mm": q(d[old], 0.5),
        "by_age": by_age,
        "medium_median_mm": q(raw["medium_mm"], 0.5),
        "share_low": float(share.mean()),
        "joint_share_low": {JOINT_NAMES[j]: float(share[j]) for j in top},
        "run_mean_frames": float(runs.mean()) if len(runs) else float("nan"),
        "run_single_share": float(np.mean(runs == 1)) if len(runs) else float("nan"),
        "run_p90_frames": q(runs, 0.9),
        "mirror": dict(raw["mirror"]),
    }


def two_geometric_mixture(runs: np.ndarray, iterations: int = 200) -> tuple[float, float, float]:
    """(short mean, long mean, share of the *time* in long runs) of a mixture of two geometric laws
    on {1, 2, …} fitted to run lengths by EM."""
    n = np.asarray(runs, np.float64)
    if len(n) == 0:
        return 1.0, 1.0, 0.0
    w, m1, m2 = 0.5, 1.2, max(float(n.mean()) * 2, 2.0)
    for _ in range(iterations):
        l1 = (1 / m1) * (1 - 1 / m1) ** (n - 1)
        l2 = (1 / m2) * (1 - 1 / m2) ** (n - 1)
        r = w * l2 / np.maximum((1 - w) * l1 + w * l2, 1e-300)
        w = float(r.mean())
        m1 = float(max(np.sum((1 - r) * n) / max(np.sum(1 - r), 1e-9), 1.0 + 1e-6))
        m2 = float(max(np.sum(r * n) / max(np.sum(r), 1e-9), 1.0 + 1e-6))
    time_long = w * m2 / ((1 - w) * m1 + w * m2)
    return m1, m2, float(time_long)


def session_low_stats(session) -> dict:
    """:func:`low_stats` of cameras 0 and 1 of a session (real or simulated)."""
    return low_stats(session.positions[:, :2], session.confidence[:, :2])


def fit_low_model(sessions, base: TrackerModel | None = None, *, seconds: float = FIT_SECONDS, rounds: int = FIT_ROUNDS,
                  seed: int = 0, drift_mm_per_sqrt_s: float | None = None) -> tuple[TrackerModel, dict]:
    """Fit the LOW parameters of ``base`` (default: the fitted model) to real two-view sessions
    (an iterable of Sessions of one rig); returns (model, report with real and simulated summaries).
    ``drift_mm_per_sqrt_s`` given: the drift is held there, not fitted (a rig with too few old
    guesses to fit it, see ``MIN_OLD_SAMPLES``)."""
    from .pipeline import simulate

    real_raw = pool([session_low_stats(s) for s in sessions])
    real = summarize(real_raw)
    model = dataclasses.replace(base if base is not None else TrackerModel.fitted())
    start = TrackerModel()  # the LOW fit starts from the defaults, not from an earlier LOW fit
    for name in ("low_error_mm", "low_drift_mm_per_sqrt_s", "low_joint_share"):
        setattr(model, name, getattr(start, name))
    if drift_mm_per_sqrt_s is not None:
        model.low_drift_mm_per_sqrt_s = drift_mm_per_sqrt_s
    model.low_flicker_frames, model.low_long_frames, model.low_long_share = two_geometric_mixture(real_raw["runs_frames"])
    real_share = real_raw["low_count"] / max(real_raw["tracked_frames"], 1)
    lo, hi = STEP_LIMITS
    history = []
    for r in range(rounds):
        sim_raw = session_low_stats(simulate("dual_real", "squat", seconds=seconds, seed=seed + r, tracker=model))
        sim = summarize(sim_raw)
        history.append({"low_error_mm": model.low_error_mm, "low_drift_mm_per_sqrt_s": model.low_drift_mm_per_sqrt_s, "sim": sim})
        sim_share = sim_raw["low_count"] / max(sim_raw["tracked_frames"], 1)
        model.low_joint_share = [float(v) for v in np.clip(np.asarray(model.low_joint_share) + real_share - sim_share, 0.0, 0.5)]
        model.medium_noise_mm *= float(np.clip(real["medium_median_mm"] / sim["medium_median_mm"], lo, hi))
        if np.isfinite(sim["first_frame_median_mm"]):
            model.low_error_mm *= float(np.clip(real["first_frame_median_mm"] / sim["first_frame_median_mm"], lo, hi)) ** 1.5
        # the drift is what the old guesses have on top of the first frame's error
        grow = lambda s: max(s["old_median_mm"] - s["first_frame_median_mm"], 1.0)  # noqa: E731
        if drift_mm_per_sqrt_s is None and np.isfinite(sim["old_median_mm"]):
            model.low_drift_mm_per_sqrt_s = float(np.clip(model.low_drift_mm_per_sqrt_s * np.clip(grow(real) / grow(sim), lo, hi), 1.0, 2000.0))
    final = summarize(session_low_stats(simulate("dual_real", "squat", seconds=seconds, seed=seed + rounds, tracker=model)))
    report = {"real": real, "simulated": final, "rounds": history, "drift_fitted": drift_mm_per_sqrt_s is None}
    return model, report


def main(argv: list[str] | None = None) -> int:
    """``python -m skelfuse.sim.lowfit DATA_ROOT``: refit the LOW model on every rig and write the fit files."""
    import argparse
    import json

    from ..evaluation.realdata import read_real_sets

    parser = argparse.ArgumentParser(prog="python -m skelfuse.sim.lowfit", description=__doc__.split("\n\n")[0])
    parser.add_argument("data_root", help="folder of rigs, each with NN_master/ and NN_sub/ positions_3d.csv")
    args = parser.parse_args(argv)
    rigs = read_real_sets(args.data_root, progress=True)
    raw = {rig: pool([session_low_stats(s) for s in sets.values()]) for rig, sets in rigs.items()}
    old = {rig: int(np.sum((r["age_frames"] >= OLD_AGE_FRAMES) & (r["age_frames"] < NEVER_SEEN))) for rig, r in raw.items()}
    # rigs with enough old guesses fit the drift first; the others take the best-sampled rig's
    order = sorted(rigs, key=lambda rig: -old[rig])
    drift = None
    for rig in order:
        sets = rigs[rig]
        base_doc = json.loads(fit_file(DEFAULT_FIT_RIG).read_text(encoding="utf-8"))
        held = drift if old[rig] < MIN_OLD_SAMPLES else None
        model, report = fit_low_model(sets.values(), drift_mm_per_sqrt_s=held)
        if held is None and drift is None:
            drift = model.low_drift_mm_per_sqrt_s
        provenance = dict(base_doc.get("provenance", {})) if rig == DEFAULT_FIT_RIG else {"medium_noise_from": DEFAULT_FIT_RIG}
        provenance["low"] = {
            "recording": os.path.join(os.fspath(args.data_root), rig),
            "sets": sorted(sets),
            "fitted": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "real": report["real"],
            "simulated": report["simulated"],
            "drift": "fitted on this rig" if held is None else f"held at {order[0]}'s fit ({old[rig]} guesses of age >= {OLD_AGE_FRAMES} here)",
        }
        model.save(fit_file(rig), provenance)
        print(rig, json.dumps({"real": report["real"], "simulated": report["simulated"]}, indent=1))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
