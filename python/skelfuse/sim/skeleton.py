"""The simulated body: a K4ABT 32-joint skeleton scaled from height, and its forward kinematics.

Frames. The *body frame* is K4A-like: +x the person's right, +y down, +z the person's forward;
the world is y-down too (gravity +y), so a body is placed by a yaw about y and a translation.
Units are millimetres and radians.

Bone lengths are anthropometric ratios of body height. They were taken as the median K4ABT bone
lengths of the real dual recording (a subject about 1.75 m tall, see ``docs/simulator.md``), which
agree with Drillis & Contini's segment ratios where the two define the same segment (thigh
0.245 H, shank 0.235–0.246 H, upper arm 0.17–0.186 H); the face and hand joints use the
tracker's own placements, which no anthropometric table has.
"""

from __future__ import annotations

import numpy as np

from .. import _core
from ..errors import InputValueError

#: K4ABT joint names in SDK order (KINECT.md §1.1); checked against ``sf.K4ABT_32`` in the tests.
JOINT_NAMES: tuple[str, ...] = (
    "PELVIS", "SPINE_NAVEL", "SPINE_CHEST", "NECK", "CLAVICLE_LEFT", "SHOULDER_LEFT", "ELBOW_LEFT",
    "WRIST_LEFT", "HAND_LEFT", "HANDTIP_LEFT", "THUMB_LEFT", "CLAVICLE_RIGHT", "SHOULDER_RIGHT",
    "ELBOW_RIGHT", "WRIST_RIGHT", "HAND_RIGHT", "HANDTIP_RIGHT", "THUMB_RIGHT", "HIP_LEFT", "KNEE_LEFT",
    "ANKLE_LEFT", "FOOT_LEFT", "HIP_RIGHT", "KNEE_RIGHT", "ANKLE_RIGHT", "FOOT_RIGHT", "HEAD", "NOSE",
    "EYE_LEFT", "EAR_LEFT", "EYE_RIGHT", "EAR_RIGHT",
)  # fmt: skip
#: Parent of each joint (root −1); parents precede children, so one pass in order does FK.
PARENTS: tuple[int, ...] = (
    -1, 0, 1, 2, 2, 4, 5, 6, 7, 8, 7, 2, 11, 12, 13, 14, 15, 14, 0, 18, 19, 20, 0, 22, 23, 24, 3, 26, 26, 26, 26, 26,
)  # fmt: skip
J = {name: i for i, name in enumerate(JOINT_NAMES)}

#: Height of the subject the offsets below were measured on (mm); offsets scale with height / this.
REFERENCE_HEIGHT_MM = 1750.0
#: Rest pose (standing, arms hanging): offset of each joint from its parent in the parent's frame
#: at rest, body frame, mm, for a left-side joint; right-side joints mirror x.
_REST_OFFSETS_LEFT_MM: dict[str, tuple[float, float, float]] = {
    "PELVIS": (0.0, 0.0, 0.0),
    "SPINE_NAVEL": (0.0, -190.0, -10.0),
    "SPINE_CHEST": (0.0, -152.0, -15.0),
    "NECK": (0.0, -229.0, 40.0),
    "CLAVICLE_LEFT": (-35.0, -193.0, 20.0),
    "SHOULDER_LEFT": (-150.0, 25.0, -10.0),
    "ELBOW_LEFT": (0.0, 298.0, 0.0),
    "WRIST_LEFT": (0.0, 250.0, 0.0),
    "HAND_LEFT": (0.0, 105.0, 10.0),
    "HANDTIP_LEFT": (0.0, 115.0, 0.0),
    "THUMB_LEFT": (30.0, 95.0, 108.0),
    "HIP_LEFT": (-90.0, 35.0, 0.0),
    "KNEE_LEFT": (0.0, 429.0, 0.0),
    "ANKLE_LEFT": (0.0, 412.0, 0.0),
    "FOOT_LEFT": (0.0, 70.0, 180.0),
    "HEAD": (0.0, -85.0, 20.0),
    "NOSE": (0.0, -40.0, 167.0),
    "EYE_LEFT": (-32.0, -80.0, 130.0),
    "EAR_LEFT": (-75.0, -80.0, 0.0),
}
#: Height above the floor of the lowest point under each foot joint when that joint carries weight (mm, at reference height).
SOLE_HEIGHT_MM = {"ANKLE_LEFT": 70.0, "ANKLE_RIGHT": 70.0, "FOOT_LEFT": 25.0, "FOOT_RIGHT": 25.0}
MIN_HEIGHT_MM, MAX_HEIGHT_MM = 1000.0, 2300.0


