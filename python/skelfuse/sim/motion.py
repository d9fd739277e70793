"""Procedural motions: joint-angle tracks over time, with natural timing, played on the skeleton.

A motion is a function ``(t_s float64[T], rng) -> dict channel -> float64[T]`` of local time in
seconds. Channels are angles in radians (the sign conventions are those of :func:`pose_from_channels`)
plus the root's horizontal offset on the stage (``x_mm``, ``z_mm``; stage frame: origin on the
floor at the stage centre, +z towards the cameras), ``heading`` (rad, 0 = facing the cameras) and
``feet_anchor`` (1: the root moves so the feet stay where they stand, as in a squat; 0: walking).
Channels a motion leaves out keep the idle standing pose, including a small postural sway.

Timing is natural: movements follow minimum-jerk profiles, each repetition's tempo and amplitude
vary by a few percent (seeded), gait follows the normal sagittal hip/knee curves.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..errors import InputValueError
from .skeleton import J, rot_x, rot_y, rot_z

SIDES = (("r", 1.0), ("l", -1.0))  # suffix, mirror sign m (+1 right, −1 left)
LIMB_CHANNELS = ("shoulder_flex", "shoulder_abd", "shoulder_horiz", "shoulder_rot", "elbow_flex", "wrist_flex",
                 "wrist_dev", "hip_flex", "hip_abd", "hip_rot", "knee_flex", "ankle_flex")  # fmt: skip
CHANNELS = ("x_mm", "z_mm", "heading", "feet_anchor", "pelvis_tilt", "trunk_flex", "trunk_side", "trunk_twist", "neck_flex",
            "head_yaw") + tuple(f"{c}_{s}" for c in LIMB_CHANNELS for s, _ in SIDES)  # fmt: skip
#: Seconds over which consecutive motions of a sequence cross-fade.
BLEND_S = 1.0
#: Relative spread (1 sigma) of tempo and amplitude between repetitions.
TEMPO_SPREAD, AMPLITUDE_SPREAD = 0.06, 0.08

Channels = dict[str, np.ndarray]
Motion = Callable[[np.ndarray, np.random.Generator], Channels]


def deg(x: float | np.ndarray) -> np.ndarray:
    return np.radians(x)


def min_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk 0→1 profile of normalised time ``s`` (clipped to [0, 1])."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


def bump(phase: np.ndarray, centre: float, width: float) -> np.ndarray:
    """Periodic Gaussian bump of a phase in cycles (period 1)."""
    d = (phase - centre + 0.5) % 1.0 - 0.5
    return np.exp(-0.5 * (d / width) ** 2)


def cycles(t_s: np.ndarray, period_s: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Repetition index and phase in [0, 1) for repetitions of jittered length around ``period_s``.

    Returns (index int64[T], phase float64[T]); the per-repetition amplitude factor is
    :func:`rep_amplitude` of the index.
    """
    n = int(np.ceil((t_s.max() - min(t_s.min(), 0.0)) / period_s)) + 3
    lengths = period_s * np.clip(1 + TEMPO_SPREAD * rng.standard_normal(n), 0.8, 1.2)
    starts = np.concatenate([[0.0], np.cumsum(lengths)]) + min(t_s.min(), 0.0)
    idx = np.clip(np.searchsorted(starts, t_s, side="right") - 1, 0, n - 1)
    return idx, (t_s - starts[idx]) / lengths[idx]


