"""N-camera board calibration on synthetic images rendered from known poses (sim/chessboard.py).

Cameras stand on an arc 2 m from a 9x6 board (80 mm squares, ~0.8 m wide) that is moved and tilted
by hand; images 800x600 with an Azure-Kinect-like rational lens, 0.6 px blur and 1.5 grey-level
noise. Rendered images are cached per module (rendering dominates the run time).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import skelfuse as sf
from skelfuse.calibration import CameraIntrinsics, CharucoBoard, Chessboard
from skelfuse.calibration.chessboard import calibrate_chessboard, calibrate_from_detections, detect_image_sets
from skelfuse.calibration.geometry import invert, make_transform, rotation_angle_deg, rotation_from_rotvec
from skelfuse.rig import look_at
from skelfuse.sim.chessboard import render_board

BOARD = Chessboard(9, 6, 80.0)
K = np.array([[700.0, 0, 400], [0, 700.0, 300], [0, 0, 1]])
DIST = np.array([0.1, -0.2, 0.0005, -0.0003, 0.05, 0.0, 0.0, 0.0])
INTR = CameraIntrinsics(K, DIST, 800, 600)
#: A K4A-like colour→depth offset: the depth camera 32 mm to the side, tilted 6 degrees.
DEPTH_FROM_COLOR = invert(make_transform(rotation_from_rotvec(np.radians([6.0, 0, 0])), [-32.0, -2.0, 4.0]))


def arc_rig(k: int, span_deg: float = 80.0, distance_mm: float = 2000.0, upside_down: tuple[int, ...] = ()):
    """world_from_color float64[K,4,4]: cameras on an arc looking at the board centre (world origin)."""
    out = []
    for i in range(k):
        a = np.radians(-span_deg / 2 + span_deg * i / max(k - 1, 1))
        m = look_at(distance_mm * np.array([np.sin(a), -0.05, -np.cos(a)]), [0.0, 0.0, 0.0])
        if i in upside_down:
            m = m @ make_transform(rotation_from_rotvec([0, 0, np.pi]), [0, 0, 0])
        out.append(m)
    return np.stack(out)


def board_poses(n: int, seed: int, board=BOARD) -> np.ndarray:
    """world_from_board: the board's centre near the origin, tilted up to ~20 degrees each way."""
    rng = np.random.default_rng(seed)
    centre = board.object_points().mean(axis=0)
    return np.stack(
        [
            make_transform(rotation_from_rotvec(rng.uniform(-0.35, 0.35, 3)), rng.uniform(-150, 150, 3))
            @ make_transform(np.eye(3), -centre)
            for _ in range(n)
        ]
    )


def render_sets(world_from_color, world_from_board, board=BOARD, visible=None, seed=0):
    rng = np.random.default_rng(seed)
    sets = {}
    for k, w in enumerate(world_from_color):
        frames = range(len(world_from_board)) if visible is None else visible[k]
        sets[k] = {f: render_board(board, INTR, invert(w) @ world_from_board[f], rng=rng) for f in frames}
    return sets


def as_lists(sets):
    """Camera → list of images, frames that a camera did not see replaced by a blank image."""
    n = max(max(s) for s in sets.values()) + 1
    blank = np.full((INTR.height, INTR.width), 110, np.uint8)
    return {k: [s.get(f, blank) for f in range(n)] for k, s in sets.items()}


def pose_errors(result, truth_world_from_depth):
    """(max rotation error deg, max translation error mm) against the truth, world = camera 0's depth frame."""
    ref = invert(truth_world_from_depth[0])
    rot, trans = [], []
    for k, est in enumerate(result.rig.world_from_camera):
        t = ref @ truth_world_from_depth[k]
        rot.append(rotation_angle_deg(est[:3, :3] @ t[:3, :3].T))
        trans.append(float(np.linalg.norm(est[:3, 3] - t[:3, 3])))
    return max(rot), max(trans)


