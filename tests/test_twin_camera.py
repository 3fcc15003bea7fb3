import cv2
import numpy as np
import pytest

from core.object_set import named_object
from core.robots.description import load_assembly
from deploy.cli import main
from sim_twin.camera import TwinCamera, TwinCameraConfig
from sim_twin.depth_camera import DepthNoise
from sim_twin.scene import TwinScene


@pytest.fixture(scope="module")
def twin():
    scene = TwinScene(load_assembly("leap", "xarm7"))
    scene.add_object(named_object("cylinder"), (0.55, 0.0))
    scene.step(10)
    return scene


def _project(camera: TwinCamera, point_base: np.ndarray) -> tuple[int, int, float]:
    optical = np.linalg.inv(camera.pose) @ np.append(point_base, 1.0)
    k = camera.config.intrinsics
    return int(round(k.fx * optical[0] / optical[2] + k.cx)), int(round(k.fy * optical[1] / optical[2] + k.cy)), optical[2]


def test_depth_sees_the_object_where_it_stands(twin):
    camera = TwinCamera(twin)
    camera.connect()
    frame = camera.read_frame()
    assert frame.depth_mm.dtype == np.uint16 and frame.depth_mm.shape == (480, 640)
    assert frame.frame_id == "camera_depth_optical_frame" and frame.stamp_ns == twin.clock.now_ns()
    # the cylinder's front surface (towards the camera, at +x) at mid-height
    front = np.array([0.55 + 0.03, 0.0, 0.06])
    u, v, z = _project(camera, front)
    assert abs(frame.depth_mm[v, u] / 1000 - z) < 0.01
    # the table behind the cylinder, seen past its side, is further away
    u2, v2, z2 = _project(camera, np.array([0.40, 0.08, 0.0]))
    assert abs(frame.depth_mm[v2, u2] / 1000 - z2) < 0.01 and z2 > z


def test_depth_follows_the_object(twin):
    camera = TwinCamera(twin)
    camera.connect()
    before = camera.render_depth()
    obj = twin.objects["cylinder"]
    pose = obj.pose
    obj.pose = type(pose)([0.55, 0.25, pose.p[2]], pose.q)
    after = camera.render_depth()
    obj.pose = pose
    assert np.abs(after - before).max() > 0.05  # it moved in the image


def test_noise_is_seeded(twin):
    noisy = TwinCameraConfig(noise=DepthNoise(enabled=True), seed=3)
    a, b = TwinCamera(twin, noisy), TwinCamera(twin, noisy)
    c = TwinCamera(twin, TwinCameraConfig(noise=DepthNoise(enabled=True), seed=4))
    for cam in (a, b, c):
        cam.connect()
    da, db, dc = a.render_depth(), b.render_depth(), c.render_depth()
    assert np.array_equal(da, db) and not np.array_equal(da, dc)


def test_read_before_connect_is_an_error(twin):
    with pytest.raises(RuntimeError, match="before connect"):
        TwinCamera(twin).read_frame()


def test_deploy_twin_writes_a_depth_png(tmp_path, capsys):
    assert main(["twin", "--robot", "xarm7", "--hand", "leap", "--object", "cylinder", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "real-time factor" in out
    depth = cv2.imread(str(tmp_path / "depth.png"), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and depth.shape == (480, 640) and (depth > 0).mean() > 0.3
    assert (tmp_path / "depth_preview.png").is_file()
    assert main(["twin", "--object", "teapot"]) == 2
    assert "unknown object 'teapot'" in capsys.readouterr().err
