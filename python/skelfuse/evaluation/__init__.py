"""Evaluation: every fuser against the truth (simulated sessions) and on real recordings.

``sf.evaluation.evaluate(model_or_None, session)`` → dict of metrics per method;
``real_data_test(session, model)`` → errors against hidden MEDIUM observations;
``evaluate_real_sets(folder, network=...)`` → that test on every real set of a folder, per rig, pooled
and leave-one-rig-out (``read_real_sets``, ``real_data_tests``, ``pooled``, ``leave_one_rig_out``);
``write_report(result, out_dir, ...)`` → JSON, Markdown and plots. See ``docs/learning.md``.
"""

from __future__ import annotations

from ..one_euro import OneEuroConfig, one_euro
from .evaluate import HAND_METHODS, evaluate, fused, merge, predictions, session_fps, single_view
from .metrics import (
    bone_length_error,
    jitter,
    joint_errors,
    joint_groups,
    occlusion_masks,
    sequence_metrics,
    swap_rate,
)
from .realdata import (
    completion_table,
    evaluate_real_sets,
    find_real_sets,
    hidden_cases,
    leave_one_rig_out,
    pooled,
    read_real_set,
    read_real_sets,
    real_data_test,
    real_data_tests,
    real_sets_markdown,
)
from .report import markdown_table, real_data_markdown, write_report

__all__ = [
    "evaluate",
    "predictions",
    "fused",
    "single_view",
    "merge",
    "session_fps",
    "HAND_METHODS",
    "OneEuroConfig",
    "one_euro",
    "sequence_metrics",
    "joint_errors",
    "joint_groups",
    "occlusion_masks",
    "bone_length_error",
    "jitter",
    "swap_rate",
    "real_data_test",
    "hidden_cases",
    "real_data_tests",
    "find_real_sets",
    "read_real_set",
    "read_real_sets",
    "pooled",
    "leave_one_rig_out",
    "evaluate_real_sets",
    "completion_table",
    "real_sets_markdown",
    "write_report",
    "markdown_table",
    "real_data_markdown",
]
