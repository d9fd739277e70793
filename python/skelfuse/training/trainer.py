"""Train the BP fusion network (paper §II-C) in NumPy and write the model the Rust core loads.

``train(sessions, target="truth", hidden=(128, 128, 128), seed=0, ...)`` → :class:`skelfuse.FusionModel`.
The network is the paper's: sigmoid hidden layers, a linear output, masked MSE (Eq. 10) on the
standardised targets, back-propagation. By default it is *residual*: it learns a correction to the
``robust`` fusion of the world views, normalised (``world_robust_v1``; with
``offset="world_level_mean"`` their confidence-level mean, ``world_level_mean_v1``; with
``offset="level_mean"`` or ``"robust"`` the same fusions of its normalised input views,
``views_level_mean_v1`` and ``views_robust_v1``; computed by the Rust core, which adds it back at
fusion time), because a network that outputs the skeleton outright learns a pose
prior and is far off on motions it was not trained on (docs/learning.md); ``residual=False`` is
the paper's direct network; a held-out validation block per session; training stops
at ``max_epochs``, when the training loss reaches ``converge_loss``, or when the validation loss
has not improved for ``patience`` epochs (the best epoch's weights are kept). The training
history (per epoch: train/validation loss, validation RMSE in mm, seconds) is stored in the model
file's ``training`` JSON.
"""

from __future__ import annotations

import contextlib
import json
import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from .. import _core
from ..errors import InputValueError
from .augment import OcclusionAugment
from .datasets import TARGETS, Dataset, from_session, split_session
from .network import Network, make_optimizer
from .repose import PoseAugment

#: Occluded copies per frame for ``target="consensus"`` (see :func:`train`).
CONSENSUS_COPIES = 10
#: Standard deviations below this (a constant feature, e.g. the root, always 0) are set to 1.
MIN_STD = 1e-6


