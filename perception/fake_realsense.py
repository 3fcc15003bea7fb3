"""A stand-in for the `pyrealsense2` module (the calls RealSenseCamera makes),
serving depth frames of a scene from the twin's CPU ray caster: for tests and
demos of the RealSense path without a camera.

    rs = FakeRealSense(depth_source=lambda: depth_m, serials=["123"])
    camera = RealSenseCamera(RealSenseConfig(), rs=rs)
    rs.unplug(); rs.replug(); rs.drop(3)
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np


class stream(Enum):  # noqa: N801 - the pyrealsense2 names
    depth = 1
    color = 2


class format(Enum):  # noqa: N801, A001
    z16 = 1
    rgb8 = 2


class camera_info(Enum):  # noqa: N801
    serial_number = 1


@dataclass
class _Intrinsics:
    width: int
    height: int
    fx: float
    fy: float
    ppx: float
    ppy: float


class FakeRealSense:
    """The module: `rs = FakeRealSense(...)`, then rs.context(), rs.config(), rs.pipeline(), rs.align(...)."""

    stream, format, camera_info = stream, format, camera_info

    def __init__(self, depth_source, intrinsics, serials=("000000000001",), depth_scale: float = 0.001):
        self.depth_source, self.intrinsics = depth_source, intrinsics
        self.serials = list(serials)
        self.depth_scale = depth_scale
        self.plugged = True
        self._number = 0
        self._skip = 0

    # fault injection
    def unplug(self) -> None:
        self.plugged = False

    def replug(self) -> None:
        self.plugged = True

    def drop(self, frames: int) -> None:
        self._skip += frames

    # the module's API
    def context(self):
        fake = self

        class _Device:
            def __init__(self, serial):
                self.serial = serial

            def get_info(self, what):
                return self.serial

        class _Context:
            def query_devices(self):
                return [_Device(s) for s in fake.serials] if fake.plugged else []

        return _Context()

    def config(self):
        class _Config:
            def enable_device(self, serial):
                self.serial = serial

            def enable_stream(self, *args):
                pass

        return _Config()

    def pipeline(self):
        fake = self
        i = self.intrinsics

        class _Profile:
            def get_device(self):
                return type("D", (), {"first_depth_sensor": lambda s: type(
                    "S", (), {"get_depth_scale": lambda t: fake.depth_scale})()})()

            def get_stream(self, which):
                return type("P", (), {"as_video_stream_profile": lambda s: type(
                    "V", (), {"get_intrinsics": lambda t: _Intrinsics(i.width, i.height, i.fx, i.fy, i.cx, i.cy)})()})()

        class _Frame:
            def __init__(self, data):
                self.data = data

            def get_data(self):
                return self.data

        class _Frames:
            def __init__(self, number, depth, color):
                self.number, self.depth, self.color = number, depth, color

            def get_frame_number(self):
                return self.number

            def get_depth_frame(self):
                return _Frame(self.depth)

            def get_color_frame(self):
                return _Frame(self.color)

        class _Pipeline:
            def start(self, config):
                if not fake.plugged:
                    raise RuntimeError("No device connected")
                return _Profile()

            def wait_for_frames(self, timeout_ms=5000):
                if not fake.plugged:
                    raise RuntimeError(f"Frame didn't arrive within {timeout_ms}")
                fake._number += 1 + fake._skip
                fake._skip = 0
                depth = np.rint(np.asarray(fake.depth_source()) / fake.depth_scale).astype(np.uint16)
                color = np.zeros(depth.shape + (3,), np.uint8)
                return _Frames(fake._number, depth, color)

            def stop(self):
                pass

        return _Pipeline()

    def align(self, to):
        return type("A", (), {"process": lambda s, frames: frames})()
