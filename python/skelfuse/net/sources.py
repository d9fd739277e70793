"""Where a capture node's frames come from: the simulator, a file, or a live Azure Kinect.

A source is an iterator of :class:`SourceFrame`: the frame's bodies in the camera's depth frame and
the wall-clock time (Unix seconds) at which it should be sent, so that replayed and simulated
frames arrive at their real pace. Live sources yield ``send_at_s = None`` (send at once).
"""

from __future__ import annotations

import os
import time
import warnings
from dataclasses import dataclass
from typing import Any, Iterator

import numpy as np

from .. import _core
from ..errors import DeviceError, InputValueError, RecordingError

#: World offset (mm, +x) between simulated people, so that two people stand side by side.
PERSON_SPACING_MM = 900.0
#: Height difference (mm) between simulated people, so that bone lengths tell them apart.
PERSON_HEIGHT_STEP_MM = -120.0


@dataclass
class SourceFrame:
    """One camera frame: device_timestamp_us, body_ids uint32[B], positions float32[B,J,3] mm (camera
    depth frame, finite), confidence uint8[B,J], orientations float32[B,J,4] or None, and the Unix
    time to send it at (None = now)."""

    device_timestamp_us: int
    body_ids: np.ndarray
    positions: np.ndarray
    confidence: np.ndarray
    orientations: np.ndarray | None
    send_at_s: float | None


