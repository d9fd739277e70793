"""Every file format the project writes reads back through the project's own readers.

Written and read back here: BVH export (``skelfuse export bvh`` → ``skelfuse info``/``convert``, all
units and both layouts), MCAP sessions (``skelfuse simulate``/``convert``), K4ABT CSV and
offline_processor JSON (``skelfuse convert``). Written with no reader (documented by
``test_formats_without_a_reader``): the fused CSV/JSON of ``skelfuse export csv|json`` and the
``.npz`` of ``skelfuse simulate -o x.npz``.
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


def test_formats_without_a_reader(tmp_path, simulated, fused):
    """Written but not read by the project: the fused CSV/JSON export (not K4ABT CSV / offline_processor
    JSON, whose readers refuse it) and ``skelfuse simulate``'s ``.npz``. When one gets a reader, move it
    to the tests above."""
    from skelfuse.cli.simulate import write_output
    from skelfuse.errors import SkelfuseError
    from skelfuse.export.tabular import write_csv, write_json

    positions, _, _ = fused
    t, j = positions.shape[:2]
    args = (positions, np.ones((t, j)), np.arange(t) * 33_333, sf.K4ABT_32)
    write_csv(tmp_path / "fused.csv", *args)
    write_json(tmp_path / "fused.json", *args)
    for name in ("fused.csv", "fused.json"):
        with pytest.raises(SkelfuseError):
            read_any(tmp_path / name)
    write_output(simulated, str(tmp_path / "s.npz"))
    with pytest.raises(SkelfuseError, match="unknown file type"):
        detect_format(tmp_path / "s.npz")
