"""N-camera calibration from synchronised images of a chessboard or ChArUco board.

The pipeline, one function per step:

1. :func:`load_image_sets` — per camera, a folder or a list of images; images with the same file
   stem (folders) or position (lists) were taken at the same moment;
2. detect the board in every image (rejecting missing/partial/blurred boards, with the reason);
3. intrinsics: given (factory) or estimated per camera with ``calibrateCamera``;
4. a pose per view (``solvePnP``), rejecting views where the board is too oblique;
5. :func:`resolve_flips` — a chessboard looks the same turned by 180°: for each camera pair the
   corner ordering that makes their relative pose constant over the shared frames wins;
6. pose graph over cameras (any camera connected through others is reachable) → initial poses;
7. bundle adjustment of every camera and board pose over the reprojection error;
8. colour → depth frames with each camera's factory extrinsics, world frame, report and rig.
"""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import cv2
import numpy as np

from ..errors import CalibrationError
from ..rig import CameraInfo, Rig
from . import diagnostics
from .board import MAX_OBLIQUITY_DEG, Board, Chessboard, Detection, ImageLike, detect_many, obliquity_deg
from .bundle import Observation, bundle_adjust
from .factory import CameraIntrinsics
from .geometry import apply, average_transforms, invert, transform_difference
from .posegraph import Edge, require_connected, spanning_tree_poses
from .stereo import MIN_VIEWS, _calibrate_from_detections

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
#: Fewest usable board views per camera: one view gives a pose but no check on it.
MIN_FRAMES_PER_CAMERA = 3
#: A flip hypothesis wins when its relative-pose spread is below this fraction of the other's.
FLIP_DECISIVE_RATIO = 0.5
#: Below this spread (deg) both hypotheses fit: the board never turned, the flip is undecidable.
FLIP_MIN_SPREAD_DEG = 0.5


@dataclass
class CameraReport:
    """Per camera: reprojection RMS (px) after bundle adjustment, 3D corner residual (mm), frames."""

    camera_id: int
    rms_px: float
    residual_mm: float
    frames_used: list[str]
    frames_rejected: dict[str, str]
    flipped: bool = False

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class ChessboardCalibration:
    """The result: ``rig`` (depth frames), per-camera reports, board poses and warnings."""

    rig: Rig
    cameras: list[CameraReport]
    #: float64[F,4,4] world_from_board of every frame used (world = the rig's world frame)
    world_from_board: np.ndarray
    frame_keys: list[str]
    rms_px: float
    warnings: list[str] = field(default_factory=list)


def load_image_sets(
    sets: Mapping[int, str | os.PathLike[str] | Sequence[ImageLike]],
) -> dict[int, dict[str, ImageLike]]:
    """Per camera id, frame key → image. Folders are read sorted; keys are file stems (or list positions)."""
    out: dict[int, dict[str, ImageLike]] = {}
    for cam, spec in sets.items():
        if isinstance(spec, (str, os.PathLike)):
            folder = Path(spec)
            if not folder.is_dir():
                raise CalibrationError(f"camera {cam}: {folder} is not a folder of images")
            files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
            if not files:
                raise CalibrationError(f"camera {cam}: no images ({', '.join(IMAGE_SUFFIXES)}) in {folder}")
            out[int(cam)] = {p.stem: str(p) for p in files}
        else:
            out[int(cam)] = {f"{i:04d}": img for i, img in enumerate(spec)}
    if len(out) < 2:
        raise CalibrationError(f"need image sets of at least 2 cameras, got {len(out)}")
    return out


