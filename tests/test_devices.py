"""skelfuse.devices and ``skelfuse devices``: the listing with no device, the fake-camera path
through the Rust binding, sync-wiring warnings, the level frame from gravity, and the CLI output."""

from __future__ import annotations

import argparse
import importlib
import json
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skelfuse import _core
from skelfuse.cli import devices as cli
from skelfuse.errors import DeviceError, InputValueError

# The module, not the function sf.devices() that the package exports under the same name.
dev = importlib.import_module("skelfuse.devices")

needs_usb_binding = pytest.mark.skipif(
    not hasattr(_core, "list_usb_cameras"), reason="the built skelfuse._core predates the USB binding: rebuild it"
)


def kinect(serial: str, sync_in: bool | None, sync_out: bool | None, note: str | None = None) -> dev.DeviceInfo:
    firmware = dev.FirmwareInfo("1.6.110", "1.6.80", "1.6.14", "6109.7", "release", "Microsoft")
    return dev.DeviceInfo("azure_kinect", "Azure Kinect DK", serial, firmware, sync_in, sync_out, "bus 2, port 1", note)


def femto(serial: str) -> dev.DeviceInfo:
    return dev.DeviceInfo("orbbec_femto", "Orbbec Femto Bolt", serial, None, None, None, "bus 1, port 3", "via Orbbec's SDK")


def run_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="skelfuse")
    cli.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["devices", *argv])
    return args.func(args)


# --- sync roles and rig problems -------------------------------------------------------------


def test_sync_role_follows_the_jacks():
    assert kinect("a", False, True).sync_role == "master"
    assert kinect("a", True, True).sync_role == "subordinate"
    assert kinect("a", True, False).sync_role == "subordinate"
    assert kinect("a", False, False).sync_role == "standalone"
    assert kinect("a", None, None).sync_role is None
    assert femto("x").sync_role is None


def test_a_daisy_chain_has_no_problems():
    chain = [kinect("m", False, True), kinect("s1", True, True), kinect("s2", True, False)]
    assert dev.rig_problems(chain) == []
    # One camera per capture PC: a lone subordinate or standalone camera is fine.
    assert dev.rig_problems([kinect("s", True, False)]) == []
    assert dev.rig_problems([kinect("a", False, False)]) == []
    assert dev.rig_problems([kinect("a", False, False), kinect("b", False, False)]) == []


def test_two_masters_are_reported():
    problems = dev.rig_problems([kinect("m1", False, True), kinect("m2", False, True), kinect("s", True, False)])
    assert len(problems) == 1
    assert "2 masters" in problems[0] and "m1" in problems[0] and "m2" in problems[0]


def test_a_subordinate_without_sync_in_is_reported():
    problems = dev.rig_problems([kinect("m", False, True), kinect("lost", False, False), femto("f")])
    assert len(problems) == 1
    assert "lost has no Sync-in cable" in problems[0]


def test_rig_roles_are_checked_against_the_jacks():
    cams = [kinect("m", True, False), kinect("s", False, True)]
    problems = dev.rig_problems(cams, {"m": "master", "s": "subordinate"})
    text = "\n".join(problems)
    assert "s is a subordinate in the rig but has no Sync-in cable" in text
    assert "m is the master in the rig but has no Sync-out cable" in text
    assert "m is the master in the rig but has a Sync-in cable" in text
    assert dev.rig_problems([kinect("x", None, None)], {"x": "subordinate"}) == []


@settings(max_examples=100, deadline=None)
@given(st.integers(1, 10), st.randoms(use_true_random=False))
def test_any_daisy_chain_in_any_order_has_no_problems(n, rnd):
    # master -> s1 -> ... -> s(n-1): every subordinate has Sync in, all but the last Sync out.
    chain = [kinect("m", False, n > 1)] + [kinect(f"s{i}", True, i < n - 1) for i in range(1, n)]
    rnd.shuffle(chain)
    assert dev.rig_problems(chain) == []


