"""The observation model of the Azure Kinect Body Tracking SDK, per camera and joint.

From the true joints in each camera's frame and what the camera can see, produce what the tracker
reports: confidence NONE (out of view/range, no body, a dropped frame, or a hand on the far side —
the SDK's habit, see below), LOW (occluded: the pose is predicted) or MEDIUM (observed); MEDIUM
positions with noise that grows with distance and is smoothed over time (AR(1)), on a skeleton whose
bones keep their length (the tracker fits one: the noise turns bones, it does not stretch them); LOW positions as
the tracker predicts them — the limb held at its last seen offset from its parent, relaxing towards
a rest pose, off by a per-occlusion error and drifting, not white noise; a hidden joint between seen
ones (a wrist behind the other forearm, its hand in view) is bridged between them instead, since the
tracker fits one skeleton to what it sees; whole-body mirrors when the person faces away (the tracker
takes the back for the front: labels swap *and* face, feet and knees turn to the camera); body-id changes.

The parameters live in :class:`TrackerModel`; the fitted values (``tracker_fit.json``) come from
:func:`skelfuse.sim.fit.fit_to_recording` (MEDIUM noise, NONE) and :func:`skelfuse.sim.lowfit.fit_low_model`
(LOW: which joints, how long, how far off) on the real dual recordings; ``TrackerModel.fitted(rig)`` loads
the LOW model fitted on another real rig (``tracker_fit_<rig>.json``, ``docs/simulator.md``).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from .._core import LOW, MEDIUM, NONE
from ..errors import InputValueError
from .skeleton import JOINT_NAMES, PARENTS, J, mirror_index
FIT_FILE = Path(__file__).with_name("tracker_fit.json")
#: The rig whose fit ``tracker_fit.json`` holds; other real rigs have ``tracker_fit_<rig>.json``.
DEFAULT_FIT_RIG = "bjarne_trial"
HAND_JOINTS = {"LEFT": ("HAND_LEFT", "HANDTIP_LEFT", "THUMB_LEFT"), "RIGHT": ("HAND_RIGHT", "HANDTIP_RIGHT", "THUMB_RIGHT")}
#: Joints whose spontaneous LOW the unfitted default model draws (tips of the limbs, the ears); the
#: fitted model has a share per joint (``low_joint_share``).
FLICKER_JOINTS = ("HANDTIP_LEFT", "HANDTIP_RIGHT", "THUMB_LEFT", "THUMB_RIGHT", "WRIST_LEFT", "WRIST_RIGHT",
                  "ANKLE_LEFT", "ANKLE_RIGHT", "FOOT_LEFT", "FOOT_RIGHT", "EAR_LEFT", "EAR_RIGHT")  # fmt: skip
#: Share of frames each of those joints is spontaneously LOW in the unfitted default.
DEFAULT_FLICKER_SHARE = 0.003
#: Distance at which ``medium_noise_mm`` holds (the real recording's subject distance, mm).
NOISE_REFERENCE_DISTANCE_MM = 2000.0


@dataclass
class TrackerModel:
    """Parameters of the observation model (units in the names; per-frame values are at 30 fps)."""

    #: σ per axis of MEDIUM noise at 2 m (mm), before the per-joint factor. Fitted: median disagreement.
    medium_noise_mm: float = 9.0
    #: Relative growth of that σ per metre beyond 2 m (assumed, from the depth noise's growth).
    noise_growth_per_m: float = 0.3
    #: Noise along the viewing axis (camera z) relative to across it. Fitted: the two views'
    #: disagreement along their optical axes against across them (sim.stats.depth_axis_ratio).
    depth_noise_factor: float = 1.0
    #: AR(1) coefficient of the noise per 30 fps frame (tracker smoothing). Fitted: lag-1 autocorrelation.
    noise_ar1: float = 0.8
    #: Per-joint multiplier of the noise σ (32 values, K4ABT order). Fitted: per-joint median disagreement.
    joint_noise_factor: list[float] = field(default_factory=lambda: [1.0] * len(JOINT_NAMES))
    #: σ of a reported bone's length about the true one (mm, AR(1) like the noise): the tracker fits a
    #: skeleton, so its noise moves joints, not bone lengths. Fitted: the recording's bones between two
    #: MEDIUM joints hold their length within a median 2.8 mm.
    bone_length_noise_mm: float = 4.0
    #: Capsule radius multiplier of the occlusion test (how much cover hides a joint). Assumed 1.
    occluder_radius_scale: float = 1.0
    #: σ per axis of the per-occlusion placement error of LOW joints from their first LOW frame (mm).
    #: Fitted: median disagreement with the other view's MEDIUM on a joint's first LOW frame.
    low_error_mm: float = 40.0
    #: Time constant (s) with which a held LOW limb relaxes to the rest pose (assumed).
    low_relax_s: float = 1.0
    #: Random-walk drift of a LOW prediction, σ per axis after one second (mm). Fitted: how the
    #: disagreement grows with the frames since the joint was last MEDIUM (ages ≥ 4 frames).
    low_drift_mm_per_sqrt_s: float = 15.0
    #: Per joint (32, K4ABT order): share of tracked frames it goes LOW without a geometric cause
    #: (the real tracker loses hand tips, feet, ankles and ears far more than the ray casting hides
    #: them). Fitted: each joint's LOW share.
    low_joint_share: list[float] = field(default_factory=lambda: [DEFAULT_FLICKER_SHARE if n in FLICKER_JOINTS else 0.0 for n in JOINT_NAMES])
    #: Mean length of a short LOW episode (frames at 30 fps). Fitted: the real LOW run lengths are a
    #: mixture of two geometric laws (many one-frame flickers, a tail of long losses).
    low_flicker_frames: float = 3.0
    #: Mean length of a long LOW episode (frames at 30 fps). Fitted: that mixture's second law.
    low_long_frames: float = 3.0
    #: Share of the spontaneous LOW time spent in long episodes. Fitted: that mixture's weight.
    low_long_share: float = 0.0
    #: P(hand joints NONE) per unit of the far hand's hiddenness (−lateral exposure). Fitted: NONE share.
    hand_none_slope: float = 0.86
    #: P(hand tip / thumb NONE | hand NONE). Fitted.
    hand_tip_none_ratio: float = 0.5
    #: Mean length of a hand-NONE run (frames). Fitted.
    hand_none_frames: float = 15.0
    #: Largest P(whole-body mirror) when the person faces straight away from a camera (assumed: the real
    #: sets never show one, their subjects face both cameras).
    swap_max: float = 0.8
    #: Facing (cos of the angle to the camera) below which swaps start (−0.34 = 110° away; assumed).
    swap_facing_below: float = -0.34
    #: Mean length of a swap episode (frames, assumed).
    swap_frames: float = 20.0
    #: A mirrored view turns the whole body (reflected through its coronal plane and relabelled: face
    #: and toes to the camera) rather than swapping the labels alone. Assumed, not measured: neither
    #: real rig shows a mirror. Off by default: the fuser's whole-body un-mirroring
    #: (``Fuser(fix_mirrored="whole_body")``) still misjudges a ring whose two back views mirror at
    #: once before it has a facing history, and frames of a turn (docs/learning.md, "Mirrored views").
    whole_body_mirrors: bool = False
    #: Body-id changes per minute while tracked (assumed; real id changes come with lost tracks).
    id_changes_per_min: float = 0.2
    #: Share of frames a camera drops. Fitted: timestamp gaps in the recording.
    drop_share: float = 0.0005
    #: Share of joints in view needed for the tracker to find the body at all.
    min_joints_in_view: float = 0.5

    @classmethod
    def fitted(cls, rig: str | None = None) -> "TrackerModel":
        """The model fitted on a real dual rig: ``None`` or ``"bjarne_trial"`` → ``tracker_fit.json``
        (or the defaults if absent); another rig (``"arne_flywheel"``) → ``tracker_fit_<rig>.json``,
        its LOW model and MEDIUM scale fitted on that rig's sets."""
        if rig is None or rig == DEFAULT_FIT_RIG:
            return cls.load(FIT_FILE) if FIT_FILE.exists() else cls()
        path = fit_file(rig)
        if not path.exists():
            have = sorted(p.stem.removeprefix("tracker_fit_") for p in FIT_FILE.parent.glob("tracker_fit_*.json"))
            raise InputValueError(f"no tracker model fitted on rig {rig!r}: expected {path.name}; fitted rigs: {[DEFAULT_FIT_RIG, *have]}")
        return cls.load(path)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> "TrackerModel":
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
        params = doc.get("params", doc)
        known = {f.name for f in fields(cls)}
        unknown = set(params) - known
        if unknown:
            raise InputValueError(f"{path}: unknown tracker model parameters {sorted(unknown)}")
        model = cls(**params)
        model.validate()
        return model

    def save(self, path: str | os.PathLike[str], provenance: dict | None = None) -> None:
        with open(path, "w", encoding="utf-8") as f:
            json.dump({"params": asdict(self), "provenance": provenance or {}}, f, indent=2)
            f.write("\n")

    def validate(self) -> None:
        for name in ("joint_noise_factor", "low_joint_share"):
            if len(getattr(self, name)) != len(JOINT_NAMES):
                raise InputValueError(f"{name}: expected {len(JOINT_NAMES)} values, got {len(getattr(self, name))}")
        if not all(0 <= v < 1 for v in self.low_joint_share):
            raise InputValueError(f"low_joint_share: expected shares in [0, 1), got {self.low_joint_share}")
        if not 0 <= self.low_long_share <= 1:
            raise InputValueError(f"low_long_share: expected a share in [0, 1], got {self.low_long_share}")
        if not 0 <= self.noise_ar1 < 1:
            raise InputValueError(f"noise_ar1: expected 0 <= value < 1, got {self.noise_ar1}")
        for name in ("medium_noise_mm", "low_error_mm", "low_relax_s", "low_flicker_frames", "low_long_frames", "hand_none_frames", "swap_frames"):
            if not getattr(self, name) > 0:
                raise InputValueError(f"{name}: expected a positive value, got {getattr(self, name)}")


