"""K4ABT CSV reader/writer: real files against their MANIFESTs, round trips, and every kind of bad input."""

from __future__ import annotations

import numpy as np
import pytest

import skelfuse as sf
from skelfuse.errors import RecordingError
from skelfuse.io import Recording, read_k4abt_csv, write_k4abt_csv

DUAL = "azure_kinect_dual_bodytracking_csv/bjarne_trial"

# (folder, frames) from MANIFEST.md: set 01 862/943, set 02 1071/1055, set 03 1049/1072.
REAL_SETS = [
    ("01_master", 862),
    ("01_sub", 943),
    ("02_master", 1071),
    ("02_sub", 1055),
    ("03_master", 1049),
    ("03_sub", 1072),
]


@pytest.mark.parametrize("folder,frames", REAL_SETS)
def test_real_dual_sets_have_the_manifest_frame_counts(shared_data, folder, frames):
    rec = read_k4abt_csv(shared_data(DUAL, folder))
    assert rec.num_rows == frames
    assert rec.topology.name == sf.K4ABT_32.name
    assert rec.body_id_counts() == {1: frames}, "MANIFEST: only body 1 in these sets"
    assert np.all(np.diff(rec.timestamps_us) > 0)
    # MANIFEST: 30 Hz device clock -> about 33 333 us between frames.
    assert abs(np.median(np.diff(rec.timestamps_us)) - 33_333) < 50
    assert set(np.unique(rec.confidence)) <= {0, 1, 2}, "SDK 1.x never emits HIGH"
    assert rec.orientations is not None and rec.metadata["rows_without_orientation"] == 0


def test_first_row_of_set_01_master_matches_the_file(shared_data):
    rec = read_k4abt_csv(shared_data(DUAL, "01_master", "positions_3d.csv"))
    # First data row: 2200200;1;2;-143.922363;-49.455399;2044.809082;2;-120.521614;...
    assert rec.timestamps_us[0] == 2_200_200
    np.testing.assert_array_equal(rec.positions[0, 0], np.float32([-143.922363, -49.455399, 2044.809082]))
    np.testing.assert_array_equal(rec.positions[0, 1], np.float32([-120.521614, -219.990128, 1963.754883]))
    assert rec.confidence[0, 0] == 2
    # The person stands ~2 m in front of the camera, head above (smaller y than) the pelvis.
    assert 1500 < np.median(rec.positions[:, 0, 2]) < 2600
    head = sf.K4ABT_32.names.index("HEAD")
    assert np.all(rec.positions[:, head, 1] < rec.positions[:, 0, 1])


def test_orientations_join_on_timestamp_when_files_differ_in_rows(shared_data):
    # Set 01 master: the orientation file has 56 extra leading rows (918 vs 862).
    rec = read_k4abt_csv(shared_data(DUAL, "01_master"))
    assert rec.metadata["orientation_rows_unused"] == 918 - 862
    norms = np.linalg.norm(rec.orientations, axis=-1)
    np.testing.assert_allclose(norms, 1.0, atol=1e-4)


def test_vicon_example_azure_file(shared_data):
    rec = read_k4abt_csv(shared_data("azure_kinect_and_vicon_examples", "azure_positions.csv"))
    assert rec.num_rows == 1105
    assert rec.timestamps_us[0] == 333_500  # MANIFEST: starting 333500, step 33333
    assert rec.orientations is not None


def _small(tmp_path, rows=3, *, bodies=(1,)):
    j = len(sf.K4ABT_32.names)
    rng = np.random.default_rng(0)
    n = rows * len(bodies)
    rec = Recording(
        timestamps_us=np.repeat(np.arange(rows) * 33_333 + 1_000, len(bodies)),
        body_ids=np.tile(bodies, rows),
        positions=rng.normal(0, 500, (n, j, 3)).astype(np.float32).round(3),
        confidence=rng.integers(0, 3, (n, j)).astype(np.uint8),
        orientations=rng.normal(0, 1, (n, j, 4)).astype(np.float32).round(5),
    )
    path = tmp_path / "positions_3d.csv"
    write_k4abt_csv(rec, path)
    return rec, path


def test_write_read_round_trip_with_two_bodies(tmp_path):
    rec, path = _small(tmp_path, bodies=(3, 7))
    back = read_k4abt_csv(path)
    np.testing.assert_array_equal(back.timestamps_us, rec.timestamps_us)
    np.testing.assert_array_equal(back.body_ids, rec.body_ids)
    np.testing.assert_allclose(back.positions, rec.positions, atol=1e-6)
    np.testing.assert_allclose(back.orientations, rec.orientations, atol=1e-6)
    np.testing.assert_array_equal(back.confidence, rec.confidence)


def test_reordered_columns_and_spine_naval_spelling(tmp_path):
    rec, path = _small(tmp_path, rows=2)
    lines = path.read_text().splitlines()
    cells = [ln.split(";") for ln in lines]
    order = [1, 0] + list(range(len(cells[0]) - 1, 1, -1))  # body first, joints reversed
    cells = [[row[i] for i in order] for row in cells]
    cells[0] = [c.replace("SPINE_NAVEL", "SPINE_NAVAL") for c in cells[0]]
    path.write_text("\n".join(";".join(r) for r in cells) + "\n")
    back = read_k4abt_csv(path, orientations=False)
    np.testing.assert_allclose(back.positions, rec.positions, atol=1e-6)
    np.testing.assert_array_equal(back.confidence, rec.confidence)


