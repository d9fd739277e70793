"""The MCAP session format: round trips, crash safety (truncation at every record boundary), bad files."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import skelfuse as sf
from skelfuse.errors import InputValueError, RecordingError, ShapeError
from skelfuse.io import Recording, read_k4abt_csv
from skelfuse.io.session_file import (
    SessionWriter,
    TruncatedSessionWarning,
    iter_record_offsets,
    read_session,
    write_session,
)

DUAL = "azure_kinect_dual_bodytracking_csv/bjarne_trial"
J = len(sf.K4ABT_32.names)


def _rig(k=2):
    poses = np.stack([np.eye(4)] * k)
    poses[1:, 0, 3] = 1200.0
    return sf.Rig(poses, camera_ids=[10 + i for i in range(k)], method="manual")


def _small_session(path, rig=None):
    """Two cameras, 3 frames each; camera 10 has 2 bodies in frame 1 and an empty frame; fused + truth."""
    rng = np.random.default_rng(1)
    with SessionWriter(path, rig=rig, metadata={"subject": "s01"}) as w:
        for t in range(3):
            ts = 1_000 + t * 33_333
            bodies = 2 if t == 1 else 1
            w.write_camera_frame(
                10, ts, rng.normal(0, 500, (bodies, J, 3)), rng.integers(0, 3, (bodies, J)), body_ids=[1, 4][:bodies]
            )
            w.write_camera_frame(
                11, ts + 900, rng.normal(0, 500, (J, 3)), rng.integers(0, 3, J), orientations=rng.normal(0, 1, (J, 4))
            )
            w.write_fused(ts, rng.normal(0, 500, (J, 3)), np.full(J, 1.5), num_cameras_used=2)
            w.write_fused(ts, rng.normal(0, 500, (J, 3)), np.full(J, 2.0), truth=True)
        w.write_camera_frame(10, 200_000, np.zeros((0, J, 3)), np.zeros((0, J)))


def test_small_session_round_trip(tmp_path):
    path = tmp_path / "s.mcap"
    _small_session(path, rig=_rig())
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a closed file reads without warnings
        f = read_session(path)
    assert not f.truncated and f.format_version == 1
    assert f.camera_ids == [10, 11]
    assert f.metadata == {"subject": "s01"}
    assert f.rig.camera_ids == [10, 11]
    np.testing.assert_allclose(f.rig.world_from_camera[1, 0, 3], 1200.0)
    cam10 = f.cameras[10]
    assert list(cam10.body_ids) == [1, 1, 4, 1]
    assert list(cam10.empty_timestamps_us) == [200_000]
    assert cam10.orientations is None and f.cameras[11].orientations is not None
    assert f.frame_info[10].shape == (4, 3)
    assert list(f.frame_info[10][:, 2]) == [0, 1, 2, 3], "sequence numbers count per camera"
    assert f.fused.positions.shape == (3, J, 3) and np.all(f.fused.num_cameras_used == 2)
    session = f.to_session()
    assert session.num_cameras == 2 and session.rig is f.rig
    assert session.truth is not None and not np.isnan(session.truth[0]).any()


def test_person_tracks_round_trip_and_the_fused_track_is_the_lowest_id_at_each_time(tmp_path):
    """A live recording of several people: one track per person; ``fused`` is the lowest person
    id's skeleton at each timestamp (what such recordings held before), ``/fused`` when there is one."""
    path = tmp_path / "people.mcap"
    rng = np.random.default_rng(2)
    written: dict[int, dict[int, np.ndarray]] = {1: {}, 2: {}}
    with SessionWriter(path) as w:
        for t in range(4):
            for pid in (1, 2) if t != 1 else (2,):  # person 1 is not seen at t = 1
                written[pid][t] = rng.normal(0, 500, (J, 3)).astype(np.float32)
                w.write_fused(t * 33_333, written[pid][t], np.full(J, 1.5), num_cameras_used=pid, person_id=pid)
        with pytest.raises(InputValueError, match="person_id"):
            w.write_fused(10**6, np.zeros((J, 3)), np.zeros(J), truth=True, person_id=1)
        with pytest.raises(InputValueError, match="person_id"):
            w.write_fused(10**6, np.zeros((J, 3)), np.zeros(J), person_id=0)
    f = read_session(path)
    assert sorted(f.fused_people) == [1, 2]
    for pid, frames in written.items():
        track = f.fused_people[pid]
        assert track.timestamps_us.tolist() == [t * 33_333 for t in frames]
        np.testing.assert_array_equal(track.positions, np.stack(list(frames.values())))
        assert np.all(track.num_cameras_used == pid)
    assert f.fused.timestamps_us.tolist() == [0, 33_333, 66_666, 99_999]
    assert f.fused.num_cameras_used.tolist() == [1, 2, 1, 1]  # person 2 only where person 1 was not seen
    np.testing.assert_array_equal(f.fused.positions[1], written[2][1])

    with SessionWriter(tmp_path / "both.mcap") as w:  # an explicit /fused track is kept as it is
        w.write_fused(0, np.zeros((J, 3)), np.zeros(J), num_cameras_used=3)
        w.write_fused(0, np.ones((J, 3)), np.zeros(J), num_cameras_used=1, person_id=1)
    both = read_session(tmp_path / "both.mcap")
    assert both.fused.num_cameras_used.tolist() == [3] and both.fused_people[1].num_cameras_used.tolist() == [1]