@dataclass
class TrainConfig:
    """Everything that decides a training run; stored in the model file."""

    #: Hidden layer widths (the paper's Table I: three hidden layers).
    hidden: tuple[int, ...] = (128, 128, 128)
    #: Learn a correction to a hand-made fusion of the views (True; which one: ``offset``) or the
    #: skeleton itself (False, the paper's network).
    residual: bool = True
    #: What a residual network corrects, fused as the hand-made fusers fuse (the world views, then
    #: normalised): ``"world_robust"`` (the default: the ``robust`` fuser, ~1–3 µs per frame for 3
    #: cameras) or ``"world_level_mean"`` (the confidence-level mean, ~0.3 µs); or a fusion of the
    #: normalised views: ``"level_mean"`` (~0.1 µs) or ``"robust"`` (~3 µs). The world ``robust``
    #: measured best on new motion (docs/learning.md).
    offset: str = "world_robust"
    #: The offset's weight per confidence level (NONE, LOW, MEDIUM, HIGH); None = the offset's own:
    #: the ``robust`` fuser's 0, 0.25, 0.6, 1 for either robust offset, or for either level mean 0,
    #: 0.05, 1, 1 (a LOW joint is a guess and counts only where nothing better sees it; measured
    #: better than 0, 0.25, 0.6, 1 there).
    offset_level_weights: tuple[float, ...] | None = None
    #: A robust offset's inlier distance (mm: world for ``world_robust``, normalised space for
    #: ``robust``) and Weiszfeld iterations (the ``robust`` fuser's defaults).
    offset_inlier_distance_mm: float = 50.0
    offset_iterations: int = 4
    #: A residual network's trust region (mm, normalised space): at fusion time its correction moves
    #: a joint at most this far from the offset (longer ones are shortened, direction kept); None =
    #: no limit. 5 mm kept all of its gain on the simulated motions and most of the offset's accuracy
    #: on real motion capture, where larger corrections cost (docs/learning.md). Training itself is
    #: unlimited.
    max_correction_mm: float | None = 5.0
    #: ``"adam"`` (default: reaches the paper's validation error within a minute on 100k frames)
    #: or ``"sgd"`` (the paper's plain SGD; use ``lr=0.01``, it needs many more epochs).
    optimizer: str = "adam"
    #: Learning rate (0.01 is the paper's for SGD; 1e-3 is Adam's usual).
    lr: float = 1e-3
    #: Momentum for SGD (0 = the paper's plain SGD).
    momentum: float = 0.0
    #: Mini-batch size (rows per gradient step).
    batch_size: int = 256
    #: L2 weight decay on the weights (not the biases), added to the gradient.
    weight_decay: float = 0.0
    #: Upper limit on epochs (100 k frames: ~1.4 s per epoch here).
    max_epochs: int = 100
    #: Stop when the validation loss has not improved by ``min_delta`` (relative) for this many epochs.
    patience: int = 8
    min_delta: float = 1e-3
    #: Stop when the training loss (standardised MSE) falls below this.
    converge_loss: float = 0.0
    #: Share of each session's frames held out (the last block) for validation.
    val_fraction: float = 0.2
    #: Occlusion augmentation of the inputs (None = none) and how many occluded copies per frame.
    augment: OcclusionAugment | None = field(default_factory=OcclusionAugment)
    augment_copies: int = 1
    #: Pose augmentation of the occluded copies (sessions with truth only; None = none): limbs turned
    #: in the truth and every view alike, so the network learns to fuse rather than to recall poses.
    repose: PoseAugment | None = field(default_factory=PoseAugment)
    seed: int = 0
    #: The orientation the network sees the views in: ``"body_v1"`` (each frame turned into the
    #: body's own frame, the views in random order while training — a geometry-free model that
    #: serves any rig of as many cameras, ``skelfuse_core::body_frame``) or ``"world"`` (the rig's
    #: world: the model serves its training rigs only). None (the default) = ``"body_v1"`` for a
    #: residual network (in simulation as accurate as the world-frame one, within 0.1 mm on
    #: held-out motions and motion capture; on real rigs it transfers) and ``"world"`` for the
    #: direct one, which in the body frame measured far worse on the real masked completion (2.15×
    #: trusting LOW against 0.51×: it must rebuild the whole skeleton through a frame the hidden
    #: and guessed joints tilt). docs/learning.md.
    input_frame: str | None = None
    #: BLAS threads while training: 1, because these small matrices gain nothing from more and a
    #: busy 2-core machine makes OpenBLAS's threads 5–20× slower (measured in benches/bench_training.py).
    blas_threads: int | None = 1

    def validate(self) -> None:
        if not self.hidden or any(int(h) < 1 for h in self.hidden):
            raise InputValueError(f"hidden: expected one or more layer widths >= 1, got {self.hidden}")
        for name in ("batch_size", "max_epochs", "patience"):
            if int(getattr(self, name)) < 1:
                raise InputValueError(f"{name}: expected an integer >= 1, got {getattr(self, name)}")
        if not 0.0 < self.val_fraction < 1.0:
            raise InputValueError(f"val_fraction: expected a share in (0, 1), got {self.val_fraction}")
        if self.weight_decay < 0 or self.momentum < 0 or self.augment_copies < 0:
            raise InputValueError("weight_decay, momentum and augment_copies must be >= 0")
        make_optimizer(self.optimizer, self.lr, self.momentum)
        if self.offset not in OFFSETS:
            raise InputValueError(f"offset: expected one of {sorted(OFFSETS)}, got {self.offset!r}")
        w = tuple(float(v) for v in self.offset_settings_or_default()["level_weights"])
        if len(w) != 4 or w[0] != 0.0 or min(w) < 0 or max(w) <= 0 or not np.all(np.isfinite(w)):
            raise InputValueError(
                f"offset_level_weights: expected 4 weights >= 0 (NONE, LOW, MEDIUM, HIGH) with NONE's 0 "
                f"and some > 0, got {self.offset_level_weights}"
            )
        if not (np.isfinite(self.offset_inlier_distance_mm) and self.offset_inlier_distance_mm > 0):
            raise InputValueError(f"offset_inlier_distance_mm: expected a distance > 0, got {self.offset_inlier_distance_mm}")
        if self.max_correction_mm is not None and not (np.isfinite(self.max_correction_mm) and self.max_correction_mm > 0):
            raise InputValueError(f"max_correction_mm: expected a limit > 0 mm or None, got {self.max_correction_mm}")
        if self.input_frame is not None and self.input_frame not in INPUT_FRAMES:
            raise InputValueError(f"input_frame: expected one of {INPUT_FRAMES} (or None: the default), got {self.input_frame!r}")
        if not 1 <= int(self.offset_iterations) <= 100:
            raise InputValueError(f"offset_iterations: expected 1 to 100, got {self.offset_iterations}")

    def frame(self) -> str:
        """The input frame this run trains in (see ``input_frame``)."""
        return self.input_frame or ("body_v1" if self.residual else "world")

    def offset_settings_or_default(self) -> dict:
        """The residual offset as the Rust core takes it (``views_offset``, ``FusionModel.from_arrays``)."""
        name, default_weights = OFFSETS[self.offset]
        settings = {
            "output_offset": name,
            "level_weights": [float(v) for v in (self.offset_level_weights or default_weights)],
        }
        if name in ROBUST_OFFSETS:
            settings.update(inlier_distance_mm=float(self.offset_inlier_distance_mm), iterations=int(self.offset_iterations))
        return settings

    def limit_or_none(self) -> float | None:
        """The trust region a residual model is written with (None for a direct one)."""
        return None if not self.residual or self.max_correction_mm is None else float(self.max_correction_mm)

    def offset_settings(self) -> dict | None:
        """:meth:`offset_settings_or_default` for a residual network, None for a direct one."""
        return self.offset_settings_or_default() if self.residual else None