@pytest.fixture(scope="module")
def three_cameras():
    truth = arc_rig(3)
    boards = board_poses(8, seed=1)
    images = as_lists(render_sets(truth, boards))
    return truth, boards, images, detect_image_sets(images, BOARD)  # detections cached for the module


@pytest.mark.parametrize("k", [3, 5])
def test_synthetic_rig_is_recovered_to_a_tenth_of_a_degree_and_a_millimetre(k, three_cameras):
    if k == 3:
        truth, _, _, dets = three_cameras
        result = calibrate_from_detections(dets, BOARD, intrinsics={i: INTR for i in range(k)})
    else:
        truth = arc_rig(5)
        images = as_lists(render_sets(truth, board_poses(8, seed=2), seed=1))
        result = calibrate_chessboard(images, BOARD, intrinsics={i: INTR for i in range(k)})
    rot, trans = pose_errors(result, truth)
    assert rot <= 0.1 and trans <= 1.0, (rot, trans)
    assert result.rms_px < 0.3
    assert all(len(c.frames_used) == 8 and not c.frames_rejected for c in result.cameras)
    assert result.rig.method == "chessboard" and result.rig.world_frame == "camera:0"


def test_colour_to_depth_extrinsics_put_the_rig_in_depth_frames(three_cameras):
    truth_color, _, _, dets = three_cameras
    d_from_c = {i: DEPTH_FROM_COLOR for i in range(3)}
    result = calibrate_from_detections(
        dets,
        BOARD,
        intrinsics={i: INTR for i in range(3)},
        depth_from_color=d_from_c,
        serials={0: "000583592412"},
        sync_roles={0: "master", 1: "subordinate"},
    )
    truth_depth = np.stack([w @ invert(DEPTH_FROM_COLOR) for w in truth_color])
    rot, trans = pose_errors(result, truth_depth)
    assert rot <= 0.1 and trans <= 1.0
    assert result.rig.cameras[0].serial == "000583592412"
    assert [c.sync_role for c in result.rig.cameras] == ["master", "subordinate", None]
    np.testing.assert_allclose(result.rig.cameras[1].depth_from_color, DEPTH_FROM_COLOR)


def test_board_world_frame(three_cameras):
    truth, boards, _, dets = three_cameras
    result = calibrate_from_detections(dets, BOARD, intrinsics={i: INTR for i in range(3)}, world="board")
    # world = the board of the first frame: camera k's pose is board0_from_camera
    expected = invert(boards[0]) @ truth[1]
    got = result.rig.world_from_camera[1]
    assert rotation_angle_deg(got[:3, :3] @ expected[:3, :3].T) < 0.1
    assert np.linalg.norm(got[:3, 3] - expected[:3, 3]) < 1.5
    assert result.rig.world_frame.startswith("board:")


def test_upside_down_camera_180_degree_ambiguity_is_detected():
    truth = arc_rig(2, span_deg=60, upside_down=(1,))
    images = as_lists(render_sets(truth, board_poses(6, seed=3)))
    result = calibrate_chessboard(images, BOARD, intrinsics={0: INTR, 1: INTR})
    assert [c.flipped for c in result.cameras] == [False, True]
    assert any("180 deg" in w for w in result.warnings)
    rot, trans = pose_errors(result, truth)
    assert rot <= 0.1 and trans <= 1.0


def test_cameras_that_never_see_the_board_together_are_chained():
    """Camera 0 and 2 share no frame; camera 1 sees the board with each of them."""
    truth = arc_rig(3)
    boards = board_poses(8, seed=4)
    visible = {0: range(0, 4), 1: range(0, 8), 2: range(4, 8)}
    images = as_lists(render_sets(truth, boards, visible=visible))
    result = calibrate_chessboard(images, BOARD, intrinsics={i: INTR for i in range(3)})
    rot, trans = pose_errors(result, truth)
    assert rot <= 0.1 and trans <= 1.5
    assert "not found" in result.cameras[0].frames_rejected["0004"]


