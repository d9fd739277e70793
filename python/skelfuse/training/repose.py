"""Pose augmentation: new poses with consistent multi-view observations, so the network fuses the
views instead of memorising the poses it was trained on.

Per frame, one or two limbs (the subtree below an elbow, wrist, knee, ankle, shoulder or the head)
are turned by a random rotation about their parent joint — in the truth and, by the same world
rotation, in every camera's view about *that view's* own parent joint, so each view keeps its own
noise, its LOW-prediction error and its confidence levels. A view that the tracker mirrored gets the
rotation on its twin limb (the one that is geometrically the same), found by comparing it with the
truth. Needs a session with truth and a rig.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import _core
from ..errors import InputValueError
from .augment import limb_roots, random_rotations, subtrees


@dataclass(frozen=True)
class PoseAugment:
    """How far to move limbs away from the recorded poses."""

    #: Probability that a frame gets a turned limb (and, independently, a second).
    limb_prob: float = 0.9
    #: Std of the rotation angle (degrees). Wide on purpose: on held-out motions 90° beat 35° and
    #: none (hands behind the back: 52 vs 75 mm MPJPE), at a cost on the trained motions (18 vs 13 mm),
    #: measured with 40k frames in benches/bench_training.py's setting.
    angle_deg: float = 90.0


def mirrored_views(world_views: np.ndarray, truth: np.ndarray, twin: np.ndarray) -> np.ndarray:
    """bool[T, K]: views whose labels fit the truth better mirrored than as they are."""
    as_is = np.nanmean(np.linalg.norm(world_views - truth[:, None], axis=-1), axis=-1)
    flipped = np.nanmean(np.linalg.norm(world_views[:, :, twin] - truth[:, None], axis=-1), axis=-1)
    return flipped < as_is


def repose(session, config: PoseAugment, rng: np.random.Generator):
    """A copy of ``session`` with limbs turned (truth and views alike); see the module docs."""
    from ..session import Session

    if session.truth is None or session.rig is None:
        raise InputValueError("pose augmentation needs a session with truth and a rig (simulated sessions)")
    topology = session.topology if session.topology is not None else _core.K4ABT_32
    parents = np.asarray(topology.parents)
    below = subtrees(parents)
    roots = limb_roots(topology)
    twin = np.asarray(topology.twins)
    w = np.asarray(session.rig.world_from_camera, np.float64)  # [K, 4, 4]
    views = np.einsum("kab,tkjb->tkja", w[:, :3, :3], session.positions.astype(np.float64)) + w[None, :, None, :3, 3]
    truth = session.truth.astype(np.float64).copy()
    swapped = mirrored_views(views, truth, twin)
    t_count = len(truth)
    for _ in range(2):
        pick = rng.random(t_count) < config.limb_prob
        t_idx = np.nonzero(pick)[0]
        if len(t_idx) == 0:
            continue
        limb = rng.choice(roots, len(t_idx))
        rot = random_rotations(rng, len(t_idx), np.deg2rad(config.angle_deg))
        truth[t_idx] = _turn(truth[t_idx], limb, parents, below, rot)
        for k in range(views.shape[1]):
            limb_k = np.where(swapped[t_idx, k], twin[limb], limb)
            views[t_idx, k] = _turn(views[t_idx, k], limb_k, parents, below, rot)
    camera = np.einsum("kba,tkjb->tkja", w[:, :3, :3], views - w[None, :, None, :3, 3])  # R^T (p - t)
    return Session(
        positions=camera.astype(np.float32),
        confidence=session.confidence,
        timestamps_us=session.timestamps_us,
        rig=session.rig,
        topology=session.topology,
        truth=truth.astype(np.float32),
        metadata=dict(session.metadata),
    )


def _turn(points: np.ndarray, limb: np.ndarray, parents: np.ndarray, below: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """points float64[n, J, 3]: rotate each row's subtree ``limb[i]`` by ``rot[i]`` about its parent."""
    pivot = points[np.arange(len(points)), parents[limb]]  # [n, 3]
    moved = np.einsum("nab,njb->nja", rot, points - pivot[:, None]) + pivot[:, None]
    return np.where(below[limb][..., None], moved, points)
