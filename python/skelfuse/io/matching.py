"""Match the frames of several cameras' recordings into one multi-view :class:`~skelfuse.session.Session`.

The pairing itself runs in the Rust core (``skelfuse_core::matching``, shared with the live
server); this module picks one body per frame, hands the timestamps over and assembles the arrays.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from ..errors import InputValueError, RecordingError
from ..session import MISSING_TIMESTAMP_US, Session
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
) -> Session:
    """Pair the frames of K recordings by device timestamp into a :class:`Session`.

    Parameters
    ----------
    recordings: K per-camera recordings of one topology (several bodies per frame are reduced with
        :func:`main_person` first).
    tolerance_us: largest spread of corrected timestamps within one tick (µs). Must be below half the
        frame period, or pairing is ambiguous (:class:`InputValueError`).
    offsets_us: per camera, how late its clock reads the same instant (subordinate delay, estimated
        clock offset), µs; default the rig's :meth:`~skelfuse.Rig.matching_offsets_us` (its depth
        delays and the time offsets a skeleton calibration measured) when ``rig`` records any, else
        all 0. Tick times are on ``reference``'s clock.
    reference: index of the camera whose clock the tick times use.
    min_cameras: ticks with fewer cameras are dropped (default 1: keep every frame).
    rig: the :class:`~skelfuse.Rig` to attach, or None.

    Returns a Session with positions float32[T,K,J,3] (NaN where missing), confidence uint8[T,K,J]
    (0 NONE where missing), timestamps_us int64[T,K] (-1 where missing) and, in
    ``metadata["matching"]``: the tick times, the per-camera counts (frames, matched, unmatched,
    dropped) and the parameters used.
    """
    from .. import _core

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
    singles = [r if r.has_one_body_per_frame() else main_person(r) for r in recordings]
    _check_tolerance(singles, tolerance_us)
    if offsets_us is None and rig is not None and len(rig.camera_ids) == len(recordings):
        from_rig = rig.matching_offsets_us()
        offsets_us = None if from_rig is None else [int(round(o)) for o in from_rig]
    tick_times, indices, counts = _core.match_timestamps(
        [r.timestamps_us for r in singles],
        tolerance_us=int(tolerance_us),
        offsets_us=None if offsets_us is None else [int(o) for o in offsets_us],
        reference=int(reference),
        min_cameras=int(min_cameras),
    )
    session = _assemble(singles, indices, rig)
    session.metadata["matching"] = {
        "tolerance_us": int(tolerance_us),
        "offsets_us": None if offsets_us is None else [int(o) for o in offsets_us],
        "reference": int(reference),
        "min_cameras": int(min_cameras),
        "tick_times_us": tick_times,
        **counts,
    }
    session.metadata["sources"] = [r.source for r in recordings]
    return session


def _check_tolerance(recordings: Sequence[Recording], tolerance_us: int) -> None:
    for r in recordings:
        if r.num_rows >= 2:
            period_us = float(np.median(np.diff(r.timestamps_us)))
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
