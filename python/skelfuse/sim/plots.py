"""A picture of a simulated session: the rig from above with the person's path, and what each camera saw."""

from __future__ import annotations

import os

import numpy as np

from .cameras import rig_setup
from .skeleton import J


def plot_session(session, path: str | os.PathLike[str]) -> None:
    """PNG: top view (cameras, their horizontal field of view, the pelvis path) and per-camera confidence over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rig = session.rig
    modes, _stage = rig_setup(rig)
    fig, (top, conf_ax) = plt.subplots(1, 2, figsize=(14, 5.5), gridspec_kw={"width_ratios": [1, 1.6]})
    pelvis = session.truth[:, J["PELVIS"]]
    top.plot(pelvis[:, 0], pelvis[:, 2], "k-", lw=1, label="pelvis path (truth)")
    for k, (m, mode) in enumerate(zip(rig.world_from_camera, modes)):
        centre, axis = m[:3, 3], m[:3, 2]
        heading = np.arctan2(axis[0], axis[2])
        half = np.radians(mode.fov_h_deg / 2)
        reach = mode.max_range_mm
        for a in (heading - half, heading + half):
            top.plot([centre[0], centre[0] + reach * np.sin(a)], [centre[2], centre[2] + reach * np.cos(a)], color=f"C{k}", lw=0.8, alpha=0.6)
        top.plot(centre[0], centre[2], "o", color=f"C{k}", label=f"camera {rig.camera_ids[k]} ({mode.name})")
    top.set_aspect("equal")
    top.set_xlabel("world x (mm)")
    top.set_ylabel("world z (mm)")
    top.set_title("rig from above")
    top.legend(fontsize=7, loc="best")
    t_s = np.arange(session.num_frames) / float(session.metadata.get("fps", 30))
    for k in range(session.num_cameras):
        medium = (session.confidence[:, k] == 2).mean(-1)
        low = (session.confidence[:, k] == 1).mean(-1)
        conf_ax.plot(t_s, 100 * medium, color=f"C{k}", lw=1, label=f"camera {rig.camera_ids[k]}: MEDIUM")
        conf_ax.plot(t_s, 100 * low, color=f"C{k}", lw=1, ls="--", label=f"camera {rig.camera_ids[k]}: LOW")
    conf_ax.set_xlabel("time (s)")
    conf_ax.set_ylabel("share of the 32 joints (%)")
    conf_ax.set_ylim(-2, 102)
    conf_ax.set_title(f"what each camera reports — motion {session.metadata.get('motion', '?')}")
    conf_ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