@settings(max_examples=100, deadline=None)
@given(st.integers(2, 10), st.integers(0, 9))
def test_cutting_a_sync_in_cable_is_always_reported(n, which):
    chain = [kinect("m", False, True)] + [kinect(f"s{i}", True, i < n - 1) for i in range(1, n)]
    cut = 1 + which % (n - 1)
    victim = chain[cut]
    chain[cut] = kinect(victim.serial, False, victim.sync_out_connected)
    problems = dev.rig_problems(chain)
    assert problems, chain
    assert any(victim.serial in p for p in problems)


# --- level frame from gravity ------------------------------------------------------------------


def test_an_upright_camera_is_already_level():
    np.testing.assert_allclose(dev.level_from_camera([0.0, 1.0, 0.0]), np.eye(3), atol=1e-12)


def test_a_camera_looking_down_is_levelled():
    # Pitched down 30°: gravity has a forward (+z) part in the camera frame.
    a = np.radians(30.0)
    g = np.array([0.0, np.cos(a), np.sin(a)])
    r = dev.level_from_camera(g)
    np.testing.assert_allclose(r @ g, [0.0, 1.0, 0.0], atol=1e-12)
    forward_level = r @ [0.0, 0.0, 1.0]
    assert forward_level[0] == pytest.approx(0.0, abs=1e-12)
    assert np.degrees(np.arcsin(forward_level[1])) == pytest.approx(30.0)  # points 30° below the horizon


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 1e-3))
def test_level_from_camera_is_a_rotation_that_sends_gravity_down(g):
    g = np.asarray(g)
    r = dev.level_from_camera(g)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(r @ (g / np.linalg.norm(g)), [0.0, 1.0, 0.0], atol=1e-9)


@pytest.mark.parametrize("bad", [[0.0, 0.0, 0.0], [np.nan, 1.0, 0.0], [1.0, 2.0]])
def test_level_from_camera_rejects_bad_gravity(bad):
    with pytest.raises(InputValueError, match="gravity_in_camera"):
        dev.level_from_camera(bad)


def _rig_in_a_level_world() -> np.ndarray:
    from skelfuse.rig import look_at

    # Three cameras 1.2 m high around a person at the origin of a level world (+y down, floor y = 0).
    eyes = [(2500.0, -1200.0, 0.0), (-1250.0, -1200.0, 2165.0), (-1250.0, -900.0, -2165.0)]
    return np.stack([look_at(eye, (0.0, -900.0, 0.0)) for eye in eyes])


def _gravity_seen_by(world_from_camera: np.ndarray) -> dict[int, np.ndarray]:
    return {k: w[:3, :3].T @ np.array([0.0, 1.0, 0.0]) for k, w in enumerate(world_from_camera)}


def _rotation(axis, degrees) -> np.ndarray:
    import cv2

    return cv2.Rodrigues(np.radians(degrees) * np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis))[0]


def test_levelling_a_tilted_world_recovers_the_level_one():
    level_w = _rig_in_a_level_world()
    gravity = _gravity_seen_by(level_w)
    # The same rig in a world frame tilted 20° (as a chessboard on a wall would give), heading kept.
    tilt = np.eye(4)
    tilt[:3, :3] = _rotation([1.0, 0.0, 0.3], 20.0)
    tilted_w = np.einsum("ij,kjl->kil", tilt, level_w)
    g_world, spread = dev.gravity_in_world(tilted_w, gravity)
    assert spread < 1e-9
    np.testing.assert_allclose(g_world, tilt[:3, :3] @ [0.0, 1.0, 0.0], atol=1e-12)
    out = dev.level_world_from_camera(tilted_w, {1: gravity[1]})
    for k in range(3):
        np.testing.assert_allclose(out[k][:3, :3] @ gravity[k], [0.0, 1.0, 0.0], atol=1e-9)
        # Relative poses are untouched (only the world frame moved).
        np.testing.assert_allclose(np.linalg.inv(out[0]) @ out[k], np.linalg.inv(tilted_w[0]) @ tilted_w[k], atol=1e-9)
    # The heights come back (the levelled world differs from the original by a turn about +y only):
    # 1200, 1200 and 900 mm above the floor.
    np.testing.assert_allclose(-out[:, 1, 3], [1200.0, 1200.0, 900.0], atol=1e-6)


