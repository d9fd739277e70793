"""BVH export of a fused skeleton sequence (opens in Blender, MotionBuilder, most mocap tools).

The file is Y-up and right-handed, in centimetres by default, with the person's rest pose (the
T-pose of :mod:`.humanoid`) facing +z and their left hand towards +x. Rotation channels are
``Zrotation Xrotation Yrotation`` (R = Rz·Rx·Ry, degrees, unwrapped over time so curves do not jump
by 360°). Each joint's rotation is the rest-relative rotation of :mod:`.rotations` made local to its
parent.

Two layouts (``translations=``):

* ``"all"`` (default): every joint also has position channels holding its offset from the parent in
  the parent's frame, so forward kinematics reproduces the fused positions exactly (the fused
  skeleton's bone lengths change while the fuser learns the user's, and its hips, clavicles and face
  are not rigid). Blender imports per-joint positions.
* ``"root"``: the classic layout — position channels on the root only, constant OFFSETs (median
  bone lengths); what avatar retargeting expects. Forward kinematics then reproduces each bone's
  direction for the joint's own bone, not every position (:func:`rigid_fk_error_mm` says how far).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ..errors import InputValueError
from .rotations import JointRotations, _root_first

#: File units per millimetre.
UNITS_PER_MM = {"mm": 1.0, "cm": 0.1, "m": 0.001}
_ROTATION_CHANNELS = "Zrotation Xrotation Yrotation"
_POSITION_CHANNELS = "Xposition Yposition Zposition"


def bvh_from_world(rotations: JointRotations) -> np.ndarray:
    """float64[3,3] rotation taking world axes to BVH axes (rows: the person's left, up, forward)."""
    axes = rotations.axes
    return np.stack([-axes.right, axes.up, axes.forward])


def euler_zxy_deg(m: np.ndarray) -> np.ndarray:
    """float64[...,3] angles (z, x, y) in degrees with ``m = Rz(z) @ Rx(x) @ Ry(y)``."""
    x = np.arcsin(np.clip(m[..., 2, 1], -1.0, 1.0))
    z = np.arctan2(-m[..., 0, 1], m[..., 1, 1])
    y = np.arctan2(-m[..., 2, 0], m[..., 2, 2])
    return np.degrees(np.stack([z, x, y], axis=-1))


def write_bvh(
    path: str | os.PathLike[str],
    positions_mm: np.ndarray,
    rotations: JointRotations,
    *,
    frame_time_s: float,
    translations: str = "all",
    units: str = "cm",
) -> None:
    """Write a fused sequence: ``positions_mm`` float[T,J,3] world mm (finite: see
    :func:`~.rotations.fill_missing`), ``rotations`` from :func:`~.rotations.solve_rotations` of the
    same positions; ``frame_time_s`` seconds per frame."""
    if translations not in ("all", "root"):
        raise InputValueError(f"write_bvh: translations must be 'all' or 'root', got {translations!r}")
    if units not in UNITS_PER_MM:
        raise InputValueError(f"write_bvh: units must be one of {sorted(UNITS_PER_MM)}, got {units!r}")
    if not frame_time_s > 0:
        raise InputValueError(f"write_bvh: frame_time_s must be > 0, got {frame_time_s}")
    p = np.asarray(positions_mm, dtype=np.float64)
    g = rotations.rest_relative
    if p.shape[:2] != g.shape[:2] or not np.all(np.isfinite(p)):
        raise InputValueError(f"write_bvh: positions {p.shape} must be finite and match rotations {g.shape[:2]}")
    topology = rotations.topology
    parents = np.asarray(topology.parents)
    scale = UNITS_PER_MM[units]
    a = bvh_from_world(rotations)
    p_bvh = np.einsum("ij,tkj->tki", a, p) * scale
    g_bvh = np.einsum("ij,tkjl,ml->tkim", a, g, a)
    offsets = (rotations.rest_bones_mm @ a.T) * scale
    order = _depth_first(parents)
    columns = _motion_columns(order, parents, p_bvh, g_bvh, translations)
    with open(os.fspath(path), "w", encoding="utf-8", newline="\n") as out:
        out.write("HIERARCHY\n")
        _write_joint(out, order[0], parents, list(topology.names), offsets, translations, 0)
        out.write(f"MOTION\nFrames: {len(p)}\nFrame Time: {frame_time_s:.8f}\n")
        motion = np.concatenate(columns, axis=1)
        for row in motion:
            out.write(" ".join(f"{v:.5f}" for v in row) + "\n")


def _depth_first(parents: np.ndarray) -> list[int]:
    """Joints in the order BVH lists them (depth first, children in index order)."""
    order: list[int] = []
    stack = [int(j) for j in np.flatnonzero(parents < 0)[::-1]]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(int(c) for c in np.flatnonzero(parents == j)[::-1])
    return order


def _motion_columns(order: list[int], parents: np.ndarray, p: np.ndarray, g: np.ndarray, translations: str) -> list:
    columns = []
    for j in order:
        parent = parents[j]
        if parent < 0:
            columns.append(p[:, j])
            local = g[:, j]
        else:
            local = np.einsum("tji,tjk->tik", g[:, parent], g[:, j])
            if translations == "all":
                columns.append(np.einsum("tji,tj->ti", g[:, parent], p[:, j] - p[:, parent]))
        columns.append(np.unwrap(euler_zxy_deg(local), period=360.0, axis=0))
    return columns


def _write_joint(
    out: Any, j: int, parents: np.ndarray, names: list[str], offsets: np.ndarray, translations: str, depth: int
) -> None:
    pad = "  " * depth
    keyword = "ROOT" if parents[j] < 0 else "JOINT"
    channels = (
        f"6 {_POSITION_CHANNELS} {_ROTATION_CHANNELS}"
        if parents[j] < 0 or translations == "all"
        else f"3 {_ROTATION_CHANNELS}"
    )
    ox, oy, oz = offsets[j]
    out.write(
        f"{pad}{keyword} {names[j]}\n{pad}{{\n{pad}  OFFSET {ox:.5f} {oy:.5f} {oz:.5f}\n{pad}  CHANNELS {channels}\n"
    )
    children = [int(c) for c in np.flatnonzero(parents == j)]
    for c in children:
        _write_joint(out, c, parents, names, offsets, translations, depth + 1)
    if not children:
        out.write(f"{pad}  End Site\n{pad}  {{\n{pad}    OFFSET 0.00000 0.00000 0.00000\n{pad}  }}\n")
    out.write(f"{pad}}}\n")


def rigid_fk_error_mm(positions_mm: np.ndarray, rotations: JointRotations) -> np.ndarray:
    """float64[T,J]: how far forward kinematics of the ``translations="root"`` layout lands from each
    fused joint (mm): the rest offsets carried by the parents' rotations, from the root down."""
    p = np.asarray(positions_mm, dtype=np.float64)
    g = rotations.rest_relative
    parents = np.asarray(rotations.topology.parents)
    fk = np.empty_like(p)
    for j in _root_first(parents):
        parent = parents[j]
        fk[:, j] = p[:, j] if parent < 0 else fk[:, parent] + g[:, parent] @ rotations.rest_bones_mm[j]
    return np.linalg.norm(fk - p, axis=-1)
