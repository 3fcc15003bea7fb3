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

from core.messages import CameraInfo, CameraIntrinsics, DepthImage, JointTargets, PointCloud
from core.node import Node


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


@dataclass(frozen=True)
class ControlProbeParams:
    out: str
    """.npy of tick times (s, monotonic), written at close."""
    dofs: int = 23


class ControlProbe(Node):
    """A control loop's shape: one Ruckig cycle for `dofs` joints per tick; records when each tick ran."""

    Params = ControlProbeParams

    def start(self) -> None:
        from ruckig import InputParameter, OutputParameter, Ruckig

        n = self.params.dofs
        self.times: list[float] = []
        self.otg, self.inp, self.out = Ruckig(n, 0.004), InputParameter(n), OutputParameter(n)
        self.inp.max_velocity, self.inp.max_acceleration, self.inp.max_jerk = [1.5] * n, [6.0] * n, [60.0] * n
        self.inp.target_position = [1.0] * n

    def tick(self, now_ns: int) -> None:
        self.times.append(time.monotonic())
        self.otg.update(self.inp, self.out)
        self.out.pass_to_input(self.inp)

    def close(self) -> None:
        Path(self.params.out).parent.mkdir(parents=True, exist_ok=True)
        np.save(self.params.out, np.array(self.times))


@dataclass(frozen=True)
class BusyModelParams:
    preset: str = "cpu"
    batch: int = 16


class BusyModel(Node):
    """Keeps a core busy with T(R,O) denoiser steps, as the grasp generator does in a closed loop."""

    Params = BusyModelParams

    def start(self) -> None:
        import torch

        from planner.grasp_models.sampling import TROSampler
        from planner.grasp_models.weights import build_model

        torch.set_num_threads(1)
        model, _ = build_model(self.params.preset, ["leap"])
        model.eval()
        self.sampler = TROSampler(model)
        self.nodes = model.object_nodes(torch.randn(self.params.batch, 512, 3) * 0.05)

    def tick(self, now_ns: int) -> None:
        import torch

        self.sampler(self.nodes, "leap", torch.Generator().manual_seed(0))