def rep_amplitude(index: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Per-repetition amplitude factors around 1 (seeded), indexed like :func:`cycles`' output."""
    factors = np.clip(1 + AMPLITUDE_SPREAD * rng.standard_normal(int(index.max()) + 1), 0.8, 1.2)
    return factors[index]


def envelope(phase: np.ndarray, rise: float, hold: float, fall: float) -> np.ndarray:
    """0→1→0 within one cycle: minimum-jerk rise over ``rise``, ``hold``, fall over ``fall`` (cycle shares)."""
    up = min_jerk(phase / rise)
    down = min_jerk((phase - rise - hold) / fall)
    return up * (1 - down)


# --------------------------------------------------------------------------------------- idle
#: Range of the relaxed wrist's bend (deg) that every motion's hands wander in unless it sets them: a
#: real wrist is never rigid with the forearm (the motion-capture clips bend 7–50°, ± 3–30°).
WRIST_RANGES_DEG = {"wrist_flex": (0, 30), "wrist_dev": (-5, 15)}


def idle(t_s: np.ndarray, rng: np.random.Generator) -> Channels:
    """Standing relaxed: arms slightly abducted, elbows soft, wrists bending a little now and then
    (between random targets in :data:`WRIST_RANGES_DEG`), slow postural sway (± ~10 mm)."""
    ch = {c: np.zeros_like(t_s) for c in CHANNELS}
    ch["feet_anchor"] = np.ones_like(t_s)
    f = rng.uniform(0.15, 0.35, size=2)
    ph = rng.uniform(0, 2 * np.pi, size=3)
    ch["x_mm"] = 10.0 * np.sin(2 * np.pi * f[0] * t_s + ph[0])
    ch["z_mm"] = 8.0 * np.sin(2 * np.pi * f[1] * t_s + ph[1])
    ch["trunk_side"] = deg(1.0) * np.sin(2 * np.pi * f[0] * t_s + ph[2])
    for s, _ in SIDES:
        ch[f"shoulder_abd_{s}"] = np.full_like(t_s, deg(8.0))
        ch[f"elbow_flex_{s}"] = np.full_like(t_s, deg(12.0))
        ch[f"shoulder_rot_{s}"] = np.full_like(t_s, deg(10.0))
    ch.update(wrists(t_s, rng, WRIST_RANGES_DEG))
    return ch


def wrists(t_s: np.ndarray, rng: np.random.Generator, ranges_deg: dict[str, tuple[float, float]]) -> Channels:
    """Both wrists wandering between random targets in ``ranges_deg`` (channels without the side suffix).

    Drawn from a child of ``rng`` (``Generator.spawn``), so adding the wrists changed no other
    channel's random draws: a seed gives the same body motion as before, with bending wrists.
    """
    child = rng.spawn(1)[0]
    rest = {"wrist_flex": 12.0} if "wrist_flex" in ranges_deg else None
    return {f"{c}_{s}": v for s, _ in SIDES for c, v in random_track(t_s, child, ranges_deg, rest).items()}


# --------------------------------------------------------------------------------------- gait
def gait(phase: np.ndarray, amplitude: float = 1.0) -> Channels:
    """Sagittal gait curves of one stride (phase in cycles, 0 = right heel strike)."""
    ch: Channels = {}
    for s, _m in SIDES:
        p = phase if s == "r" else phase + 0.5
        ch[f"hip_flex_{s}"] = amplitude * deg(10 + 18 * np.cos(2 * np.pi * p))
        ch[f"knee_flex_{s}"] = amplitude * deg(5 + 15 * bump(p, 0.12, 0.07) + 55 * bump(p, 0.70, 0.11))
        ch[f"ankle_flex_{s}"] = amplitude * deg(5 * np.sin(2 * np.pi * p))
        ch[f"shoulder_flex_{s}"] = amplitude * deg(3 - 15 * np.cos(2 * np.pi * p))
        ch[f"elbow_flex_{s}"] = deg(15 + amplitude * 10 * (1 - np.cos(2 * np.pi * p)) / 2)
    ch["trunk_twist"] = amplitude * deg(4 * np.cos(2 * np.pi * phase))
    return ch


def march(phase: np.ndarray, amplitude: float = 1.0) -> Channels:
    """Stepping in place: knees lifted alternately, arms swinging."""
    ch: Channels = {}
    for s, _m in SIDES:
        lift = bump(phase if s == "r" else phase + 0.5, 0.25, 0.12)
        ch[f"hip_flex_{s}"] = amplitude * deg(35 * lift)
        ch[f"knee_flex_{s}"] = amplitude * deg(65 * lift)
        ch[f"ankle_flex_{s}"] = amplitude * deg(-10 * lift)
        other = bump(phase if s == "l" else phase + 0.5, 0.25, 0.12)
        ch[f"shoulder_flex_{s}"] = amplitude * deg(20 * other - 8 * lift)
        ch[f"elbow_flex_{s}"] = deg(20 + amplitude * 25 * other)
    return ch


#: Figure-of-eight path on the stage (mm): x = A sin θ, z = B sin θ cos θ.
PATH_HALF_WIDTH_MM, PATH_HALF_DEPTH_MM = 900.0, 700.0
WALK_SPEED_MM_S, WALK_STRIDE_MM = 900.0, 1100.0


def walk(t_s: np.ndarray, rng: np.random.Generator) -> Channels:
    """Walking a figure-of-eight through the stage centre: two turns per loop, heading along the path."""
    theta = np.linspace(0, 2 * np.pi, 4001)
    px = PATH_HALF_WIDTH_MM * np.sin(theta)
    pz = PATH_HALF_DEPTH_MM * np.sin(theta) * np.cos(theta)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(px), np.diff(pz)))])
    speed = WALK_SPEED_MM_S * np.clip(1 + TEMPO_SPREAD * rng.standard_normal(), 0.85, 1.15)
    dist = speed * t_s
    s = dist % arc[-1]
    th = np.interp(s, arc, theta)
    x, z = PATH_HALF_WIDTH_MM * np.sin(th), PATH_HALF_DEPTH_MM * np.sin(th) * np.cos(th)
    dx, dz = PATH_HALF_WIDTH_MM * np.cos(th), PATH_HALF_DEPTH_MM * np.cos(2 * th)
    # heading: forward (sin h, 0, cos h) along the tangent; unwrap over whole loops.
    heading = np.unwrap(np.arctan2(dx, dz))
    ch = gait(dist / WALK_STRIDE_MM % 1.0)
    ch.update(x_mm=x, z_mm=z, heading=heading, feet_anchor=np.zeros_like(t_s))
    return ch


