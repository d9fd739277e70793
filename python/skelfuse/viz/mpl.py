"""matplotlib views of a :class:`~.scene.Scene`: one frame as a PNG, or an animated GIF.

Drawn with the world's up vertical: cameras as triangles with their viewing direction, each camera's
skeleton in its own colour (thin), the fused skeleton in black (thick), its observed joints green
and its occluded ones (no camera observed them) as red crosses.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from .scene import CAMERA_ARROW_MM, Scene

#: Most frames a GIF holds by default (longer scenes are subsampled): keeps files small and quick.
MAX_GIF_FRAMES = 90
VIEW_COLOURS = ("tab:blue", "tab:orange", "tab:purple", "tab:cyan", "tab:olive", "tab:pink", "tab:brown", "tab:gray")


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_basis(up: np.ndarray) -> np.ndarray:
    """float64[3,3] rows: two horizontal plot axes and up (world → plot coordinates)."""
    up = up / np.linalg.norm(up)
    axes = np.eye(3)
    h1 = axes[int(np.argmin(np.abs(axes @ up)))]
    h1 = h1 - np.dot(h1, up) * up
    h1 /= np.linalg.norm(h1)
    return np.stack([h1, np.cross(up, h1), up])


class _Drawer:
    def __init__(self, scene: Scene, title: str) -> None:
        self.plt = _plt()
        self.scene = scene
        self.title = title
        self.basis = plot_basis(scene.up)
        self.fig = self.plt.figure(figsize=(7, 6))
        self.ax = self.fig.add_subplot(projection="3d")
        points = [scene.fused_mm.reshape(-1, 3), scene.cameras_mm]
        everything = np.concatenate([p for p in points if len(p)]) @ self.basis.T
        everything = everything[np.all(np.isfinite(everything), axis=1)]
        centre = (everything.min(0) + everything.max(0)) / 2
        half = (everything.max(0) - everything.min(0)).max() / 2 + 200
        self.limits = [(c - half, c + half) for c in centre]

    def _p(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points, dtype=np.float64) @ self.basis.T

    def _skeleton(self, joints: np.ndarray, colour: str, width: float, label: str | None) -> None:
        p = self._p(joints)
        first = True
        for a, b in self.scene.bones:
            if np.all(np.isfinite(p[[a, b]])):
                self.ax.plot(*p[[a, b]].T, color=colour, linewidth=width, label=label if first else None)
                first = False

    def draw(self, t: int) -> None:
        s, ax = self.scene, self.ax
        ax.cla()
        for k in range(len(s.cameras_mm)):
            c = self._p(s.cameras_mm[k])
            tip = self._p(s.cameras_mm[k] + CAMERA_ARROW_MM * s.camera_forward[k])
            colour = VIEW_COLOURS[k % len(VIEW_COLOURS)]
            ax.scatter(*c, marker="^", s=80, color=colour)
            ax.plot(*np.stack([c, tip]).T, color=colour, linewidth=1)
            ax.text(*c, f" cam {s.camera_ids[k]}", color=colour, fontsize=8)
            if s.views_mm is not None:
                self._skeleton(s.views_mm[t, k], colour, 0.8, f"camera {s.camera_ids[k]}")
        self._skeleton(s.fused_mm[t], "black", 2.5, "fused")
        fused = self._p(s.fused_mm[t])
        seen = ~s.occluded[t] & np.all(np.isfinite(fused), axis=1)
        hidden = s.occluded[t] & np.all(np.isfinite(fused), axis=1)
        ax.scatter(*fused[seen].T, color="tab:green", s=12, label="observed")
        if hidden.any():
            ax.scatter(*fused[hidden].T, color="red", marker="x", s=40, label="occluded (predicted)")
        ax.set_xlim(*self.limits[0])
        ax.set_ylim(*self.limits[1])
        ax.set_zlim(*self.limits[2])
        ax.set_xlabel("mm")
        ax.set_ylabel("mm")
        ax.set_zlabel("up (mm)")
        seconds = (s.timestamps_us[t] - s.timestamps_us[0]) / 1e6 if s.timestamps_us[0] >= 0 else t
        ax.set_title(f"{self.title} — frame {t}, {seconds:.2f} s, {int(hidden.sum())} occluded joints", fontsize=9)
        ax.legend(loc="upper left", fontsize=7)


def render_png(scene: Scene, path: str | os.PathLike[str], frame: int | None = None, title: str = "skelfuse") -> int:
    """Draw one frame (default the middle one) to ``path``; returns the frame drawn."""
    t = scene.num_frames // 2 if frame is None else frame
    if not 0 <= t < scene.num_frames:
        from ..errors import InputValueError

        raise InputValueError(f"frame {t} is outside 0..{scene.num_frames - 1}")
    drawer = _Drawer(scene, title)
    drawer.draw(t)
    drawer.fig.savefig(os.fspath(path), dpi=100)
    drawer.plt.close(drawer.fig)
    return t


def render_gif(
    scene: Scene,
    path: str | os.PathLike[str],
    every: int | None = None,
    fps: float = 15.0,
    title: str = "skelfuse",
    progress: bool = True,
) -> int:
    """Animate every ``every``-th frame (default: at most :data:`MAX_GIF_FRAMES` frames) to a GIF;
    returns the number of frames written."""
    from matplotlib.animation import FuncAnimation, PillowWriter
    from tqdm import tqdm

    every = every or max(1, int(np.ceil(scene.num_frames / MAX_GIF_FRAMES)))
    frames = list(range(0, scene.num_frames, every))
    drawer = _Drawer(scene, title)
    bar = tqdm(total=len(frames), desc="gif", unit="frame", disable=not progress)

    def update(t: int) -> None:
        drawer.draw(t)
        bar.update()

    FuncAnimation(drawer.fig, update, frames=frames).save(os.fspath(path), writer=PillowWriter(fps=fps))
    bar.close()
    drawer.plt.close(drawer.fig)
    return len(frames)
