"""Two-view statistics that the simulator is fitted on, computed the same way for real and simulated data.

Given two cameras' skeletons of the same ticks (each in its own depth frame), a trimmed Kabsch fit
maps the second view into the first on joints both report MEDIUM; the residual per joint is the
*disagreement* between the views (mm). It is summarised separately where both views say MEDIUM
and where one says LOW and the other MEDIUM, together with each view's share of each confidence
level. These are the numbers in ``shared/data/README.md`` (22–23 mm median, p90 ≈ 50 mm; 46–64 mm
where one view is LOW).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputValueError, ShapeError

NONE, LOW, MEDIUM = 0, 1, 2
#: Share of the pairs kept by each trimming round of the Kabsch fit (the worst 20 % are outliers:
#: LOW predictions, left/right swaps).
TRIM_KEEP = 0.8
TRIM_ROUNDS = 4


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
    MEDIUM-MEDIUM disagreement vectors (how much the trackers' errors are smoothed over time).
    """

    a_from_b: np.ndarray
    medium_mm: np.ndarray
    one_low_mm: np.ndarray
    shares_a: np.ndarray
    shares_b: np.ndarray
    lag1_autocorr: float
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
        "rotation_deg": float(np.degrees(np.arccos(np.clip((np.trace(stats.a_from_b[:3, :3]) - 1) / 2, -1, 1)))),
    }
