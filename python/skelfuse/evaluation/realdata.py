"""The real-data test (issue 6 §5): hide what one camera saw well, and see who recovers it.

Where one camera reports a joint MEDIUM (observed) and another LOW (predicted), the MEDIUM value
is hidden from the fusers (set to NONE) and kept as the reference; every method fuses the rest,
and its error against the hidden value is reported beside the error of simply trusting the LOW
view. There is no ground truth in a real recording: the hidden MEDIUM observation (noise ≈ 10–25 mm)
is the best reference there is, and every method is measured against the same one.

Beside the fusers (with their memory across frames, and ``robust`` without it) two baselines that
learn nothing: trusting the LOW view, and holding the joint's last observed value (the mean of the
views that saw it MEDIUM or better in the latest frame that had one; the LOW view where none had).

On a folder of real dual recordings (``azure_kinect_dual_bodytracking_csv``: rig folders of
``NN_master``/``NN_sub`` sets): :func:`read_real_sets` reads every set and calibrates each from its
own skeletons, :func:`real_data_tests` runs the test on each, :func:`pooled` pools them
(case-weighted), :func:`leave_one_rig_out` trains the network on one rig's sets and tests it on the
other's, and :func:`evaluate_real_sets` does all of it (``skelfuse evaluate --real``,
``benches/bench_realdata.py``); :func:`real_sets_markdown` writes it up.
"""

from __future__ import annotations

import numpy as np

from .._core import LOW, MEDIUM, NONE
from .. import _core
from ..errors import InputValueError
from .evaluate import HAND_METHODS, fused, single_view


