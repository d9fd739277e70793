"""NTU RGB+D .skeleton reader, on fixtures written here from the documented format (KINECT.md §2.2)."""

from __future__ import annotations

import numpy as np
import pytest

import skelfuse as sf
from skelfuse.errors import RecordingError
from skelfuse.io import read_ntu_skeleton

J = 25


def _write_ntu(path, frames):
    """frames: list of frames, each a list of (body_id, joints float[25, 12]). Independent of the reader."""
    out = [str(len(frames))]
    for bodies in frames:
        out.append(str(len(bodies)))
        for body_id, joints in bodies:
            out.append(f"{body_id} 0 1 2 1 2 0 0.1 -0.2 2")
            out.append(str(J))
            for row in joints:
                out.append(" ".join(f"{v:.7g}" for v in row[:11]) + f" {int(row[11])}")
    path.write_text("\r\n".join(out) + "\r\n")


def _joints(rng, shift_m=0.0):
    j = np.zeros((J, 12))
    j[:, 0:3] = rng.normal([0.1, 0.2, 3.0], 0.3, (J, 3)) + shift_m
    j[:, 3:7] = rng.uniform(0, 500, (J, 4))
    q = rng.normal(0, 1, (J, 4))
    j[:, 7:11] = q / np.linalg.norm(q, axis=1, keepdims=True)
    j[:, 11] = rng.integers(0, 3, J)
    return j


def test_reads_bodies_and_converts_to_k4a_axes_in_mm(tmp_path):
    rng = np.random.default_rng(0)
    a, b, c = _joints(rng), _joints(rng, 1.0), _joints(rng)
    big_id = 72057594037931101  # a real-looking Kinect v2 tracking id
    _write_ntu(tmp_path / "S001C001P001R001A001.skeleton", [[(big_id, a)], [], [(big_id, c), (7, b)]])
    rec = read_ntu_skeleton(tmp_path / "S001C001P001R001A001.skeleton")
    assert rec.topology.name == sf.KINECT_V2_25.name
    assert rec.num_rows == 3 and list(rec.body_ids) == [big_id, big_id, 7]
    assert list(rec.timestamps_us) == [0, 66_667, 66_667] and list(rec.empty_timestamps_us) == [33_333]
    # x left / y up / metres  ->  x right / y down / mm
    np.testing.assert_allclose(rec.positions[0], a[:, 0:3] * [-1000, -1000, 1000], rtol=1e-6, atol=1e-3)
    np.testing.assert_array_equal(rec.confidence[2], b[:, 11].astype(np.uint8))
    # q' = q_z(180) * q: rotating a vector with q' equals rotating with q then flipping x and y.
    for q, q2 in zip(a[:, 7:11], rec.orientations[0].astype(np.float64)):
        v = np.array([0.3, -0.5, 0.8])
        np.testing.assert_allclose(_rotate(q2, v), _rotate(q, v) * [-1, -1, 1], atol=1e-5)


def _rotate(q, v):
    w, x, y, z = q
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    return r @ v


def test_bad_files_name_the_line(tmp_path):
    rng = np.random.default_rng(1)
    path = tmp_path / "bad.skeleton"
    _write_ntu(path, [[(1, _joints(rng))]])
    lines = path.read_text().splitlines()
    variants = {
        "joint-count": (
            lambda ls: ls.__setitem__(3, "24"),
            r"bad.skeleton:4: frame 0 body 0: 24 joints, Kinect v2 has 25",
        ),
        "short-joint": (
            lambda ls: ls.__setitem__(6, " ".join(ls[6].split()[:11])),
            r"bad.skeleton:7: frame 0 body 0 joint 2: expected 12 values, got 11",
        ),
        "not-number": (
            lambda ls: ls.__setitem__(5, ls[5].replace(ls[5].split()[0], "x1", 1)),
            r"bad.skeleton:6: 'x1' is not a number",
        ),
        "truncated": (
            lambda ls: ls.__delitem__(slice(20, None)),
            r"file ends where frame 0 body 0 joint 16 was expected",
        ),
        "frame-count": (lambda ls: ls.__setitem__(0, "two"), r"bad.skeleton:1: frame count: 'two' is not an integer"),
        "extra": (lambda ls: ls.append("1"), r"bad.skeleton:30: unexpected data after the 1 frames"),
        "state": (lambda ls: ls.__setitem__(4, ls[4].rsplit(" ", 1)[0] + " 5"), r"trackingState must be 0, 1 or 2"),
    }
    for edit, message in variants.values():
        changed = list(lines)
        edit(changed)
        path.write_text("\n".join(changed) + "\n")
        with pytest.raises(RecordingError, match=message):
            read_ntu_skeleton(path)
