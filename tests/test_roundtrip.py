"""Every file format the project writes reads back through the project's own readers.

Written and read back here: BVH export (``skelfuse export bvh`` → ``skelfuse info``/``convert``, all
units and both layouts), MCAP sessions (``skelfuse simulate``/``convert``), K4ABT CSV and
offline_processor JSON (``skelfuse convert``), the fused CSV/JSON of ``skelfuse export csv|json``
(``skelfuse.io.fused_tables``) and the ``.npz`` of ``skelfuse simulate -o x.npz``
(``skelfuse.io.sim_npz``). ``test_every_written_format_reads_back`` lists them all.
"""

from __future__ import annotations

import numpy as np
import pytest

import skelfuse as sf
from skelfuse.export.bvh import bvh_from_world, rigid_fk_error_mm, write_bvh
from skelfuse.export.fused import fuse_session
from skelfuse.io import read_session, write_session
from skelfuse.io.formats import detect_format, read_any, read_recordings, write_recordings

#: y-down reader frame from the Y-up file: (x, -y, -z).
_FILE_TO_READER = np.diag([1.0, -1.0, -1.0])


@pytest.fixture(scope="module")
def simulated():
    return sf.sim.simulate("paper3", "walk", seconds=1.5, fps=30, seed=3)


@pytest.fixture(scope="module")
def fused(simulated):
    fused = fuse_session(simulated, "robust")
    return fused.filled().astype(np.float64), fused.rotations(), fused.frame_time_s


def _read_back_error_mm(read_mm: np.ndarray, fused_mm: np.ndarray, rotations) -> np.ndarray:
    """float[T,J] distance of each read-back joint from the exported one, in the file's frame turned
    into the reader's (the rotation is the exporter's; only one translation for the whole clip is fitted:
    the reader puts the floor at y = 0 and the first pelvis at x = z = 0)."""
    expected = fused_mm @ (_FILE_TO_READER @ bvh_from_world(rotations)).T
    shift = (read_mm - expected).reshape(-1, 3).mean(axis=0)
    return np.linalg.norm(read_mm - expected - shift, axis=-1)


@pytest.mark.parametrize("units,bound_mm", [("mm", 0.005), ("cm", 0.005), ("m", 0.05)])
def test_our_bvh_export_reads_back_as_the_fused_k4abt_joints(tmp_path, fused, units, bound_mm):
    """``skelfuse export bvh`` → ``skelfuse info``: the skelfuse map knows the K4ABT names, reads every
    joint (the face too) from the file and keeps its size in any unit. Measured (walk, 1.5 s): max
    0.0004 mm (mm, cm: 5 decimals), 0.02 mm (m: 5 decimals are 0.01 mm)."""
    positions, rotations, frame_time_s = fused
    path = tmp_path / f"walk_{units}.bvh"
    write_bvh(path, positions, rotations, frame_time_s=frame_time_s, units=units)
    ((_, rec),) = read_recordings(path).items()
    assert rec.metadata["rig"] == "skelfuse" and rec.topology.names == sf.K4ABT_32.names
    assert rec.positions.shape == positions.shape
    err = _read_back_error_mm(rec.positions.astype(np.float64), positions, rotations)
    assert err.max() < bound_mm, f"{units}: read back {err.max():.4f} mm from the fused joints"
    assert np.allclose(_bone_lengths(rec.positions.astype(np.float64)), _bone_lengths(positions), atol=2 * bound_mm)


def _bone_lengths(positions: np.ndarray) -> np.ndarray:
    parents = sf.K4ABT_32.parents
    return np.array([np.linalg.norm(positions[:, j] - positions[:, p], axis=-1) for j, p in enumerate(parents) if p >= 0])


def test_rigid_bvh_layout_reads_back_where_its_predicted_error_says(tmp_path, fused):
    """``--translations root``: the reader lands where rigid_fk_error_mm says (the layout's own loss)."""
    positions, rotations, frame_time_s = fused
    path = tmp_path / "rigid.bvh"
    write_bvh(path, positions, rotations, frame_time_s=frame_time_s, translations="root")
    motion = sf.io.bvh_to_k4abt(path)
    assert motion.rig == "skelfuse"
    # The root is exact in both, so the frame is fixed by it, not by a fit over every joint.
    expected = positions @ (_FILE_TO_READER @ bvh_from_world(rotations)).T
    read = motion.positions_mm.astype(np.float64)
    shift = (read[:, 0] - expected[:, 0]).mean(axis=0)
    err = np.linalg.norm(read - expected - shift, axis=-1)
    assert np.allclose(err, rigid_fk_error_mm(positions, rotations), atol=0.01)


