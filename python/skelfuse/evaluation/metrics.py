"""Error metrics of a fused (or single-view) skeleton sequence against the truth.

Every function takes ``pred`` and ``truth`` float32[T, J, 3] in the world frame (mm); NaN in
``pred`` means "no estimate" and is left out of the averages (the share of estimates is reported
as ``coverage``). Joint groups and left/right pairs are found from the topology's joint names, so
K4ABT 32 and Kinect v2 25 both work.
"""

from __future__ import annotations

import numpy as np

from .._core import LOW
from ..errors import ShapeError

#: Joint groups by name prefix (checked in this order; the first match wins).
GROUP_PREFIXES: dict[str, tuple[str, ...]] = {
    "hands": ("WRIST", "HAND", "THUMB"),
    "arms": ("SHOULDER", "ELBOW"),
    "feet": ("FOOT",),
    "legs": ("KNEE", "ANKLE"),
    "head": ("HEAD", "NOSE", "EYE", "EAR", "NECK"),
    "torso": ("PELVIS", "SPINE", "CLAVICLE", "HIP"),
}
#: Joints whose left/right labels decide the swap rate (limbs far from the body's midline).
SWAP_PREFIXES = ("ELBOW", "WRIST", "HAND", "KNEE", "ANKLE", "FOOT")


def joint_groups(names: list[str]) -> dict[str, np.ndarray]:
    """Group name → joint indices (every joint in exactly one group; unknown names go to torso)."""
    out: dict[str, list[int]] = {g: [] for g in GROUP_PREFIXES}
    for i, n in enumerate(names):
        upper = n.upper()
        group = next((g for g, pre in GROUP_PREFIXES.items() if upper.startswith(pre)), "torso")
        out[group].append(i)
    return {g: np.asarray(idx, dtype=int) for g, idx in out.items() if idx}


def check_pair(pred: np.ndarray, truth: np.ndarray) -> None:
    if pred.shape != truth.shape or pred.ndim != 3 or pred.shape[-1] != 3:
        raise ShapeError(f"expected pred and truth of the same shape (T, J, 3), got {pred.shape} and {truth.shape}")


def joint_errors(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """float64[T, J]: Euclidean error per joint (NaN where either is missing)."""
    check_pair(pred, truth)
    return np.linalg.norm(pred.astype(np.float64) - truth.astype(np.float64), axis=-1)


def mean_where(errors: np.ndarray, select: np.ndarray | None = None) -> float | None:
    """Mean of the finite ``errors`` where ``select`` (None when there are none)."""
    e = errors if select is None else np.where(select, errors, np.nan)
    finite = np.isfinite(e)
    return float(e[finite].mean()) if finite.any() else None


def bone_length_error(pred: np.ndarray, truth: np.ndarray, parents: np.ndarray) -> float | None:
    """Mean absolute difference (mm) of every bone's length from the truth's."""
    child = np.nonzero(np.asarray(parents) >= 0)[0]
    par = np.asarray(parents)[child]
    lp = np.linalg.norm(pred[:, child] - pred[:, par], axis=-1)
    lt = np.linalg.norm(truth[:, child] - truth[:, par], axis=-1)
    return mean_where(np.abs(lp - lt))


def jitter(pred: np.ndarray) -> float | None:
    """Mean norm of the second difference ``p[t+1] − 2 p[t] + p[t−1]`` (mm per frame²)."""
    if len(pred) < 3:
        return None
    acc = pred[2:] - 2.0 * pred[1:-1] + pred[:-2]
    return mean_where(np.linalg.norm(acc, axis=-1))


def swap_rate(pred: np.ndarray, truth: np.ndarray, topology) -> float | None:
    """Share of frames whose left/right limbs fit the truth better mirrored than as labelled
    (``topology``'s twin table, :attr:`skelfuse.Topology.twins`)."""
    names = list(topology.names)
    mirror = np.asarray(topology.twins)
    limbs = np.asarray([i for i, n in enumerate(names) if n.upper().startswith(SWAP_PREFIXES) and mirror[i] != i])
    if len(limbs) == 0:
        return None
    as_labelled = np.linalg.norm(pred[:, limbs] - truth[:, limbs], axis=-1)
    mirrored = np.linalg.norm(pred[:, mirror[limbs]] - truth[:, limbs], axis=-1)
    ok = np.isfinite(as_labelled).all(axis=1) & np.isfinite(mirrored).all(axis=1)
    if not ok.any():
        return None
    return float((mirrored[ok].sum(axis=1) < as_labelled[ok].sum(axis=1)).mean())


def occlusion_masks(confidence: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """bool[T, J] each: joints LOW/NONE in at least one view, and in every view."""
    hidden = confidence <= LOW
    return hidden.any(axis=1), hidden.all(axis=1)


def sequence_metrics(pred: np.ndarray, truth: np.ndarray, confidence: np.ndarray, topology) -> dict:
    """All metrics of one method on one session (see the module docs); values in mm."""
    err = joint_errors(pred, truth)
    occ_any, occ_all = occlusion_masks(confidence)
    names = list(topology.names)
    has_truth = np.isfinite(truth).all(axis=-1)
    out = {
        "mpjpe_mm": mean_where(err),
        "mpjpe_occluded_any_mm": mean_where(err, occ_any),
        "mpjpe_occluded_all_mm": mean_where(err, occ_all),
        "mpjpe_visible_all_mm": mean_where(err, ~occ_any),
        "groups_mm": {g: mean_where(err[:, idx]) for g, idx in joint_groups(names).items()},
        "per_joint_mm": {n: mean_where(err[:, j]) for j, n in enumerate(names)},
        "bone_length_error_mm": bone_length_error(pred, truth, np.asarray(topology.parents)),
        "jitter_mm": jitter(pred),
        "swap_rate": swap_rate(pred, truth, topology),
        "coverage": float(np.isfinite(err).sum() / max(has_truth.sum(), 1)),
    }
    return out
