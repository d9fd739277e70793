"""Factory calibration: the Azure Kinect device JSON and the pyk4a dump → OpenCV intrinsics + extrinsics."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

import skelfuse as sf
from skelfuse.calibration import factory


def k4a_project(point_in_camera: np.ndarray, params: np.ndarray) -> np.ndarray:
    """KINECT.md §7 projection written out independently of OpenCV (Brown–Conrady, p2 before p1)."""
    cx, cy, fx, fy, k1, k2, k3, k4, k5, k6, codx, cody, p2, p1 = params
    x, y = point_in_camera[0] / point_in_camera[2] - codx, point_in_camera[1] / point_in_camera[2] - cody
    r2 = x * x + y * y
    d = (1 + k1 * r2 + k2 * r2**2 + k3 * r2**3) / (1 + k4 * r2 + k5 * r2**2 + k6 * r2**3)
    xd = x * d + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * d + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.array([(xd + codx) * fx + cx, (yd + cody) * fy + cy])


def test_device_json_720p_follows_libk4a_pixel_conversion(shared_data):
    path = shared_data("azure_kinect_calibration", "pyk4a", "calibration.json")
    cal = sf.calibration.load_factory_calibration(path, color_resolution="720P", depth_mode="NFOV_UNBINNED")
    raw = json.load(open(path))["CalibrationInformation"]["Cameras"]
    color_norm = next(c for c in raw if c["Location"].endswith("PV0"))["Intrinsics"]["ModelParameters"]
    depth_norm = next(c for c in raw if c["Location"].endswith("D0"))["Intrinsics"]["ModelParameters"]
    k = cal.color.camera_matrix
    # 4:3 colour sensor, 720p: binned 1280x960, crop (0, 120), pixel-centre shift 0.5 (KINECT.md §6.2)
    assert k[0, 2] == pytest.approx(color_norm[0] * 1280 - 0.5)
    assert k[1, 2] == pytest.approx(color_norm[1] * 960 - 120 - 0.5)
    assert k[0, 0] == pytest.approx(color_norm[2] * 1280)
    assert k[1, 1] == pytest.approx(color_norm[3] * 960)
    assert (cal.color.width, cal.color.height) == (1280, 720)
    # NFOV unbinned: binned 1024², crop (192, 180)
    kd = cal.depth.camera_matrix
    assert kd[0, 2] == pytest.approx(depth_norm[0] * 1024 - 192 - 0.5)
    assert kd[1, 2] == pytest.approx(depth_norm[1] * 1024 - 180 - 0.5)
    assert (cal.depth.width, cal.depth.height) == (640, 576)
    # square pixels after conversion: the normalisations by width and height must not be swapped
    assert k[0, 0] / k[1, 1] == pytest.approx(1.0, abs=2e-3)
    assert cal.serial == "001514394512"


def test_extrinsics_are_millimetres_and_invert(shared_data):
    cal = sf.calibration.load_factory_calibration(shared_data("azure_kinect_calibration", "pyk4a", "calibration.json"))
    # MANIFEST: translation (-0.0321, -0.0022, 0.0039) m; the colour camera is ~6 deg tilted from the depth camera
    np.testing.assert_allclose(cal.color_from_depth[:3, 3], [-32.08, -2.21, 3.88], atol=0.01)
    assert 4.0 < np.degrees(np.arccos((np.trace(cal.color_from_depth[:3, :3]) - 1) / 2)) < 6.0
    # the JSON rotation is float32-rounded, so R^T R = I only to ~1e-8
    np.testing.assert_allclose(cal.depth_from_color @ cal.color_from_depth, np.eye(4), atol=1e-7)


def test_opencv_projection_matches_k4a_formula_p2_before_p1(shared_data):
    """Golden: cv2.projectPoints with our distortion vector = the SDK formula on the raw parameter order."""
    cal = sf.calibration.load_factory_calibration(shared_data("azure_kinect_calibration", "pyk4a", "calibration.json"))
    k, dist = cal.color.camera_matrix, cal.color.dist_coeffs
    params = np.array(
        [
            k[0, 2],
            k[1, 2],
            k[0, 0],
            k[1, 1],
            dist[0],
            dist[1],
            dist[4],
            dist[5],
            dist[6],
            dist[7],
            0,
            0,
            dist[3],
            dist[2],
        ]
    )
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-600, 600, 50), rng.uniform(-350, 350, 50), rng.uniform(800, 3000, 50)])
    ours, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), k, dist)
    ref = np.array([k4a_project(p, params) for p in pts])
    np.testing.assert_allclose(ours.reshape(-1, 2), ref, atol=1e-6)


def test_pyk4a_dump_matches_opencv_yaml_of_the_same_device(shared_data):
    """Golden: the 3-device rig's pyk4a dump vs the OpenCV YAML written from the same device."""
    dump = shared_data("azure_kinect_calibration", "multi_azure_3dev", "1m.json")
    yml = shared_data("azure_kinect_calibration", "multi_azure_3dev", "calib_1_000583592412.yaml")
    cal = sf.calibration.load_factory_calibration(dump)
    fs = cv2.FileStorage(str(yml), cv2.FILE_STORAGE_READ)
    np.testing.assert_allclose(cal.color.camera_matrix, fs.getNode("K").mat(), rtol=1e-6)
    np.testing.assert_allclose(cal.color.dist_coeffs, fs.getNode("dist").mat().reshape(-1), rtol=1e-6, atol=1e-12)
    assert (cal.color.width, cal.color.height) == (1280, 720)
    assert cal.color_from_depth[0, 3] == pytest.approx(-32.07, abs=0.01)


