"""Drift check: has a camera moved since the rig was calibrated?

Given the rig and a stretch of live matched frames, every camera pair's shared MEDIUM joints are
compared in the world frame. Pairs that agree as well as at calibration time are consistent; a
camera that disagrees with the cameras that agree among themselves has moved, and a robust refit of
it against them says by how much (rotation, and how far its optical centre moved). With two cameras
a disagreement cannot be attributed: both are reported as suspects.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import CalibrationError, RigError
from ..rig import Rig
from .diagnostics import emit
from .geometry import apply, transform_difference
from .robustfit import trimmed_kabsch
from .skeletons import MEDIUM, MIN_PAIR_CORRESPONDENCES, _validated

#: A pair whose median disagreement exceeds max(this, 2 × its calibration-time median) is inconsistent.
DRIFT_THRESHOLD_MM = 40.0


_POOR_RIG_NOTE = (
    "the rig was a poor calibration (its cameras disagreed when it was made), so a disagreement now cannot "
    "tell a moved camera from a bad rig: recalibrate before trusting this check"
)


@dataclass
class CameraDrift:
    """One camera's verdict: moved_deg / moved_mm from a refit against the consistent cameras."""

    camera_id: int
    moved: bool
    moved_deg: float
    moved_mm: float
    median_disagreement_mm: float
    #: the refitted pose (float64[4,4]) when moved, else None
    new_world_from_camera: np.ndarray | None = None


@dataclass
class DriftReport:
    cameras: list[CameraDrift]
    #: float64[K,K] median disagreement of each pair in the world frame, mm (NaN: no shared joints)
    pair_median_mm: np.ndarray
    ambiguous: bool
    #: why the rig itself cannot be trusted (its calibration was poor): then a disagreement does not
    #: tell a moved camera from a bad rig
    rig_problems: list[str] = field(default_factory=list)

    @property
    def moved(self) -> list[int]:
        """Ids of the cameras judged to have moved."""
        return [c.camera_id for c in self.cameras if c.moved]

    def summary(self) -> str:
        lines = [_POOR_RIG_NOTE] if self.rig_problems else []
        if not self.moved:
            return "\n".join([*lines, "no camera moved: every pair agrees as at calibration"])
        lines += [
            f"camera {c.camera_id} moved by {c.moved_deg:.2f} deg / {c.moved_mm:.0f} mm "
            f"(disagrees by {c.median_disagreement_mm:.0f} mm)"
            for c in self.cameras
            if c.moved
        ]
        if self.ambiguous:
            lines.append("only two cameras disagree: which one moved cannot be told; recalibrate the pair")
        return "\n".join(lines)


def check_drift(
    rig: Rig, positions: np.ndarray, confidence: np.ndarray, *, threshold_mm: float = DRIFT_THRESHOLD_MM
) -> DriftReport:
    """Which cameras of ``rig`` moved, from live frames positions float32[T,K,J,3], confidence uint8[T,K,J].

    A rig its calibration marked untrusted (``residuals["trusted"]`` False) is checked all the same,
    with a :class:`CalibrationWarning` and the reasons in ``rig_problems``: its cameras never agreed.
    """
    rig_problems = [str(w) for w in rig.residuals.get("warnings", [])] if rig.residuals.get("trusted") is False else []
    if rig_problems:
        emit([f"{_POOR_RIG_NOTE} (at calibration: {rig_problems[0]})"])
    pos, valid = _validated(positions, confidence, MEDIUM)
    k_count = pos.shape[1]
    if k_count != rig.num_cameras:
        raise RigError(f"positions: {k_count} cameras but the rig has {rig.num_cameras} ({rig.camera_ids})")
    world = np.stack([apply(rig.world_from_camera[k], pos[:, k]) for k in range(k_count)], axis=1)
    med = np.full((k_count, k_count), np.nan)
    for a in range(k_count):
        for b in range(a + 1, k_count):
            m = valid[:, a] & valid[:, b]
            if m.sum() >= MIN_PAIR_CORRESPONDENCES:
                med[a, b] = med[b, a] = float(np.median(np.linalg.norm(world[:, a][m] - world[:, b][m], axis=1)))
    limit = max(threshold_mm, 2.0 * float(rig.residuals.get("median_mm") or 0.0))
    bad = np.nan_to_num(med, nan=0.0) > limit
    if not np.isfinite(med).any():
        raise CalibrationError("drift check: no camera pair shares enough MEDIUM joints in these frames")
    suspects = _suspects(bad)
    ambiguous = k_count == 2 and bool(suspects)
    cams = []
    for k in range(k_count):
        others = [j for j in range(k_count) if j != k and j not in suspects]
        if k in suspects and others:
            cams.append(_refit(rig, k, pos, valid, world, others, med))
        else:
            worst = float(np.nanmax(med[k])) if np.isfinite(med[k]).any() else float("nan")
            cams.append(CameraDrift(rig.camera_ids[k], k in suspects, float("nan"), float("nan"), worst))
    return DriftReport(cams, med, ambiguous, rig_problems)


def _suspects(bad: np.ndarray) -> set[int]:
    """Cameras inconsistent with the largest set of mutually consistent cameras."""
    k_count = len(bad)
    if not bad.any():
        return set()
    if k_count == 2:
        return {0, 1}
    order = np.argsort(-bad.sum(axis=1))
    suspects: set[int] = set()
    remaining = bad.copy()
    for k in order:
        if not remaining.any():
            break
        if remaining[k].any():
            suspects.add(int(k))
            remaining[k, :] = remaining[:, k] = False
    return suspects


def _refit(
    rig: Rig, k: int, pos: np.ndarray, valid: np.ndarray, world: np.ndarray, others: list[int], med: np.ndarray
) -> CameraDrift:
    src, dst = [], []
    for j in others:
        m = valid[:, k] & valid[:, j]
        src.append(pos[:, k][m])
        dst.append(world[:, j][m])
    source, target = np.concatenate(src), np.concatenate(dst)
    old = rig.world_from_camera[k]
    new = trimmed_kabsch(source, target, old).target_from_source
    d_deg, _ = transform_difference(new, old)
    # world_from_camera's translation is the optical centre in the world
    moved_mm = float(np.linalg.norm(new[:3, 3] - old[:3, 3]))
    worst = float(np.nanmax(med[k]))
    return CameraDrift(rig.camera_ids[k], True, d_deg, moved_mm, worst, new)