def sanitize(positions: np.ndarray, confidence: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joints without a finite position become (0, 0, 0) with confidence NONE (the wire refuses NaN)."""
    positions = np.asarray(positions, np.float32)
    confidence = np.asarray(confidence, np.uint8).copy()
    bad = ~np.isfinite(positions).all(axis=-1)
    confidence[bad] = 0
    return np.where(bad[..., None], np.float32(0), positions).astype(np.float32), confidence


# ---------------------------------------------------------------------------- simulator
class SimScene:
    """The simulated people every node of a rig sees, aligned to the wall clock.

    Nodes started with the same rig, motion, seed, fps and people simulate the same ``seconds`` of
    motion and show frame ``n % T`` at wall time ``n / fps`` (n counted from the Unix epoch), so they
    agree on what happens when, wherever and whenever each is started, and a restarted node picks up
    where the others are. The motion plays forward then backward (ping-pong), so the people never
    jump from the end of the simulated motion back to its start. Person p has seed ``seed + p``, stands ``p × 900 mm`` to the side and is
    ``p × 120 mm`` shorter. (People do not occlude each other in this simulation.)
    """

    def __init__(self, rig: str, motion: str = "walk", seed: int = 0, fps: float = 30.0, people: int = 1, seconds: float = 20.0) -> None:
        from ..sim import simulate

        if not 1 <= people <= 4:
            raise InputValueError(f"people: expected 1..4 simulated people, got {people}")
        self.fps = float(fps)
        self.period_us = int(round(1e6 / fps))
        self.sessions = [
            simulate(rig, motion, seconds=seconds, fps=fps, seed=seed + p, height_mm=1750.0 + p * PERSON_HEIGHT_STEP_MM)
            for p in range(people)
        ]
        self.rig = self.sessions[0].rig
        self.num_frames = self.sessions[0].num_frames
        self.offsets_mm = [np.array([p * PERSON_SPACING_MM, 0.0, 0.0]) for p in range(people)]
        # Each camera's capture delay after the first camera (µs; the wired-sync subordinate delay),
        # from the frames both have (a frame the first camera dropped must not shift the others).
        ts = self.sessions[0].timestamps_us
        both = (ts >= 0) & (ts[:, :1] >= 0)
        self.delay_us = np.array([int(np.median((ts[:, k] - ts[:, 0])[both[:, k]])) if both[:, k].any() else 0 for k in range(ts.shape[1])])

    def frame_index(self, device_timestamp_us: int) -> int:
        """The wall-clock frame number n of a device timestamp."""
        return int(device_timestamp_us // self.period_us)

    def sim_index(self, n: int) -> int:
        """Index into the simulated frames of wall frame n (ping-pong over 0..T-1)."""
        cycle = 2 * self.num_frames - 2
        i = n % cycle
        return i if i < self.num_frames else cycle - i

    def truth_in_world(self, n: int) -> np.ndarray:
        """float32[P,J,3]: every person's true joints (world mm) at wall frame n."""
        i = self.sim_index(n)
        return np.stack([s.truth[i] + off for s, off in zip(self.sessions, self.offsets_mm)]).astype(np.float32)

    def camera_frame(self, camera_index: int, n: int) -> tuple[int, np.ndarray, np.ndarray, np.ndarray] | None:
        """(device_timestamp_us, body_ids, positions[B,J,3], confidence[B,J]) of camera k at frame n, or None if dropped."""
        i = self.sim_index(n)
        k = camera_index
        if self.sessions[0].timestamps_us[i, k] < 0:
            return None
        world_from_camera = self.rig.world_from_camera[k]
        camera_from_world = self.rig.camera_from_world()[k]
        ids, bodies, levels = [], [], []
        for p, (s, off) in enumerate(zip(self.sessions, self.offsets_mm)):
            conf = s.confidence[i, k]
            if (s.body_ids is not None and s.body_ids[i, k] < 0) or not conf.any():
                continue
            pos = s.positions[i, k].astype(np.float64)
            if p:  # move person p in the world, then back into this camera's frame
                world = pos @ world_from_camera[:3, :3].T + world_from_camera[:3, 3] + off
                pos = world @ camera_from_world[:3, :3].T + camera_from_world[:3, 3]
            ids.append(p + 1)
            bodies.append(pos)
            levels.append(conf)
        j = self.sessions[0].positions.shape[2]
        positions = np.array(bodies, np.float32).reshape(-1, j, 3)
        confidence = np.array(levels, np.uint8).reshape(-1, j)
        positions, confidence = sanitize(positions, confidence)
        return n * self.period_us + int(self.delay_us[k]), np.array(ids, np.uint32), positions, confidence


def sim_source(scene: SimScene, camera_index: int, *, clock_offset_us: int = 0, clock_drift_ppm: float = 0.0, start_s: float | None = None) -> Iterator[SourceFrame]:
    """Frames of camera ``camera_index`` in real time from the next frame on (forever).

    ``clock_offset_us`` / ``clock_drift_ppm`` make this node's device clock disagree with the others
    (an unsynchronised rig): device time = true time + offset + drift · true time since start.
    """
    start_s = time.time() if start_s is None else start_s
    n = int(start_s * 1e6 // scene.period_us) + 1
    while True:
        frame = scene.camera_frame(camera_index, n)
        if frame is not None:
            true_us, ids, positions, confidence = frame
            drift_us = int(clock_drift_ppm * 1e-6 * (true_us - start_s * 1e6))
            yield SourceFrame(true_us + clock_offset_us + drift_us, ids, positions, confidence, None, true_us / 1e6)
        n += 1


# ---------------------------------------------------------------------------- replay
class ReplayWarning(UserWarning):
    """Frames of a replay that are not sent: before its anchor, or due before the replay began."""


def replay_source(path: str | os.PathLike[str], camera_id: int, *, speed: float = 1.0, start_s: float | None = None,
                  anchor_us: int | None = None, loop: bool = False) -> Iterator[SourceFrame]:
    """Frames of camera ``camera_id`` from a session file (``.mcap``) or a one-camera recording.

    Paced at the recorded rate divided by ``speed`` (0 = as fast as possible): device timestamp
    ``anchor_us`` is sent at ``start_s`` (Unix seconds; default now). Give every node of a replayed
    rig the same ``start_s`` and ``anchor_us`` so that frames of the same instant are sent together;
    ``anchor_us`` defaults to the session's earliest timestamp (all cameras) for ``.mcap`` files and
    to the recording's first one otherwise. ``loop`` replays forever (timestamps keep increasing).

    The replay's clock starts at the anchor: every frame is sent at its own time, none in a burst.
    Frames before ``anchor_us`` are not sent (they would be due before ``start_s``), and a paced
    replay that begins after ``start_s`` (a node started or restarted late) joins at the frame due
    now, where the other nodes are, instead of sending the frames it missed at once with their old
    timestamps; each of these says so with a :class:`ReplayWarning`. A replay that begins after the
    whole file was due (without ``loop``) is refused (:class:`~skelfuse.InputValueError`).
    """
    recording, session_start_us = _load_recording(os.fspath(path), camera_id)
    frames = _frames_of(recording)
    if not frames:
        raise RecordingError(f"{path}: camera {camera_id} has no frames")
    if speed < 0:
        raise InputValueError(f"speed: expected >= 0 (0 = as fast as possible), got {speed}")
    now_s = time.time()
    start_s = now_s if start_s is None else start_s
    t0 = anchor_us if anchor_us is not None else (session_start_us if session_start_us is not None else frames[0][0])
    span_us = frames[-1][0] - frames[0][0] + _frame_period_us(frames)
    before_anchor = sum(1 for t, _ in frames if t < t0)
    if before_anchor == len(frames) and not loop:
        raise InputValueError(f"anchor: device time {t0} us is after the last frame of {path} (camera {camera_id}, "
                              f"{frames[-1][0]} us): nothing to send")
    if before_anchor:
        warnings.warn(ReplayWarning(
            f"{path}: camera {camera_id}: the {before_anchor} frames before the anchor (device time {t0} us, "
            f"{(t0 - frames[0][0]) / 1e6:.2f} s into the file) are not sent: the replay starts at the anchor"), stacklevel=2)
    # The device time due now, when the replay begins after start_s: frames before it are not sent.
    due_us = None if speed == 0 or now_s <= start_s else t0 + int((now_s - start_s) * speed * 1e6)
    repeat = 0
    if due_us is not None:
        if due_us > frames[-1][0]:
            if not loop:
                raise InputValueError(
                    f"start-at: the replay of {path} (camera {camera_id}) was due to start {now_s - start_s:.1f} s ago and "
                    f"to end {(now_s - start_s) - (frames[-1][0] - t0) / 1e6 / speed:.1f} s ago: nothing is left to send; "
                    "give a later --start-at, or --loop")
            repeat = -(-(due_us - frames[-1][0]) // span_us)  # the first repeat with a frame still to come
    if due_us is not None and (repeat or any(t0 <= t < due_us for t, _ in frames)):
        warnings.warn(ReplayWarning(
            f"{path}: camera {camera_id}: the replay was due to start {now_s - start_s:.1f} s ago: it joins at the "
            f"frame due now (device time {due_us} us) and the {(due_us - max(t0, frames[0][0])) / 1e6:.1f} s before it "
            "are not sent"), stacklevel=2)
    while True:
        shift = repeat * span_us
        for timestamp_us, rows in frames:
            t_us = timestamp_us + shift
            if t_us < t0 or (due_us is not None and t_us < due_us):
                continue
            positions, confidence = sanitize(recording.positions[rows], recording.confidence[rows])
            orientations = None if recording.orientations is None else np.nan_to_num(recording.orientations[rows]).astype(np.float32)
            send_at = None if speed == 0 else start_s + (t_us - t0) / 1e6 / speed
            ids = recording.body_ids[rows].astype(np.int64) % (2**32)
            yield SourceFrame(t_us, ids.astype(np.uint32), positions, confidence, orientations, send_at)
        if not loop:
            return
        repeat += 1


def _load_recording(path: str, camera_id: int) -> tuple[Any, int | None]:
    """The camera's recording and, for a session, its earliest timestamp over all cameras."""
    if not os.path.exists(path):
        raise RecordingError(f"{path}: no such file")
    if path.endswith(".mcap"):
        from ..io import read_session

        session = read_session(path)
        if camera_id not in session.cameras:
            raise RecordingError(f"{path}: no camera {camera_id} in this session (cameras {sorted(session.cameras)})")
        firsts = [int(info[0, 0]) for info in session.frame_info.values() if len(info)]
        return session.cameras[camera_id], (min(firsts) if firsts else None)
    from .. import io as sfio

    return sfio.read_any(path), None


def _frames_of(recording: Any) -> list[tuple[int, np.ndarray]]:
    """(timestamp_us, row indices) per frame, empty frames included, in time order."""
    ts = recording.timestamps_us
    frames: dict[int, list[int]] = {}
    for row, t in enumerate(ts.tolist()):
        frames.setdefault(t, []).append(row)
    for t in recording.empty_timestamps_us.tolist():
        frames.setdefault(t, [])
    return [(t, np.array(rows, np.int64)) for t, rows in sorted(frames.items())]


def _frame_period_us(frames: list[tuple[int, np.ndarray]]) -> int:
    if len(frames) < 2:
        return 33_333
    return int(np.median(np.diff([t for t, _ in frames])))


# ---------------------------------------------------------------------------- Azure Kinect
#: Joints per body the Body Tracking SDK reports (K4ABT, KINECT.md §1.1).
K4ABT_JOINTS = _core.K4ABT_32.num_joints
K4A_INSTALL_HINT = (
    "the k4a source needs the Azure Kinect Sensor SDK and Body Tracking SDK (Microsoft's installers; "
    "on Linux the k4a-tools and libk4abt packages) and their Python bindings: pip install pykinect-azure"
)


def k4a_source(device_index: int = 0) -> Iterator[SourceFrame]:
    """Live body frames of Azure Kinect ``device_index`` through pykinect-azure (NFOV unbinned, 30 fps).

    Raises :class:`~skelfuse.DeviceError` saying what to install when the SDK or bindings are missing.
    """
    try:
        import pykinect_azure as pykinect  # type: ignore[import-not-found]
    except ImportError:
        raise DeviceError(K4A_INSTALL_HINT) from None
    return _k4a_frames(pykinect, device_index)


def _k4a_frames(pykinect: Any, device_index: int) -> Iterator[SourceFrame]:
    """Start the camera and the body tracker through the ``pykinect`` module and yield its frames."""
    try:
        pykinect.initialize_libraries(track_body=True)
        config = pykinect.default_configuration
        config.depth_mode = pykinect.K4A_DEPTH_MODE_NFOV_UNBINNED
        device = pykinect.start_device(device_index=device_index, config=config)
        tracker = pykinect.start_body_tracker()
    except Exception as e:  # the SDK raises plain Exceptions when a library or device is missing
        raise DeviceError(f"Azure Kinect {device_index}: could not start the camera and body tracker ({e}); {K4A_INSTALL_HINT}") from None
    while True:
        device.update()
        yield body_frame_to_source(tracker.update())


def body_frame_to_source(body_frame: Any) -> SourceFrame:
    """A pykinect-azure body frame → :class:`SourceFrame` (camera depth frame, mm).

    Reads each joint's ``position``, ``orientation`` and ``confidence_level`` attributes rather than
    ``Body.numpy()``, whose layout changed between pykinect-azure releases (3 values per joint in
    older ones, 8 in newer)."""
    count = int(body_frame.get_num_bodies())
    ids = np.array([body_frame.get_body_id(i) for i in range(count)], np.uint32)
    values = np.zeros((count, K4ABT_JOINTS, 8), np.float32)
    for b in range(count):
        joints = body_frame.get_body(b).joints
        if len(joints) != K4ABT_JOINTS:
            raise DeviceError(f"body tracker: expected {K4ABT_JOINTS} joints per body, got {len(joints)}")
        for j, joint in enumerate(joints):
            p, q = joint.position, joint.orientation
            values[b, j] = (p.x, p.y, p.z, q.w, q.x, q.y, q.z, joint.confidence_level)
    timestamp = body_frame.get_device_timestamp_usec()
    if not isinstance(timestamp, (int, np.integer)):
        raise DeviceError(
            f"body tracker: expected the device timestamp as an integer (µs), got {type(timestamp).__name__}; "
            "upgrade pykinect-azure (pip install -U pykinect-azure)"
        )
    positions, confidence = sanitize(values[..., :3], values[..., 7].astype(np.uint8))
    return SourceFrame(int(timestamp), ids, positions, confidence, np.ascontiguousarray(values[..., 3:7]), None)
