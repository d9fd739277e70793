"""Session arguments shared by ``skelfuse train`` and ``skelfuse evaluate``.

A session argument is a session file (``.mcap``, from ``skelfuse record`` / ``simulate`` /
``convert``) or a simulator spec ``sim:MOTION[:SECONDS[:SEED]]`` (motions joined by ``+`` play in
sequence; MOTION may be a ``.bvh`` motion-capture clip), simulated on the rig given by ``--sim-rig``.
"""

from __future__ import annotations

from ..errors import InputValueError

SPEC_HELP = (
    "session files (.mcap) or simulator specs sim:MOTION[:SECONDS[:SEED]] "
    "(e.g. sim:walk+squat:60:3; motions joined by + play in sequence; MOTION may be a .bvh clip)"
)


def rig_from_arg(value: str):
    """A ``--rig`` value: a rig file (``skelfuse calibrate``'s JSON) or a simulator rig's name
    (``paper3``, ``ring:N``, ``dual_real``); an error naming both kinds otherwise."""
    import os

    from ..rig import Rig

    if value.lower().endswith(".json") or os.path.exists(value):
        return Rig.load(value)
    from ..sim import make_rig

    try:
        return make_rig(value)
    except InputValueError as e:
        raise InputValueError(f"--rig {value}: expected a rig file (.json, from skelfuse calibrate) or a simulator rig name ({e})") from None


def load_session(arg: str, *, rig_path: str | None = None, sim_rig: str = "paper3"):
    """One :class:`~skelfuse.session.Session` from a file or a ``sim:`` spec; ``rig_path`` replaces its rig."""
    if arg.startswith("sim:"):
        session = _simulated(arg, rig_from_arg(rig_path) if rig_path else sim_rig)
    elif arg.lower().endswith(".mcap"):
        from ..io import read_session

        session = read_session(arg).to_session()
        if rig_path:
            session.rig = rig_from_arg(rig_path)
    else:
        raise InputValueError(f"{arg}: expected a .mcap session file or a sim:MOTION[:SECONDS[:SEED]] spec")
    if session.rig is None:
        raise InputValueError(f"{arg}: the session has no rig; pass --rig rig.json (from skelfuse calibrate)")
    return session


def _simulated(spec: str, rig):
    from ..sim import simulate

    parts = spec.split(":")[1:]
    if not parts or not parts[0] or len(parts) > 3:
        raise InputValueError(f"{spec}: expected sim:MOTION[:SECONDS[:SEED]]")
    try:
        seconds = float(parts[1]) if len(parts) > 1 else 30.0
        seed = int(parts[2]) if len(parts) > 2 else 0
    except ValueError as e:
        raise InputValueError(f"{spec}: SECONDS must be a number and SEED an integer ({e})") from None
    motion = parts[0] if parts[0].lower().endswith(".bvh") else parts[0].split("+")
    return simulate(rig, motion, seconds=seconds, seed=seed)
