"""Tests of the NumPy trainer: gradients, the Rust forward pass, the model file, a scikit-learn golden."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import skelfuse as sf
from reference import normalize_reference
from skelfuse.training import Dataset, Network, TrainConfig, fit, to_model
from skelfuse.training.network import POINT_DIM, Adam, Sgd, make_optimizer
from skelfuse.training.trainer import Standardisation


def small_problem(n: int = 24, m: int = 6, rows: int = 600, seed: int = 0):
    """A smooth nonlinear regression y = f(x) + noise, with a mask that hides some outputs."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(rows, n)).astype(np.float32)
    w = rng.normal(size=(n, m)) / np.sqrt(n)
    y = (np.tanh(x @ w) * 40.0 + 5.0 * np.sin(x[:, :m]) + rng.normal(0, 1.0, (rows, m))).astype(np.float32)
    mask = (rng.random((rows, m)) > 0.1).astype(np.float32)
    return x, y, mask


def as_dataset(x, y, mask) -> Dataset:
    return Dataset(x, y * mask, mask, [0], sf.K4ABT_32, np.asarray(sf.K4ABT_32.reference_bone_lengths_mm))


def numeric_gradient(net: Network, x, y, mask, layer: int, i: int, j: int, eps: float = 1e-3) -> float:
    w = net.weights[layer]
    old = float(w[i, j])
    w[i, j] = old + eps
    up = net.loss_and_gradients(x, y, mask)[0]
    w[i, j] = old - eps
    down = net.loss_and_gradients(x, y, mask)[0]
    w[i, j] = old
    return (up - down) / (2 * eps)


def test_backprop_matches_finite_differences():
    rng = np.random.default_rng(1)
    net = Network.initialised([5, 7, 6, 3], rng)
    net.weights = [w.astype(np.float64) for w in net.weights]
    net.biases = [b.astype(np.float64) for b in net.biases]
    x = rng.normal(size=(9, 5))
    y = rng.normal(size=(9, 3))
    mask = (rng.random((9, 3)) > 0.3).astype(np.float64)
    _, gw, _ = net.loss_and_gradients(x, y, mask)
    for layer in range(3):
        for i, j in [(0, 0), (1, 2), (2, 1)]:
            assert gw[layer][i, j] == pytest.approx(numeric_gradient(net, x, y, mask, layer, i, j), rel=1e-4, abs=1e-7)


def test_masked_outputs_do_not_count():
    rng = np.random.default_rng(2)
    net = Network.initialised([4, 5, 2], rng)
    x = rng.normal(size=(10, 4)).astype(np.float32)
    y = rng.normal(size=(10, 2)).astype(np.float32)
    mask = np.ones_like(y)
    mask[:, 1] = 0
    y_other = y.copy()
    y_other[:, 1] = 1e6  # a wild value where the mask is 0 changes nothing
    a = net.loss_and_gradients(x, y, mask)
    b = net.loss_and_gradients(x, y_other, mask)
    assert a[0] == pytest.approx(b[0])
    assert all(np.allclose(p, q) for p, q in zip(a[1], b[1]))


# Plain SGD as the paper runs it (one sample per step, lr 0.01) sits on the sigmoid plateau for
# ~20 epochs before it drops (why Adam is the default): more epochs and a looser bar.
@pytest.mark.parametrize("optimizer,lr,batch,epochs,ratio", [("adam", 1e-3, 32, 25, 0.6), ("sgd", 0.01, 1, 30, 0.7)])
def test_training_lowers_the_validation_loss(optimizer, lr, batch, epochs, ratio):
    x, y, mask = small_problem()
    train, val = as_dataset(x[:500], y[:500], mask[:500]), as_dataset(x[500:], y[500:], mask[500:])
    config = TrainConfig(
        hidden=(32, 32, 32),
        optimizer=optimizer,
        lr=lr,
        batch_size=batch,
        max_epochs=epochs,
        patience=epochs,
        augment=None,
    )
    net, stats, history = fit(train, val, config, progress=False)
    assert history[-1]["val_loss"] < ratio * history[0]["val_loss"]
    assert all(np.isfinite(h["val_rmse_mm"]) for h in history)