def calibrate_chessboard(
    image_sets: Mapping[int, str | os.PathLike[str] | Sequence[ImageLike]],
    board: Board,
    *,
    intrinsics: Mapping[int, CameraIntrinsics] | None = None,
    depth_from_color: Mapping[int, np.ndarray] | None = None,
    serials: Mapping[int, str] | None = None,
    sync_roles: Mapping[int, str] | None = None,
    world: str = "camera",
    detector: str = "sb",
    progress: bool = False,
) -> ChessboardCalibration:
    """Calibrate every camera into one world frame from synchronised board images.

    image_sets: camera id → folder or list of images (colour or IR). intrinsics: camera id →
    :class:`CameraIntrinsics` of those images (e.g. the factory colour intrinsics); missing ones are
    estimated from the images. depth_from_color: camera id → float[4,4] mm (factory), so the rig is
    in depth frames as body tracking needs; identity when missing (the rig is then in the image
    cameras' frames). world: "camera" (the first camera's depth frame) or "board" (the board in the
    first frame the first camera saw). serials / sync_roles go into the rig file.
    """
    _refuse_shared_folders(image_sets)
    dets = detect_image_sets(image_sets, board, detector, progress)
    return calibrate_from_detections(
        dets,
        board,
        intrinsics=intrinsics,
        depth_from_color=depth_from_color,
        serials=serials,
        sync_roles=sync_roles,
        world=world,
    )


def detect_image_sets(
    image_sets: Mapping[int, str | os.PathLike[str] | Sequence[ImageLike]],
    board: Board,
    detector: str = "sb",
    progress: bool = False,
) -> dict[int, dict[str, Detection]]:
    """Camera id → frame key → :class:`Detection` of every image (see :func:`load_image_sets`)."""
    sets = load_image_sets(image_sets)
    return {
        c: dict(zip(sets[c], detect_many(list(sets[c].values()), board, detector, f"camera {c}", progress)))
        for c in sorted(sets)
    }


def calibrate_from_detections(
    detections: Mapping[int, Mapping[str, Detection]],
    board: Board,
    *,
    intrinsics: Mapping[int, CameraIntrinsics] | None = None,
    depth_from_color: Mapping[int, np.ndarray] | None = None,
    serials: Mapping[int, str] | None = None,
    sync_roles: Mapping[int, str] | None = None,
    world: str = "camera",
) -> ChessboardCalibration:
    """Steps 3-8 of the pipeline on detections (from :func:`detect_image_sets`; not modified)."""
    dets = {c: {k: copy.deepcopy(d) for k, d in detections[c].items()} for c in sorted(detections)}
    ids = sorted(dets)
    if len(ids) < 2:
        raise CalibrationError(f"need image sets of at least 2 cameras, got {len(ids)}")
    warns: list[str] = []
    intr = {c: _intrinsics_for(c, dets[c], (intrinsics or {}).get(c), warns) for c in ids}
    poses = {c: _view_poses(dets[c], intr[c], board) for c in ids}
    for c in ids:
        if len(poses[c]) < MIN_FRAMES_PER_CAMERA:
            raise CalibrationError(
                f"camera {c}: only {len(poses[c])} usable board views of {len(dets[c])} (need {MIN_FRAMES_PER_CAMERA}); "
                f"capture more frames with the whole board sharp and facing the camera within {MAX_OBLIQUITY_DEG:g} deg"
            )
    flips = resolve_flips(poses, board, ids, warns) if isinstance(board, Chessboard) else {c: False for c in ids}
    for c in ids:
        if flips[c]:
            _flip_camera(dets[c], poses[c], board)
    edges = _pair_edges(poses, ids)
    require_connected(
        len(ids),
        edges,
        0,
        ids,
        "capture the board where camera(s) {cameras} and another camera both see it at the same moment",
    )
    color_ref_from_color = spanning_tree_poses(len(ids), edges, 0)
    frame_keys = sorted(set().union(*[set(poses[c]) for c in ids]))
    world_from_board = np.stack([_initial_board(k, poses, ids, color_ref_from_color) for k in frame_keys])
    obs = [
        Observation(i, fi, dets[c][k].object_points, dets[c][k].image_points)
        for fi, k in enumerate(frame_keys)
        for i, c in enumerate(ids)
        if k in poses[c]
    ]
    ba = bundle_adjust(
        obs, [intr[c] for c in ids], np.stack([invert(m) for m in color_ref_from_color]), world_from_board, 0
    )
    extras = {"depth_from_color": depth_from_color or {}, "serials": serials or {}, "sync_roles": sync_roles or {}}
    return _assemble(ids, dets, poses, flips, intr, ba, obs, frame_keys, board, extras, world, warns)


