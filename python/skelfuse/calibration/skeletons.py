"""Calibration from the people themselves: no target, just matched multi-view skeletons.

For every camera pair, joints seen MEDIUM (observed, not predicted) by both cameras at the same tick
are 3D correspondences of one rigid transform. Steps:

1. time offset: for cameras that are not wired-synchronised, the frame lag that minimises the
   disagreement of a quick trimmed fit is searched (sub-frame by a parabola through the minimum);
2. robust pair fits: RANSAC over joints of different frames, then trimmed Kabsch;
3. left/right swaps: frames where one view's skeleton fits much better mirrored (the tracker saw
   the person from behind) are detected and excluded, then the pair is refitted;
4. pose graph: cameras chained from the reference along the best pairs, then a joint multi-view
   refinement (each camera refitted to all others) when there are more than two;
5. quality: a rig whose views still disagree by far more than real good fits do, or whose pairs
   share too few ticks, is flagged (:mod:`skelfuse.calibration.quality`): a
   :class:`CalibrationWarning` per reason, and ``rig.residuals["trusted"]`` / ``["warnings"]``.

The topology is the data's (``session.topology``; by default the known topology with J joints):
it names the left/right joints the swap check needs, so one of another joint count is refused. A clip
too short for the asked time offset search has the search shrunk to what it allows, with a warning.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .._core import MEDIUM
from ..errors import CalibrationError, InputValueError, ShapeError, TopologyError
from ..rig import CameraInfo, Rig
from ..session import shift_cameras
from .diagnostics import emit
from .geometry import apply, rotation_angle_deg
from .posegraph import Edge, require_connected, spanning_tree_poses
from .quality import skeleton_rig_problems
from .robustfit import TRIM_KEEP, robust_fit, trimmed_kabsch

#: A pair needs this many shared MEDIUM joints, over at least MIN_PAIR_FRAMES ticks, to be an edge.
MIN_PAIR_CORRESPONDENCES = 60
MIN_PAIR_FRAMES = 10
#: A frame is a left/right swap when its mirrored skeleton fits with a median residual below this
#: fraction of the unmirrored one's, and the unmirrored one is off by more than SWAP_MIN_MM.
SWAP_RATIO = 0.6
SWAP_MIN_MM = 40.0
#: Lag search: trimmed iterations per candidate lag (enough to rank lags, not to converge fully).
LAG_TRIM_ITERATIONS = 5
#: Joint refinement sweeps over all cameras (K > 2).
REFINE_SWEEPS = 5
#: Every candidate lag of the time offset search must leave at least this fraction of the clip
#: overlapping, so that all lags are scored on mostly the same motion (and none on nothing).
MIN_LAG_OVERLAP_FRACTION = 0.5


@dataclass
class PairReport:
    """How well one camera pair agrees after calibration (residuals over every shared MEDIUM joint)."""

    a: int
    b: int
    correspondences: int
    frames: int
    swapped_frames: int
    median_mm: float
    p90_mm: float

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class _Pair:
    a: int
    b: int
    source: np.ndarray  # joints of camera b (its frame), float64[N,3]
    target: np.ndarray  # the same joints seen by camera a
    frame: np.ndarray  # tick of each correspondence
    swapped: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


def calibrate_from_skeletons(
    positions: np.ndarray,
    confidence: np.ndarray,
    *,
    topology: Any = None,
    camera_ids: Sequence[int] | None = None,
    reference: int = 0,
    min_confidence: int = MEDIUM,
    max_offset_frames: int = 10,
    frame_period_us: float | None = None,
    seed: int = 0,
) -> Rig:
    """A :class:`~skelfuse.Rig` from a matched sequence of skeletons, world = camera ``reference``'s frame.

    positions: float32[T,K,J,3] mm, each camera's depth frame; confidence: uint8[T,K,J].
    ``topology``: the joints' topology (``session.topology``); None: the known topology with J
    joints (K4ABT 32 or Kinect v2 25). One with another joint count is a :class:`TopologyError`.
    ``max_offset_frames``: search time offsets up to this many ticks (0: cameras are synchronised);
    a clip of T ticks allows at most min(T - 10, T / 2) (every lag keeps half the clip and a pair's
    10 ticks overlapping): a longer search is shrunk to that with a :class:`CalibrationWarning`, and
    a clip under 10 ticks is a :class:`CalibrationError`.
    ``frame_period_us`` converts the found offsets to microseconds in the report.
    The rig carries ``residuals_mm`` (median over every pair's shared joints, mm) as an attribute
    and, with per-pair details, time offsets and swapped frames, in ``rig.residuals``. A rig that
    cannot be trusted (:mod:`~skelfuse.calibration.quality`) is still returned, with one
    :class:`CalibrationWarning` per reason, ``residuals["trusted"] = False`` and the reasons in
    ``residuals["warnings"]``.
    """
    pos, valid = _validated(positions, confidence, min_confidence)
    t_count, k_count, j_count = valid.shape
    ids = list(range(k_count)) if camera_ids is None else [int(i) for i in camera_ids]
    if not 0 <= reference < k_count:
        raise InputValueError(f"reference: expected a camera index in 0..{k_count - 1}, got {reference}")
    mirror = mirror_permutation(data_topology(topology, j_count), j_count)
    max_lag, notes = usable_max_offset_frames(t_count, max_offset_frames)
    emit(notes)

    lags = estimate_lags(pos, valid, reference, max_lag) if max_lag > 0 else np.zeros(k_count)
    pos, valid = _shift_cameras(pos, valid, np.round(lags).astype(int))

    pairs, edges = [], []
    for a in range(k_count):
        for b in range(a + 1, k_count):
            pair = _correspondences(pos, valid, a, b)
            if pair is None:
                continue
            fit = _fit_pair(pair, pos, valid, mirror, seed)
            pairs.append(pair)
            edges.append(Edge(b, a, fit, float(len(pair.source))))
    require_connected(
        k_count,
        edges,
        reference,
        ids,
        "record a person moving where camera(s) {cameras} and another camera both see them (MEDIUM joints)",
    )
    world_from_camera = spanning_tree_poses(k_count, edges, reference)
    if k_count > 2:
        world_from_camera = _refine(world_from_camera, pairs, reference)
    rig = _make_rig(world_from_camera, pairs, ids, lags, frame_period_us, k_count, reference)
    emit(_mark_quality(rig, max_lag))
    return rig


def data_topology(topology: Any, num_joints: int) -> Any:
    """The topology of data with ``num_joints`` joints: ``topology`` if its joint count agrees
    (:class:`TopologyError` if not), else the known topology of that many joints, else None."""
    if topology is not None:
        if len(topology.names) != num_joints:
            raise TopologyError(
                f"topology: {getattr(topology, 'name', '?')} has {len(topology.names)} joints but positions have "
                f"{num_joints}; pass the data's own topology (session.topology)"
            )
        return topology
    from ..io._topology import known_topologies

    return next((t for t in known_topologies() if len(t.names) == num_joints), None)


def usable_max_offset_frames(num_ticks: int, max_offset_frames: int) -> tuple[int, list[str]]:
    """The time offset search a clip of ``num_ticks`` allows, and a note when it is less than asked.

    Each candidate lag must leave :data:`MIN_LAG_OVERLAP_FRACTION` of the clip and
    :data:`MIN_PAIR_FRAMES` ticks overlapping; a clip shorter than MIN_PAIR_FRAMES cannot calibrate.
    """
    if isinstance(max_offset_frames, bool) or not isinstance(max_offset_frames, (int, np.integer)) or max_offset_frames < 0:
        raise InputValueError(f"max_offset_frames: expected a whole number of ticks >= 0, got {max_offset_frames!r}")
    if num_ticks < MIN_PAIR_FRAMES:
        raise CalibrationError(
            f"the clip has {num_ticks} ticks; calibration needs at least {MIN_PAIR_FRAMES} where two cameras see the "
            f"person (record a few seconds of someone walking through the space)"
        )
    allowed = max(0, min(num_ticks - MIN_PAIR_FRAMES, int(num_ticks * MIN_LAG_OVERLAP_FRACTION)))
    if max_offset_frames <= allowed:
        return int(max_offset_frames), []
    searched = f"searched up to ±{allowed} ticks" if allowed else "not searched (cameras taken as synchronised)"
    return allowed, [
        f"the clip has {num_ticks} ticks: time offsets {searched} instead of ±{max_offset_frames}, so that every "
        f"candidate offset leaves {MIN_LAG_OVERLAP_FRACTION:.0%} of the clip (and {MIN_PAIR_FRAMES} ticks) "
        f"overlapping; record a longer clip for the full search"
    ]


def _mark_quality(rig: Rig, max_lag: int) -> list[str]:
    """Store whether ``rig`` can be trusted (``residuals["trusted"]``, reasons in ``["warnings"]``); the reasons."""
    camera_medians = {cid: info.residuals.get("median_mm") for cid, info in zip(rig.camera_ids, rig.cameras)}
    problems = skeleton_rig_problems(rig.residuals, camera_medians, max_lag)
    rig.residuals["trusted"] = not problems
    rig.residuals["warnings"] = problems
    return problems


def mirror_permutation(topology: Any, num_joints: int) -> np.ndarray | None:
    """int[J]: joint j's left/right counterpart (itself on the mid-line), from the topology's names.

    None when there is no topology (no known one has ``num_joints`` joints: swap detection is then
    skipped); a topology with another joint count is a :class:`TopologyError`.
    """
    topology = data_topology(topology, num_joints)
    if topology is None:
        return None
    return np.asarray(topology.twins, dtype=np.int64)


def estimate_lags(pos: np.ndarray, valid: np.ndarray, reference: int, max_lag: int) -> np.ndarray:
    """float64[K]: every camera's lag (ticks) relative to ``reference``, chained like the pose graph.

    Cameras are added one at a time, each measured against the already-timed camera it shares the
    most MEDIUM joints with, so a camera that never sees the person together with the reference is
    still timed through another. Cameras that share nothing get 0.
    """
    k_count = valid.shape[1]
    lags = np.zeros(k_count)
    timed = {reference}
    shared = np.einsum("tkj,tlj->kl", valid.astype(np.int64), valid.astype(np.int64))
    while len(timed) < k_count:
        best = max(((shared[a, b], a, b) for a in timed for b in range(k_count) if b not in timed), default=None)
        if best is None or best[0] < MIN_PAIR_CORRESPONDENCES:
            break
        _, parent, k = best
        lags[k] = lags[parent] + estimate_lag(pos[:, parent], valid[:, parent], pos[:, k], valid[:, k], max_lag)
        timed.add(k)
    return lags


def estimate_lag(
    ref_positions: np.ndarray, ref_valid: np.ndarray, positions: np.ndarray, valid: np.ndarray, max_lag: int
) -> float:
    """Ticks camera data must be shifted by (positive: it runs late) to agree best with the reference.

    ref_positions / positions: float[T,J,3]; *_valid: bool[T,J]. Sub-frame by a parabola through
    the best lag and its neighbours; 0 when no lag has enough shared joints.
    """
    t = len(valid)
    scores = np.full(2 * max_lag + 1, np.inf)
    for i, lag in enumerate(range(-max_lag, max_lag + 1)):
        lo, hi = max(0, -lag), min(t, t - lag)
        m = ref_valid[lo:hi] & valid[lo + lag : hi + lag]
        if m.sum() < MIN_PAIR_CORRESPONDENCES:
            continue
        src, dst = positions[lo + lag : hi + lag][m], ref_positions[lo:hi][m]
        scores[i] = float(np.median(trimmed_kabsch(src, dst, max_iterations=LAG_TRIM_ITERATIONS).residuals_mm))
    if not np.isfinite(scores).any():
        return 0.0
    best = int(np.argmin(scores))
    if 0 < best < len(scores) - 1 and np.isfinite(scores[best - 1 : best + 2]).all():
        y0, y1, y2 = scores[best - 1 : best + 2]
        denom = y0 - 2 * y1 + y2
        frac = 0.5 * (y0 - y2) / denom if denom > 0 else 0.0
        return float(best - max_lag + np.clip(frac, -0.5, 0.5))
    return float(best - max_lag)


def _validated(positions: np.ndarray, confidence: np.ndarray, min_confidence: int) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(positions)
    c = np.asarray(confidence)
    if p.ndim != 4 or p.shape[3] != 3:
        raise ShapeError(f"positions: expected shape (T, K, J, 3), got {p.shape}")
    if c.shape != p.shape[:3]:
        raise ShapeError(f"confidence: expected shape {p.shape[:3]} (T, K, J) to match positions, got {c.shape}")
    if p.shape[1] < 2:
        raise ShapeError(f"positions: calibration needs at least 2 cameras, got K = {p.shape[1]}")
    if c.dtype != np.uint8:
        raise ShapeError(f"confidence: expected dtype uint8 (SDK levels), got {c.dtype}")
    p64 = p.astype(np.float64)
    valid = (c >= min_confidence) & np.isfinite(p64).all(axis=-1)
    if not valid.any():
        raise CalibrationError(f"no joint has confidence >= {min_confidence} in any camera: nothing to calibrate from")
    return np.where(valid[..., None], p64, 0.0), valid


def _shift_cameras(pos: np.ndarray, valid: np.ndarray, lags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera k's tick t moves to t - lag_k (its data runs lag_k ticks late); vacated ticks are invalid."""
    if not lags.any():
        return pos, valid
    return shift_cameras(pos, lags, 0.0), shift_cameras(valid, lags, False)


def _correspondences(pos: np.ndarray, valid: np.ndarray, a: int, b: int) -> _Pair | None:
    m = valid[:, a] & valid[:, b]
    frames = np.nonzero(m)[0]
    if m.sum() < MIN_PAIR_CORRESPONDENCES or len(np.unique(frames)) < MIN_PAIR_FRAMES:
        return None
    return _Pair(a, b, pos[:, b][m], pos[:, a][m], frames)


def _fit_pair(pair: _Pair, pos: np.ndarray, valid: np.ndarray, mirror: np.ndarray | None, seed: int) -> np.ndarray:
    """``a_from_b`` for one pair, with left/right-swapped frames found and dropped."""
    fit = robust_fit(pair.source, pair.target, pair.frame, seed=seed)
    if mirror is None:
        return fit.target_from_source
    swapped = _swapped_frames(fit.target_from_source, pos, valid, pair.a, pair.b, mirror)
    if len(swapped):
        keep = ~np.isin(pair.frame, swapped)
        pair.source, pair.target, pair.frame = pair.source[keep], pair.target[keep], pair.frame[keep]
        pair.swapped = swapped
        fit = robust_fit(pair.source, pair.target, pair.frame, seed=seed)
    return fit.target_from_source


def _swapped_frames(
    a_from_b: np.ndarray, pos: np.ndarray, valid: np.ndarray, a: int, b: int, mirror: np.ndarray
) -> np.ndarray:
    """Ticks where camera b's skeleton agrees with camera a's much better with left and right swapped."""
    in_a = apply(a_from_b, pos[:, b])  # [T,J,3]
    plain = np.linalg.norm(in_a - pos[:, a], axis=-1)
    mirrored = np.linalg.norm(in_a[:, mirror] - pos[:, a], axis=-1)
    vp = valid[:, a] & valid[:, b]
    vm = valid[:, a] & valid[:, b][:, mirror]
    lateral = mirror != np.arange(len(mirror))
    out = []
    for t in np.nonzero((vp & lateral).sum(axis=1) >= 4)[0]:
        sel_p, sel_m = vp[t] & lateral, vm[t] & lateral
        if sel_m.sum() < 4:
            continue
        med_p, med_m = np.median(plain[t, sel_p]), np.median(mirrored[t, sel_m])
        if med_p > SWAP_MIN_MM and med_m < SWAP_RATIO * med_p:
            out.append(t)
    return np.asarray(out, dtype=np.int64)


def _refine(world_from_camera: np.ndarray, pairs: list[_Pair], reference: int) -> np.ndarray:
    """Multi-view Procrustes: refit every non-reference camera to the others' current world points."""
    w = world_from_camera.copy()
    for _ in range(REFINE_SWEEPS):
        for k in range(len(w)):
            if k == reference:
                continue
            src, dst = [], []
            for p in pairs:
                if p.b == k:
                    src.append(p.source)
                    dst.append(apply(w[p.a], p.target))
                elif p.a == k:
                    src.append(p.target)
                    dst.append(apply(w[p.b], p.source))
            if src:
                w[k] = trimmed_kabsch(np.concatenate(src), np.concatenate(dst), w[k], keep=TRIM_KEEP).target_from_source
    return w


def _make_rig(
    world_from_camera: np.ndarray,
    pairs: list[_Pair],
    ids: list[int],
    lags: np.ndarray,
    frame_period_us: float | None,
    k_count: int,
    reference: int,
) -> Rig:
    reports: list[PairReport] = []
    per_camera: dict[int, list[np.ndarray]] = {k: [] for k in range(k_count)}
    for p in pairs:
        r = np.linalg.norm(apply(world_from_camera[p.b], p.source) - apply(world_from_camera[p.a], p.target), axis=1)
        reports.append(
            PairReport(
                ids[p.a],
                ids[p.b],
                len(r),
                len(np.unique(p.frame)),
                len(p.swapped),
                float(np.median(r)),
                float(np.percentile(r, 90)),
            )
        )
        per_camera[p.a].append(r)
        per_camera[p.b].append(r)
    all_r = np.concatenate(
        [
            np.linalg.norm(apply(world_from_camera[p.b], p.source) - apply(world_from_camera[p.a], p.target), axis=1)
            for p in pairs
        ]
    )
    cameras = []
    for k in range(k_count):
        r = np.concatenate(per_camera[k]) if per_camera[k] else np.zeros(0)
        res = {"median_mm": float(np.median(r)) if r.size else None, "time_offset_frames": float(lags[k])}
        if frame_period_us:
            res["time_offset_us"] = float(lags[k] * frame_period_us)
        cameras.append(CameraInfo(residuals=res))
    residuals = {
        "median_mm": float(np.median(all_r)),
        "p90_mm": float(np.percentile(all_r, 90)),
        "pairs": [r.to_dict() for r in reports],
        "time_offset_frames": {str(ids[k]): float(lags[k]) for k in range(k_count)},
        "swapped_frames_excluded": int(sum(r.swapped_frames for r in reports)),
    }
    rig = Rig(
        world_from_camera,
        ids,
        cameras=cameras,
        world_frame=f"camera:{ids[reference]}",
        method="skeletons",
        residuals=residuals,
        metadata={
            "rotation_deg_from_reference": {
                str(ids[k]): rotation_angle_deg(world_from_camera[k][:3, :3]) for k in range(k_count)
            }
        },
    )
    rig.residuals_mm = residuals["median_mm"]
    return rig