def rest_offsets_mm(height_mm: float = REFERENCE_HEIGHT_MM) -> np.ndarray:
    """float64[32,3]: each joint's offset from its parent at rest, body frame, for a person of ``height_mm``."""
    if not (MIN_HEIGHT_MM <= height_mm <= MAX_HEIGHT_MM):
        raise InputValueError(f"body height: expected {MIN_HEIGHT_MM:.0f}..{MAX_HEIGHT_MM:.0f} mm, got {height_mm}")
    out = np.zeros((len(JOINT_NAMES), 3))
    for i, name in enumerate(JOINT_NAMES):
        left_name = name.replace("_RIGHT", "_LEFT")
        x, y, z = _REST_OFFSETS_LEFT_MM[left_name]
        out[i] = (-x if name.endswith("_RIGHT") else x, y, z)
    return out * (height_mm / REFERENCE_HEIGHT_MM)


def mirror_index() -> np.ndarray:
    """int64[32]: for each joint the index of its left/right counterpart (itself on the midline):
    the K4ABT topology's own twin table."""
    return np.asarray(_core.K4ABT_32.twins, dtype=np.int64)


def rot_x(angle: np.ndarray) -> np.ndarray:
    """float64[...,3,3] rotations about x by ``angle`` (rad)."""
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([o, z, z, z, c, -s, z, s, c], -1).reshape(*np.shape(c), 3, 3)


def rot_y(angle: np.ndarray) -> np.ndarray:
    """float64[...,3,3] rotations about y (the vertical, y down) by ``angle`` (rad)."""
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([c, z, s, z, o, z, -s, z, c], -1).reshape(*np.shape(c), 3, 3)


def rot_z(angle: np.ndarray) -> np.ndarray:
    """float64[...,3,3] rotations about z by ``angle`` (rad)."""
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(*np.shape(c), 3, 3)


def forward_kinematics(offsets_mm: np.ndarray, local_rotations: np.ndarray, world_from_body_rotation: np.ndarray, root_in_world_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions from local rotations.

    offsets_mm: float64[J,3] rest offsets; local_rotations: float64[T,J,3,3], each joint's rotation
    relative to its parent (applied to the offsets of its children); world_from_body_rotation:
    float64[T,3,3]; root_in_world_mm: float64[T,3]. Returns (positions float64[T,J,3] world mm,
    global rotations float64[T,J,3,3] world-from-joint).
    """
    t_count, j_count = local_rotations.shape[:2]
    glob = np.empty((t_count, j_count, 3, 3))
    pos = np.empty((t_count, j_count, 3))
    glob[:, 0] = world_from_body_rotation @ local_rotations[:, 0]
    pos[:, 0] = root_in_world_mm
    for j in range(1, j_count):
        p = PARENTS[j]
        pos[:, j] = pos[:, p] + glob[:, p] @ offsets_mm[j]
        glob[:, j] = glob[:, p] @ local_rotations[:, j]
    return pos, glob


def feet_on_floor(positions_mm: np.ndarray, floor_y_mm: float, height_mm: float) -> np.ndarray:
    """Shift each frame vertically so the lowest foot point touches the floor (y down: largest y).

    positions_mm: float64[T,J,3] world mm; returns a shifted copy.
    """
    scale = height_mm / REFERENCE_HEIGHT_MM
    lowest = np.max(
        np.stack([positions_mm[:, J[n], 1] + h * scale for n, h in SOLE_HEIGHT_MM.items()], axis=1), axis=1
    )
    out = positions_mm.copy()
    out[:, :, 1] += (floor_y_mm - lowest)[:, None]
    return out