def resolve_flips(
    poses: dict[int, dict[str, np.ndarray]], board: Chessboard, ids: list[int], warns: list[str]
) -> dict[int, bool]:
    """Per camera, whether its corner order must be turned by 180° to agree with the first camera's.

    For a pair sharing frames f, ``a_from_b = C_a,f · F^h · C_b,f⁻¹`` is the same for every f only
    for the right h (F: the board turned 180° about its normal); the wrong one varies with the
    board's pose. Decided along a spanning tree from the first camera.
    """
    flip_t = board.flip_transform()
    relation: dict[tuple[int, int], bool] = {}
    for i, a in enumerate(ids):
        for b in ids[i + 1 :]:
            shared = sorted(set(poses[a]) & set(poses[b]))
            if len(shared) < 2:
                continue
            spreads = []
            for flip in (np.eye(4), flip_t):
                rel = np.stack([poses[a][k] @ flip @ invert(poses[b][k]) for k in shared])
                mean = average_transforms(rel)
                spreads.append(float(np.median([transform_difference(r, mean)[0] for r in rel])))
            if max(spreads) < FLIP_MIN_SPREAD_DEG:
                warns.append(
                    f"cameras {a} and {b}: the board never turned between shared frames; the 180 deg ordering is undecided (kept as detected)"
                )
                continue
            if min(spreads) < FLIP_DECISIVE_RATIO * max(spreads):
                relation[(a, b)] = relation[(b, a)] = bool(spreads[1] < spreads[0])
    flips = {ids[0]: False}
    frontier = [ids[0]]
    while frontier:
        a = frontier.pop()
        for b in ids:
            if b not in flips and (a, b) in relation:
                flips[b] = flips[a] ^ relation[(a, b)]
                frontier.append(b)
    for c in ids:
        flips.setdefault(c, False)
    for c in ids:
        if flips[c]:
            warns.append(
                f"camera {c}: chessboard seen turned by 180 deg relative to camera {ids[0]} (facing or upside-down camera); corner order reversed"
            )
    return flips


def _intrinsics_for(
    cam: int, dets: dict[str, Detection], given: CameraIntrinsics | None, warns: list[str]
) -> CameraIntrinsics:
    ok = [d for d in dets.values() if d.ok]
    if not ok:
        raise CalibrationError(
            f"camera {cam}: the board was found in none of its {len(dets)} images; check the board size "
            f"(inner corners), that the whole board is visible, lighting and focus"
        )
    if given is not None:
        size = ok[0].image_size
        if size != given.image_size:
            raise CalibrationError(
                f"camera {cam}: images are {size[0]}x{size[1]} but its intrinsics are for {given.width}x{given.height}; "
                f"use the intrinsics of the colour resolution the images were taken at"
            )
        return given
    if len(ok) < MIN_VIEWS:
        raise CalibrationError(
            f"camera {cam}: only {len(ok)} usable views to estimate intrinsics (need {MIN_VIEWS}); "
            f"capture more views or pass its factory intrinsics"
        )
    est, _rms, w = _calibrate_from_detections(ok, False, f"camera {cam}")
    warns.extend(w)
    diagnostics.emit(w)
    return est


def _view_poses(dets: dict[str, Detection], intr: CameraIntrinsics, board: Board) -> dict[str, np.ndarray]:
    """camera_from_board per usable frame; too-oblique views are marked rejected in ``dets``."""
    out = {}
    centre = board.object_points().mean(axis=0)
    for key, d in dets.items():
        if not d.ok:
            continue
        pose = solve_view(d, intr)
        angle = obliquity_deg(pose, centre)
        if angle > MAX_OBLIQUITY_DEG:
            d.rejected = f"board too oblique ({angle:.0f} deg from the viewing ray, limit {MAX_OBLIQUITY_DEG:g})"
            continue
        out[key] = pose
    return out


