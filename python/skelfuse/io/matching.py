"""Match the frames of several cameras' recordings into one multi-view :class:`~skelfuse.session.Session`.

The pairing itself runs in the Rust core (``skelfuse_core::matching``, shared with the live
server); this module hands the frames' timestamps over, finds which body of each camera is which
person (:mod:`skelfuse.io.people`: by world position with a rig, by rigid consistency without) and
assembles the arrays of one person (:func:`match_frames`) or of each (:func:`match_people`).
"""

from __future__ import annotations

import warnings
from typing import Any, Sequence

import numpy as np

from ..errors import InputValueError, RecordingError, RecordingWarning, RigError
from ..session import MISSING_TIMESTAMP_US, Session
from .people import MIN_TRACK_FRAMES, MIN_TRACK_SHARE, SEVERAL_BODIES_SHARE, PersonViews, associate_with_rig, consistent_people, frame_rows, several_bodies_share
from .recording import Recording, main_person

#: Default pairing tolerance: wired-sync Azure Kinects deliver within ~1 ms (real set 01: all within 2 ms).
DEFAULT_TOLERANCE_US = 2_000


def streaming_matcher(num_cameras: int, tolerance_us: int = DEFAULT_TOLERANCE_US, **options: Any) -> Any:
    """The live server's incremental matcher (``skelfuse._core.StreamingMatcher``, Rust).

    ``push(camera_index, timestamp_us, item)`` each frame as it arrives (any Python object as
    item); ``pop_tick(now_us=None)`` returns ``(tick_time_us, [None | (timestamp_us, item)] * K)``
    once every camera delivered or moved past the tick, or once data (or ``now_us``)
    ``deadline_us`` (default 50 ms) newer than the tick arrived; ``flush()`` at the end;
    ``counts`` has the per-camera matched/unmatched/dropped/overflowed/rejected counters.
    Options: ``offsets_us``, ``reference``, ``min_cameras``, ``deadline_us``, ``max_pending``.
    """
    from .. import _core

    return _core.StreamingMatcher(num_cameras, tolerance_us=tolerance_us, **options)


def match_frames(
    recordings: Sequence[Recording],
    tolerance_us: int = DEFAULT_TOLERANCE_US,
    offsets_us: Sequence[int] | None = None,
    reference: int = 0,
    *,
    min_cameras: int = 1,
    rig: Any = None,
    person: int | None = None,
    body_ids: Sequence[int | None] | None = None,
) -> Session:
    """Pair the frames of K recordings by device timestamp into a :class:`Session` of one person.

    Parameters
    ----------
    recordings: K per-camera recordings of one topology.
    tolerance_us: largest spread of corrected timestamps within one tick (µs). Must be below half the
        frame period, or pairing is ambiguous (:class:`InputValueError`).
    offsets_us: per camera, how late its clock reads the same instant (subordinate delay, estimated
        clock offset), µs; default the rig's :meth:`~skelfuse.Rig.matching_offsets_us` (its depth
        delays and the time offsets a skeleton calibration measured) when ``rig`` records any, else
        all 0. Tick times are on ``reference``'s clock.
    reference: index of the camera whose clock the tick times use.
    min_cameras: ticks with fewer cameras (for the person kept) are dropped (default 1: keep every
        tick the person is seen in).
    rig: the :class:`~skelfuse.Rig` to attach, or None. With several bodies in a frame, a rig also
        associates them across cameras by where they are in the world.
    person: which person to keep when there are several (see below): an id of
        ``metadata["people"]["persons"]``; default the one with the most views.
    body_ids: per camera, the tracker body id to keep (None: that camera's :func:`main_person`),
        when you know who is who; overrides the association.

    Several people. The tracker's body ids are per camera, so each camera's main person can be a
    different one (:mod:`skelfuse.io.people`). When a camera has several bodies in a frame:

    * with ``rig``: the bodies are associated across cameras by world position, as the live server
      does (:class:`~skelfuse.net.association.PersonTracker`); the session is the person with the most
      views, or ``person``; :func:`match_people` gives every person's session.
    * without a rig, when some camera has two or more bodies in at least
      :data:`~skelfuse.io.people.SEVERAL_BODIES_SHARE` of its frames: the cameras' long body tracks
      are paired by rigid consistency (one fixed transform per camera pair must explain every pair),
      the person with the most views (or ``person``) is kept with one body id per camera, and a
      :class:`~skelfuse.errors.RecordingWarning` names the cameras, their share of frames with several
      bodies and the body ids kept. If the recording cannot tell which body is that person in some
      camera, :class:`~skelfuse.errors.RecordingError` says so (give ``rig`` or ``body_ids``).
    * without a rig and fewer such frames (a tracker's ghosts): each camera's main person, as before.

    Returns a Session with positions float32[T,K,J,3] (NaN where missing), confidence uint8[T,K,J]
    (0 NONE where missing), timestamps_us int64[T,K] (-1 where missing), body_ids int64[T,K] and,
    in ``metadata["matching"]``: the tick times, the per-camera counts (frames, matched, unmatched,
    dropped) and the parameters used; in ``metadata["people"]``: how the person was chosen
    (``method``: ``single``, ``main_person``, ``body_ids``, ``rig`` or ``consistent_tracks``), each
    camera's share of frames with several bodies, the person kept and, for ``rig`` and
    ``consistent_tracks``, every person found (id, views, body ids per camera).
    """
    people, common = _match_people(recordings, tolerance_us, offsets_us, reference, min_cameras, rig, body_ids)
    chosen = _choose(people, person, common)
    return _person_session(recordings, chosen, people, common, rig)