def test_real_set_01_round_trips_bit_exactly(shared_data, tmp_path):
    master = read_k4abt_csv(shared_data(DUAL, "01_master"))
    sub = read_k4abt_csv(shared_data(DUAL, "01_sub"))
    path = tmp_path / "set01.mcap"
    with SessionWriter(path, rig=_rig()) as w:
        w.write_recording(10, master)
        w.write_recording(11, sub)
    f = read_session(path)
    assert f.cameras[10].equals(master) and f.cameras[11].equals(sub)
    session = f.to_session()
    assert session.metadata["matching"]["matched"] == [862, 862]
    # A matched session written back and read again gives the same session.
    write_session(tmp_path / "matched.mcap", session)
    again = read_session(tmp_path / "matched.mcap").to_session()
    np.testing.assert_array_equal(again.timestamps_us, session.timestamps_us)
    np.testing.assert_array_equal(again.positions, session.positions)
    np.testing.assert_array_equal(again.confidence, session.confidence)


def test_truncation_at_every_record_boundary_and_inside_records(tmp_path):
    path = tmp_path / "full.mcap"
    _small_session(path)
    data = path.read_bytes()
    ends = list(iter_record_offsets(path))
    full = read_session(path)
    total_frames = full.num_frames()
    metadata_end = ends[1]  # header, then the session metadata record
    cut_points = sorted(set(ends + [e - 1 for e in ends] + [e + 5 for e in ends] + [3, 8, 12]))
    seen_frames = []
    for cut in cut_points:
        if cut >= len(data):
            continue
        cut_path = tmp_path / "cut.mcap"
        cut_path.write_bytes(data[:cut])
        if cut < metadata_end:
            with pytest.raises(RecordingError, match="metadata record"):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", TruncatedSessionWarning)
                    read_session(cut_path)
            continue
        if cut >= ends[-1]:  # the footer is complete, only the closing magic is cut: nothing lost
            f = read_session(cut_path)
            assert not f.truncated and f.num_frames() == total_frames and f.warnings
            continue
        with pytest.warns(TruncatedSessionWarning, match=r"was not closed"):
            f = read_session(cut_path)
        assert f.truncated and f.bytes_used <= cut
        assert f.bytes_used in [8] + ends
        # everything before the cut is there: the frames equal a prefix of the full file's
        for cam, rec in f.cameras.items():
            n = rec.num_rows
            np.testing.assert_array_equal(rec.positions, full.cameras[cam].positions[:n])
        seen_frames.append(f.num_frames())
    assert seen_frames == sorted(seen_frames), "a longer prefix never has fewer frames"
    assert seen_frames[-1] == total_frames


def test_writer_refuses_bad_frames(tmp_path):
    with SessionWriter(tmp_path / "w.mcap") as w:
        w.write_camera_frame(0, 100, np.zeros((J, 3)), np.zeros(J))
        with pytest.raises(
            InputValueError, match=r"/camera/0/skeletons: timestamp 100 us is not after the previous 100 us"
        ):
            w.write_camera_frame(0, 100, np.zeros((J, 3)), np.zeros(J))
        with pytest.raises(ShapeError, match=r"positions must have shape \(1, 32, 3\)"):
            w.write_camera_frame(0, 200, np.zeros((1, 25, 3)), np.zeros((1, 25)))
        w.write_camera_frame(1, 50, np.zeros((J, 3)), np.zeros(J))  # other cameras have their own clock
    with pytest.raises(InputValueError, match="closed"):
        w.write_fused(300, np.zeros((J, 3)), np.zeros(J))


