"""Probe nodes for measuring the transport: a source of timestamped payloads
(joint-sized or depth-image-sized) and a sink that records one-way latency.
bench/bus.py runs them; on a lab network, run configs/graphs/bus_probe.yaml
with the sink on the other host to see what the link costs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from deploy.messages import CameraInfo, CameraIntrinsics, DepthImage, JointTargets, PointCloud
from deploy.node import Node


@dataclass(frozen=True)
class ProbeSourceParams:
    payload: Literal["joints", "depth", "rgbd_cloud"] = "joints"
    """joints: ~1 KB of joint targets; depth: one 640x480 16-bit image; rgbd_cloud: depth + info + a 20k-point cloud."""
    count: int = 1000
    joints: int = 120


class ProbeSource(Node):
    """Publishes `count` messages, one per tick, stamped with the wall clock at publish."""

    Params = ProbeSourceParams
    outputs = {"joints": JointTargets, "depth": DepthImage, "info": CameraInfo, "cloud": PointCloud}

    def start(self) -> None:
        rng = np.random.default_rng(0)
        self.sent = 0
        self.names = tuple(f"j{i}" for i in range(self.params.joints))
        self.depth = rng.integers(300, 2000, size=(480, 640), dtype=np.uint16)
        self.cloud = rng.normal(size=(20_000, 3)).astype(np.float32)
        self.intrinsics = CameraIntrinsics.from_fov(640, 480, 87.0, 58.0)

    def tick(self, now_ns: int) -> None:
        if self.sent >= self.params.count:
            return
        self.sent += 1
        kind = self.params.payload
        if kind == "joints":
            self.io.publish("joints", JointTargets(time.time_ns(), "base", self.names, np.full(len(self.names), self.sent, float)))
            return
        self.io.publish("depth", DepthImage(time.time_ns(), "camera", self.depth))
        if kind == "rgbd_cloud":
            self.io.publish("info", CameraInfo(time.time_ns(), "camera", self.intrinsics))
            self.io.publish("cloud", PointCloud(time.time_ns(), "base", self.cloud))


@dataclass(frozen=True)
class ProbeSinkParams:
    out: str
    """.npy file of one-way latencies (s), written at close."""


class ProbeSink(Node):
    Params = ProbeSinkParams
    inputs = {"joints": JointTargets, "depth": DepthImage}

    def start(self) -> None:
        self.latencies: list[float] = []

    def on_message(self, port: str, message) -> None:
        self.latencies.append((time.time_ns() - message.stamp_ns) / 1e9)

    def close(self) -> None:
        Path(self.params.out).parent.mkdir(parents=True, exist_ok=True)
        np.save(self.params.out, np.array(self.latencies))