def match_people(
    recordings: Sequence[Recording],
    tolerance_us: int = DEFAULT_TOLERANCE_US,
    offsets_us: Sequence[int] | None = None,
    reference: int = 0,
    *,
    min_cameras: int = 1,
    rig: Any = None,
) -> dict[int, Session]:
    """Every person's :class:`Session`, by person id (most views first): :func:`match_frames` for each
    person it finds (the same association, warnings and errors; one session when there is one person)."""
    people, common = _match_people(recordings, tolerance_us, offsets_us, reference, min_cameras, rig, None)
    return {p.person_id: _person_session(recordings, p, people, common, rig) for p in people}


def _match_people(recordings, tolerance_us, offsets_us, reference, min_cameras, rig, body_ids):
    """Match the frames, then find the people: ([PersonViews], what every person's session shares)."""
    from .. import _core

    _check_inputs(recordings)
    shares = [several_bodies_share(r) for r in recordings]
    if body_ids is not None:
        recordings = _keep_body_ids(recordings, body_ids)
    several = any(not r.has_one_body_per_frame() for r in recordings)
    method = "body_ids" if body_ids is not None else "single" if not several else "rig" if rig is not None else (
        "consistent_tracks" if max(shares) >= SEVERAL_BODIES_SHARE else "main_person"
    )
    if method == "main_person":
        recordings = [r if r.has_one_body_per_frame() else main_person(r) for r in recordings]
    frame_ts = [r.frame_timestamps_us() for r in recordings]
    _check_tolerance(recordings, frame_ts, tolerance_us)
    if offsets_us is None and rig is not None and len(rig.camera_ids) == len(recordings):
        from_rig = rig.matching_offsets_us()
        offsets_us = None if from_rig is None else [int(round(o)) for o in from_rig]
    tick_times, indices, counts = _core.match_timestamps(
        frame_ts,
        tolerance_us=int(tolerance_us),
        offsets_us=None if offsets_us is None else [int(o) for o in offsets_us],
        reference=int(reference),
        min_cameras=int(min_cameras),
    )
    people_meta: dict[str, Any] = {"method": method, "several_bodies_share": [round(s, 4) for s in shares]}
    if method == "rig":
        if rig.num_cameras != len(recordings):
            raise RigError(f"match_frames: rig has {rig.num_cameras} cameras, expected one per recording ({len(recordings)})")
        people, found = associate_with_rig(recordings, frame_ts, indices, tick_times, rig)
        people_meta.update(found)
    elif method == "consistent_tracks":
        people, found = consistent_people(recordings, frame_ts, indices)
        people_meta.update(found)
    else:
        rows = np.full(indices.shape, -1, np.int64)
        for k, r in enumerate(recordings):
            present = indices[:, k] >= 0
            rows[present, k] = frame_rows(r, frame_ts[k])[0][indices[present, k]]
        ids = {k: sorted(r.body_id_counts()) for k, r in enumerate(recordings) if r.num_rows}
        people = [PersonViews(1, rows, ids)]
    if not people and method == "consistent_tracks":
        raise RecordingError(
            f"match_frames: several people and no rig (share of frames with several bodies per camera: "
            f"{people_meta['several_bodies_share']}), and no body is tracked long enough to pair across "
            f"cameras (expected a body id in at least {MIN_TRACK_FRAMES} frames and "
            f"{MIN_TRACK_SHARE:.0%} of its camera's frames). Give rig= or body_ids=[one id per camera]"
        )
    if not people:
        raise RecordingError(
            f"match_frames: no person found in {', '.join(r.source for r in recordings)} "
            f"({method}: {counts['matched']} frames matched per camera)"
        )
    matching = {
        "tolerance_us": int(tolerance_us),
        "offsets_us": None if offsets_us is None else [int(o) for o in offsets_us],
        "reference": int(reference),
        "min_cameras": int(min_cameras),
        "tick_times_us": tick_times,
        **counts,
    }
    common = {"recordings": recordings, "matching": matching, "people": people_meta, "min_cameras": max(1, int(min_cameras))}
    return people, common


