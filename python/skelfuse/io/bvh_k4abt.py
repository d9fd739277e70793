"""Motion capture → K4ABT: the 32 Azure Kinect joints from a BVH clip, for driving virtual cameras.

A :class:`RigMap` says, for one family of BVH skeletons, which BVH joint each K4ABT joint is, and
how to derive the ones the rig lacks (a point between two joints, or a bone extended past its
end). The face joints (NOSE, EYES, EARS) are always derived from the head: fixed offsets in the
head's own frame, turned with the head joint's global rotation. Positions are scaled to a person
of ``height_mm`` and put in a **y-down** K4A-style world frame: ``(x, -y, -z)`` of the Y-up file
(a 180° turn about x, so left stays left), floor at y = 0 (the lowest foot point of the clip),
first-frame pelvis at x = z = 0.

Rig maps exist for the four clips of ``shared/data/mocap_bvh``: CMU (cgspeed), the PyMO
affective-walk rig, MocapBank and Mixamo (``mixamorig:`` prefix stripped), and for the Bandai Namco
Research motion dataset (``shared/data/mocap_bvh_bandai_namco``, 22 nodes ``Hips`` … ``Toes_L``,
centimetres), and for skelfuse's own export (:mod:`skelfuse.export.bvh`: the 32 K4ABT joints under
their own names, read back as they were written: every joint from the file, face included, at the
file's own size — see :data:`SKELFUSE_EXPORT`). Another skeleton takes a map of one's own: ``bvh_to_k4abt(path, rig_map=...)`` (and
``sf.sim.simulate(..., rig_map=...)``) with a :class:`RigMap` or a dict K4ABT name → BVH joint name
(see :func:`as_rig_map`); a skeleton no map fits raises :class:`RecordingError` naming the K4ABT
joints that were not found.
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

#: ("lerp", a, b, f): a + f (b - a); ("extend", a, b, f): b + f (b - a) (a, b: K4ABT or BVH names);
#: ("local", joint, (x, y, z)): a point fixed in BVH ``joint``'s own frame, file units — a rigid part
#: the clip orients but has no joint for (a hand from the wrist's recorded rotation).
Rule = tuple


@dataclass(frozen=True)
class RigMap:
    """How one BVH skeleton family maps onto K4ABT joints.

    joints: K4ABT name → BVH joint name (End Sites as ``<parent>_EndSite``). derived: K4ABT name →
    rule over already known K4ABT or BVH names. head: the BVH joint whose rotation turns the face.
    stand_ins: K4ABT names the skeleton family does not record at all — no joint of that body part
    is in the clip, and a rule only puts one where the skeleton needs a joint (a thumb on the
    fingers' axis). They keep the skeleton whole; a truth made from them is not a measurement.

    For a skeleton whose all-zero pose is not a person standing upright facing forward (Bandai
    Namco's: every bone along its joint's own x axis), ``stature`` (standing height in file units)
    replaces the zero pose's height for scaling, and ``head_axes`` — the face's (forward, up, left)
    unit vectors in the ``head`` joint's own frame — replaces the zero pose's axes for the face.

    Face joints (NOSE, EYES, EARS) that ``joints`` names are read from the file, not put at the
    head's offsets. ``keeps_size``: the file is in millimetres, centimetres or metres of the person
    it was recorded from (skelfuse's own export): unless a ``height_mm`` is asked for, the unit is
    the one of those three that makes the zero pose a person's height, and the size is kept.
    """

    name: str
    joints: dict[str, str]
    derived: dict[str, Rule] = field(default_factory=dict)
    head: str = "Head"
    left_hip: str = "LeftUpLeg"
    right_hip: str = "RightUpLeg"
    stand_ins: tuple[str, ...] = ()
    stature: float | None = None
    head_axes: tuple[tuple[float, float, float], ...] | None = None
    keeps_size: bool = False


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
                r.replace("*", side).replace("#", prefix).replace("%", prefix[0]) if isinstance(r, str) else r
                for r in rule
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

#: Bandai Namco Research motion dataset (github.com/BandaiNamcoResearchInc/Bandai-Namco-Research-
#: Motiondataset, CC BY-NC 4.0): one retargeted character for every clip, centimetres. Its zero pose
#: lays every bone along its joint's x axis, so the standing height and the head's axes are stated:
#: in the standing frames of the normal-style clips the ``Head`` joint is 141 cm and the hip joints
#: 91–92 cm above the floor, which the simulator's K4ABT proportions (HEAD at 0.915 H, hips at 0.521 H)
#: read as 154 and 176 cm — the trunk is short for the legs; the map takes the mean, 165 cm. ``Head``
#: (6.5 cm above ``Neck``, the base of the skull) is K4ABT HEAD; its frame has x up, y forward, z left
#: (measured on standing frames of both datasets, within 15°). ``Hand_*`` is the wrist, and its
#: rotation is recorded (the hand bends 7–53° off the forearm in a wave), so HAND is a point on the
#: hand 105 mm (at 1750 mm) out along the wrist's x axis (−x on the right, where the bones point −x);
#: there are no fingers or thumbs: the finger tips continue the hand straight and the thumb is put
#: where a relaxed hand's thumb is (ahead of the hand, to the palm side) — stand-ins, not scored.
BANDAI_STATURE_CM = 165.0
_BANDAI_CM_PER_MM = BANDAI_STATURE_CM / DEFAULT_HEIGHT_MM
_BANDAI_HAND = 105.0 * _BANDAI_CM_PER_MM
#: Thumb in the wrist frame (along the hand, dorsal, forward), the simulator's rest thumb (95 mm along,
#: 30 mm to the palm side, 108 mm ahead at 1750 mm); the right wrist's frame is the left's negated.
_BANDAI_THUMB = (95.0 * _BANDAI_CM_PER_MM, -30.0 * _BANDAI_CM_PER_MM, 108.0 * _BANDAI_CM_PER_MM)
BANDAI_NAMCO = RigMap(
    "bandai_namco",
    _sides(
        {
            "PELVIS": "Hips",
            "SPINE_NAVEL": "Spine",
            "SPINE_CHEST": "Chest",
            "NECK": "Neck",
            "HEAD": "Head",
            "CLAVICLE_*": "Shoulder_%",
            "SHOULDER_*": "UpperArm_%",
            "ELBOW_*": "LowerArm_%",
            "WRIST_*": "Hand_%",
            "HIP_*": "UpperLeg_%",
            "KNEE_*": "LowerLeg_%",
            "ANKLE_*": "Foot_%",
            "FOOT_*": "Toes_%",
        }
    ),
    {
        "HAND_LEFT": ("local", "Hand_L", (_BANDAI_HAND, 0.0, 0.0)),
        "HAND_RIGHT": ("local", "Hand_R", (-_BANDAI_HAND, 0.0, 0.0)),
        **_side_rules({"HANDTIP_*": ("extend", "WRIST_*", "HAND_*", 115.0 / 105.0)}),
        "THUMB_LEFT": ("local", "Hand_L", _BANDAI_THUMB),
        "THUMB_RIGHT": ("local", "Hand_R", tuple(-v for v in _BANDAI_THUMB)),
    },
    head="Head",
    left_hip="UpperLeg_L",
    right_hip="UpperLeg_R",
    stand_ins=("HANDTIP_LEFT", "THUMB_LEFT", "HANDTIP_RIGHT", "THUMB_RIGHT"),
    stature=BANDAI_STATURE_CM,
    head_axes=((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
)
RIG_MAPS.append(BANDAI_NAMCO)


def _skelfuse_export_map() -> RigMap:
    from .. import K4ABT_32

    names = {n: n for n in K4ABT_32.names}
    return RigMap("skelfuse", names, head="HEAD", left_hip="HIP_LEFT", right_hip="HIP_RIGHT", keeps_size=True)


#: skelfuse's own BVH export (``skelfuse export bvh``, :func:`skelfuse.export.bvh.write_bvh`): the K4ABT
#: topology with the K4ABT joint names, every joint — the face too — a BVH joint of its own. Each is
#: read from the file as written, at the file's size (mm, cm or m: see ``keeps_size``), so a fused
#: skeleton reads back as it was fused up to the world frame (the file is in the person's own axes:
#: it comes back in the y-down frame of :func:`bvh_to_k4abt`, floor at y = 0, first pelvis at x = z = 0).
SKELFUSE_EXPORT = _skelfuse_export_map()
RIG_MAPS.append(SKELFUSE_EXPORT)

#: Millimetres per file unit that a ``keeps_size`` map tries: mm, cm, m.
_MM_PER_UNIT = (1.0, 10.0, 1000.0)
#: The height a zero pose is compared with to tell its unit (mm): a person's, any person's.
_PERSON_HEIGHT_MM = 1700.0


class K4abtMotion(NamedTuple):
    """positions_mm float32[T,32,3] (K4ABT joint order, y-down world, mm), frame_rate_hz, rig name,
    and the rig's ``stand_ins`` (K4ABT names of joints the clip does not record, see :class:`RigMap`)."""

    positions_mm: np.ndarray
    frame_rate_hz: float
    rig: str
    stand_ins: tuple[str, ...] = ()


def _strip(name: str) -> str:
    return name.split(":", 1)[-1]


#: The K4ABT joints a dict map may leave out, and the rules that then stand in for them: the
#: clavicles a fifth of the way from the neck to the shoulder (a derived joint, as for CMU), the hand
#: points on the forearm's line past the wrist (stand-ins: no hand rotation is read).
_DICT_DEFAULTS: dict[str, Rule] = {
    **_CLAVICLES,
    **_side_rules(
        {
            "HAND_*": ("extend", "ELBOW_*", "WRIST_*", 0.42),
            "HANDTIP_*": ("extend", "WRIST_*", "HAND_*", 115.0 / 105.0),
            "THUMB_*": ("lerp", "WRIST_*", "HANDTIP_*", 0.6),
        }
    ),
}

RigMapSpec = RigMap | dict


def as_rig_map(spec: RigMapSpec, name: str = "user") -> RigMap:
    """A :class:`RigMap` from a map of one's own: a :class:`RigMap` (returned as is) or a dict.

    The dict maps K4ABT joint names (``sf.K4ABT_32.names``) to the BVH joint of the clip that is that
    joint (``"PELVIS": "Hips"``; End Sites as ``<parent>_EndSite``; a ``prefix:`` is ignored), or to a
    rule (see ``Rule``: ``("lerp", "NECK", "SHOULDER_LEFT", 0.2)``). The face (NOSE, EYES, EARS) comes
    from HEAD turned with the HEAD joint's rotation (face joints the dict names are read from the
    file); the zero pose must stand upright facing forward, as most exporters write it (else build a :class:`RigMap` with ``stature`` and
    ``head_axes``). Left out, the clavicles are put a fifth of the way from NECK to SHOULDER, and the
    hand joints on the forearm's line past the wrist — marked as stand-ins (not scored); every other
    body joint must be given.
    """
    from .. import K4ABT_32
    from ..errors import InputValueError

    if isinstance(spec, RigMap):
        return spec
    if not isinstance(spec, dict):
        raise InputValueError(f"rig_map: expected a RigMap or a dict K4ABT name -> BVH joint name, got {type(spec).__name__}")
    known = set(K4ABT_32.names)
    unknown = sorted(k for k in spec if k not in known)
    if unknown:
        raise InputValueError(f"rig_map: {unknown} are not K4ABT joint names (expected names of sf.K4ABT_32.names)")
    bad = sorted(k for k, v in spec.items() if not isinstance(v, (str, tuple)))
    if bad:
        raise InputValueError(f"rig_map: {bad}: expected a BVH joint name or a rule tuple")
    joints = {k: _strip(v) for k, v in spec.items() if isinstance(v, str)}
    derived = {k: v for k, v in spec.items() if isinstance(v, tuple)}
    stand_ins = []
    for k4, rule in _DICT_DEFAULTS.items():
        if k4 not in spec:
            derived[k4] = rule
            if not k4.startswith("CLAVICLE"):
                stand_ins.append(k4)
    order = list(K4ABT_32.names)
    return RigMap(
        name,
        joints,
        derived,
        head=joints.get("HEAD", "Head"),
        left_hip=joints.get("HIP_LEFT", "LeftUpLeg"),
        right_hip=joints.get("HIP_RIGHT", "RightUpLeg"),
        stand_ins=tuple(sorted(stand_ins, key=order.index)),
    )


def _rule_inputs(rule: Rule) -> list[str]:
    return [rule[1]] if rule[0] == "local" else [rule[1], rule[2]]


def unresolved(rig: RigMap, bvh_names) -> tuple[dict[str, str], list[str]]:
    """What ``rig`` cannot place on a skeleton with joints ``bvh_names``: K4ABT name → why (the BVH
    joint it needs that is absent), and the BVH joints it needs besides (head, hips) that are absent."""
    from .. import K4ABT_32

    names = {_strip(n) for n in bvh_names}
    k4abt = set(K4ABT_32.names)
    known: set[str] = set(names)
    why: dict[str, str] = {}
    for k4, bvh in rig.joints.items():
        if bvh in names:
            known.add(k4)
        else:
            why[k4] = f"no joint {bvh!r}"
    for k4, rule in rig.derived.items():
        if rule[0] not in ("lerp", "extend", "local"):
            why[k4] = f"unknown rule {rule[0]!r}"
            continue
        absent = [r for r in _rule_inputs(rule) if r not in known]
        if absent:
            why[k4] = ", ".join(f"no {'K4ABT' if r in k4abt else 'joint'} {r!r}" for r in absent)
        else:
            known.add(k4)
    extra = sorted({rig.head, rig.left_hip, rig.right_hip} - names)
    for face in FACE_OFFSETS_MM:
        if face in rig.joints:
            continue
        if "HEAD" not in known or rig.head not in names:
            why[face] = f"no head joint {rig.head!r}" if rig.head not in names else "no K4ABT 'HEAD'"
    for k4 in K4ABT_32.names:
        if k4 not in known and k4 not in why and k4 not in FACE_OFFSETS_MM:
            why[k4] = "not in the map"
    return {k: why[k] for k in K4ABT_32.names if k in why}, extra


_HOW_TO_MAP = (
    "give a map of your own: sf.io.bvh_to_k4abt(path, rig_map={...}) or sf.sim.simulate(rig, path, rig_map={...}) "
    "with a dict K4ABT joint name -> BVH joint name (e.g. {'PELVIS': 'Hips', 'SPINE_NAVEL': 'Spine', ...}) "
    "or an sf.io.RigMap (docs/simulator.md)"
)


def find_rig_map(clip: BvhClip, rig_maps: Sequence[RigMap] = RIG_MAPS) -> RigMap:
    """The first rig map that places every K4ABT joint on the clip's skeleton.

    :class:`RecordingError` if none fits: the message names, for the closest map, the K4ABT joints it
    could not find (and the BVH joint each needs), the clip's joints, and how to give a map of one's own.
    """
    tried = []
    for rig in rig_maps:
        missing, extra = unresolved(rig, clip.names)
        if not missing and not extra:
            return rig
        tried.append((len(missing) + len(extra), rig, missing, extra))
    if not tried:
        raise RecordingError(f"{clip.path}: no K4ABT name map to try; {_HOW_TO_MAP}")
    _, best, missing, extra = min(tried, key=lambda t: t[0])
    summary = "; ".join(f"{rig.name} ({len(m)} of 32 K4ABT joints not found)" for _, rig, m, _ in tried)
    details = ", ".join(f"{k4} ({why})" for k4, why in missing.items())
    if extra:
        details += ("; " if details else "") + f"and it needs joints {', '.join(map(repr, extra))}"
    joints = ", ".join(n for n in clip.names if not n.endswith(END_SUFFIX))
    raise RecordingError(
        f"{clip.path}: no K4ABT name map fits this BVH skeleton; tried {summary}. "
        f"Closest, {best.name}: K4ABT joints not found: {details}. The clip's joints: {joints}. To use it, {_HOW_TO_MAP}"
    )


def bvh_to_k4abt(
    clip: BvhClip | str | os.PathLike[str],
    *,
    height_mm: float | None = None,
    rig_map: RigMapSpec | None = None,
) -> K4abtMotion:
    """K4ABT joint positions of a BVH clip (path or :class:`BvhClip`), scaled to ``height_mm``
    (default :data:`DEFAULT_HEIGHT_MM`; for a map that ``keeps_size``, such as skelfuse's own export,
    the default is the file's own size).

    Returns :class:`K4abtMotion` with positions float32[T,32,3] in mm in a y-down world frame
    (floor y = 0, first-frame pelvis at x = z = 0), the clip's frame rate and the joints it does not
    record (``stand_ins``). rig_map: the skeleton's map onto K4ABT joints — a :class:`RigMap` or a
    dict K4ABT name → BVH joint name (:func:`as_rig_map`); default: the first of ``RIG_MAPS`` that
    fits. A skeleton no map fits, or that a given map does not fit, raises :class:`RecordingError`
    listing the K4ABT joints not found.
    """
    from .. import K4ABT_32

    if not isinstance(clip, BvhClip):
        clip = read_bvh(clip)
    if rig_map is None:
        rig = find_rig_map(clip)
    else:
        rig = as_rig_map(rig_map)
        missing, extra = unresolved(rig, clip.names)
        if missing or extra:
            details = ", ".join(f"{k4} ({why})" for k4, why in missing.items())
            if extra:
                details += ("; " if details else "") + f"and it needs joints {', '.join(map(repr, extra))}"
            raise RecordingError(
                f"{clip.path}: rig map {rig.name} does not fit this BVH skeleton: K4ABT joints not found: {details}. "
                f"The clip's joints: {', '.join(n for n in clip.names if not n.endswith(END_SUFFIX))}"
            )
    if height_mm is None and rig.keeps_size:
        rest = _rest_height(clip)
        mm_per_unit = min(_MM_PER_UNIT, key=lambda unit: abs(np.log(rest * unit / _PERSON_HEIGHT_MM)))
        height_mm = DEFAULT_HEIGHT_MM  # face offsets are not used: the map reads the face from the file
    else:
        height_mm = DEFAULT_HEIGHT_MM if height_mm is None else height_mm
        mm_per_unit = height_mm / (rig.stature if rig.stature is not None else _rest_height(clip))
    global_positions, global_rotations = clip.forward_kinematics()
    stripped = [_strip(n) for n in clip.names]
    by_name = {n: global_positions[:, i] for i, n in enumerate(stripped)}
    points = dict(by_name)
    for k4, bvh in rig.joints.items():
        points[k4] = by_name[bvh]
    for k4, rule in rig.derived.items():
        if rule[0] == "local":
            j = stripped.index(rule[1])
            points[k4] = global_positions[:, j] + np.einsum("tij,j->ti", global_rotations[:, j], np.asarray(rule[2], float))
            continue
        kind, a, b, f = rule
        pa, pb = points[a], points[b]
        points[k4] = pa + f * (pb - pa) if kind == "lerp" else pb + f * (pb - pa)
    head_rotation = global_rotations[:, stripped.index(rig.head)]
    face = {k4: offset for k4, offset in FACE_OFFSETS_MM.items() if k4 not in rig.joints}
    if face:
        basis = np.asarray(rig.head_axes, float) if rig.head_axes is not None else _rest_basis(clip, rig)
    for k4, (fwd, up, left) in face.items():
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
    full = np.linalg.norm(left)
    left = left - up * (left @ up)
    if not np.linalg.norm(left) > max(0.2 * full, 1e-9):
        raise RecordingError(
            f"{clip.path}: left and right hips coincide seen from above in the zero pose (it does not stand "
            "upright): give a RigMap with stature= and head_axes= (like skelfuse.io.bvh_k4abt.BANDAI_NAMCO)"
        )
    left /= np.linalg.norm(left)
    forward = np.cross(left, up)
    return np.stack([forward, up, left])


def _to_world(positions_yup: np.ndarray) -> np.ndarray:
    """Y-up file axes → y-down world (x, -y, -z), floor at y = 0, first pelvis at x = z = 0."""
    world = positions_yup * np.array([1.0, -1.0, -1.0])
    world[..., 1] -= world[..., 1].max()  # lowest point (largest y, y-down) on the floor
    world[..., [0, 2]] -= world[0, 0, [0, 2]]
    return world
