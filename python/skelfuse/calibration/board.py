"""Calibration targets and their detection in images: chessboards and ChArUco boards.

A board's own frame has its origin at the first inner corner, +x along a row of inner corners,
+y along a column, z = 0 on the board plane (into the board, so a camera in front of the board sees
it with +z pointing away from the camera), coordinates in millimetres. A detection gives, per found
corner, its board id, its object point (mm) and its sub-pixel image position (px, OpenCV's
pixel-centre convention).

Frames are rejected with a reason instead of being used when they would spoil a solve: the board is
not found, only part of a chessboard is visible, the image is blurred around the board, or the board
is seen too obliquely for accurate corners.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Union

import cv2
import numpy as np

from ..errors import CalibrationError

#: An image: a path or an array (grey uint8[H,W] or BGR uint8[H,W,3]).
ImageLike = Union[str, "os.PathLike[str]", np.ndarray]

#: Blur threshold: mean black-white edge width across the board (``cv2.estimateChessboardSharpness``),
#: px. Sharp real boards measure 1-2.5 px; a Gaussian blur of sigma 2 px brings them to ~6 px.
MAX_EDGE_WIDTH_PX = 5.0
#: Frames whose board normal is more than this many degrees from the viewing ray are rejected:
#: corner localisation degrades quickly past ~70 degrees.
MAX_OBLIQUITY_DEG = 70.0
#: Half side of the cornerSubPix search window, px (11×11 window): fits corners a few px apart.
SUBPIX_HALF_WINDOW_PX = 5
#: Fewest ChArUco corners a frame needs for a pose (6 non-collinear points over-determine it).
MIN_CHARUCO_CORNERS = 6
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 0.001)


@dataclass(frozen=True)
class Chessboard:
    """A chessboard target: ``cols`` × ``rows`` **inner** corners, squares ``square_mm`` wide."""

    cols: int
    rows: int
    square_mm: float

    def __post_init__(self) -> None:
        if self.cols < 2 or self.rows < 2:
            raise CalibrationError(f"board: need at least 2x2 inner corners, got {self.cols}x{self.rows}")
        if not self.square_mm > 0:
            raise CalibrationError(f"board: square_mm must be > 0, got {self.square_mm}")

    @property
    def num_corners(self) -> int:
        return self.cols * self.rows

    @property
    def pattern_size(self) -> tuple[int, int]:
        """(cols, rows): OpenCV's patternSize."""
        return (self.cols, self.rows)

    @property
    def is_symmetric(self) -> bool:
        """True: a 180° turn of the board maps the corner grid onto itself (every chessboard)."""
        return True

    def object_points(self) -> np.ndarray:
        """float64[N,3] mm, row-major (x fastest), the order OpenCV returns corners in."""
        grid = np.mgrid[0 : self.cols, 0 : self.rows].T.reshape(-1, 2)
        pts = np.zeros((self.num_corners, 3))
        pts[:, :2] = grid * self.square_mm
        return pts

    def reversed_ids(self) -> np.ndarray:
        """Corner ids after a 180° turn of the board about its centre: i → N-1-i."""
        return np.arange(self.num_corners)[::-1].copy()

    def flip_transform(self) -> np.ndarray:
        """float64[4,4] ``board_from_flipped_board``: 180° about the board normal through its centre."""
        c = np.array([(self.cols - 1) * self.square_mm / 2, (self.rows - 1) * self.square_mm / 2, 0.0])
        m = np.diag([-1.0, -1.0, 1.0, 1.0])
        m[:3, 3] = 2 * c
        return m


@dataclass(frozen=True)
class CharucoBoard:
    """A ChArUco target: ``squares_x`` × ``squares_y`` squares, markers of ``marker_mm`` from ``dictionary``.

    Corner ids and the board frame are OpenCV's (``cv2.aruco.CharucoBoard``); ids make a detection
    unambiguous, so no 180° ordering question arises.
    """

    squares_x: int
    squares_y: int
    square_mm: float
    marker_mm: float
    dictionary: str = "DICT_5X5_250"

    def __post_init__(self) -> None:
        if not hasattr(cv2.aruco, self.dictionary):
            raise CalibrationError(f"board: unknown ArUco dictionary {self.dictionary!r}")
        if not 0 < self.marker_mm < self.square_mm:
            raise CalibrationError(f"board: need 0 < marker_mm < square_mm, got {self.marker_mm} / {self.square_mm}")

    @property
    def is_symmetric(self) -> bool:
        return False

    @property
    def num_corners(self) -> int:
        return (self.squares_x - 1) * (self.squares_y - 1)

    def cv_board(self) -> Any:
        """The ``cv2.aruco.CharucoBoard`` (sizes in mm)."""
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_mm, self.marker_mm, d)

    def object_points(self) -> np.ndarray:
        """float64[N,3] mm of every inner corner, indexed by ChArUco corner id."""
        return np.asarray(self.cv_board().getChessboardCorners(), dtype=np.float64).reshape(-1, 3)