def test_early_stopping_keeps_the_best_epoch():
    x, y, mask = small_problem(rows=300)
    train, val = as_dataset(x[:60], y[:60], mask[:60]), as_dataset(x[60:], y[60:], mask[60:])
    config = TrainConfig(hidden=(64, 64, 64), lr=1e-2, batch_size=8, max_epochs=80, patience=3, augment=None)
    net, stats, history = fit(train, val, config, progress=False)
    assert "stop" in history[-1] and len(history) < 80  # 60 rows overfit quickly: validation stops improving
    best = min(h["val_loss"] for h in history)
    assert net.loss(stats.inputs(val.features), stats.outputs(val.targets), val.mask) == pytest.approx(best, rel=1e-5)


def test_rust_forward_equals_numpy_forward():
    """The model file folds the standardisation into the layers; the Rust pass must reproduce NumPy's."""
    x, y, mask = small_problem(n=2 * 32 * 4, m=96, rows=200)
    data = as_dataset(x, y, mask)
    stats = Standardisation.of(data)
    net = Network.initialised([x.shape[1], 128, 128, 128, 96], np.random.default_rng(3))
    model = to_model(
        net, stats, Dataset(x, y, mask, [0, 1], sf.K4ABT_32, np.asarray(sf.K4ABT_32.reference_bone_lengths_mm)), "{}"
    )
    ours = net.forward(stats.inputs(x)) * stats.output_std + stats.output_mean
    rust = model.forward(x)
    scale = np.abs(ours).max()
    assert np.abs(rust - ours).max() <= 1e-5 * scale


def views_level_mean_reference(features: np.ndarray, level_weights, joints: int) -> np.ndarray:
    """NumPy reference of the residual offset: per joint, the views' positions weighted by level."""
    v = features.reshape(len(features), -1, joints, 4)
    w = np.asarray(level_weights, np.float64)[v[..., 3].astype(int)]
    total = w.sum(axis=1)
    mean = (v[..., :3] * w[..., None]).sum(axis=1) / np.where(total > 0, total, 1.0)[..., None]
    return mean.reshape(len(features), -1)


def test_views_level_mean_matches_numpy_on_real_features():
    session = sf.sim.simulate("paper3", "arms", seconds=3, seed=4)
    feats = sf.mlp_features(session.rig, session.positions, session.confidence)
    weights = [0.0, 0.05, 1.0, 1.0]
    ours = sf._core.views_level_mean(feats, weights, 32)
    np.testing.assert_allclose(ours, views_level_mean_reference(feats, weights, 32), rtol=1e-5, atol=1e-3)
    with pytest.raises(sf.ShapeError, match="expected shape"):
        sf._core.views_level_mean(feats[:, :100], weights, 32)
    with pytest.raises(sf.InputValueError, match="NONE"):
        sf._core.views_level_mean(feats, [1.0, 1.0, 1.0, 1.0], 32)


def views_robust_reference(features: np.ndarray, level_weights, joints: int, tau: float = 100.0, iterations: int = 4) -> np.ndarray:
    """NumPy reference of the robust offset (the ``robust`` fuser on the views): Weiszfeld geometric
    median from the level-weighted mean, then views beyond ``tau`` mm down-weighted by (tau/d)²; a
    joint no view reports MEDIUM or better (only guesses) stays at the level-weighted mean."""
    v = features.reshape(len(features), -1, joints, 4).astype(np.float64)
    p, level = v[..., :3], v[..., 3].astype(int)
    w = np.asarray(level_weights, np.float64)[level] * (level > 0)
    seen = w.sum(axis=1) > 0
    weighted = lambda weights: (p * weights[..., None]).sum(axis=1) / np.where(weights.sum(axis=1) > 0, weights.sum(axis=1), 1.0)[..., None]  # noqa: E731
    consensus = weighted(w)
    for _ in range(iterations):
        consensus = weighted(w / np.maximum(np.linalg.norm(p - consensus[:, None], axis=-1), 1e-3))
    d = np.linalg.norm(p - consensus[:, None], axis=-1)
    fused = weighted(np.where(d <= tau, w, w * (tau / np.maximum(d, 1e-9)) ** 2))
    observed = ((level >= 2) & (w > 0)).any(axis=1)
    fused = np.where(observed[..., None], fused, weighted(w))
    return np.where(seen[..., None], fused, 0.0).reshape(len(features), -1)


