"""The body model behind joint rotations: rest pose, segments, twist references, K4ABT axes, Unity names.

Directions are written in the person's **anatomical frame** (right-handed): ``R`` the person's right,
``U`` up, ``B`` back (so ``L = -R`` left, ``D = -U`` down, ``F = -B`` front). The rest pose is a
T-pose: arms straight out to the sides, palms down, thumbs forward, legs straight down, feet forward.

* :data:`REST_DIRECTIONS`: the direction of each joint from its parent in the rest pose.
* :data:`SEGMENT_OVERRIDES`: a joint's rotation follows the bone from the joint to its first child;
  leaves copy their parent's. The head follows the incoming neck→head bone instead (its children,
  nose, eyes and ears, point forward and sideways).
* :data:`TWIST_REFERENCES`: what fixes the rotation about each bone (twist): vectors from
  neighbouring joints, each with its direction in the rest pose. ``("diff", a, b)`` is
  ``p[a] - p[b]``; ``("cross", a, b, c, d)`` is ``(p[b] - p[a]) × (p[d] - p[c])`` (a bend-plane
  normal: elbows and knees bend about it; the rest vector assumes a slight bend forward/back).
* :data:`K4ABT_AXES`: each K4ABT joint's own x, y, z axes in the rest pose, measured against the
  Body Tracking SDK's own orientations in the real dual recording of ``shared/data`` (the test
  ``test_k4abt_orientations_match_the_real_recording``): x lies along the bone (up the spine, down
  the right leg and up the left, towards the person's left on both arms and hands), z is the
  flexion axis of spine and legs (pointing left). The basis table of Microsoft's Unity sample
  (``basisJointMap``) gives the same bone axes but with 180° flips, because the sample feeds the
  SDK's right-handed quaternions to Unity unconverted and corrects with a flip. The ankle's axes
  follow the shin (:data:`K4ABT_SEGMENT_OF`; the SDK tilts them ~30° towards the foot), the foot's
  the foot; eyes and ears carry the head's (the SDK's differ by where the eyes look).
* :data:`UNITY_BONES`: K4ABT joint → Unity ``HumanBodyBones`` name (the names VMC receivers expect).

The tables are written with K4ABT joint names; :func:`canonical_names` maps another topology's joints
onto them (:data:`ALIASES`: Kinect v2 / NTU RGB+D), so rotations, BVH and VMC work for it too (its
joints without a K4ABT counterpart, and K4ABT-convention orientations, are not available).
"""

from __future__ import annotations

import numpy as np

R = np.array([1.0, 0.0, 0.0])
U = np.array([0.0, 1.0, 0.0])
B = np.array([0.0, 0.0, 1.0])
L, D, F = -R, -U, -B


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _sides(name: str, left: np.ndarray) -> dict[str, np.ndarray]:
    """``{NAME_LEFT: left, NAME_RIGHT: mirror(left)}`` (mirror flips the right/left component)."""
    mirrored = left * np.array([-1.0, 1.0, 1.0])
    return {f"{name}_LEFT": _unit(left), f"{name}_RIGHT": _unit(mirrored)}


REST_DIRECTIONS: dict[str, np.ndarray] = {
    "SPINE_NAVEL": U,
    "SPINE_CHEST": U,
    "NECK": U,
    "HEAD": U,
    "NOSE": _unit(F + 0.24 * U),
    **_sides("CLAVICLE", L + 5.8 * U),
    **_sides("SHOULDER", L),
    **_sides("ELBOW", L),
    **_sides("WRIST", L),
    **_sides("HAND", L),
    **_sides("HANDTIP", L),
    **_sides("THUMB", L + F),
    **_sides("HIP", L + 0.39 * D),
    **_sides("KNEE", D),
    **_sides("ANKLE", D),
    **_sides("FOOT", F),
    **_sides("EYE", F + 0.62 * U + 0.24 * L),
    **_sides("EAR", L + 1.1 * U),
}

#: joint → (from, to): the bone whose direction the joint's rotation follows, when not the default.
SEGMENT_OVERRIDES: dict[str, tuple[str, str]] = {"HEAD": ("NECK", "HEAD")}


