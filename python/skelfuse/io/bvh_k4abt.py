"""Motion capture → K4ABT: the 32 Azure Kinect joints from a BVH clip, for driving virtual cameras.

A :class:`RigMap` says, for one family of BVH skeletons, which BVH joint each K4ABT joint is, and
how to derive the ones the rig lacks (a point between two joints, or a bone extended past its
end). The face joints (NOSE, EYES, EARS) are always derived from the head: fixed offsets in the
head's own frame, turned with the head joint's global rotation. Positions are scaled to a person
of ``height_mm`` and put in a **y-down** K4A-style world frame: ``(x, -y, -z)`` of the Y-up file
(a 180° turn about x, so left stays left), floor at y = 0 (the lowest foot point of the clip),
first-frame pelvis at x = z = 0.

Rig maps exist for the four clips of ``shared/data/mocap_bvh``: CMU (cgspeed), the PyMO
affective-walk rig, MocapBank and Mixamo (``mixamorig:`` prefix stripped).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import NamedTuple, Sequence

import numpy as np

from ..errors import RecordingError
from .bvh import END_SUFFIX, BvhClip, read_bvh

#: Default standing height of the person the clip is scaled to (mm).
DEFAULT_HEIGHT_MM = 1750.0

#: Face points relative to K4ABT HEAD in the head frame (forward, up, left) in mm for a 1750 mm
#: person, where the Azure Kinect tracker puts them: |HEAD→NOSE| 172 mm, |HEAD→EYE| 155 mm,
#: |HEAD→EAR| 110 mm (the real dual recording's medians: 172–174, 154–156, 112–114 mm). The K4ABT
#: HEAD joint sits low in the skull, so the face is well ahead of and above it — the same geometry as
#: the simulator's skeleton (``skelfuse.sim.skeleton``; a test keeps the two equal).
FACE_OFFSETS_MM = {
    "NOSE": (167.0, 40.0, 0.0),
    "EYE_LEFT": (130.0, 80.0, 32.0),
    "EYE_RIGHT": (130.0, 80.0, -32.0),
    "EAR_LEFT": (0.0, 80.0, 75.0),
    "EAR_RIGHT": (0.0, 80.0, -75.0),
}

Rule = tuple  # ("lerp", a, b, f): a + f (b - a); ("extend", a, b, f): b + f (b - a)


@dataclass(frozen=True)
class RigMap:
    """How one BVH skeleton family maps onto K4ABT joints.

    joints: K4ABT name → BVH joint name (End Sites as ``<parent>_EndSite``). derived: K4ABT name →
    rule over already known K4ABT or BVH names. head: the BVH joint whose rotation turns the face.
    stand_ins: K4ABT names the skeleton family does not record at all — no joint of that body part
    is in the clip, and a rule only puts one where the skeleton needs a joint (a thumb on the
    fingers' axis). They keep the skeleton whole; a truth made from them is not a measurement.
    """

    name: str
    joints: dict[str, str]
    derived: dict[str, Rule] = field(default_factory=dict)
    head: str = "Head"
    left_hip: str = "LeftUpLeg"
    right_hip: str = "RightUpLeg"
    stand_ins: tuple[str, ...] = ()


def _sides(template: dict[str, str]) -> dict[str, str]:
    """Expand ``{"SHOULDER_*": "*Arm"}`` into both sides (``Left``/``Right``, ``L``/``R``)."""
    out = {}
    for k4, bvh in template.items():
        if "*" in k4:
            for side, prefix in (("LEFT", "Left"), ("RIGHT", "Right")):
                out[k4.replace("*", side)] = bvh.replace("*", prefix).replace("%", prefix[0])
        else:
            out[k4] = bvh
    return out


def _side_rules(template: dict[str, Rule]) -> dict[str, Rule]:
    out = {}
    for k4, rule in template.items():
        for side, prefix in (("LEFT", "Left"), ("RIGHT", "Right")):
            out[k4.replace("*", side)] = tuple(
                r.replace("*", side).replace("#", prefix) if isinstance(r, str) else r for r in rule
            )
    return out


_HEAD_CENTRE = {"HEAD": ("lerp", "Head", "Head" + END_SUFFIX, 0.5)}
#: For rigs whose collar joint sits on the spine or the neck (a zero-length K4ABT bone otherwise):
#: the sternal end of the clavicle, a fifth of the way from the neck to the shoulder.
_CLAVICLES = _side_rules({"CLAVICLE_*": ("lerp", "NECK", "SHOULDER_*", 0.2)})

RIG_MAPS: list[RigMap] = [
    RigMap(
        "cmu",
        _sides(
            {
                "PELVIS": "Hips",
                "SPINE_NAVEL": "Spine",
                "SPINE_CHEST": "Spine1",
                "NECK": "Neck1",
                "SHOULDER_*": "*Arm",
                "ELBOW_*": "*ForeArm",
                "WRIST_*": "*Hand",
                "HANDTIP_*": "*HandIndex1" + END_SUFFIX,
                "THUMB_*": "%Thumb" + END_SUFFIX,
                "HIP_*": "*UpLeg",
                "KNEE_*": "*Leg",
                "ANKLE_*": "*Foot",
                "FOOT_*": "*ToeBase",
            }
        ),
        # CMU's FingerBase sits on the wrist: put the hand half way to the finger tip.
        {**_HEAD_CENTRE, **_CLAVICLES, **_side_rules({"HAND_*": ("lerp", "WRIST_*", "HANDTIP_*", 0.5)})},
    ),
    RigMap(
        "mixamo",
        _sides(
            {
                "PELVIS": "Hips",
                "SPINE_NAVEL": "Spine1",
                "SPINE_CHEST": "Spine2",
                "NECK": "Neck",
                "CLAVICLE_*": "*Shoulder",
                "SHOULDER_*": "*Arm",
                "ELBOW_*": "*ForeArm",
                "WRIST_*": "*Hand",
                "HAND_*": "*HandMiddle1",
                "HANDTIP_*": "*HandMiddle3" + END_SUFFIX,
                "THUMB_*": "*HandThumb3" + END_SUFFIX,
                "HIP_*": "*UpLeg",
                "KNEE_*": "*Leg",
                "ANKLE_*": "*Foot",
                "FOOT_*": "*ToeBase",
            }
        ),
        {"HEAD": ("lerp", "Head", "HeadTop_End", 0.5)},
    ),
    RigMap(
        "mocapbank",
        _sides(
            {
                "PELVIS": "Hips",
                "SPINE_NAVEL": "Chest",
                "SPINE_CHEST": "Chest2",
                "NECK": "Neck",
                "SHOULDER_*": "*Shoulder",
                "ELBOW_*": "*Elbow",
                "WRIST_*": "*Wrist",
                "HANDTIP_*": "*Wrist" + END_SUFFIX,
                "HIP_*": "*Hip",
                "KNEE_*": "*Knee",
                "ANKLE_*": "*Ankle",
                "FOOT_*": "*Ankle" + END_SUFFIX,
            }
        ),
        {
            **_HEAD_CENTRE,
            **_CLAVICLES,
            **_side_rules(
                {"HAND_*": ("lerp", "WRIST_*", "HANDTIP_*", 0.45), "THUMB_*": ("lerp", "WRIST_*", "HANDTIP_*", 0.6)}
            ),
        },
        left_hip="LeftHip",
        right_hip="RightHip",
        # No hand joints: the thumb rule puts it on the line to the finger tips, where no thumb is.
        stand_ins=("THUMB_LEFT", "THUMB_RIGHT"),
    ),
    RigMap(
        "pymo_walk",
        _sides(
            {
                "PELVIS": "Hips",
                "SPINE_NAVEL": "Spine",
                "NECK": "LeftShoulder",
                "SHOULDER_*": "*Arm",
                "ELBOW_*": "*ForeArm",
                "WRIST_*": "*Hand",
                "HAND_*": "*Hand_End",
                "THUMB_*": "*HandThumb1" + END_SUFFIX,
                "HIP_*": "*UpLeg",
                "KNEE_*": "*Leg",
                "ANKLE_*": "*Foot",
                "FOOT_*": "*ToeBase",
            }
        ),
        # Both collar joints sit on the neck base; the Hand_End site coincides with Hand_End.
        {
            **_HEAD_CENTRE,
            **_CLAVICLES,
            "SPINE_CHEST": ("lerp", "SPINE_NAVEL", "NECK", 0.6),
            **_side_rules({"HANDTIP_*": ("extend", "WRIST_*", "HAND_*", 0.6)}),
        },
        # No fingers: the hand tips are the hand's line extended, not where the fingers are.
        stand_ins=("HANDTIP_LEFT", "HANDTIP_RIGHT"),
    ),
]


class K4abtMotion(NamedTuple):
    """positions_mm float32[T,32,3] (K4ABT joint order, y-down world, mm), frame_rate_hz, rig name,
    and the rig's ``stand_ins`` (K4ABT names of joints the clip does not record, see :class:`RigMap`)."""

    positions_mm: np.ndarray
    frame_rate_hz: float
    rig: str
    stand_ins: tuple[str, ...] = ()


def _strip(name: str) -> str:
    return name.split(":", 1)[-1]


def find_rig_map(clip: BvhClip, rig_maps: Sequence[RigMap] = RIG_MAPS) -> RigMap:
    """The first rig map all of whose BVH joints the clip has; :class:`RecordingError` if none fits."""
    from .. import K4ABT_32

    names = {_strip(n) for n in clip.names}
    k4abt = set(K4ABT_32.names)
    misses = []
    for rig in rig_maps:
        needed = set(rig.joints.values()) | {rig.head, rig.left_hip, rig.right_hip}
        needed |= {r for rule in rig.derived.values() for r in rule[1:3] if r not in k4abt}
        missing = sorted(needed - names)
        if not missing:
            return rig
        misses.append(f"{rig.name} (lacks {', '.join(missing[:4])}{'...' if len(missing) > 4 else ''})")
    raise RecordingError(f"{clip.path}: no K4ABT name map fits this BVH skeleton; tried {'; '.join(misses)}")


def bvh_to_k4abt(
    clip: BvhClip | str | os.PathLike[str],
    *,
    height_mm: float = DEFAULT_HEIGHT_MM,
    rig_map: RigMap | None = None,
) -> K4abtMotion:
    """K4ABT joint positions of a BVH clip (path or :class:`BvhClip`), scaled to ``height_mm``.

    Returns :class:`K4abtMotion` with positions float32[T,32,3] in mm in a y-down world frame
    (floor y = 0, first-frame pelvis at x = z = 0), the clip's frame rate and the joints it does not
    record (``stand_ins``).
    """
    from .. import K4ABT_32

    if not isinstance(clip, BvhClip):
        clip = read_bvh(clip)
    rig = rig_map or find_rig_map(clip)
    mm_per_unit = height_mm / _rest_height(clip)
    global_positions, global_rotations = clip.forward_kinematics()
    by_name = {_strip(n): global_positions[:, i] for i, n in enumerate(clip.names)}
    points = dict(by_name)
    for k4, bvh in rig.joints.items():
        points[k4] = by_name[bvh]
    for k4, rule in rig.derived.items():
        kind, a, b, f = rule
        pa, pb = points[a], points[b]
        points[k4] = pa + f * (pb - pa) if kind == "lerp" else pb + f * (pb - pa)
    head_rotation = global_rotations[:, [_strip(n) for n in clip.names].index(rig.head)]
    basis = _rest_basis(clip, rig)
    for k4, (fwd, up, left) in FACE_OFFSETS_MM.items():
        offset_units = (
            (fwd * basis[0] + up * basis[1] + left * basis[2]) * (height_mm / DEFAULT_HEIGHT_MM) / mm_per_unit
        )
        points[k4] = points["HEAD"] + np.einsum("tij,j->ti", head_rotation, offset_units)
    missing = [n for n in K4ABT_32.names if n not in points]
    if missing:
        raise RecordingError(f"{clip.path}: rig map {rig.name} leaves K4ABT joints {', '.join(missing)} undefined")
    positions = np.stack([points[n] for n in K4ABT_32.names], axis=1) * mm_per_unit
    return K4abtMotion(_to_world(positions).astype(np.float32), clip.frame_rate_hz, rig.name, tuple(rig.stand_ins))


def _rest_height(clip: BvhClip) -> float:
    rest = clip.rest_positions()
    height = float(rest[:, 1].max() - rest[:, 1].min())
    if not height > 0:
        raise RecordingError(f"{clip.path}: rest pose has no vertical extent; cannot scale to a height")
    return height


def _rest_basis(clip: BvhClip, rig: RigMap) -> np.ndarray:
    """Unit (forward, up, left) of the rest pose in file axes (Y up; left from the hips)."""
    rest = clip.rest_positions()
    stripped = [_strip(n) for n in clip.names]
    left = rest[stripped.index(rig.left_hip)] - rest[stripped.index(rig.right_hip)]
    up = np.array([0.0, 1.0, 0.0])
    left = left - up * (left @ up)
    if np.linalg.norm(left) < 1e-9:
        raise RecordingError(f"{clip.path}: left and right hips coincide in the rest pose")
    left /= np.linalg.norm(left)
    forward = np.cross(left, up)
    return np.stack([forward, up, left])


def _to_world(positions_yup: np.ndarray) -> np.ndarray:
    """Y-up file axes → y-down world (x, -y, -z), floor at y = 0, first pelvis at x = z = 0."""
    world = positions_yup * np.array([1.0, -1.0, -1.0])
    world[..., 1] -= world[..., 1].max()  # lowest point (largest y, y-down) on the floor
    world[..., [0, 2]] -= world[0, 0, [0, 2]]
    return world