def test_views_robust_matches_numpy_on_real_features():
    session = sf.sim.simulate("paper3", "reach", seconds=3, seed=4)
    feats = sf.mlp_features(session.rig, session.positions, session.confidence)
    weights = [0.0, 0.25, 0.6, 1.0]
    ours = sf._core.views_offset(feats, 32, "views_robust_v1", weights, inlier_distance_mm=100.0, iterations=4)
    np.testing.assert_allclose(ours, views_robust_reference(feats, weights, 32), rtol=1e-4, atol=1e-2)
    # It differs from the level mean where views disagree, and is not dragged by far views.
    mean = sf._core.views_level_mean(feats, weights, 32)
    assert np.abs(ours - mean).max() > 5.0
    with pytest.raises(sf.InputValueError, match="inlier distance"):
        sf._core.views_offset(feats, 32, "views_robust_v1", weights, inlier_distance_mm=0.0)
    with pytest.raises(sf.InputValueError, match="only \"views_robust_v1\" and \"world_robust_v1\" offsets take them"):
        sf._core.views_offset(feats, 32, "views_level_mean_v1", weights, iterations=3)
    with pytest.raises(sf.InputValueError, match=r'output offset of \["none", "views_level_mean_v1", "views_robust_v1", "world_level_mean_v1", "world_robust_v1"\], got "median"'):
        sf._core.views_offset(feats, 32, "median", weights)


def world_offset(session, name, level_weights, **settings) -> np.ndarray:
    """The Rust world offset ``name`` of a session's frames."""
    return sf._core.world_offset(session.rig, session.positions, session.confidence, name, level_weights, **settings)


def world_level_mean_reference(session, level_weights) -> np.ndarray:
    """NumPy reference of the world offset, for a session without mirrored views: per joint the
    world views weighted by level; a joint no view reports at the plain mean of the views that track
    a body; then normalised (paper Eq. 2-3)."""
    w_fc = np.asarray(session.rig.world_from_camera, np.float64)
    world = np.einsum("kab,tkjb->tkja", w_fc[:, :3, :3], session.positions.astype(np.float64)) + w_fc[None, :, None, :3, 3]
    w = np.asarray(level_weights, np.float64)[session.confidence]
    total = w.sum(axis=1)
    mean = (world * w[..., None]).sum(axis=1) / np.where(total > 0, total, 1.0)[..., None]
    tracked = (session.confidence > 0).any(axis=2)[..., None, None]  # [T, K, 1, 1]
    fallback = (world * tracked).sum(axis=1) / np.maximum(tracked.sum(axis=1), 1)
    fused = np.where((total > 0)[..., None], mean, fallback)
    ref = np.asarray(sf.K4ABT_32.reference_bone_lengths_mm, np.float64)
    return normalize_reference(fused, ref, np.asarray(sf.K4ABT_32.parents)).reshape(len(fused), -1)


def test_world_level_mean_matches_numpy_and_is_the_fusers_own():
    """The world offset is the views' world level mean, normalised (NumPy golden on a rig whose
    cameras both face the person, so no view is mirrored), and the `confidence` fuser's own
    normalised output with its weights: the code live fusion runs."""
    session = sf.sim.simulate("dual_real", "squat", seconds=3, seed=2)
    assert (session.confidence == 0).any() and (session.confidence == 1).any()
    weights = [0.0, 0.05, 1.0, 1.0]
    ours = world_offset(session, "world_level_mean_v1", weights)
    np.testing.assert_allclose(ours, world_level_mean_reference(session, weights), rtol=0, atol=0.05)
    fuser_weights = [0.0, 0.25, 0.6, 1.0]
    _, _, normalized = sf.Fuser(session.rig, "confidence", hand_prior=False, memory=False).fuse_batch(session.positions, session.confidence, with_confidence=True)
    fused = world_offset(session, "world_level_mean_v1", fuser_weights)
    np.testing.assert_array_equal(fused, normalized.reshape(len(fused), -1))
    with pytest.raises(sf.InputValueError, match="NONE's 0"):
        world_offset(session, "world_level_mean_v1", [1.0, 1.0, 1.0, 1.0])
    with pytest.raises(sf.ShapeError):
        sf._core.world_offset(session.rig, session.positions[:, :1], session.confidence, "world_level_mean_v1", weights)
    with pytest.raises(sf.InputValueError, match="read from the features: views_offset"):
        world_offset(session, "views_level_mean_v1", weights)