def _check_inputs(recordings: Sequence[Recording]) -> None:
    if not recordings:
        raise InputValueError("match_frames: needs at least one recording")
    topology = recordings[0].topology
    for k, r in enumerate(recordings):
        if list(r.topology.names) != list(topology.names):
            raise InputValueError(
                f"match_frames: recording {k} ({r.source}) has topology {r.topology.name}, recording 0 has {topology.name}"
            )
        if r.num_rows and r.timestamps_us[0] < 0:
            raise InputValueError(
                f"match_frames: {r.source} has negative timestamp {r.timestamps_us[0]} us; sessions use "
                f"{MISSING_TIMESTAMP_US} for 'missing', so shift the clock to start at >= 0"
            )


def _keep_body_ids(recordings: Sequence[Recording], body_ids: Sequence[int | None]) -> list[Recording]:
    if len(body_ids) != len(recordings):
        raise InputValueError(f"match_frames: body_ids: expected one entry per recording ({len(recordings)}), got {len(body_ids)}")
    out = []
    for k, (r, wanted) in enumerate(zip(recordings, body_ids)):
        if wanted is None:
            out.append(r if r.has_one_body_per_frame() else main_person(r))
            continue
        counts = r.body_id_counts()
        if int(wanted) not in counts:
            raise InputValueError(
                f"match_frames: body_ids[{k}] = {wanted}: {r.source} has no body {wanted}; its body ids "
                f"(frames tracked) are {counts}"
            )
        out.append(r.take(r.body_ids == int(wanted)))
    return out


def _choose(people: list[PersonViews], person: int | None, common: dict[str, Any]) -> PersonViews:
    if person is None:
        return people[0]
    for p in people:
        if p.person_id == int(person):
            return p
    raise InputValueError(
        f"match_frames: person={person}: the people found ({common['people']['method']}) are "
        f"{[p.person_id for p in people]}"
    )


def _person_session(recordings, chosen: PersonViews, people: list[PersonViews], common: dict[str, Any], rig: Any) -> Session:
    recs = common["recordings"]
    method = common["people"]["method"]
    if method == "consistent_tracks":
        _refuse_or_warn(recs, chosen, people, common["people"])
    keep = (chosen.rows >= 0).sum(axis=1) >= common["min_cameras"]
    if method in ("single", "main_person", "body_ids") and common["min_cameras"] == 1:
        keep[:] = True  # as before: every tick the matcher gave (each has a camera with a frame)
    session = _assemble(recs, chosen.rows[keep], rig)
    matching = dict(common["matching"])
    matching["tick_times_us"] = matching["tick_times_us"][keep]
    session.metadata["matching"] = matching
    session.metadata["sources"] = [r.source for r in recordings]
    session.metadata["people"] = {
        **common["people"],
        "person": chosen.person_id,
        "body_ids": {str(k): v for k, v in sorted(chosen.body_ids.items())},
        "persons": [p.describe() for p in people] if method in ("rig", "consistent_tracks") else None,
    }
    return session


