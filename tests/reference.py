"""Plain-NumPy references the tests compare the Rust core against (written from the paper, not from
the Rust code)."""

from __future__ import annotations

import numpy as np


def normalize_reference(positions: np.ndarray, bone_lengths: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """Paper Eq. 2-3 on float64: N_child = N_parent + L * (P_child - P_parent)/|...|, then N -= N_root."""
    p = np.asarray(positions, dtype=np.float64)
    out = np.zeros_like(p)
    order = _root_first(parents)
    for c in order:
        par = parents[c]
        d = p[..., c, :] - p[..., par, :]
        n = np.linalg.norm(d, axis=-1, keepdims=True)
        unit = np.divide(d, n, out=np.zeros_like(d), where=n > 1e-6)
        out[..., c, :] = out[..., par, :] + bone_lengths[c] * unit
    return out


def _root_first(parents: np.ndarray) -> list[int]:
    depth = {}

    def d(j: int) -> int:
        if parents[j] < 0:
            return 0
        if j not in depth:
            depth[j] = d(int(parents[j])) + 1
        return depth[j]

    return sorted((j for j in range(len(parents)) if parents[j] >= 0), key=d)


def kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """4x4 rigid transform T minimising |T src - dst| (points [N,3]), float64."""
    src = np.asarray(src, np.float64)
    dst = np.asarray(dst, np.float64)
    cs, cd = src.mean(0), dst.mean(0)
    h = (src - cs).T @ (dst - cd)
    u, _, vt = np.linalg.svd(h)
    s = np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T))])
    r = vt.T @ s @ u.T
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = cd - r @ cs
    return m


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


def random_rig(rng: np.random.Generator, k: int) -> np.ndarray:
    """float64[k,4,4] random rigid transforms (mm)."""
    out = np.tile(np.eye(4), (k, 1, 1))
    for i in range(k):
        out[i, :3, :3] = random_rotation(rng)
        out[i, :3, 3] = rng.uniform(-3000, 3000, size=3)
    return out


def skeleton(rng: np.random.Generator, parents: np.ndarray, spread_mm: float = 150.0) -> np.ndarray:
    """A random tree-shaped skeleton float32[J,3] near (0, 0, 2500) mm with no degenerate bone."""
    j = len(parents)
    p = np.zeros((j, 3))
    for c in _root_first(parents):
        d = rng.normal(size=3)
        p[c] = p[parents[c]] + spread_mm * (0.3 + rng.uniform()) * d / np.linalg.norm(d)
    p[:, 2] += 2500.0
    return p.astype(np.float32)


def views_from_world(world: np.ndarray, world_from_camera: np.ndarray) -> np.ndarray:
    """float32[K,J,3]: the world skeleton seen in each camera's frame."""
    out = []
    for m in world_from_camera:
        inv = np.linalg.inv(m)
        out.append(world.astype(np.float64) @ inv[:3, :3].T + inv[:3, 3])
    return np.stack(out).astype(np.float32)