def test_world_robust_is_the_robust_fusers_own():
    """The ``world_robust_v1`` offset is the `robust` fuser's normalised output with the same
    settings (default and other ones), and differs from the level mean where views disagree."""
    session = sf.sim.simulate("paper3", "reach", seconds=3, seed=4)
    weights = [0.0, 0.25, 0.6, 1.0]
    for inlier, iterations in ((50.0, 4), (30.0, 7)):
        _, _, normalized = sf.Fuser(
            session.rig, "robust", weights=weights, inlier_distance_mm=inlier, iterations=iterations, hand_prior=False, memory=False
        ).fuse_batch(session.positions, session.confidence, with_confidence=True)
        ours = world_offset(session, "world_robust_v1", weights, inlier_distance_mm=inlier, iterations=iterations)
        np.testing.assert_array_equal(ours, normalized.reshape(len(ours), -1))
    assert np.nanmax(np.abs(ours - world_offset(session, "world_level_mean_v1", weights))) > 5.0
    with pytest.raises(sf.InputValueError, match="iterations"):
        world_offset(session, "world_robust_v1", weights, iterations=0)
    with pytest.raises(sf.InputValueError, match="iterations: expected 1 to 100"):
        sf.Fuser(session.rig, "robust", iterations=101)


@pytest.mark.parametrize(
    "offset",
    [
        {"output_offset": "world_level_mean_v1", "level_weights": [0.0, 0.05, 1.0, 1.0]},
        {"output_offset": "world_robust_v1", "level_weights": [0.0, 0.25, 0.6, 1.0], "inlier_distance_mm": 50.0, "iterations": 4},
    ],
)
def test_world_offset_model_adds_the_offset_it_is_given(offset):
    """A model with a world offset: Rust forward = NumPy network + the world offset handed to it,
    and the fuser computes that offset itself; without it the model refuses, and the features-only
    offset function refuses the name."""
    session = sf.sim.simulate("paper3", "walk", seconds=2, seed=6)
    x = sf.mlp_features(session.rig, session.positions, session.confidence)
    name, weights = offset["output_offset"], offset["level_weights"]
    settings = {k: v for k, v in offset.items() if k not in ("output_offset", "level_weights")}
    world = world_offset(session, name, weights, **settings)
    y = np.random.default_rng(0).normal(0, 20, (len(x), 96)).astype(np.float32)
    data = Dataset(x, y, np.ones_like(y), list(session.rig.camera_ids), sf.K4ABT_32, np.asarray(sf.K4ABT_32.reference_bone_lengths_mm))
    stats = Standardisation.of(data)
    net = Network.initialised([x.shape[1], 64, 64, 96], np.random.default_rng(3))
    model = to_model(net, stats, data, "{}", offset=offset)
    assert model.output_offset == name and model.offset_level_weights == pytest.approx(weights)
    assert model.offset_inlier_distance_mm == settings.get("inlier_distance_mm")
    ours = net.forward(stats.inputs(x)) * stats.output_std + stats.output_mean + world
    rust = model.forward(x, offset=world)
    assert np.abs(rust - ours).max() <= 1e-5 * np.abs(ours).max() + 1e-2
    _, _, normalized = sf.Fuser(session.rig, model, hand_prior=False, memory=False).fuse_batch(session.positions, session.confidence, with_confidence=True)
    np.testing.assert_allclose(normalized.reshape(len(x), -1), rust, rtol=0, atol=1e-2)
    alone = model.offset_only()
    _, _, normalized = sf.Fuser(session.rig, alone, hand_prior=False, memory=False).fuse_batch(session.positions, session.confidence, with_confidence=True)
    np.testing.assert_allclose(normalized.reshape(len(x), -1), world, rtol=0, atol=1e-3)
    with pytest.raises(sf.InputValueError, match="pass offset=world_offset"):
        model.forward(x)
    with pytest.raises(sf.ShapeError, match="offset: expected shape"):
        model.forward(x, offset=world[:3])
    with pytest.raises(sf.InputValueError, match="read from the features"):
        to_model(net, stats, data, "{}", offset={"output_offset": "views_level_mean_v1", "level_weights": weights}).forward(x, offset=world)
    with pytest.raises(sf.InputValueError, match="fused from the world views"):
        sf._core.views_offset(x, 32, name, weights, **settings)
    # Saved and loaded, it is the same model.
    path = __import__("tempfile").mkdtemp() + "/world.safetensors"
    model.save(path)
    loaded = sf.FusionModel.load(path)
    assert loaded.output_offset == name and loaded.offset_inlier_distance_mm == settings.get("inlier_distance_mm")
    np.testing.assert_array_equal(loaded.forward(x, offset=world), rust)
    np.testing.assert_array_equal(sf.FusionModel.load(path).forward(x, offset=world), rust)


