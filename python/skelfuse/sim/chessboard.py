"""Synthetic images of a calibration board seen from known poses, for testing calibration end to end.

Each output pixel is traced backwards: its ray through the (distorted) lens is found by undistorting
the pixel with the camera's own model, intersected with the board plane, and the board texture is
sampled there. Rendering at ``supersample``× resolution and averaging down gives anti-aliased
edges; optical blur (Gaussian) and sensor noise are added last. Because the lens model is applied
exactly (the same rational model the calibration fits), the true board corners project to
``cv2.projectPoints`` of the board's object points.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from ..calibration.board import Board, CharucoBoard, Chessboard
from ..calibration.factory import CameraIntrinsics
from ..calibration.geometry import invert

#: Texture resolution of the board, pixels per mm: fine enough that one image pixel at 1-3 m spans
#: several texture pixels, so the texture itself never limits corner accuracy.
TEXTURE_PX_PER_MM = 2.0
#: Grey levels of the scene around the board and of the board's white and black.
BACKGROUND, WHITE, BLACK = 110, 235, 20


def render_board(
    board: Board,
    intrinsics: CameraIntrinsics,
    camera_from_board: np.ndarray,
    *,
    blur_sigma_px: float = 0.6,
    noise_sigma: float = 1.5,
    supersample: int = 2,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """uint8[H,W] grey image of ``board`` seen by a camera at ``camera_from_board`` (float[4,4], mm).

    blur_sigma_px: Gaussian optical blur (px, output resolution); noise_sigma: sensor noise, grey levels.
    """
    texture, origin_mm = board_texture(board)
    rays = _ray_grid(_intrinsics_key(intrinsics), supersample)  # [h*s, w*s, 3] normalised camera rays
    board_from_camera = invert(np.asarray(camera_from_board, dtype=np.float64))
    r, o = board_from_camera[:3, :3], board_from_camera[:3, 3]
    d = rays @ r.T
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -o[2] / d[..., 2]
    hit = np.isfinite(s) & (s > 0)
    x = o[0] + s * d[..., 0]
    y = o[1] + s * d[..., 1]
    map_x = np.where(hit, (x - origin_mm[0]) * TEXTURE_PX_PER_MM - 0.5, -1).astype(np.float32)
    map_y = np.where(hit, (y - origin_mm[1]) * TEXTURE_PX_PER_MM - 0.5, -1).astype(np.float32)
    big = cv2.remap(texture, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=BACKGROUND)
    img = cv2.resize(big.astype(np.float32), intrinsics.image_size, interpolation=cv2.INTER_AREA)
    if blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma_px)
    if noise_sigma > 0:
        img = img + (rng or np.random.default_rng()).normal(0.0, noise_sigma, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def board_texture(board: Board) -> tuple[np.ndarray, np.ndarray]:
    """(texture uint8[H,W], board-frame mm of the texture's top-left corner) at TEXTURE_PX_PER_MM."""
    if isinstance(board, CharucoBoard):
        return _charuco_texture(board.squares_x, board.squares_y, board.square_mm, board.marker_mm, board.dictionary)
    return _chessboard_texture(board.cols, board.rows, board.square_mm)


@lru_cache(maxsize=8)
def _chessboard_texture(cols: int, rows: int, square_mm: float) -> tuple[np.ndarray, np.ndarray]:
    # (cols+1) x (rows+1) squares, the first inner corner at the board origin, one square of white margin
    margin = square_mm
    origin = np.array([-square_mm - margin, -square_mm - margin])
    w = int(round(((cols + 1) * square_mm + 2 * margin) * TEXTURE_PX_PER_MM))
    h = int(round(((rows + 1) * square_mm + 2 * margin) * TEXTURE_PX_PER_MM))
    xs = (np.arange(w) + 0.5) / TEXTURE_PX_PER_MM + origin[0]
    ys = (np.arange(h) + 0.5) / TEXTURE_PX_PER_MM + origin[1]
    ix = np.floor((xs + square_mm) / square_mm).astype(int)
    iy = np.floor((ys + square_mm) / square_mm).astype(int)
    inside_x = (ix >= 0) & (ix <= cols)
    inside_y = (iy >= 0) & (iy <= rows)
    black = ((ix[None, :] + iy[:, None]) % 2 == 0) & inside_x[None, :] & inside_y[:, None]
    tex = np.where(black, BLACK, WHITE).astype(np.uint8)
    return tex, origin


@lru_cache(maxsize=4)
def _charuco_texture(
    sx: int, sy: int, square_mm: float, marker_mm: float, dictionary: str
) -> tuple[np.ndarray, np.ndarray]:
    # OpenCV's ChArUco frame: origin at the board's outer top-left corner, x right, y down the image.
    board = CharucoBoard(sx, sy, square_mm, marker_mm, dictionary).cv_board()
    w, h = int(round(sx * square_mm * TEXTURE_PX_PER_MM)), int(round(sy * square_mm * TEXTURE_PX_PER_MM))
    img = board.generateImage((w, h), marginSize=0, borderBits=1)
    tex = np.where(img > 127, WHITE, BLACK).astype(np.uint8)
    pad = int(round(square_mm * TEXTURE_PX_PER_MM))
    tex = cv2.copyMakeBorder(tex, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=WHITE)
    return tex, np.array([-square_mm, -square_mm])


def _intrinsics_key(intrinsics: CameraIntrinsics) -> tuple:
    return (
        tuple(intrinsics.camera_matrix.ravel()),
        tuple(intrinsics.dist_coeffs.ravel()),
        intrinsics.width,
        intrinsics.height,
    )


@lru_cache(maxsize=8)
def _ray_grid(key: tuple, supersample: int) -> np.ndarray:
    """float64[H*s, W*s, 3]: the normalised ray (x, y, 1) through each sub-pixel centre."""
    k = np.array(key[0]).reshape(3, 3)
    dist = np.array(key[1])
    w, h = key[2] * supersample, key[3] * supersample
    u = (np.arange(w) + 0.5) / supersample - 0.5
    v = (np.arange(h) + 0.5) / supersample - 0.5
    uu, vv = np.meshgrid(u, v)
    pts = np.stack([uu, vv], axis=-1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 30, 1e-12)
    norm = cv2.undistortPoints(pts, k, dist, None, None, criteria=crit).reshape(h, w, 2)
    return np.concatenate([norm, np.ones((h, w, 1))], axis=-1)


__all__ = ["render_board", "board_texture", "Chessboard", "CharucoBoard"]