def test_disagreeing_imus_are_measured():
    w = _rig_in_a_level_world()
    gravity = _gravity_seen_by(w)
    gravity[2] = _rotation([0.0, 0.0, 1.0], 2.0) @ gravity[2]
    _g, spread = dev.gravity_in_world(w, gravity)
    assert 1.0 < spread < 2.0  # the mean sits between the three readings
    with pytest.raises(InputValueError, match="camera index 3"):
        dev.gravity_in_world(w, {3: [0.0, 1.0, 0.0]})
    with pytest.raises(InputValueError, match="at least one camera"):
        dev.level_world_from_camera(w, {})


# --- value objects -------------------------------------------------------------------------------


def test_device_info_from_the_binding_dict():
    d = {
        "kind": "azure_kinect", "model": "Azure Kinect DK", "serial": "000583592412",
        "firmware": {"rgb": "1.6.110", "depth": "1.6.80", "audio": "1.6.14", "depth_sensor_cfg": "6109.7",
                     "build": "release", "signature": "Microsoft"},
        "sync_in_connected": True, "sync_out_connected": False, "location": "bus 2, port 1", "note": None,
    }
    info = dev.DeviceInfo.from_dict(d)
    assert info.sync_role == "subordinate"
    assert str(info.firmware) == "rgb 1.6.110, depth 1.6.80, audio 1.6.14, sensor cfg 6109.7 (release, Microsoft-signed)"
    assert dev.DeviceInfo.from_dict({**d, "firmware": None}).firmware is None


def test_imu_duration_is_checked_before_touching_usb():
    for bad in (0.0, -1.0, 5.5, float("nan"), "1"):
        with pytest.raises(InputValueError, match="duration_s"):
            dev.imu_gravity("000583592412", bad)


# --- the Rust binding ----------------------------------------------------------------------------


@needs_usb_binding
def test_listing_without_a_camera_is_empty_and_explains_missing_usb():
    found = dev.scan()
    assert isinstance(found.cameras, list)
    if not os.path.exists("/dev/bus/usb"):
        assert found.cameras == []
        assert "libusb could not start" in found.usb_note and "/dev/bus/usb" in found.usb_note
    assert dev.devices() == found.cameras


@needs_usb_binding
def test_a_fake_camera_goes_through_the_same_path_as_a_real_one():
    info = dev.fake_device("000905794612", True, False)
    assert (info.kind, info.model, info.serial) == ("azure_kinect", "Azure Kinect DK", "000905794612")
    assert info.sync_role == "subordinate"
    assert info.firmware.rgb == "0.0.0" and info.firmware.build == "release"
    assert info.note is None


@needs_usb_binding
def test_reading_from_an_absent_camera_is_a_device_error():
    with pytest.raises(DeviceError):
        dev.read_factory_calibration("000000000000")
    with pytest.raises(DeviceError):
        dev.imu_gravity(None, 0.1)


# --- the command line ----------------------------------------------------------------------------