def test_not_a_session_and_unknown_version(tmp_path):
    from mcap.writer import Writer

    other = tmp_path / "other.mcap"
    with open(other, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        w.finish()
    with pytest.raises(RecordingError, match="profile 'ros2', expected 'skelfuse'"):
        read_session(other)
    (tmp_path / "text.mcap").write_text("hello world, not mcap at all")
    with pytest.raises(RecordingError, match="byte 0: not an MCAP file"):
        read_session(tmp_path / "text.mcap")
    future = tmp_path / "future.mcap"
    _small_session(future)
    data = bytearray(future.read_bytes())
    at = data.index(b"format_version") + len("format_version") + 4
    assert data[at : at + 1] == b"1"
    data[at : at + 1] = b"9"
    future.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="format version 9, this skelfuse reads 1..1"):
        read_session(future)


def test_corrupt_frame_payload_names_its_byte_offset(tmp_path):
    path = tmp_path / "c.mcap"
    _small_session(path)
    data = bytearray(path.read_bytes())
    # Flip the num_bodies field of the first camera frame: payload size no longer fits.
    ends = list(iter_record_offsets(path))
    first_message = next(e for e in ends if data[e] == 0x05)  # opcode 5 = message
    payload = first_message + 9 + 22
    data[payload + 26] = 7
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=rf"byte {first_message} \(message record\): camera frame with 7 bodies"):
        read_session(path)


def test_recording_with_other_topology_is_refused(tmp_path):
    v2 = sf.KINECT_V2_25
    rec = Recording(np.zeros(1, np.int64), np.zeros(1), np.zeros((1, 25, 3)), np.zeros((1, 25)), topology=v2)
    with SessionWriter(tmp_path / "x.mcap") as w:
        with pytest.raises(InputValueError, match="topology"):
            w.write_recording(0, rec)
    with SessionWriter(tmp_path / "v2.mcap", topology=v2) as w:
        w.write_recording(0, rec)
    assert read_session(tmp_path / "v2.mcap").topology.name == v2.name


def test_rig_depth_delays_are_the_default_offsets(tmp_path):
    from skelfuse.rig import CameraInfo

    rig = sf.Rig(np.stack([np.eye(4)] * 2), camera_ids=[0, 1], cameras=[CameraInfo(), CameraInfo(depth_delay_us=5_000)])
    with SessionWriter(tmp_path / "d.mcap", rig=rig) as w:
        for t in range(4):
            w.write_camera_frame(0, 100_000 + t * 33_333, np.zeros((J, 3)), np.full(J, 2))
            w.write_camera_frame(1, 105_000 + t * 33_333, np.zeros((J, 3)), np.full(J, 2))
    f = read_session(tmp_path / "d.mcap")
    assert f.to_session().metadata["matching"]["complete_ticks"] == 4
    assert f.to_session(offsets_us=[0, 0]).metadata["matching"]["complete_ticks"] == 0


@settings(max_examples=25, deadline=None)
@given(
    bodies=st.lists(st.integers(0, 3), min_size=1, max_size=8),
    with_orientations=st.booleans(),
    seed=st.integers(0, 10_000),
)
def test_any_recording_round_trips_through_a_session(tmp_path_factory, bodies, with_orientations, seed):
    rng = np.random.default_rng(seed)
    ts = np.concatenate([[t * 33_333] * b for t, b in enumerate(bodies)]).astype(np.int64)
    n = len(ts)
    rec = Recording(
        timestamps_us=ts,
        body_ids=rng.integers(0, 2**40, n),
        positions=rng.normal(0, 1000, (n, J, 3)).astype(np.float32),
        confidence=rng.integers(0, 4, (n, J)).astype(np.uint8),
        orientations=rng.normal(0, 1, (n, J, 4)).astype(np.float32) if with_orientations and n else None,
        empty_timestamps_us=np.array([t * 33_333 for t, b in enumerate(bodies) if b == 0], np.int64),
    )
    path = tmp_path_factory.mktemp("rt") / "r.mcap"
    with SessionWriter(path) as w:
        w.write_recording(7, rec)
    f = read_session(path)
    got = f.cameras[7]
    assert got.equals(rec) or (n == 0 and got.num_rows == 0)
    assert f.frame_info[7].shape[0] == len(bodies)


