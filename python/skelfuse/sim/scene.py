"""Where the person stands: the stage, and the ground truth of a motion played on it.

The *stage frame* has its origin on the floor at the stage centre, y down, and +z pointing from
the stage towards the cameras (a heading of 0 faces them). ``world = origin + R_y(yaw) · stage``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .motion import Channels, pose_from_channels
from .skeleton import J, feet_on_floor, forward_kinematics, rest_offsets_mm, rot_y


@dataclass(frozen=True)
class Stage:
    """The stage: ``origin_mm`` float64[3] world point on the floor, ``yaw_rad`` rotation about world y."""

    origin_mm: tuple[float, float, float]
    yaw_rad: float

    @property
    def floor_y_mm(self) -> float:
        return float(self.origin_mm[1])

    def world_from_stage_rotation(self) -> np.ndarray:
        return rot_y(np.float64(self.yaw_rad))


@dataclass
class BodyMotion:
    """Ground truth of a played motion.

    joints_in_world_mm: float64[T,32,3]; world_from_body: float64[T,3,3] (the pelvis frame: +x the
    person's right, +y down, +z forward), from which facing directions are read; stand_ins: names of
    joints the motion does not record (a clip without fingers), placed only to keep the body whole.
    """

    joints_in_world_mm: np.ndarray
    world_from_body: np.ndarray
    stand_ins: tuple[str, ...] = ()


def play_channels(ch: Channels, stage: Stage, height_mm: float) -> BodyMotion:
    """Forward kinematics of channels on the stage, feet kept on the floor."""
    local = pose_from_channels(ch)
    yaw = stage.yaw_rad + ch["heading"]
    world_from_heading = rot_y(yaw)
    stage_xz = np.stack([ch["x_mm"], np.zeros_like(ch["x_mm"]), ch["z_mm"]], axis=-1)
    root = np.asarray(stage.origin_mm) + stage_xz @ stage.world_from_stage_rotation().T
    pos, glob = forward_kinematics(rest_offsets_mm(height_mm), local, world_from_heading, root)
    pos = feet_on_floor(pos, stage.floor_y_mm, height_mm)
    # a standing person keeps the feet planted: the hips move, not the ankles
    mid_ankle = (pos[:, J["ANKLE_LEFT"]] + pos[:, J["ANKLE_RIGHT"]]) / 2
    slide = (mid_ankle - root) * np.array([1.0, 0.0, 1.0])
    pos -= (ch["feet_anchor"][:, None] * slide)[:, None, :]
    return BodyMotion(joints_in_world_mm=pos, world_from_body=glob[:, 0])
