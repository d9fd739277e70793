"""Joint-name handling shared by the readers: find the topology a file's joint names belong to."""

from __future__ import annotations

import re
from typing import Any, Sequence

from ..errors import RecordingError

#: Spellings seen in the wild that mean the same joint (KINECT.md §1.1: the docs say SPINE_NAVAL).
JOINT_ALIASES = {"SPINENAVAL": "SPINENAVEL"}


def joint_key(name: str) -> str:
    """Case-, space- and underscore-insensitive key of a joint name (``Spine_Navel`` → ``SPINENAVEL``)."""
    key = re.sub(r"[^A-Z0-9]", "", name.upper())
    return JOINT_ALIASES.get(key, key)


def known_topologies() -> list[Any]:
    """The topologies the readers recognise, most common first."""
    from .. import K4ABT_32, KINECT_V2_25

    return [K4ABT_32, KINECT_V2_25]


def joint_indices(names: Sequence[str], topology: Any, source: str) -> list[int]:
    """Index in ``topology`` of every name in ``names``; unknown names raise :class:`RecordingError`."""
    index = {joint_key(n): i for i, n in enumerate(topology.names)}
    out = []
    for n in names:
        if joint_key(n) not in index:
            raise RecordingError(
                f"{source}: unknown joint name {n!r} for topology {topology.name} "
                f"(expected one of {', '.join(topology.names)})"
            )
        out.append(index[joint_key(n)])
    return out


def topology_for_names(names: Sequence[str], source: str) -> Any:
    """The known topology whose joints best cover ``names``; error if any name is unknown to all."""
    keys = {joint_key(n) for n in names}
    best = max(known_topologies(), key=lambda t: len(keys & {joint_key(n) for n in t.names}))
    joint_indices(names, best, source)  # raises naming the first unknown joint
    return best