def solve_view(det: Detection, intr: CameraIntrinsics) -> np.ndarray:
    """camera_from_board (float64[4,4], mm) of one detection: planar IPPE, then LM refinement."""
    obj = det.object_points.astype(np.float64)
    img = det.image_points.astype(np.float64)
    ok, rvec, tvec = cv2.solvePnP(obj, img, intr.camera_matrix, intr.dist_coeffs, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise CalibrationError("solvePnP failed on a detected board (degenerate corner set)")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, intr.camera_matrix, intr.dist_coeffs, rvec, tvec)
    m = np.eye(4)
    m[:3, :3] = cv2.Rodrigues(rvec)[0]
    m[:3, 3] = tvec.reshape(3)
    return m


def _flip_camera(dets: dict[str, Detection], poses: dict[str, np.ndarray], board: Chessboard) -> None:
    flip_t = board.flip_transform()
    for key in poses:
        dets[key].image_points = dets[key].image_points[::-1].copy()
        poses[key] = poses[key] @ flip_t


def _pair_edges(poses: dict[int, dict[str, np.ndarray]], ids: list[int]) -> list[Edge]:
    edges = []
    for i, a in enumerate(ids):
        for j in range(i + 1, len(ids)):
            b = ids[j]
            shared = sorted(set(poses[a]) & set(poses[b]))
            if shared:
                rel = np.stack([poses[b][k] @ invert(poses[a][k]) for k in shared])  # color_b_from_color_a
                edges.append(Edge(i, j, average_transforms(rel), float(len(shared))))
    return edges


def _initial_board(
    key: str, poses: dict[int, dict[str, np.ndarray]], ids: list[int], ref_from_cam: np.ndarray
) -> np.ndarray:
    views = [ref_from_cam[i] @ poses[c][key] for i, c in enumerate(ids) if key in poses[c]]
    return average_transforms(np.stack(views))


def _assemble(ids, dets, poses, flips, intr, ba, obs, frame_keys, board, extras, world, warns) -> ChessboardCalibration:
    depth_from_color, serials, sync_roles = extras["depth_from_color"], extras["serials"], extras["sync_roles"]
    color_world_from_color = np.stack([invert(m) for m in ba.camera_from_world])
    d_from_c = {c: np.asarray(depth_from_color.get(c, np.eye(4)), dtype=np.float64) for c in ids}
    # world = camera 0's depth frame: depth0_from_color0 · color0_from_colork · colork_from_depthk
    depth0_from_color0 = d_from_c[ids[0]]
    world_from_depth = np.stack(
        [depth0_from_color0 @ color_world_from_color[i] @ invert(d_from_c[c]) for i, c in enumerate(ids)]
    )
    world_from_board = np.stack([depth0_from_color0 @ b for b in ba.world_from_board])
    world_frame = f"camera:{ids[0]}"
    if world == "board":
        board_from_world = invert(world_from_board[0])
        world_from_depth = np.stack([board_from_world @ m for m in world_from_depth])
        world_from_board = np.stack([board_from_world @ m for m in world_from_board])
        world_frame = f"board:{frame_keys[0]}"
    elif world != "camera":
        raise CalibrationError(f"world: expected 'camera' or 'board', got {world!r}")
    reports = _camera_reports(ids, dets, poses, flips, ba, obs, frame_keys, board)
    all_r = np.concatenate([r.reshape(-1, 2) for r in ba.residuals_px])
    rms = float(np.sqrt(np.mean(np.sum(all_r**2, axis=1))))
    infos = [
        CameraInfo(
            serial=serials.get(c),
            depth_from_color=d_from_c[c] if c in depth_from_color else None,
            sync_role=sync_roles.get(c),
            residuals={
                "rms_px": r.rms_px,
                "residual_mm": r.residual_mm,
                "frames_used": len(r.frames_used),
                "frames_rejected": len(r.frames_rejected),
            },
        )
        for c, r in zip(ids, reports)
    ]
    rig = Rig(
        world_from_depth,
        ids,
        cameras=infos,
        world_frame=world_frame,
        method="chessboard",
        residuals={"rms_px": rms, "per_camera": [r.to_dict() for r in reports], "warnings": list(warns)},
        metadata={
            "board": _board_dict(board),
            "intrinsics": {str(c): intr[c].to_dict() for c in ids},
            "bundle_iterations": ba.iterations,
        },
    )
    rig.residuals_mm = float(np.median([r.residual_mm for r in reports]))
    _refuse_cameras_at_one_place(rig)
    return ChessboardCalibration(rig, reports, world_from_board, frame_keys, rms, warns)