@pytest.mark.parametrize(
    "offset, reference",
    [
        ({"output_offset": "views_level_mean_v1", "level_weights": [0.0, 0.05, 1.0, 1.0]}, views_level_mean_reference),
        ({"output_offset": "views_robust_v1", "level_weights": [0.0, 0.25, 0.6, 1.0], "inlier_distance_mm": 100.0, "iterations": 4}, views_robust_reference),
    ],
)
def test_residual_model_adds_its_offset_to_the_numpy_network(offset, reference):
    """A residual model's Rust forward = NumPy network + the views' offset, within 1e-5 relative."""
    session = sf.sim.simulate("paper3", "walk", seconds=2, seed=6)
    x = sf.mlp_features(session.rig, session.positions, session.confidence)
    y = np.random.default_rng(0).normal(0, 20, (len(x), 96)).astype(np.float32)
    data = Dataset(x, y, np.ones_like(y), list(session.rig.camera_ids), sf.K4ABT_32, np.asarray(sf.K4ABT_32.reference_bone_lengths_mm))
    stats = Standardisation.of(data)
    net = Network.initialised([x.shape[1], 64, 64, 96], np.random.default_rng(3))
    model = to_model(net, stats, data, "{}", offset=offset)
    assert model.output_offset == offset["output_offset"] and model.offset_level_weights == pytest.approx(offset["level_weights"])
    assert model.offset_inlier_distance_mm == offset.get("inlier_distance_mm") and model.offset_iterations == offset.get("iterations")
    ours = net.forward(stats.inputs(x)) * stats.output_std + stats.output_mean + reference(x, offset["level_weights"], 32)
    rust = model.forward(x)
    assert np.abs(rust - ours).max() <= 1e-5 * np.abs(ours).max() + 1e-2
    # The fuser runs the same model: the normalised output it rebuilds from (before the hand prior) is the same numbers.
    _, _, normalized = sf.Fuser(session.rig, model, hand_prior=False, memory=False).fuse_batch(session.positions, session.confidence, with_confidence=True)
    np.testing.assert_allclose(normalized.reshape(len(x), -1), rust, rtol=0, atol=1e-2)
    # With a trust region every joint's correction is shortened to at most 5 mm, direction kept.
    limited = to_model(net, stats, data, "{}", offset=offset, max_correction_mm=5.0)
    correction = (net.forward(stats.inputs(x)) * stats.output_std + stats.output_mean).reshape(len(x), 32, 3)
    length = np.linalg.norm(correction, axis=-1, keepdims=True)
    shortened = correction * np.minimum(1.0, 5.0 / np.maximum(length, 1e-9))
    expected = shortened.reshape(len(x), -1) + reference(x, offset["level_weights"], 32)
    assert limited.max_correction_mm == 5.0 and length.max() > 5.0
    np.testing.assert_allclose(limited.forward(x), expected, rtol=0, atol=2e-2)
    direct = to_model(net, stats, data, "{}")
    assert direct.output_offset == "none" and direct.offset_level_weights is None and direct.offset_iterations is None
    assert direct.max_correction_mm is None
    with pytest.raises(sf.SkelfuseError, match="max_correction_mm"):
        to_model(net, stats, data, "{}", max_correction_mm=5.0)  # a direct model has nothing to limit
    with pytest.raises(sf.InputValueError, match="max_correction_mm"):
        TrainConfig(max_correction_mm=-1.0).validate()
    with pytest.raises(sf.InputValueError, match="offset_level_weights"):
        TrainConfig(offset_level_weights=(0.5, 1.0, 1.0, 1.0)).validate()
    with pytest.raises(sf.InputValueError, match="offset: expected one of"):
        TrainConfig(offset="median").validate()