def fit_file(rig: str) -> Path:
    """Where the model fitted on real rig ``rig`` lives (``tracker_fit.json`` for the default rig)."""
    return FIT_FILE if rig == DEFAULT_FIT_RIG else FIT_FILE.with_name(f"tracker_fit_{rig}.json")


@dataclass
class Observation:
    """What the simulation knows per frame t and camera k (inputs of :func:`observe`).

    joints_in_camera_mm: float64[T,K,J,3] truth in each camera's frame at its capture time;
    in_view / occluded: bool[T,K,J]; facing: float64[T,K] cos of the angle between the person's
    forward and the direction to the camera; hand_exposure: float64[T,K,2] (left, right) lateral
    exposure of each hand's side to the camera (−1: straight behind the body); rest_offset_in_camera_mm:
    float64[T,K,J,3] each joint's rest-pose offset from its parent, posed with the body's root
    orientation, in the camera frame (where a tracker's prior puts an unseen limb).
    """

    joints_in_camera_mm: np.ndarray
    in_view: np.ndarray
    occluded: np.ndarray
    facing: np.ndarray
    hand_exposure: np.ndarray
    rest_offset_in_camera_mm: np.ndarray


@dataclass
class TrackerOutput:
    """positions float32[T,K,J,3] camera mm; confidence uint8[T,K,J]; body_ids int64[T,K]; dropped bool[T,K]; swapped bool[T,K]."""

    positions: np.ndarray
    confidence: np.ndarray
    body_ids: np.ndarray
    dropped: np.ndarray
    swapped: np.ndarray