def test_our_bvh_export_scales_to_a_height_when_asked(tmp_path, fused):
    """For the simulator (``sf.sim.simulate(rig, our.bvh)``) a height still scales the clip."""
    positions, rotations, frame_time_s = fused
    path = tmp_path / "walk.bvh"
    write_bvh(path, positions, rotations, frame_time_s=frame_time_s)
    own = sf.io.bvh_to_k4abt(path).positions_mm
    scaled = sf.io.bvh_to_k4abt(path, height_mm=900.0).positions_mm
    ratio = np.ptp(scaled[..., 1]) / np.ptp(own[..., 1])
    assert 0.4 < ratio < 0.7


def test_mcap_session_round_trips(tmp_path, simulated):
    """``skelfuse simulate -o s.mcap`` → ``skelfuse info``: cameras, truth and rig as simulated."""
    path = tmp_path / "s.mcap"
    write_session(path, simulated)
    back = read_session(path).to_session()
    assert back.num_cameras == simulated.num_cameras
    np.testing.assert_array_equal(back.timestamps_us, simulated.timestamps_us)
    np.testing.assert_array_equal(back.confidence, simulated.confidence)
    np.testing.assert_allclose(back.positions, simulated.positions, atol=1e-3, equal_nan=True)
    np.testing.assert_allclose(back.truth, simulated.truth, atol=1e-3, equal_nan=True)
    np.testing.assert_allclose(back.rig.world_from_camera, simulated.rig.world_from_camera, atol=1e-9)


@pytest.mark.parametrize("suffix", [".csv", ".json", ".mcap"])
def test_converted_camera_recordings_round_trip(tmp_path, simulated, suffix):
    """``skelfuse convert s.mcap cam.csv|cam.json|cam.mcap`` → read back: one camera as written."""
    source = tmp_path / "s.mcap"
    write_session(source, simulated)
    camera = read_recordings(source)["0"]
    path = tmp_path / f"cam0{suffix}"
    write_recordings(path, {"0": camera})
    back = read_any(path)
    np.testing.assert_array_equal(back.timestamps_us, camera.timestamps_us)
    np.testing.assert_array_equal(back.confidence, camera.confidence)
    np.testing.assert_allclose(back.positions, camera.positions, atol=0.001)  # CSV/JSON: 0.001 mm or better


def _fused_table_args(fused, simulated):
    """The fused export's arrays with what the reader must cope with: fractional confidence levels
    (the fuser's is a float), a missing joint, a frame where no joint was seen and a tick with no
    camera (timestamp -1)."""
    positions, rotations, _ = fused
    positions = positions.copy()
    t, j = positions.shape[:2]
    rng = np.random.default_rng(0)
    confidence = rng.uniform(0.0, 3.0, (t, j))
    positions[3, 5] = np.nan
    confidence[3, 5] = np.nan
    positions[7] = np.nan
    confidence[7] = 0.0
    timestamps = simulated.timestamps_us.min(axis=1).copy()
    timestamps[10] = -1
    return positions, confidence, timestamps, rotations.k4abt_quaternions()


@pytest.mark.parametrize("kind", ["csv", "json"])
@pytest.mark.parametrize("with_rotations", [False, True])
def test_fused_export_reads_back(tmp_path, fused, simulated, kind, with_rotations):
    """``skelfuse export csv|json`` → read back: positions within the written 0.001 mm (rounding:
    <= 0.0005 mm per coordinate; measured max 0.00085 mm as a 3-D distance), confidence the nearest
    level of what was written, timestamps as written; the frame nobody saw is an empty frame, the
    tick without a camera is dropped."""
    from skelfuse.export.tabular import write_csv, write_json
    from skelfuse.io.fused_tables import confidence_levels

    positions, confidence, timestamps, quats = _fused_table_args(fused, simulated)
    path = tmp_path / f"fused.{kind}"
    (write_csv if kind == "csv" else write_json)(
        path, positions, confidence, timestamps, sf.K4ABT_32, quats if with_rotations else None
    )
    assert detect_format(path) == f"fused_{kind}"
    ((label, rec),) = read_recordings(path).items()
    assert label == "fused" and rec.metadata["frame"] == "world" and rec.topology.names == sf.K4ABT_32.names
    kept = np.ones(len(timestamps), bool)
    kept[[7, 10]] = False
    np.testing.assert_array_equal(rec.timestamps_us, timestamps[kept])
    np.testing.assert_array_equal(rec.empty_timestamps_us, timestamps[[7]])
    assert rec.metadata["frames_without_timestamp"] == 1
    np.testing.assert_array_equal(rec.body_ids, 0)
    err = np.abs(rec.positions.astype(np.float64) - positions[kept])
    assert np.isnan(rec.positions[3, 5]).all() and np.nanmax(err) <= 0.0005 + 1e-4  # float32 of ~2000 mm: 1e-4
    written = np.round(confidence, 6)
    assert np.array_equal(rec.confidence, confidence_levels(written[kept], positions[kept]))
    assert rec.confidence[3, 5] == 0 and rec.confidence.max() == 3 and rec.confidence.min() == 0
    if with_rotations:
        np.testing.assert_allclose(rec.orientations, quats[kept], atol=5e-7 + 1e-7)
    else:
        assert rec.orientations is None


