"""Numbers a person checks first about a recording: frames, duration, rate, gaps, bodies, confidence."""

from __future__ import annotations

from typing import Any

import numpy as np

from .recording import Recording

#: A frame interval longer than this many median intervals counts as a gap (a dropped frame or more).
GAP_FACTOR = 1.5
CONFIDENCE_NAMES = ("NONE", "LOW", "MEDIUM", "HIGH")


def summarize(recording: Recording) -> dict[str, Any]:
    """A JSON-able summary of one camera's recording (times in µs / s, shares in 0..1)."""
    frames = recording.all_frame_timestamps_us()
    intervals = np.diff(frames)
    median = float(np.median(intervals)) if intervals.size else float("nan")
    gaps = intervals[intervals > GAP_FACTOR * median] if intervals.size else intervals
    levels = np.bincount(recording.confidence.ravel(), minlength=4)[:4]
    total = max(int(levels.sum()), 1)
    per_frame = np.unique(recording.timestamps_us, return_counts=True)[1] if recording.num_rows else np.zeros(0, int)
    return {
        "source": recording.source,
        "format": recording.metadata.get("format"),
        "topology": recording.topology.name,
        "frames": int(frames.size),
        "frames_without_body": int(recording.empty_timestamps_us.size),
        "rows": recording.num_rows,
        "first_timestamp_us": int(frames[0]) if frames.size else None,
        "duration_s": float((frames[-1] - frames[0]) / 1e6) if frames.size else 0.0,
        "frame_rate_hz": 1e6 / median if intervals.size and median > 0 else None,
        "median_interval_us": median if intervals.size else None,
        "gaps": int(gaps.size),
        "frames_missing_in_gaps": int(np.sum(np.round(gaps / median) - 1)) if gaps.size else 0,
        "largest_gap_us": int(gaps.max()) if gaps.size else None,
        "body_ids": recording.body_id_counts(),
        "max_bodies_per_frame": int(per_frame.max()) if per_frame.size else 0,
        "confidence_share": {name: float(levels[i] / total) for i, name in enumerate(CONFIDENCE_NAMES)},
        "orientations": recording.orientations is not None,
    }


def format_summary(label: str, s: dict[str, Any]) -> str:
    """Human-readable lines for one summary."""
    rate = f"{s['frame_rate_hz']:.2f} Hz" if s["frame_rate_hz"] else "n/a"
    conf = "  ".join(f"{k} {v * 100:.1f}%" for k, v in s["confidence_share"].items())
    bodies = ", ".join(f"id {i}: {n}" for i, n in sorted(s["body_ids"].items(), key=lambda kv: -kv[1])[:6])
    lines = [
        f"camera {label}  ({s['format']}, {s['topology']})  {s['source']}",
        f"  frames      {s['frames']} ({s['frames_without_body']} without a body), {s['rows']} body rows, "
        f"up to {s['max_bodies_per_frame']} bodies per frame",
        f"  time        {s['duration_s']:.2f} s from {s['first_timestamp_us']} us at {rate}",
        f"  gaps        {s['gaps']} (> {GAP_FACTOR}x the median interval), ~{s['frames_missing_in_gaps']} frames missing"
        + (f", largest {s['largest_gap_us'] / 1000:.1f} ms" if s["largest_gap_us"] else ""),
        f"  bodies      {bodies or 'none'}",
        f"  confidence  {conf}",
        f"  orientations {'yes' if s['orientations'] else 'no'}",
    ]
    return "\n".join(lines)
