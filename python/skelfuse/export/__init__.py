"""Outputs for VR, labs and people: joint rotations, BVH, VMC over OSC, Lab Streaming Layer, CSV/JSON.

* :mod:`.rotations` — :func:`solve_rotations` / :class:`RotationSolver`: continuous joint rotations
  from fused positions (K4ABT joint axes, parent-relative, Unity-style via :class:`UnityFrame`);
* :mod:`.bvh` — :func:`write_bvh` of a fused sequence (opens in Blender; FK reproduces it);
* :mod:`.vmc` — :class:`VmcSink`: the VMC protocol over OSC (:mod:`.osc`, no extra package);
* :mod:`.lsl` — :class:`LslSink`: a Lab Streaming Layer outlet (pylsl, extra ``lsl``);
* :mod:`.tabular` — :func:`write_csv` / :func:`write_json` of fused skeletons.

Sinks share one interface: ``send(timestamp_us, person_id, positions f32[J,3], confidence f32[J],
rotations=None)`` and ``close()``; :func:`relay` feeds them from a fusion server's subscriber.
"""

from __future__ import annotations

from .rotations import (
    BodyAxes,
    JointRotations,
    RotationSolver,
    fill_missing,
    fuse_orientations,
    rest_pose,
    solve_rotations,
)

__all__ = [
    "BodyAxes",
    "JointRotations",
    "RotationSolver",
    "fill_missing",
    "fuse_orientations",
    "rest_pose",
    "solve_rotations",
]
