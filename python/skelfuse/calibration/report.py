"""Calibration reports: a text summary a person can read, and a picture of the rig (PNG).

The picture shows every camera (position, viewing direction, id) and, for board calibrations, every
board pose used, from above and from the side. "Up" is +z in a floor frame and -y otherwise (K4A
frames have y down).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ..rig import Rig
from .geometry import apply, rotation_angle_deg

#: Length of the arrow drawn along each camera's optical axis, mm.
CAMERA_AXIS_MM = 400.0


def rig_summary(rig: Rig) -> str:
    """Multi-line text: each camera's position, angle to the world, residuals; then overall residuals."""
    lines = [f"rig: {rig.num_cameras} cameras, method {rig.method}, world frame {rig.world_frame}"]
    for cid, m, info in zip(rig.camera_ids, rig.world_from_camera, rig.cameras):
        x, y, z = m[:3, 3]
        extra = ", ".join(f"{k} {_fmt(v)}" for k, v in info.residuals.items() if v is not None)
        serial = f" serial {info.serial}" if info.serial else ""
        lines.append(
            f"  camera {cid}{serial}: at ({x:.0f}, {y:.0f}, {z:.0f}) mm, rotated {rotation_angle_deg(m[:3, :3]):.1f} deg"
            + (f"; {extra}" if extra else "")
        )
    res = rig.residuals
    for key in ("rms_px", "median_mm", "p90_mm", "swapped_frames_excluded"):
        if key in res:
            lines.append(f"  {key}: {_fmt(res[key])}")
    for w in res.get("warnings", []):
        lines.append(f"  WARNING: {w}")
    return "\n".join(lines)


def chessboard_summary(result: Any) -> str:
    """:func:`rig_summary` plus, per camera, the frames used and why the others were rejected."""
    lines = [
        rig_summary(result.rig),
        f"  board poses used: {len(result.frame_keys)}, overall RMS {result.rms_px:.3f} px",
    ]
    for c in result.cameras:
        lines.append(
            f"  camera {c.camera_id}: {len(c.frames_used)} frames used, {len(c.frames_rejected)} rejected, "
            f"RMS {c.rms_px:.3f} px, 3D residual {c.residual_mm:.2f} mm"
            + (" (board order flipped)" if c.flipped else "")
        )
        for key, why in sorted(c.frames_rejected.items()):
            lines.append(f"      {key}: {why}")
    return "\n".join(lines)


def plot_rig(
    rig: Rig,
    path: str | os.PathLike[str],
    world_from_board: np.ndarray | None = None,
    board_points_mm: np.ndarray | None = None,
) -> None:
    """Write a PNG with a top view and a side view of the cameras (and board poses, if given)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    up, right, forward = _axes(rig.world_frame)
    fig, (top, side) = plt.subplots(1, 2, figsize=(12, 5.5))
    views = (
        (top, right, forward, "top view", "right (mm)", "forward (mm)"),
        (side, forward, up, "side view", "forward (mm)", "up (mm)"),
    )
    outline = None if board_points_mm is None else _outline(board_points_mm)
    for ax, h, v, title, hl, vl in views:
        if world_from_board is not None and outline is not None:
            for wb in world_from_board:
                p = apply(wb, outline)
                ax.plot(p @ h, p @ v, color="0.6", lw=0.8)
        for cid, m in zip(rig.camera_ids, rig.world_from_camera):
            c = m[:3, 3]
            a = c + CAMERA_AXIS_MM * m[:3, 2]
            ax.plot([c @ h], [c @ v], "o", color="tab:blue")
            ax.annotate(
                "", xy=(a @ h, a @ v), xytext=(c @ h, c @ v), arrowprops={"arrowstyle": "->", "color": "tab:blue"}
            )
            ax.annotate(str(cid), (c @ h, c @ v), textcoords="offset points", xytext=(6, 6))
        ax.set_title(title)
        ax.set_xlabel(hl)
        ax.set_ylabel(vl)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
    res = rig.residuals
    note = ", ".join(f"{k} {_fmt(res[k])}" for k in ("rms_px", "median_mm") if k in res)
    fig.suptitle(f"rig ({rig.method}, world {rig.world_frame}){': ' + note if note else ''}")
    fig.tight_layout()
    fig.savefig(os.fspath(path), dpi=110)
    plt.close(fig)


def _axes(world_frame: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if world_frame == "floor":
        return np.array([0.0, 0, 1]), np.array([0.0, -1, 0]), np.array([1.0, 0, 0])
    return np.array([0.0, -1, 0]), np.array([1.0, 0, 0]), np.array([0.0, 0, 1])


def _outline(points: np.ndarray) -> np.ndarray:
    lo, hi = points.min(axis=0), points.max(axis=0)
    return np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0], [lo[0], hi[1], 0], [lo[0], lo[1], 0]])


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_fmt(x)}" for k, x in v.items()) + "}"
    return str(v)