def test_residual_training_learns_the_correction_and_round_trips(tmp_path):
    session = sf.sim.simulate("paper3", "arms", seconds=4, seed=5)
    world = sf.training.train([session], target="truth", hidden=(16, 16, 16), seed=0, progress=False, max_epochs=2)
    assert world.output_offset == "world_robust_v1"  # the default
    assert world.offset_level_weights == pytest.approx([0.0, 0.25, 0.6, 1.0]) and world.offset_iterations == 4
    assert world.offset_inlier_distance_mm == 50.0 and world.max_correction_mm == 5.0  # the default trust region
    world_mean = sf.training.train([session], target="truth", hidden=(16, 16, 16), seed=0, progress=False, max_epochs=2, offset="world_level_mean")
    assert world_mean.output_offset == "world_level_mean_v1" and world_mean.offset_iterations is None
    assert world_mean.offset_level_weights == pytest.approx([0.0, 0.05, 1.0, 1.0])
    level_mean = sf.training.train([session], target="truth", hidden=(16, 16, 16), seed=0, progress=False, max_epochs=2, offset="level_mean")
    assert level_mean.output_offset == "views_level_mean_v1" and level_mean.max_correction_mm == 5.0
    model = sf.training.train([session], target="truth", hidden=(16, 16, 16), seed=0, progress=False, max_epochs=2, offset="robust")
    assert model.output_offset == "views_robust_v1" and model.offset_iterations == 4
    assert model.offset_level_weights == pytest.approx([0.0, 0.25, 0.6, 1.0]) and model.offset_inlier_distance_mm == 50.0
    direct = sf.training.train([session], target="truth", hidden=(16, 16, 16), seed=0, progress=False, max_epochs=2, residual=False)
    assert direct.output_offset == "none" and json.loads(direct.training)["config"]["residual"] is False
    for m in (model, level_mean, world, world_mean):
        path = tmp_path / f"{m.output_offset}.safetensors"
        m.save(path)
        loaded = sf.FusionModel.load(path)
        assert loaded.output_offset == m.output_offset and loaded.offset_level_weights == m.offset_level_weights
        assert loaded.offset_inlier_distance_mm == m.offset_inlier_distance_mm and loaded.offset_iterations == m.offset_iterations
        assert loaded.max_correction_mm == m.max_correction_mm
        fused = [sf.Fuser(session.rig, f).fuse_batch(session.positions, session.confidence) for f in (loaded, m)]
        np.testing.assert_array_equal(*fused)


def test_model_file_round_trip_keeps_weights_and_history(tmp_path):
    session = sf.sim.simulate("paper3", "arms", seconds=4, seed=5)
    model = sf.training.train([session], target="truth", hidden=(16, 16, 16), seed=0, progress=False, max_epochs=2)
    path = tmp_path / "m.safetensors"
    model.save(path)
    loaded = sf.FusionModel.load(path)
    assert loaded.hidden == [16, 16, 16] and loaded.camera_ids == list(session.rig.camera_ids)
    record = json.loads(loaded.training)
    assert record["target"] == "truth" and len(record["history"]) == 2 and record["config"]["optimizer"] == "adam"
    feats = sf.mlp_features(session.rig, session.positions, session.confidence)
    world = world_offset(session, model.output_offset, model.offset_level_weights, inlier_distance_mm=model.offset_inlier_distance_mm, iterations=model.offset_iterations)
    np.testing.assert_allclose(loaded.forward(feats, offset=world), model.forward(feats, offset=world), rtol=0, atol=1e-4)
    fused = sf.Fuser(session.rig, loaded).fuse_batch(session.positions, session.confidence)
    assert fused.shape == (session.num_frames, 32, 3)


def test_short_training_learns_to_fuse_unseen_frames():
    """A short real training run (2 k frames, 20 epochs): the network must fuse a new walk far better
    than the fusers without the mirrored-view fix and near the fixed ones (the goals need 100 k
    frames; see benches/bench_training.py --goals)."""
    train = [sf.sim.simulate("paper3", m, seconds=30, seed=20 + i) for i, m in enumerate(["walk", "turn", "arms"])]
    model = sf.training.train(train, target="truth", seed=0, progress=False, max_epochs=20, batch_size=32, patience=20)
    test = sf.sim.simulate("paper3", "walk", seconds=10, seed=77)
    methods = sf.evaluation.evaluate(model, test, cameras=False)["methods"]
    assert methods["mlp"]["mpjpe_mm"] < 0.6 * methods["confidence, no mirror fix"]["mpjpe_mm"]
    assert methods["mlp"]["mpjpe_mm"] < 2.5 * methods["confidence"]["mpjpe_mm"]


