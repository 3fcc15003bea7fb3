"""Intel RealSense D4xx through `pyrealsense2`: depth aligned to colour,
intrinsics read from the device, configurable resolution and rate, device
selection by serial, dropped-frame counting (frame-number gaps) and
disconnect detection; `reconnect()` brings a replugged camera back.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from core.driver_interfaces import CameraDriver
from core.messages import CameraIntrinsics, RGBDFrame


class CameraError(RuntimeError):
    """No frame (timeout, unplugged) or no such device."""


@dataclass(frozen=True)
class RealSenseConfig:
    serial: str = ""
    """Empty: the only connected camera (an error when there are several)."""
    width: int = 640
    height: int = 480
    fps: int = 30
    frame_timeout_ms: int = 500
    frame_id: str = "camera_color_optical_frame"


class RealSenseCamera(CameraDriver):
    def __init__(self, config: RealSenseConfig = RealSenseConfig(), rs=None):
        if rs is None:
            import pyrealsense2 as rs
        self.rs, self.config = rs, config
        self.frame_id = config.frame_id
        self.pipeline = None
        self.dropped = 0
        self._last_number: int | None = None
        self.serial = ""

    def _select(self) -> str:
        serials = [d.get_info(self.rs.camera_info.serial_number) for d in self.rs.context().query_devices()]
        if not serials:
            raise CameraError("no RealSense camera is connected")
        if self.config.serial:
            if self.config.serial not in serials:
                raise CameraError(f"no RealSense with serial {self.config.serial} (connected: {serials})")
            return self.config.serial
        if len(serials) > 1:
            raise CameraError(f"several RealSense cameras connected {serials}: set the serial in the camera config")
        return serials[0]

    def connect(self) -> None:
        rs, c = self.rs, self.config
        self.serial = self._select()
        config = rs.config()
        config.enable_device(self.serial)
        config.enable_stream(rs.stream.depth, c.width, c.height, rs.format.z16, c.fps)
        config.enable_stream(rs.stream.color, c.width, c.height, rs.format.rgb8, c.fps)
        self.pipeline = rs.pipeline()
        try:
            profile = self.pipeline.start(config)
        except RuntimeError as exc:
            self.pipeline = None
            raise CameraError(f"RealSense {self.serial}: cannot start {c.width}x{c.height}@{c.fps}: {exc}") from None
        self.depth_scale = profile.get_device().first_depth_sensor().get_depth_scale()  # metres per unit
        i = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        # depth is aligned to colour: one set of intrinsics (the colour camera's) for both
        self.intrinsics = CameraIntrinsics(i.width, i.height, i.fx, i.fy, i.ppx, i.ppy)
        self.align = rs.align(rs.stream.color)
        self._last_number = None

    def read_frame(self) -> RGBDFrame:
        if self.pipeline is None:
            raise CameraError("RealSense: read_frame before connect() (or after the camera was lost)")
        try:
            frames = self.pipeline.wait_for_frames(self.config.frame_timeout_ms)
        except RuntimeError as exc:  # the SDK's timeout / device-lost error
            raise CameraError(f"RealSense {self.serial}: no frame within {self.config.frame_timeout_ms} ms: {exc}") from None
        aligned = self.align.process(frames)
        depth, color = aligned.get_depth_frame(), aligned.get_color_frame()
        number = frames.get_frame_number()
        if self._last_number is not None and number > self._last_number + 1:
            self.dropped += number - self._last_number - 1
        self._last_number = number
        raw = np.asanyarray(depth.get_data())
        depth_mm = np.clip(np.rint(raw * (self.depth_scale * 1000.0)), 0, 65535).astype(np.uint16)
        return RGBDFrame(time.time_ns(), self.frame_id, depth_mm, self.intrinsics, np.asanyarray(color.get_data()).copy())

    def reconnect(self) -> bool:
        """Try to bring the camera back (after an unplug); True when frames can flow again."""
        self.close()
        try:
            self.connect()
            return True
        except CameraError:
            return False

    def close(self) -> None:
        if self.pipeline is not None:
            try:
                self.pipeline.stop()
            except RuntimeError:
                pass
        self.pipeline = None