def test_chunked_compressed_mcap_from_another_writer_is_read(tmp_path):
    """A file written by a plain MCAP writer (zstd chunks, as a Rust recorder might) reads the same."""
    import json as _json

    from mcap.writer import CompressionType, Writer

    from skelfuse.io import _framecodec as codec

    path = tmp_path / "chunked.mcap"
    rng = np.random.default_rng(2)
    frames = [
        codec.CameraFrame(
            4,
            i,
            1_000 + i * 33_333,
            -1,
            np.array([9]),
            rng.normal(0, 1, (1, J, 3)).astype(np.float32),
            np.full((1, J), 2, np.uint8),
            None,
        )
        for i in range(50)
    ]
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=4096, compression=CompressionType.ZSTD)
        w.start(profile="skelfuse", library="other")
        topo = {
            "name": sf.K4ABT_32.name,
            "names": list(sf.K4ABT_32.names),
            "parents": [int(p) for p in sf.K4ABT_32.parents],
        }
        w.add_metadata(
            "skelfuse.session", {"format_version": "1", "topology": _json.dumps(topo), "rig": "null", "metadata": "{}"}
        )
        schema = w.register_schema(codec.CAMERA_FRAME_ENCODING, "skelfuse-binary", b"")
        channel = w.register_channel("/camera/4/skeletons", codec.CAMERA_FRAME_ENCODING, schema)
        for fr in frames:
            w.add_message(channel, fr.timestamp_us * 1000, codec.encode_camera_frame(fr), fr.timestamp_us * 1000)
        w.finish()
    f = read_session(path)
    assert not f.truncated and f.cameras[4].num_rows == 50
    np.testing.assert_array_equal(f.cameras[4].positions[7], frames[7].positions[0])


def test_user_topology_round_trips_and_bad_one_is_refused(tmp_path):
    arm = sf.Topology("arm_3", ["SHOULDER", "ELBOW", "WRIST"], [-1, 0, 1])
    with SessionWriter(tmp_path / "arm.mcap", topology=arm) as w:
        w.write_camera_frame(0, 10, np.ones((3, 3)), np.full(3, 2))
    f = read_session(tmp_path / "arm.mcap")
    assert f.topology.name == "arm_3" and list(f.topology.parents) == [-1, 0, 1]
    assert f.cameras[0].positions.shape == (1, 3, 3)
    data = (tmp_path / "arm.mcap").read_bytes().replace(b"[-1, 0, 1]", b"[-1, 2, 1]")  # a cycle
    (tmp_path / "bad.mcap").write_bytes(data)
    with pytest.raises(RecordingError, match="invalid topology 'arm_3'"):
        read_session(tmp_path / "bad.mcap")


def test_truth_is_taken_from_the_nearest_frame_within_tolerance():
    from skelfuse.io.session_file import FusedTrack, _truth_at

    values = np.arange(3 * J * 3, dtype=np.float32).reshape(3, J, 3)
    truth = FusedTrack(np.array([0, 100, 200]), values, np.zeros((3, J)), np.zeros(3))
    got = _truth_at(truth, np.array([-5, 48, 52, 210, 400]), 10)
    np.testing.assert_array_equal(got[[0, 3]], values[[0, 2]])
    assert np.isnan(got[[1, 2, 4]]).all()


def test_truth_stand_ins_survive_a_session_file_and_bad_ones_are_refused(shared_data, tmp_path):
    s = sf.sim.simulate("paper3", shared_data("mocap_bvh", "test_mocapbank.bvh"), seconds=1.0, seed=0)
    write_session(tmp_path / "clip.mcap", s)
    back = read_session(tmp_path / "clip.mcap").to_session()
    assert back.metadata["truth_stand_ins"] == ["THUMB_LEFT", "THUMB_RIGHT"]
    assert np.isnan(back.measured_truth()[:, 8 + 2]).all() and np.isfinite(back.measured_truth()[:, 8]).any()
    for bad, error in (({"truth_stand_ins": "THUMB_LEFT"}, "expected a list of joint names"), ([1, 2], "expected a JSON object, got list")):
        path = tmp_path / "bad.mcap"
        with SessionWriter(path, metadata=bad) as w:
            w.write_camera_frame(10, 1_000, np.zeros((J, 3)), np.full(J, 2))
            w.write_fused(1_000, np.zeros((J, 3)), np.full(J, 2.0), truth=True)
        with pytest.raises(RecordingError, match=error):
            read_session(path).to_session()
