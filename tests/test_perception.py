"""Perception: depth -> cloud -> object, tracking, and the node's behaviour on bad input."""

from __future__ import annotations

import time

import numpy as np
import pytest

from core.messages import CameraInfo, DepthImage, JointState, ObjectTrack, Transform, Transforms
from perception.cloud import (
    SegmentationConfig, Workspace, crop, depth_to_points, farthest_point_sample, segment_object, voxel_downsample,
)
from perception.tracking import ObjectTracker, TrackerConfig
from sim_twin.depth_camera import D435_640x480, TriangleMesh
from tests.helpers import box_at, box_mesh, CAMERA, Collector, render

def test_box_of_known_size_and_pose():
    size = (0.06, 0.08, 0.10)
    centre = np.array([0.55, 0.03, 0.05])
    depth = render([(box_mesh(size), box_at(centre))])
    seg = segment_object(depth, D435_640x480, CAMERA, SegmentationConfig(pixel_stride=1))
    assert seg.status == "ok" and seg.clusters == 1
    top = seg.points[seg.points[:, 2] > size[2] - 0.003]
    assert np.abs(top[:, :2].mean(axis=0) - centre[:2]).max() < 0.002  # the top face is fully in view
    assert abs(np.median(top[:, 2]) - size[2]) < 0.002
    assert seg.points[:, 2].min() > 0.0  # the table is gone
    assert np.allclose(seg.table[:3], [0, 0, 1], atol=1e-3) and abs(seg.table[3]) < 1e-3  # and reported: z = 0
    extent = seg.points.max(axis=0) - seg.points.min(axis=0)
    assert np.all(extent <= np.asarray(size) + 0.006)


def test_cloud_helpers():
    points = depth_to_points(render([]), D435_640x480, CAMERA)
    assert len(points) > 100_000 and abs(np.median(points[:, 2])) < 1e-3  # the table top at z = 0
    assert len(crop(points, Workspace(lower=(0.5, -0.1, -0.1), upper=(0.6, 0.1, 0.1)))) < len(points) / 10
    grid = np.stack(np.meshgrid(*[np.arange(10) * 0.001] * 3), -1).reshape(-1, 3)
    assert len(voxel_downsample(grid, 0.005)) == 8
    sample = farthest_point_sample(grid, 16)
    assert sample.shape == (16, 3) and len(np.unique(sample, axis=0)) == 16
    with pytest.raises(ValueError, match="intrinsics"):
        depth_to_points(np.zeros((10, 10), np.uint16), D435_640x480, CAMERA)


def test_bad_frames_give_a_status():
    empty = np.zeros((480, 640), np.uint16)
    assert segment_object(empty, D435_640x480, CAMERA).status == "empty_depth"
    assert segment_object(render([]), D435_640x480, CAMERA).status == "no_object"
    far = render([(box_mesh((0.05, 0.05, 0.05)), box_at((0.55, 0.8, 0.025)))])  # outside the workspace
    assert segment_object(far, D435_640x480, CAMERA).status == "no_object"
    nan = np.full((480, 640), np.nan)
    assert segment_object(nan, D435_640x480, CAMERA).status == "empty_depth"


@pytest.mark.parametrize("estimation", ["generalized"])
def test_tracking_follows_a_moving_box(estimation):
    mesh = box_mesh((0.05, 0.07, 0.09))
    tracker = ObjectTracker(TrackerConfig(backend="open3d", estimation=estimation))
    start = box_at((0.5, -0.05, 0.045))
    for k in range(30):  # 5 cm/s at 30 fps, turning 1 deg per frame
        truth = box_at((0.5 + 0.05 * k / 30, -0.05, 0.045), np.radians(k))
        seg = segment_object(render([(mesh, truth)]), D435_640x480, CAMERA)
        result = tracker.update(seg.points)
        assert result.state in ("initialised", "tracking"), (k, result)
        if k == 0:
            offset = np.linalg.inv(start) @ result.pose
    expected = truth @ offset
    assert np.linalg.norm(result.pose[:3, 3] - expected[:3, 3]) < 0.005
    turn = np.linalg.inv(expected[:3, :3]) @ result.pose[:3, :3]
    assert np.degrees(np.arccos(np.clip((np.trace(turn) - 1) / 2, -1, 1))) < 3.0


