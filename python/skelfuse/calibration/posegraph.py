"""Pose graph over cameras: connectivity and a first estimate of every pose from pairwise edges.

Nodes are cameras; an edge is a measured relative pose ``b_from_a`` between two of them with a
weight (how much to trust it: e.g. number of shared observations). Every camera must be reachable
from the reference camera, or the rig has no single world frame; the initial poses chain the most
trusted edges along a maximum-weight spanning tree, then a joint refinement (bundle adjustment or
multi-view Procrustes) polishes them.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..errors import CalibrationError
from .geometry import invert


@dataclass
class Edge:
    """A measured relative pose ``b_from_a`` (float64[4,4], mm) between cameras a and b (indices)."""

    a: int
    b: int
    b_from_a: np.ndarray
    weight: float


def components(num_nodes: int, edges: Sequence[Edge]) -> list[set[int]]:
    """Connected components of the graph, the one holding node 0 first."""
    adj: dict[int, set[int]] = {i: set() for i in range(num_nodes)}
    for e in edges:
        adj[e.a].add(e.b)
        adj[e.b].add(e.a)
    seen: set[int] = set()
    out = []
    for start in range(num_nodes):
        if start in seen:
            continue
        comp, stack = set(), [start]
        while stack:
            n = stack.pop()
            if n in comp:
                continue
            comp.add(n)
            stack.extend(adj[n] - comp)
        seen |= comp
        out.append(comp)
    return out


def require_connected(
    num_nodes: int, edges: Sequence[Edge], reference: int, camera_ids: Sequence[int], hint: str
) -> None:
    """:class:`CalibrationError` naming every camera not connected to ``reference``, with ``hint``."""
    comp = next(c for c in components(num_nodes, edges) if reference in c)
    missing = [camera_ids[i] for i in range(num_nodes) if i not in comp]
    if missing:
        names = ", ".join(str(m) for m in missing)
        raise CalibrationError(
            f"camera{'s' if len(missing) > 1 else ''} {names} share{'' if len(missing) > 1 else 's'} no observation "
            f"with camera {camera_ids[reference]} or any camera connected to it: {hint.format(cameras=names)}"
        )


def spanning_tree_poses(num_nodes: int, edges: Sequence[Edge], reference: int) -> np.ndarray:
    """float64[K,4,4] ``reference_from_camera`` chained along the maximum-weight spanning tree (Prim)."""
    adj: dict[int, list[tuple[int, np.ndarray, float]]] = {i: [] for i in range(num_nodes)}
    for e in edges:
        adj[e.a].append((e.b, e.b_from_a, e.weight))
        adj[e.b].append((e.a, invert(e.b_from_a), e.weight))
    poses = np.full((num_nodes, 4, 4), np.nan)
    poses[reference] = np.eye(4)
    heap: list[tuple[float, int, int, int]] = []
    counter = 0

    def push_from(node: int) -> None:
        nonlocal counter
        for other, _, w in adj[node]:
            if np.isnan(poses[other, 0, 0]):
                heapq.heappush(heap, (-w, counter, node, other))
                counter += 1

    push_from(reference)
    while heap:
        _, _, node, other = heapq.heappop(heap)
        if not np.isnan(poses[other, 0, 0]):
            continue
        other_from_node = next(m for o, m, _ in adj[node] if o == other)
        poses[other] = poses[node] @ invert(other_from_node)
        push_from(other)
    if np.isnan(poses).any():
        raise CalibrationError("pose graph: some cameras are not connected (call require_connected first)")
    return poses
