"""The rig: where every camera is in the world frame.

A rig holds, per camera, an integer id and ``world_from_camera``: a 4×4 rigid transform (rotation +
translation in **millimetres**) that maps a point in that camera's depth frame (+x right, +y down,
+z forward, K4A convention) into the rig's world frame. Optional per-camera fields record how the
rig was made (serial, colour↔depth extrinsics used, sync role, residuals).

The rig file is JSON (``docs/formats.md``)::

    {"format": "skelfuse-rig", "version": 1, "world_frame": "camera:0", "method": "chessboard",
     "created": "2026-12-12T17:00:00Z", "residuals": {...}, "metadata": {...},
     "cameras": [{"id": 0, "serial": "000583592412", "world_from_camera": [[...4 rows...]],
                  "depth_from_color": [[...]] | null, "sync_role": "master", "depth_delay_us": 0,
                  "residuals": {...}}, ...]}
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .errors import RigError

RIG_FORMAT = "skelfuse-rig"
RIG_VERSION = 1
#: Largest allowed deviation of R^T R from identity (max abs element) for a rotation block.
ORTHONORMAL_TOLERANCE = 1e-4
#: Largest |translation| component of a rig transform, mm (100 m). Depth cameras see a person up to
#: about 6 m away, so the cameras of one rig are a room apart, not 100 m; a larger value is a
#: corrupt or hand-typed file (1e30), and would lose every millimetre of a joint in float32.
MAX_TRANSLATION_MM = 1e5


def check_rigid(matrix: np.ndarray, what: str = "transform") -> np.ndarray:
    """Return ``matrix`` as float64[4,4] if it is a rigid transform, else raise :class:`RigError`."""
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (4, 4):
        raise RigError(f"{what}: expected a 4x4 matrix, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise RigError(f"{what}: contains NaN or inf")
    if np.max(np.abs(m[:3, 3])) > MAX_TRANSLATION_MM:
        raise RigError(
            f"{what}: translation {m[:3, 3].tolist()} mm: expected millimetres within ±{MAX_TRANSLATION_MM:g} "
            f"(100 m; depth cameras of one rig are a room apart)"
        )
    if np.max(np.abs(m[3] - [0.0, 0.0, 0.0, 1.0])) > 1e-9:
        raise RigError(f"{what}: last row must be [0, 0, 0, 1], got {m[3].tolist()}")
    r = m[:3, :3]
    dev = float(np.max(np.abs(r.T @ r - np.eye(3))))
    if dev > ORTHONORMAL_TOLERANCE:
        raise RigError(
            f"{what}: rotation block is not orthonormal (max |R^T R - I| = {dev:.3g}, "
            f"tolerance {ORTHONORMAL_TOLERANCE:g})"
        )
    if np.linalg.det(r) < 0:
        raise RigError(f"{what}: rotation block is a reflection (det < 0)")
    return m


@dataclass
class CameraInfo:
    """What the rig file records about one camera besides its pose."""

    serial: str | None = None
    #: 4x4 mm transform from the colour camera frame into the depth camera frame, if used.
    depth_from_color: np.ndarray | None = None
    #: "master", "subordinate", "standalone" or None when unknown.
    sync_role: str | None = None
    #: Depth capture delay relative to the master, microseconds (K4A `subordinate_delay_off_master_usec`).
    depth_delay_us: int = 0
    residuals: dict[str, Any] = field(default_factory=dict)


class Rig:
    """Camera poses of a multi-camera rig.

    Parameters
    ----------
    world_from_camera:
        float64[K,4,4], rigid transforms in millimetres (camera depth frame → world).
    camera_ids:
        K distinct non-negative ints (default ``0..K-1``); the ids capture nodes send on the wire.
    """

    #: Median residual (mm) a calibration measured, set on the rig it returns (not saved with it);
    #: absent on a rig made otherwise.
    residuals_mm: float

    def __init__(
        self,
        world_from_camera: np.ndarray,
        camera_ids: Sequence[int] | None = None,
        *,
        cameras: Sequence[CameraInfo] | None = None,
        world_frame: str = "camera:0",
        method: str = "manual",
        created: str | None = None,
        residuals: dict[str, Any] | None = None,
        metadata: dict[str, Any] | None = None,
    ) -> None:
        w = np.asarray(world_from_camera, dtype=np.float64)
        if w.ndim != 3 or w.shape[1:] != (4, 4):
            raise RigError(f"world_from_camera: expected shape (K, 4, 4), got {w.shape}")
        if w.shape[0] < 1:
            raise RigError("world_from_camera: a rig needs at least one camera")
        self.world_from_camera = np.stack(
            [check_rigid(m, f"world_from_camera[{k}]") for k, m in enumerate(w)]
        )
        k = w.shape[0]
        ids = list(range(k)) if camera_ids is None else [int(i) for i in camera_ids]
        if len(ids) != k:
            raise RigError(f"camera_ids: expected {k} ids (one per camera), got {len(ids)}")
        if len(set(ids)) != k:
            raise RigError(f"camera_ids must be distinct, got {ids}")
        if any(i < 0 or i > 0xFFFF_FFFF for i in ids):
            raise RigError(f"camera_ids must be in 0..2^32-1, got {ids}")
        self.camera_ids = ids
        infos = list(cameras) if cameras is not None else [CameraInfo() for _ in ids]
        if len(infos) != k:
            raise RigError(f"cameras: expected {k} CameraInfo entries, got {len(infos)}")
        self.cameras = infos
        self.world_frame = world_frame
        self.method = method
        self.created = created or _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
        self.residuals = dict(residuals or {})
        self.metadata = dict(metadata or {})

    # ------------------------------------------------------------------ basics
    @property
    def num_cameras(self) -> int:
        """K, the number of cameras."""
        return len(self.camera_ids)

    def __len__(self) -> int:
        return self.num_cameras

    def __repr__(self) -> str:
        return f"Rig(cameras={self.camera_ids}, world_frame={self.world_frame!r}, method={self.method!r})"

    def index_of(self, camera_id: int) -> int:
        """Position of ``camera_id`` in this rig; :class:`RigError` if it is not part of it."""
        try:
            return self.camera_ids.index(int(camera_id))
        except ValueError:
            raise RigError(f"camera id {camera_id} is not in this rig (ids {self.camera_ids})") from None

    def camera_from_world(self) -> np.ndarray:
        """float64[K,4,4]: the inverse transforms (world → camera depth frame)."""
        out = np.empty_like(self.world_from_camera)
        for k, m in enumerate(self.world_from_camera):
            r, t = m[:3, :3], m[:3, 3]
            out[k] = np.eye(4)
            out[k, :3, :3] = r.T
            out[k, :3, 3] = -r.T @ t
        return out

    # ------------------------------------------------------------------- time
    def time_offsets_frames(self) -> np.ndarray | None:
        """float64[K]: per camera, how many frames its data runs late behind the reference camera's,
        as the skeleton calibration measured it (``cameras[k].residuals["time_offset_frames"]``,
        positive: late); None when no camera records one (a chessboard or manual rig)."""
        return self._residual_per_camera("time_offset_frames")

    def time_offsets_us(self) -> np.ndarray | None:
        """float64[K]: per camera, how late its data runs behind the reference camera's, µs, as the
        skeleton calibration measured it (``residuals["time_offset_us"]``); None when none records one."""
        return self._residual_per_camera("time_offset_us")

    def matching_offsets_us(self) -> np.ndarray | None:
        """float64[K]: per camera, how late its device clock reads the same instant, µs, for matching
        recorded frames (:func:`skelfuse.io.match_frames`): its ``depth_delay_us`` plus the
        data lag the skeleton calibration measured (``residuals["time_offset_us"]``, measured on
        frames matched with the depth delays); None when the rig records neither."""
        measured = self.time_offsets_us()
        delays = np.array([float(c.depth_delay_us) for c in self.cameras])
        if measured is None and not delays.any():
            return None
        return delays + (0.0 if measured is None else measured)

    def _residual_per_camera(self, key: str) -> np.ndarray | None:
        values = [c.residuals.get(key) for c in self.cameras]
        if all(v is None for v in values):
            return None
        try:
            out = np.array([0.0 if v is None else float(v) for v in values])
        except (TypeError, ValueError):
            raise RigError(f"cameras[].residuals[{key!r}]: expected numbers, got {values}") from None
        if not np.isfinite(out).all():
            raise RigError(f"cameras[].residuals[{key!r}]: expected finite numbers, got {values}")
        return out

    def camera_positions_mm(self) -> np.ndarray:
        """float64[K,3]: each camera's optical centre in the world frame, mm."""
        return self.world_from_camera[:, :3, 3].copy()

    # --------------------------------------------------------------- file I/O
    def to_dict(self) -> dict[str, Any]:
        """The rig as the JSON-ready dict of the rig file format."""
        cams = []
        for cid, m, info in zip(self.camera_ids, self.world_from_camera, self.cameras):
            cams.append(
                {
                    "id": cid,
                    "serial": info.serial,
                    "world_from_camera": m.tolist(),
                    "depth_from_color": None
                    if info.depth_from_color is None
                    else np.asarray(info.depth_from_color, dtype=np.float64).tolist(),
                    "sync_role": info.sync_role,
                    "depth_delay_us": int(info.depth_delay_us),
                    "residuals": _jsonable(info.residuals),
                }
            )
        return {
            "format": RIG_FORMAT,
            "version": RIG_VERSION,
            "world_frame": self.world_frame,
            "method": self.method,
            "created": self.created,
            "residuals": _jsonable(self.residuals),
            "metadata": _jsonable(self.metadata),
            "cameras": cams,
        }

    @classmethod
    def from_dict(cls, doc: Any, source: str = "rig") -> "Rig":
        """Build a rig from the rig file's dict; :class:`RigError` naming ``source`` if malformed."""
        if not isinstance(doc, dict):
            raise RigError(f"{source}: expected a JSON object, got {type(doc).__name__}")
        if doc.get("format") != RIG_FORMAT:
            raise RigError(f"{source}: expected \"format\": \"{RIG_FORMAT}\", got {doc.get('format')!r}")
        version = doc.get("version")
        if version != RIG_VERSION:
            raise RigError(f"{source}: rig file version {version!r} is not supported (this skelfuse reads {RIG_VERSION})")
        cams = doc.get("cameras")
        if not isinstance(cams, list) or not cams:
            raise RigError(f"{source}: expected a non-empty list \"cameras\"")
        mats, ids, infos = [], [], []
        for i, c in enumerate(cams):
            if not isinstance(c, dict):
                raise RigError(f"{source}: cameras[{i}] must be an object")
            if "id" not in c or "world_from_camera" not in c:
                raise RigError(f"{source}: cameras[{i}] needs \"id\" and \"world_from_camera\"")
            try:
                m = np.asarray(c["world_from_camera"], dtype=np.float64)
                d = c.get("depth_from_color")
                d = None if d is None else check_rigid(np.asarray(d, dtype=np.float64), f"{source}: cameras[{i}].depth_from_color")
                ids.append(int(c["id"]))
            except (TypeError, ValueError) as e:
                if isinstance(e, RigError):
                    raise
                raise RigError(f"{source}: cameras[{i}]: {e}") from None
            mats.append(check_rigid(m, f"{source}: cameras[{i}].world_from_camera") if m.shape == (4, 4) else m)
            if m.shape != (4, 4):
                raise RigError(f"{source}: cameras[{i}].world_from_camera must be 4x4, got shape {m.shape}")
            delay = c.get("depth_delay_us", 0) or 0
            if isinstance(delay, bool) or not isinstance(delay, (int, float)) or not math.isfinite(delay) or abs(delay) > 1e6:
                raise RigError(f"{source}: cameras[{i}].depth_delay_us: expected microseconds (a number, |delay| <= 1 s), got {delay!r}")
            residuals = c.get("residuals") or {}
            if not isinstance(residuals, dict):
                raise RigError(f"{source}: cameras[{i}].residuals: expected an object, got {residuals!r:.60}")
            infos.append(
                CameraInfo(
                    serial=c.get("serial"),
                    depth_from_color=d,
                    sync_role=c.get("sync_role"),
                    depth_delay_us=int(delay),
                    residuals=dict(residuals),
                )
            )
        return cls(
            np.stack(mats),
            ids,
            cameras=infos,
            world_frame=str(doc.get("world_frame", "camera:0")),
            method=str(doc.get("method", "manual")),
            created=doc.get("created"),
            residuals=dict(doc.get("residuals") or {}),
            metadata=dict(doc.get("metadata") or {}),
        )

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the rig file (JSON), atomically: a crash never leaves half a rig file."""
        path = os.fspath(path)
        tmp = path + ".tmp"
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(self.to_dict(), f, indent=2)
            f.write("\n")
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> "Rig":
        """Read a rig file; :class:`RigError` naming the file if it is missing or malformed."""
        path = os.fspath(path)
        try:
            with open(path, encoding="utf-8") as f:
                doc = json.load(f)
        except FileNotFoundError:
            raise RigError(f"{path}: rig file not found") from None
        except json.JSONDecodeError as e:
            raise RigError(f"{path}: not valid JSON ({e.msg} at line {e.lineno}, column {e.colno})") from None
        return cls.from_dict(doc, source=path)


def _jsonable(value: Any) -> Any:
    """Convert numpy scalars/arrays inside ``value`` to plain JSON types."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def look_at(eye_mm: Sequence[float], target_mm: Sequence[float], up: Sequence[float] = (0.0, -1.0, 0.0)) -> np.ndarray:
    """float64[4,4] ``world_from_camera`` for a camera at ``eye_mm`` looking at ``target_mm``.

    The camera frame is K4A's (+x right, +y down, +z forward); ``up`` is the world's up direction
    (default −y: the world is itself a K4A-style frame with y down).
    """
    eye = np.asarray(eye_mm, dtype=np.float64)
    z = np.asarray(target_mm, dtype=np.float64) - eye
    n = np.linalg.norm(z)
    if n == 0:
        raise RigError("look_at: eye and target coincide")
    z /= n
    down = -np.asarray(up, dtype=np.float64)
    x = np.cross(down, z)
    if np.linalg.norm(x) < 1e-9:
        raise RigError("look_at: viewing direction is parallel to up")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, z, eye
    return m
