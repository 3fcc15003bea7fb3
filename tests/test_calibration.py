"""Camera extrinsics from synthetic ChArUco images with a known answer."""

from __future__ import annotations

import numpy as np
import pytest

from perception.calibration import CalibrationError, CharucoBoardSpec, camera_extrinsics, render_board
from sim_twin.depth_camera import D435_640x480, look_at


def test_extrinsics_recovered_from_board_images():
    spec = CharucoBoardSpec(square=0.06, marker=0.045)  # an A2 print: ~150 px across at 0.8 m
    base_from_camera = look_at((0.95, 0.0, 0.65), (0.45, 0.0, 0.05))
    images = []
    for dx, dy, yaw in ((0.0, 0.0, 0.0), (0.05, -0.08, 0.3), (-0.04, 0.06, -0.2)):
        base_from_board = np.eye(4)
        c, s = np.cos(yaw), np.sin(yaw)
        # face up on the table: OpenCV's board z points into the board, i.e. down
        base_from_board[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.diag([1.0, -1.0, -1.0])
        base_from_board[:3, 3] = [0.35 + dx, 0.10 + dy, 0.0]
        camera_from_board = np.linalg.inv(base_from_camera) @ base_from_board
        images.append((render_board(spec, D435_640x480, camera_from_board), base_from_board))
    for image, base_from_board in images:
        result = camera_extrinsics([image], D435_640x480, base_from_board, spec)
        assert np.linalg.norm(result.base_from_camera[:3, 3] - base_from_camera[:3, 3]) < 0.005
        turn = result.base_from_camera[:3, :3].T @ base_from_camera[:3, :3]
        assert np.degrees(np.arccos(np.clip((np.trace(turn) - 1) / 2, -1, 1))) < 1.0
        assert result.reprojection_px < 1.0
    with pytest.raises(CalibrationError, match="no usable image"):
        camera_extrinsics([np.full((480, 640), 255, np.uint8)], D435_640x480, np.eye(4), spec)


def test_calibrate_camera_cli(tmp_path, capsys):
    import cv2
    import yaml
    from scipy.spatial.transform import Rotation

    from deploy.cli import main as deploy

    spec = CharucoBoardSpec(square=0.06, marker=0.045)
    base_from_camera = look_at((0.95, 0.0, 0.65), (0.45, 0.0, 0.05))
    board = np.eye(4)
    board[:3, :3] = np.diag([1.0, -1.0, -1.0])
    board[:3, 3] = [0.35, 0.10, 0.0]
    image = render_board(spec, D435_640x480, np.linalg.inv(base_from_camera) @ board)
    (tmp_path / "views").mkdir()
    cv2.imwrite(str(tmp_path / "views" / "0.png"), image)
    k = D435_640x480
    rpy = Rotation.from_matrix(board[:3, :3]).as_euler("xyz")
    args = ["calibrate", "camera", "--images", str(tmp_path / "views"), "--intrinsics", str(k.fx), str(k.fy),
            str(k.cx), str(k.cy), "--board-pose", "0.35", "0.10", "0.0", *map(str, rpy), "--square", "0.06",
            "--marker", "0.045", "--out", str(tmp_path / "camera.yaml")]
    assert deploy(args) == 0
    written = yaml.safe_load((tmp_path / "camera.yaml").read_text())
    assert np.allclose(written["extrinsic_xyz"], [0.95, 0.0, 0.65], atol=0.005)
    assert deploy(["calibrate", "camera", "--images", str(tmp_path), "--board-pose", *["0"] * 6]) == 2