def persistent_flags(rng: np.random.Generator, p_on: np.ndarray, mean_run_frames: float) -> np.ndarray:
    """bool[T,...] two-state Markov chain along axis 0: P(on) ≈ ``p_on`` (float[T,...]), runs of mean length ``mean_run_frames``."""
    p = np.clip(np.asarray(p_on, dtype=np.float64), 0.0, 0.99)
    leave = 1.0 / max(mean_run_frames, 1.0)
    enter = np.clip(leave * p / (1 - p), 0, 1)
    u = rng.random(p.shape)
    out = np.empty(p.shape, dtype=bool)
    state = u[0] < p[0]
    out[0] = state
    for t in range(1, len(p)):
        state = np.where(state, u[t] >= leave, u[t] < enter[t])
        out[t] = state
    return out


def ar1(rng: np.random.Generator, shape: tuple[int, ...], phi: float) -> np.ndarray:
    """float64[shape] unit-variance AR(1) noise along axis 0 with coefficient ``phi``."""
    e = rng.standard_normal(shape)
    out = np.empty(shape)
    out[0] = e[0]
    innovation = np.sqrt(1 - phi * phi)
    for t in range(1, shape[0]):
        out[t] = phi * out[t - 1] + innovation * e[t]
    return out


def observe(obs: Observation, model: TrackerModel, fps: float, rng: np.random.Generator) -> TrackerOutput:
    """Apply the observation model; deterministic for the state of ``rng``."""
    truth = obs.joints_in_camera_mm
    t_count, k_count, j_count, _ = truth.shape
    per_frame = 30.0 / fps  # parameters are per 30 fps frame
    tracked = obs.in_view.mean(-1) >= model.min_joints_in_view
    conf = confidence_levels(obs, model, tracked, per_frame, rng)
    noisy = truth + medium_noise(truth, model, per_frame, rng)
    positions = predict_low(noisy, truth, conf, obs.rest_offset_in_camera_mm, model, fps, rng)
    positions = hold_bone_lengths(positions, truth, model, per_frame, rng)
    swapped = persistent_flags(
        rng,
        model.swap_max * np.clip((model.swap_facing_below - obs.facing) / (1 + model.swap_facing_below), 0, 1),
        model.swap_frames / per_frame,
    ) & tracked
    if model.whole_body_mirrors:
        positions, conf = mirror_whole_body(positions, conf, swapped, truth)
    else:
        positions, conf = mirror_labels(positions, conf, swapped)
    dropped = rng.random((t_count, k_count)) < model.drop_share
    lost = dropped | ~tracked
    conf[lost] = NONE
    positions[lost] = 0.0  # no body: the row is NONE; zeros keep consumers free of NaN
    return TrackerOutput(
        positions=positions.astype(np.float32),
        confidence=conf.astype(np.uint8),
        body_ids=body_ids(~lost, model.id_changes_per_min / 60.0 / fps, rng),
        dropped=dropped,
        swapped=swapped,
    )


