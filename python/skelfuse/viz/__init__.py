"""A 3D view of a rig: cameras, each camera's skeleton and the fused skeleton, occluded joints marked.

* :func:`scene_from_session` → :class:`Scene` (world-frame arrays, one place for what is drawn);
* :mod:`.mpl` — matplotlib PNG / GIF (always available; Agg backend);
* :mod:`.rerun_view` — a rerun recording or live viewer (the optional extra ``viz``:
  ``pip install skelfuse[viz]``).
"""

from __future__ import annotations

from .scene import Scene, scene_from_fused_frames, scene_from_session

__all__ = ["Scene", "scene_from_session", "scene_from_fused_frames"]