def walk_in_place(t_s: np.ndarray, rng: np.random.Generator) -> Channels:
    """Marching on the spot, about 1.1 s per stride."""
    idx, phase = cycles(t_s, 1.1, rng)
    return march(phase, 1.0)


def turn(t_s: np.ndarray, rng: np.random.Generator) -> Channels:
    """Turning around on the spot: 180° in ~2.5 s, a pause, back again (9 s per cycle)."""
    idx, phase = cycles(t_s, 9.0, rng)
    away = min_jerk(phase / 0.28) - min_jerk((phase - 0.5) / 0.28)
    heading = np.pi * away
    turning = bump(phase, 0.14, 0.08) + bump(phase, 0.64, 0.08)
    ch = march((t_s / 0.9) % 1.0, 0.6)
    ch = {k: v * turning for k, v in ch.items()}
    ch["heading"] = heading
    return ch


def squat(t_s: np.ndarray, rng: np.random.Generator) -> Channels:
    """Bodyweight squats, ~2.4 s each: hips back, trunk leaning, knees over the toes, heels down."""
    idx, phase = cycles(t_s, 2.4, rng)
    depth = envelope(phase, 0.42, 0.08, 0.42) * rep_amplitude(idx, rng)
    thigh, shank = deg(75) * depth, deg(31) * depth
    tilt = deg(20) * depth
    ch: Channels = {"pelvis_tilt": tilt, "trunk_flex": deg(20) * depth, "neck_flex": -deg(25) * depth}
    for s, _ in SIDES:
        ch[f"hip_flex_{s}"] = thigh + tilt
        ch[f"knee_flex_{s}"] = thigh + shank
        ch[f"ankle_flex_{s}"] = shank
        ch[f"shoulder_flex_{s}"] = deg(15) * depth
        ch[f"shoulder_abd_{s}"] = deg(10) + deg(5) * depth
        ch[f"elbow_flex_{s}"] = deg(12) + deg(20) * depth
    return ch


