"""Several people in a recording: which body of which camera is which person, offline.

The tracker's body ids are per camera: body 1 of camera 0 and body 1 of camera 1 need not be the same
person, and each camera's "main person" (:func:`~skelfuse.io.main_person`, the body it tracked
longest) can be a different one. :func:`~skelfuse.io.match_frames` uses this module to keep the same
person in every camera:

* **With a rig** (cameras calibrated): per tick, every camera's bodies are put in the world and
  associated by where they are, with the live server's :class:`~skelfuse.net.association.PersonTracker`
  (same gates, same code), fed back with the server's fuser. A person is kept once confirmed
  (``confirm_ticks`` ticks), with every tick it was seen in.
* **Without a rig** (calibration from skeletons needs one person in every camera): the cameras'
  body tracks are paired by *rigid consistency*. The rig is fixed, so the right pairing of camera a's
  tracks with camera k's tracks is explained by one rigid transform; a wrong one (two people who move
  differently, or the same motion 1.2 m apart swapped) is not. For each camera against a reference
  camera, every pairing of their long tracks (at most :data:`MAX_TRACKS_PER_CAMERA`) is fitted with
  one trimmed rigid transform on mirror-invariant points (centre joints and midpoints of left/right
  pairs, MEDIUM in both views, at the ticks both bodies are seen) and the pairing with the most
  pairs, each within :data:`CONSISTENT_GATE_MM`, wins. If another pairing of as many pairs is as
  consistent and gives the chosen person another body, the scene does not tell (people standing
  still side by side, one camera seeing only one of two people who move alike) and
  :class:`~skelfuse.errors.RecordingError` says so: give a rig or ``body_ids``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .. import _core
from .._core import MEDIUM
from .recording import Recording

#: A camera "sees several people" when at least this share of its frames (with a body) has two or more.
#: 5 %: the tracker's one-frame ghosts stay well below it (real single-person sets: 0 %), a second
#: person in the room for a few seconds of a minute is above it.
SEVERAL_BODIES_SHARE = 0.05
#: A body id is a candidate track when tracked in at least this share of its camera's frames ...
MIN_TRACK_SHARE = 0.10
#: ... and in at least this many frames (a short clip's ghosts are no people).
MIN_TRACK_FRAMES = 10
#: Most tracks per camera considered for pairing without a rig (pairings grow factorially).
MAX_TRACKS_PER_CAMERA = 4
#: Fewest ticks two tracks must be seen together to be paired without a rig.
MIN_COMMON_TICKS = 10
#: Largest median residual (mm) of a pair under the pairing's rigid transform to call it one person.
#: Views of one person agree to a median of 22-23 mm on the real dual recording (p90 50 mm; LOW joints
#: 46-104 mm); two people 1.2 m apart are hundreds of mm off any shared transform.
CONSISTENT_GATE_MM = 100.0
#: Points per pair used in the rigid fits (evenly subsampled: keeps a long recording fast).
MAX_POINTS_PER_PAIR = 1500
#: Share of points kept after the first fit (the rest, the worst residuals, are outliers).
TRIM_KEEP = 0.8
#: Fusion method fed back to the tracker as each person's state (the live server's default).
TRACKER_FUSION_METHOD = "robust"


@dataclass
class PersonViews:
    """One person across cameras: ``rows[t, k]`` = row of recording k at tick t (-1 where unseen)."""

    person_id: int
    rows: np.ndarray
    body_ids: dict[int, list[int]] = field(default_factory=dict)

    @property
    def views(self) -> int:
        """Number of (tick, camera) views."""
        return int((self.rows >= 0).sum())

    def describe(self) -> dict[str, Any]:
        """JSON-able summary: id, views, ticks seen, views per camera, body ids per camera."""
        return {
            "person": self.person_id,
            "views": self.views,
            "ticks": int((self.rows >= 0).any(axis=1).sum()),
            "views_per_camera": [int(v) for v in (self.rows >= 0).sum(axis=0)],
            "body_ids": {str(k): ids for k, ids in sorted(self.body_ids.items())},
        }


def several_bodies_share(recording: Recording) -> float:
    """Share of the recording's frames with a body that have two or more bodies (0 when none)."""
    if recording.num_rows == 0:
        return 0.0
    _, per_frame = np.unique(recording.timestamps_us, return_counts=True)
    return float((per_frame >= 2).mean())


