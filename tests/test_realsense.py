"""The RealSense source against a stand-in for pyrealsense2 that serves ray-cast depth."""

from __future__ import annotations


import numpy as np
import pytest

from perception.fake_realsense import FakeRealSense
from perception.realsense import CameraError, RealSenseCamera, RealSenseConfig
from sim_twin.depth_camera import D435_640x480
from tests.helpers import box_at, box_mesh, Collector, render


def scene_depth_m():
    return render([(box_mesh((0.05, 0.07, 0.09)), box_at((0.5, 0.0, 0.045)))]) / 1000.0


def test_frames_intrinsics_and_drops():
    rs = FakeRealSense(scene_depth_m, D435_640x480, serials=["817612070001"])
    camera = RealSenseCamera(RealSenseConfig(), rs=rs)
    camera.connect()
    assert camera.serial == "817612070001" and camera.intrinsics == D435_640x480
    frame = camera.read_frame()
    assert frame.depth_mm.dtype == np.uint16 and np.array_equal(frame.depth_mm, render(
        [(box_mesh((0.05, 0.07, 0.09)), box_at((0.5, 0.0, 0.045)))]))
    assert frame.color.shape == (480, 640, 3) and camera.dropped == 0
    rs.drop(3)
    camera.read_frame()
    assert camera.dropped == 3


def test_device_selection_errors():
    rs = FakeRealSense(scene_depth_m, D435_640x480, serials=["a", "b"])
    with pytest.raises(CameraError, match="several RealSense cameras"):
        RealSenseCamera(RealSenseConfig(), rs=rs).connect()
    with pytest.raises(CameraError, match="no RealSense with serial c"):
        RealSenseCamera(RealSenseConfig(serial="c"), rs=rs).connect()
    rs.unplug()
    with pytest.raises(CameraError, match="no RealSense camera is connected"):
        RealSenseCamera(RealSenseConfig(), rs=rs).connect()


def test_node_reports_unplug_and_recovers():
    from perception.nodes import RealSenseNode, RealSenseParams

    rs = FakeRealSense(scene_depth_m, D435_640x480)
    io = Collector()
    node = RealSenseNode(RealSenseParams(reconnect_s=0.0), io)
    node.rs = rs
    node.start()
    node.tick(0)
    assert [p for p, _ in io.out] == ["tf", "camera_info", "depth", "color"]
    rs.unplug()
    node.tick(0)
    assert io.events[-1][1] == "camera_lost"
    published = len(io.out)
    node.tick(0)  # still unplugged: reconnect fails quietly, nothing published
    assert len(io.out) == published
    rs.replug()
    node.tick(0)
    assert io.events[-1][1] == "camera_back" and [p for p, _ in io.out[-4:]] == ["tf", "camera_info", "depth", "color"]
    node.close()