#: Two cameras closer than this (mm and degrees) cannot both be real: the same images twice.
SAME_POSE_MM, SAME_POSE_DEG = 1.0, 0.1


def _refuse_shared_folders(image_sets: Mapping[int, Any]) -> None:
    """The same image folder given for two cameras is a mistake (it makes an identity rig)."""
    seen: dict[str, int] = {}
    for camera, images in image_sets.items():
        if isinstance(images, (str, os.PathLike)):
            key = str(Path(images).resolve())
            if key in seen:
                raise CalibrationError(
                    f"cameras {seen[key]} and {camera} were given the same image folder {images}: "
                    "each camera needs the images it took itself (--camera ID=DIR, one folder per camera)"
                )
            seen[key] = camera


def _refuse_cameras_at_one_place(rig: Rig) -> None:
    """Two cameras the fit puts at one pose saw the same images: say so instead of writing the rig."""
    w = rig.world_from_camera
    for a in range(len(w)):
        for b in range(a + 1, len(w)):
            deg, mm = transform_difference(w[a], w[b])
            if mm < SAME_POSE_MM and deg < SAME_POSE_DEG:
                raise CalibrationError(
                    f"cameras {rig.camera_ids[a]} and {rig.camera_ids[b]} came out at the same pose ({mm:.2f} mm, "
                    f"{deg:.3f}° apart): they were given the same images; each camera needs the images it took itself"
                )


def _camera_reports(ids, dets, poses, flips, ba, obs, frame_keys, board) -> list[CameraReport]:
    obj = board.object_points()
    out = []
    for i, c in enumerate(ids):
        res = [r for o, r in zip(obs, ba.residuals_px) if o.camera == i]
        r_all = np.concatenate(res) if res else np.zeros((0, 2))
        rms = float(np.sqrt(np.mean(np.sum(r_all**2, axis=1)))) if len(r_all) else float("nan")
        # 3D: corners placed by this view's own pose vs by the adjusted board pose, mm
        color_world_from_color = invert(ba.camera_from_world[i])
        d3 = []
        for fi, k in enumerate(frame_keys):
            if k in poses[c]:
                own = apply(color_world_from_color @ poses[c][k], obj)
                d3.append(np.linalg.norm(own - apply(ba.world_from_board[fi], obj), axis=1))
        resid_mm = float(np.sqrt(np.mean(np.concatenate(d3) ** 2))) if d3 else float("nan")
        rejected = {k: d.rejected for k, d in dets[c].items() if d.rejected is not None}
        out.append(CameraReport(c, rms, resid_mm, sorted(poses[c]), rejected, bool(flips[c])))
    return out


def _board_dict(board: Board) -> dict[str, Any]:
    return {"type": type(board).__name__, **board.__dict__}


__all__ = [
    "calibrate_chessboard",
    "calibrate_from_detections",
    "detect_image_sets",
    "load_image_sets",
    "resolve_flips",
    "ChessboardCalibration",
    "CameraReport",
    "solve_view",
]
