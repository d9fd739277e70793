"""The classic two-camera path (stereo_calibrate) on real image sets, and the bad-input cases.

The ximea set's square size is not recorded; the author's T (91.2, -2.6, 12.2) and our estimate in
square units (3.83 squares) imply 24.0 mm squares, which we pass so the baseline is comparable.
Its 0.24 px RMS is reproduced by the classic detector with an 11×11 sub-pixel window (our default).
"""

from __future__ import annotations

import warnings

import cv2
import numpy as np
import pytest

import skelfuse as sf
from skelfuse.calibration.geometry import rotation_angle_deg

XIMEA_SQUARE_MM = 24.0


def pairs(folder):
    left = sorted(folder.glob("left*.jpg"))
    right = sorted(folder.glob("right*.jpg"))
    assert len(left) == len(right) > 0
    return [str(p) for p in left], [str(p) for p in right]


@pytest.fixture(scope="module")
def ximea(shared_data):
    folder = shared_data("chessboard_stereo_ximea_9x6")
    left, right = pairs(folder)
    result = sf.calibration.stereo_calibrate(left, right, board=(9, 6), square_mm=XIMEA_SQUARE_MM)
    fs = cv2.FileStorage(str(folder / "extrinsics.yml"), cv2.FILE_STORAGE_READ)
    return result, fs.getNode("R").mat(), fs.getNode("T").mat().reshape(3)


def test_ximea_rms_matches_the_published_calibration(ximea):
    result, _, _ = ximea
    assert result.rms_px == pytest.approx(0.24, rel=0.10)
    assert len(result.used) == 25 and not result.rejected
    assert not result.warnings


def test_ximea_rotation_and_baseline_match_extrinsics_yml(ximea):
    result, r_author, t_author = ximea
    assert result.right_from_left.shape == (4, 4)
    assert rotation_angle_deg(result.right_from_left[:3, :3] @ r_author.T) <= 0.2
    assert result.baseline_mm == pytest.approx(np.linalg.norm(t_author), rel=0.01)
    # the direction of the baseline does not depend on the square size
    t = result.right_from_left[:3, 3]
    cos = t @ t_author / (np.linalg.norm(t) * np.linalg.norm(t_author))
    assert np.degrees(np.arccos(min(cos, 1.0))) < 1.0


def test_webcam_set_warns_that_the_geometry_is_degenerate(shared_data):
    left, right = pairs(shared_data("chessboard_stereo_webcam_7x5"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = sf.calibration.stereo_calibrate(left[:8], right[:8], board=(7, 5), square_mm=20.0)
    messages = [str(w.message) for w in caught if issubclass(w.category, sf.calibration.CalibrationWarning)]
    assert any("degenerate" in m and "face-on" in m for m in messages)
    assert result.warnings == messages


def test_wrong_board_size_says_board_not_found(shared_data):
    left, right = pairs(shared_data("chessboard_stereo_webcam_7x5"))
    with pytest.raises(sf.CalibrationError, match="found in none"):
        sf.calibration.stereo_calibrate(left[:4], right[:4], board=(9, 6), square_mm=20.0)


def test_too_few_pairs(shared_data):
    left, right = pairs(shared_data("chessboard_stereo_ximea_9x6"))
    with pytest.raises(sf.CalibrationError, match="only 2 usable views"):
        sf.calibration.stereo_calibrate(left[:2], right[:2], board=(9, 6), square_mm=24.0)


def test_unreadable_and_mismatched_inputs(tmp_path, shared_data):
    left, right = pairs(shared_data("chessboard_stereo_ximea_9x6"))
    broken = tmp_path / "broken.jpg"
    broken.write_bytes(b"not a jpeg")
    with pytest.raises(sf.CalibrationError, match="broken.jpg"):
        sf.calibration.stereo_calibrate([str(broken)], [right[0]], board=(9, 6), square_mm=24.0)
    with pytest.raises(sf.CalibrationError, match="pairs must match"):
        sf.calibration.stereo_calibrate(left[:3], right[:2], board=(9, 6), square_mm=24.0)
    small = cv2.resize(cv2.imread(left[1]), (320, 256))
    with pytest.raises(sf.CalibrationError, match="differs from the first image"):
        sf.calibration.stereo_calibrate([left[0], small], right[:2], board=(9, 6), square_mm=24.0)
    with pytest.raises(sf.CalibrationError, match="square_mm"):
        sf.calibration.stereo_calibrate(left[:2], right[:2], board=(9, 6))


def test_blurred_frames_are_rejected_with_a_reason(shared_data):
    left, _ = pairs(shared_data("chessboard_stereo_ximea_9x6"))
    board = sf.calibration.Chessboard(9, 6, 24.0)
    img = cv2.imread(left[0], cv2.IMREAD_GRAYSCALE)
    assert sf.calibration.detect(img, board).ok
    blurred = cv2.GaussianBlur(img, (0, 0), 2.2)
    det = sf.calibration.detect(blurred, board)
    assert not det.ok and ("blurred" in det.rejected or "not found" in det.rejected)


def test_known_intrinsics_are_kept_fixed(shared_data):
    """green_screen's path: intrinsics given (here the author's), only the extrinsics are solved."""
    folder = shared_data("chessboard_stereo_ximea_9x6")
    fs = cv2.FileStorage(str(folder / "intrinsics.yml"), cv2.FILE_STORAGE_READ)
    intr = [
        sf.calibration.CameraIntrinsics(fs.getNode(k).mat(), fs.getNode(d).mat().reshape(-1)[:8], 640, 512)
        for k, d in (("M1", "D1"), ("M2", "D2"))
    ]
    left, right = pairs(folder)
    result = sf.calibration.stereo_calibrate(
        left[::2],
        right[::2],
        board=(9, 6),
        square_mm=XIMEA_SQUARE_MM,
        left_intrinsics=intr[0],
        right_intrinsics=intr[1],
    )
    np.testing.assert_array_equal(result.left.camera_matrix, intr[0].camera_matrix)
    np.testing.assert_allclose(result.right.dist_coeffs, intr[1].dist_coeffs)
    ext = cv2.FileStorage(str(folder / "extrinsics.yml"), cv2.FILE_STORAGE_READ)
    assert rotation_angle_deg(result.right_from_left[:3, :3] @ ext.getNode("R").mat().T) <= 0.2
    assert result.baseline_mm == pytest.approx(np.linalg.norm(ext.getNode("T").mat()), rel=0.01)
    assert result.rms_px < 0.3


@pytest.mark.parametrize("turn", ["none", "half_turn", "mirror", "mirror_half_turn"])
def test_canonical_order_is_right_handed_and_left_to_right(turn):
    board = sf.calibration.Chessboard(5, 4, 10.0)
    grid = np.stack(np.meshgrid(np.arange(5) * 30.0 + 100, np.arange(4) * 30.0 + 50), axis=-1)  # [rows, cols, 2]
    labelled = {
        "none": grid,
        "half_turn": grid[::-1, ::-1],
        "mirror": grid[::-1, :],
        "mirror_half_turn": grid[:, ::-1],
    }[turn]
    pts, ids = sf.calibration.board.canonical_order(labelled.reshape(-1, 2), board)
    np.testing.assert_array_equal(pts, grid.reshape(-1, 2))
    np.testing.assert_array_equal(ids, np.arange(20))
