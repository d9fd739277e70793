"""Training-data recipes: simulated sessions of procedural motions mixed with real motion capture.

:func:`simulated_sessions` is the recipe ``benches/bench_training.py`` trains with (each built-in
motion alone, as many random sequences of three, optionally random poses): ``motions`` may also hold
``.bvh`` clips or folders of them, each clip played by the simulator in a session of its own
(``sf.sim.simulate(rig, clip)``, the skeleton mapped onto K4ABT by :func:`skelfuse.io.bvh_to_k4abt`).
With built-in motion names only, the sessions are exactly the ones the recipe made before clips
could be added (same plan, seconds and seeds), so measured results stay comparable.

The Bandai Namco clips (``shared/data/mocap_bvh_bandai_namco``, CC BY-NC 4.0: train and evaluate on
them in place, never bundle them or ship a model trained on them as the default without saying so)
split with :func:`bandai_namco_split` into training clips and held-out clips — whole motion kinds
and whole styles the training clips never show (``BANDAI_HELD_OUT_CONTENTS``, ``_STYLES``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import InputValueError

#: Frame rate of the recipe's sessions (the simulator's default).
FPS = 30
#: Seed offsets of the recipe's freestyle and clip sessions (procedural sessions use seed + index).
FREESTYLE_SEED_OFFSET, CLIP_SEED_OFFSET = 1000, 2000

#: Held out of training, for evaluation on motion the network never saw: two motion kinds (pointing
#: the way; one arm raised overhead — gestures no training clip makes) and the elderly style of both
#: datasets (a way of moving, not a motion kind). 47 of the 235 clips; the other 188 train.
BANDAI_HELD_OUT_CONTENTS = ("guide", "raise-up-left-hand")
BANDAI_HELD_OUT_STYLES = ("old", "elderly")


def motion_clips(motions: Sequence[str | os.PathLike]) -> tuple[list[str], list[str]]:
    """Split ``motions`` into built-in motion names and BVH clip paths (a folder → its ``*.bvh``, sorted,
    subfolders included). :class:`InputValueError` for a folder without clips or a missing ``.bvh``."""
    names: list[str] = []
    clips: list[str] = []
    for m in motions:
        path = Path(os.fspath(m))
        if path.is_dir():
            found = sorted(str(p) for p in path.rglob("*.bvh"))
            if not found:
                raise InputValueError(f"motions: folder {path} holds no .bvh clips")
            clips += found
        elif path.suffix.lower() == ".bvh":
            if not path.exists():
                raise InputValueError(f"motions: no such BVH clip {path}")
            clips.append(str(path))
        else:
            names.append(str(m))
    return names, clips


def simulated_sessions(
    rig,
    frames: int,
    motions: Sequence[str | os.PathLike],
    seed: int,
    freestyle_share: float = 0.0,
    *,
    real_share: float | None = None,
    rig_map=None,
) -> list:
    """Simulated training sessions totalling about ``frames`` frames (30 fps).

    motions: built-in motion names (``sf.sim.motion_names()``), ``.bvh`` clip paths and folders of
    clips, mixed freely. The plan: each motion name alone and, with three or more names, as many
    random sequences of three (seed ``seed``); each clip alone. ``freestyle_share`` of the frames
    go to sessions of the random-pose ``freestyle`` motion (one per motion name). The rest is split
    equally between the plan's sessions, or, with ``real_share``, that share of it equally between
    the clips and the remainder between the procedural sessions. A clip shorter than its session
    loops (see ``docs/simulator.md``). rig_map: the clips' K4ABT map when no built-in map fits
    (:func:`skelfuse.io.bvh_to_k4abt`). Seeds: procedural session i uses ``seed + i``, freestyle
    ``seed + 1000 + i``, clip j ``seed + 2000 + j``.
    """
    from ..sim import simulate

    names, clips = motion_clips(motions)
    if not names and not clips:
        raise InputValueError("motions: expected at least one motion name or BVH clip")
    if not 0.0 <= freestyle_share < 1.0:
        raise InputValueError(f"freestyle_share: expected 0 <= share < 1, got {freestyle_share}")
    if real_share is not None and not (0.0 < real_share <= 1.0 and clips and (names or real_share == 1.0)):
        raise InputValueError(
            f"real_share: expected 0 < share <= 1 with clips among the motions (and < 1 only with motion names too), got {real_share}"
        )
    rng = np.random.default_rng(seed)
    plan = [[m] for m in names]
    if len(names) >= 3:
        plan += [list(rng.choice(names, 3, replace=False)) for _ in range(len(names))]
    body_frames = frames * (1 - freestyle_share)
    if real_share is None:
        plan_seconds = clip_seconds = body_frames / FPS / (len(plan) + len(clips))
    else:
        plan_seconds = body_frames * (1 - real_share) / FPS / len(plan) if plan else 0.0
        clip_seconds = body_frames * real_share / FPS / len(clips)
    sessions = [simulate(rig, p, seconds=plan_seconds, seed=seed + i) for i, p in enumerate(plan)]
    sessions += [
        simulate(rig, c, seconds=clip_seconds, seed=seed + CLIP_SEED_OFFSET + j, rig_map=rig_map)
        for j, c in enumerate(clips)
    ]
    if freestyle_share > 0:
        count = max(len(names), 1)
        seconds = frames * freestyle_share / FPS / count
        sessions += [simulate(rig, "freestyle", seconds=seconds, seed=seed + FREESTYLE_SEED_OFFSET + i) for i in range(count)]
    return sessions


def bandai_namco_split(folder: str | os.PathLike) -> tuple[list[str], list[str]]:
    """(training clips, held-out clips) of the Bandai Namco clips under ``folder``, sorted paths.

    A clip is held out when its motion kind is in ``BANDAI_HELD_OUT_CONTENTS`` or its style in
    ``BANDAI_HELD_OUT_STYLES`` (file names ``dataset-N_{content}_{style}_{take}.bvh``).
    """
    _, clips = motion_clips([folder])
    train: list[str] = []
    held_out: list[str] = []
    for clip in clips:
        parts = Path(clip).stem.split("_")
        if len(parts) != 4:
            raise InputValueError(f"{clip}: expected a Bandai Namco name dataset-N_content_style_take.bvh")
        _, content, style, _ = parts
        (held_out if content in BANDAI_HELD_OUT_CONTENTS or style in BANDAI_HELD_OUT_STYLES else train).append(clip)
    return train, held_out
