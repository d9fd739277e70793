"""Bundle adjustment of camera and board poses over the reprojection error (Levenberg–Marquardt).

Unknowns: ``camera_from_world`` of every camera but the reference (fixed, it defines the world) and
``world_from_board`` of every board pose (frame). Intrinsics stay fixed (factory or pre-calibrated).
Each observation is one camera seeing the board in one frame; its residuals are the pixel offsets
of the projected board corners (``cv2.projectPoints``, full lens model) from the detected ones.
Poses are updated by left-multiplied increments ``T ← exp(δ) T`` with δ = (rotation vector,
translation mm); the Jacobian of each observation (2N × 12) is analytic (OpenCV's projection
derivative chained with the increments) and accumulated straight into the normal equations, so memory grows with the number of poses only.
A Huber weight per corner keeps a few bad corners from pulling the solution.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .factory import CameraIntrinsics
from .geometry import make_transform, rotation_from_rotvec

#: Huber threshold per corner, px: detections are good to ~0.1 px, a corner off by more is suspect.
HUBER_PX = 1.0
MAX_ITERATIONS = 30
#: Stop when the relative cost decrease falls below this.
RELATIVE_TOLERANCE = 1e-10


@dataclass
class Observation:
    """Camera ``camera`` saw board pose ``frame``: object_points float64[N,3] mm → image_points float64[N,2] px."""

    camera: int
    frame: int
    object_points: np.ndarray
    image_points: np.ndarray


@dataclass
class BundleResult:
    camera_from_world: np.ndarray  # float64[K,4,4]
    world_from_board: np.ndarray  # float64[F,4,4]
    residuals_px: list[np.ndarray]  # per observation, float64[N,2]
    iterations: int


def bundle_adjust(
    observations: list[Observation],
    intrinsics: list[CameraIntrinsics],
    camera_from_world: np.ndarray,
    world_from_board: np.ndarray,
    fixed_camera: int,
    max_iterations: int = MAX_ITERATIONS,
) -> BundleResult:
    """Refine all poses; returns the refined copies and the final per-observation residuals."""
    cams, boards = camera_from_world.copy(), world_from_board.copy()
    k_count = len(cams)
    cam_slot = {k: i for i, k in enumerate(k for k in range(k_count) if k != fixed_camera)}
    n_params = 6 * (len(cam_slot) + len(boards))
    cost = _cost(observations, intrinsics, cams, boards)
    lam = 1e-3
    it = 0
    for it in range(1, max_iterations + 1):  # noqa: B007 - the count run is returned
        h, g = _normal_equations(observations, intrinsics, cams, boards, cam_slot, n_params)
        improved = False
        for _ in range(10):
            a = h + lam * np.diag(np.diag(h) + 1e-9)
            delta = np.linalg.solve(a, -g)
            new_cams, new_boards = _apply(delta, cams, boards, cam_slot)
            new_cost = _cost(observations, intrinsics, new_cams, new_boards)
            if new_cost < cost:
                improved = True
                decrease = (cost - new_cost) / max(cost, 1e-30)
                cams, boards, cost = new_cams, new_boards, new_cost
                lam = max(lam / 10, 1e-12)
                break
            lam *= 10
        if not improved or decrease < RELATIVE_TOLERANCE:
            break
    residuals = [_residual(o, intrinsics[o.camera], cams[o.camera] @ boards[o.frame]) for o in observations]
    return BundleResult(cams, boards, residuals, it)


def project(intrinsics: CameraIntrinsics, camera_from_board: np.ndarray, object_points: np.ndarray) -> np.ndarray:
    """float64[N,2] px: board points seen by a camera (full lens model)."""
    rvec, _ = cv2.Rodrigues(camera_from_board[:3, :3])
    pts, _ = cv2.projectPoints(
        object_points, rvec, camera_from_board[:3, 3], intrinsics.camera_matrix, intrinsics.dist_coeffs
    )
    return pts.reshape(-1, 2)


def _residual(o: Observation, intr: CameraIntrinsics, camera_from_board: np.ndarray) -> np.ndarray:
    return project(intr, camera_from_board, o.object_points) - o.image_points


def _huber_weights(r: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(r, axis=1)
    return np.where(n <= HUBER_PX, 1.0, HUBER_PX / np.maximum(n, 1e-12))


def _cost(obs: list[Observation], intr: list[CameraIntrinsics], cams: np.ndarray, boards: np.ndarray) -> float:
    total = 0.0
    for o in obs:
        r = _residual(o, intr[o.camera], cams[o.camera] @ boards[o.frame])
        n = np.linalg.norm(r, axis=1)
        total += float(np.sum(np.where(n <= HUBER_PX, n**2, 2 * HUBER_PX * n - HUBER_PX**2)))
    return total


def _increment(delta6: np.ndarray) -> np.ndarray:
    return make_transform(rotation_from_rotvec(delta6[:3]), delta6[3:])


def _normal_equations(obs, intr, cams, boards, cam_slot, n_params):
    h = np.zeros((n_params, n_params))
    g = np.zeros(n_params)
    board_base = 6 * len(cam_slot)
    for o in obs:
        r0, j_cam, j_board = jacobians(o, intr[o.camera], cams[o.camera], boards[o.frame])
        w = np.repeat(_huber_weights(r0), 2)
        blocks, cols = [], []
        if o.camera in cam_slot:
            blocks.append(j_cam)
            cols.append(6 * cam_slot[o.camera])
        blocks.append(j_board)
        cols.append(board_base + 6 * o.frame)
        j = np.concatenate(blocks, axis=1)
        idx = np.concatenate([np.arange(s, s + 6) for s in cols])
        jw = j * w[:, None]
        h[np.ix_(idx, idx)] += jw.T @ j
        g[idx] += jw.T @ r0.reshape(-1)
    return h, g


def jacobians(
    o: Observation, intr: CameraIntrinsics, camera_from_world: np.ndarray, world_from_board: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(residuals float64[N,2], d r / d δ_camera float64[2N,6], d r / d δ_board float64[2N,6]).

    Analytic: with X = C·B·p in the camera and W = B·p in the world, a left increment of the camera
    moves X by ω×X + v, one of the board moves W by ω×W + v (so X by R_C(ω×W + v)); OpenCV's
    d(pixel)/d(tvec) is d(pixel)/dX, the full lens model included.
    """
    m = camera_from_world @ world_from_board
    rvec, _ = cv2.Rodrigues(m[:3, :3])
    pix, jac = cv2.projectPoints(o.object_points, rvec, m[:3, 3], intr.camera_matrix, intr.dist_coeffs)
    r0 = pix.reshape(-1, 2) - o.image_points
    d_pix_d_x = jac[:, 3:6].reshape(-1, 2, 3)  # per point, 2x3
    x = o.object_points @ m[:3, :3].T + m[:3, 3]
    w = o.object_points @ world_from_board[:3, :3].T + world_from_board[:3, 3]
    r_c = camera_from_world[:3, :3]
    j_cam = np.concatenate([-d_pix_d_x @ _skew(x), d_pix_d_x], axis=2).reshape(-1, 6)
    d_pix_d_w = d_pix_d_x @ r_c
    j_board = np.concatenate([-d_pix_d_w @ _skew(w), d_pix_d_w], axis=2).reshape(-1, 6)
    return r0, j_cam, j_board


def _skew(p: np.ndarray) -> np.ndarray:
    """float64[N,3,3]: [p]x for every row of p (so [p]x @ ω = p × ω)."""
    z = np.zeros(len(p))
    return np.stack(
        [
            np.stack([z, -p[:, 2], p[:, 1]], -1),
            np.stack([p[:, 2], z, -p[:, 0]], -1),
            np.stack([-p[:, 1], p[:, 0], z], -1),
        ],
        axis=1,
    )


def _apply(delta: np.ndarray, cams: np.ndarray, boards: np.ndarray, cam_slot: dict[int, int]):
    new_cams, new_boards = cams.copy(), boards.copy()
    for k, s in cam_slot.items():
        new_cams[k] = _increment(delta[6 * s : 6 * s + 6]) @ cams[k]
    base = 6 * len(cam_slot)
    for f in range(len(boards)):
        # board increments act in the world frame, as the Jacobian was taken: c @ exp(d) @ b
        new_boards[f] = _increment(delta[base + 6 * f : base + 6 * f + 6]) @ boards[f]
    return new_cams, new_boards