Board = Union[Chessboard, CharucoBoard]


@dataclass
class Detection:
    """The board in one image: found corners or the reason it was rejected.

    ids: int[N] corner ids; image_points: float64[N,2] px; object_points: float64[N,3] mm.
    """

    image_size: tuple[int, int]
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    image_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    object_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    rejected: str | None = None
    #: mean edge width of the board in px (chessboards only; NaN when not measured)
    edge_width_px: float = float("nan")

    @property
    def ok(self) -> bool:
        return self.rejected is None


def load_grey(image: ImageLike, what: str = "image") -> np.ndarray:
    """uint8[H,W] grey image from a path or an array; :class:`CalibrationError` naming the file."""
    if isinstance(image, np.ndarray):
        arr = image
    else:
        path = os.fspath(image)
        if not os.path.exists(path):
            raise CalibrationError(f"{what}: file not found: {path}")
        arr = cv2.imread(path, cv2.IMREAD_UNCHANGED)
        if arr is None:
            raise CalibrationError(f"{what}: cannot read {path} as an image (corrupt or unsupported format)")
    if arr.dtype != np.uint8:
        if arr.dtype == np.uint16:  # IR images: scale to 8 bits for the detector
            arr = cv2.normalize(arr, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
        else:
            raise CalibrationError(f"{what}: expected an 8-bit image, got dtype {arr.dtype}")
    if arr.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if arr.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        arr = cv2.cvtColor(arr, code)
    if arr.ndim != 2:
        raise CalibrationError(f"{what}: expected a grey or colour image, got shape {arr.shape}")
    return arr


def detect(image: ImageLike, board: Board, detector: str = "sb", what: str = "image") -> Detection:
    """Find ``board`` in one image; a rejected :class:`Detection` (with reason) when unusable.

    ``detector``: "sb" (``findChessboardCornersSB``, robust, sub-pixel by itself) or "classic"
    (``findChessboardCorners`` + ``cornerSubPix``, the green_screen / stereo_calib path). ChArUco
    boards always use ``cv2.aruco.CharucoDetector``.
    """
    grey = load_grey(image, what)
    size = (grey.shape[1], grey.shape[0])
    if isinstance(board, CharucoBoard):
        det = _detect_charuco(grey, board)
    else:
        det = _detect_chessboard(grey, board, detector)
    if det.ok and isinstance(board, Chessboard):
        det.edge_width_px = edge_width_px(grey, board, det.image_points)
        if det.edge_width_px > MAX_EDGE_WIDTH_PX:
            det.rejected = f"blurred (board edges {det.edge_width_px:.1f} px wide, limit {MAX_EDGE_WIDTH_PX:g} px)"
    det.image_size = size
    return det


def _detect_chessboard(grey: np.ndarray, board: Chessboard, detector: str) -> Detection:
    size = (grey.shape[1], grey.shape[0])
    if detector == "sb":
        # EXHAUSTIVE finds more boards and is faster here; NORMALIZE_IMAGE loses ~40 % of real boards.
        found, corners = cv2.findChessboardCornersSB(grey, board.pattern_size, flags=cv2.CALIB_CB_EXHAUSTIVE)
    elif detector == "classic":
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        found, corners = cv2.findChessboardCorners(grey, board.pattern_size, flags=flags)
    else:
        raise CalibrationError(f"detector: expected 'sb' or 'classic', got {detector!r}")
    if not found or corners is None or len(corners) != board.num_corners:
        return Detection(size, rejected=f"board {board.cols}x{board.rows} not found (or only partly visible)")
    # Both detectors gain from cornerSubPix (SB: 0.07 -> 0.05 px on synthetic boards); the window
    # must stay inside one square, so it shrinks with the corner spacing.
    half = _subpix_half_window(corners.reshape(-1, 2), board)
    corners = cv2.cornerSubPix(grey, corners.astype(np.float32), (half, half), (-1, -1), _SUBPIX_CRITERIA)
    pts = corners.reshape(-1, 2).astype(np.float64)
    pts, ids = canonical_order(pts, board)
    return Detection(size, ids, pts, board.object_points()[ids])


def _subpix_half_window(points: np.ndarray, board: Chessboard) -> int:
    grid = points.reshape(board.rows, board.cols, 2)
    spacing = min(
        np.linalg.norm(np.diff(grid, axis=1), axis=2).min(), np.linalg.norm(np.diff(grid, axis=0), axis=2).min()
    )
    return int(max(2, min(SUBPIX_HALF_WINDOW_PX, spacing * 0.4)))


def canonical_order(image_points: np.ndarray, board: Chessboard) -> tuple[np.ndarray, np.ndarray]:
    """Chessboard corners re-ordered so rows run left→right and columns top→bottom in the image.

    A chessboard looks the same after a 180° turn, and the detectors may return either order. This
    makes the order repeatable within one camera; between cameras that face each other or hang
    upside down the right relation is found later from the poses
    (:func:`skelfuse.calibration.chessboard.resolve_flips`). A printed board is only ever seen from
    its front, so a labelling whose columns run the other way round (a mirror image) is wrong and is
    turned into the right-handed one. Returns (points float64[N,2], ids int[N]).
    """
    ids = np.arange(board.num_corners)
    grid = image_points.reshape(board.rows, board.cols, 2)
    row_dir = grid[0, -1] - grid[0, 0]
    if row_dir[0] < 0 or (row_dir[0] == 0 and row_dir[1] < 0):
        grid = grid[::-1, ::-1]  # the same grid turned by 180 degrees
        row_dir = -row_dir
    col_dir = grid[-1, 0] - grid[0, 0]
    if row_dir[0] * col_dir[1] - row_dir[1] * col_dir[0] < 0:
        grid = grid[::-1, :]  # mirrored labelling: columns must run "down" from the rows (image y down)
    return grid.reshape(-1, 2).copy(), ids


def _detect_charuco(grey: np.ndarray, board: CharucoBoard) -> Detection:
    size = (grey.shape[1], grey.shape[0])
    detector = cv2.aruco.CharucoDetector(board.cv_board())
    corners, ids, _marker_corners, _marker_ids = detector.detectBoard(grey)
    if ids is None or len(ids) < MIN_CHARUCO_CORNERS:
        got = 0 if ids is None else len(ids)
        return Detection(size, rejected=f"ChArUco board: {got} corners found, need {MIN_CHARUCO_CORNERS}")
    ids = ids.reshape(-1).astype(np.int64)
    pts = corners.reshape(-1, 2).astype(np.float64)
    obj = board.object_points()[ids]
    if _collinear(obj):
        return Detection(size, rejected="ChArUco board: the corners found lie on one line")
    return Detection(size, ids, pts, obj)


def edge_width_px(grey: np.ndarray, board: Chessboard, image_points: np.ndarray) -> float:
    """Mean width (px) of the black-white transitions of a found chessboard: larger is blurrier."""
    corners = image_points.reshape(-1, 1, 2).astype(np.float32)
    sharpness, _ = cv2.estimateChessboardSharpness(grey, board.pattern_size, corners)
    return float(sharpness[0])


def obliquity_deg(camera_from_board: np.ndarray, board_centre_mm: np.ndarray) -> float:
    """Angle (degrees) between the board normal and the camera's ray to the board centre."""
    centre = camera_from_board[:3, :3] @ board_centre_mm + camera_from_board[:3, 3]
    normal = camera_from_board[:3, 2]
    c = abs(float(normal @ centre)) / float(np.linalg.norm(centre))
    return float(np.degrees(np.arccos(np.clip(c, 0.0, 1.0))))


def _collinear(points: np.ndarray) -> bool:
    centred = points - points.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    return bool(s[1] < 1e-6 * max(s[0], 1e-12))


def detect_many(
    images: list[ImageLike], board: Board, detector: str = "sb", what: str = "camera", progress: bool = False
) -> list[Detection]:
    """:func:`detect` on every image; all images must have one size (else :class:`CalibrationError`)."""
    from tqdm import tqdm

    out: list[Detection] = []
    for i, img in enumerate(tqdm(images, desc=f"detecting board ({what})", disable=not progress, unit="img")):
        label = f"{what}: image {i}" + ("" if isinstance(img, np.ndarray) else f" ({os.fspath(img)})")
        det = detect(img, board, detector, label)
        if out and det.image_size != out[0].image_size:
            raise CalibrationError(
                f"{label}: size {det.image_size[0]}x{det.image_size[1]} differs from the first image's "
                f"{out[0].image_size[0]}x{out[0].image_size[1]}; one camera's images must all have one size"
            )
        out.append(det)
    return out