def test_disconnected_camera_is_named_with_what_to_do():
    truth = arc_rig(3)
    boards = board_poses(6, seed=5)
    visible = {0: range(0, 3), 1: range(0, 3), 2: range(3, 6)}
    images = as_lists(render_sets(truth, boards, visible=visible))
    with pytest.raises(
        sf.CalibrationError, match=r"camera 2 .*capture the board where camera\(s\) 2 and another camera"
    ):
        calibrate_chessboard(images, BOARD, intrinsics={i: INTR for i in range(3)})


def test_charuco_board_needs_no_flip_resolution():
    board = CharucoBoard(8, 6, 90.0, 70.0)
    truth = arc_rig(2, span_deg=60, upside_down=(1,))
    images = as_lists(render_sets(truth, board_poses(6, seed=6, board=board), board=board))
    result = calibrate_chessboard(images, board, intrinsics={0: INTR, 1: INTR})
    assert not any(c.flipped for c in result.cameras)
    rot, trans = pose_errors(result, truth)
    assert rot <= 0.1 and trans <= 1.5


def test_bad_inputs(tmp_path, three_cameras):
    _, _, images, _ = three_cameras
    with pytest.raises(sf.CalibrationError, match="camera 1: the board was found in none"):
        calibrate_chessboard(
            {0: images[0][:4], 1: [np.full((600, 800), 110, np.uint8)] * 3}, BOARD, intrinsics={0: INTR, 1: INTR}
        )
    small = [cv2.resize(i, (400, 300)) for i in images[1][:2]]
    with pytest.raises(sf.CalibrationError, match="differs from the first image"):
        calibrate_chessboard({0: images[0][:4], 1: images[1][:2] + small}, BOARD)
    with pytest.raises(sf.CalibrationError, match="intrinsics are for 800x600"):
        calibrate_chessboard({0: images[0][:4], 1: small}, BOARD, intrinsics={0: INTR, 1: INTR})
    with pytest.raises(sf.CalibrationError, match="only 2 usable views"):
        calibrate_chessboard({0: images[0][:4], 1: images[1][:2]}, BOARD, intrinsics={0: INTR})
    (tmp_path / "cam0").mkdir()
    (tmp_path / "cam0" / "0001.png").write_bytes(b"garbage")
    with pytest.raises(sf.CalibrationError, match="0001.png"):
        calibrate_chessboard({0: tmp_path / "cam0", 1: images[1]}, BOARD)
    with pytest.raises(sf.CalibrationError, match="not a folder"):
        calibrate_chessboard({0: tmp_path / "nope", 1: images[1]}, BOARD)


def test_folders_are_matched_by_file_name(tmp_path, three_cameras):
    _, _, images, _ = three_cameras
    for k in (0, 1):
        d = tmp_path / f"cam{k}"
        d.mkdir()
        for f, img in enumerate(images[k][:4]):
            cv2.imwrite(str(d / f"shot_{f:02d}.png"), img)
    result = calibrate_chessboard({0: tmp_path / "cam0", 1: tmp_path / "cam1"}, BOARD, intrinsics={0: INTR, 1: INTR})
    assert result.frame_keys == [f"shot_{f:02d}" for f in range(4)]


def test_cached_detections_are_not_modified(three_cameras):
    _, _, _, dets = three_cameras
    before = {c: {k: d.image_points.copy() for k, d in v.items()} for c, v in dets.items()}
    calibrate_from_detections(dets, BOARD, intrinsics={i: INTR for i in range(3)})
    for c, v in dets.items():
        for k, d in v.items():
            np.testing.assert_array_equal(d.image_points, before[c][k])


