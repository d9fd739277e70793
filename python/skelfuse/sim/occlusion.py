"""Self-occlusion by ray casting: the body's limbs as capsules, the camera's line of sight to each joint.

A joint is occluded for a camera when the segment from the camera's centre to the joint passes
within a capsule's radius of the capsule's axis. Capsules the joint itself lies inside at rest
(its own limb, the torso for spine joints) never hide it: the tracker sees those joints through the
surface in front of them. Vectorised over frames, cameras, joints and capsules; frames are processed
in chunks to bound memory.
"""

from __future__ import annotations

import numpy as np

from .skeleton import JOINT_NAMES, J, REFERENCE_HEIGHT_MM, forward_kinematics, rest_offsets_mm

#: (joint a, joint b, radius mm at reference height): the body's solids.
CAPSULES: tuple[tuple[str, str, float], ...] = (
    ("PELVIS", "SPINE_NAVEL", 110.0), ("SPINE_NAVEL", "SPINE_CHEST", 115.0), ("SPINE_CHEST", "NECK", 95.0),
    ("HIP_LEFT", "HIP_RIGHT", 95.0), ("SHOULDER_LEFT", "SHOULDER_RIGHT", 65.0),
    ("HIP_LEFT", "SHOULDER_LEFT", 60.0), ("HIP_RIGHT", "SHOULDER_RIGHT", 60.0),
    ("NECK", "HEAD", 50.0), ("EAR_LEFT", "EAR_RIGHT", 80.0),
    ("SHOULDER_LEFT", "ELBOW_LEFT", 45.0), ("ELBOW_LEFT", "WRIST_LEFT", 38.0), ("WRIST_LEFT", "HANDTIP_LEFT", 32.0),
    ("SHOULDER_RIGHT", "ELBOW_RIGHT", 45.0), ("ELBOW_RIGHT", "WRIST_RIGHT", 38.0), ("WRIST_RIGHT", "HANDTIP_RIGHT", 32.0),
    ("HIP_LEFT", "KNEE_LEFT", 70.0), ("KNEE_LEFT", "ANKLE_LEFT", 48.0), ("ANKLE_LEFT", "FOOT_LEFT", 35.0),
    ("HIP_RIGHT", "KNEE_RIGHT", 70.0), ("KNEE_RIGHT", "ANKLE_RIGHT", 48.0), ("ANKLE_RIGHT", "FOOT_RIGHT", 35.0),
)  # fmt: skip
CAPSULE_A = np.array([J[a] for a, _, _ in CAPSULES])
CAPSULE_B = np.array([J[b] for _, b, _ in CAPSULES])
CAPSULE_RADIUS_MM = np.array([r for _, _, r in CAPSULES])
#: Frames per chunk of the vectorised test (memory ~ chunk × K × J × C × 3 floats).
CHUNK_FRAMES = 96
#: A joint within this multiple of a capsule's radius at rest counts as inside it (on its surface).
OWN_TOLERANCE = 1.1


def capsule_radii_mm(height_mm: float, radius_scale: float = 1.0) -> np.ndarray:
    """float64[C] capsule radii for a body of ``height_mm`` (``radius_scale``: fitted tracker tolerance)."""
    return CAPSULE_RADIUS_MM * (height_mm / REFERENCE_HEIGHT_MM) * radius_scale


def own_capsules(height_mm: float) -> np.ndarray:
    """bool[J,C]: capsules a joint lies on or inside at rest (they never occlude it)."""
    offsets = rest_offsets_mm(height_mm)
    eye = np.broadcast_to(np.eye(3), (1, len(JOINT_NAMES), 3, 3))
    rest, _ = forward_kinematics(offsets, eye, np.eye(3)[None], np.zeros((1, 3)))
    p = rest[0]
    a, b = p[CAPSULE_A], p[CAPSULE_B]
    ab = b - a
    s = np.clip(np.einsum("jcx,cx->jc", p[:, None] - a[None], ab) / np.sum(ab * ab, -1), 0, 1)
    closest = a[None] + s[..., None] * ab[None]
    inside = np.linalg.norm(p[:, None] - closest, axis=-1) <= OWN_TOLERANCE * capsule_radii_mm(height_mm)[None]
    endpoint = (np.arange(len(JOINT_NAMES))[:, None] == CAPSULE_A[None]) | (np.arange(len(JOINT_NAMES))[:, None] == CAPSULE_B[None])
    return inside | endpoint


def segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Closest distance between segments p1q1 and p2q2 (broadcast float[...,3]); Ericson §5.1.9."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.sum(d1 * d1, -1)
    e = np.sum(d2 * d2, -1)
    f = np.sum(d2 * r, -1)
    c = np.sum(d1 * r, -1)
    b = np.sum(d1 * d2, -1)
    denom = a * e - b * b
    s = np.where(denom > 1e-9 * a * e, np.clip((b * f - c * e) / np.where(denom > 0, denom, 1), 0, 1), 0.0)
    t = (b * s + f) / e
    s = np.where(t < 0, np.clip(-c / a, 0, 1), np.where(t > 1, np.clip((b - c) / a, 0, 1), s))
    t = np.clip(t, 0, 1)
    return np.linalg.norm(p1 + d1 * s[..., None] - p2 - d2 * t[..., None], axis=-1)


def occluded(joints_in_world_mm: np.ndarray, camera_centres_mm: np.ndarray, height_mm: float, radius_scale: float = 1.0) -> np.ndarray:
    """bool[T,K,J]: joint j hidden from camera k by another part of the body at frame t.

    joints_in_world_mm: float[T,J,3]; camera_centres_mm: float[K,3] (world mm), or float[T,K,3]
    when the cameras' viewpoints move (they do not here, but the test is general).
    """
    pos = np.asarray(joints_in_world_mm, dtype=np.float32)
    cams = np.asarray(camera_centres_mm, dtype=np.float32)
    if cams.ndim == 2:
        cams = np.broadcast_to(cams, (len(pos),) + cams.shape)
    radii = capsule_radii_mm(height_mm, radius_scale).astype(np.float32)
    own = own_capsules(height_mm)  # [J,C]
    out = np.empty((pos.shape[0], cams.shape[1], pos.shape[1]), dtype=bool)
    for start in range(0, len(pos), CHUNK_FRAMES):
        sl = slice(start, start + CHUNK_FRAMES)
        p = pos[sl]
        ca, cb = p[:, CAPSULE_A], p[:, CAPSULE_B]  # [t,C,3]
        ray_from = cams[sl][:, :, None, None, :]  # [t,K,1,1,3]
        ray_to = p[:, None, :, None, :]  # [t,1,J,1,3]
        dist = segment_distance(ray_from, ray_to, ca[:, None, None], cb[:, None, None])  # [t,K,J,C]
        hit = (dist < radii) & ~own[None, None]
        out[sl] = hit.any(-1)
    return out
