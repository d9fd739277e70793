"""Azure Kinect factory calibration: the device JSON → OpenCV intrinsics and colour↔depth extrinsics.

Two layouts are read:

* the raw device JSON (``CalibrationInformation``; KINECT.md §6), with intrinsics normalised by the
  sensor size; they are converted to pixels of a chosen colour resolution / depth mode exactly as
  libk4a does (``mode_specific_calibration.c``: ``px = norm · binned − crop − 0.5``; a 16:9 colour
  calibration is first re-normalised to the 4:3 4096×3072 frame);
* the pyk4a ``calibration`` dump (``depth_camera`` / ``color_camera`` dicts, intrinsics already in
  pixels of the recorded mode).

The lens model is Brown–Conrady = OpenCV's rational model: the JSON order is
``cx cy fx fy k1 k2 k3 k4 k5 k6 codx cody p2 p1`` (**p2 before p1**), the OpenCV vector is
``(k1, k2, p1, p2, k3, k4, k5, k6)``. Translations are stored in metres and returned in mm.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import CalibrationError
from .geometry import invert, make_transform

#: Depth modes: (binned width, binned height), (crop x, crop y), (output width, output height).
DEPTH_MODES: dict[str, tuple[tuple[int, int], tuple[int, int], tuple[int, int]]] = {
    "NFOV_2X2BINNED": ((512, 512), (96, 90), (320, 288)),
    "NFOV_UNBINNED": ((1024, 1024), (192, 180), (640, 576)),
    "WFOV_2X2BINNED": ((512, 512), (0, 0), (512, 512)),
    "WFOV_UNBINNED": ((1024, 1024), (0, 0), (1024, 1024)),
    "PASSIVE_IR": ((1024, 1024), (0, 0), (1024, 1024)),
}
#: Colour resolutions, same layout, relative to the 4:3 4096×3072 calibration frame.
COLOR_RESOLUTIONS: dict[str, tuple[tuple[int, int], tuple[int, int], tuple[int, int]]] = {
    "720P": ((1280, 960), (0, 120), (1280, 720)),
    "1080P": ((1920, 1440), (0, 180), (1920, 1080)),
    "1440P": ((2560, 1920), (0, 240), (2560, 1440)),
    "1536P": ((2048, 1536), (0, 0), (2048, 1536)),
    "2160P": ((3840, 2880), (0, 360), (3840, 2160)),
    "3072P": ((4096, 3072), (0, 0), (4096, 3072)),
}
#: libk4a replaces a metric radius at or below this by DEFAULT_METRIC_RADIUS (about 120 degrees FoV).
MIN_METRIC_RADIUS = 1e-4
DEFAULT_METRIC_RADIUS = 1.7
_LOCATION_DEPTH = "CALIBRATION_CameraLocationD0"
_LOCATION_COLOR = "CALIBRATION_CameraLocationPV0"
_SUPPORTED_MODELS = ("CALIBRATION_LensDistortionModelBrownConrady", "CALIBRATION_LensDistortionModelRational6KT")


@dataclass
class CameraIntrinsics:
    """A pinhole camera with OpenCV rational distortion, in pixels of one output resolution.

    camera_matrix: float64[3,3]; dist_coeffs: float64[8] = (k1, k2, p1, p2, k3, k4, k5, k6), use
    with ``cv2.CALIB_RATIONAL_MODEL``; width, height: output image size in pixels.
    """

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    width: int
    height: int
    metric_radius: float = DEFAULT_METRIC_RADIUS

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) in pixels, OpenCV's order."""
        return (self.width, self.height)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (for rig metadata and reports)."""
        return {
            "camera_matrix": self.camera_matrix.tolist(),
            "dist_coeffs": self.dist_coeffs.tolist(),
            "width": self.width,
            "height": self.height,
        }


@dataclass
class FactoryCalibration:
    """One device's factory calibration in one colour resolution and depth mode.

    color_from_depth: float64[4,4], mm — maps depth-frame points into the colour camera frame.
    """

    depth: CameraIntrinsics
    color: CameraIntrinsics
    color_from_depth: np.ndarray
    serial: str | None = None
    source: str = ""

    @property
    def depth_from_color(self) -> np.ndarray:
        """float64[4,4] mm, the inverse of ``color_from_depth`` (what the rig file records)."""
        return invert(self.color_from_depth)


def opencv_from_k4a_parameters(params: list[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(camera_matrix float64[3,3], dist float64[8]) from the 14 K4A parameters (any units of cx..fy).

    K4A order ``cx cy fx fy k1 k2 k3 k4 k5 k6 codx cody p2 p1`` → OpenCV (k1,k2,p1,p2,k3,k4,k5,k6).
    """
    v = np.asarray(params, dtype=np.float64)
    cx, cy, fx, fy, k1, k2, k3, k4, k5, k6, _codx, _cody, p2, p1 = v[:14]
    k = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return k, np.array([k1, k2, p1, p2, k3, k4, k5, k6])