#: ``TrainConfig.input_frame``: the world's orientation, or the body's (geometry-free).
INPUT_FRAMES = ("world", "body_v1")

#: ``TrainConfig.offset`` → (the model file's ``output_offset``, its default level weights).
OFFSETS = {
    "world_robust": ("world_robust_v1", (0.0, 0.25, 0.6, 1.0)),
    "world_level_mean": ("world_level_mean_v1", (0.0, 0.05, 1.0, 1.0)),
    "robust": ("views_robust_v1", (0.0, 0.25, 0.6, 1.0)),
    "level_mean": ("views_level_mean_v1", (0.0, 0.05, 1.0, 1.0)),
}
#: The offsets fused from the world views, which the features do not carry (``Dataset.world_offsets``).
WORLD_OFFSETS = ("world_level_mean_v1", "world_robust_v1")
#: The offsets with an inlier distance and iterations.
ROBUST_OFFSETS = ("views_robust_v1", "world_robust_v1")
#: The fusion that places a model's root unless its offset does: ``confidence`` with its weights.
CONFIDENCE_ROOT = {"method": "confidence", "weights": (0.0, 0.25, 0.6, 1.0)}


def root_fusion_of(offset: dict | None) -> dict:
    """The hand-made fusion (``Fuser`` keyword arguments) that places a model's root: its world
    offset's (``offset``: :meth:`TrainConfig.offset_settings`), else ``confidence``'s — as the Rust
    fuser does."""
    if offset is None or offset["output_offset"] not in WORLD_OFFSETS:
        return dict(CONFIDENCE_ROOT)
    weights = tuple(float(w) for w in offset["level_weights"])
    if offset["output_offset"] == "world_level_mean_v1":
        return {"method": "confidence", "weights": weights}
    return {"method": "robust", "weights": weights, "inlier_distance_mm": offset["inlier_distance_mm"], "iterations": offset["iterations"]}


@dataclass
class Standardisation:
    """``input_mean``/``input_std`` float32[n], ``output_mean``/``output_std`` float32[m]."""

    input_mean: np.ndarray
    input_std: np.ndarray
    output_mean: np.ndarray
    output_std: np.ndarray

    @classmethod
    def of(cls, data: Dataset) -> "Standardisation":
        x = data.features.astype(np.float64)
        in_mean, in_std = x.mean(axis=0), x.std(axis=0)
        m = data.mask.astype(np.float64)
        count = np.maximum(m.sum(axis=0), 1.0)
        out_mean = (data.targets * m).sum(axis=0) / count
        out_std = np.sqrt((((data.targets - out_mean) * m) ** 2).sum(axis=0) / count)
        fix = lambda s: np.where(s < MIN_STD, 1.0, s).astype(np.float32)  # noqa: E731
        return cls(in_mean.astype(np.float32), fix(in_std), out_mean.astype(np.float32), fix(out_std))

    def inputs(self, features: np.ndarray) -> np.ndarray:
        return ((features - self.input_mean) / self.input_std).astype(np.float32)

    def outputs(self, targets: np.ndarray) -> np.ndarray:
        return ((targets - self.output_mean) / self.output_std).astype(np.float32)