def confidence_levels(obs: Observation, model: TrackerModel, tracked: np.ndarray, per_frame: float, rng: np.random.Generator) -> np.ndarray:
    """uint8[T,K,J] levels before swaps and drops."""
    conf = np.full(obs.in_view.shape, MEDIUM, dtype=np.uint8)
    conf[obs.occluded] = LOW
    conf[spontaneous_low(model, conf.shape, per_frame, rng)] = LOW
    for s, side in enumerate(("LEFT", "RIGHT")):
        hand, tip, thumb = (J[n] for n in HAND_JOINTS[side])
        p = np.clip(model.hand_none_slope * -obs.hand_exposure[:, :, s], 0, 0.95)
        run = model.hand_none_frames / per_frame
        hand_none = persistent_flags(rng, p, run)
        conf[:, :, hand][hand_none] = NONE
        for j in (tip, thumb):
            conf[:, :, j][hand_none & persistent_flags(rng, np.full(p.shape, model.hand_tip_none_ratio), run)] = NONE
    conf[~obs.in_view] = NONE
    conf[~tracked] = NONE
    return conf


def spontaneous_low(model: TrackerModel, shape: tuple[int, int, int], per_frame: float, rng: np.random.Generator) -> np.ndarray:
    """bool[T,K,J] LOW without a geometric cause: per joint its share, as short flickers or long
    losses, and every joint below a lost one lost with it."""
    share = np.asarray(model.low_joint_share, dtype=np.float64)[None, None, :]
    joints = np.nonzero(share[0, 0] > 0)[0]
    out = np.zeros(shape, dtype=bool)
    if len(joints) == 0:
        return out
    sub = (shape[0], shape[1], len(joints))
    for part, frames in ((1.0 - model.low_long_share, model.low_flicker_frames), (model.low_long_share, model.low_long_frames)):
        if part > 0:
            out[:, :, joints] |= persistent_flags(rng, np.broadcast_to(share[:, :, joints] * part, sub), frames / per_frame)
    # a lost joint takes the limb beyond it along (a LOW knee carries a LOW ankle and foot): with the
    # bones holding their length, a tip lost alone could never be further off than its bone is long
    for j in range(1, len(JOINT_NAMES)):  # parents come before their children
        out[:, :, j] |= out[:, :, PARENTS[j]]
    return out