def test_fused_confidence_levels_are_the_nearest_level():
    from skelfuse.io.fused_tables import confidence_levels

    c = np.array([[0.0, 0.49, 0.51, 1.4, 1.6, 2.5001, 3.0, 3.7, -0.2, np.nan]])
    p = np.zeros((1, c.shape[1], 3))
    assert confidence_levels(c, p).tolist() == [[0, 0, 1, 1, 2, 3, 3, 3, 0, 0]]


def test_simulate_npz_reads_back_as_simulated(tmp_path, simulated):
    """``skelfuse simulate -o x.npz`` → read back: every array, the rig and the truth exactly; its
    cameras as recordings equal the .mcap's."""
    from skelfuse.cli.simulate import write_output
    from skelfuse.io.sim_npz import read_simulated_npz

    path = tmp_path / "s.npz"
    write_output(simulated, str(path))
    assert detect_format(path) == "sim_npz"
    back = read_simulated_npz(path)
    for name in ("positions", "confidence", "timestamps_us", "truth", "body_ids"):
        np.testing.assert_array_equal(getattr(back, name), getattr(simulated, name), err_msg=name)
    np.testing.assert_array_equal(back.rig.world_from_camera, simulated.rig.world_from_camera)
    assert back.rig.camera_ids == simulated.rig.camera_ids
    assert back.metadata["motion"] == simulated.metadata["motion"]
    write_session(tmp_path / "s.mcap", simulated)
    from_mcap = read_recordings(tmp_path / "s.mcap")
    from_npz = read_recordings(path)
    assert list(from_npz) == list(from_mcap)
    for label, rec in from_npz.items():
        np.testing.assert_array_equal(rec.timestamps_us, from_mcap[label].timestamps_us)
        np.testing.assert_array_equal(rec.confidence, from_mcap[label].confidence)
        np.testing.assert_array_equal(rec.body_ids, from_mcap[label].body_ids)
        np.testing.assert_allclose(rec.positions, from_mcap[label].positions, atol=1e-3, equal_nan=True)


def _write_every_format(tmp_path, simulated, fused) -> dict[str, object]:
    """{format name: path} of one file of every format the project writes."""
    from skelfuse.cli.simulate import write_output
    from skelfuse.export.tabular import write_csv, write_json

    positions, rotations, frame_time_s = fused
    t, j = positions.shape[:2]
    paths = {
        "session": tmp_path / "s.mcap",
        "k4abt_csv": tmp_path / "cam0.csv",
        "offline_json": tmp_path / "cam0.json",
        "bvh": tmp_path / "fused.bvh",
        "fused_csv": tmp_path / "fused.csv",
        "fused_json": tmp_path / "fused.json",
        "sim_npz": tmp_path / "s.npz",
    }
    write_session(paths["session"], simulated)
    camera = read_recordings(paths["session"])["0"]
    write_recordings(paths["k4abt_csv"], {"0": camera})
    write_recordings(paths["offline_json"], {"0": camera})
    write_bvh(paths["bvh"], positions, rotations, frame_time_s=frame_time_s)
    args = (positions, np.full((t, j), 2.0), simulated.timestamps_us.min(axis=1), sf.K4ABT_32)
    write_csv(paths["fused_csv"], *args)
    write_json(paths["fused_json"], *args)
    write_output(simulated, str(paths["sim_npz"]))
    return paths