def _diff(a: str, b: str, rest: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
    return ("diff", a, b), _unit(rest)


def _cross(a: str, b: str, c: str, d: str, rest: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
    return ("cross", a, b, c, d), _unit(rest)


def _limb_references() -> dict[str, list]:
    refs: dict[str, list] = {}
    for side, outward in (("LEFT", L), ("RIGHT", R)):
        s = f"_{side}"
        # Upper arm: the elbow's bend plane; straight out with the forearm bent forward, out × F.
        refs["SHOULDER" + s] = [_cross("SHOULDER" + s, "ELBOW" + s, "ELBOW" + s, "WRIST" + s, np.cross(outward, F))]
        # Forearm, wrist, hand: the thumb (forward with palms down).
        for joint in ("ELBOW", "WRIST", "HAND"):
            refs[joint + s] = [_diff("THUMB" + s, "WRIST" + s, F)]
        refs["CLAVICLE" + s] = [_diff("NECK", "SPINE_CHEST", U)]
        knee_bend = _cross("HIP" + s, "KNEE" + s, "KNEE" + s, "ANKLE" + s, np.cross(D, B))
        foot = _diff("FOOT" + s, "ANKLE" + s, F)
        refs["HIP" + s] = [knee_bend, foot]
        refs["KNEE" + s] = [foot, knee_bend]
        refs["ANKLE" + s] = [_diff("KNEE" + s, "ANKLE" + s, U)]
    return refs


TWIST_REFERENCES: dict[str, list] = {
    "PELVIS": [_diff("HIP_LEFT", "HIP_RIGHT", L)],
    "SPINE_NAVEL": [_diff("HIP_LEFT", "HIP_RIGHT", L), _diff("SHOULDER_LEFT", "SHOULDER_RIGHT", L)],
    "SPINE_CHEST": [_diff("SHOULDER_LEFT", "SHOULDER_RIGHT", L), _diff("CLAVICLE_LEFT", "CLAVICLE_RIGHT", L)],
    "NECK": [_diff("SHOULDER_LEFT", "SHOULDER_RIGHT", L), _diff("EAR_LEFT", "EAR_RIGHT", L)],
    "HEAD": [_diff("EAR_LEFT", "EAR_RIGHT", L), _diff("EYE_LEFT", "EYE_RIGHT", L), _diff("NOSE", "HEAD", F)],
    **_limb_references(),
}

# K4ABT joint axes (x, y, z) in the rest pose, by group; see the module doc for the source.
_AXES_BY_GROUP = {
    "spine": (U, F, L),
    "left_leg": (U, F, L),
    "right_leg": (D, B, L),
    "left_arm": (L, F, D),
    "right_arm": (L, B, U),
    "left_hand": (L, B, U),
    "right_hand": (L, F, D),
    "left_foot": (F, D, L),
    "right_foot": (B, U, L),
}
_GROUPS = {
    "spine": [
        "PELVIS",
        "SPINE_NAVEL",
        "SPINE_CHEST",
        "NECK",
        "HEAD",
        "NOSE",
        "EYE_LEFT",
        "EAR_LEFT",
        "EYE_RIGHT",
        "EAR_RIGHT",
    ],
    "left_leg": ["HIP_LEFT", "KNEE_LEFT", "ANKLE_LEFT"],
    "right_leg": ["HIP_RIGHT", "KNEE_RIGHT", "ANKLE_RIGHT"],
    "left_arm": ["CLAVICLE_LEFT", "SHOULDER_LEFT", "ELBOW_LEFT", "THUMB_LEFT"],
    "right_arm": ["CLAVICLE_RIGHT", "SHOULDER_RIGHT", "ELBOW_RIGHT", "THUMB_RIGHT"],
    "left_hand": ["WRIST_LEFT", "HAND_LEFT", "HANDTIP_LEFT"],
    "right_hand": ["WRIST_RIGHT", "HAND_RIGHT", "HANDTIP_RIGHT"],
    "left_foot": ["FOOT_LEFT"],
    "right_foot": ["FOOT_RIGHT"],
}
#: joint → float64[3,3] whose columns are the joint's x, y, z axes in the rest pose (anatomical frame).
K4ABT_AXES: dict[str, np.ndarray] = {
    joint: np.column_stack(_AXES_BY_GROUP[group]) for group, joints in _GROUPS.items() for joint in joints
}
#: K4ABT joints whose axes follow another joint's segment (the ankle's follow the shin).
K4ABT_SEGMENT_OF: dict[str, str] = {"ANKLE_LEFT": "KNEE_LEFT", "ANKLE_RIGHT": "KNEE_RIGHT"}

UNITY_BONES: dict[str, str] = {
    "PELVIS": "Hips",
    "SPINE_NAVEL": "Spine",
    "SPINE_CHEST": "Chest",
    "NECK": "Neck",
    "HEAD": "Head",
    "CLAVICLE_LEFT": "LeftShoulder",
    "SHOULDER_LEFT": "LeftUpperArm",
    "ELBOW_LEFT": "LeftLowerArm",
    "WRIST_LEFT": "LeftHand",
    "CLAVICLE_RIGHT": "RightShoulder",
    "SHOULDER_RIGHT": "RightUpperArm",
    "ELBOW_RIGHT": "RightLowerArm",
    "WRIST_RIGHT": "RightHand",
    "HIP_LEFT": "LeftUpperLeg",
    "KNEE_LEFT": "LeftLowerLeg",
    "ANKLE_LEFT": "LeftFoot",
    "FOOT_LEFT": "LeftToes",
    "HIP_RIGHT": "RightUpperLeg",
    "KNEE_RIGHT": "RightLowerLeg",
    "ANKLE_RIGHT": "RightFoot",
    "FOOT_RIGHT": "RightToes",
}


#: topology name → {its joint name: the K4ABT joint it corresponds to}.
ALIASES: dict[str, dict[str, str]] = {
    "kinect_v2_25": {
        "SpineBase": "PELVIS",
        "SpineMid": "SPINE_NAVEL",
        "SpineShoulder": "SPINE_CHEST",
        "Neck": "NECK",
        "Head": "HEAD",
        **{
            f"{v2}{side.title()}": f"{k4}_{side}"
            for side in ("LEFT", "RIGHT")
            for v2, k4 in (
                ("Shoulder", "SHOULDER"),
                ("Elbow", "ELBOW"),
                ("Wrist", "WRIST"),
                ("Hand", "HAND"),
                ("HandTip", "HANDTIP"),
                ("Thumb", "THUMB"),
                ("Hip", "HIP"),
                ("Knee", "KNEE"),
                ("Ankle", "ANKLE"),
                ("Foot", "FOOT"),
            )
        },
    }
}


def canonical_names(topology: object) -> list[str]:
    """The topology's joint names in K4ABT terms (unchanged when it has no entry in :data:`ALIASES`)."""
    aliases = ALIASES.get(getattr(topology, "name", ""), {})
    return [aliases.get(n, n) for n in topology.names]  # type: ignore[attr-defined]
