"""The live system: capture nodes, the fusion server and its subscribers, over ZeroMQ.

* :class:`CaptureNode` + sources (:mod:`.sources`: simulator, replay, Azure Kinect) — ``skelfuse capture``;
* :class:`FusionServer` / :class:`ServerConfig` — ``skelfuse serve``;
* :class:`Subscriber` — receive fused skeletons (:class:`FusedMessage`);
* the pieces: :mod:`.clock` (per-node offset and drift), :mod:`.association` (several people,
  persistent ids), :mod:`.assignment` (Hungarian), One-Euro from :mod:`skelfuse.one_euro`, :mod:`.auth`,
  :mod:`.status`, :mod:`.published` (the fused frame's bytes). See ``docs/live.md``.
"""

from __future__ import annotations

from .capture import CaptureNode, CaptureStats
from .published import FusedMessage
from .server import FusionServer, ServerConfig
from .subscriber import Subscriber

__all__ = ["CaptureNode", "CaptureStats", "FusionServer", "ServerConfig", "Subscriber", "FusedMessage", "resolve_rig"]


def resolve_rig(spec: str):  # noqa: ANN201 - returns skelfuse.Rig
    """A rig from a rig file path, or a simulator rig name (``paper3``, ``ring:N``, ``dual_real``, ``single``)."""
    import os

    from ..rig import Rig

    if os.path.exists(spec) or spec.endswith(".json"):
        return Rig.load(spec)
    from ..sim import make_rig

    return make_rig(spec)
