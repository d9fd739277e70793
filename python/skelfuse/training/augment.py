"""Occlusion augmentation: hide views and limbs in the *inputs* the way the body tracker does.

A real tracker that loses a limb reports it LOW with a *predicted* pose — bone lengths kept, the
direction wrong by tens of degrees, the whole limb moving together — or NONE (position unknown);
a camera that loses the person reports a row of NONE. :func:`occlude` does exactly that to a copy of
``positions`` float32[T,K,J,3] (camera frames, mm) and ``confidence`` uint8[T,K,J], so the network
learns to fuse views it cannot trust. The targets are never touched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._core import LOW, NONE
from ..errors import InputValueError

#: Joints at which a hidden limb starts (its whole subtree is hidden), matched by name prefix.
LIMB_ROOT_PREFIXES = ("ELBOW", "WRIST", "HAND_", "KNEE", "ANKLE", "SHOULDER", "HEAD")


@dataclass(frozen=True)
class OcclusionAugment:
    """How much occlusion to inject. Probabilities are per (frame, camera)."""

    #: A whole view goes missing (row of NONE), as when a camera loses the person or drops a frame.
    view_drop_prob: float = 0.08
    #: A limb (subtree from an elbow, wrist, hand, knee, ankle, shoulder or the head) is occluded.
    limb_prob: float = 0.35
    #: A second limb in the same view is occluded as well (given the first).
    second_limb_prob: float = 0.3
    #: Share of occluded limbs reported LOW with a predicted pose (the rest NONE); the real
    #: recording has LOW far more often than NONE for occluded body joints.
    low_share: float = 0.85
    #: Std of the predicted pose's angular error about the limb's parent (degrees).
    low_angle_deg: float = 25.0
    #: Share of predicted limbs that the tracker lets hang in its rest pose instead (the limb turned
    #: to point down the camera's +y, whatever the person does): LOW joints off by 10–50 cm, as the
    #: simulator's tracker model (fitted to the real recording) does for long occlusions.
    rest_share: float = 0.4
    #: Std per axis of the extra per-joint error of a predicted joint (mm).
    low_jitter_mm: float = 10.0
    #: Per frame, one joint's subtree (any joint, leaves included) goes NONE in one view and LOW
    #: (predicted) in another — the situation of the real-data test, where the one good view is lost.
    pair_prob: float = 0.3

    def validate(self) -> None:
        for name in ("view_drop_prob", "limb_prob", "second_limb_prob", "low_share", "pair_prob", "rest_share"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise InputValueError(f"OcclusionAugment.{name}: expected a probability in [0, 1], got {v}")
        for name in ("low_angle_deg", "low_jitter_mm"):
            if not getattr(self, name) >= 0.0:
                raise InputValueError(f"OcclusionAugment.{name}: expected a value >= 0, got {getattr(self, name)}")


def subtrees(parents: np.ndarray) -> np.ndarray:
    """bool[J, J]: ``out[r, j]`` is True when j is r or below r in the tree."""
    j_count = len(parents)
    out = np.eye(j_count, dtype=bool)
    for j in range(j_count):
        p = parents[j]
        while p >= 0:
            out[p, j] = True
            p = parents[p]
    return out


def limb_roots(topology) -> np.ndarray:
    """Indices of the joints that start an occludable limb in ``topology``."""
    roots = [
        i for i, n in enumerate(topology.names) if n.upper().startswith(LIMB_ROOT_PREFIXES) and topology.parents[i] >= 0
    ]
    if not roots:
        raise InputValueError(
            f"topology {topology.name}: no joint names start with {LIMB_ROOT_PREFIXES}; cannot pick limbs to occlude"
        )
    return np.asarray(roots)


def random_rotations(rng: np.random.Generator, count: int, angle_std_rad: float) -> np.ndarray:
    """float64[count, 3, 3]: rotations about random axes by N(0, angle_std) angles (Rodrigues)."""
    axis = rng.normal(size=(count, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.normal(0.0, angle_std_rad, count)
    k = np.zeros((count, 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    k -= k.transpose(0, 2, 1)
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def rotations_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """float64[n, 3, 3]: the smallest rotations taking directions ``a`` [n, 3] onto ``b`` [3]."""
    a = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-9)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = a @ b
    k = np.zeros((len(a), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    k -= k.transpose(0, 2, 1)
    scale = np.where(c > -1 + 1e-9, 1.0 / (1.0 + np.maximum(c, -1 + 1e-9)), 0.0)[:, None, None]
    return np.eye(3) + k + (k @ k) * scale


def occlude(
    positions: np.ndarray, confidence: np.ndarray, topology, config: OcclusionAugment, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Copies of ``positions`` float32[T,K,J,3] and ``confidence`` uint8[T,K,J] with occlusion injected."""
    config.validate()
    pos = positions.astype(np.float32, copy=True)
    conf = confidence.copy()
    t_count, k_count, j_count = conf.shape
    parents = np.asarray(topology.parents)
    below = subtrees(parents)
    roots = limb_roots(topology)
    hidden = np.zeros((t_count, k_count, j_count), dtype=bool)
    chosen = np.full((t_count, k_count, 2), -1)
    first = rng.random((t_count, k_count)) < config.limb_prob
    second = first & (rng.random((t_count, k_count)) < config.second_limb_prob)
    chosen[..., 0] = np.where(first, rng.choice(roots, (t_count, k_count)), -1)
    chosen[..., 1] = np.where(second, rng.choice(roots, (t_count, k_count)), -1)
    for slot in range(2):
        t_idx, k_idx = np.nonzero(chosen[..., slot] >= 0)
        if len(t_idx) == 0:
            continue
        limb = chosen[t_idx, k_idx, slot]
        as_low = rng.random(len(t_idx)) < config.low_share
        _predict_limbs(pos, conf, t_idx[as_low], k_idx[as_low], limb[as_low], parents, below, config, rng)
        hidden[t_idx[~as_low], k_idx[~as_low]] |= below[limb[~as_low]]
    if k_count >= 2:
        _hide_pairs(pos, conf, hidden, parents, below, config, rng)
    drop = rng.random((t_count, k_count)) < config.view_drop_prob
    hidden |= drop[..., None]
    conf[hidden] = NONE
    pos[hidden] = np.nan
    return pos, conf


