"""Reading and writing skeleton recordings, matching cameras' frames, and the session file format.

* :class:`Recording` — one camera's stream (every body of every frame); :func:`main_person`.
* Readers: :func:`read_k4abt_csv` (Body Tracking SDK CSV export), :func:`read_offline_json` /
  :func:`write_offline_json` (the SDK's offline_processor), :func:`read_ntu_skeleton` (NTU RGB+D,
  Kinect v2), :func:`read_bvh` + :func:`bvh_to_k4abt` (motion capture → K4ABT joints).
* :func:`match_frames` — pair K recordings' frames by timestamp into a :class:`~skelfuse.session.Session`
  of one person, the same in every camera (:mod:`.people`: by world position with a rig, by rigid
  consistency of the body tracks without); :func:`match_people` — one session per person;
  :func:`streaming_matcher` — the same matcher fed frame by frame (live server).
* :class:`SessionWriter` / :func:`read_session` — the MCAP session format (``docs/session-format.md``).
* :func:`read_fused_csv` / :func:`read_fused_json` (``skelfuse export csv|json``, world frame) and
  :func:`read_simulated_npz` (``skelfuse simulate -o x.npz``, with truth and rig).
* :func:`read_any` / :func:`read_recordings` / :func:`write_recordings` — any format by file name
  (``.csv`` / ``.json`` sniffed for the fused layout).
"""

from __future__ import annotations

from .bvh import BvhClip, read_bvh
from .bvh_k4abt import RIG_MAPS, K4abtMotion, RigMap, bvh_to_k4abt
from .formats import detect_format, read_any, read_recordings, write_recordings
from .fused_tables import read_fused_csv, read_fused_json
from .k4abt_csv import read_k4abt_csv, write_k4abt_csv
from .matching import DEFAULT_TOLERANCE_US, match_frames, match_people, streaming_matcher
from .ntu import read_ntu_skeleton
from .offline_json import read_offline_json, write_offline_json
from .recording import Recording, main_person
from .sim_npz import read_simulated_npz
from .session_file import (
    FusedTrack,
    SessionFile,
    SessionWriter,
    TruncatedSessionWarning,
    read_session,
    write_session,
)

__all__ = [
    "Recording",
    "main_person",
    "read_k4abt_csv",
    "write_k4abt_csv",
    "read_any",
    "read_recordings",
    "write_recordings",
    "detect_format",
    "read_offline_json",
    "write_offline_json",
    "read_ntu_skeleton",
    "read_fused_csv",
    "read_fused_json",
    "read_simulated_npz",
    "read_bvh",
    "BvhClip",
    "bvh_to_k4abt",
    "K4abtMotion",
    "RigMap",
    "RIG_MAPS",
    "match_frames",
    "match_people",
    "streaming_matcher",
    "DEFAULT_TOLERANCE_US",
    "SessionWriter",
    "SessionFile",
    "FusedTrack",
    "TruncatedSessionWarning",
    "read_session",
    "write_session",
]