def test_too_oblique_views_are_rejected_and_reported(three_cameras):
    _, _, images, _ = three_cameras
    centre = BOARD.object_points().mean(axis=0)
    # the board turned 72 deg away from camera 1 (still detectable, but corners are poor)
    camera_from_board = make_transform(rotation_from_rotvec([0, np.radians(72), 0]), [0, 0, 1500]) @ make_transform(
        np.eye(3), -centre
    )
    oblique = render_board(BOARD, INTR, camera_from_board, rng=np.random.default_rng(0))
    blank = np.full((INTR.height, INTR.width), 110, np.uint8)
    sets = {0: images[0][:4] + [blank], 1: images[1][:4] + [oblique]}
    result = calibrate_chessboard(sets, BOARD, intrinsics={0: INTR, 1: INTR})
    assert "too oblique (72 deg" in result.cameras[1].frames_rejected["0004"]
    assert "not found" in result.cameras[0].frames_rejected["0004"]
    assert "0004" in result.rig.residuals["per_camera"][1]["frames_rejected"]


def test_too_few_usable_frames(three_cameras):
    _, _, images, _ = three_cameras
    with pytest.raises(sf.CalibrationError, match="camera 1: only 2 usable board views of 2 .need 3."):
        calibrate_chessboard({0: images[0][:4], 1: images[1][:2]}, BOARD, intrinsics={0: INTR, 1: INTR})


# ----------------------------------------------------------------------------- real images
def test_bundle_adjustment_matches_opencv_stereo_calibrate_on_real_images(shared_data):
    """Golden: with intrinsics fixed, our pose graph + bundle adjustment minimises the same
    reprojection error as cv2.stereoCalibrate(CALIB_FIX_INTRINSIC) and must land on its R, T
    (differences: only our Huber weights, inactive below 1 px)."""
    folder = shared_data("chessboard_stereo_ximea_9x6")
    board = Chessboard(9, 6, 24.0)
    left, right = sorted(folder.glob("left*.jpg"))[::2], sorted(folder.glob("right*.jpg"))[::2]
    dets = detect_image_sets({0: [str(p) for p in left], 1: [str(p) for p in right]}, board)
    intr = {}
    for c in (0, 1):
        ok = [d for d in dets[c].values() if d.ok]
        intr[c], _, _ = sf.calibration.stereo._calibrate_from_detections(ok, False, f"camera {c}")
    ours = invert(calibrate_from_detections(dets, board, intrinsics=intr).rig.world_from_camera[1])
    keys = sorted(k for k in dets[0] if dets[0][k].ok and dets[1][k].ok)
    rms, *_, r, t, _, _ = cv2.stereoCalibrate(
        [dets[0][k].object_points.astype(np.float32) for k in keys],
        [dets[0][k].image_points.astype(np.float32) for k in keys],
        [dets[1][k].image_points.astype(np.float32) for k in keys],
        intr[0].camera_matrix,
        intr[0].dist_coeffs,
        intr[1].camera_matrix,
        intr[1].dist_coeffs,
        (640, 512),
        flags=cv2.CALIB_FIX_INTRINSIC,
        criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12),
    )
    assert rotation_angle_deg(ours[:3, :3] @ r.T) < 1e-3  # measured 1e-6 deg
    assert np.linalg.norm(ours[:3, 3] - t.reshape(3)) < 1e-2  # measured 6e-6 mm


def test_the_same_images_for_two_cameras_are_refused_not_made_an_identity_rig(three_cameras, tmp_path):
    """One folder given for two cameras, or the same images under two names: an error that says so."""
    _, _, images, dets = three_cameras
    with pytest.raises(sf.CalibrationError, match="cameras 0 and 2 came out at the same pose"):
        calibrate_from_detections({0: dets[0], 1: dets[1], 2: dets[0]}, BOARD, intrinsics={i: INTR for i in range(3)})
    folder = tmp_path / "cam0"
    folder.mkdir()
    for i, image in enumerate(images[0]):
        cv2.imwrite(str(folder / f"{i:03d}.png"), image)
    with pytest.raises(sf.CalibrationError, match="cameras 0 and 1 were given the same image folder"):
        calibrate_chessboard({0: folder, 1: tmp_path / "cam0" / ".." / "cam0"}, BOARD)