def _hide_pairs(pos, conf, hidden, parents, below, config, rng) -> None:
    """One subtree per chosen frame: NONE in one view, LOW (predicted) in another."""
    t_count, k_count, j_count = conf.shape
    t_idx = np.nonzero(rng.random(t_count) < config.pair_prob)[0]
    if len(t_idx) == 0:
        return
    joint = rng.integers(0, j_count, len(t_idx))
    joint = np.where(parents[joint] < 0, np.argmax(parents >= 0), joint)  # never the root
    lost = rng.integers(0, k_count, len(t_idx))
    predicted = (lost + rng.integers(1, k_count, len(t_idx))) % k_count
    _predict_limbs(pos, conf, t_idx, predicted, joint, parents, below, config, rng)
    hidden[t_idx, lost] |= below[joint]


def _predict_limbs(pos, conf, t_idx, k_idx, limb, parents, below, config, rng) -> None:
    """Turn each chosen limb into a LOW prediction: rotated rigidly about its parent, plus jitter."""
    if len(t_idx) == 0:
        return
    rot = random_rotations(rng, len(t_idx), np.deg2rad(config.low_angle_deg))
    pivot = pos[t_idx, k_idx, parents[limb]].astype(np.float64)  # [n, 3]
    members = below[limb]  # [n, J]
    view = pos[t_idx, k_idx].astype(np.float64)  # [n, J, 3]
    rest = rng.random(len(t_idx)) < config.rest_share
    if rest.any():
        bone = view[np.arange(len(t_idx)), limb] - pivot
        rot[rest] = rotations_between(bone[rest], np.array([0.0, 1.0, 0.0])) @ random_rotations(
            rng, int(rest.sum()), np.deg2rad(10.0)
        )
    moved = np.einsum("nab,njb->nja", rot, view - pivot[:, None]) + pivot[:, None]
    moved += rng.normal(0.0, config.low_jitter_mm, moved.shape)
    seen = conf[t_idx, k_idx] > NONE
    replace = members & seen & np.isfinite(pivot).all(axis=1)[:, None]
    view = np.where(replace[..., None], moved, view)
    pos[t_idx, k_idx] = view.astype(np.float32)
    level = conf[t_idx, k_idx]
    conf[t_idx, k_idx] = np.where(replace, np.minimum(level, LOW), level)
