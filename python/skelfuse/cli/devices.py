"""``skelfuse devices``: list the cameras on this machine, check their sync wiring, save a factory
calibration, or measure a camera's tilt from its IMU."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import textwrap
from pathlib import Path
from typing import TextIO

EPILOG = """examples:
  skelfuse devices                                   list cameras and warn about sync wiring
  skelfuse devices --rig rig.json                    also check each camera's role in the rig
  skelfuse devices --calibration 000583592412 -o calib.json
  skelfuse devices --imu 000583592412 --seconds 2    gravity and tilt of a resting camera

Linux: if a camera is listed with "permission denied", install the udev rule (see docs/usb.md)."""


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "devices",
        help="list Azure Kinect / Femto cameras, check sync cables, save factory calibration, read IMU tilt",
        description=textwrap.fill(
            "List the Azure Kinect and Orbbec Femto cameras plugged into this machine, over USB, without "
            "Microsoft's SDK: serial number, firmware versions and which sync jacks have a cable, with "
            "warnings about the wiring (two masters, a subordinate without Sync in). Femto cameras are "
            "only identified (they are driven through Orbbec's SDK). Depth images need Microsoft's closed "
            "depth engine and skeletons the Body Tracking SDK: capture uses those, not this command.",
            width=100,
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    what = p.add_mutually_exclusive_group()
    what.add_argument("--calibration", metavar="SERIAL",
                      help="save the factory calibration JSON of this camera (use 'any' for the only camera)")
    what.add_argument("--imu", metavar="SERIAL",
                      help="print gravity and tilt of this camera from its accelerometer (keep it still)")
    p.add_argument("-o", "--output", default=None,
                   help="with --calibration: output file (default calibration_SERIAL.json)")
    p.add_argument("--seconds", type=float, default=1.0, help="with --imu: how long to average the accelerometer (s, at most 5)")
    p.add_argument("--rig", default=None, help="a rig JSON file: also check each listed camera against its sync_role")
    p.add_argument("--json", action="store_true", help="print the listing (or the IMU result) as JSON")
    p.set_defaults(func=run)


def _devices_module():
    # Not `from .. import devices`: once the package exports the function sf.devices(), that name
    # is the function, not this module.
    return importlib.import_module("skelfuse.devices")


def run(args: argparse.Namespace) -> int:
    if args.calibration:
        return save_calibration(args.calibration, args.output, sys.stdout)
    if args.imu:
        return print_imu(args.imu, args.seconds, args.json, sys.stdout)
    return list_devices(args.rig, args.json, sys.stdout)


def _serial_arg(serial: str) -> str | None:
    return None if serial.lower() == "any" else serial


def list_devices(rig_path: str | None, as_json: bool, out: TextIO) -> int:
    dev = _devices_module()

    scan = dev.scan()
    roles = _rig_roles(rig_path) if rig_path else None
    problems = dev.rig_problems(scan.cameras, roles)
    if as_json:
        doc = {
            "cameras": [_camera_json(c) for c in scan.cameras],
            "usb_note": scan.usb_note,
            "problems": problems,
        }
        print(json.dumps(doc, indent=2), file=out)
        return 0
    if not scan.cameras:
        print(dev.NO_CAMERA_MESSAGE, file=out)
        if scan.usb_note:
            print(f"  ({scan.usb_note})", file=out)
        return 0
    print(f"{len(scan.cameras)} camera{'s' if len(scan.cameras) != 1 else ''}:", file=out)
    for i, camera in enumerate(scan.cameras, 1):
        print(format_camera(i, camera), file=out)
    for problem in problems:
        print(f"warning: {problem}", file=out)
    return 0


def format_camera(number: int, c) -> str:
    """The lines ``skelfuse devices`` prints for one camera."""
    lines = [f"  [{number}] {c.model}  serial {c.serial or '?'}"]
    if c.firmware:
        lines.append(f"      firmware: {c.firmware}")
    if c.sync_role is not None:
        lines.append(
            f"      sync in: {_jack(c.sync_in_connected)}, sync out: {_jack(c.sync_out_connected)}"
            f"  -> can run as {_role_text(c)}"
        )
    if c.location:
        lines.append(f"      USB: {c.location}")
    if c.note:
        lines.append(f"      note: {c.note}")
    return "\n".join(lines)


def _jack(connected: bool | None) -> str:
    return "cable" if connected else "empty"


def _role_text(c) -> str:
    if c.sync_role == "subordinate":
        return "subordinate" + (" (passes the pulse on through Sync out)" if c.sync_out_connected else "")
    if c.sync_role == "master":
        return "master (or standalone)"
    return "standalone"


def _camera_json(c) -> dict:
    from dataclasses import asdict

    doc = asdict(c)
    doc["sync_role"] = c.sync_role
    return doc


def _rig_roles(path: str) -> dict[str, str]:
    from ..rig import Rig

    rig = Rig.load(path)
    return {c.serial: c.sync_role for c in rig.cameras if c.serial and c.sync_role}


def save_calibration(serial: str, output: str | None, out: TextIO) -> int:
    dev = _devices_module()

    text = dev.read_factory_calibration(_serial_arg(serial))
    doc = json.loads(text)
    meta = (doc.get("CalibrationInformation") or {}).get("Metadata") or {}
    device_serial = meta.get("SerialId") or serial
    path = output or f"calibration_{device_serial}.json"
    Path(path).write_text(text + ("" if text.endswith("\n") else "\n"), encoding="utf-8")
    print(f"saved the factory calibration of {device_serial} to {path} ({len(text)} bytes)", file=out)
    print(_calibration_summary(doc, path), file=out)
    return 0


def _calibration_summary(doc: dict, source: str) -> str:
    """A two-line check that the calibration code can use the file (colour intrinsics at 720p,
    depth→colour offset)."""
    from ..calibration.factory import parse_device_json
    from ..errors import CalibrationError

    try:
        calib = parse_device_json(doc, "720P", "NFOV_UNBINNED", source=source)
    except CalibrationError as e:
        return f"warning: the calibration code cannot use it: {e}"
    k = calib.color.camera_matrix
    t = calib.color_from_depth[:3, 3]
    return (
        f"  colour 720p: fx {k[0, 0]:.1f} px, fy {k[1, 1]:.1f} px, centre ({k[0, 2]:.1f}, {k[1, 2]:.1f}) px\n"
        f"  depth -> colour translation: ({t[0]:.1f}, {t[1]:.1f}, {t[2]:.1f}) mm"
    )


def print_imu(serial: str, seconds: float, as_json: bool, out: TextIO) -> int:
    dev = _devices_module()

    g = dev.imu_gravity(_serial_arg(serial), seconds)
    if as_json:
        doc = {k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in g.__dict__.items()}
        print(json.dumps(doc, indent=2), file=out)
        return 0
    print(format_gravity(g, seconds), file=out)
    return 0


def format_gravity(g, seconds: float) -> str:
    """What ``skelfuse devices --imu`` prints."""
    x, y, z = g.gravity_in_depth
    lines = [
        f"camera {g.serial}: {g.sample_count} accelerometer samples over {seconds:g} s at {g.temperature_c:.1f} °C",
        f"gravity in the depth camera frame (unit vector; +x right, +y down, +z forward): ({x:+.4f}, {y:+.4f}, {z:+.4f})",
        f"tilt from level: {g.tilt_deg:.2f}°  (pitch: looking {'up' if g.pitch_up_deg >= 0 else 'down'} "
        f"{abs(g.pitch_up_deg):.2f}°; roll: {'right' if g.roll_right_down_deg >= 0 else 'left'} side down "
        f"{abs(g.roll_right_down_deg):.2f}°)",
        f"|a| = {g.magnitude_m_s2:.3f} ± {g.magnitude_std_m_s2:.3f} m/s²",
    ]
    if not g.is_still:
        lines.append("warning: the camera moved while measuring: put it down (or mount it) and measure again")
    return "\n".join(lines)
