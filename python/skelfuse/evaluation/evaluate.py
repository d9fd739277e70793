"""``evaluate(fuser_or_model, session)``: every fuser against the truth on one session.

Methods: each single camera (its view mapped into the world, nothing fused), the hand-made fusers
``mean``, ``confidence`` and ``robust``, the network ``mlp`` (when a model is given) and
``mlp+filter`` (the network's output through a One-Euro filter), for a residual model
``mlp offset alone`` (the same model with every correction zero, :meth:`FusionModel.offset_only`:
the hand-made fusion it corrects; what the network learned is the difference to ``mlp``), and — to
show what the mirrored-view fix and the hand prior buy — ``confidence, no mirror fix``, ``mlp, no
mirror fix``, ``confidence, no hand prior`` and ``mlp, no hand prior``. Metrics: see :mod:`.metrics`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .. import _core
from ..errors import InputValueError
from ..one_euro import OneEuroConfig, one_euro
from ..session import TRUTH_STAND_INS
from .metrics import sequence_metrics

HAND_METHODS = ("mean", "confidence", "robust")
DEFAULT_FPS = 30.0


def session_fps(session) -> float:
    """Frame rate from the metadata, else from the master's timestamps, else 30."""
    fps = session.metadata.get("fps") if session.metadata else None
    if fps:
        return float(fps)
    ts = session.timestamps_us[:, 0].astype(np.float64)
    steps = np.diff(ts[ts > 0])
    steps = steps[steps > 0]
    return float(1e6 / np.median(steps)) if len(steps) else DEFAULT_FPS


def single_view(session, k: int) -> np.ndarray:
    """float32[T, J, 3]: camera k's skeleton in the world, NaN where it reports NONE."""
    world = _core.transform_points(
        np.asarray(session.rig.world_from_camera[k], np.float64),
        np.ascontiguousarray(session.positions[:, k], np.float32),
    )
    return np.where((session.confidence[:, k] > 0)[..., None], world, np.nan).astype(np.float32)


def fused(session, method, **fuser_options) -> np.ndarray:
    """float32[T, J, 3]: a fresh :class:`~skelfuse.Fuser` run over the whole session in order."""
    fuser = _core.Fuser(session.rig, method, topology=session.topology, **fuser_options)
    return fuser.fuse_batch(
        np.ascontiguousarray(session.positions, np.float32), np.ascontiguousarray(session.confidence, np.uint8)
    )


def predictions(
    session,
    model=None,
    *,
    filter_config: OneEuroConfig = OneEuroConfig(),
    cameras: bool = True,
    fuser_options: dict | None = None,
    without_mirror_fix: bool = True,
    without_hand_prior: bool = True,
) -> dict[str, np.ndarray]:
    """Method name → float32[T, J, 3] world mm for every method evaluated."""
    if session.rig is None:
        raise InputValueError("session has no rig: evaluate needs calibrated cameras")
    opts = fuser_options or {}
    out: dict[str, np.ndarray] = {}
    if cameras:
        for k, cam in enumerate(session.rig.camera_ids):
            out[f"camera {cam}"] = single_view(session, k)
    for m in HAND_METHODS:
        out[m] = fused(session, m, **opts)
    if model is not None:
        out["mlp"] = fused(session, model, **opts)
        out["mlp+filter"] = one_euro(out["mlp"], session_fps(session), filter_config)
        offset = model.offset_only()
        if offset is not None:
            out["mlp offset alone"] = fused(session, offset, **opts)
    if without_mirror_fix:
        out["confidence, no mirror fix"] = fused(session, "confidence", **{**opts, "fix_mirrored": False})
        if model is not None:
            out["mlp, no mirror fix"] = fused(session, model, **{**opts, "fix_mirrored": False})
    if without_hand_prior:
        out["confidence, no hand prior"] = fused(session, "confidence", **{**opts, "hand_prior": False})
        if model is not None:
            out["mlp, no hand prior"] = fused(session, model, **{**opts, "hand_prior": False})
    return out


def evaluate(
    fuser_or_model=None,
    session=None,
    *,
    filter_config: OneEuroConfig = OneEuroConfig(),
    cameras: bool = True,
    return_predictions: bool = False,
    fuser_options: dict | None = None,
    without_mirror_fix: bool = True,
    without_hand_prior: bool = True,
):
    """Metrics of every method on ``session`` (which must have ``truth``) → dict (JSON-able).

    ``fuser_or_model``: a :class:`~skelfuse.FusionModel` (adds ``mlp``, ``mlp+filter`` and, if
    residual, ``mlp offset alone``), a path to a model file, or None (baselines only). Returns ``{"session": …, "methods": {name: metrics}}``;
    with ``return_predictions=True`` a tuple (that dict, {name: float32[T,J,3]}).
    """
    if session is None:
        raise InputValueError("evaluate: expected a session")
    if session.truth is None:
        raise InputValueError(
            "evaluate: the session has no truth (a real recording?); use skelfuse.evaluation.real_data_test for real data"
        )
    model = fuser_or_model
    if isinstance(model, (str, bytes)) or hasattr(model, "__fspath__"):
        model = _core.FusionModel.load(model)
    if model is not None and not isinstance(model, _core.FusionModel):
        raise InputValueError(
            f"fuser_or_model: expected a FusionModel, a model path or None, got {type(model).__name__}"
        )
    preds = predictions(
        session,
        model,
        filter_config=filter_config,
        cameras=cameras,
        fuser_options=fuser_options,
        without_mirror_fix=without_mirror_fix,
        without_hand_prior=without_hand_prior,
    )
    topology = session.topology if session.topology is not None else _core.K4ABT_32
    truth = session.measured_truth()
    result = {
        "session": {
            "frames": session.num_frames,
            "cameras": [int(c) for c in session.rig.camera_ids],
            **{
                k: session.metadata[k]
                for k in ("source", "motion", "seed", "fps", "swapped_share", TRUTH_STAND_INS)
                if k in session.metadata
            },
        },
        "filter": {"one_euro": dataclasses.asdict(filter_config), "lag_at_rest_s": filter_config.lag_s()},
        "methods": {name: sequence_metrics(p, truth, session.confidence, topology) for name, p in preds.items()},
    }
    return (result, preds) if return_predictions else result


def merge(results: list[dict]) -> dict:
    """Frame-weighted average of several sessions' results (same methods) into one result."""
    if not results:
        raise InputValueError("merge: no results")
    weights = np.asarray([r["session"]["frames"] for r in results], np.float64)
    methods = {}
    for name in results[0]["methods"]:
        methods[name] = _average([r["methods"][name] for r in results], weights)
    return {
        "session": {"frames": int(weights.sum()), "sessions": [r["session"] for r in results]},
        "filter": results[0].get("filter", {}),
        "methods": methods,
    }


def _average(items: list, weights: np.ndarray):
    first = items[0]
    if isinstance(first, dict):
        return {k: _average([i[k] for i in items], weights) for k in first}
    vals = np.asarray([np.nan if v is None else v for v in items], np.float64)
    ok = np.isfinite(vals)
    return float(np.average(vals[ok], weights=weights[ok])) if ok.any() else None