def mirror_labels(positions: np.ndarray, conf: np.ndarray, swapped: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A tracker that swaps left and right labels where ``swapped`` (bool[T,K]), the body left where
    it is. positions float64[T,K,J,3], conf uint8[T,K,J]."""
    if not swapped.any():
        return positions, conf
    mirror = mirror_index()
    positions = np.where(swapped[..., None, None], positions[:, :, mirror], positions)
    conf = np.where(swapped[..., None], conf[:, :, mirror], conf)
    return positions, conf


def mirror_whole_body(positions: np.ndarray, conf: np.ndarray, swapped: np.ndarray, body: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A tracker that takes the back for the front, where ``swapped`` (bool[T,K]): every joint is
    reflected through the body's coronal plane (through the pelvis, spanned by the hips' left–right
    line and the spine), so face, feet and bent knees point to the camera instead of away, and the
    labels swap left for right (the joint on the camera's left is now called right). Reflection and
    relabelling together give a proper right-handed body, as a tracker reports; a label swap alone
    left the face and toes where they were. positions float64[T,K,J,3], conf uint8[T,K,J]; the plane
    is the body's as it is (``body``, the same shape: the true joints; default ``positions``), not
    as the noisy, guessed joints have it: a LOW hip hundreds of mm off would tilt the plane and
    throw the whole body a metre."""
    if not swapped.any():
        return positions, conf
    body = positions if body is None else body
    across = body[..., J["HIP_LEFT"], :] - body[..., J["HIP_RIGHT"], :]
    up = body[..., J["SPINE_CHEST"], :] - body[..., J["PELVIS"], :]
    normal = np.cross(across, up)  # forward or backward: the reflection does not care which
    normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-9)
    pelvis = body[..., J["PELVIS"], None, :]
    offset = positions - pelvis
    reflected = pelvis + offset - 2.0 * np.sum(offset * normal[..., None, :], axis=-1, keepdims=True) * normal[..., None, :]
    return mirror_labels(np.where(swapped[..., None, None], reflected, positions), conf, swapped)


def medium_noise(truth: np.ndarray, model: TrackerModel, per_frame: float, rng: np.random.Generator) -> np.ndarray:
    """float64[T,K,J,3] smoothed tracker noise (camera frame), σ growing with distance."""
    distance_m = np.linalg.norm(truth, axis=-1) / 1000.0
    growth = 1 + model.noise_growth_per_m * np.maximum(distance_m - NOISE_REFERENCE_DISTANCE_MM / 1000.0, -1.0)
    sigma = model.medium_noise_mm * np.asarray(model.joint_noise_factor)[None, None, :] * growth
    axis_scale = np.array([1.0, 1.0, model.depth_noise_factor])
    phi = model.noise_ar1**per_frame
    return ar1(rng, truth.shape, phi) * sigma[..., None] * axis_scale