def _corrupt(tmp_path, edit):
    _rec, path = _small(tmp_path)
    (tmp_path / "orientations_3d.csv").unlink()
    lines = path.read_text().splitlines()
    edit(lines)
    path.write_text("\n".join(lines) + "\n")
    return path


def _set_cell(lines, line, column, value):
    cells = lines[line].split(";")
    cells[column] = value
    lines[line] = ";".join(cells)


@pytest.mark.parametrize(
    "edit,message",
    [
        (lambda ls: _set_cell(ls, 2, 5, "1;2"), r"positions_3d.csv: line 3: expected 130 fields, got 131"),
        (lambda ls: _set_cell(ls, 3, 129, "abc"), r'positions_3d.csv: line 4, column 130: "abc" is not a number'),
        (lambda ls: ls.__setitem__(0, ls[0].replace("NOSE (x)", "NOZE (x)")), r":1: unknown joint name 'NOZE'"),
        (lambda ls: ls.__setitem__(0, ls[0].replace("timestamp", "time")), r":1: column 1 'time' is neither"),
        (lambda ls: _set_cell(ls, 3, 0, "1000"), r":4: timestamp 1000 us is earlier than the previous row's 34333 us"),
        (lambda ls: _set_cell(ls, 2, 2, "7"), r":3: column 'PELVIS \(c\)': confidence 7.0 is not a level 0..3"),
        (lambda ls: _set_cell(ls, 2, 0, "1000.5"), r":3: timestamp 1000.5 is not an integer"),
        (lambda ls: ls.clear(), r":1: empty file"),
    ],
    ids=[
        "extra-field",
        "not-a-number",
        "unknown-joint",
        "missing-timestamp",
        "time-goes-back",
        "bad-confidence",
        "fractional-timestamp",
        "empty",
    ],
)
def test_bad_input_names_file_and_line(tmp_path, edit, message):
    path = _corrupt(tmp_path, edit)
    with pytest.raises(RecordingError, match=message):
        read_k4abt_csv(path)


def test_missing_joint_is_a_wrong_joint_count(tmp_path):
    _rec, path = _small(tmp_path)
    lines = [ln.split(";") for ln in path.read_text().splitlines()]
    drop = [i for i, name in enumerate(lines[0]) if name.startswith("EAR_RIGHT ")]
    lines = [[c for i, c in enumerate(row) if i not in drop] for row in lines]
    path.write_text("\n".join(";".join(r) for r in lines) + "\n")
    with pytest.raises(RecordingError, match=r"has 32 joints, header has 31; missing: EAR_RIGHT"):
        read_k4abt_csv(path, orientations=False)


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(RecordingError, match="no such file"):
        read_k4abt_csv(tmp_path / "nope.csv")
    with pytest.raises(RecordingError, match="positions_3d.csv: no such file"):
        read_k4abt_csv(tmp_path)


def test_rust_parser_equals_numpy_reference(shared_data):
    """Golden: the core's parser gives bit-identical values to NumPy's loadtxt on a real file."""
    from skelfuse import _core
    from skelfuse.io.k4abt_csv import _parse_numeric_rows_numpy

    if not hasattr(_core, "parse_delimited_f64"):
        pytest.skip("extension built without the Rust CSV parser")
    raw = shared_data(DUAL, "02_sub", "orientations_3d.csv").read_bytes()
    body = raw[raw.index(b"\n") + 1 :]
    ours, lines = _core.parse_delimited_f64(body, ";", 130, 2, "x")
    ref, ref_lines = _parse_numeric_rows_numpy(body, 130, 2, "x")
    np.testing.assert_array_equal(ours, ref)
    np.testing.assert_array_equal(lines, ref_lines)

    def numpy_parse(body, _delimiter, columns, first_line, source):
        return _parse_numeric_rows_numpy(body, columns, first_line, source)

    for parse in (_core.parse_delimited_f64, numpy_parse):
        with pytest.raises(RecordingError, match=r'f.csv: line 4, column 2: "x" is not a number'):
            parse(b"1;2\n\n3;x\n", ";", 2, 2, "f.csv")
        with pytest.raises(RecordingError, match=r"f.csv: line 3: expected 2 fields, got 3"):
            parse(b"1;2\n3;4;5\n", ";", 2, 2, "f.csv")


def test_file_cut_mid_row_names_the_last_line(tmp_path):
    _rec, path = _small(tmp_path, rows=3)
    (tmp_path / "orientations_3d.csv").unlink()
    text = path.read_text()
    path.write_text(text[: len(text) - 200])  # power loss while the exporter was writing row 3
    with pytest.raises(RecordingError, match=r"positions_3d.csv: line 4: expected 130 fields, got \d+"):
        read_k4abt_csv(path)
