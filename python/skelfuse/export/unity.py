"""Unity-style humanoid poses: left-handed, y up, metres, ``HumanBodyBones`` names.

Unity's axes are x right, y up, z forward (left-handed). :class:`UnityFrame` maps the world
(right-handed, mm) there with ``M`` whose rows are the world's right, up and forward directions of
the :class:`~.rotations.BodyAxes`: ``p_unity = M p_world / 1000``. ``M`` is a reflection
(det −1), so a world rotation ``G`` becomes ``M G Mᵀ`` (a proper rotation again); quaternions are
given in Unity's (x, y, z, w) order. The rest pose (T-pose facing the axes' forward) becomes
Unity's T-pose facing +z, the pose VRM avatars are normalised to, so a bone's local rotation is
``M (G_parentᵀ G_bone) Mᵀ`` — what VMC receivers apply to the bones of a VRM avatar.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from . import humanoid
from ._quat import quat_from_matrix
from .rotations import BodyAxes

MM_PER_M = 1000.0


class UnityFrame:
    """World (right-handed, mm) → Unity (left-handed, y up, m), for given :class:`BodyAxes`."""

    def __init__(self, axes: BodyAxes) -> None:
        self.axes = axes
        self.unity_from_world = np.stack([axes.right, axes.up, axes.forward])

    def position_m(self, point_in_world_mm: np.ndarray) -> np.ndarray:
        """float64[...,3] Unity metres of world points float[...,3] mm."""
        return np.asarray(point_in_world_mm, dtype=np.float64) @ self.unity_from_world.T / MM_PER_M

    def rotation(self, rotation_in_world: np.ndarray) -> np.ndarray:
        """float64[...,3,3]: a world rotation expressed in Unity's axes (``M R Mᵀ``)."""
        m = self.unity_from_world
        return np.einsum("ij,...jk,lk->...il", m, rotation_in_world, m)


def quat_xyzw(rotation: np.ndarray) -> np.ndarray:
    """float64[...,4] Unity-order (x, y, z, w) quaternions of rotation matrices float[...,3,3]."""
    q = quat_from_matrix(rotation)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


@dataclass
class BonePose:
    """One humanoid bone: Unity name, local position (m) and local rotation (x, y, z, w)."""

    name: str
    position_m: np.ndarray
    rotation_xyzw: np.ndarray


class HumanoidMap:
    """Topology joints → Unity humanoid bones for one :class:`UnityFrame`.

    ``bones(positions_mm, rest_relative, rest_bones_mm)`` gives the :class:`BonePose` of every bone of
    :data:`~.humanoid.UNITY_BONES` the topology has (root first): the hips carry the pelvis position
    (Unity metres) and its global rotation, every other bone its rest offset from its parent bone (the
    nearest ancestor that is a bone) and its rotation relative to it.
    """

    def __init__(self, topology: Any, frame: UnityFrame) -> None:
        names = humanoid.canonical_names(topology)
        if "PELVIS" not in names:
            from ..errors import InputValueError

            raise InputValueError(f"Unity humanoid bones: topology {topology.name} has no pelvis (hips) joint")
        self.frame = frame
        self.parents = np.asarray(topology.parents)
        present = [n for n in humanoid.UNITY_BONES if n in names]
        self.joints = [names.index(n) for n in present]
        self.bone_names = [humanoid.UNITY_BONES[n] for n in present]
        self.chains = [self._chain(j) for j in self.joints]
        # The same as arrays, so a frame is a few array operations (per tick, per person, live):
        # each bone's parent bone joint (itself for the root) and its chain as a [B, J] selection.
        self._root = np.array([parent < 0 for parent, _ in self.chains])
        self._parent_joints = np.array([j if parent < 0 else parent for j, (parent, _) in zip(self.joints, self.chains)])
        self._chain_selection = np.zeros((len(self.joints), len(names)))
        for b, (_, chain) in enumerate(self.chains):
            self._chain_selection[b, chain] = 1.0

    def _chain(self, j: int) -> tuple[int, list[int]]:
        """(parent bone's joint or -1, the joints from it (exclusive) down to j)."""
        chain, k = [j], int(self.parents[j])
        while k >= 0 and k not in self.joints:
            chain.append(k)
            k = int(self.parents[k])
        return k, chain

    def bones(self, positions_mm: np.ndarray, rest_relative: np.ndarray, rest_bones_mm: np.ndarray) -> list[BonePose]:
        """Bone poses of one frame: positions float[J,3] world mm, rest_relative float[J,3,3]."""
        g = np.asarray(rest_relative, dtype=np.float64)
        joints = np.asarray(self.joints)
        local = np.einsum("bji,bjk->bik", g[self._parent_joints], g[joints])
        local[self._root] = g[joints[self._root]]
        offsets_mm = self._chain_selection @ np.asarray(rest_bones_mm, dtype=np.float64)
        offsets_mm[self._root] = np.asarray(positions_mm, dtype=np.float64)[joints[self._root]]
        positions_m = self.frame.position_m(offsets_mm)
        rotations = quat_xyzw(self.frame.rotation(local))
        return [BonePose(name, positions_m[b], rotations[b]) for b, name in enumerate(self.bone_names)]
