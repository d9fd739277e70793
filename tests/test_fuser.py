"""sf.Fuser and sf.FusionModel from Python: reconstruction, invariances, the MLP against NumPy,
the model file, every error case at the boundary, and fusion of the real dual-camera recording."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import skelfuse as sf
from reference import kabsch, random_rig, skeleton, views_from_world

# Run again under every SIMD path the CPU has (`make test`).
pytestmark = pytest.mark.kernels

METHODS = ["mean", "confidence", "robust"]


def scene(seed: int, k: int = 3):
    rng = np.random.default_rng(seed)
    rig = sf.Rig(random_rig(rng, k))
    world = skeleton(rng, sf.K4ABT_32.parents)
    return rng, rig, world, views_from_world(world, rig.world_from_camera)


@pytest.mark.parametrize("method", METHODS)
def test_consistent_views_reconstruct_the_skeleton(method):
    _, rig, world, views = scene(1)
    fuser = sf.Fuser(rig, method)
    frame = fuser.fuse(views, np.full((3, 32), 2, np.uint8))
    assert frame.positions.shape == (32, 3) and frame.positions.dtype == np.float32
    np.testing.assert_allclose(frame.positions, world, atol=0.05)
    np.testing.assert_array_equal(frame.confidence, 2.0)
    batch = fuser.fuse_batch(np.stack([views] * 4), np.full((4, 3, 32), 2, np.uint8))
    assert batch.shape == (4, 32, 3)
    np.testing.assert_allclose(batch, np.broadcast_to(world, (4, 32, 3)), atol=0.05)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), method=st.sampled_from(METHODS), perm=st.permutations([0, 1, 2, 3]))
def test_camera_order_does_not_change_hand_made_fusers(seed, method, perm):
    rng, rig, world, views = scene(seed, k=4)
    views = views + rng.normal(scale=20.0, size=views.shape).astype(np.float32)
    conf = rng.integers(0, 3, size=(4, 32)).astype(np.uint8)
    a = sf.Fuser(rig, method).fuse(views, conf)
    rig2 = sf.Rig(rig.world_from_camera[list(perm)])
    b = sf.Fuser(rig2, method).fuse(views[list(perm)], conf[list(perm)])
    np.testing.assert_allclose(a.positions, b.positions, atol=0.05)
    np.testing.assert_array_equal(a.confidence, b.confidence)


def test_occluded_view_pulls_confidence_and_robust_less_than_mean():
    rng, rig, world, views = scene(7)
    conf = np.full((3, 32), 2, np.uint8)
    views = views.copy()
    # Camera 2 sees the left arm LOW and 250 mm off, as a tracker predicting an occluded arm does.
    left_arm = [6, 7, 8, 9, 10]
    cam2_world_offset = np.array([250.0, 0, 0])
    inv = np.linalg.inv(rig.world_from_camera[2])
    views[2, left_arm] += (inv[:3, :3] @ cam2_world_offset).astype(np.float32)
    conf[2, left_arm] = 1
    errors = {}
    for m in METHODS:
        p = sf.Fuser(rig, m).fuse(views, conf).positions
        errors[m] = float(np.linalg.norm(p[left_arm] - world[left_arm], axis=-1).mean())
    assert errors["robust"] < errors["confidence"] < errors["mean"], errors


def test_nan_allowed_only_where_none_and_nobody_means_nan():
    _, rig, world, views = scene(2)
    fuser = sf.Fuser(rig)
    conf = np.full((3, 32), 2, np.uint8)
    views = views.copy()
    views[1, 9] = np.nan
    with pytest.raises(sf.InputValueError, match=r"camera 1 .*HANDTIP_LEFT"):
        fuser.fuse(views, conf)
    conf[1, 9] = 0
    frame = fuser.fuse(views, conf)
    np.testing.assert_allclose(frame.positions, world, atol=0.05)
    conf[:, 9] = 0
    # Seen by nobody: NaN and NONE, for a fuser without memory or one that never saw the joint ...
    for fresh in (sf.Fuser(rig, memory=False), sf.Fuser(rig)):
        for _ in range(2):
            frame = fresh.fuse(views, conf)
        assert np.isnan(frame.positions[9]).all() and frame.confidence[9] == 0
        assert np.isfinite(np.delete(frame.positions, 9, axis=0)).all()
    # ... and for one that saw it a frame ago, its remembered place, reported as a guess (LOW).
    frame = fuser.fuse(views, conf)
    assert frame.confidence[9] == 1
    np.testing.assert_allclose(frame.positions[9], world[9], atol=0.05)


def test_bad_inputs_are_refused_with_expected_and_got():
    _, rig, _, views = scene(3)
    fuser = sf.Fuser(rig)
    conf = np.full((3, 32), 2, np.uint8)
    with pytest.raises(sf.ShapeError, match=r"\(3, 32, 3\).*3-camera.*got \[2, 32, 3\]"):
        fuser.fuse(views[:2], conf[:2])
    with pytest.raises(sf.ShapeError, match="float32.*float64"):
        fuser.fuse(views.astype(np.float64), conf)
    with pytest.raises(sf.ShapeError, match="uint8"):
        fuser.fuse(views, conf.astype(np.int64))
    with pytest.raises(sf.ShapeError, match="confidence"):
        fuser.fuse(views, conf[:, :31])
    with pytest.raises(ValueError):  # ShapeError is also a ValueError
        fuser.fuse_batch(views, conf)
    bad = conf.copy()
    bad[0, 3] = 4
    with pytest.raises(sf.InputValueError, match="above HIGH"):
        fuser.fuse(views, bad)
    with pytest.raises(sf.InputValueError, match="method"):
        sf.Fuser(rig, "median")
    with pytest.raises(sf.RigError):
        sf.Fuser(object())
    with pytest.raises(sf.InputValueError, match="weights"):
        sf.Fuser(rig, "confidence", weights=(0, -1, 1, 1))
    with pytest.raises(sf.ShapeError, match="numpy array"):
        fuser.fuse(views.tolist(), conf)


# ----------------------------------------------------------------------------------- the MLP
def sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def random_model(rng, rig, hidden=(32, 16)):
    n, m = rig.num_cameras * 32 * 4, 96
    sizes = [n, *hidden, m]
    weights = [(rng.normal(size=(b, a)) / np.sqrt(a)).astype(np.float32) for a, b in zip(sizes[:-1], sizes[1:])]
    biases = [rng.normal(scale=0.1, size=b).astype(np.float32) for b in sizes[1:]]
    std = dict(
        input_mean=rng.normal(size=n).astype(np.float32),
        input_std=rng.uniform(0.5, 300, size=n).astype(np.float32),
        output_mean=rng.normal(scale=100, size=m).astype(np.float32),
        output_std=rng.uniform(10, 200, size=m).astype(np.float32),
    )
    model = sf.FusionModel.from_arrays(weights, biases, camera_ids=rig.camera_ids, training=json.dumps({"seed": 1}), **std)
    return model, weights, biases, std


def numpy_forward(x, weights, biases, std):
    h = (x - std["input_mean"]) / std["input_std"]
    for i, (w, b) in enumerate(zip(weights, biases)):
        h = h @ w.T.astype(np.float64) + b
        if i < len(weights) - 1:
            h = sigmoid(h)
    return h * std["output_std"] + std["output_mean"]


def test_rust_forward_matches_numpy_single_and_batch():
    rng, rig, world, views = scene(5)
    model, w, b, std = random_model(rng, rig)
    x = sf.mlp_features(rig, np.stack([views] * 3), np.full((3, 3, 32), 2, np.uint8))
    assert x.shape == (3, 384)
    want = numpy_forward(x.astype(np.float64), w, b, std)
    got = model.forward(x)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5 * np.abs(want).max())
    # The fuser's MLP path gives the same normalised skeleton, one frame and batched.
    fuser = sf.Fuser(rig, model)
    assert fuser.method == "mlp"
    frame = fuser.fuse(views, np.full((3, 32), 2, np.uint8))
    np.testing.assert_allclose(frame.normalized.reshape(-1), want[0], rtol=1e-4, atol=1e-3)
    p, c, n = fuser.fuse_batch(np.stack([views] * 3), np.full((3, 3, 32), 2, np.uint8), with_confidence=True)
    np.testing.assert_allclose(n.reshape(3, -1), want, rtol=1e-4, atol=1e-3)
    assert c.shape == (3, 32) and p.shape == (3, 32, 3)


def test_repeated_calls_of_any_size_give_the_same_answers():
    """fuse_batch and FusionModel.forward keep buffers between calls below a size and not above it:
    neither may show in the results, with or without with_confidence. (Close, not equal: how a batch
    is split may change which matrix kernel a row goes through.)"""
    same = dict(rtol=1e-6, atol=1e-3)
    session = sf.sim.simulate("paper3", "walk", seconds=150, seed=2)  # 4500 frames: past the kept size
    model = random_model(np.random.default_rng(3), session.rig)[0]
    pos, conf = session.positions, session.confidence
    want = sf.Fuser(session.rig, model).fuse_batch(pos, conf, with_confidence=True)
    fuser = sf.Fuser(session.rig, model)
    got = [fuser.fuse_batch(pos[a:b], conf[a:b]) for a, b in [(0, 40), (40, 4500)]]
    np.testing.assert_allclose(np.concatenate(got), want[0], **same)
    fuser = sf.Fuser(session.rig, model)
    for (a, b), wc in zip([(0, 10), (10, 4500)], [False, True]):
        out = fuser.fuse_batch(pos[a:b], conf[a:b], with_confidence=wc)
        np.testing.assert_allclose(out[0] if wc else out, want[0][a:b], **same)
    features = sf.Fuser(session.rig, model).features(pos, conf)
    whole = model.forward(features)
    for a, b in [(0, 7), (7, 4500), (0, 4500), (100, 200)]:
        np.testing.assert_allclose(model.forward(features[a:b]), whole[a:b], **same)


def test_features_layout_is_normalised_views_and_levels():
    _, rig, world, views = scene(6)
    conf = np.full((1, 3, 32), 2, np.uint8)
    conf[0, 1, 5] = 1
    conf[0, 2, 9] = 0
    x = sf.mlp_features(rig, views[None], conf).reshape(3, 32, 4)
    world_views = np.stack([sf.transform_points(m, v) for m, v in zip(rig.world_from_camera, views)])
    normalized = sf.normalize(world_views, sf.K4ABT_32.reference_bone_lengths_mm)
    # The fuser transforms in f32 (positions ~3 m: ulp ~2.4e-4 mm), transform_points in f64.
    np.testing.assert_allclose(x[..., :3][conf[0] > 0], normalized[conf[0] > 0], atol=5e-3)
    assert x[1, 5, 3] == 1 and x[0, 0, 3] == 2
    np.testing.assert_array_equal(x[2, 9], 0)


def test_model_file_round_trip_and_refusals(tmp_path):
    rng, rig, _, views = scene(8)
    model, *_ = random_model(rng, rig)
    path = tmp_path / "model.safetensors"
    model.save(path)
    back = sf.FusionModel.load(path)
    assert back.camera_ids == [0, 1, 2] and back.hidden == [32, 16] and json.loads(back.training) == {"seed": 1}
    x = rng.normal(size=(2, 384)).astype(np.float32)
    np.testing.assert_array_equal(back.forward(x), model.forward(x))
    # A model for another rig is refused with both rigs named.
    other = sf.Rig(random_rig(rng, 3), camera_ids=[0, 1, 5])
    with pytest.raises(sf.ModelError, match=r"\[0, 1, 2\].*\[0, 1, 5\]"):
        sf.Fuser(other, back)
    with pytest.raises(sf.ModelError, match="3-camera.*4 cameras"):
        sf.Fuser(sf.Rig(random_rig(rng, 4)), back)
    with pytest.raises(sf.ModelError, match="topology"):
        sf.Fuser(rig, back, topology=sf.KINECT_V2_25)
    data = path.read_bytes()
    for cut in (0, 8, len(data) // 2, len(data) - 3):
        (tmp_path / "cut.safetensors").write_bytes(data[:cut])
        with pytest.raises(sf.ModelError, match="cut.safetensors"):
            sf.FusionModel.load(tmp_path / "cut.safetensors")
    with pytest.raises(sf.ModelError, match="cannot read"):
        sf.FusionModel.load(tmp_path / "missing.safetensors")
    with pytest.raises(sf.ModelError, match="input_std"):
        sf.FusionModel.from_arrays(
            [np.zeros((96, 384), np.float32)], [np.zeros(96, np.float32)], camera_ids=[0, 1, 2],
            input_mean=np.zeros(384, np.float32), input_std=np.zeros(384, np.float32),
            output_mean=np.zeros(96, np.float32), output_std=np.ones(96, np.float32),
        )


def test_a_model_refuses_a_rig_it_was_not_trained_on(tmp_path):
    """A model records the rigs it was trained on; a Fuser refuses a rig none of them is (its inputs
    are in that rig's world frame) with a ModelError naming the camera, and accepts the same rig
    recalibrated a little. The trainer records the training sessions' rigs."""
    rng, rig, _, views = scene(8)
    _, weights, biases, std = random_model(rng, rig)
    model = sf.FusionModel.from_arrays(weights, biases, camera_ids=rig.camera_ids, trained_rigs=[rig.world_from_camera], **std)
    path = tmp_path / "model.safetensors"
    model.save(path)
    loaded = sf.FusionModel.load(path)
    np.testing.assert_allclose(loaded.trained_rigs[0], rig.world_from_camera, rtol=0, atol=1e-9)  # through JSON
    nudged = rig.world_from_camera.copy()
    nudged[1, :3, 3] += 12.0
    sf.Fuser(sf.Rig(nudged, camera_ids=rig.camera_ids), loaded).fuse(views, np.full((3, 32), 2, np.uint8))
    other = sf.Rig(random_rig(np.random.default_rng(99), 3), camera_ids=rig.camera_ids)
    with pytest.raises(sf.ModelError, match=r"this rig is none of them: camera \d+ \(index \d\) is turned [\d.]+° and moved \d+ mm"):
        sf.Fuser(other, loaded)
    with pytest.raises(sf.ShapeError, match=r"trained_rigs\[0\]: expected a float64 array of shape \(K, 4, 4\)"):
        sf.FusionModel.from_arrays(weights, biases, camera_ids=rig.camera_ids, trained_rigs=[np.eye(4)], **std)
    session = sf.sim.simulate("paper3", "walk", seconds=4, seed=1)
    trained = sf.training.train([session], seed=0, progress=False, max_epochs=2, hidden=(16,), input_frame="world")
    np.testing.assert_allclose(trained.trained_rigs[0], session.rig.world_from_camera, rtol=0, atol=1e-9)
    with pytest.raises(sf.ModelError, match="none of them"):
        sf.Fuser(sf.Rig(random_rig(np.random.default_rng(98), 3), camera_ids=session.rig.camera_ids), trained)
    # The default, geometry-free (fed in the body's frame): the same rig check passes, and so does a
    # rig of other camera ids.
    free = sf.training.train([session], seed=0, progress=False, max_epochs=2, hidden=(16,))
    assert free.geometry_free and free.input_frame == "body_v1" and not trained.geometry_free
    np.testing.assert_allclose(free.trained_rigs[0], session.rig.world_from_camera, rtol=0, atol=1e-9)
    elsewhere = sf.Rig(random_rig(np.random.default_rng(98), 3), camera_ids=[7, 8, 9])
    assert np.isfinite(sf.Fuser(elsewhere, free).fuse_batch(session.positions[:5], session.confidence[:5])).any()


def test_bone_length_estimate_follows_the_user():
    _, rig, world, views = scene(9)
    fuser = sf.Fuser(rig, "confidence")
    fuser.fuse(views, np.full((3, 32), 2, np.uint8))
    for par, c in sf.K4ABT_32.bones:
        assert fuser.bone_lengths_mm[c] == pytest.approx(np.linalg.norm(world[c] - world[par]), rel=1e-4)
    fuser.reset()
    np.testing.assert_array_equal(fuser.bone_lengths_mm, sf.K4ABT_32.reference_bone_lengths_mm)


# ------------------------------------------------------------------------- real recording
def test_fuses_the_real_dual_recording(shared_data):
    base = shared_data("azure_kinect_dual_bodytracking_csv", "bjarne_trial")
    master = sf.io.read_k4abt_csv(base / "01_master" / "positions_3d.csv", orientations=False)
    sub = sf.io.read_k4abt_csv(base / "01_sub" / "positions_3d.csv", orientations=False)
    session = sf.io.match_frames([master, sub], tolerance_us=2000)
    pos, conf = session.positions, session.confidence
    both = (conf[:, 0] >= 2) & (conf[:, 1] >= 2)
    # Rigid fit sub -> master on joints both see MEDIUM, trimmed once to the best 80 %.
    src, dst = pos[:, 1][both], pos[:, 0][both]
    m = kabsch(src, dst)
    res = np.linalg.norm(src @ m[:3, :3].T + m[:3, 3] - dst, axis=1)
    keep = res < np.quantile(res, 0.8)
    m = kabsch(src[keep], dst[keep])
    rig = sf.Rig(np.stack([np.eye(4), m]))
    valid = np.all(session.timestamps_us >= 0, axis=1)  # ticks where both cameras delivered a frame
    fused, fconf, _ = sf.Fuser(rig, "confidence").fuse_batch(pos[valid], conf[valid], with_confidence=True)
    assert np.isfinite(fused).all()
    # The bones are this frame's where the views observe them (the tracker's bones stretch with the
    # pose): within a few mm of the views' mean length.
    def lengths(p):
        return np.stack([np.linalg.norm(p[..., c, :] - p[..., pa, :], axis=-1) for pa, c in sf.K4ABT_32.bones], axis=-1)
    views_w = np.stack([pos[valid][:, 0], sf.transform_points(m, pos[valid][:, 1])], axis=1)
    cv = conf[valid]
    seen = np.stack([(cv[:, :, c] >= 2).all(1) & (cv[:, :, pa] >= 2).all(1) for pa, c in sf.K4ABT_32.bones], axis=-1)
    off = np.abs(lengths(fused) - lengths(views_w).mean(1))[seen]
    assert np.median(off) < 3.0 and np.quantile(off, 0.9) < 10.0, (np.median(off), np.quantile(off, 0.9))
    # The fused skeleton lies between the two views: closer to each than they are to each other.
    master_w = pos[valid][:, 0]
    sub_w = sf.transform_points(m, pos[valid][:, 1])
    ok = (conf[valid][:, 0] >= 2) & (conf[valid][:, 1] >= 2)
    d_views = np.linalg.norm(master_w - sub_w, axis=-1)[ok]
    d_master = np.linalg.norm(fused - master_w, axis=-1)[ok]
    d_sub = np.linalg.norm(fused - sub_w, axis=-1)[ok]
    assert np.median(d_master) < np.median(d_views) and np.median(d_sub) < np.median(d_views)
    assert np.median(d_views) == pytest.approx(23, abs=6)  # the MANIFEST's median disagreement


def test_hand_prior_pulls_hidden_hands_towards_the_forearm_and_nothing_else():
    """The hand prior (on by default) moves only the joints below the wrists, and brings the hands
    nearer the truth where the front camera loses them behind the back; reset forgets it."""
    session = sf.sim.simulate("paper3", "hands_behind_back", seconds=8, seed=3)
    names = list(sf.K4ABT_32.names)
    hands = [names.index(f"{j}_{side}") for j in ("HAND", "HANDTIP", "THUMB") for side in ("LEFT", "RIGHT")]
    others = [j for j in range(len(names)) if j not in hands]
    prior = sf.Fuser(session.rig, "confidence").fuse_batch(session.positions, session.confidence)
    plain = sf.Fuser(session.rig, "confidence", hand_prior=False).fuse_batch(session.positions, session.confidence)
    np.testing.assert_array_equal(prior[:, others], plain[:, others])

    def hand_error(p):
        return float(np.nanmean(np.linalg.norm(p[:, hands] - session.truth[:, hands], axis=-1)))

    assert hand_error(prior) < 0.85 * hand_error(plain)
    # One frame at a time and after a reset the fuser starts from nothing learned: the first frame
    # is the plain fusion's.
    fuser = sf.Fuser(session.rig, "confidence")
    fuser.fuse_batch(session.positions[:100], session.confidence[:100])
    fuser.reset()
    first = fuser.fuse(session.positions[0], session.confidence[0]).positions
    np.testing.assert_array_equal(first, plain[0])


def test_hand_prior_settings_are_taken_and_checked():
    """``hand_prior`` takes a dict of settings: with both pulls and the rigid hand 0 it changes
    nothing, a stronger pull moves the hands further than the default; unknown keys and values out of
    range are refused."""
    session = sf.sim.simulate("paper3", "hands_behind_back", seconds=3, seed=3)
    fuse = lambda prior: sf.Fuser(session.rig, "confidence", hand_prior=prior).fuse_batch(session.positions, session.confidence)  # noqa: E731
    plain, default = fuse(False), fuse(True)
    np.testing.assert_array_equal(fuse({"weight_seen": 0.0, "weight_unseen": 0.0, "shape_weight": 0.0}), plain)
    np.testing.assert_array_equal(fuse({"weight_seen": 0.5}), default)  # the others keep their defaults
    moved = lambda p: float(np.nanmean(np.linalg.norm(p - plain, axis=-1)))  # noqa: E731
    assert moved(fuse({"weight_seen": 1.0, "weight_unseen": 1.0})) > moved(default) > 0
    # The rigid hand alone moves the hands too, and less than pulled onto the shape all the way.
    assert moved(fuse({"weight_seen": 0.0, "weight_unseen": 0.0, "shape_weight": 1.0})) > moved(fuse({"weight_seen": 0.0, "weight_unseen": 0.0})) > 0
    with pytest.raises(sf.InputValueError, match='got key "weight"'):
        fuse({"weight": 0.5})
    with pytest.raises(sf.InputValueError, match=r"in \[0, 1\]"):
        fuse({"weight_seen": 1.5})
    with pytest.raises(sf.InputValueError, match=r"in \[0, 1\]"):
        fuse({"shape_weight": 2.0})
    with pytest.raises(sf.InputValueError, match="expected True, False or a dict"):
        fuse("strong")


def test_memory_settings_are_taken_and_checked():
    """``memory`` takes a dict of settings, the ones left out keep their defaults; a view's own
    memory counts less the older it is (a short ``max_age_frames`` moves the lost hands elsewhere);
    bad settings are refused."""
    session = sf.sim.simulate("paper3", "hands_behind_back", seconds=3, seed=3)
    fuse = lambda memory: sf.Fuser(session.rig, "robust", memory=memory).fuse_batch(session.positions, session.confidence)  # noqa: E731
    plain, default = fuse(False), fuse(True)
    assert np.nanmax(np.abs(default - plain)) > 1.0, "the hands behind the back are remembered"
    np.testing.assert_array_equal(fuse({"guess_sigma_mm": 200.0}), default)
    assert np.nanmax(np.abs(fuse({"max_age_frames": 0}) - default)) > 1.0
    for bad, message in [({"fresh_sigma_mm": 0}, "fresh_sigma_mm finite and > 0, got 0"),
                         ({"guess_sigma_mm": float("nan")}, "guess_sigma_mm finite and > 0"),
                         ({"sigma_growth_mm_per_frame": -1}, "sigma_growth_mm_per_frame finite and >= 0"),
                         ({"guessing_view_factor": 0.5}, "guessing_view_factor finite and >= 1"),
                         ({"max_age_frames": 2.5}, "max_age_frames a whole number"),
                         ({"age": 3}, 'got key "age"'), ("long", "expected True, False or a dict")]:
        with pytest.raises(sf.InputValueError, match=message):
            fuse(bad)


def test_memory_follows_each_person_in_time_order_and_forgets_on_reset():
    """fuse() frame by frame and fuse_batch give the same fused skeletons with the memory on, for
    the hand-made fusers and the network; reset() forgets what was remembered."""
    session = sf.sim.simulate("paper3", "hands_behind_back", seconds=4, seed=5)
    model = random_model(np.random.default_rng(9), session.rig)[0]
    for method in ("robust", model):
        batch = sf.Fuser(session.rig, method).fuse_batch(session.positions, session.confidence)
        fuser = sf.Fuser(session.rig, method)
        frames = np.stack([fuser.fuse(p, c).positions for p, c in zip(session.positions, session.confidence)])
        np.testing.assert_allclose(frames, batch, atol=2e-3)
    # A joint lost in the last frame: remembered, then forgotten after reset() (the mirror fix off:
    # a view it swaps back would carry its other hand into the emptied slot).
    fuser = sf.Fuser(session.rig, "robust", fix_mirrored=False)
    fuser.fuse_batch(session.positions, session.confidence)
    conf = session.confidence[-1].copy()
    conf[:, sf.K4ABT_32.index("HAND_LEFT")] = 0
    assert fuser.fuse(session.positions[-1], conf).confidence[sf.K4ABT_32.index("HAND_LEFT")] == 1
    fuser.reset()
    assert fuser.fuse(session.positions[-1], conf).confidence[sf.K4ABT_32.index("HAND_LEFT")] == 0


def test_the_rigid_hand_brings_the_hands_nearer_the_truth_than_the_forearm_pull_alone():
    """The rigid hand (``shape_weight``, on by default) fits the learned shape of wrist, hand, tip and
    thumb to each frame: on four short sessions of different motions the hand joints of `robust` are
    about 8 % nearer the truth than with the forearm pull alone (each motion 0-14 %)."""
    hands = [i for i, n in enumerate(sf.K4ABT_32.names) if n.split("_")[0] in ("HAND", "HANDTIP", "THUMB")]
    errors = {"forearm pull": [], "and rigid hand": []}
    for motion, seed in (("hands_behind_back", 3), ("walk", 4), ("arms", 5), ("freestyle", 6)):
        session = sf.sim.simulate("paper3", motion, seconds=6, seed=seed)
        truth = session.measured_truth()[:, hands]
        for name, prior in (("forearm pull", {"shape_weight": 0.0}), ("and rigid hand", True)):
            fused = sf.Fuser(session.rig, "robust", hand_prior=prior).fuse_batch(session.positions, session.confidence)
            errors[name].append(np.linalg.norm(fused[:, hands] - truth, axis=-1))
    forearm, rigid = (float(np.nanmean(np.concatenate(e))) for e in errors.values())
    assert rigid < 0.95 * forearm, (rigid, forearm)


def test_crossed_arms_hang_the_seen_hands_from_bridged_wrists():
    """Arms crossed on the chest: each wrist hides behind the other forearm in every view while its
    elbow and hand are seen. The fusers bridge the guessed wrist between them (world_fusion.rs), so
    the rebuilt hands stay near where the cameras saw them; hung from the guessed wrists, `robust`
    was 58-59 mm MPJPE on 15 s of this motion (docs/learning.md), bridged it is about 30."""
    session = sf.sim.simulate("paper3", "hands_chest", seconds=6, seed=3)
    fused = sf.Fuser(session.rig, "robust").fuse_batch(session.positions, session.confidence)
    # From 2 s on: this draw starts with both back views of the ring mirrored, which no frame alone
    # tells from the front view mirrored (the mirror fix's known start problem, docs/learning.md);
    # bridging is what is measured here.
    settled = slice(60, None)
    assert float(np.nanmean(np.linalg.norm(fused[settled] - session.truth[settled], axis=-1))) < 45.0


def test_a_fuser_shared_by_threads_takes_turns():
    """Threads fusing through one Fuser take turns (each waits with the GIL released) instead of
    failing with "Already borrowed"; every call returns a whole result, the same as alone."""
    import threading

    session = sf.sim.simulate("paper3", "walk", seconds=3, seed=1)
    alone = sf.Fuser(session.rig, "robust", memory=False).fuse_batch(session.positions, session.confidence)
    fuser = sf.Fuser(session.rig, "robust", memory=False)
    failures, results = [], []

    def work():
        try:
            for _ in range(6):
                fuser.reset()
                results.append(fuser.fuse_batch(session.positions, session.confidence))
                fuser.fuse(session.positions[0], session.confidence[0])
                assert fuser.bone_lengths_mm.shape == (32,) and repr(fuser).startswith("Fuser(")
        except Exception as e:  # noqa: BLE001 - the test reports whatever a thread raised
            failures.append(e)

    threads = [threading.Thread(target=work) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not failures, failures
    assert len(results) == 18 and all(r.shape == alone.shape for r in results)


def test_a_shape_error_says_the_whole_shape_and_suggests_the_topology_that_fits():
    """The message's expected shape is balanced, and 25 joints on a 32-joint fuser point to
    ``topology=skelfuse.KINECT_V2_25``."""
    session = sf.sim.simulate("paper3", "walk", seconds=1, seed=1)
    fuser = sf.Fuser(session.rig, "robust")
    with pytest.raises(sf.ShapeError, match=r"expected shape \(T, K, J, 3\) = \(T, 3, 32, 3\) .*got \[4, 3, 25, 3\] \(for KINECT_V2_25 joints pass topology=skelfuse.KINECT_V2_25\)"):
        fuser.fuse_batch(np.zeros((4, 3, 25, 3), np.float32), np.zeros((4, 3, 25), np.uint8))
    with pytest.raises(sf.ShapeError, match=r"= \(3, 32, 3\) .*got \[3, 20, 3\]$"):
        fuser.fuse(np.zeros((3, 20, 3), np.float32), np.zeros((3, 20), np.uint8))


def test_a_view_no_depth_camera_could_have_tracked_does_not_move_the_fusion():
    """One camera reporting every joint at 1e10 mm (a corrupt frame, a hostile sender) moved
    ``robust`` by 24.8 m: the plausibility gate treats joints beyond any depth camera's range as
    NONE, so the fusion is the other cameras' alone."""
    session = sf.sim.simulate("paper3", "walk", seconds=2, seed=2)
    others = session.confidence.copy()
    others[:, 1] = 0
    want = sf.Fuser(session.rig, "robust").fuse_batch(session.positions, others)
    hostile = session.positions.copy()
    hostile[:, 1] = 1e10
    for method in ("robust", "confidence", "mean"):
        got = sf.Fuser(session.rig, method).fuse_batch(hostile, session.confidence)
        assert np.isfinite(got).all()
        if method == "robust":
            np.testing.assert_array_equal(got, want)
        base = sf.Fuser(session.rig, method).fuse_batch(session.positions, others)
        np.testing.assert_array_equal(got, base)


def test_whole_body_mirrors_are_undone_with_fix_mirrored_whole_body():
    """A simulated tracker that turns the whole body when it takes the back for the front (face and
    feet to the camera, labels swapped): swapping the labels back alone leaves the body reflected;
    ``fix_mirrored="whole_body"`` reflects it back through the view's coronal plane too (walk,
    seed 11: robust 62.6 mm unfixed, 46.4 labels only, 27.8 whole body)."""
    import dataclasses

    whole_body = dataclasses.replace(sf.sim.tracker.TrackerModel.fitted(), whole_body_mirrors=True)
    session = sf.sim.simulate("paper3", "walk", seconds=8, seed=11, tracker=whole_body)
    assert session.metadata["swapped_share"] > 0.1
    error = {}
    for fix in (False, True, "whole_body"):
        fused = sf.Fuser(session.rig, "robust", fix_mirrored=fix).fuse_batch(session.positions, session.confidence)
        error[fix] = float(np.nanmean(np.linalg.norm(fused - session.truth, axis=-1)))
    assert error["whole_body"] < 0.8 * error[True] < 0.8 * error[False], error
    with pytest.raises(ValueError, match=r"fix_mirrored: expected True, False, \"labels\" or \"whole_body\", got 'sideways'"):
        sf.Fuser(session.rig, "robust", fix_mirrored="sideways")