def arms(t_s: np.ndarray, rng: np.random.Generator) -> Channels:
    """Arm raises, 8 s per cycle: right forward, left sideways, both forward, both overhead."""
    idx, phase = cycles(t_s, 8.0, rng)
    quarter = np.minimum((phase * 4).astype(int), 3)
    env = envelope((phase * 4) % 1.0, 0.4, 0.15, 0.4) * rep_amplitude(idx, rng)
    ch = {f"{c}_{s}": np.zeros_like(t_s) for c in ("shoulder_flex", "shoulder_abd") for s, _ in SIDES}
    ch["shoulder_flex_r"] += np.where(quarter == 0, deg(165) * env, 0.0)
    ch["shoulder_abd_l"] += np.where(quarter == 1, deg(90) * env, 0.0)
    for s, _ in SIDES:
        ch[f"shoulder_flex_{s}"] += np.where(quarter == 2, deg(90) * env, 0.0)
        ch[f"shoulder_abd_{s}"] += np.where(quarter == 3, deg(160) * env, 0.0) + deg(8) * (1 - env)
    return ch


def reach(t_s: np.ndarray, rng: np.random.Generator) -> Channels:
    """Reaching across the body at chest height: right hand to the left, then left hand to the right (6 s)."""
    idx, phase = cycles(t_s, 6.0, rng)
    side = (phase >= 0.5)
    env = envelope((phase * 2) % 1.0, 0.35, 0.2, 0.35) * rep_amplitude(idx, rng)
    ch: Channels = {"trunk_twist": np.where(side, deg(20), -deg(20)) * env}
    for s, _ in SIDES:
        active = env * (side if s == "l" else ~side)
        ch[f"shoulder_flex_{s}"] = deg(80) * active
        ch[f"shoulder_horiz_{s}"] = deg(55) * active
        ch[f"elbow_flex_{s}"] = deg(12) + deg(8) * active
    return ch


def cross_legs(t_s: np.ndarray, rng: np.random.Generator) -> Channels:
    """Standing with the legs crossed, the left leg in front, then the right (8 s per cycle, the paper's Fig. 5)."""
    idx, phase = cycles(t_s, 8.0, rng)
    side = (phase >= 0.5)
    env = envelope((phase * 2) % 1.0, 0.25, 0.5, 0.25)
    ch: Channels = {}
    for s, _ in SIDES:
        crossing = env * (side if s == "r" else ~side)
        standing = env * (~side if s == "r" else side)
        ch[f"hip_abd_{s}"] = -deg(18) * crossing - deg(6) * standing
        ch[f"hip_flex_{s}"] = deg(8) * crossing + deg(6) * standing
        ch[f"knee_flex_{s}"] = deg(4) * crossing + deg(10) * standing
        ch[f"ankle_flex_{s}"] = deg(4) * standing
    return ch


def _held_arm_pose(flex: float, abd: float, rot: float, elbow: float, period_s: float) -> Motion:
    def motion(t_s: np.ndarray, rng: np.random.Generator) -> Channels:
        idx, phase = cycles(t_s, period_s, rng)
        env = envelope(phase, 0.17, 0.5, 0.17)
        ch: Channels = {}
        for s, _ in SIDES:
            ch[f"shoulder_flex_{s}"] = deg(flex) * env
            ch[f"shoulder_abd_{s}"] = deg(8) + deg(abd - 8) * env
            ch[f"shoulder_rot_{s}"] = deg(10) + deg(rot - 10) * env
            ch[f"elbow_flex_{s}"] = deg(12) + deg(elbow - 12) * env
        return ch

    return motion


#: The paper's occlusion cases (Fig. 4): hands behind the back, hands in front of the chest.
hands_behind_back = _held_arm_pose(flex=-50, abd=12, rot=45, elbow=75, period_s=7.0)
hands_chest = _held_arm_pose(flex=35, abd=15, rot=70, elbow=115, period_s=7.0)

