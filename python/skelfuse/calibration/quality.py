"""When a calibration from skeletons cannot be trusted, and why, in words a person can act on.

A fit always converges to *some* rig; whether it is the right one shows in how well the cameras'
views agree afterwards and in how much the fit had to go on. The thresholds come from the real
dual Azure Kinect recordings of ``shared/data`` (README and MANIFEST there): after a good fit two
views of MEDIUM joints disagree by a median of 22-23 mm (p90 about 50 mm) on ``bjarne_trial`` and
up to 33 mm (p90 77 mm) on ``arne_flywheel`` (set by set: medians 21.5-33 mm, p90 49-77 mm). A
result well beyond that is a wrong rig (recordings of different moments, a camera lag not
searched, a mirrored view), not a noisy one.
"""

from __future__ import annotations

from typing import Any

#: Median view disagreement after the fit above which the rig is poor, mm: 2.7x the 22 mm of a
#: good real fit and about 2x the worst good set (33 mm).
POOR_MEDIAN_MM = 60.0
#: 90th percentile of the disagreement above which the rig is poor, mm: 3x the ~50 mm of a good
#: real fit and about 2x the worst good set (77 mm). It catches a fit that is right for most
#: frames and far off for many others (a wrong lag, a camera that moved during the recording).
POOR_P90_MM = 150.0
#: Fewest ticks a pair must share for its fit to be trusted: 3 s at 30 fps. On the real recordings
#: fits of 10-60 ticks were up to 0.7 deg / 25 mm off the full recording's, with residuals that
#: looked as good as a full fit's, so small residuals on a short clip prove nothing.
MIN_TRUSTED_FRAMES = 90


def skeleton_rig_problems(
    residuals: dict[str, Any], camera_medians_mm: dict[int, float | None], max_offset_frames: int
) -> list[str]:
    """Why a rig from :func:`calibrate_from_skeletons` cannot be trusted (empty: it can).

    ``residuals`` is the rig's ``residuals`` dict (``median_mm``, ``p90_mm``, ``pairs``,
    ``time_offset_frames``); ``camera_medians_mm`` each camera id's median disagreement with the
    others (None: no pair); ``max_offset_frames`` the time offset search's bound (0: none).
    """
    pairs = residuals.get("pairs", [])
    return [
        *_overall_problems(residuals["median_mm"], residuals["p90_mm"]),
        *(_pair_problems(pairs) if len(pairs) > 1 else []),
        *_camera_problems(camera_medians_mm),
        *_few_frames_problems(pairs),
        *_lag_at_bound_problems(residuals.get("time_offset_frames", {}), max_offset_frames),
    ]


def _overall_problems(median_mm: float, p90_mm: float) -> list[str]:
    if median_mm <= POOR_MEDIAN_MM and p90_mm <= POOR_P90_MM:
        return []
    return [
        f"poor calibration: after the fit the cameras' views disagree by a median {median_mm:.0f} mm "
        f"(p90 {p90_mm:.0f} mm); a good fit on real recordings is 22-33 mm (p90 50-77 mm), poor is above "
        f"{POOR_MEDIAN_MM:g} mm (p90 {POOR_P90_MM:g} mm). Check that the recordings are of the same moment, "
        f"that the time offset search (max_offset_frames) covers the cameras' lag, and record one person "
        f"walking through the whole space"
    ]


def _pair_problems(pairs: list[dict[str, Any]]) -> list[str]:
    return [
        f"cameras {p['a']} and {p['b']} disagree by a median {p['median_mm']:.0f} mm (p90 {p['p90_mm']:.0f} mm) "
        f"after the fit (poor above {POOR_MEDIAN_MM:g} mm / p90 {POOR_P90_MM:g} mm)"
        for p in pairs
        if p["median_mm"] > POOR_MEDIAN_MM or p["p90_mm"] > POOR_P90_MM
    ]


def _camera_problems(camera_medians_mm: dict[int, float | None]) -> list[str]:
    """A camera that disagrees with the others while some cameras agree (needs 3 or more cameras)."""
    known = {c: m for c, m in camera_medians_mm.items() if m is not None}
    good = sorted(c for c, m in known.items() if m <= POOR_MEDIAN_MM)
    if len(known) < 3 or not good:
        return []
    return [
        f"camera {c} disagrees with the others by a median {m:.0f} mm while camera(s) {good} agree within "
        f"{POOR_MEDIAN_MM:g} mm: its recording may be of another moment, or it moved while recording"
        for c, m in sorted(known.items())
        if m > POOR_MEDIAN_MM
    ]


def _lag_at_bound_problems(offsets_frames: dict[str, float], max_offset_frames: int) -> list[str]:
    """A time offset found at the edge of the search: the true one may lie beyond it."""
    if max_offset_frames <= 0:
        return []
    return [
        f"camera {c}: its time offset {lag:+.1f} ticks is at the edge of the search (±{max_offset_frames}): its "
        f"lag may be larger; raise max_offset_frames (--max-offset-frames), or check the recordings are of one moment"
        for c, lag in offsets_frames.items()
        if abs(lag) >= max_offset_frames - 0.5
    ]


def _few_frames_problems(pairs: list[dict[str, Any]]) -> list[str]:
    return [
        f"cameras {p['a']} and {p['b']} share only {p['frames']} ticks with MEDIUM joints; a fit is trusted from "
        f"{MIN_TRUSTED_FRAMES} (3 s at 30 fps) of a person moving: shorter fits were up to 0.7 deg / 25 mm off "
        f"on real recordings with residuals that looked fine"
        for p in pairs
        if p["frames"] < MIN_TRUSTED_FRAMES
    ]
