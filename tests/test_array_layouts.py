"""Every Rust entry point reads an array by its logical indices, whatever its memory layout:
Fortran order, strided views and negative strides give the same answers as a C-ordered copy
(a Fortran array used to be read as if it were C-ordered: `fuse` 3.4 m off)."""

from __future__ import annotations

import numpy as np
import pytest

import skelfuse as sf

pytestmark = pytest.mark.kernels


def layouts(a: np.ndarray):
    """The same values as C order, Fortran order, a strided view and a negative-stride view."""
    yield "fortran", np.asfortranarray(a)
    wide = np.empty(a.shape[:-1] + (2 * a.shape[-1],), a.dtype)
    wide[..., ::2] = a
    yield "strided", wide[..., ::2]
    backwards = np.ascontiguousarray(a[::-1])
    yield "negative stride", backwards[::-1]


@pytest.fixture(scope="module")
def session():
    return sf.sim.simulate("paper3", "walk", seconds=1, seed=3)


def test_fuse_and_fuse_batch_read_any_layout(session):
    p, c = session.positions, session.confidence
    want_frame = sf.Fuser(session.rig, "robust").fuse(p[5], c[5]).positions
    want_batch = sf.Fuser(session.rig, "robust").fuse_batch(p, c)
    for name, pv in layouts(p[5]):
        for cname, cv in layouts(c[5]):
            np.testing.assert_array_equal(sf.Fuser(session.rig, "robust").fuse(pv, cv).positions, want_frame, err_msg=f"{name}/{cname}")
    for name, pv in layouts(p):
        np.testing.assert_array_equal(sf.Fuser(session.rig, "robust").fuse_batch(pv, np.asfortranarray(c)), want_batch, err_msg=name)


def test_geometry_entry_points_read_any_layout(session):
    rig = session.rig
    views = session.positions[3]
    m = rig.world_from_camera[1]
    want = sf.transform_points(m, views[1])
    for name, v in layouts(views[1]):
        np.testing.assert_array_equal(sf.transform_points(m, v), want, err_msg=name)
    for name, mm in layouts(m):
        np.testing.assert_array_equal(sf.transform_points(mm, views[1]), want, err_msg=name)
    world = sf.transform_points(rig.world_from_camera[0], views[0])
    lengths = sf.K4ABT_32.reference_bone_lengths_mm
    want_n = sf.normalize(world, lengths)
    want_l = sf.estimate_bone_lengths(session.positions[:, 0], session.confidence[:, 0])
    for name, w in layouts(world):
        np.testing.assert_array_equal(sf.normalize(w, lengths), want_n, err_msg=name)
        np.testing.assert_array_equal(sf.denormalize(want_n, lengths, w[0]), sf.denormalize(want_n, lengths, world[0]), err_msg=name)
    for name, pv in layouts(session.positions[:, 0]):
        np.testing.assert_array_equal(sf.estimate_bone_lengths(pv, session.confidence[:, 0]), want_l, err_msg=name)
    want_f = sf.mlp_features(rig, session.positions[:4], session.confidence[:4])
    for name, pv in layouts(session.positions[:4]):
        np.testing.assert_array_equal(sf.mlp_features(rig, pv, session.confidence[:4]), want_f, err_msg=name)
    model = sf.training.train([session], seed=0, progress=False, max_epochs=1, hidden=(8,), residual=False)
    want_y = model.forward(want_f)
    for name, f in layouts(want_f):
        np.testing.assert_array_equal(model.forward(f), want_y, err_msg=name)