def test_sklearn_mlp_is_not_much_better_than_ours():
    """Golden reference: scikit-learn's MLPRegressor, same architecture (logistic, 3 hidden layers), same
    data and standardisation, Adam; its validation loss must not beat ours by more than 10 %."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.neural_network import MLPRegressor

    x, y, _ = small_problem(n=32, m=8, rows=1500, seed=4)
    mask = np.ones_like(y)
    train, val = as_dataset(x[:1200], y[:1200], mask[:1200]), as_dataset(x[1200:], y[1200:], mask[1200:])
    config = TrainConfig(
        hidden=(32, 32, 32), optimizer="adam", lr=1e-3, batch_size=64, max_epochs=60, patience=60, augment=None
    )
    net, stats, history = fit(train, val, config, progress=False)
    ours = min(h["val_loss"] for h in history)
    ref = MLPRegressor(
        hidden_layer_sizes=(32, 32, 32),
        activation="logistic",
        solver="adam",
        learning_rate_init=1e-3,
        batch_size=64,
        max_iter=60,
        alpha=0.0,
        random_state=0,
        early_stopping=False,
        n_iter_no_change=60,
        tol=0,
    )
    with pytest.warns(ConvergenceWarning):
        ref.fit(stats.inputs(train.features), stats.outputs(train.targets))
    # Our loss is Eq. 10's per-point squared error: 3 × the per-coordinate MSE scikit-learn minimises.
    theirs = POINT_DIM * float(((ref.predict(stats.inputs(val.features)) - stats.outputs(val.targets)) ** 2).mean())
    assert theirs >= 0.9 * ours, f"scikit-learn {theirs:.4f} vs ours {ours:.4f}"


def test_bad_options_are_refused():
    with pytest.raises(sf.InputValueError, match="optimizer"):
        make_optimizer("rmsprop", 0.01)
    with pytest.raises(sf.InputValueError, match="lr"):
        make_optimizer("sgd", -1.0)
    with pytest.raises(sf.InputValueError, match="hidden"):
        TrainConfig(hidden=()).validate()
    with pytest.raises(sf.InputValueError, match="val_fraction"):
        TrainConfig(val_fraction=1.5).validate()
    session = sf.sim.simulate("paper3", "idle", seconds=2, seed=0)
    with pytest.raises(sf.InputValueError, match="target"):
        sf.training.train([session], target="median", progress=False)
    session.truth = None
    with pytest.raises(sf.InputValueError, match="no truth"):
        sf.training.train([session], target="truth", progress=False)


@settings(max_examples=15, deadline=None)
@given(st.integers(1, 6), st.integers(1, 5), st.integers(0, 1000))
def test_optimisers_step_downhill_on_a_quadratic(rows, cols, seed):
    rng = np.random.default_rng(seed)
    target = rng.normal(size=(rows, cols)).astype(np.float32)
    for opt in (Sgd(0.1), Sgd(0.05, momentum=0.9), Adam(0.05)):
        p = np.zeros((rows, cols), np.float32)
        start = float(((p - target) ** 2).sum())
        for _ in range(30):
            opt.step([p], [2 * (p - target)])
        assert float(((p - target) ** 2).sum()) < start


def test_train_help_shows_the_defaults(capsys):
    from skelfuse.cli import main

    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for shown in ["--batch-size BATCH_SIZE mini-batch size (default: 256)", "(default: paper3)", "(default: 100)", "(default: 8)"]:
        assert shown in text, shown


def body_from_world_reference(features: np.ndarray, topology) -> np.ndarray:
    """NumPy reference of the body frame (skelfuse_core::body_frame): up towards the level-weighted
    midline joints, left along the level-weighted left − right of the pairs hanging from the midline."""
    twins = np.asarray(topology.twins)
    parents = np.asarray(topology.parents)
    joints = len(twins)
    midline = twins == np.arange(joints)
    up_joints = np.flatnonzero(midline & (parents >= 0))
    from_midline = lambda j: parents[j] >= 0 and midline[parents[j]]  # noqa: E731
    left = [j for j in range(joints) if twins[j] != j and "left" in topology.names[j].lower() and from_midline(j) and from_midline(twins[j])]
    v = features.reshape(len(features), -1, joints, 4).astype(np.float64)
    up = (v[:, :, up_joints, :3] * v[:, :, up_joints, 3:]).sum(axis=(1, 2))
    weight = np.minimum(v[:, :, left, 3], v[:, :, twins[left], 3])[..., None]
    lateral = (weight * (v[:, :, left, :3] - v[:, :, twins[left], :3])).sum(axis=(1, 2))
    z = up / np.linalg.norm(up, axis=1, keepdims=True)
    x = lateral - (lateral * z).sum(axis=1, keepdims=True) * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return np.stack([x, np.cross(z, x), z], axis=1)


def test_body_frame_is_numpys_and_turns_with_the_world():
    """_core.body_from_world against its NumPy definition on real features, and a geometry-free
    model's output on a turned world is its output turned."""
    session = sf.sim.simulate("paper3", "arms", seconds=2, seed=4)
    features = sf._core.mlp_features(session.rig, session.positions, session.confidence)
    rotations = sf._core.body_from_world(features)
    np.testing.assert_allclose(rotations, body_from_world_reference(features, sf.K4ABT_32), atol=2e-5)
    np.testing.assert_allclose(np.einsum("nab,ncb->nac", rotations, rotations), np.broadcast_to(np.eye(3), rotations.shape), atol=1e-5)
    # Its offset read off the features (views_robust_v1), so forward() needs nothing else.
    model = sf.training.train([session], target="truth", hidden=(16,), seed=0, progress=False, max_epochs=1, offset="robust")
    assert model.geometry_free and model.input_frame == "body_v1"
    turn = np.linalg.qr(np.random.default_rng(5).normal(size=(3, 3)))[0]
    turn *= np.sign(np.linalg.det(turn))
    v = features.reshape(len(features), -1, 32, 4).copy()
    v[..., :3] = v[..., :3] @ turn.T
    turned = model.forward(np.ascontiguousarray(v.reshape(features.shape), np.float32)).reshape(-1, 32, 3)
    expected = model.forward(features).reshape(-1, 32, 3) @ turn.T
    np.testing.assert_allclose(turned, expected, atol=0.05)
    with pytest.raises(sf.ShapeError, match=r"features: expected shape \(B, K\*128\) for 32 joints of k4abt_32, got \[5, 100\]"):
        sf._core.body_from_world(np.zeros((5, 100), np.float32))