def test_every_written_format_reads_back(tmp_path, simulated, fused):
    """Session .mcap, K4ABT CSV, offline_processor JSON, BVH, fused CSV, fused JSON and simulate's
    .npz: each is recognised as itself (the two .csv and the two .json layouts told apart) and read
    into recordings of every frame written."""
    from skelfuse.io.formats import READABLE

    paths = _write_every_format(tmp_path, simulated, fused)
    t = simulated.num_frames
    for fmt, path in paths.items():
        assert fmt in READABLE
        assert detect_format(path) == fmt, path
        recordings = read_recordings(path)
        expected_cameras = simulated.num_cameras if fmt in ("session", "sim_npz") else 1
        assert len(recordings) == expected_cameras, fmt
        for rec in recordings.values():
            assert rec.num_rows == t and rec.topology.names == sf.K4ABT_32.names, fmt


def test_skelfuse_info_reads_every_written_format(tmp_path, simulated, fused, capsys):
    from skelfuse import cli

    for fmt, path in _write_every_format(tmp_path, simulated, fused).items():
        assert cli.main(["info", str(path)]) == 0, fmt
        out = capsys.readouterr().out
        assert f"{path.name}: {fmt}," in out, out


@pytest.mark.parametrize("name", ["fused.csv", "fused.json", "s.npz"])
def test_skelfuse_convert_reads_the_new_formats(tmp_path, simulated, fused, capsys, name):
    """``skelfuse convert fused.csv back.mcap`` (and json, npz): the session holds what was read.
    The .npz's truth and rig are not carried (convert writes recordings; ``sf.io.write_session(out,
    read_simulated_npz(x))`` keeps them)."""
    from skelfuse import cli

    source = _write_every_format(tmp_path, simulated, fused)
    path = tmp_path / name
    out = tmp_path / "back.mcap"
    assert cli.main(["convert", str(path), str(out)]) == 0
    capsys.readouterr()
    read, back = read_recordings(path), read_recordings(out)
    assert len(back) == len(read)
    for a, b in zip(read.values(), back.values()):
        np.testing.assert_array_equal(b.timestamps_us, a.timestamps_us)
        np.testing.assert_array_equal(b.confidence, a.confidence)
        np.testing.assert_allclose(b.positions, a.positions, atol=1e-3, equal_nan=True)
    assert source


def test_convert_over_a_fused_csv_writes_k4abt_csv(tmp_path, simulated, fused):
    """The file's name decides what is written: overwriting a fused .csv writes a K4ABT CSV."""
    paths = _write_every_format(tmp_path, simulated, fused)
    camera = read_recordings(paths["session"])["0"]
    write_recordings(paths["fused_csv"], {"0": camera})
    assert detect_format(paths["fused_csv"]) == "k4abt_csv"


def test_corrupt_fused_csv_names_the_line(tmp_path, simulated, fused):
    """A truncated last row, a bad number or a wrong header: a RecordingError naming the line."""
    from skelfuse.errors import RecordingError

    paths = _write_every_format(tmp_path, simulated, fused)
    text = paths["fused_csv"].read_text()
    lines = text.splitlines()
    truncated = tmp_path / "truncated.csv"
    truncated.write_text(text[: len(text) - len(lines[-1]) // 2 - 1])
    with pytest.raises(RecordingError, match=rf"truncated.csv: line {len(lines)}: expected \d+ cells, got \d+"):
        read_any(truncated)
    bad = tmp_path / "bad.csv"
    row = lines[2].split(",")
    row[5] = "1.2.3"
    bad.write_text("\n".join(lines[:2] + [",".join(row)] + lines[3:]) + "\n")
    with pytest.raises(RecordingError, match=r"bad.csv: line 3, column 6 \(PELVIS_confidence\): '1.2.3' is not a number"):
        read_any(bad)
    header = tmp_path / "header.csv"
    header.write_text("\n".join([lines[0].replace("PELVIS_y_mm", "PELVIS_y")] + lines[1:]) + "\n")
    with pytest.raises(RecordingError, match=r"header.csv: line 1, column 4: expected 'PELVIS_y_mm', got 'PELVIS_y'"):
        read_any(header)


def test_corrupt_fused_json_and_npz_name_the_place(tmp_path, simulated, fused):
    import json

    from skelfuse.errors import RecordingError

    paths = _write_every_format(tmp_path, simulated, fused)
    doc = json.loads(paths["fused_json"].read_text())
    doc["frames"][4]["positions_mm"][2] = [1.0, "x", 3.0]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    assert detect_format(bad) == "fused_json"
    with pytest.raises(RecordingError, match=r"frames\[4\]\.positions_mm\[2\]: expected null or 3 numbers"):
        read_any(bad)
    cut = tmp_path / "cut.npz"
    cut.write_bytes(paths["sim_npz"].read_bytes()[:500])
    with pytest.raises(RecordingError, match="cut.npz: cannot read as .npz"):
        read_recordings(cut)
