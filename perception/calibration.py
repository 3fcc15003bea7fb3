"""Camera extrinsics from a ChArUco board (OpenCV): the board's pose in the
camera from each image (ChArUco corners -> PnP), composed with the board's
pose in the robot base frame (measured, or touched with the arm), averaged
over the images, with the reprojection error reported.

    base <- camera = (base <- board) (camera <- board)^-1

The board frame is OpenCV's: origin at the printed board's top-left corner,
x along the first row of squares, y down the page, z into the board (a board
lying face up on the table has z pointing down).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from core.messages import CameraIntrinsics


@dataclass(frozen=True)
class CharucoBoardSpec:
    squares_x: int = 7
    squares_y: int = 5
    square: float = 0.04
    """m"""
    marker: float = 0.03
    """m"""
    dictionary: str = "DICT_5X5_100"

    def board(self):
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square, self.marker, dictionary)


class CalibrationError(ValueError):
    """Too few corners found, or no image usable."""


@dataclass(frozen=True)
class BoardView:
    camera_from_board: np.ndarray
    corners: int
    reprojection_px: float


def board_in_camera(image: np.ndarray, intrinsics: CameraIntrinsics, spec: CharucoBoardSpec,
                    min_corners: int = 8) -> BoardView:
    board = spec.board()
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
    if ids is None or len(ids) < min_corners:
        raise CalibrationError(f"{0 if ids is None else len(ids)} ChArUco corners found, need {min_corners}")
    object_points = board.getChessboardCorners()[ids.ravel()].astype(np.float64)
    image_points = corners.reshape(-1, 2).astype(np.float64)
    k = intrinsics.matrix()
    ok, rvec, tvec = cv2.solvePnP(object_points, image_points, k, None, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise CalibrationError("PnP failed")
    projected, _ = cv2.projectPoints(object_points, rvec, tvec, k, None)
    error = float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - image_points) ** 2, axis=1))))
    pose = np.eye(4)
    pose[:3, :3] = cv2.Rodrigues(rvec)[0]
    pose[:3, 3] = tvec.ravel()
    return BoardView(pose, len(ids), error)


@dataclass(frozen=True)
class Extrinsics:
    base_from_camera: np.ndarray
    reprojection_px: float
    """RMS over all images' corners"""
    images: int
    spread_mm: float
    """Largest distance of one image's camera position from the mean: the estimate's consistency."""

    def xyz_rpy(self) -> tuple[list[float], list[float]]:
        return (self.base_from_camera[:3, 3].tolist(),
                Rotation.from_matrix(self.base_from_camera[:3, :3]).as_euler("xyz").tolist())


def camera_extrinsics(images: list[np.ndarray], intrinsics: CameraIntrinsics, base_from_board: np.ndarray,
                      spec: CharucoBoardSpec = CharucoBoardSpec()) -> Extrinsics:
    views, problems = [], []
    for i, image in enumerate(images):
        try:
            views.append(board_in_camera(image, intrinsics, spec))
        except CalibrationError as exc:
            problems.append(f"image {i}: {exc}")
    if not views:
        raise CalibrationError("no usable image: " + "; ".join(problems))
    poses = [base_from_board @ np.linalg.inv(v.camera_from_board) for v in views]
    mean = np.eye(4)
    mean[:3, :3] = Rotation.from_matrix(np.stack([p[:3, :3] for p in poses])).mean().as_matrix()
    mean[:3, 3] = np.mean([p[:3, 3] for p in poses], axis=0)
    spread = max(float(np.linalg.norm(p[:3, 3] - mean[:3, 3])) for p in poses)
    rms = float(np.sqrt(np.average([v.reprojection_px ** 2 for v in views], weights=[v.corners for v in views])))
    return Extrinsics(mean, rms, len(views), spread * 1e3)


def render_board(spec: CharucoBoardSpec, intrinsics: CameraIntrinsics, camera_from_board: np.ndarray,
                 pixels_per_m: float = 4000.0) -> np.ndarray:
    """A synthetic camera image of the board at a pose (tests, and checking a setup's geometry)."""
    board = spec.board()
    width, height = spec.squares_x * spec.square, spec.squares_y * spec.square
    flat = board.generateImage((int(width * pixels_per_m), int(height * pixels_per_m)), marginSize=0)
    # OpenCV's board frame: origin at the printed board's top-left corner, x along the rows, y down the page
    w, h = flat.shape[1], flat.shape[0]  # pixel centres at integers: the image's edges are at -0.5 and n - 0.5
    src = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]], np.float32)
    corners = np.array([[0, 0, 0], [width, 0, 0], [width, height, 0], [0, height, 0]], np.float64)
    rvec, _ = cv2.Rodrigues(camera_from_board[:3, :3])
    dst, _ = cv2.projectPoints(corners, rvec, camera_from_board[:3, 3], intrinsics.matrix(), None)
    warp = cv2.getPerspectiveTransform(src, dst.reshape(-1, 2).astype(np.float32))
    return cv2.warpPerspective(flat, warp, (intrinsics.width, intrinsics.height), borderValue=255)