def mode_specific_parameters(
    normalised: np.ndarray, mode: tuple[tuple[int, int], tuple[int, int], tuple[int, int]], pixel_centre_shift: float
) -> np.ndarray:
    """K4A parameters with cx, cy, fx, fy turned from normalised into pixels of one mode (libk4a)."""
    (bw, bh), (crop_x, crop_y), _ = mode
    p = np.array(normalised, dtype=np.float64)
    p[0] = p[0] * bw - crop_x - pixel_centre_shift
    p[1] = p[1] * bh - crop_y - pixel_centre_shift
    p[2] *= bw
    p[3] *= bh
    return p


def renormalise_16_9(normalised: np.ndarray) -> np.ndarray:
    """A 16:9 colour calibration re-expressed as normalised parameters of the 4:3 4096×3072 frame."""
    p = mode_specific_parameters(normalised, ((4096, 2304), (0, -384), (4096, 3072)), 0.0)
    p[0] /= 4096.0
    p[2] /= 4096.0
    p[1] /= 3072.0
    p[3] /= 3072.0
    return p


def load_factory_calibration(
    path: str | os.PathLike[str], color_resolution: str = "720P", depth_mode: str = "NFOV_UNBINNED"
) -> FactoryCalibration:
    """Read a factory calibration file (device JSON or pyk4a dump) → :class:`FactoryCalibration`.

    ``color_resolution`` (720P, 1080P, ...) and ``depth_mode`` (NFOV_UNBINNED, ...) choose the pixel
    grid of the device JSON; they are ignored for a pyk4a dump, whose intrinsics are already per mode.
    """
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8-sig") as f:
            doc = json.load(f)
    except FileNotFoundError:
        raise CalibrationError(f"{path}: factory calibration file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise CalibrationError(f"{path}: cannot read factory calibration ({e})") from None
    except json.JSONDecodeError as e:
        raise CalibrationError(f"{path}: not valid JSON ({e.msg} at line {e.lineno}, column {e.colno})") from None
    if isinstance(doc, dict) and "CalibrationInformation" in doc:
        return parse_device_json(doc, color_resolution, depth_mode, source=path)
    if isinstance(doc, dict) and "depth_camera" in doc and "color_camera" in doc:
        return parse_pyk4a_dump(doc, source=path)
    raise CalibrationError(
        f'{path}: not an Azure Kinect calibration: expected a "CalibrationInformation" object (device JSON) '
        f'or "depth_camera"/"color_camera" (pyk4a dump)'
    )


def parse_device_json(
    doc: dict[str, Any], color_resolution: str = "720P", depth_mode: str = "NFOV_UNBINNED", source: str = "calibration"
) -> FactoryCalibration:
    """Convert a parsed device JSON (``CalibrationInformation``) for one colour resolution / depth mode."""
    color_mode = _lookup_mode(COLOR_RESOLUTIONS, color_resolution, "color_resolution")
    dmode = _lookup_mode(DEPTH_MODES, depth_mode, "depth_mode")
    info = doc["CalibrationInformation"]
    cams = info.get("Cameras") if isinstance(info, dict) else None
    if not isinstance(cams, list):
        raise CalibrationError(f"{source}: CalibrationInformation.Cameras must be a list")
    by_location = {c.get("Location"): (i, c) for i, c in enumerate(cams) if isinstance(c, dict)}
    depth_entry = _camera_entry(by_location, _LOCATION_DEPTH, source)
    color_entry = _camera_entry(by_location, _LOCATION_COLOR, source)

    depth_params, depth_radius, (dw, dh) = _raw_camera(depth_entry, source)
    if (dw, dh) != (1024, 1024):
        raise CalibrationError(f"{source}: depth camera SensorWidth x SensorHeight must be 1024x1024, got {dw}x{dh}")
    color_params, color_radius, (cw, ch) = _raw_camera(color_entry, source)
    if cw * 9 == ch * 16:
        color_params = renormalise_16_9(color_params)
    elif cw * 3 != ch * 4:
        raise CalibrationError(f"{source}: colour sensor {cw}x{ch} is neither 16:9 nor 4:3")
    depth = _intrinsics(mode_specific_parameters(depth_params, dmode, 0.5), dmode[2], depth_radius)
    color = _intrinsics(mode_specific_parameters(color_params, color_mode, 0.5), color_mode[2], color_radius)
    color_from_depth = _rt_metres(
        color_entry[1].get("Rt"), f"{source}: Cameras[{color_entry[0]}].Rt", "Rotation", "Translation"
    )
    meta = info.get("Metadata") or {}
    return FactoryCalibration(depth, color, color_from_depth, serial=meta.get("SerialId"), source=source)


def parse_pyk4a_dump(doc: dict[str, Any], source: str = "calibration") -> FactoryCalibration:
    """Convert a pyk4a ``calibration`` dump (intrinsics in pixels; colour extrinsics = depth→colour)."""
    cams = []
    for key in ("depth_camera", "color_camera"):
        c = doc[key]
        try:
            pdict = c["intrinsics"]["parameters"]["parameters_as_dict"]
            params = [
                pdict[n]
                for n in ("cx", "cy", "fx", "fy", "k1", "k2", "k3", "k4", "k5", "k6", "codx", "cody", "p2", "p1")
            ]
            size = (int(c["resolution_width"]), int(c["resolution_height"]))
        except (KeyError, TypeError, ValueError) as e:
            raise CalibrationError(f"{source}: {key}: missing or bad field {e}") from None
        cams.append(
            _intrinsics(
                np.asarray(params, dtype=np.float64), size, float(c.get("metric_radius", DEFAULT_METRIC_RADIUS))
            )
        )
    extr = doc["color_camera"].get("extrinsics")
    color_from_depth = _rt_metres(extr, f"{source}: color_camera.extrinsics", "rotation", "translation_in_meters")
    return FactoryCalibration(cams[0], cams[1], color_from_depth, serial=doc.get("serial"), source=source)


def _lookup_mode(table: dict[str, Any], name: str, what: str) -> Any:
    key = str(name).upper().removeprefix("K4A_COLOR_RESOLUTION_").removeprefix("K4A_DEPTH_MODE_")
    if key not in table:
        raise CalibrationError(f"{what}: unknown {name!r}; expected one of {', '.join(table)}")
    return table[key]


def _camera_entry(by_location: dict[Any, Any], location: str, source: str) -> tuple[int, dict[str, Any]]:
    if location not in by_location:
        raise CalibrationError(
            f"{source}: no camera with Location {location!r} (found {sorted(map(str, by_location))})"
        )
    return by_location[location]


def _raw_camera(entry: tuple[int, dict[str, Any]], source: str) -> tuple[np.ndarray, float, tuple[int, int]]:
    i, cam = entry
    where = f"{source}: Cameras[{i}]"
    intr = cam.get("Intrinsics") or {}
    model = intr.get("ModelType")
    if model not in _SUPPORTED_MODELS:
        raise CalibrationError(f"{where}.Intrinsics.ModelType: expected one of {_SUPPORTED_MODELS}, got {model!r}")
    params = intr.get("ModelParameters")
    if not isinstance(params, list) or len(params) < 14:
        got = len(params) if isinstance(params, list) else type(params).__name__
        raise CalibrationError(f"{where}.Intrinsics.ModelParameters: expected at least 14 numbers, got {got}")
    try:
        p = np.asarray(params[:14], dtype=np.float64)
        size = (int(_scalar(cam["SensorWidth"])), int(_scalar(cam["SensorHeight"])))
    except (KeyError, TypeError, ValueError) as e:
        raise CalibrationError(f"{where}: bad or missing field {e}") from None
    radius = float(cam.get("MetricRadius", 0.0) or 0.0)
    return p, (radius if radius > MIN_METRIC_RADIUS else DEFAULT_METRIC_RADIUS), size


def _scalar(v: Any) -> Any:
    # ChArUco registration blobs store the sensor size as a one-element list.
    return v[0] if isinstance(v, list) and len(v) == 1 else v


def _intrinsics(params: np.ndarray, size: tuple[int, int], radius: float) -> CameraIntrinsics:
    k, dist = opencv_from_k4a_parameters(params)
    return CameraIntrinsics(k, dist, int(size[0]), int(size[1]), radius)


def _rt_metres(rt: Any, where: str, rot_key: str, trans_key: str) -> np.ndarray:
    if not isinstance(rt, dict):
        raise CalibrationError(f"{where}: missing")
    try:
        r = np.asarray(rt[rot_key], dtype=np.float64).reshape(3, 3)
        t_m = np.asarray(rt[trans_key], dtype=np.float64).reshape(3)
    except (KeyError, ValueError, TypeError) as e:
        raise CalibrationError(f"{where}: expected {rot_key} (9 numbers) and {trans_key} (3, metres): {e}") from None
    if np.max(np.abs(r.T @ r - np.eye(3))) > 1e-4:
        raise CalibrationError(f"{where}.{rot_key} is not a rotation matrix")
    return make_transform(r, t_m * 1000.0)


def load_registration_blob(path: str | os.PathLike[str]) -> np.ndarray:
    """``a_from_b`` (float64[4,4], mm, colour frames) from an Azure Kinect SDK ``register.py`` blob.

    The blob (examples/calibration_registration) lists camera A (identity Rt) then camera B, whose
    Rt maps B's colour-camera coordinates into A's (x_A = R x_B + t, t in metres).
    """
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8-sig") as f:
            cams = json.load(f)["CalibrationInformation"]["Cameras"]
    except FileNotFoundError:
        raise CalibrationError(f"{path}: registration blob not found") from None
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise CalibrationError(f"{path}: not a registration blob (CalibrationInformation.Cameras): {e}") from None
    if not isinstance(cams, list) or len(cams) != 2:
        raise CalibrationError(
            f"{path}: expected 2 cameras (A, B), got {len(cams) if isinstance(cams, list) else cams!r}"
        )
    return _rt_metres(cams[1].get("Rt"), f"{path}: Cameras[1].Rt", "Rotation", "Translation")