def train(
    sessions,
    target: str = "truth",
    hidden=(128, 128, 128),
    seed: int = 0,
    *,
    progress: bool = True,
    reference_bone_lengths_mm=None,
    **options,
) -> "_core.FusionModel":
    """Train the fusion network on ``sessions`` (simulated or recorded; each with its rig) → :class:`~skelfuse.FusionModel`.

    target: ``"truth"`` | ``"mean"`` | ``"consensus"`` (see :mod:`.datasets`). ``options`` are the
    fields of :class:`TrainConfig` (``optimizer``, ``lr``, ``batch_size``, ``weight_decay``,
    ``max_epochs``, ``patience``, ``val_fraction``, ``augment``, ``augment_copies``,
    ``input_frame``, ...). With ``input_frame="world"`` the model serves the rigs of its sessions
    only (a Fuser refuses another); with ``"body_v1"`` (the default for a residual network) it is
    geometry-free and serves any rig of as many cameras, so sessions of several rigs (any camera
    ids) train one model for all of them and for rigs none of them is.
    """
    if target == "consensus":
        # Self-supervised on real recordings there is little data and no truth to re-pose: hide one
        # joint per frame in one view (predicted LOW in another) in many copies, so the network learns
        # to rebuild a lost joint from the rest of that view. Measured on the real dual recording.
        options.setdefault("augment", OcclusionAugment(pair_prob=1.0))
        options.setdefault("augment_copies", CONSENSUS_COPIES)
        # Residual, as everywhere: the memory across frames places the joints no view observes (the
        # direct network's one gain, rebuilding them from the rest of the view: 0.52 vs 0.84 × LOW
        # without the memory), and a direct network learns the rig: on the other shared rig it was
        # 214–323 mm from the views where they see the joint, the residual one 6–8 mm (robust 2–3).
        # In the body's frame (the residual network's default input_frame), geometry-free: real
        # recordings come from users' own rigs, and a model of their sessions must serve the next
        # rig too (on the two shared real rigs, trained on one and tested on the other: 1.04-1.05x
        # robust's distance from the views, where the world-frame model was refused, rightly).
    config = TrainConfig(hidden=tuple(int(h) for h in hidden), seed=seed, **options)
    config.validate()
    train_set, val_set = build_datasets(sessions, target, config, reference_bone_lengths_mm)
    if config.residual:
        train_set, val_set = residual_of(train_set, config), residual_of(val_set, config)
    if config.frame() == "body_v1":
        order = np.random.default_rng([config.seed, 1])
        train_set, val_set = in_body_frame(train_set, order), in_body_frame(val_set, order)
    with blas_threads(config.blas_threads):
        net, stats, history = fit(train_set, val_set, config, progress=progress)
    record = training_record(config, target, train_set, val_set, history)
    return to_model(
        net, stats, train_set, record, offset=config.offset_settings(), max_correction_mm=config.limit_or_none(), input_frame=config.frame()
    )


def in_body_frame(data: Dataset, rng: np.random.Generator | None = None) -> Dataset:
    """The dataset as a geometry-free network (``input_frame="body_v1"``) sees it: each frame's views
    in a random order (``rng``; None keeps the rig's), then turned into that frame's body frame
    (:func:`skelfuse._core.body_from_world`), and its targets (world orientation, residual or not)
    turned alike. The shuffled order teaches the network no camera's place in the rig."""
    count, n = data.features.shape
    joints = data.topology.num_joints
    cameras = n // (4 * joints)
    x = data.features.reshape(count, cameras, joints, 4)
    if rng is not None and cameras > 1:
        order = np.argsort(rng.random((count, cameras)), axis=1)
        x = np.take_along_axis(x, order[:, :, None, None], axis=1)
    x = np.ascontiguousarray(x.reshape(count, n), np.float32)
    body_from_world = _core.body_from_world(x, data.topology)  # [N, 3, 3]
    x = x.reshape(count, cameras, joints, 4)
    x[..., :3] = np.einsum("nab,nkjb->nkja", body_from_world, x[..., :3])
    y = np.einsum("nab,njb->nja", body_from_world, data.targets.reshape(count, joints, 3)).reshape(count, joints * 3)
    return replace(data, features=x.reshape(count, n), targets=(y * data.mask).astype(np.float32), info=dict(data.info))