def _refuse_or_warn(recs, chosen: PersonViews, people: list[PersonViews], found: dict[str, Any]) -> None:
    """Without a rig: refuse when a camera cannot tell which body the chosen person is, else warn."""
    shares = found["several_bodies_share"]
    crowded = ", ".join(f"camera {k} ({r.source}) {shares[k]:.0%}" for k, r in enumerate(recs) if shares[k] >= SEVERAL_BODIES_SHARE)
    anchor = found["anchor_camera"]
    anchor_id = chosen.body_ids[anchor][0]
    unsure = [int(k) for k, ids in found["ambiguous"].items() if anchor_id in ids]
    if unsure:
        raise RecordingError(
            f"match_frames: several people and no rig (frames with several bodies: {crowded}); expected "
            f"one body of camera {anchor}'s body {anchor_id} in every camera, but in camera(s) {unsure} "
            f"more than one body (or none) fits it with one rigid transform per camera pair, so "
            f"calibrating from these skeletons could pair different people. Give rig= (people are then "
            f"associated by world position) or body_ids=[one id per camera]"
        )
    kept = ", ".join(f"camera {k}: body {ids[0]}" for k, ids in sorted(chosen.body_ids.items()))
    missing = [k for k in range(len(recs)) if k not in chosen.body_ids]
    residuals = [v["median_residual_mm"] for k, v in found["pairings"].items() if int(k) in chosen.body_ids and v["median_residual_mm"] is not None]
    warnings.warn(
        f"match_frames: several people and no rig (frames with several bodies: {crowded}): kept person "
        f"{chosen.person_id} of {len(people)} ({kept}"
        + (f"; not matched in camera(s) {missing}, which are NONE" if missing else "")
        + ")"
        + (f", paired across cameras by one rigid transform per camera pair (median residual {max(residuals):.0f} mm)" if residuals else "")
        + "; each camera's own main person would not be the same person. Choose with person= (the "
        "people found are in session.metadata['people']) or body_ids=, or give rig= to associate by "
        "world position",
        RecordingWarning,
        stacklevel=4,
    )


def _check_tolerance(recordings: Sequence[Recording], frame_ts: Sequence[np.ndarray], tolerance_us: int) -> None:
    for r, ts in zip(recordings, frame_ts):
        if len(ts) >= 2:
            period_us = float(np.median(np.diff(ts)))
            if tolerance_us * 2 >= period_us:
                raise InputValueError(
                    f"match_frames: tolerance_us={tolerance_us} is not below half the frame period of "
                    f"{r.source} ({period_us:.0f} us): frames could pair with either neighbour"
                )


def _assemble(recordings: Sequence[Recording], indices: np.ndarray, rig: Any) -> Session:
    """Gather per-camera rows into [T, K, ...] arrays; -1 indices become NONE / NaN / -1."""
    num_ticks, num_cameras = indices.shape
    num_joints = len(recordings[0].topology.names)
    positions = np.full((num_ticks, num_cameras, num_joints, 3), np.nan, np.float32)
    confidence = np.zeros((num_ticks, num_cameras, num_joints), np.uint8)
    timestamps = np.full((num_ticks, num_cameras), MISSING_TIMESTAMP_US, np.int64)
    body_ids = np.full((num_ticks, num_cameras), -1, np.int64)
    with_orientations = all(r.orientations is not None for r in recordings)
    orientations = np.full((num_ticks, num_cameras, num_joints, 4), np.nan, np.float32) if with_orientations else None
    for k, r in enumerate(recordings):
        present = indices[:, k] >= 0
        rows = indices[present, k]
        if rows.size and rows.max() >= r.num_rows:
            raise RecordingError(
                f"match_frames: matcher returned row {rows.max()} for {r.source} with {r.num_rows} rows"
            )
        positions[present, k] = r.positions[rows]
        confidence[present, k] = r.confidence[rows]
        timestamps[present, k] = r.timestamps_us[rows]
        body_ids[present, k] = r.body_ids[rows]
        if orientations is not None:
            orientations[present, k] = r.orientations[rows]
    return Session(
        positions=positions,
        confidence=confidence,
        timestamps_us=timestamps,
        rig=rig,
        topology=recordings[0].topology,
        orientations=orientations,
        body_ids=body_ids,
    )
