"""The cameras plugged into this machine, over USB, without Microsoft's closed libraries.

:func:`devices` lists every Azure Kinect (serial number, firmware versions, which sync jacks have a
cable) and every Orbbec Femto (identified only: Femto cameras are driven through Orbbec's SDK).
:func:`read_factory_calibration` returns a camera's factory calibration JSON (KINECT.md §6), and
:func:`imu_gravity` estimates gravity — the camera's tilt — from its accelerometer, in the depth
camera frame (+x right, +y down, +z forward), so a rig can be given a floor-aligned world frame
(:func:`level_from_camera`). :func:`rig_problems` checks the sync wiring of the cameras seen.

The USB work runs in Rust (``crates/skelfuse-usb``, libusb built in). Depth images need Microsoft's
closed depth engine and skeletons the Body Tracking SDK; neither is used here.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from .errors import DeviceError, InputValueError

#: Message printed when no camera is found (also used by ``skelfuse devices``).
NO_CAMERA_MESSAGE = "no Azure Kinect or Femto camera found"
#: Longest IMU collection, seconds (the Rust side refuses more).
MAX_IMU_SECONDS = 5.0


@dataclass(frozen=True)
class FirmwareInfo:
    """Firmware versions of an Azure Kinect, as ``major.minor.build`` strings."""

    rgb: str
    depth: str
    audio: str
    depth_sensor_cfg: str
    build: str
    signature: str

    def __str__(self) -> str:
        return (
            f"rgb {self.rgb}, depth {self.depth}, audio {self.audio}, sensor cfg {self.depth_sensor_cfg} "
            f"({self.build}, {self.signature}-signed)"
        )


@dataclass(frozen=True)
class DeviceInfo:
    """One camera found on USB.

    ``kind`` is ``"azure_kinect"`` or ``"orbbec_femto"``. Firmware and the sync-jack state are known
    only for Azure Kinects that could be opened (``None`` otherwise; ``note`` says why).
    """

    kind: str
    model: str
    serial: str | None
    firmware: FirmwareInfo | None
    sync_in_connected: bool | None
    sync_out_connected: bool | None
    location: str
    note: str | None = None

    @property
    def sync_role(self) -> str | None:
        """The role the jacks allow (KINECT.md §4.4): ``"master"`` (Sync out only), ``"subordinate"``
        (Sync in), ``"standalone"`` (no cable), ``None`` when the jacks are unknown."""
        if self.sync_in_connected is None or self.sync_out_connected is None:
            return None
        if self.sync_in_connected:
            return "subordinate"
        return "master" if self.sync_out_connected else "standalone"

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "DeviceInfo":
        """Build from the dict the Rust binding returns."""
        fw = d.get("firmware")
        return cls(
            kind=d["kind"],
            model=d["model"],
            serial=d.get("serial"),
            firmware=FirmwareInfo(**fw) if fw else None,
            sync_in_connected=d.get("sync_in_connected"),
            sync_out_connected=d.get("sync_out_connected"),
            location=d.get("location", ""),
            note=d.get("note"),
        )

    def describe(self) -> str:
        """One name for messages: ``Azure Kinect DK 000583592412``."""
        return f"{self.model} {self.serial or '(serial unknown)'}"


@dataclass(frozen=True)
class Scan:
    """The result of looking at the USB bus: the cameras, and why USB could not be used (or None)."""

    cameras: list[DeviceInfo]
    usb_note: str | None = None


@dataclass(frozen=True)
class GravityInfo:
    """Gravity seen by a resting camera.

    ``gravity_in_depth`` is a unit float64[3] pointing down, in the depth camera frame. Angles are
    degrees: ``tilt_deg`` from level-and-upright, ``pitch_up_deg`` (optical axis above the horizon),
    ``roll_right_down_deg`` (right side, +x, lower). ``is_still`` is False when the accelerometer
    magnitude varied (the camera moved): then the angles are not trustworthy.
    """

    serial: str
    gravity_in_depth: np.ndarray
    gravity_in_imu: np.ndarray
    magnitude_m_s2: float
    magnitude_std_m_s2: float
    sample_count: int
    temperature_c: float
    tilt_deg: float
    pitch_up_deg: float
    roll_right_down_deg: float
    is_still: bool

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "GravityInfo":
        """Build from the dict the Rust binding returns."""
        fields = dict(d)
        fields["gravity_in_depth"] = np.asarray(d["gravity_in_depth"], dtype=np.float64)
        fields["gravity_in_imu"] = np.asarray(d["gravity_in_imu"], dtype=np.float64)
        return cls(**fields)


def _binding(name: str) -> Callable[..., Any]:
    # Looked up at call time so that `import skelfuse` works with an extension built without USB.
    from . import _core

    fn = getattr(_core, name, None)
    if fn is None:
        raise DeviceError(f"this build of skelfuse has no USB support (skelfuse._core.{name} is missing): rebuild it")
    return fn


def scan() -> Scan:
    """Look at the USB bus: every Azure Kinect and Orbbec Femto camera, plus a note when USB itself
    is unavailable (no ``/dev/bus/usb``, e.g. in a container). Raises :class:`DeviceError` only for
    an unexpected USB failure."""
    listings, usb_note = _binding("list_usb_cameras")()
    return Scan([DeviceInfo.from_dict(d) for d in listings], usb_note)


def devices() -> list[DeviceInfo]:
    """The cameras on this machine (empty when there are none): kind, model, serial, firmware,
    sync in/out connected, USB location, and a note when something could not be read."""
    return scan().cameras


def read_factory_calibration(serial: str | None = None) -> str:
    """The factory calibration JSON text of the Azure Kinect ``serial`` (or of the only one).

    The text is what ``k4a_device_get_raw_calibration`` returns; parse it with
    :func:`skelfuse.calibration.factory.parse_device_json` (translations are metres in the JSON)."""
    _serial, text = _binding("read_factory_calibration")(serial)
    try:
        json.loads(text)
    except json.JSONDecodeError as e:
        raise DeviceError(f"factory calibration of {_serial} is not valid JSON: {e.msg} at line {e.lineno}") from None
    return text


def save_factory_calibration(serial: str | None, path: str | os.PathLike[str]) -> Path:
    """Write the factory calibration of ``serial`` to ``path`` (UTF-8, as read) and return the path."""
    text = read_factory_calibration(serial)
    path = Path(path)
    path.write_text(text + ("" if text.endswith("\n") else "\n"), encoding="utf-8")
    return path


def imu_gravity(serial: str | None = None, duration_s: float = 1.0) -> GravityInfo:
    """Gravity in the depth frame of the Azure Kinect ``serial`` from ``duration_s`` seconds (at
    most 5) of accelerometer samples, corrected with the factory IMU calibration. Keep the camera
    still while it runs."""
    if not (isinstance(duration_s, (int, float)) and math.isfinite(duration_s) and 0 < duration_s <= MAX_IMU_SECONDS):
        raise InputValueError(f"duration_s must be in (0, {MAX_IMU_SECONDS}] seconds, got {duration_s!r}")
    return GravityInfo.from_dict(_binding("read_imu_gravity")(serial, float(duration_s)))


def level_from_camera(gravity_in_camera: Sequence[float] | np.ndarray) -> np.ndarray:
    """float64[3,3] rotation from a camera frame into a level frame with the same heading.

    The level frame's +y points along gravity (down, as the K4A camera's +y does when the camera is
    upright), its +z is the camera's forward axis projected onto the horizontal plane, and +x =
    y × z. For a camera looking straight up or down the forward axis has no horizontal part; its
    top (-y) axis gives the heading instead. ``world_from_camera`` of a floor-aligned rig starts here.
    """
    g = np.asarray(gravity_in_camera, dtype=np.float64)
    if g.shape != (3,) or not np.all(np.isfinite(g)) or np.linalg.norm(g) < 1e-9:
        raise InputValueError(f"gravity_in_camera must be a finite, non-zero 3-vector, got {g!r}")
    y = g / np.linalg.norm(g)
    forward = np.array([0.0, 0.0, 1.0])
    z = forward - y * (forward @ y)
    if np.linalg.norm(z) < 1e-6:
        top = np.array([0.0, -1.0, 0.0])
        z = top - y * (top @ y)
    z /= np.linalg.norm(z)
    x = np.cross(y, z)
    return np.stack([x, y, z])


def gravity_in_world(
    world_from_camera: np.ndarray, gravity_in_camera: Mapping[int, Sequence[float] | np.ndarray]
) -> tuple[np.ndarray, float]:
    """Gravity in a rig's world frame from one or more cameras' IMU readings.

    ``world_from_camera`` is float64[K,4,4] (mm); ``gravity_in_camera`` maps a camera *index* (0..K-1)
    to its gravity in that camera's depth frame (:attr:`GravityInfo.gravity_in_depth`). Returns the
    mean unit vector in the world frame and the largest angle, in degrees, between any camera's
    gravity and that mean: more than a degree or two means the rig's rotations (or an IMU reading
    taken while a camera moved) are off.
    """
    w = np.asarray(world_from_camera, dtype=np.float64)
    if w.ndim != 3 or w.shape[1:] != (4, 4):
        raise InputValueError(f"world_from_camera: expected shape (K, 4, 4), got {w.shape}")
    if not gravity_in_camera:
        raise InputValueError("gravity_in_camera: give the gravity of at least one camera")
    in_world = []
    for index, g in gravity_in_camera.items():
        if not 0 <= int(index) < w.shape[0]:
            raise InputValueError(f"gravity_in_camera: camera index {index} is not in 0..{w.shape[0] - 1}")
        level_from_camera(g)  # validates the vector
        g = np.asarray(g, dtype=np.float64)
        in_world.append(w[int(index), :3, :3] @ (g / np.linalg.norm(g)))
    mean = np.mean(in_world, axis=0)
    mean /= np.linalg.norm(mean)
    spread = max(math.degrees(math.acos(float(np.clip(v @ mean, -1.0, 1.0)))) for v in in_world)
    return mean, spread


def level_world_from_camera(
    world_from_camera: np.ndarray, gravity_in_camera: Mapping[int, Sequence[float] | np.ndarray]
) -> np.ndarray:
    """float64[K,4,4]: the rig re-expressed in a floor-aligned world frame.

    The new world keeps the old origin and the old world's heading (+z projected onto the floor), and
    its +y points along gravity (down, like an upright K4A camera's +y). Gravity comes from the IMU of
    one or more cameras (see :func:`gravity_in_world`). Only the rotation is fixed: the floor's
    height is not known from an IMU.
    """
    g_world, _spread = gravity_in_world(world_from_camera, gravity_in_camera)
    level = np.eye(4)
    level[:3, :3] = level_from_camera(g_world)
    return np.einsum("ij,kjl->kil", level, np.asarray(world_from_camera, dtype=np.float64))


def rig_problems(cameras: Iterable[DeviceInfo], rig_roles: dict[str, str] | None = None) -> list[str]:
    """Warnings about the sync wiring of ``cameras`` (KINECT.md §4.1, §4.4).

    * two or more masters (Sync out cabled, Sync in not): each starts its own chain;
    * with a wired rig, a camera without a Sync-in cable that is not the master: as a subordinate it
      would never receive the sync pulse (libk4a refuses to start it);
    * ``rig_roles`` (serial → "master" | "subordinate" | "standalone", e.g. from a rig file):
      a subordinate without Sync in, a master without Sync out.
    """
    known = [c for c in cameras if c.kind == "azure_kinect" and c.sync_role is not None]
    problems: list[str] = []
    masters = [c for c in known if c.sync_role == "master"]
    if len(masters) > 1:
        names = ", ".join(c.describe() for c in masters)
        problems.append(
            f"{len(masters)} masters ({names}): each has Sync out cabled and no Sync in, so they are not "
            f"synchronised with each other; daisy-chain them: master Sync out -> next camera's Sync in"
        )
    wired = any(c.sync_in_connected or c.sync_out_connected for c in known)
    if wired and len(known) > 1:
        problems += [
            f"{c.describe()} has no Sync-in cable: as a subordinate it gets no sync pulse and will not "
            f"start; connect the previous camera's Sync out to its Sync in"
            for c in known
            if c.sync_role == "standalone"
        ]
    for c in known:
        wanted = (rig_roles or {}).get(c.serial or "")
        if wanted == "subordinate" and not c.sync_in_connected:
            problems.append(f"{c.describe()} is a subordinate in the rig but has no Sync-in cable")
        if wanted == "master" and not c.sync_out_connected:
            problems.append(f"{c.describe()} is the master in the rig but has no Sync-out cable")
        if wanted == "master" and c.sync_in_connected:
            problems.append(f"{c.describe()} is the master in the rig but has a Sync-in cable (it would act as a subordinate)")
    return problems


def fake_device(serial: str, sync_in_connected: bool, sync_out_connected: bool) -> DeviceInfo:
    """The listing of a fake Azure Kinect (scripted firmware in Rust, no USB): the same open, read and
    convert path as a real camera. For tests and demos."""
    return DeviceInfo.from_dict(_binding("fake_device_listing")(serial, sync_in_connected, sync_out_connected))


__all__ = [
    "NO_CAMERA_MESSAGE",
    "FirmwareInfo",
    "DeviceInfo",
    "Scan",
    "GravityInfo",
    "scan",
    "devices",
    "read_factory_calibration",
    "save_factory_calibration",
    "imu_gravity",
    "level_from_camera",
    "gravity_in_world",
    "level_world_from_camera",
    "rig_problems",
    "fake_device",
]