def frame_rows(recording: Recording, frame_timestamps_us: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """int64[F] first row and end row of each frame (rows are sorted by timestamp)."""
    ts = recording.timestamps_us
    return np.searchsorted(ts, frame_timestamps_us, "left"), np.searchsorted(ts, frame_timestamps_us, "right")


def _frame_of_rows(recording: Recording, frame_ts: np.ndarray, frame_index: np.ndarray, num_ticks: int) -> np.ndarray:
    """int64[N]: the tick of each row of the recording (-1 where its frame is in no tick)."""
    tick_of_frame = np.full(len(frame_ts), -1, np.int64)
    present = frame_index >= 0
    tick_of_frame[frame_index[present]] = np.flatnonzero(present)
    return tick_of_frame[np.searchsorted(frame_ts, recording.timestamps_us)]


# ---------------------------------------------------------------------------------------------- rig
def associate_with_rig(
    recordings: Sequence[Recording], frame_ts: Sequence[np.ndarray], indices: np.ndarray, tick_times_us: np.ndarray, rig: Any
) -> tuple[list[PersonViews], dict[str, Any]]:
    """People across cameras by world position (the live server's :class:`PersonTracker`).

    ``indices[t, k]``: frame of camera k at tick t (into ``frame_ts[k]``), -1 where none. Returns the
    confirmed people (most views first; the tentative ones when nobody was confirmed) and counts
    (``confirmed``: whether they are, ``unconfirmed``: tentative people, ``reidentified``,
    ``untracked_groups``).
    """
    from ..net.association import Bodies, PersonTracker

    topology = recordings[0].topology
    num_ticks, num_cameras = indices.shape
    tracker = PersonTracker(topology)
    fuser = _core.Fuser(rig, TRACKER_FUSION_METHOD, topology=topology)
    num_joints = len(topology.names)
    bounds = [frame_rows(r, ts) for r, ts in zip(recordings, frame_ts)]
    in_world = [_core.transform_points(rig.world_from_camera[k], _finite(r.positions)) for k, r in enumerate(recordings)]
    rows_of: dict[int, np.ndarray] = {}
    confirmed: set[int] = set()
    for t in range(num_ticks):
        cameras: list[int] = []
        body: list[int] = []
        rows: list[tuple[int, int]] = []
        for k in range(num_cameras):
            f = indices[t, k]
            if f >= 0:
                first, end = bounds[k][0][f], bounds[k][1][f]
                cameras += [k] * (end - first)
                body += range(end - first)
                rows += [(k, row) for row in range(first, end)]
        if not rows:
            continue
        bodies = Bodies(
            np.array(cameras, np.int64),
            np.array(body, np.int64),
            np.stack([in_world[k][row] for k, row in rows]),
            np.stack([recordings[k].confidence[row] for k, row in rows]),
        )
        t_s = float(tick_times_us[t]) / 1e6
        for a in tracker.associate_bodies(t_s, bodies):
            person_rows = rows_of.setdefault(a.person_id, np.full((num_ticks, num_cameras), -1, np.int64))
            positions = np.zeros((num_cameras, num_joints, 3), np.float32)
            confidence = np.zeros((num_cameras, num_joints), np.uint8)
            for k, b in a.views.items():
                row = bounds[k][0][indices[t, k]] + b
                person_rows[t, k] = row
                positions[k] = _finite(recordings[k].positions[row])
                confidence[k] = recordings[k].confidence[row]
            tracker.observe_fused(a.person_id, t_s, fuser.fuse(positions, confidence).positions)
            if a.confirmed:
                confirmed.add(a.person_id)
    people = []
    # A person is kept once confirmed (a one-tick ghost is no person); a clip in which nobody is
    # (shorter than confirm_ticks, or bodies that never agree) keeps its tentative people instead.
    for pid in sorted(confirmed or rows_of):
        person_rows = rows_of[pid]
        ids = {k: sorted({int(i) for i in recordings[k].body_ids[person_rows[person_rows[:, k] >= 0, k]]}) for k in range(num_cameras)}
        people.append(PersonViews(pid, person_rows, {k: v for k, v in ids.items() if v}))
    people.sort(key=lambda p: (-p.views, p.person_id))
    counts = {
        "confirmed": bool(confirmed),
        "unconfirmed": len(rows_of) - len(confirmed),
        "reidentified": tracker.reidentified,
        "untracked_groups": tracker.untracked_groups,
    }
    return people, counts


def _finite(positions: np.ndarray) -> np.ndarray:
    """NaN (a reader's 'not tracked') as 0: the confidence of those joints is NONE anyway."""
    return np.nan_to_num(positions, nan=0.0) if np.isnan(positions).any() else positions


# -------------------------------------------------------------------------------------------- no rig
@dataclass
class _Track:
    camera: int
    body_id: int
    frames: int
    rows: np.ndarray  # int64[T]: row at each tick, -1 where not seen


def consistent_people(
    recordings: Sequence[Recording], frame_ts: Sequence[np.ndarray], indices: np.ndarray
) -> tuple[list[PersonViews], dict[str, Any]]:
    """People across cameras without a rig, by rigid consistency (see the module doc).

    Returns the people (most views first; ids 1.. in that order) and what was found: the anchor
    camera, per camera the pairing chosen, its residual and the people it could not tell apart
    (``ambiguous[k]``: anchor body ids whose partner in camera k another pairing explains as well).
    """
    from ..net.association import mirror_permutation

    num_ticks, num_cameras = indices.shape
    points_of = _mirror_invariant_points(mirror_permutation(recordings[0].topology))
    tracks = [_tracks(r, ts, indices[:, k], k, num_ticks) for k, (r, ts) in enumerate(zip(recordings, frame_ts))]
    anchor = max(range(num_cameras), key=lambda k: (len(tracks[k]), sum(t.frames for t in tracks[k]), -k))
    partner: dict[int, dict[int, _Track]] = {i: {} for i in range(len(tracks[anchor]))}  # anchor track -> {camera: track}
    report: dict[str, Any] = {"anchor_camera": anchor, "pairings": {}, "ambiguous": {}}
    for k in range(num_cameras):
        if k == anchor:
            continue
        pairing, residual_mm, ambiguous = _best_pairing(recordings, anchor, k, tracks[anchor], tracks[k], points_of)
        for i, j in pairing:
            partner[i][k] = tracks[k][j]
        report["pairings"][str(k)] = {
            "pairs": [[tracks[anchor][i].body_id, tracks[k][j].body_id] for i, j in pairing],
            "median_residual_mm": None if residual_mm is None else round(residual_mm, 1),
        }
        if ambiguous:
            report["ambiguous"][str(k)] = sorted(tracks[anchor][i].body_id for i in ambiguous)
    people = []
    for i, track in enumerate(tracks[anchor]):
        rows = np.full((num_ticks, num_cameras), -1, np.int64)
        rows[:, anchor] = track.rows
        ids = {anchor: [track.body_id]}
        for k, other in partner[i].items():
            rows[:, k] = other.rows
            ids[k] = [other.body_id]
        people.append(PersonViews(0, rows, ids))
    people.sort(key=lambda p: (-p.views, p.body_ids[anchor][0]))
    for n, p in enumerate(people, start=1):
        p.person_id = n
    return people, report


def _tracks(recording: Recording, frame_ts: np.ndarray, frame_index: np.ndarray, camera: int, num_ticks: int) -> list[_Track]:
    """The camera's candidate tracks (long-tracked body ids), most frames first."""
    tick = _frame_of_rows(recording, frame_ts, frame_index, num_ticks)
    counts = recording.body_id_counts()
    least = max(MIN_TRACK_FRAMES, MIN_TRACK_SHARE * len(frame_ts))
    ids = sorted((i for i, c in counts.items() if c >= least), key=lambda i: (-counts[i], i))[:MAX_TRACKS_PER_CAMERA]
    out = []
    for body_id in ids:
        rows = np.full(num_ticks, -1, np.int64)
        mine = np.flatnonzero((recording.body_ids == body_id) & (tick >= 0))
        rows[tick[mine]] = mine
        out.append(_Track(camera, body_id, counts[body_id], rows))
    return out


def _mirror_invariant_points(mirror: np.ndarray):
    """A function positions[..., J, 3], confidence[..., J] -> points[..., P, 3], valid[..., P]: centre
    joints and midpoints of left/right pairs (a tracker's side swap leaves them where they are)."""
    first = np.array([j for j in range(len(mirror)) if mirror[j] >= j], np.int64)
    second = mirror[first]

    def points(positions: np.ndarray, confidence: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = (positions[..., first, :].astype(np.float64) + positions[..., second, :]) / 2
        valid = (confidence[..., first] >= MEDIUM) & (confidence[..., second] >= MEDIUM) & np.isfinite(p).all(axis=-1)
        return p, valid

    return points


def _pair_points(recordings, a_track: _Track, b_track: _Track, points_of) -> tuple[np.ndarray, np.ndarray] | None:
    """Corresponding points (b's camera -> a's camera) at the ticks both are seen, or None if too few ticks."""
    common = np.flatnonzero((a_track.rows >= 0) & (b_track.rows >= 0))
    if len(common) < MIN_COMMON_TICKS:
        return None
    ra, rb = recordings[a_track.camera], recordings[b_track.camera]
    pa, va = points_of(ra.positions[a_track.rows[common]], ra.confidence[a_track.rows[common]])
    pb, vb = points_of(rb.positions[b_track.rows[common]], rb.confidence[b_track.rows[common]])
    both = va & vb
    pa, pb = pa[both], pb[both]
    if len(pa) < 3 * MIN_COMMON_TICKS:
        return None
    step = max(1, len(pa) // MAX_POINTS_PER_PAIR)
    return pb[::step], pa[::step]


def _best_pairing(recordings, a: int, k: int, tracks_a: list[_Track], tracks_k: list[_Track], points_of):
    """The pairing of anchor tracks with camera k's tracks that one rigid transform explains best.

    Returns ([(i, j)], median residual mm or None, {anchor track indices whose partner another
    equally large consistent pairing changes})."""
    pairs = {}
    for i, ta in enumerate(tracks_a):
        for j, tk in enumerate(tracks_k):
            found = _pair_points(recordings, ta, tk, points_of)
            if found is not None:
                pairs[(i, j)] = found
    consistent: list[tuple[int, float, list[tuple[int, int]]]] = []
    for size in range(min(len(tracks_a), len(tracks_k)), 0, -1):
        for chosen_a in itertools.combinations(range(len(tracks_a)), size):
            for chosen_k in itertools.permutations(range(len(tracks_k)), size):
                pairing = list(zip(chosen_a, chosen_k))
                if not all(p in pairs for p in pairing):
                    continue
                residuals = _joint_fit_residuals([pairs[p] for p in pairing])
                if max(residuals) <= CONSISTENT_GATE_MM:
                    consistent.append((size, float(np.median(residuals)), pairing))
        if consistent:
            break  # the most pairs wins: a sub-pairing of a consistent pairing is consistent too
    if not consistent:
        return [], None, set()
    consistent.sort(key=lambda c: c[1])
    _, residual, best = consistent[0]
    partner_of = dict(best)
    ambiguous = set()
    for _, _, other in consistent[1:]:
        other_partner = dict(other)
        ambiguous |= {i for i in set(partner_of) | set(other_partner) if partner_of.get(i) != other_partner.get(i)}
    return best, residual, ambiguous


def _joint_fit_residuals(pairs: list[tuple[np.ndarray, np.ndarray]]) -> list[float]:
    """One trimmed rigid fit of every pair's points (source -> target) together; each pair's median
    residual (mm) under it."""
    source = np.concatenate([s for s, _ in pairs])
    target = np.concatenate([t for _, t in pairs])
    rotation, translation = _rigid_fit(source, target)
    distance = np.linalg.norm(source @ rotation.T + translation - target, axis=1)
    keep = distance <= np.quantile(distance, TRIM_KEEP)
    rotation, translation = _rigid_fit(source[keep], target[keep])
    return [float(np.median(np.linalg.norm(s @ rotation.T + translation - t, axis=1))) for s, t in pairs]


def _rigid_fit(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rotation and translation with ``target ≈ R source + t`` (Kabsch, no reflection)."""
    cs, ct = source.mean(axis=0), target.mean(axis=0)
    u, _, vt = np.linalg.svd((source - cs).T @ (target - ct))
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rotation, ct - rotation @ cs