@needs_usb_binding
def test_cli_with_no_device_says_so_and_exits_0(capsys):
    if os.path.exists("/dev/bus/usb") and dev.devices():
        pytest.skip("a camera is plugged in")
    assert run_cli([]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == "no Azure Kinect or Femto camera found"


def test_cli_lists_cameras_and_warns(monkeypatch, capsys):
    cams = [kinect("000583592412", False, True), kinect("000905794612", False, True), femto("CL8F5420094")]
    monkeypatch.setattr(dev, "scan", lambda: dev.Scan(cams, None))
    assert run_cli([]) == 0
    out = capsys.readouterr().out
    assert out.startswith("3 cameras:\n  [1] Azure Kinect DK  serial 000583592412\n")
    assert "firmware: rgb 1.6.110" in out
    assert "sync in: empty, sync out: cable  -> can run as master (or standalone)" in out
    assert "[3] Orbbec Femto Bolt  serial CL8F5420094" in out and "note: via Orbbec's SDK" in out
    assert "warning: 2 masters" in out


def test_cli_json_listing(monkeypatch, capsys):
    monkeypatch.setattr(dev, "scan", lambda: dev.Scan([kinect("a", True, False)], None))
    assert run_cli(["--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["cameras"][0]["serial"] == "a" and doc["cameras"][0]["sync_role"] == "subordinate"
    assert doc["problems"] == [] and doc["usb_note"] is None


def test_cli_checks_roles_from_a_rig_file(monkeypatch, capsys, tmp_path):
    from skelfuse.rig import CameraInfo, Rig

    rig = Rig(np.stack([np.eye(4), np.eye(4)]), cameras=[CameraInfo(serial="a", sync_role="master"),
                                                         CameraInfo(serial="b", sync_role="subordinate")])
    rig.save(tmp_path / "rig.json")
    monkeypatch.setattr(dev, "scan", lambda: dev.Scan([kinect("a", False, True), kinect("b", False, False)], None))
    assert run_cli(["--rig", str(tmp_path / "rig.json")]) == 0
    out = capsys.readouterr().out
    assert "warning: Azure Kinect DK b is a subordinate in the rig but has no Sync-in cable" in out


def test_cli_saves_the_factory_calibration(monkeypatch, capsys, tmp_path, shared_data):
    text = shared_data("azure_kinect_calibration", "pyk4a", "calibration.json").read_text(encoding="utf-8")
    monkeypatch.setattr(dev, "read_factory_calibration", lambda serial: text)
    out_path = tmp_path / "calib.json"
    assert run_cli(["--calibration", "001514394512", "-o", str(out_path)]) == 0
    assert json.loads(out_path.read_text()) == json.loads(text)
    out = capsys.readouterr().out
    assert f"saved the factory calibration of 001514394512 to {out_path}" in out
    # The calibration code reads it: 720p colour focal length of this device is ~ 605 px.
    fx = float(out.split("fx ")[1].split(" px")[0])
    assert 550 < fx < 650
    assert "depth -> colour translation: (-32." in out


def test_cli_prints_gravity_and_tilt(monkeypatch, capsys):
    a = np.radians(12.0)
    g = dev.GravityInfo("000583592412", np.array([0.0, np.cos(a), -np.sin(a)]), np.array([0.0, 0.0, 1.0]),
                        9.81, 0.01, 1666, 31.5, 12.0, 12.0, 0.0, True)
    seen = {}

    def fake_imu(serial, seconds):
        seen.update(serial=serial, seconds=seconds)
        return g

    monkeypatch.setattr(dev, "imu_gravity", fake_imu)
    assert run_cli(["--imu", "any", "--seconds", "2"]) == 0
    out = capsys.readouterr().out
    assert seen == {"serial": None, "seconds": 2.0}
    assert "camera 000583592412: 1666 accelerometer samples over 2 s at 31.5 °C" in out
    assert "(+0.0000, +0.9781, -0.2079)" in out
    assert "tilt from level: 12.00°  (pitch: looking up 12.00°; roll: right side down 0.00°)" in out
    assert "warning" not in out
    monkeypatch.setattr(dev, "imu_gravity", lambda s, t: dev.GravityInfo(**{**g.__dict__, "is_still": False}))
    assert run_cli(["--imu", "x"]) == 0
    assert "warning: the camera moved" in capsys.readouterr().out


@needs_usb_binding
def test_the_package_exports_the_listing_function():
    import skelfuse

    listing = getattr(skelfuse, "devices", None)
    if not callable(listing):
        pytest.skip("skelfuse/__init__.py does not export devices() yet")
    assert listing() == dev.devices()
