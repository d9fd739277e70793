"""``skelfuse calibrate``: chessboard folders with factory calibrations, skeleton recordings, drift check, errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import skelfuse as sf
from skelfuse.calibration.geometry import invert, rotation_angle_deg
from skelfuse.cli import main
from skelfuse.rig import look_at
from skelfuse.sim.chessboard import render_board

DUAL = "azure_kinect_dual_bodytracking_csv"


def test_help_explains_the_methods(capsys):
    with pytest.raises(SystemExit) as e:
        main(["calibrate", "chessboard", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "INNER corners" in out and "--factory" in out and "examples:" in out


def test_skeletons_then_check(shared_data, tmp_path, capsys):
    d = shared_data(DUAL, "bjarne_trial")
    rig_path = tmp_path / "rig.json"
    argv = [
        "calibrate",
        "skeletons",
        str(d / "01_master"),
        str(d / "01_sub"),
        "-o",
        str(rig_path),
        "--sync-role",
        "0=master",
        "--sync-role",
        "1=subordinate",
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "rotated 48.4 deg" in out and "median_mm" in out
    rig = sf.Rig.load(rig_path)
    assert [c.sync_role for c in rig.cameras] == ["master", "subordinate"]
    assert rig.method == "skeletons" and rotation_angle_deg(rig.world_from_camera[1][:3, :3]) == pytest.approx(
        48.4, abs=0.5
    )
    assert (tmp_path / "rig.png").stat().st_size > 10_000
    # the same rig on another set of the same session: nothing moved
    assert main(["calibrate", "check", "--rig", str(rig_path), str(d / "02_master"), str(d / "02_sub")]) == 0
    assert "no camera moved" in capsys.readouterr().out


def render_folders(tmp_path, intrinsics, board, world_from_camera, frames=4):
    """One folder of rendered board images per camera (supersample 1 keeps these end-to-end tests fast)."""
    centre = board.object_points().mean(axis=0)
    rng = np.random.default_rng(0)
    for k in range(len(world_from_camera)):
        (tmp_path / f"cam{k}").mkdir()
    for f in range(frames):
        tilt = cv2.Rodrigues(rng.uniform(-0.3, 0.3, 3))[0]
        wb = np.eye(4)
        wb[:3, :3] = tilt
        wb[:3, 3] = -tilt @ centre
        for k, w in enumerate(world_from_camera):
            img = render_board(board, intrinsics, invert(w) @ wb, rng=rng, supersample=1, blur_sigma_px=0.8)
            cv2.imwrite(str(tmp_path / f"cam{k}" / f"{f:03d}.png"), img)


def assert_close_pose(got, truth):
    # coarse tolerance (un-antialiased renders, 4 frames): a wrong colour/depth composition is off by
    # >= 6 deg / 30 mm (the factory extrinsics), which this still catches
    assert rotation_angle_deg(got[:3, :3] @ truth[:3, :3].T) < 0.3
    assert np.linalg.norm(got[:3, 3] - truth[:3, 3]) < 5.0


@pytest.mark.parametrize("images", ["color", "ir"])
def test_chessboard_with_factory_calibration(shared_data, tmp_path, capsys, images):
    factory_json = shared_data("azure_kinect_calibration", "pyk4a", "calibration.json")
    cal = sf.calibration.load_factory_calibration(factory_json, color_resolution="720P")
    board = sf.calibration.Chessboard(9, 6, 60.0)
    world_from_camera = [look_at([-500, 0, -1500], [0, 0, 0]), look_at([500, 0, -1500], [0, 0, 0])]
    render_folders(tmp_path, cal.color if images == "color" else cal.depth, board, world_from_camera)
    rig_path = tmp_path / "rig.json"
    argv = ["calibrate", "chessboard", "--board", "9x6", "--square-mm", "60", "--images", images, "-o", str(rig_path)]
    for k in (0, 1):
        argv += ["--camera", f"{k}={tmp_path / f'cam{k}'}", "--factory", f"{k}={factory_json}"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "4 frames used, 0 rejected" in out
    rig = sf.Rig.load(rig_path)
    assert rig.cameras[0].serial == "001514394512"
    relative = invert(world_from_camera[0]) @ world_from_camera[1]
    if images == "color":
        np.testing.assert_allclose(rig.cameras[1].depth_from_color, cal.depth_from_color)
        assert_close_pose(rig.world_from_camera[1], cal.depth_from_color @ relative @ invert(cal.depth_from_color))
    else:  # IR images are the depth camera's own: no colour->depth step
        assert rig.cameras[1].depth_from_color is None
        assert_close_pose(rig.world_from_camera[1], relative)
    assert (tmp_path / "rig.png").exists()


def test_bad_arguments_give_a_clear_error(tmp_path, capsys):
    (tmp_path / "a").mkdir()
    assert (
        main(
            [
                "calibrate",
                "chessboard",
                "--board",
                "nine",
                "--square-mm",
                "15",
                "--camera",
                f"0={tmp_path / 'a'}",
                "-o",
                "x.json",
            ]
        )
        == 2
    )
    assert "expected COLSxROWS like 9x6" in capsys.readouterr().err
    assert (
        main(
            [
                "calibrate",
                "chessboard",
                "--board",
                "9x6",
                "--square-mm",
                "15",
                "--camera",
                f"0={tmp_path / 'missing'}",
                "-o",
                "x.json",
            ]
        )
        == 2
    )
    assert "does not exist" in capsys.readouterr().err
    assert main(["calibrate", "skeletons", str(tmp_path / "a"), "-o", "x.json"]) == 2
    assert "at least two recordings" in capsys.readouterr().err
    assert (
        main(
            [
                "calibrate",
                "skeletons",
                str(tmp_path / "a"),
                str(tmp_path / "a"),
                "-o",
                "x.json",
                "--sync-role",
                "0=boss",
            ]
        )
        == 2
    )
    assert "--sync-role" in capsys.readouterr().err
    for extra, message in [(["--floor", "--gravity", "0,1"], "--gravity: expected three numbers X,Y,Z"),
                           (["--gravity", "0,1,0"], "give it with --floor")]:
        assert main(["calibrate", "skeletons", str(tmp_path / "a"), str(tmp_path / "a"), "-o", "x.json", *extra]) == 2
        assert message in capsys.readouterr().err
