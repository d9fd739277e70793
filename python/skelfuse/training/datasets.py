"""Training sets for the BP network: features from the Rust pipeline, targets, and a mask.

The features are :func:`skelfuse.mlp_features` — the same Rust code (transform → fix mirrored
views → normalise → ``views_normalized_xyzc_v1``) that live fusion runs — never a Python copy.
Targets live in the same normalised space (reference bone lengths, root at the origin), flattened
to ``[T, J*3]``:

* ``truth``: the simulator's (or a reference system's) world skeleton, normalised;
* ``mean``: the paper's target, the ``mean`` fuser's fused normalised skeleton;
* ``consensus``: self-supervised — per joint, the mean of the MEDIUM views where at least
  ``min_views`` of them agree within ``agree_mm``; joints without consensus are masked out.

For ``mean`` and ``consensus`` the targets are computed on the *clean* inputs and occlusion is
injected into the inputs afterwards (:mod:`.augment`), so the network learns to recover what the
views agreed on from views that do not.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import _core
from .._core import MEDIUM
from ..errors import InputValueError, ShapeError
from .augment import OcclusionAugment, occlude

TARGETS = ("truth", "mean", "consensus")
#: Largest distance (mm, normalised space) of a MEDIUM view from the views' mean for ``consensus``.
CONSENSUS_AGREE_MM = 60.0


@dataclass
class Dataset:
    """``features`` float32[N, n], ``targets`` float32[N, m] (0 where masked), ``mask`` float32[N, m]
    of 0/1 (1 = this output has a target), plus what the model file needs to know, and, when asked
    for, ``world_offsets`` float32[N, m]: the world offset (``world_robust_v1`` or
    ``world_level_mean_v1``) of each frame (what a residual model over the world views adds back),
    which the features do not carry."""

    features: np.ndarray
    targets: np.ndarray
    mask: np.ndarray
    camera_ids: list[int]
    topology: object
    reference_bone_lengths_mm: np.ndarray
    info: dict = field(default_factory=dict)
    world_offsets: np.ndarray | None = None
    #: The rigs the frames come from (each float64[K, 4, 4] world_from_camera, once each): the model
    #: file records them, and a Fuser refuses a rig none of them is.
    rigs: list = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.features)

    def subset(self, index: np.ndarray) -> "Dataset":
        return Dataset(
            self.features[index],
            self.targets[index],
            self.mask[index],
            self.camera_ids,
            self.topology,
            self.reference_bone_lengths_mm,
            dict(self.info),
            None if self.world_offsets is None else self.world_offsets[index],
            list(self.rigs),
        )

    @staticmethod
    def concatenate(parts: list["Dataset"], *, same_cameras: bool = True) -> "Dataset":
        """The parts one after the other. They must share the topology and the number of cameras, and
        with ``same_cameras`` (a model bound to its rigs) the camera ids too; the result has the
        first part's."""
        if not parts:
            raise InputValueError("no data: expected at least one session with frames")
        first = parts[0]
        for i, p in enumerate(parts[1:], 1):
            if p.topology.name != first.topology.name or p.topology.num_joints != first.topology.num_joints:
                raise InputValueError(
                    f"session {i}: topology {p.topology.name} ({p.topology.num_joints} joints) differs from session 0's "
                    f"{first.topology.name} ({first.topology.num_joints}); a model fuses one topology: train one model per topology"
                )
            if (same_cameras and p.camera_ids != first.camera_ids) or p.features.shape[1] != first.features.shape[1]:
                raise InputValueError(
                    f"session {i}: cameras {p.camera_ids} ({p.features.shape[1]} features) do not match "
                    f"session 0's {first.camera_ids} ({first.features.shape[1]}); train one model per rig"
                )
        return Dataset(
            np.concatenate([p.features for p in parts]),
            np.concatenate([p.targets for p in parts]),
            np.concatenate([p.mask for p in parts]),
            first.camera_ids,
            first.topology,
            first.reference_bone_lengths_mm,
            {"frames": int(sum(len(p) for p in parts))},
            None if any(p.world_offsets is None for p in parts) else np.concatenate([p.world_offsets for p in parts]),
            distinct_rigs([r for p in parts for r in p.rigs]),
        )


def distinct_rigs(rigs: list) -> list:
    """``rigs`` (float64[K, 4, 4] each) with repeats (the same matrices to 1e-9) left out, in order."""
    out: list = []
    for r in rigs:
        r = np.asarray(r, np.float64)
        if not any(o.shape == r.shape and np.allclose(o, r, rtol=0, atol=1e-9) for o in out):
            out.append(r)
    return out