def residual_of(data: Dataset, config: TrainConfig) -> Dataset:
    """The dataset with targets minus the residual offset (the Rust core's ``views_offset`` of its
    features, or its ``world_offsets``: what a residual model adds back), masked alike."""
    settings = config.offset_settings_or_default()
    if settings["output_offset"] in WORLD_OFFSETS:
        if data.world_offsets is None:
            raise InputValueError("residual_of: this dataset has no world offsets; build it with build_datasets(..., config)")
        # NaN where no view tracks a body: the Rust core adds only finite offset values.
        offset = np.nan_to_num(data.world_offsets, nan=0.0)
    else:
        offset = views_offset(data.features, data.topology.num_joints, settings)
    # The features and mask are shared, not copied (100k frames of features are 150 MB).
    return replace(data, targets=((data.targets - offset) * data.mask).astype(np.float32), info=dict(data.info))


@contextlib.contextmanager
def blas_threads(count: int | None):
    """Limit BLAS threads (threadpoolctl, when installed) for the duration of a block."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        yield
        return
    if count is None:
        yield
        return
    with threadpool_limits(limits=count, user_api="blas"):
        yield


def build_datasets(
    sessions, target: str, config: TrainConfig, reference_bone_lengths_mm=None
) -> tuple[Dataset, Dataset]:
    """(train, validation) datasets: each session split in time, both halves occluded alike."""
    if target not in TARGETS:
        raise InputValueError(f"target: expected one of {TARGETS}, got {target!r}")
    sessions = [sessions] if hasattr(sessions, "positions") else list(sessions)
    if not sessions:
        raise InputValueError("sessions: expected at least one session")
    rng = np.random.default_rng(config.seed)
    offset = config.offset_settings()
    world_offset = offset if offset is not None and offset["output_offset"] in WORLD_OFFSETS else None
    # The fusion the fuser places the network's skeleton at.
    root_fusion = root_fusion_of(offset)
    train_parts, val_parts = [], []
    for s in sessions:
        a, b = split_session(s, config.val_fraction)
        for part, out in ((a, train_parts), (b, val_parts)):
            out.append(
                from_session(
                    part,
                    target,
                    reference_bone_lengths_mm=reference_bone_lengths_mm,
                    augment=config.augment,
                    copies=config.augment_copies,
                    rng=rng,
                    repose_config=config.repose,
                    world_offset=world_offset,
                    root_fusion=root_fusion,
                )
            )
    # A geometry-free model serves rigs of any camera ids: sessions of several rigs train one.
    same = config.frame() != "body_v1"
    return Dataset.concatenate(train_parts, same_cameras=same), Dataset.concatenate(val_parts, same_cameras=same)


def fit(
    train_set: Dataset, val_set: Dataset, config: TrainConfig, *, progress: bool = True
) -> tuple[Network, Standardisation, list[dict]]:
    """Train a network on standardised data; returns the best epoch's network, the standardisation
    and the history (one dict per epoch)."""
    from tqdm.auto import tqdm

    stats = Standardisation.of(train_set)
    x, y, m = stats.inputs(train_set.features), stats.outputs(train_set.targets), train_set.mask
    xv, yv, mv = stats.inputs(val_set.features), stats.outputs(val_set.targets), val_set.mask
    rng = np.random.default_rng(config.seed)
    net = Network.initialised([x.shape[1], *config.hidden, y.shape[1]], rng)
    opt = make_optimizer(config.optimizer, config.lr, config.momentum)
    best, best_loss, wait, history = net.copy(), np.inf, 0, []
    bar = tqdm(range(config.max_epochs), desc="training", unit="epoch", disable=not progress, leave=False)
    for epoch in bar:
        start = time.perf_counter()
        train_loss = run_epoch(net, opt, x, y, m, config, rng)
        val_loss = net.loss(xv, yv, mv)
        record = {
            "epoch": epoch + 1,
            "train_loss": train_loss,
            "val_loss": val_loss,
            "val_rmse_mm": rmse_mm(net, xv, val_set, stats),
            "seconds": time.perf_counter() - start,
        }
        history.append(record)
        bar.set_postfix(train=f"{train_loss:.4f}", val=f"{val_loss:.4f}", rmse_mm=f"{record['val_rmse_mm']:.1f}")
        if not np.isfinite(train_loss):
            raise InputValueError(
                f"training diverged at epoch {epoch + 1} (loss {train_loss}); lower lr (now {config.lr})"
            )
        if val_loss < best_loss * (1.0 - config.min_delta):
            best, best_loss, wait = net.copy(), val_loss, 0
        else:
            wait += 1
        if wait >= config.patience:
            record["stop"] = f"validation loss did not improve for {config.patience} epochs"
            break
        if train_loss <= config.converge_loss:
            record["stop"] = f"training loss reached the convergence limit {config.converge_loss}"
            break
    bar.close()
    return best, stats, history


def run_epoch(net: Network, opt, x, y, m, config: TrainConfig, rng: np.random.Generator) -> float:
    """One pass over the shuffled training set; returns the mean mini-batch loss."""
    order = rng.permutation(len(x))
    params = net.weights + net.biases
    total, batches = 0.0, 0
    for start in range(0, len(x), config.batch_size):
        idx = order[start : start + config.batch_size]
        loss, gw, gb = net.loss_and_gradients(x[idx], y[idx], m[idx])
        if config.weight_decay:
            gw = [g + config.weight_decay * w for g, w in zip(gw, net.weights)]
        opt.step(params, gw + gb)
        total += loss
        batches += 1
    return total / max(batches, 1)


def rmse_mm(net: Network, x_standardised: np.ndarray, data: Dataset, stats: Standardisation) -> float:
    """Root mean squared error per coordinate in mm (normalised space) over the masked outputs."""
    pred = net.forward(x_standardised) * stats.output_std + stats.output_mean
    diff = (pred - data.targets) * data.mask
    return float(np.sqrt((diff**2).sum() / max(data.mask.sum(), 1.0)))


def training_record(config: TrainConfig, target: str, train_set: Dataset, val_set: Dataset, history: list[dict]) -> str:
    """The ``training`` JSON of the model file."""
    cfg = asdict(config)
    cfg["hidden"] = list(config.hidden)
    best = min(history, key=lambda r: r["val_loss"]) if history else None
    return json.dumps(
        {
            "target": target,
            "config": cfg,
            "train_frames": len(train_set),
            "val_frames": len(val_set),
            "best_epoch": best["epoch"] if best else None,
            "best_val_loss": best["val_loss"] if best else None,
            "best_val_rmse_mm": best["val_rmse_mm"] if best else None,
            "history": history,
        }
    )


def views_offset(features: np.ndarray, joints: int, offset: dict) -> np.ndarray:
    """float32[B, J*3]: the residual ``offset`` (:meth:`TrainConfig.offset_settings`) of features float32[B, n]."""
    settings = dict(offset)
    return _core.views_offset(features, joints, settings.pop("output_offset"), **settings)


def to_model(
    net: Network,
    stats: Standardisation,
    data: Dataset,
    training: str,
    *,
    offset: dict | None = None,
    max_correction_mm: float | None = None,
    input_frame: str = "world",
) -> "_core.FusionModel":
    """The :class:`~skelfuse.FusionModel` (Rust) for a trained network: direct (``offset`` None), or
    residual over ``offset`` (:meth:`TrainConfig.offset_settings`) with its corrections limited to
    ``max_correction_mm``; fed in the world's orientation or the body's (``input_frame``)."""
    return _core.FusionModel.from_arrays(
        weights=[np.ascontiguousarray(w) for w in net.weights],
        biases=[np.ascontiguousarray(b) for b in net.biases],
        input_mean=stats.input_mean,
        input_std=stats.input_std,
        output_mean=stats.output_mean,
        output_std=stats.output_std,
        camera_ids=list(data.camera_ids),
        topology=data.topology,
        reference_bone_lengths_mm=data.reference_bone_lengths_mm,
        training=training,
        output_offset="none" if offset is None else offset["output_offset"],
        offset_level_weights=None if offset is None else offset["level_weights"],
        offset_inlier_distance_mm=None if offset is None else offset.get("inlier_distance_mm"),
        offset_iterations=None if offset is None else offset.get("iterations"),
        max_correction_mm=max_correction_mm,
        trained_rigs=[np.ascontiguousarray(r, np.float64) for r in data.rigs],
        input_frame=input_frame,
    )


def history_of(model) -> list[dict]:
    """The per-epoch training history stored in a model's ``training`` JSON ([] if none)."""
    try:
        return list(json.loads(model.training).get("history", []))
    except (ValueError, AttributeError):
        return []