def test_one_geometry_free_model_from_rigs_of_other_camera_ids():
    """Sessions of two rigs with different camera ids train one geometry-free model, which a third
    rig takes; a world-frame model refuses sessions of different ids, and a bad frame is named."""
    a = sf.sim.simulate("paper3", "arms", seconds=2, seed=1)
    b = sf.sim.simulate(sf.sim.make_rig("ring:3", radius_mm=3500.0, tilt_down_deg=20.0), "walk", seconds=2, seed=2)
    b.rig = sf.Rig(b.rig.world_from_camera, camera_ids=[7, 8, 9])
    model = sf.training.train([a, b], target="truth", hidden=(16,), seed=0, progress=False, max_epochs=1)
    assert model.geometry_free and model.distinct_trained_rigs == 2
    third = sf.sim.simulate("ring:3", "reach", seconds=1, seed=3)
    third.rig = sf.Rig(np.einsum("ab,kbc->kac", np.diag([1.0, -1.0, -1.0, 1.0]), third.rig.world_from_camera), camera_ids=[4, 5, 6])
    fused = sf.Fuser(third.rig, model).fuse_batch(third.positions, third.confidence)
    assert np.nanmean(np.linalg.norm(fused - np.einsum("ab,tjb->tja", np.diag([1.0, -1.0, -1.0]), third.truth), axis=-1)) < 100
    with pytest.raises(sf.InputValueError, match="train one model per rig"):
        sf.training.train([a, b], target="truth", hidden=(16,), progress=False, max_epochs=1, input_frame="world")
    with pytest.raises(sf.InputValueError, match=r"input_frame: expected one of \('world', 'body_v1'\)"):
        sf.training.train([a], target="truth", progress=False, input_frame="camera")