# ------------------------------------------------------------------------------- freestyle
#: Anatomical ranges (degrees) the freestyle motion draws its targets from, per limb.
ARM_RANGES_DEG = {"shoulder_flex": (-60, 170), "shoulder_abd": (0, 150), "shoulder_horiz": (-20, 100),
                  "shoulder_rot": (-40, 90), "elbow_flex": (0, 140)}  # fmt: skip
#: Freestyle wrists: wider than the relaxed :data:`WRIST_RANGES_DEG`.
FREESTYLE_WRIST_RANGES_DEG = {"wrist_flex": (-30, 45), "wrist_dev": (-10, 20)}
TRUNK_RANGES_DEG = {"trunk_flex": (-15, 50), "trunk_side": (-20, 20), "trunk_twist": (-35, 35),
                    "neck_flex": (-30, 40), "head_yaw": (-60, 60)}  # fmt: skip
#: Seconds a freestyle target is held, and seconds the move to the next one takes (uniform ranges).
FREESTYLE_HOLD_S, FREESTYLE_MOVE_S = (0.2, 1.5), (0.5, 1.6)
#: Share of freestyle arm targets drawn near the relaxed pose instead of across the whole range.
FREESTYLE_REST_SHARE = 0.25


def knots(t_s: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random hold-then-move knots covering ``t_s``: (move start s float64[N], move length s float64[N])."""
    starts, lengths = [], []
    t = float(t_s[0]) - rng.uniform(0, sum(FREESTYLE_MOVE_S))
    while t < t_s[-1]:
        t += rng.uniform(*FREESTYLE_HOLD_S)
        starts.append(t)
        lengths.append(rng.uniform(*FREESTYLE_MOVE_S))
        t += lengths[-1]
    return np.array(starts), np.array(lengths)


def piecewise_min_jerk(t_s: np.ndarray, starts: np.ndarray, lengths: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Values that hold ``targets[i]`` and move to ``targets[i+1]`` over ``[starts[i], starts[i]+lengths[i]]``.

    targets: float64[N+1, C] (row 0 is the value before the first move) → float64[T, C].
    """
    i = np.clip(np.searchsorted(starts, t_s, side="right") - 1, -1, len(starts) - 1)
    before = targets[i + 1 - (i >= 0)]  # the target held before move i (row 0 before any move)
    after = targets[np.maximum(i, 0) + 1]
    s = np.where(i >= 0, min_jerk((t_s - starts[np.maximum(i, 0)]) / lengths[np.maximum(i, 0)]), 0.0)
    return before + (after - before) * s[:, None]


def random_track(t_s: np.ndarray, rng: np.random.Generator, ranges_deg: dict[str, tuple[float, float]],
                 rest_deg: dict[str, float] | None = None) -> Channels:
    """Channels of one limb moving as a unit between random targets drawn uniformly from ``ranges_deg``.

    A share :data:`FREESTYLE_REST_SHARE` of the targets lie near ``rest_deg`` (±10°) instead.
    """
    starts, lengths = knots(t_s, rng)
    names = list(ranges_deg)
    lo = np.array([ranges_deg[n][0] for n in names], dtype=float)
    hi = np.array([ranges_deg[n][1] for n in names], dtype=float)
    targets = rng.uniform(lo, hi, size=(len(starts) + 1, len(names)))
    if rest_deg is not None:
        rest = np.array([rest_deg.get(n, 0.0) for n in names])
        near = rng.random(len(targets)) < FREESTYLE_REST_SHARE
        targets[near] = np.clip(rest + rng.uniform(-10, 10, size=(int(near.sum()), len(names))), lo, hi)
    values = deg(piecewise_min_jerk(t_s, starts, lengths, targets))
    return {n: values[:, c] for c, n in enumerate(names)}


def random_legs(t_s: np.ndarray, rng: np.random.Generator) -> Channels:
    """Both legs between random standing poses: relaxed stance, squat of random depth, one leg lifted."""
    starts, lengths = knots(t_s, rng)
    n = len(starts) + 1
    names = [f"{c}_{s}" for c in ("hip_flex", "hip_abd", "hip_rot", "knee_flex", "ankle_flex") for s, _ in SIDES] + ["pelvis_tilt"]
    targets = np.zeros((n, len(names)))
    col = {c: i for i, c in enumerate(names)}
    for k in range(n):
        mode = rng.choice(["stand", "squat", "lift"], p=[0.45, 0.25, 0.30])
        for s, _ in SIDES:
            targets[k, col[f"hip_flex_{s}"]] = rng.uniform(-10, 15)
            targets[k, col[f"hip_abd_{s}"]] = rng.uniform(-15, 20)
            targets[k, col[f"hip_rot_{s}"]] = rng.uniform(-20, 20)
            targets[k, col[f"knee_flex_{s}"]] = rng.uniform(0, 15)
            targets[k, col[f"ankle_flex_{s}"]] = rng.uniform(-5, 10)
        if mode == "squat":
            depth, tilt = rng.uniform(0.2, 1.1), rng.uniform(0, 25)
            for s, _ in SIDES:
                thigh, shank = 75 * depth, 31 * depth
                targets[k, col[f"hip_flex_{s}"]] = thigh + tilt
                targets[k, col[f"knee_flex_{s}"]] = thigh + shank
                targets[k, col[f"ankle_flex_{s}"]] = shank
            targets[k, col["pelvis_tilt"]] = tilt
        elif mode == "lift":
            s = SIDES[int(rng.integers(2))][0]
            targets[k, col[f"hip_flex_{s}"]] = rng.uniform(-25, 95)
            targets[k, col[f"hip_abd_{s}"]] = rng.uniform(-15, 45)
            targets[k, col[f"knee_flex_{s}"]] = rng.uniform(0, 125)
            targets[k, col[f"ankle_flex_{s}"]] = rng.uniform(-30, 25)
    values = deg(piecewise_min_jerk(t_s, starts, lengths, targets))
    return {c: values[:, i] for i, c in enumerate(names)}


def freestyle(t_s: np.ndarray, rng: np.random.Generator) -> Channels:
    """Random poses in anatomical ranges: each arm, the legs and the trunk move independently between
    random targets (minimum-jerk moves of 0.5–1.6 s, holds of 0.2–1.5 s), turning on the spot now and
    then. Not a choreography: training data for a pose prior that is not one motion's."""
    ch: Channels = {}
    for s, _ in SIDES:
        arm = random_track(t_s, rng, ARM_RANGES_DEG, {"shoulder_abd": 8, "shoulder_rot": 10, "elbow_flex": 12})
        ch.update({f"{c}_{s}": v for c, v in arm.items()})
    ch.update(random_track(t_s, rng, TRUNK_RANGES_DEG, {}))
    ch.update(random_legs(t_s, rng))
    ch.update(wrists(t_s, rng, FREESTYLE_WRIST_RANGES_DEG))
    starts, lengths = knots(t_s, rng)
    turns = np.cumsum(np.concatenate([[rng.uniform(-180, 180)], rng.uniform(-120, 120, size=len(starts))]))
    ch["heading"] = deg(piecewise_min_jerk(t_s, starts, 2 * lengths, turns[:, None])[:, 0])
    return ch


MOTIONS: dict[str, Motion] = {
    "idle": lambda t, rng: {},
    "walk": walk,
    "walk_in_place": walk_in_place,
    "turn": turn,
    "squat": squat,
    "arms": arms,
    "reach": reach,
    "cross_legs": cross_legs,
    "hands_behind_back": hands_behind_back,
    "hands_chest": hands_chest,
    "freestyle": freestyle,
}


def motion_names() -> list[str]:
    """Names of the built-in motions."""
    return sorted(MOTIONS)


def sequence_channels(names: list[str], t_s: np.ndarray, rng: np.random.Generator) -> Channels:
    """Channels of the motions ``names`` played one after another, equal shares of ``t_s``, cross-faded."""
    for name in names:
        if name not in MOTIONS:
            raise InputValueError(f"motion {name!r}: unknown; expected one of {motion_names()} or a .bvh path")
    duration = float(t_s[-1] - t_s[0]) + (t_s[1] - t_s[0] if len(t_s) > 1 else 0.0)
    bounds = t_s[0] + duration * np.arange(len(names) + 1) / len(names)
    total = {c: np.zeros_like(t_s) for c in CHANNELS}
    weight_sum = np.zeros_like(t_s)
    prev_heading_end = 0.0
    for i, name in enumerate(names):
        w = np.ones_like(t_s)
        if i > 0:
            w *= min_jerk((t_s - bounds[i] + BLEND_S / 2) / BLEND_S)
        if i < len(names) - 1:
            w *= 1 - min_jerk((t_s - bounds[i + 1] + BLEND_S / 2) / BLEND_S)
        local = t_s - bounds[i]
        ch = idle(local, rng)
        ch.update(MOTIONS[name](local, rng))
        # continue the heading from where the previous motion left it (whole turns only)
        start = int(np.argmin(np.abs(local)))
        ch["heading"] = ch["heading"] + 2 * np.pi * np.round((prev_heading_end - ch["heading"][start]) / (2 * np.pi))
        end = int(np.argmin(np.abs(t_s - bounds[i + 1])))
        prev_heading_end = float(ch["heading"][min(end, len(t_s) - 1)])
        for c in CHANNELS:
            total[c] += w * ch[c]
        weight_sum += w
    return {c: v / weight_sum for c, v in total.items()}


def pose_from_channels(ch: Channels) -> np.ndarray:
    """float64[T,32,3,3] local joint rotations from channels (see the module docstring for the signs).

    Flexion raises a limb forwards; abduction moves it away from the midline; horizontal adduction
    (``shoulder_horiz``) swings a raised arm across the body; ``shoulder_rot`` is internal rotation;
    ``wrist_flex`` bends the hand the way the elbow bends the forearm, ``wrist_dev`` away from the
    midline (arms at rest); knee flexion bends the shank backwards; ``trunk_flex``/``pelvis_tilt`` lean the trunk forwards.
    """
    t_count = len(ch["heading"])
    local = np.broadcast_to(np.eye(3), (t_count, len(J), 3, 3)).copy()
    local[:, J["PELVIS"]] = rot_x(-ch["pelvis_tilt"])
    half_trunk = rot_x(-ch["trunk_flex"] / 2) @ rot_z(ch["trunk_side"] / 2) @ rot_y(ch["trunk_twist"] / 2)
    local[:, J["SPINE_NAVEL"]] = half_trunk
    local[:, J["SPINE_CHEST"]] = half_trunk
    local[:, J["NECK"]] = rot_x(-ch["neck_flex"]) @ rot_y(ch["head_yaw"])
    for s, m in SIDES:
        side = "RIGHT" if s == "r" else "LEFT"
        g = lambda c: ch[f"{c}_{s}"]  # noqa: E731, B023 - used within this iteration
        local[:, J[f"SHOULDER_{side}"]] = (
            rot_y(-m * g("shoulder_horiz")) @ rot_z(-m * g("shoulder_abd")) @ rot_x(g("shoulder_flex")) @ rot_y(-m * g("shoulder_rot"))
        )
        local[:, J[f"ELBOW_{side}"]] = rot_x(g("elbow_flex"))
        local[:, J[f"WRIST_{side}"]] = rot_x(g("wrist_flex")) @ rot_z(-m * g("wrist_dev"))
        local[:, J[f"HIP_{side}"]] = rot_z(-m * g("hip_abd")) @ rot_x(g("hip_flex")) @ rot_y(-m * g("hip_rot"))
        local[:, J[f"KNEE_{side}"]] = rot_x(-g("knee_flex"))
        local[:, J[f"ANKLE_{side}"]] = rot_x(g("ankle_flex"))
    return local