def test_a_cylinder_carried_across_the_view_is_tracked_without_sliding_round_its_axis():
    """One view does not fix a cylinder's spin about its axis: without the prior the fit slides the model round
    it frame by frame, and the object frame's origin (the first view's centroid, off the axis) trails the
    object; with it, the origin stays on the object (the twin's conveyor: 5 cm/s seen at 5 Hz)."""
    import open3d as o3d

    solid = o3d.geometry.TriangleMesh.create_cylinder(radius=0.03, height=0.12, resolution=64).translate((0, 0, 0.06))
    mesh = TriangleMesh(np.asarray(solid.vertices), np.asarray(solid.triangles))
    views = [(box_at((0.45, -0.06 + 0.01 * k, 0.0)), None) for k in range(13)]
    views = [(truth, segment_object(render([(mesh, truth)]), D435_640x480, CAMERA).points) for truth, _ in views]

    def trail(config: TrackerConfig) -> float:
        tracker = ObjectTracker(config)
        for k, (truth, points) in enumerate(views):
            result = tracker.update(points)
            assert result.state in ("initialised", "tracking"), (k, result.state)
            offset = np.linalg.inv(truth) @ result.pose if k == 0 else offset
        return float(np.linalg.norm(result.pose[:3, 3] - (truth @ offset)[:3, 3]))

    assert trail(TrackerConfig(degenerate_ratio=0.01)) < 0.001
    assert trail(TrackerConfig()) > 0.003  # the slide the prior stops (off by default)


@pytest.mark.parametrize("backend", ["open3d", "kiss"])
def test_registration_backends_recover_a_known_motion(backend):
    """Both back-ends, same convention: the model registered to a moved copy of itself gives the motion."""
    rng = np.random.default_rng(0)
    model = rng.uniform(-0.04, 0.04, (3000, 3)) * [1.0, 1.0, 0.3]
    motion = box_at((0.503, -0.048, 0.045), np.radians(5))
    tracker = ObjectTracker(TrackerConfig(backend=backend))
    tracker.model = model
    start = box_at((0.5, -0.05, 0.045))
    pose, (fitness, rmse) = tracker._register(model @ motion[:3, :3].T + motion[:3, 3], start)
    assert np.abs(pose - motion).max() < 1e-3 and fitness > 0.95 and rmse < 1e-3


def test_track_is_lost_and_recovered():
    mesh = box_mesh((0.05, 0.07, 0.09))
    tracker = ObjectTracker()
    pose = box_at((0.5, 0.0, 0.045))
    seg = segment_object(render([(mesh, pose)]), D435_640x480, CAMERA)
    first = tracker.update(seg.points)
    assert first.state == "initialised"
    offset = np.linalg.inv(pose) @ first.pose
    assert tracker.update(None).state == "no_object"  # e.g. fully occluded for a frame
    moved = box_at((0.56, 0.04, 0.045))  # reappears 7 cm away: beyond a plausible frame-to-frame jump
    result = tracker.update(segment_object(render([(mesh, moved)]), D435_640x480, CAMERA).points)
    assert result.state == "redetected"
    assert np.linalg.norm(result.pose[:3, 3] - (moved @ offset)[:3, 3]) < 0.005
    again = tracker.update(segment_object(render([(mesh, moved)]), D435_640x480, CAMERA).points)
    assert again.state == "tracking"


def test_a_track_lost_for_long_starts_again_from_the_view():
    """What stands in view no longer fits the model (a tall box, then a wide flat one where it stood: in the
    twin, a bottle that fell over): re-detection fails, and after restart_after lost frames the track starts
    again, in a new object frame, from what the camera sees now."""
    from perception.tracking import TrackerConfig

    tracker = ObjectTracker(TrackerConfig(restart_after=3))
    tall = segment_object(render([(box_mesh((0.05, 0.07, 0.09)), box_at((0.5, 0.0, 0.045)))]), D435_640x480, CAMERA)
    assert tracker.update(tall.points).state == "initialised"
    flat = segment_object(render([(box_mesh((0.16, 0.14, 0.03)), box_at((0.52, 0.02, 0.015)))]), D435_640x480, CAMERA)
    states = [tracker.update(flat.points).state for _ in range(5)]
    assert states[:3] == ["lost"] * 3 and states[3] == "initialised" and states[4] == "tracking", states
    assert np.linalg.norm(tracker.pose[:3, 3] - flat.points.mean(axis=0)) < 1e-6  # the new frame: its centroid