@pytest.mark.parametrize("resolution,size", [("1080P", (1920, 1080)), ("1536P", (2048, 1536)), ("3072P", (4096, 3072))])
def test_every_colour_resolution_keeps_the_principal_point_inside(shared_data, resolution, size):
    cal = sf.calibration.load_factory_calibration(
        shared_data("azure_kinect_calibration", "pyk4a", "calibration.json"), color_resolution=resolution
    )
    assert cal.color.image_size == size
    cx, cy = cal.color.camera_matrix[0, 2], cal.color.camera_matrix[1, 2]
    assert abs(cx - size[0] / 2) < 0.02 * size[0] and abs(cy - size[1] / 2) < 0.02 * size[1]


def test_16_9_calibration_is_renormalised_to_4_3():
    """A 16:9 raw calibration and its 4:3 equivalent give the same 720p intrinsics."""
    p169 = np.array([0.5, 0.5, 0.48, 0.85] + [0.0] * 10)
    p43 = factory.renormalise_16_9(p169)
    # centre stays at the centre: (0.5*2304 + 384) / 3072 = 0.5; fy scales by 2304/3072
    assert p43[1] == pytest.approx(0.5)
    assert p43[3] == pytest.approx(0.85 * 2304 / 3072)
    assert p43[0] == pytest.approx(0.5) and p43[2] == pytest.approx(0.48)


def test_bad_files_name_the_problem(tmp_path):
    with pytest.raises(sf.CalibrationError, match="not found"):
        sf.calibration.load_factory_calibration(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    with pytest.raises(sf.CalibrationError, match="line 1"):
        sf.calibration.load_factory_calibration(bad)
    other = tmp_path / "other.json"
    other.write_text('{"hello": 1}')
    with pytest.raises(sf.CalibrationError, match="CalibrationInformation"):
        sf.calibration.load_factory_calibration(other)
    short = tmp_path / "short.json"
    cam = {
        "Location": "CALIBRATION_CameraLocationD0",
        "Intrinsics": {"ModelType": "CALIBRATION_LensDistortionModelBrownConrady", "ModelParameters": [0.5] * 5},
    }
    short.write_text(
        json.dumps({"CalibrationInformation": {"Cameras": [cam, dict(cam, Location="CALIBRATION_CameraLocationPV0")]}})
    )
    with pytest.raises(sf.CalibrationError, match="at least 14"):
        sf.calibration.load_factory_calibration(short)


def test_unknown_mode_is_refused(shared_data):
    with pytest.raises(sf.CalibrationError, match="depth_mode"):
        sf.calibration.load_factory_calibration(
            shared_data("azure_kinect_calibration", "pyk4a", "calibration.json"), depth_mode="NFOV_9X9"
        )
