"""match_frames with two people: the same person in every camera, with a rig (PersonTracker) and
without (rigid consistency of the body tracks), or a clear refusal (#22 item 10).

The recording: the simulator's person A and a copy B shifted 1.2 m in the world (a handshake's
distance), with body ids interleaved per camera (camera 1 calls A "2" and B "1") and B dropped in
every fifth frame of cameras 0 and 2, A in camera 1's: so each camera's own main person
(:func:`main_person`, the id tracked longest) is id 1, which is A in cameras 0 and 2 and B in camera 1.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import skelfuse as sf
from skelfuse.errors import InputValueError, RecordingError, RecordingWarning, RigError
from skelfuse.io import Recording, main_person, match_frames, match_people

SHIFT_IN_WORLD_MM = np.array([1200.0, 0.0, 0.0])
#: Largest median distance (mm) of a kept view's MEDIUM joints from its own person's truth: half the
#: 1200 mm between the people (the simulated tracker's views are a median of ~20-50 mm off).
SAME_PERSON_MM = 600.0
#: The joints on the body's midline (their own left/right twin).
MIDLINE = np.asarray(sf._core.K4ABT_32.twins) == np.arange(len(sf._core.K4ABT_32.names))


@pytest.fixture(scope="module")
def sim():
    return sf.sim.simulate("paper3", "walk", seconds=4, seed=3)


def _two_people(sim, cameras=(0, 1, 2), only_b=()):
    """Per camera a Recording of A and B (see the module doc); cameras in ``only_b`` see only B."""
    rng = np.random.default_rng(0)
    T = sim.num_frames
    recordings = []
    for k in cameras:
        offset = (sim.rig.world_from_camera[k][:3, :3].T @ SHIFT_IN_WORLD_MM).astype(np.float32)
        id_a, id_b = (2, 1) if k == 1 else (1, 2)
        sees_a, sees_b = np.ones(T, bool), np.ones(T, bool)
        (sees_a if k == 1 else sees_b)[::5] = False
        if k in only_b:
            sees_a[:] = False
        ts, ids, pos, conf = [], [], [], []
        for t in np.flatnonzero(sim.timestamps_us[:, k] >= 0):
            frame = []
            if sees_a[t]:
                frame.append((id_a, sim.positions[t, k]))
            if sees_b[t]:
                frame.append((id_b, sim.positions[t, k] + offset))
            if rng.random() < 0.5:
                frame.reverse()  # the tracker's order within a frame means nothing
            for body_id, p in frame:
                ts.append(sim.timestamps_us[t, k])
                ids.append(body_id)
                pos.append(p)
                conf.append(sim.confidence[t, k])
        recordings.append(Recording(np.array(ts), np.array(ids), np.stack(pos), np.stack(conf), metadata={"source": f"cam{k}.csv"}))
    return recordings


def _person_of_views(session, sim):
    """int[T,K]: per kept view, 0 if it is A, 1 if B, -1 where none (nearest truth in the world)."""
    rig = sim.rig
    truth_a = sim.truth
    truth_b = sim.truth + SHIFT_IN_WORLD_MM.astype(np.float32)
    out = np.full(session.timestamps_us.shape, -1)
    for t in range(session.num_frames):
        for k in range(session.num_cameras):
            if session.timestamps_us[t, k] < 0:
                continue
            sim_t = int(np.argmin(np.abs(sim.timestamps_us[:, k] - session.timestamps_us[t, k])))
            # The midline joints: a view the tracker mirrored (the whole body turned about the spine) still has them in place.
            seen = (session.confidence[t, k] >= 2) & MIDLINE
            p = sf._core.transform_points(rig.world_from_camera[k], session.positions[t, k])[seen]
            d = [np.median(np.linalg.norm(p - truth[sim_t][seen], axis=1)) for truth in (truth_a, truth_b)]
            assert min(d) < SAME_PERSON_MM, f"tick {t} camera {k}: {d} mm from both people"
            out[t, k] = int(np.argmin(d))
    return out


def test_the_fixture_fools_each_cameras_main_person(sim):
    recordings = _two_people(sim)
    assert [main_person(r).metadata["main_person"] for r in recordings] == [[1], [1], [1]]  # A, B, A


def test_without_a_rig_one_person_is_kept_consistently_and_warned(sim):
    recordings = _two_people(sim)
    with pytest.warns(RecordingWarning) as caught:
        session = match_frames(recordings)
    message = str(caught[0].message)
    for part in ("several people and no rig", "camera 0 (cam0.csv) 80%", "camera 1 (cam1.csv) 80%",
                 "kept person 1 of 2 (camera 0: body 1, camera 1: body 2, camera 2: body 1)", "rig=", "person="):
        assert part in message, message
    assert session.rig is None
    people = session.metadata["people"]
    assert people["method"] == "consistent_tracks" and people["person"] == 1
    assert people["body_ids"] == {"0": [1], "1": [2], "2": [1]}
    assert [p["views_per_camera"] for p in people["persons"]] == [[120, 96, 120], [96, 120, 96]]
    who = _person_of_views(session, sim)
    assert np.all(who[who >= 0] == 0), "every kept view is A"
    assert session.num_frames == 120 and (who >= 0).sum() == 336

    with pytest.warns(RecordingWarning, match=r"kept person 2 of 2 \(camera 0: body 2, camera 1: body 1, camera 2: body 2\)"):
        other = match_frames(recordings, person=2)
    who = _person_of_views(other, sim)
    assert np.all(who[who >= 0] == 1), "every kept view is B"
    with pytest.raises(InputValueError, match=r"person=7: the people found \(consistent_tracks\) are \[1, 2\]"):
        match_frames(recordings, person=7)


def test_with_a_rig_people_are_associated_by_world_position(sim):
    recordings = _two_people(sim)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # with a rig there is nothing to warn about
        session = match_frames(recordings, rig=sim.rig)
        sessions = match_people(recordings, rig=sim.rig)
    assert session.rig is sim.rig
    assert session.metadata["people"]["method"] == "rig"
    assert session.metadata["people"]["body_ids"] == {"0": [1], "1": [2], "2": [1]}
    assert np.all(_person_of_views(session, sim)[session.timestamps_us >= 0] == 0)
    assert sorted(sessions) == [1, 2]
    for pid, expected in ((1, 0), (2, 1)):
        who = _person_of_views(sessions[pid], sim)
        assert np.all(who[who >= 0] == expected)
        assert sessions[pid].metadata["people"]["person"] == pid
    assert (_person_of_views(sessions[2], sim) >= 0).sum() == 312
    with pytest.raises(RigError, match="rig has 3 cameras, expected one per recording \\(2\\)"):
        match_frames(recordings[:2], rig=sim.rig)


def test_without_a_rig_a_camera_that_cannot_tell_is_refused(sim):
    # Camera 1 sees only B; B moves exactly as A does 1.2 m away, so one rigid transform explains
    # pairing camera 1's body with either person of camera 0: the recording does not tell.
    recordings = _two_people(sim, cameras=(0, 1), only_b=(1,))
    with pytest.raises(RecordingError, match=r"several people and no rig .*camera 0 \(cam0\.csv\) 80%.*in camera\(s\) \[1\] more than one body.*rig=.*body_ids="):
        match_frames(recordings)
    # ... the rig tells; and naming the bodies is always possible.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        by_rig = match_frames(recordings, rig=sf.Rig(sim.rig.world_from_camera[:2]), person=None)
        named = match_frames(recordings, body_ids=[2, None])
    assert by_rig.metadata["people"]["method"] == "rig"
    assert named.metadata["people"]["method"] == "body_ids"
    assert np.all(named.body_ids[named.timestamps_us[:, 0] >= 0, 0] == 2)


def test_a_few_ghost_bodies_keep_each_cameras_main_person_silently(sim):
    recordings = _two_people(sim, cameras=(0, 2))
    # Keep B only in 3 of camera 0's 120 frames (2.5 %, a tracker's ghost) and not at all in camera 2.
    ghost = recordings[0].body_ids == 2
    keep = ~ghost | (np.cumsum(ghost) <= 3)
    recordings = [recordings[0].take(keep), recordings[1].take(recordings[1].body_ids == 1)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        session = match_frames(recordings)
    people = session.metadata["people"]
    assert people["method"] == "main_person" and people["several_bodies_share"] == [0.025, 0.0]
    assert np.all(session.body_ids[session.timestamps_us[:, 0] >= 0, 0] == 1)


def test_a_session_files_rig_keeps_the_same_person_and_person_picks(sim, tmp_path):
    from skelfuse.io import SessionWriter, read_session

    recordings = _two_people(sim)
    rig = sf.Rig(sim.rig.world_from_camera, camera_ids=[0, 1, 2])
    path = tmp_path / "two.mcap"
    with SessionWriter(path, rig=rig) as w:
        for k, r in enumerate(recordings):
            for ts in r.frame_timestamps_us():
                rows = np.flatnonzero(r.timestamps_us == ts)
                w.write_camera_frame(k, int(ts), r.positions[rows], r.confidence[rows], body_ids=r.body_ids[rows])
    f = read_session(path)
    first, second = f.to_session(), f.to_session(person=2)
    assert first.metadata["people"]["body_ids"] == {"0": [1], "1": [2], "2": [1]}
    assert second.metadata["people"]["body_ids"] == {"0": [2], "1": [1], "2": [2]}
    who = _person_of_views(second, sim)
    assert np.all(who[who >= 0] == 1)
