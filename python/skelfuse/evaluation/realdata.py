"""The real-data test (issue 6 §5): hide what one camera saw well, and see who recovers it.

Where one camera reports a joint MEDIUM (observed) and another LOW (predicted), the MEDIUM value
is hidden from the fusers (set to NONE) and kept as the reference; every method fuses the rest,
and its error against the hidden value is reported beside the error of simply trusting the LOW
view. There is no ground truth in a real recording: the hidden MEDIUM observation (noise ≈ 10–25 mm)
is the best reference there is, and every method is measured against the same one.

Beside the fusers (with their memory across frames, and ``robust`` without it) two baselines that
learn nothing: trusting the LOW view, and holding the joint's last observed value (the mean of the
views that saw it MEDIUM or better in the latest frame that had one; the LOW view where none had).
"""

from __future__ import annotations

import numpy as np

from .. import _core
from ..errors import InputValueError
from .evaluate import HAND_METHODS, fused, single_view

NONE, LOW, MEDIUM = 0, 1, 2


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
    return {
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