def predict_low(noisy: np.ndarray, truth: np.ndarray, conf: np.ndarray, rest_offset: np.ndarray, model: TrackerModel, fps: float, rng: np.random.Generator) -> np.ndarray:
    """Positions where LOW/NONE joints are predicted from their parent, root first (float64[T,K,J,3]).

    A hidden joint is held at its last seen offset from its parent and relaxes to the rest pose —
    unless one of its children is seen (MEDIUM) in that view: then the tracker has the joints on both
    sides and bridges it at its true offset, off by the same per-occlusion error but not drifting
    (the real recording's bones hold their length within ~9 mm where one end is LOW; holding and
    relaxing there put a wrist 285 mm from the hand it carries).
    """
    out = noisy.copy()
    t_idx = np.arange(len(conf))[:, None]
    children = [[c for c in range(len(JOINT_NAMES)) if PARENTS[c] == j] for j in range(len(JOINT_NAMES))]
    for j in range(1, len(JOINT_NAMES)):
        unseen = conf[:, :, j] != MEDIUM
        if not unseen.any():
            continue
        p = PARENTS[j]
        bridged = unseen & (conf[:, :, children[j]] == MEDIUM).any(axis=-1) if children[j] else np.zeros_like(unseen)
        seen_offset = noisy[:, :, j] - noisy[:, :, p]
        # last frame the joint was seen (the hold), per camera; −1 before the first sighting
        last_seen = np.maximum.accumulate(np.where(~unseen, t_idx, -1), axis=0)
        k_idx = np.arange(conf.shape[1])[None, :]
        held = np.where((last_seen >= 0)[..., None], seen_offset[np.maximum(last_seen, 0), k_idx], truth[:, :, j] - truth[:, :, p])
        age_s = (t_idx - last_seen) / fps
        relax = np.exp(-age_s / model.low_relax_s)[..., None]
        offset = rest_offset[:, :, j] + (held - rest_offset[:, :, j]) * relax
        offset = np.where(bridged[..., None], truth[:, :, j] - truth[:, :, p], offset)
        # one placement error per occlusion run, whole from its first frame (the real guesses are
        # 48–64 mm off the other view's MEDIUM on their first LOW frame), plus a drift
        run_error = rng.standard_normal(conf.shape[:2] + (3,)) * model.low_error_mm
        error = run_error[np.maximum(last_seen, 0), k_idx]
        walk = np.cumsum(rng.standard_normal(conf.shape[:2] + (3,)) * model.low_drift_mm_per_sqrt_s / np.sqrt(fps), axis=0)
        drift = np.where(bridged[..., None], 0.0, walk - walk[np.maximum(last_seen, 0), k_idx])
        out[:, :, j] = np.where(unseen[..., None], out[:, :, p] + offset + error + drift, out[:, :, j])
    return out


def hold_bone_lengths(positions: np.ndarray, truth: np.ndarray, model: TrackerModel, per_frame: float, rng: np.random.Generator) -> np.ndarray:
    """The skeleton the tracker reports (float64[T,K,J,3]): root first, each joint moved along the line
    from its (already placed) parent to where the noise put it, to the true bone length plus an AR(1)
    length noise of σ ``bone_length_noise_mm``. A joint keeps its noise across its bone and inherits
    its parent's along it, so bone lengths hold as the real tracker's do (a median 2.8 mm off between
    two MEDIUM joints, where independent noise per joint gave 11 mm)."""
    out = positions.copy()
    length_noise = ar1(rng, truth.shape[:3], model.noise_ar1**per_frame) * model.bone_length_noise_mm
    for j in range(1, len(JOINT_NAMES)):  # parents come before their children
        p = PARENTS[j]
        bone = positions[:, :, j] - out[:, :, p]
        norm = np.linalg.norm(bone, axis=-1, keepdims=True)
        true_length = np.linalg.norm(truth[:, :, j] - truth[:, :, p], axis=-1, keepdims=True)
        length = np.maximum(true_length + length_noise[:, :, j, None], 0.0)
        out[:, :, j] = np.where(norm > 1e-6, out[:, :, p] + bone / np.maximum(norm, 1e-6) * length, positions[:, :, j])
    return out


def body_ids(tracked: np.ndarray, change_per_frame: float, rng: np.random.Generator) -> np.ndarray:
    """int64[T,K] tracker body ids: a new id each time a body is re-found, and at random changes; −1 when lost."""
    found = tracked & ~np.vstack([np.zeros((1, tracked.shape[1]), dtype=bool), tracked[:-1]])
    change = tracked & (rng.random(tracked.shape) < change_per_frame)
    ids = np.cumsum(found | change, axis=0)
    return np.where(tracked, ids, -1).astype(np.int64)