def test_perception_node_states():
    from perception.nodes import PerceptionNode, PerceptionParams

    io = Collector()
    node = PerceptionNode(PerceptionParams(camera_timeout_s=0.05), io)
    node.start()
    frame = DepthImage(1, "camera_depth_optical_frame", render([(box_mesh((0.05, 0.07, 0.09)), box_at((0.5, 0, 0.045)))]))
    node.on_message("depth", frame)
    assert io.out[-1][1].state == "no_input"  # no intrinsics or extrinsics yet
    node.on_message("camera_info", CameraInfo(1, frame.frame_id, D435_640x480))
    node.on_message("tf", Transforms(1, (Transform("link_base", frame.frame_id, CAMERA),)))
    home = np.asarray(node.assembly.home())
    node.on_message("arm_state", JointState(1, "link_base", (), home[:7], np.zeros(7), np.zeros(7)))
    node.on_message("hand_state", JointState(1, "link_base", (), home[7:], np.zeros(16), np.zeros(16)))
    node.on_message("depth", frame)
    track = io.out[[p for p, _ in io.out].index("track", 1)][1]
    assert isinstance(track, ObjectTrack) and track.state == "initialised" and track.points.shape == (512, 3)
    assert np.allclose(track.support_plane, [0, 0, 1, 0], atol=2e-3)  # the table the box stands on
    assert "object_pose" in [p for p, _ in io.out] and "object_cloud" in [p for p, _ in io.out]
    node.on_message("depth", DepthImage(2, frame.frame_id, np.zeros((480, 640), np.uint16)))
    assert io.out[-1][1].state == "no_object" and io.out[-1][1].detail == "empty_depth"
    node.on_message("depth", DepthImage(3, frame.frame_id, np.zeros((10, 10), np.uint16)))  # a corrupt frame
    assert io.out[-1][1].state == "error" and "intrinsics" in io.out[-1][1].detail
    node.tick(time.time_ns())
    time.sleep(0.1)
    node.tick(time.time_ns())  # the camera went silent
    assert io.out[-1][1].state == "no_input" and "silent" in io.out[-1][1].detail
    assert io.events[-1][1] == "camera_silent"
    node.on_message("depth", frame)  # and came back
    tracks = [m for p, m in io.out if p == "track"]
    assert all(t.support_plane is not None for t in tracks[1:])  # the table, once seen, is kept
    assert io.events[-1][1] == "camera_back" and tracks[-1].state in ("tracking", "redetected")


def test_touching_objects_are_flagged_and_tracking_holds():
    mesh = box_mesh((0.05, 0.07, 0.09))
    tracker = ObjectTracker()
    pose = box_at((0.5, 0.0, 0.045))
    first = tracker.update(segment_object(render([(mesh, pose)]), D435_640x480, CAMERA).points)
    offset = np.linalg.inv(pose) @ first.pose
    for _ in range(3):
        tracker.update(segment_object(render([(mesh, pose)]), D435_640x480, CAMERA).points)
    neighbour = box_at((0.5, 0.085, 0.04))  # a second box pushed against it: one cluster now
    seg = segment_object(render([(mesh, pose), (box_mesh((0.06, 0.10, 0.08)), neighbour)]), D435_640x480, CAMERA)
    assert seg.status == "ok" and seg.clusters == 1
    result = tracker.update(seg.points)
    assert result.state == "tracking" and result.detail == "touching_objects"
    assert np.linalg.norm(result.pose[:3, 3] - (pose @ offset)[:3, 3]) < 0.005