def hidden_cases(confidence: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Indices (t, joint, camera seen MEDIUM, camera seen LOW) of every LOW/MEDIUM disagreement."""
    t_count, k_count, _ = confidence.shape
    rows = []
    for km in range(k_count):
        for kl in range(k_count):
            if km == kl:
                continue
            t, j = np.nonzero((confidence[:, km] == MEDIUM) & (confidence[:, kl] == LOW))
            rows.append(np.stack([t, j, np.full_like(t, km), np.full_like(t, kl)], axis=1))
    cases = np.concatenate(rows) if rows else np.zeros((0, 4), int)
    # One reference per (t, joint): the first MEDIUM camera found.
    _, first = np.unique(cases[:, :2], axis=0, return_index=True)
    cases = cases[np.sort(first)]
    return cases[:, 0], cases[:, 1], cases[:, 2], cases[:, 3]


def real_data_test(session, model=None, *, fuser_options: dict | None = None) -> dict:
    """Errors (mm) against the hidden MEDIUM value, per method and for trusting the LOW view."""
    if session.rig is None:
        raise InputValueError("real_data_test: the session has no rig; calibrate it first")
    if session.num_cameras < 2:
        raise InputValueError(f"real_data_test: needs at least 2 cameras, the session has {session.num_cameras}")
    t, j, km, kl = hidden_cases(session.confidence)
    if len(t) == 0:
        raise InputValueError("real_data_test: no joint is LOW in one camera and MEDIUM in another")
    reference = np.stack([single_view(session, k) for k in range(session.num_cameras)], axis=1)  # [T, K, J, 3]
    hidden_value = reference[t, km, j]
    positions = session.positions.copy()
    confidence = session.confidence.copy()
    confidence[t, km, j] = NONE
    positions[t, km, j] = np.nan
    hidden = type(session)(
        positions=positions,
        confidence=confidence,
        timestamps_us=session.timestamps_us,
        rig=session.rig,
        topology=session.topology,
        metadata=dict(session.metadata),
    )
    low_guess = reference[t, kl, j]
    errors = {"trust LOW view": np.linalg.norm(low_guess - hidden_value, axis=-1)}
    held = hold_last_seen(reference, confidence)[t, j]
    held = np.where(np.isfinite(held), held, low_guess)
    errors["hold last seen"] = np.linalg.norm(held - hidden_value, axis=-1)
    options = dict(fuser_options or {})
    if options.get("memory", True) is not False:
        pred = fused(hidden, "robust", **{**options, "memory": False})
        errors["robust, no memory"] = np.linalg.norm(pred[t, j] - hidden_value, axis=-1)
    methods = list(HAND_METHODS) + (["mlp"] if model is not None else [])
    for name in methods:
        pred = fused(hidden, model if name == "mlp" else name, **options)
        errors[name] = np.linalg.norm(pred[t, j] - hidden_value, axis=-1)
    names = list((session.topology or _core.K4ABT_32).names)
    low = errors["trust LOW view"]
    unmasked = {} if model is None else {"unmasked": unmasked_distances(session, reference, model, options)}
    return {
        **unmasked,
        "cases": int(len(t)),
        "frames": int(len(np.unique(t))),
        "joints": {names[i]: int(c) for i, c in zip(*np.unique(j, return_counts=True))},
        "methods": {
            name: {
                "mean_mm": _nanmean(e),
                "median_mm": _nanmedian(e),
                "ratio_to_low": _ratio(e, low),
                "coverage": float(np.isfinite(e).mean()),
            }
            for name, e in errors.items()
        },
    }


def unmasked_distances(session, world_views: np.ndarray, model, fuser_options: dict) -> dict:
    """On the session as recorded (nothing hidden): the mean distance (mm) of ``robust``'s and the
    model's fused joints from every view that sees the joint MEDIUM or better (``world_views``
    float32[T, K, J, 3]), and how many such (frame, view, joint) there are. Where every view agrees
    a network should not move the skeleton off them: the issue's goal is ≤ 1.3× ``robust``'s."""
    seen = session.confidence >= MEDIUM
    out: dict = {"observations": int(seen.sum())}
    for name, method in (("robust", "robust"), ("mlp", model)):
        distance = np.linalg.norm(fused(session, method, **fuser_options)[:, None] - world_views, axis=-1)[seen]
        out[f"{name}_mm"] = _nanmean(distance)
    return out


def hold_last_seen(world_views: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    """float32[T, J, 3]: per frame and joint, the mean of the views that report it MEDIUM or better
    in the latest frame up to this one that has any (``world_views`` float32[T, K, J, 3] world mm,
    ``confidence`` uint8[T, K, J]); NaN before the first."""
    seen = confidence >= MEDIUM
    with np.errstate(invalid="ignore"):
        now = np.nansum(np.where(seen[..., None], world_views, 0.0), axis=1) / seen.sum(axis=1)[..., None]
    have = seen.any(axis=1)  # [T, J]
    index = np.where(have, np.arange(len(have))[:, None], -1)
    latest = np.maximum.accumulate(index, axis=0)
    out = np.take_along_axis(now, np.maximum(latest, 0)[..., None], axis=0)
    return np.where((latest >= 0)[..., None], out, np.nan).astype(np.float32)


def _nanmean(e: np.ndarray) -> float | None:
    return float(np.nanmean(e)) if np.isfinite(e).any() else None


def _nanmedian(e: np.ndarray) -> float | None:
    return float(np.nanmedian(e)) if np.isfinite(e).any() else None


def _ratio(e: np.ndarray, low: np.ndarray) -> float | None:
    ok = np.isfinite(e) & np.isfinite(low)
    return float(e[ok].mean() / low[ok].mean()) if ok.any() and low[ok].mean() > 0 else None


# --- Every real set of a folder, per rig and pooled, and leave-one-rig-out ---------------------------

#: The two cameras of a set: ``NN_master/positions_3d.csv`` and ``NN_sub/positions_3d.csv``.
SET_SIDES = ("master", "sub")
POSITIONS_FILE = "positions_3d.csv"
#: Largest spread of the two cameras' device timestamps within one tick (µs): wired sync keeps them
#: within ~1 ms; 8 ms is under half the 33 ms frame period.
MATCH_TOLERANCE_US = 8_000
LOW_METHOD = "trust LOW view"


def find_real_sets(root) -> dict[str, dict[str, tuple]]:
    """``{rig: {set: (master csv, sub csv)}}`` of a folder of dual Azure Kinect recordings, sorted.

    A set is a pair of folders ``NN_master`` and ``NN_sub`` each holding ``positions_3d.csv`` (Body
    Tracking SDK output, as in ``azure_kinect_dual_bodytracking_csv``); a rig is a folder of sets.
    ``root`` is either one rig folder or a folder of rig folders (both: its own sets are the rig
    named after it). A master without its sub (or the reverse), a pair without ``positions_3d.csv``
    or a folder with no set at all is an :class:`InputValueError` naming the folder.
    """
    from pathlib import Path

    root = Path(root)
    if not root.is_dir():
        raise InputValueError(f"{root}: not a folder; expected a folder of rigs, each with NN_master/NN_sub set folders")
    candidates = [root] + sorted(p for p in root.iterdir() if p.is_dir() and not _side_of(p))
    found: dict[str, dict[str, tuple]] = {}
    for folder in candidates:
        sets = _sets_in(folder)
        if sets:
            found[folder.name] = sets
    if not found:
        raise InputValueError(
            f"{root}: no real sets found; expected rig folders (or one rig folder) holding set folders "
            f"NN_master and NN_sub with {POSITIONS_FILE} in each (as in azure_kinect_dual_bodytracking_csv)"
        )
    return found


def _side_of(path) -> str | None:
    name, _, side = path.name.rpartition("_")
    return side if name and side in SET_SIDES else None


def _sets_in(folder) -> dict[str, tuple]:
    sides: dict[str, dict[str, object]] = {}
    for p in sorted(folder.iterdir()):
        if p.is_dir() and _side_of(p):
            name, _, side = p.name.rpartition("_")
            sides.setdefault(name, {})[side] = p
    sets = {}
    for name, have in sorted(sides.items()):
        missing = [f"{name}_{s}" for s in SET_SIDES if s not in have]
        if missing:
            raise InputValueError(f"{folder}: set {name} has no {' and no '.join(missing)} folder; every set needs both {name}_master and {name}_sub")
        files = tuple(have[s] / POSITIONS_FILE for s in SET_SIDES)
        for f in files:
            if not f.is_file():
                raise InputValueError(f"{f.parent}: no {POSITIONS_FILE} (the Body Tracking SDK's joint positions of this camera)")
        sets[name] = files
    return sets


def read_real_set(master_csv, sub_csv, *, tolerance_us: int = MATCH_TOLERANCE_US):
    """One set as a two-camera :class:`~skelfuse.io.Session` (positions float32[T, 2, J, 3] mm in
    each camera's depth frame, confidence uint8[T, 2, J]; frames matched by device timestamp within
    ``tolerance_us`` µs), its rig calibrated from its own skeletons
    (:func:`~skelfuse.calibration.calibrate_from_skeletons`, world = the master's depth frame):
    nothing about the rig is given. An error names the set's folder."""
    from .. import calibration, io
    from ..errors import SkelfuseError

    try:
        recs = [io.read_k4abt_csv(path, orientations=False) for path in (master_csv, sub_csv)]
        session = io.match_frames(recs, tolerance_us=tolerance_us, min_cameras=2)
        session.rig = calibration.calibrate_from_skeletons(session.positions, session.confidence)
    except SkelfuseError as e:
        folder = getattr(master_csv, "parent", master_csv)
        raise type(e)(f"{folder} (with its sub): {e}") from e
    return session


def read_real_sets(root, *, progress: bool = False) -> dict[str, dict[str, object]]:
    """``{rig: {set: Session}}`` for every set :func:`find_real_sets` finds under ``root``, each read
    and calibrated from its own skeletons by :func:`read_real_set`; ``progress`` shows a bar over sets."""
    from tqdm import tqdm

    found = find_real_sets(root)
    jobs = [(rig, name, files) for rig, sets in found.items() for name, files in sets.items()]
    out: dict[str, dict[str, object]] = {rig: {} for rig in found}
    for rig, name, files in tqdm(jobs, desc="reading + calibrating", unit="set", disable=not progress):
        out[rig][name] = read_real_set(*files)
    return out


def calibration_summary(rig) -> dict:
    """What a set's skeleton calibration found, per camera after the first: the rotation from the
    world (the first camera's frame) in degrees and the camera's position in mm; the fit's median and
    p90 residual (mm) and whether it is trusted."""
    world_from_camera = np.asarray(rig.world_from_camera, float)
    cameras = []
    for m in world_from_camera[1:]:
        angle = np.degrees(np.arccos(np.clip((np.trace(m[:3, :3]) - 1) / 2, -1.0, 1.0)))
        cameras.append({"rotation_deg": float(angle), "translation_mm": [float(v) for v in m[:3, 3]]})
    res = rig.residuals or {}
    return {
        "cameras": cameras,
        "median_mm": _float_or_none(res.get("median_mm")),
        "p90_mm": _float_or_none(res.get("p90_mm")),
        "trusted": bool(res.get("trusted", True)),
    }


def _float_or_none(v) -> float | None:
    return None if v is None else float(v)


def real_data_tests(sessions: dict[str, object], model=None, *, progress: bool = False, desc: str = "testing", fuser_options: dict | None = None) -> dict[str, dict]:
    """:func:`real_data_test` of every session of ``{set: Session}`` → ``{set: result}``.

    A set where no joint is LOW in one camera and MEDIUM in the other has nothing to measure: its
    result is ``{"skipped": reason}``. With a ``model`` the Fuser refuses for a rig none of its
    training rigs is, the result is ``{"refused": the ModelError's message}`` — the correct answer of
    a network whose inputs are bound to its training rigs, reported as such.
    """
    from tqdm import tqdm

    from ..errors import ModelError

    out = {}
    for name, session in tqdm(list(sessions.items()), desc=desc, unit="set", disable=not progress, leave=False):
        if len(hidden_cases(session.confidence)[0]) == 0:
            out[name] = {"skipped": "no joint is LOW in one camera and MEDIUM in the other"}
            continue
        try:
            out[name] = real_data_test(session, model, fuser_options=fuser_options)
        except ModelError as refused:
            out[name] = {"refused": str(refused)}
    return out



def pooled(results) -> dict | None:
    """Pool several :func:`real_data_test` results (a list, or ``{set: result}``; skipped and refused
    ones are left out) → ``{"cases", "frames", "sets", "methods": {name: {"mean_mm", "ratio_to_low",
    "coverage"}}}``, or None when none is left.

    ``mean_mm`` is the mean error (mm) over every case of every set with an answer (each set's mean
    weighted by its cases × coverage, so it is the mean over the pooled cases); ``ratio_to_low`` that
    mean ÷ the pooled mean of trusting the LOW guess; ``coverage`` the share of cases with an answer.
    Medians are not poolable from the summaries and are left out.
    """
    items = list(results.values()) if isinstance(results, dict) else list(results)
    items = [r for r in items if "methods" in r]
    if not items:
        return None
    cases = sum(r["cases"] for r in items)
    methods = {}
    for name in items[0]["methods"]:
        answered = [(r["methods"][name]["mean_mm"], r["cases"] * r["methods"][name]["coverage"]) for r in items if name in r["methods"]]
        weight = sum(w for m, w in answered if m is not None)
        mean = sum(m * w for m, w in answered if m is not None) / weight if weight > 0 else None
        methods[name] = {"mean_mm": mean, "coverage": weight / cases}
    low = methods[LOW_METHOD]["mean_mm"]
    for m in methods.values():
        m["ratio_to_low"] = m["mean_mm"] / low if m["mean_mm"] is not None and low else None
    unmasked = {}
    if all("unmasked" in r for r in items):
        parts = [r["unmasked"] for r in items]
        count = sum(u["observations"] for u in parts)
        mean = {k: sum(u[k] * u["observations"] for u in parts) / count for k in ("robust_mm", "mlp_mm")} if count else {}
        unmasked = {"unmasked": {"observations": count, **mean}}
    return {
        **unmasked,
        "cases": int(cases),
        "frames": int(sum(r["frames"] for r in items)),
        "sets": len(items),
        "methods": methods,
    }


def leave_one_rig_out(
    sets: dict[str, dict[str, object]], *, seed: int = 0, progress: bool = False, fuser_options: dict | None = None, **train_options
) -> list[dict]:
    """Train the network on each rig's sets in turn and test it on every other rig's.

    ``sets``: ``{rig: {set: Session}}`` (:func:`read_real_sets`; at least two rigs, each set with its
    own rig). For each training rig the network is trained self-supervised on all of its sets
    (``skelfuse.training.train(..., target="consensus", seed=seed, **train_options)``: the trainer's
    defaults unless ``train_options`` say otherwise) and every set of each other rig gets
    :func:`real_data_tests` with it. Returns one entry per (training rig, test rig): ``{"trained_on",
    "tested_on", "train_sets", "train_seconds", "epochs", "sets": {set: result | {"refused": msg}},
    "pooled": pooled(sets) or None, "refused": {set: msg}}``. A refusal (``ModelError``: the model
    records its training rigs and a Fuser refuses another) is the correct behaviour and reported.
    """
    import time

    from ..training import history_of, train

    if len(sets) < 2:
        raise InputValueError(f"leave_one_rig_out: needs sets of at least two rigs, got {len(sets)} ({', '.join(sets) or 'none'})")
    out = []
    for train_rig, train_sessions in sets.items():
        t0 = time.perf_counter()
        model = train(list(train_sessions.values()), target="consensus", seed=seed, progress=progress, **train_options)
        seconds = time.perf_counter() - t0
        for test_rig, test_sessions in sets.items():
            if test_rig == train_rig:
                continue
            results = real_data_tests(test_sessions, model, progress=progress, desc=f"{train_rig} → {test_rig}", fuser_options=fuser_options)
            out.append(
                {
                    "trained_on": train_rig,
                    "tested_on": test_rig,
                    "train_sets": list(train_sessions),
                    "train_seconds": seconds,
                    "epochs": len(history_of(model)),
                    "sets": results,
                    "pooled": pooled(results),
                    "refused": {name: r["refused"] for name, r in results.items() if "refused" in r},
                }
            )
    return out


def evaluate_real_sets(
    root, *, network: bool = False, model=None, seed: int = 0, progress: bool = False, **train_options
) -> dict:
    """The masked-joint completion test on every real set under ``root`` (:func:`find_real_sets`),
    per rig and pooled, as a JSON-able dict.

    Every set is calibrated from its own skeletons; nothing is tuned to the sets (the fusers' and the
    trainer's defaults). ``{"root", "rigs": {rig: {"sets": {set: {"frames", "calibration", "test"}},
    "pooled"}}, "pooled", "leave_one_rig_out": [...] (with ``network``; :func:`leave_one_rig_out`),
    "model": {...} (with a ``model``: its test on every set, refusals included)}``. Errors in mm
    against the hidden MEDIUM value; ``ratio_to_low`` ÷ trusting the LOW guess.
    """
    if network:
        rigs = find_real_sets(root)  # before minutes of reading and calibrating
        if len(rigs) < 2:
            raise InputValueError(f"{root}: leave-one-rig-out needs at least two rig folders of sets, found {len(rigs)} ({', '.join(rigs)})")
    sets = read_real_sets(root, progress=progress)
    out: dict = {"root": str(root), "rigs": {}}
    every = []
    for rig, sessions in sets.items():
        results = real_data_tests(sessions, progress=progress, desc=f"testing {rig}")
        every += list(results.values())
        out["rigs"][rig] = {
            "sets": {
                name: {"frames": int(s.num_frames), "calibration": calibration_summary(s.rig), "test": results[name]}
                for name, s in sessions.items()
            },
            "pooled": pooled(results),
        }
    out["pooled"] = pooled(every)
    if model is not None:
        tested = {rig: real_data_tests(sessions, model, progress=progress, desc=f"model on {rig}") for rig, sessions in sets.items()}
        out["model"] = {
            "rigs": {rig: {"sets": r, "pooled": pooled(r), "refused": {n: x["refused"] for n, x in r.items() if "refused" in x}} for rig, r in tested.items()},
            "pooled": pooled([x for r in tested.values() for x in r.values()]),
        }
    if network:
        out["leave_one_rig_out"] = leave_one_rig_out(sets, seed=seed, progress=progress, **train_options)
    return out


def completion_table(summary: dict) -> str:
    """A Markdown table of a :func:`pooled` (or :func:`real_data_test`) result: each method's mean
    error in mm against the hidden MEDIUM value and its ratio to trusting the LOW guess."""
    lines = ["| method | mean error mm | ÷ trusting LOW |", "|---|---:|---:|"]
    for name, m in summary["methods"].items():
        mean = "–" if m["mean_mm"] is None else f"{m['mean_mm']:.1f}"
        ratio = "–" if m["ratio_to_low"] is None else f"{m['ratio_to_low']:.3f}"
        lines.append(f"| {name} | {mean} | {ratio} |")
    return "\n".join(lines) + "\n"


REAL_SETS_INTRO = (
    "Where one camera sees a joint MEDIUM (observed) and the other only guesses it LOW, the MEDIUM value "
    "is hidden from every method and kept as the reference (a real recording has no truth; the hidden "
    "observation, noise ≈ 10–25 mm, is the best there is). Mean error in mm of each method's answer "
    "against it, and that mean ÷ trusting the LOW guess (below 1: better than the guess). Beside the "
    "fusers (with their memory across frames) the baselines that learn nothing — trusting LOW, holding "
    "the joint's last observed value — and `robust` without its memory. Every set is calibrated from its "
    "own skeletons; nothing is tuned to these sets here (the fusers' and the trainer's defaults; the "
    "memory's settings were chosen once on bjarne_trial, arne_flywheel held out). Pooled "
    "figures are over every hidden joint of the sets pooled (case-weighted)."
)


def real_sets_markdown(results: dict) -> str:
    """Markdown of :func:`evaluate_real_sets`'s result: the sets and their calibrations, the table per
    rig and pooled, a given model's test and the leave-one-rig-out network (or its refusal)."""
    rigs = results["rigs"]
    count = sum(len(r["sets"]) for r in rigs.values())
    lines = [
        "# Masked-joint completion on real recordings",
        "",
        f"`{results['root']}`: {count} sets of {len(rigs)} rig{'s' if len(rigs) != 1 else ''} ({', '.join(rigs)}).",
        "",
        REAL_SETS_INTRO,
        "",
        "## Sets",
        "",
        "| rig | set | frames | hidden joints | 2nd camera from the 1st (skeleton calibration) | fit residual median mm | trusting LOW mm | hold last seen mm | robust mm | robust ÷ LOW |",
        "|---|---|---:|---:|---|---:|---:|---:|---:|---:|",
    ]
    for rig, r in rigs.items():
        for name, s in r["sets"].items():
            cal, test = s["calibration"], s["test"]
            pose = "; ".join(f"{c['rotation_deg']:.1f}° / ({', '.join(f'{v:.0f}' for v in c['translation_mm'])}) mm" for c in cal["cameras"])
            pose += "" if cal["trusted"] else " (not trusted)"
            resid = "–" if cal["median_mm"] is None else f"{cal['median_mm']:.1f}"
            if "methods" in test:
                m = test["methods"]
                cells = [str(test["cases"]), _mm(m[LOW_METHOD]), _mm(m["hold last seen"]), _mm(m["robust"]), _ratio_cell(m["robust"])]
            else:
                cells = ["0", "–", "–", "–", test.get("skipped", "–")]
            lines.append(f"| {rig} | {name} | {s['frames']} | {cells[0]} | {pose} | {resid} | " + " | ".join(cells[1:]) + " |")
    lines.append("")
    for rig, r in rigs.items():
        lines += _section(f"## {rig}", r["pooled"], "")
    lines += _section(f"## {'All rigs' if len(rigs) > 2 else 'Both rigs' if len(rigs) == 2 else 'All sets'} pooled", results["pooled"], "")
    if "model" in results:
        lines += ["## The given model", ""]
        for rig, r in results["model"]["rigs"].items():
            lines += _tested(f"### on {rig}", r)
    if "leave_one_rig_out" in results:
        lines += [
            "## Leave one rig out: the network",
            "",
            "Trained self-supervised (`target=\"consensus\"`: geometry-free by default, its input in the "
            "body's frame) on every set of one rig (each with its own calibration), tested on the other rig's "
            "sets. A model fed in the world's orientation (`input_frame=\"world\"`) records its training rigs "
            "and a Fuser refuses a rig none of them is (`ModelError`): such a refusal is the correct answer and "
            "is reported as such.",
            "",
        ]
        for e in results["leave_one_rig_out"]:
            title = (
                f"### trained on {e['trained_on']} ({_count(len(e['train_sets']), 'set')}, {_count(e['epochs'], 'epoch')}, "
                f"{e['train_seconds']:.0f} s), tested on {e['tested_on']}"
            )
            lines += _tested(title, e)
    return "\n".join(lines).rstrip() + "\n"


def _tested(title: str, entry: dict) -> list[str]:
    lines = []
    if entry["pooled"] is not None:
        lines += _section(title, entry["pooled"], " accepted")
    else:
        lines += [f"{title}: refused", ""]
    refused = entry["refused"]
    if refused:
        first, message = next(iter(refused.items()))
        lines += [f"Refused on {_count(len(refused), 'set')} of {len(entry['sets'])} ({', '.join(refused)}); on {first}:", "", f"> {message}", ""]
        if len(set(refused.values())) > 1:
            lines += ["(on the others alike, with their own figures: every message is in results.json)", ""]
    return lines


def _count(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def _section(title: str, summary: dict | None, suffix: str) -> list[str]:
    if summary is None:
        return [f"{title}: no set with a hidden joint", ""]
    lines = [f"{title}: {summary['cases']} hidden MEDIUM joints in {_count(summary['sets'], 'set')}{suffix}", "", completion_table(summary)]
    u = summary.get("unmasked")
    if u and u.get("robust_mm"):
        lines += [
            f"Nothing hidden, {u['observations']} joints seen MEDIUM or better: the network's joints are {u['mlp_mm']:.1f} mm from "
            f"the views that see them, `robust`'s {u['robust_mm']:.1f} mm ({u['mlp_mm'] / u['robust_mm']:.2f}×).",
            "",
        ]
    return lines


def _mm(m: dict) -> str:
    return "–" if m["mean_mm"] is None else f"{m['mean_mm']:.1f}"


def _ratio_cell(m: dict) -> str:
    return "–" if m["ratio_to_low"] is None else f"{m['ratio_to_low']:.3f}"
