"""Two-view statistics that the simulator is fitted on, computed the same way for real and simulated data.

Given two cameras' skeletons of the same ticks (each in its own depth frame), a trimmed Kabsch fit
maps the second view into the first on joints both report MEDIUM; the residual per joint is the
*disagreement* between the views (mm). It is summarised separately where both views say MEDIUM
and where one says LOW and the other MEDIUM, together with each view's share of each confidence
level. These are the numbers in ``shared/data/README.md`` (22–23 mm median, p90 ≈ 50 mm; 46–64 mm
where one view is LOW). Two cameras at an angle also tell how the noise is shaped: the disagreement
along their optical axes against across them (:func:`depth_axis_ratio`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._core import LOW, MEDIUM, NONE
from ..errors import InputValueError, ShapeError
#: Share of the pairs kept by each trimming round of the Kabsch fit (the worst 20 % are outliers:
#: LOW predictions, left/right swaps).
TRIM_KEEP = 0.8
TRIM_ROUNDS = 4
#: Joints with fewer MEDIUM–MEDIUM samples do not count in :func:`depth_axis_ratio`.
AXIS_MIN_SAMPLES = 200
#: Share of each joint's disagreements (the smallest) that :func:`depth_axis_ratio` keeps.
AXIS_TRIM_KEEP = 0.9


def kabsch(points_src: np.ndarray, points_dst: np.ndarray) -> np.ndarray:
    """float64[4,4] rigid ``dst_from_src`` minimising the squared distances of N ≥ 3 point pairs (mm)."""
    src = np.asarray(points_src, dtype=np.float64)
    dst = np.asarray(points_dst, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3:
        raise ShapeError(f"kabsch: expected two (N, 3) arrays of equal shape, got {src.shape} and {dst.shape}")
    if len(src) < 3:
        raise InputValueError(f"kabsch: need at least 3 point pairs, got {len(src)}")
    cs, cd = src.mean(0), dst.mean(0)
    u, _, vt = np.linalg.svd((src - cs).T @ (dst - cd))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = cd - rot @ cs
    return out


def trimmed_kabsch(points_src: np.ndarray, points_dst: np.ndarray, keep: float = TRIM_KEEP, rounds: int = TRIM_ROUNDS) -> np.ndarray:
    """Kabsch refitted ``rounds`` times on the ``keep`` share of pairs with the smallest residuals."""
    src = np.asarray(points_src, dtype=np.float64)
    dst = np.asarray(points_dst, dtype=np.float64)
    m = kabsch(src, dst)
    for _ in range(rounds):
        res = np.linalg.norm(src @ m[:3, :3].T + m[:3, 3] - dst, axis=1)
        inliers = res <= np.quantile(res, keep)
        m = kabsch(src[inliers], dst[inliers])
    return m


@dataclass
class TwoViewStats:
    """Disagreement between two views after a trimmed rigid fit of b into a.

    a_from_b: float64[4,4]; medium_mm: disagreements (mm) of joint samples both views call MEDIUM;
    one_low_mm: of samples where one view is LOW and the other MEDIUM; shares_a / shares_b:
    float64[3] share of NONE, LOW, MEDIUM in each view; lag1_autocorr: lag-1 autocorrelation of the
    MEDIUM-MEDIUM disagreement vectors (how much the trackers' errors are smoothed over time);
    depth_axis_ratio: noise along the optical axes ÷ across them (:func:`depth_axis_ratio`).
    """

    a_from_b: np.ndarray
    medium_mm: np.ndarray
    one_low_mm: np.ndarray
    shares_a: np.ndarray
    shares_b: np.ndarray
    lag1_autocorr: float
    depth_axis_ratio: float = float("nan")
    summary: dict[str, float] = field(default_factory=dict)


def confidence_shares(confidence: np.ndarray) -> np.ndarray:
    """float64[3]: share of NONE, LOW, MEDIUM among all joint samples of ``confidence`` (uint8[...])."""
    c = np.asarray(confidence)
    return np.array([np.mean(c == level) for level in (NONE, LOW, MEDIUM)], dtype=np.float64)


def two_view_stats(positions_a: np.ndarray, confidence_a: np.ndarray, positions_b: np.ndarray, confidence_b: np.ndarray) -> TwoViewStats:
    """Statistics of two matched views: positions float32[T,J,3] mm (each in its camera frame), confidence uint8[T,J]."""
    pa, pb = np.asarray(positions_a, np.float64), np.asarray(positions_b, np.float64)
    ca, cb = np.asarray(confidence_a), np.asarray(confidence_b)
    if pa.shape != pb.shape or pa.ndim != 3 or pa.shape[2] != 3 or ca.shape != pa.shape[:2] or cb.shape != ca.shape:
        raise ShapeError(
            f"two_view_stats: expected positions (T, J, 3) and confidence (T, J) for both views, got "
            f"{pa.shape}, {ca.shape}, {pb.shape}, {cb.shape}"
        )
    both = (ca == MEDIUM) & (cb == MEDIUM) & np.isfinite(pa).all(-1) & np.isfinite(pb).all(-1)
    a_from_b = trimmed_kabsch(pb[both], pa[both])
    pb_in_a = pb @ a_from_b[:3, :3].T + a_from_b[:3, 3]
    diff = pa - pb_in_a
    dist = np.linalg.norm(diff, axis=-1)
    one_low = ((ca == LOW) & (cb == MEDIUM)) | ((ca == MEDIUM) & (cb == LOW))
    one_low &= np.isfinite(dist)
    medium_mm, one_low_mm = dist[both], dist[one_low]
    stats = TwoViewStats(
        a_from_b=a_from_b,
        medium_mm=medium_mm,
        one_low_mm=one_low_mm,
        shares_a=confidence_shares(ca),
        shares_b=confidence_shares(cb),
        lag1_autocorr=_lag1_autocorr(diff, both),
        depth_axis_ratio=depth_axis_ratio(diff, both, a_from_b),
    )
    stats.summary = summarize(stats)
    return stats


def _lag1_autocorr(diff: np.ndarray, valid: np.ndarray) -> float:
    """Lag-1 autocorrelation of per-joint disagreement vectors, mean removed per joint."""
    d = np.where(valid[..., None], diff, np.nan)
    d = d - np.nanmean(d, axis=0, keepdims=True)
    pair = valid[1:] & valid[:-1]
    if not pair.any():
        return float("nan")
    num = np.sum(np.where(pair[..., None], d[1:] * d[:-1], 0.0))
    den = np.sum(np.where(pair[..., None], d[1:] ** 2, 0.0))
    return float(num / den) if den > 0 else float("nan")


def depth_axis_ratio(diff: np.ndarray, valid: np.ndarray, a_from_b: np.ndarray) -> float:
    """How much noisier the views are along their optical axes than across them (1 = isotropic).

    ``diff`` float64[T,J,3]: view a minus view b mapped into a (mm, a's depth frame); ``valid``
    bool[T,J]: the samples both views call MEDIUM; ``a_from_b`` float64[4,4]. If each view's noise is
    σ²(I + (f² − 1) z zᵀ), z its optical axis, the disagreement's covariance is
    σ²(2 I + (f² − 1)(z_a z_aᵀ + z_b z_bᵀ)). Per joint with ≥ ``AXIS_MIN_SAMPLES`` samples, the
    disagreements (median removed, the ``AXIS_TRIM_KEEP`` smallest kept) are projected on the plane of
    the two axes — leaving out the vertical, which the person's own motion disturbs most — and their
    covariance is fitted as a I + b M by least squares; f = √(1 + 2 Σb / Σa) over the joints. That
    plane cannot tell the two apart when the axes are near perpendicular (M ≈ I there), so from 70°
    to 110° the fit uses all three axes. The trimming biases the result towards 1 (a simulated factor
    of 1.5 reads ≈ 1.3), so the simulator is fitted by matching this number computed the same way on
    simulated views, not by copying it. NaN when no joint has enough samples.
    """
    z_a = np.array([0.0, 0.0, 1.0])
    z_b = a_from_b[:3, :3] @ z_a
    across = z_b - (z_b @ z_a) * z_a
    if abs(z_b @ z_a) < 0.34:  # near perpendicular: the vertical is needed
        basis = np.eye(3)
    elif np.linalg.norm(across) < 0.17:  # near parallel: any plane through z_a holds both axes
        basis = np.stack([z_a, [1.0, 0.0, 0.0]])
    else:
        basis = np.stack([z_a, across / np.linalg.norm(across)])
    axes = np.stack([basis @ z_a, basis @ z_b])  # [2 views, dims]
    dims = len(basis)
    design = np.stack([np.eye(dims).ravel(), (axes.T @ axes).ravel()], axis=1)  # I and M, flattened
    sum_a = sum_b = 0.0
    for j in range(diff.shape[1]):
        d = diff[valid[:, j], j]
        if len(d) < AXIS_MIN_SAMPLES:
            continue
        proj = (d - np.median(d, axis=0)) @ basis.T
        r = np.linalg.norm(proj, axis=1)
        proj = proj[r <= np.quantile(r, AXIS_TRIM_KEEP)]
        a, b = np.linalg.lstsq(design, np.cov(proj.T).ravel(), rcond=None)[0]
        sum_a, sum_b = sum_a + a, sum_b + b
    if sum_a <= 0:
        return float("nan")
    return float(np.sqrt(max(1.0 + 2.0 * sum_b / sum_a, 0.0)))


def summarize(stats: TwoViewStats) -> dict[str, float]:
    """The headline numbers: medians and p90 (mm), sample counts, confidence shares (both views pooled)."""
    def q(x: np.ndarray, p: float) -> float:
        return float(np.quantile(x, p)) if len(x) else float("nan")

    shares = (stats.shares_a + stats.shares_b) / 2
    return {
        "medium_median_mm": q(stats.medium_mm, 0.5),
        "medium_p90_mm": q(stats.medium_mm, 0.9),
        "one_low_median_mm": q(stats.one_low_mm, 0.5),
        "one_low_p90_mm": q(stats.one_low_mm, 0.9),
        "n_medium": float(len(stats.medium_mm)),
        "n_one_low": float(len(stats.one_low_mm)),
        "share_none": float(shares[NONE]),
        "share_low": float(shares[LOW]),
        "share_medium": float(shares[MEDIUM]),
        "lag1_autocorr": stats.lag1_autocorr,
        "depth_axis_ratio": stats.depth_axis_ratio,
        "rotation_deg": float(np.degrees(np.arccos(np.clip((np.trace(stats.a_from_b[:3, :3]) - 1) / 2, -1, 1)))),
    }