def test_hand_occluding_the_object_in_the_twin():
    """The hand in front of the box (camera side): without the self-filter the hand is the target; with it,
    the box is found from what stays visible and the track holds."""
    from core.object_set import named_object
    from core.robots.description import load_assembly
    from perception.self_filter import RobotSelfFilter
    from planner.motion.grasp_execution import hand_target
    from planner.motion.whole_body_ik import WholeBodyIK
    from sim_twin.camera import TwinCamera, TwinCameraConfig
    from sim_twin.scene import TwinScene

    assembly = load_assembly("leap", "xarm7")
    robot = RobotSelfFilter(assembly)
    scene = TwinScene(assembly)
    scene.add_object(named_object("box"), (0.5, 0.0))
    camera = TwinCamera(scene, TwinCameraConfig())
    camera.connect()

    def frame():
        scene.step(1)
        f = camera.read_frame()
        return f, (lambda p: robot.keep(p, scene.qpos()))

    tracker = ObjectTracker()
    f, not_robot = frame()
    first = tracker.update(segment_object(f.depth_mm, f.intrinsics, camera.pose, not_robot=not_robot).points)
    ik = WholeBodyIK(assembly)
    palm = np.eye(4)
    palm[:3, :3] = np.array([[0, 0, -1], [-1, 0, 0], [0, 1, 0]], dtype=float)
    palm[:3, 3] = [0.60, 0.06, 0.12]  # between the camera and the box
    solved = ik.solve(hand_target(ik, palm, np.zeros(16)), ik.home)
    assert solved.converged
    scene.reset(solved.joints)
    f, not_robot = frame()
    blind = segment_object(f.depth_mm, f.intrinsics, camera.pose)
    assert np.linalg.norm(blind.points.mean(axis=0)[:2] - [0.5, 0.0]) > 0.05  # the hand, not the box
    seg = segment_object(f.depth_mm, f.intrinsics, camera.pose, not_robot=not_robot)
    result = tracker.update(seg.points)
    assert result.state == "tracking"
    assert np.linalg.norm(result.pose[:3, 3] - first.pose[:3, 3]) < 0.005  # the box did not move


@pytest.mark.parametrize("name, yaw", [("box", 0.7), ("cylinder", -2.0), ("composite_002", 1.2)])
def test_a_known_mesh_is_registered_to_one_view_and_tracked(name, yaw):
    """The object's mesh, registered to what one camera sees of it with no prior guess, explains the object
    to within 2 mm everywhere (symmetries allowed: the posed meshes are compared, not the poses), and the
    track hands the generator the whole surface."""
    from scipy.spatial import cKDTree

    from core.objects import surface_points, triangle_mesh

    from core.object_set import named_object

    shape = named_object(name)
    pose = box_at((0.5, -0.04, shape.half_height()), yaw)
    depth = render([(TriangleMesh(*triangle_mesh(shape)), pose)])
    seg = segment_object(depth, D435_640x480, CAMERA, SegmentationConfig(pixel_stride=2))
    model = surface_points(shape, 3000)[0]
    tracker = ObjectTracker(known_model=model)
    result = tracker.update(seg.points, seg.table)
    assert result.state == "initialised" and result.object_points.shape == model.shape
    truth, found = model @ pose[:3, :3].T + pose[:3, 3], model @ result.pose[:3, :3].T + result.pose[:3, 3]
    assert cKDTree(truth).query(found)[0].mean() < 0.002
    again = tracker.update(seg.points, seg.table)
    tracked = model @ again.pose[:3, :3].T + again.pose[:3, 3]
    assert again.state == "tracking" and cKDTree(truth).query(tracked)[0].mean() < 0.002
    assert np.array_equal(again.object_points, model)  # every side of the object, not the camera's


def test_a_known_mesh_that_explains_nothing_is_no_detection():
    from core.object_set import named_object
    from core.objects import surface_points

    pose = box_at((0.5, 0.0, 0.05))
    depth = render([(box_mesh((0.2, 0.2, 0.1)), pose)])  # a big box in view, a small sphere's mesh known
    seg = segment_object(depth, D435_640x480, CAMERA, SegmentationConfig(pixel_stride=2))
    result = ObjectTracker(known_model=surface_points(named_object("sphere"), 2000)[0]).update(seg.points, seg.table)
    assert result.state == "no_object" and "explains" in result.detail and result.pose is None


def test_the_tracked_pose_is_snapped_so_floating_noise_does_not_carry_on():
    """ICP's pose varies in its last bits from run to run; two poses that differ only by such noise snap to the
    same pose, which is a proper rigid transform within the grid of the original."""
    from scipy.spatial.transform import Rotation

    from perception.tracking import POSE_GRID, snapped_pose

    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_rotvec([0.3, -0.2, 1.1]).as_matrix()
    pose[:3, 3] = [0.512345678, -0.0412345, 0.071]
    noisy = pose.copy()
    noisy[:3, :] += 1e-14 * np.random.default_rng(0).normal(size=(3, 4))
    a, b = snapped_pose(pose), snapped_pose(noisy)
    assert np.array_equal(a, b)
    assert np.allclose(a[:3, :3] @ a[:3, :3].T, np.eye(3), atol=1e-12) and np.linalg.det(a[:3, :3]) > 0
    assert np.abs(a - pose).max() < 2 * POSE_GRID
