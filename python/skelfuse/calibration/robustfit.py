"""Outlier-robust rigid fits of 3D correspondences: RANSAC start, then trimmed Kabsch.

Skeleton joints seen by two cameras disagree by a few centimetres normally (the tracker puts joints
inside the body, differently from each side) and by decimetres when a view is wrong (occlusion,
left/right swaps). A plain least-squares fit is pulled by the bad ones; this fit starts from the
RANSAC consensus and then refits on the best ``keep`` fraction until the set no longer changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import apply, transform_difference, weighted_kabsch

#: Fraction of correspondences a trimmed fit keeps: joints disagree with a long tail (p90 about
#: twice the median), and dropping the worst ~15 % removes it without biasing the fit (on the real
#: dual recording 0.8-0.9 all give the same pose within 0.1 deg / 3 mm; 0.5 starts to bias it).
TRIM_KEEP = 0.85
#: RANSAC inlier distance, mm: a few times the normal view-to-view disagreement (~23 mm median).
RANSAC_THRESHOLD_MM = 80.0
RANSAC_ITERATIONS = 200
#: Trimmed iterations stop when the pose changes less than this (degrees, mm).
CONVERGED_DEG, CONVERGED_MM = 1e-4, 1e-3
MAX_TRIM_ITERATIONS = 50
#: Re-gating rounds of robust_fit (the gate settles in 2-3 on real data).
MAX_GATE_ITERATIONS = 10
#: Three points closer than this to a line (smallest singular value, mm) make a useless RANSAC sample.
MIN_SAMPLE_SPREAD_MM = 50.0


@dataclass
class RobustFit:
    """target_from_source float64[4,4]; residuals_mm float64[N] of every correspondence; inliers bool[N]."""

    target_from_source: np.ndarray
    residuals_mm: np.ndarray
    inliers: np.ndarray


def ransac_kabsch(
    source: np.ndarray,
    target: np.ndarray,
    groups: np.ndarray | None = None,
    threshold_mm: float = RANSAC_THRESHOLD_MM,
    iterations: int = RANSAC_ITERATIONS,
    seed: int = 0,
) -> np.ndarray:
    """Best ``target_from_source`` by inlier count over minimal 3-point samples.

    ``groups`` (int[N], e.g. the frame of each joint) makes the three points of a sample come from
    different groups, so a sample spans the space the person moved through, not one pose.
    """
    rng = np.random.default_rng(seed)
    n = len(source)
    best, best_count = weighted_kabsch(source, target), -1
    for _ in range(iterations):
        idx = _sample(rng, n, groups)
        spread = np.linalg.svd(source[idx] - source[idx].mean(axis=0), compute_uv=False)
        if spread[1] < MIN_SAMPLE_SPREAD_MM:
            continue
        m = weighted_kabsch(source[idx], target[idx])
        count = int(np.sum(np.linalg.norm(apply(m, source) - target, axis=1) < threshold_mm))
        if count > best_count:
            best, best_count = m, count
    inl = np.linalg.norm(apply(best, source) - target, axis=1) < threshold_mm
    return weighted_kabsch(source[inl], target[inl]) if inl.sum() >= 3 else best


def trimmed_kabsch(
    source: np.ndarray,
    target: np.ndarray,
    initial: np.ndarray | None = None,
    keep: float = TRIM_KEEP,
    max_iterations: int = MAX_TRIM_ITERATIONS,
) -> RobustFit:
    """Iteratively refit ``target_from_source`` on the ``keep`` fraction with the smallest residuals."""
    m = weighted_kabsch(source, target) if initial is None else initial
    inl = np.ones(len(source), dtype=bool)
    for _ in range(max_iterations):
        r = np.linalg.norm(apply(m, source) - target, axis=1)
        inl = r <= np.quantile(r, keep)
        new = weighted_kabsch(source[inl], target[inl])
        d_deg, d_mm = transform_difference(new, m)
        m = new
        if d_deg < CONVERGED_DEG and d_mm < CONVERGED_MM:
            break
    r = np.linalg.norm(apply(m, source) - target, axis=1)
    return RobustFit(m, r, r <= np.quantile(r, keep))


def robust_fit(
    source: np.ndarray,
    target: np.ndarray,
    groups: np.ndarray | None = None,
    seed: int = 0,
    threshold_mm: float = RANSAC_THRESHOLD_MM,
) -> RobustFit:
    """RANSAC start, then trimmed Kabsch: ``target ≈ T · source`` for float[N,3] mm correspondences.

    The trimmed stage only sees correspondences within ``threshold_mm`` of the current fit (gross
    outliers can be far more than the trimmed 15 %), re-gated until the gate no longer changes.
    Residuals and inliers are reported for every correspondence.
    """
    m = ransac_kabsch(source, target, groups, threshold_mm=threshold_mm, seed=seed)
    gate = np.zeros(len(source), dtype=bool)
    for _ in range(MAX_GATE_ITERATIONS):
        new_gate = np.linalg.norm(apply(m, source) - target, axis=1) < threshold_mm
        if new_gate.sum() < 3 or np.array_equal(new_gate, gate):
            break
        gate = new_gate
        m = trimmed_kabsch(source[gate], target[gate], m).target_from_source
    r = np.linalg.norm(apply(m, source) - target, axis=1)
    return RobustFit(m, r, gate & (r <= np.quantile(r[gate], TRIM_KEEP)) if gate.any() else gate)


def _sample(rng: np.random.Generator, n: int, groups: np.ndarray | None) -> np.ndarray:
    if groups is None:
        return rng.choice(n, 3, replace=False)
    idx = rng.choice(n, 12, replace=False) if n >= 12 else rng.choice(n, 3, replace=False)
    _, first = np.unique(groups[idx], return_index=True)
    pick = idx[np.sort(first)][:3]
    return pick if len(pick) == 3 else rng.choice(n, 3, replace=False)