def topology_of(session):
    return session.topology if session.topology is not None else _core.K4ABT_32


def with_reference(topology, reference_bone_lengths_mm: np.ndarray | None):
    """``topology`` with other reference bone lengths (the normalised space), or itself."""
    if reference_bone_lengths_mm is None:
        return topology
    ref = np.asarray(reference_bone_lengths_mm, np.float32)
    if ref.shape != (topology.num_joints,):
        raise ShapeError(f"reference_bone_lengths_mm: expected shape ({topology.num_joints},), got {ref.shape}")
    return _core.Topology(topology.name, list(topology.names), np.asarray(topology.parents).tolist(), ref)


def session_targets(session, target: str, topology, root_fusion: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """float32[T, J*3] targets (0 where masked) and float32[T, J*3] mask for one clean session.

    ``truth`` with ``root_fusion`` (``Fuser`` keyword arguments): the truth hung from the fused root
    (:func:`hung_from_fused_root`), which is what the fuser rebuilds the network's output from."""
    ref = np.asarray(topology.reference_bone_lengths_mm, np.float32)
    if target == "truth":
        if session.truth is None:
            raise InputValueError(
                "target='truth': this session has no truth (a real recording?); use target='mean' or 'consensus'"
            )
        truth = session.measured_truth() if root_fusion is None else hung_from_fused_root(session, topology, root_fusion)
        y = _core.normalize(np.ascontiguousarray(truth, np.float32), ref)
    elif target == "mean":
        # The mean fuser's own output: the hand prior acts on the trained model's output at fusion time.
        fuser = _core.Fuser(session.rig, "mean", topology=topology, hand_prior=False)
        _, level, y = fuser.fuse_batch(session.positions, session.confidence, with_confidence=True)
        y = np.where((level > 0)[..., None], y, np.nan)
    elif target == "consensus":
        y = consensus_targets(session, topology)
    else:
        raise InputValueError(f"target: expected one of {TARGETS}, got {target!r}")
    t_count = len(y)
    y = y.reshape(t_count, -1).astype(np.float32)
    mask = np.isfinite(y)
    return np.where(mask, y, 0.0).astype(np.float32), mask.astype(np.float32)


def hung_from_fused_root(session, topology, root_fusion: dict) -> np.ndarray:
    """float32[T, J, 3]: the truth with its root joint moved to the root as the fuser fuses it from
    the views (the hand-made fusion ``root_fusion``, ``Fuser`` keyword arguments: the model's world
    offset's, else ``confidence``; where no view reports the root the true root stays).

    The fuser puts the network's normalised skeleton at the fused root, so a target normalised from
    the true root teaches directions that leave the root's own error in every joint. Hung from the
    fused root, the bones leaving the root point from where the fuser will put it, and the rebuilt
    skeleton lands on the truth up to the root's own error along those bones (measured: a network trained from the true root corrected the
    normalised skeleton and made the world one worse, docs/learning.md)."""
    fuser = _core.Fuser(session.rig, topology=topology, hand_prior=False, **root_fusion)  # the root is all it needs
    root = topology.root
    fused_root = fuser.fuse_batch(
        np.ascontiguousarray(session.positions, np.float32), np.ascontiguousarray(session.confidence, np.uint8)
    )[:, root]
    truth = session.measured_truth()
    truth[:, root] = np.where(np.isfinite(fused_root), fused_root, truth[:, root])
    return truth


def consensus_targets(session, topology, agree_mm: float = CONSENSUS_AGREE_MM, min_views: int = 2) -> np.ndarray:
    """float32[T, J, 3]: per joint, the mean of the MEDIUM views' normalised positions where at least
    ``min_views`` views are MEDIUM and each lies within ``agree_mm`` of their mean; NaN elsewhere."""
    feats = features_of(session, topology)
    t_count, k_count, j_count = session.confidence.shape
    views = feats.reshape(t_count, k_count, j_count, 4)
    xyz, level = views[..., :3], views[..., 3]
    medium = level >= MEDIUM
    count = medium.sum(axis=1)
    mean = np.where(medium[..., None], xyz, 0.0).sum(axis=1) / np.maximum(count, 1)[..., None]
    spread = np.linalg.norm(xyz - mean[:, None], axis=-1)
    agree = np.all(~medium | (spread <= agree_mm), axis=1) & (count >= min_views)
    return np.where(agree[..., None], mean, np.nan).astype(np.float32)


def features_of(session, topology) -> np.ndarray:
    """float32[T, K*J*4]: the network's input for a session (Rust, same code as live fusion)."""
    return _core.mlp_features(
        session.rig,
        np.ascontiguousarray(session.positions, np.float32),
        np.ascontiguousarray(session.confidence, np.uint8),
        np.asarray(topology.reference_bone_lengths_mm, np.float32),
        topology,
    )


def world_offsets_of(session, topology, offset: dict) -> np.ndarray:
    """float32[T, J*3]: a world offset (``offset``: ``output_offset`` ``world_level_mean_v1`` or
    ``world_robust_v1`` with its settings, :meth:`~skelfuse.training.TrainConfig.offset_settings`) of
    a session's frames (Rust, same code as live fusion: the world views fused, then normalised)."""
    settings = dict(offset)
    return _core.world_offset(
        session.rig,
        np.ascontiguousarray(session.positions, np.float32),
        np.ascontiguousarray(session.confidence, np.uint8),
        settings.pop("output_offset"),
        [float(w) for w in settings.pop("level_weights")],
        reference_bone_lengths_mm=np.asarray(topology.reference_bone_lengths_mm, np.float32),
        topology=topology,
        **settings,
    )


def from_session(
    session,
    target: str = "truth",
    *,
    reference_bone_lengths_mm=None,
    augment: OcclusionAugment | None = None,
    copies: int = 1,
    keep_clean: bool = True,
    rng: np.random.Generator | None = None,
    repose_config=None,
    world_offset: dict | None = None,
    root_fusion: dict | None = None,
) -> Dataset:
    """A :class:`Dataset` from one session: its clean frames (``keep_clean``) plus ``copies``
    occluded copies when ``augment`` is given, each re-posed first when ``repose_config``
    (:class:`~skelfuse.training.repose.PoseAugment`, sessions with truth only) is given. Frames with
    no target at all are dropped. With ``world_offset`` (a world offset and its settings) it also
    holds every frame's offset (:func:`world_offsets_of`); with ``root_fusion``
    ``truth`` targets hang from the root fused from each copy's views (:func:`hung_from_fused_root`)."""
    if session.rig is None:
        raise InputValueError(
            "session has no rig: calibrate it first (skelfuse calibrate) or pass a session with a rig"
        )
    topology = with_reference(topology_of(session), reference_bone_lengths_mm)
    targets, mask = session_targets(session, target, topology, root_fusion)
    rng = rng or np.random.default_rng(0)
    feats, ys, ms, offsets = [], [], [], []

    def add(source, y, m) -> None:
        feats.append(features_of(source, topology))
        ys.append(y)
        ms.append(m)
        if world_offset is not None:
            offsets.append(world_offsets_of(source, topology, world_offset))

    if keep_clean or augment is None:
        add(session, targets, mask)
    if augment is not None:
        from ..session import Session
        from .repose import repose

        for _ in range(copies):
            source, y, m = session, targets, mask
            if repose_config is not None and session.truth is not None:
                source = repose(session, repose_config, rng)
            pos, conf = occlude(source.positions, source.confidence, topology, augment, rng)
            hidden = Session(
                positions=pos,
                confidence=conf,
                timestamps_us=session.timestamps_us,
                rig=session.rig,
                topology=session.topology,
                truth=source.truth,
            )
            if target == "truth" and root_fusion is not None:
                y, m = session_targets(hidden, target, topology, root_fusion)  # hung from this copy's fused root
            elif source is not session:
                y, m = session_targets(source, target, topology)
            add(hidden, y, m)
    x, y, m = np.concatenate(feats), np.concatenate(ys), np.concatenate(ms)
    keep = m.sum(axis=1) > 0
    return Dataset(
        x[keep],
        y[keep],
        m[keep],
        [int(c) for c in session.rig.camera_ids],
        topology,
        np.asarray(topology.reference_bone_lengths_mm, np.float32),
        {"frames": int(keep.sum()), "target": target},
        np.concatenate(offsets)[keep] if offsets else None,
        [np.asarray(session.rig.world_from_camera, np.float64)],
    )


def split_session(session, val_fraction: float):
    """(train, validation) sessions: the last ``val_fraction`` of the frames is held out as one block,
    so neighbouring (near-identical) frames do not end up on both sides."""
    t_count = session.num_frames
    cut = int(round(t_count * (1.0 - val_fraction)))
    if not 0 < cut < t_count:
        raise InputValueError(
            f"val_fraction {val_fraction}: a session of {t_count} frames cannot be split into train and validation"
        )
    return session.slice(0, cut), session.slice(cut, t_count)
