"""The twin's ray-cast depth camera: geometry against the pinhole model, poses, noise, PNG output."""

import math

import cv2
import numpy as np
import open3d as o3d
import pytest
from scipy.spatial.transform import Rotation

from core.messages import CameraIntrinsics
from sim_twin.depth_camera import (
    D435_640x480, DepthNoise, RaycastDepthRenderer, TriangleMesh,
    apply_noise, look_at, to_millimetres, write_depth_png, write_depth_preview_png,
)

SMALL = D435_640x480.scaled(160, 120)  # fast, same FOV


def plane(half_size: float = 10.0) -> TriangleMesh:
    """Square in its own z = 0 plane, normal +z."""
    h = half_size
    vertices = np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])
    return TriangleMesh(vertices, np.array([[0, 1, 2], [0, 2, 3]]))


def box(size) -> TriangleMesh:
    """Axis-aligned box centred on its origin."""
    mesh = o3d.geometry.TriangleMesh.create_box(*size)
    return TriangleMesh(np.asarray(mesh.vertices) - np.asarray(size) / 2, np.asarray(mesh.triangles))


def pose(rotvec=(0.0, 0.0, 0.0), translation=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = translation
    return T


def constant_depth(z: float, shape=(200, 200)) -> np.ndarray:
    return np.full(shape, z, dtype=np.float32)


# -- intrinsics --------------------------------------------------------------

def test_from_fov_is_a_centred_pinhole_with_the_requested_fov():
    k = CameraIntrinsics.from_fov(640, 480, 87.0, 58.0)
    assert math.degrees(2 * math.atan(k.width / 2 / k.fx)) == pytest.approx(87.0)
    assert math.degrees(2 * math.atan(k.height / 2 / k.fy)) == pytest.approx(58.0)
    assert (k.cx, k.cy) == ((640 - 1) / 2, (480 - 1) / 2)
    np.testing.assert_allclose(k.matrix(), [[k.fx, 0, k.cx], [0, k.fy, k.cy], [0, 0, 1]])


def test_scaled_keeps_the_fov_and_the_centre():
    half = D435_640x480.scaled(320, 240)
    expected = CameraIntrinsics.from_fov(320, 240, 87.0, 58.0)
    for name in ("fx", "fy", "cx", "cy"):
        assert getattr(half, name) == pytest.approx(getattr(expected, name))
    back = half.scaled(640, 480)
    for name in ("fx", "fy", "cx", "cy"):
        assert getattr(back, name) == pytest.approx(getattr(D435_640x480, name))


# -- geometry ----------------------------------------------------------------

def test_plane_at_one_metre_reads_one_metre_everywhere_including_corners():
    k = D435_640x480
    depth = RaycastDepthRenderer(k).render([plane()], [pose(translation=(0, 0, 1.0))], np.eye(4))
    assert depth.dtype == np.float32 and depth.shape == (k.height, k.width)
    np.testing.assert_allclose(depth, 1.0, atol=1e-5)
    # The corner ray is long (range ~1.7 m); a ray-length image would fail above.
    corner_range = math.hypot((0 - k.cx) / k.fx, (0 - k.cy) / k.fy, 1.0)
    assert corner_range > 1.3


def test_box_footprint_matches_the_pinhole_projection_and_centre_depth_is_the_front_face():
    k = D435_640x480.scaled(320, 240)
    size, front = 0.2, 0.8
    depth = RaycastDepthRenderer(k).render([box((size, size, size))], [pose(translation=(0, 0, front + size / 2))],
                                           np.eye(4))
    row, col = round(k.cy), round(k.cx)
    width_px = np.count_nonzero(depth[row])
    height_px = np.count_nonzero(depth[:, col])
    assert abs(width_px - k.fx * size / front) <= 2
    assert abs(height_px - k.fy * size / front) <= 2
    assert depth[row, col] == pytest.approx(front, abs=1e-5)
    # Only the front face is visible head-on: every hit pixel is at the front distance.
    np.testing.assert_allclose(depth[depth > 0], front, atol=1e-5)


def test_no_meshes_or_a_miss_gives_zeros():
    renderer = RaycastDepthRenderer(SMALL)
    assert not renderer.render([], [], np.eye(4)).any()
    behind = renderer.render([plane()], [pose(translation=(0, 0, -1.0))], np.eye(4))
    assert not behind.any()


def test_mesh_and_pose_counts_must_match():
    with pytest.raises(ValueError, match="2 meshes but 1 poses"):
        RaycastDepthRenderer(SMALL).render([plane(), plane()], [np.eye(4)], np.eye(4))


@pytest.mark.parametrize("z, visible", [(0.05, False), (0.5, True), (2.9, True), (3.5, False)])
def test_depth_outside_min_max_reads_zero(z, visible):
    depth = RaycastDepthRenderer(SMALL, min_depth=0.1, max_depth=3.0).render(
        [plane()], [pose(translation=(0, 0, z))], np.eye(4))
    assert (depth > 0).all() if visible else not depth.any()


def test_tilted_plane_has_pinhole_depth_and_is_cut_only_where_too_far():
    k = SMALL
    renderer = RaycastDepthRenderer(k, min_depth=0.1, max_depth=1.5)
    plane_pose = pose(rotvec=(0.8, 0, 0), translation=(0, 0, 1.2))
    depth = renderer.render([plane()], [plane_pose], np.eye(4))
    # Pixel (u, v) sees the point z * ((u - cx) / fx, (v - cy) / fy, 1) on the plane n . p = n . p0.
    normal, origin = plane_pose[:3, 2], plane_pose[:3, 3]
    u, v = np.meshgrid(np.arange(k.width), np.arange(k.height))
    expected = (normal @ origin) / (normal[0] * (u - k.cx) / k.fx + normal[1] * (v - k.cy) / k.fy + normal[2])
    assert expected.min() < 0.9 and expected.max() > 2.5  # about 0.8 m at the top to 2.8 m at the bottom
    inside = expected <= 1.5 - 1e-4
    np.testing.assert_allclose(depth[inside], expected[inside], rtol=1e-5)
    assert not depth[expected > 1.5 + 1e-4].any()


def test_moving_the_mesh_equals_moving_the_camera_inversely():
    renderer = RaycastDepthRenderer(SMALL)
    mesh = box((0.3, 0.15, 0.1))
    camera = look_at((0.0, 0.0, 1.2), (0.5, 0.1, 0.0))
    mesh_pose = pose(translation=(0.5, 0.1, 0.05))
    motion = pose(rotvec=(0.1, -0.2, 0.7), translation=(0.04, -0.06, 0.02))

    moved_mesh = renderer.render([mesh], [motion @ mesh_pose], camera)
    moved_camera = renderer.render([mesh], [mesh_pose], np.linalg.inv(motion) @ camera)
    unmoved = renderer.render([mesh], [mesh_pose], camera)

    assert np.count_nonzero((moved_mesh > 0) != (unmoved > 0)) > 50  # the motion is visible
    np.testing.assert_array_equal(moved_mesh > 0, moved_camera > 0)
    np.testing.assert_allclose(moved_mesh, moved_camera, atol=1e-5)


# -- look_at -----------------------------------------------------------------

def test_look_at_is_a_right_handed_optical_frame():
    rng = np.random.default_rng(3)
    up = np.array([0.0, 0.0, 1.0])
    for _ in range(50):
        eye, target = rng.uniform(-2, 2, 3), rng.uniform(-2, 2, 3)
        T = look_at(eye, target, up)
        R = T[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R[:, 2], (target - eye) / np.linalg.norm(target - eye), atol=1e-12)
        assert R[:, 1] @ up < 0  # y points down
        assert R[:, 0] @ up == pytest.approx(0.0, abs=1e-12)  # no roll: x stays horizontal
        np.testing.assert_array_equal(T[:3, 3], eye)
        np.testing.assert_array_equal(T[3], [0, 0, 0, 1])


def test_look_at_level_view_along_x():
    R = look_at((0, 0, 1), (1, 0, 1))[:3, :3]
    np.testing.assert_allclose(R, [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], atol=1e-12)


def test_look_at_images_are_upright_and_not_mirrored():
    renderer = RaycastDepthRenderer(SMALL)
    camera = look_at((0.0, 0.0, 0.5), (1.0, 0.0, 0.5))  # looking along +x, so +y world is to the left
    left_high = pose(translation=(1.0, 0.3, 0.7))
    rows, cols = np.nonzero(renderer.render([box((0.1, 0.1, 0.1))], [left_high], camera))
    assert rows.size and rows.max() < SMALL.cy and cols.max() < SMALL.cx


def test_look_at_rejects_degenerate_views():
    with pytest.raises(ValueError, match="coincide"):
        look_at((1, 2, 3), (1, 2, 3))
    with pytest.raises(ValueError, match="parallel"):
        look_at((0, 0, 2), (0, 0, 0))


# -- noise -------------------------------------------------------------------

def test_disabled_noise_returns_an_identical_copy():
    depth = constant_depth(1.0)
    out = apply_noise(depth, DepthNoise(enabled=False), np.random.default_rng(0))
    np.testing.assert_array_equal(out, depth)
    assert not np.shares_memory(out, depth)


def test_noise_is_reproducible_by_seed():
    depth = RaycastDepthRenderer(SMALL).render([box((0.3, 0.3, 0.3))], [pose(translation=(0, 0, 1.0))], np.eye(4))
    noise = DepthNoise(enabled=True)
    a = apply_noise(depth, noise, np.random.default_rng(7))
    b = apply_noise(depth, noise, np.random.default_rng(7))
    c = apply_noise(depth, noise, np.random.default_rng(8))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert not np.array_equal(a, depth)


def test_noise_std_grows_with_depth_squared():
    noise = DepthNoise(enabled=True, dropout=0.0)
    rng = np.random.default_rng(1)
    errors = {z: apply_noise(constant_depth(z), noise, rng) - z for z in (0.5, 2.0)}
    stds = {z: float(np.std(e)) for z, e in errors.items()}
    assert stds[2.0] / stds[0.5] == pytest.approx(16.0, rel=0.05)
    assert stds[2.0] == pytest.approx(noise.std_at_1m * 4.0, rel=0.05)
    assert abs(float(np.mean(errors[2.0]))) < 3 * stds[2.0] / math.sqrt(errors[2.0].size)  # unbiased


@pytest.mark.parametrize("dropout", [0.01, 0.2])
def test_dropout_fraction_matches_the_configuration(dropout):
    out = apply_noise(constant_depth(1.0), DepthNoise(enabled=True, dropout=dropout), np.random.default_rng(2))
    four_sigma = 4 * math.sqrt(dropout * (1 - dropout) / out.size)
    assert np.mean(out == 0) == pytest.approx(dropout, abs=four_sigma)


def test_invalid_pixels_stay_zero_and_valid_ones_stay_positive():
    rng = np.random.default_rng(4)
    depth = rng.uniform(0.2, 3.0, (150, 150)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.3] = 0.0
    out = apply_noise(depth, DepthNoise(enabled=True), np.random.default_rng(5))
    assert not out[depth == 0].any()
    assert (out >= 0).all()


def test_pixels_at_depth_discontinuities_drop_more_often():
    noise = DepthNoise(enabled=True, dropout=0.01, edge_dropout=0.5, edge_threshold=0.02)
    depth = constant_depth(0.5, (400, 400))
    depth[:, 200:] = 1.0  # step between columns 199 and 200
    depth[:, 300:] = 1.01  # a step below the threshold, not an edge
    out = apply_noise(depth, noise, np.random.default_rng(6))
    dropped = out == 0
    assert dropped[:, 199:201].mean() == pytest.approx(0.5, abs=0.05)
    assert dropped[:, 299:301].mean() == pytest.approx(0.01, abs=0.01)
    assert dropped[:, 10:190].mean() == pytest.approx(0.01, abs=0.005)


def test_a_silhouette_against_no_return_is_an_edge():
    depth = np.zeros((300, 300), dtype=np.float32)
    depth[50:250, 50:250] = 1.0
    out = apply_noise(depth, DepthNoise(enabled=True, dropout=0.0, edge_dropout=1.0), np.random.default_rng(0))
    assert not out[50, 50:250].any() and not out[50:250, 249].any()  # the border of the patch
    assert (out[51:249, 51:249] > 0).all()  # the inside


def test_noise_parameters_are_validated():
    with pytest.raises(ValueError, match="dropout"):
        DepthNoise(dropout=1.5)
    with pytest.raises(ValueError, match="std_at_1m"):
        DepthNoise(std_at_1m=-0.1)


# -- output ------------------------------------------------------------------

def test_to_millimetres_rounds_and_marks_unrepresentable_values_invalid():
    metres = np.array([0.0, 0.0014, 0.0016, 1.2344, 1.2346, 65.535, 65.5356, np.nan, np.inf, -1.0])
    mm = to_millimetres(metres)
    assert mm.dtype == np.uint16
    np.testing.assert_array_equal(mm, [0, 1, 2, 1234, 1235, 65535, 0, 0, 0, 0])


def test_to_millimetres_of_a_rendered_frame_agrees_with_metres():
    depth = RaycastDepthRenderer(SMALL).render([plane()], [pose(translation=(0, 0, 1.2345))], np.eye(4))
    mm = to_millimetres(depth)
    assert mm.shape == depth.shape
    assert np.abs(mm.astype(np.float64) / 1000.0 - depth).max() <= 0.0005 + 1e-6


def test_depth_png_round_trips_exactly(tmp_path):
    rng = np.random.default_rng(9)
    depth_mm = rng.integers(0, 65536, (48, 64), dtype=np.uint16)
    depth_mm[0, 0], depth_mm[0, 1] = 0, 65535
    path = write_depth_png(tmp_path / "depth.png", depth_mm)
    back = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert back.dtype == np.uint16
    np.testing.assert_array_equal(back, depth_mm)


def test_writing_into_a_missing_directory_creates_it(tmp_path):
    path = tmp_path / "run" / "frames" / "000001.png"
    assert write_depth_png(path, np.ones((4, 4), dtype=np.uint16)) == path
    assert path.is_file()


def test_writing_errors_are_clear(tmp_path):
    image = np.ones((4, 4), dtype=np.uint16)
    (tmp_path / "taken.png").mkdir()
    with pytest.raises(OSError, match="taken.png"):
        write_depth_png(tmp_path / "taken.png", image)
    with pytest.raises(ValueError, match=".png suffix"):
        write_depth_png(tmp_path / "depth.tiff", image)
    with pytest.raises(ValueError, match="uint16"):
        write_depth_png(tmp_path / "depth.png", image.astype(np.float32))


def test_preview_is_colour_with_invalid_pixels_black(tmp_path):
    depth_mm = np.zeros((40, 60), dtype=np.uint16)
    depth_mm[:, 20:40] = 500
    depth_mm[:, 40:] = 2500
    path = write_depth_preview_png(tmp_path / "preview.png", depth_mm)
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert image.dtype == np.uint8 and image.shape == (40, 60, 3)
    assert not image[:, :20].any()
    assert image[:, 20:].sum(axis=-1).min() > 0
    assert not np.array_equal(image[0, 30], image[0, 50])  # near and far differ
