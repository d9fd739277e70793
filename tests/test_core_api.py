"""The foundation's Python API: topologies, transforms, normalisation, bone lengths (against NumPy
references), and the error cases at the boundary."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import skelfuse as sf
from reference import normalize_reference, random_rig, random_rotation, skeleton

# Run again under every SIMD path the CPU has (`make test`).
pytestmark = pytest.mark.kernels

K4ABT_PARENTS = [-1, 0, 1, 2, 2, 4, 5, 6, 7, 8, 7, 2, 11, 12, 13, 14, 15, 14, 0, 18, 19, 20, 0, 22, 23, 24, 3, 26, 26, 26, 26, 26]
V2_PARENTS = [-1, 0, 20, 2, 20, 4, 5, 6, 20, 8, 9, 10, 0, 12, 13, 14, 0, 16, 17, 18, 1, 7, 7, 11, 11]


def test_topologies_match_kinect_md():
    t = sf.K4ABT_32
    assert t.name == "k4abt_32" and len(t) == 32 and t.root == 0
    assert t.parents.dtype == np.int32 and t.parents.tolist() == K4ABT_PARENTS
    assert t.names[0] == "PELVIS" and t.names[1] == "SPINE_NAVEL" and t.names[31] == "EAR_RIGHT"
    assert t.bones.shape == (31, 2)
    v2 = sf.KINECT_V2_25
    assert v2.parents.tolist() == V2_PARENTS and v2.names[20] == "SpineShoulder"
    assert v2.index("HandTipLeft") == 21
    with pytest.raises(KeyError):
        v2.index("NOSE")


def test_user_topology_is_validated():
    t = sf.Topology("arm", ["a", "b", "c"], [-1, 0, 1])
    assert t.bones.tolist() == [[0, 1], [1, 2]]
    with pytest.raises(sf.TopologyError, match="exactly one root"):
        sf.Topology("bad", ["a", "b"], [-1, -1])
    with pytest.raises(sf.TopologyError, match="cycle"):
        sf.Topology("bad", ["a", "b", "c"], [-1, 2, 1])
    with pytest.raises(ValueError):  # TopologyError is a ValueError
        sf.Topology("bad", ["a", "b"], [-1, 5])


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), lead=st.lists(st.integers(1, 3), max_size=2))
def test_transform_points_matches_numpy_and_inverse_undoes_it(seed, lead):
    rng = np.random.default_rng(seed)
    m = random_rig(rng, 1)[0]
    pts = rng.uniform(-3000, 3000, size=(*lead, 7, 3)).astype(np.float32)
    out = sf.transform_points(m, pts)
    assert out.shape == pts.shape and out.dtype == np.float32
    np.testing.assert_allclose(out, pts.astype(np.float64) @ m[:3, :3].T + m[:3, 3], atol=2e-3)
    back = sf.transform_points(np.linalg.inv(m), out)
    np.testing.assert_allclose(back, pts, atol=5e-3)


def test_transform_refuses_non_rigid_and_bad_shapes():
    m = np.eye(4)
    m[0, 0] = 1.001
    with pytest.raises(sf.RigError, match="orthonormal"):
        sf.transform_points(m, np.zeros((2, 3), np.float32))
    with pytest.raises(sf.ShapeError, match=r"\(\.\.\., 3\)"):
        sf.transform_points(np.eye(4), np.zeros((2, 4), np.float32))
    with pytest.raises(sf.ShapeError, match="float32"):
        sf.transform_points(np.eye(4), np.zeros((2, 3), np.float64))
    # Non-contiguous input is fine (read through one copy).
    pts = np.arange(36, dtype=np.float32).reshape(4, 3, 3)[:, ::2, :]
    np.testing.assert_allclose(sf.transform_points(np.eye(4), pts), pts)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), topo=st.sampled_from(["k4abt", "v2"]))
def test_normalize_matches_numpy_reference(seed, topo):
    t = sf.K4ABT_32 if topo == "k4abt" else sf.KINECT_V2_25
    rng = np.random.default_rng(seed)
    p = np.stack([skeleton(rng, t.parents) for _ in range(3)])
    lengths = rng.uniform(30, 400, size=len(t)).astype(np.float32)
    n = sf.normalize(p, lengths, topology=t)
    ref = normalize_reference(p, lengths, t.parents)
    np.testing.assert_allclose(n, ref, atol=2e-3)
    assert np.all(n[:, t.root] == 0)
    # Bone lengths are set, directions kept.
    for par, c in t.bones:
        np.testing.assert_allclose(np.linalg.norm(n[:, c] - n[:, par], axis=-1), lengths[c], rtol=1e-4)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_denormalize_with_own_lengths_inverts_normalize(seed):
    rng = np.random.default_rng(seed)
    t = sf.K4ABT_32
    p = skeleton(rng, t.parents)
    own = np.zeros(32, np.float32)
    for par, c in t.bones:
        own[c] = np.linalg.norm(p[c] - p[par])
    n = sf.normalize(p, t.reference_bone_lengths_mm)
    back = sf.denormalize(n, own, p[0].copy())
    np.testing.assert_allclose(back, p, atol=0.05)


def test_normalize_errors_name_the_problem():
    with pytest.raises(sf.ShapeError, match=r"\(\.\.\., 32, 3\)"):
        sf.normalize(np.zeros((25, 3), np.float32), np.ones(32, np.float32))
    with pytest.raises(sf.ShapeError, match=r"\(32,\)"):
        sf.normalize(np.zeros((32, 3), np.float32), np.ones(31, np.float32))
    bad = np.ones(32, np.float32)
    bad[5] = np.nan
    with pytest.raises(sf.InputValueError, match="SHOULDER_LEFT"):
        sf.normalize(np.zeros((32, 3), np.float32), bad)
    with pytest.raises(sf.ShapeError, match="root"):
        sf.denormalize(np.zeros((2, 32, 3), np.float32), np.ones(32, np.float32), np.zeros(3, np.float32))


def test_estimate_bone_lengths_is_the_median_over_observed_frames():
    rng = np.random.default_rng(3)
    t = sf.K4ABT_32
    base = skeleton(rng, t.parents)
    frames = np.stack([base + rng.normal(scale=3.0, size=base.shape).astype(np.float32) for _ in range(41)])
    conf = np.full((41, 32), 2, np.uint8)
    conf[::3, 7] = 1  # WRIST_LEFT sometimes LOW: those frames do not count for bones 6->7, 7->8, 7->10
    frames[::3, 7] += 500.0
    est = sf.estimate_bone_lengths(frames, conf)
    for par, c in t.bones:
        ok = (conf[:, par] >= 2) & (conf[:, c] >= 2)
        want = np.median(np.linalg.norm(frames[ok, c] - frames[ok, par], axis=-1))
        assert est[c] == pytest.approx(want, rel=1e-5), t.names[c]
    conf[:, 9] = 0  # HANDTIP_LEFT never observed -> reference length
    est = sf.estimate_bone_lengths(frames, conf)
    assert est[9] == t.reference_bone_lengths_mm[9]
    with pytest.raises(sf.ShapeError):
        sf.estimate_bone_lengths(frames, conf[:, :31])


def test_rig_round_trip_and_bad_files(tmp_path):
    rng = np.random.default_rng(0)
    rig = sf.Rig(random_rig(rng, 3), camera_ids=[4, 7, 9], method="chessboard", residuals={"median_mm": 3.2})
    path = tmp_path / "rig.json"
    rig.save(path)
    back = sf.Rig.load(path)
    np.testing.assert_allclose(back.world_from_camera, rig.world_from_camera)
    assert back.camera_ids == [4, 7, 9] and back.residuals == {"median_mm": 3.2}
    (tmp_path / "broken.json").write_text("{\"format\": \"skelfuse-rig\", \"version\": 1, ")
    with pytest.raises(sf.RigError, match="broken.json.*not valid JSON"):
        sf.Rig.load(tmp_path / "broken.json")
    with pytest.raises(sf.RigError, match="not found"):
        sf.Rig.load(tmp_path / "missing.json")
    doc = rig.to_dict()
    doc["cameras"][1]["world_from_camera"][0][0] = 2.0
    (tmp_path / "scaled.json").write_text(__import__("json").dumps(doc))
    with pytest.raises(sf.RigError, match=r"cameras\[1\].*orthonormal"):
        sf.Rig.load(tmp_path / "scaled.json")
    with pytest.raises(sf.RigError, match="distinct"):
        sf.Rig(np.stack([np.eye(4)] * 2), camera_ids=[1, 1])


def test_random_rotation_helper_is_a_rotation():
    r = random_rotation(np.random.default_rng(1))
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_the_public_surface_is_all_and_the_sub_packages():
    """``dir(skelfuse)`` shows ``__all__``, the sub-packages and the version, not what the package
    file imports for itself (``Any``, ``annotations``, ``importlib`` ...); every name in it resolves."""
    shown = set(dir(sf))
    assert shown == {*sf.__all__, "io", "calibration", "sim", "training", "evaluation", "net", "export", "__version__"}
    assert not shown & {"Any", "annotations", "importlib", "check_simd"}
    for name in shown:
        getattr(sf, name)


def test_the_topology_holds_the_left_right_twins_in_any_case():
    """One twin table (the topology's) for every mirror: K4ABT's HAND_LEFT <-> HAND_RIGHT and
    Kinect v2's CamelCase ShoulderLeft <-> ShoulderRight (the live association's own table missed
    those), midline joints their own twin."""
    from skelfuse.net.association import PersonTracker, mirror_permutation

    for topology, (left, right), mid in ((sf.K4ABT_32, ("HAND_LEFT", "HAND_RIGHT"), "PELVIS"), (sf.KINECT_V2_25, ("ShoulderLeft", "ShoulderRight"), "SpineBase")):
        twins = topology.twins
        names = list(topology.names)
        assert twins.dtype == np.int64 and len(twins) == len(names)
        assert twins[names.index(left)] == names.index(right) and twins[names.index(right)] == names.index(left)
        assert twins[names.index(mid)] == names.index(mid)
        np.testing.assert_array_equal(twins[twins], np.arange(len(names)))
        np.testing.assert_array_equal(mirror_permutation(topology), twins)
        np.testing.assert_array_equal(PersonTracker(topology).mirror, twins)
