"""Learning: training sets, occlusion augmentation and the NumPy trainer of the BP fusion network.

``sf.training.train(sessions, target="truth", hidden=(128, 128, 128), seed=0, ...)`` returns a
:class:`skelfuse.FusionModel` (``.save(path)`` writes the safetensors file the Rust core loads).
See ``docs/learning.md``.
"""

from __future__ import annotations

from .augment import OcclusionAugment, occlude
from .datasets import TARGETS, Dataset, consensus_targets, features_of, from_session, split_session
from .network import Adam, Network, Sgd, sigmoid
from .trainer import Standardisation, TrainConfig, build_datasets, fit, history_of, to_model, train

__all__ = [
    "train",
    "TrainConfig",
    "build_datasets",
    "fit",
    "to_model",
    "history_of",
    "Standardisation",
    "Dataset",
    "TARGETS",
    "from_session",
    "split_session",
    "features_of",
    "consensus_targets",
    "OcclusionAugment",
    "occlude",
    "Network",
    "Sgd",
    "Adam",
    "sigmoid",
]
