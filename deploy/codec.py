"""Wire encoding of the typed messages: protobuf, with Foxglove's well-known
schemas wherever one fits (images, calibration, clouds, transforms), so the
MCAP logs open in Foxglove Studio as they are.

One `Codec` per message dataclass; a topic's codec follows from the message
type its publishing port declares.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration as FoxCalibration
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms as FoxTransforms
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud as FoxPointCloud
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage as FoxRawImage
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from scipy.spatial.transform import Rotation

from core import messages as m
from deploy.schemas import PROTO


class DecodeError(ValueError):
    """Bytes that do not parse as the topic's message type."""


@dataclass(frozen=True)
class Codec:
    message_type: type
    proto_class: type
    to_proto: Callable
    from_proto: Callable

    @property
    def schema_name(self) -> str:
        return self.proto_class.DESCRIPTOR.full_name

    def encode(self, message) -> bytes:
        if not isinstance(message, self.message_type):
            raise TypeError(f"expected {self.message_type.__name__}, got {type(message).__name__}")
        return self.to_proto(message).SerializeToString()

    def decode(self, data: bytes):
        proto = self.proto_class()
        try:
            proto.ParseFromString(data)
            return self.from_proto(proto)
        except Exception as exc:  # protobuf raises DecodeError, a bad payload ValueError
            raise DecodeError(f"cannot decode {len(data)} bytes as {self.schema_name}: {exc}") from exc

    def file_descriptor_set(self) -> bytes:
        """The schema as MCAP stores it (encoding "protobuf"): this file and its dependencies."""
        files, seen = FileDescriptorSet(), set()

        def add(fd) -> None:
            for dep in fd.dependencies:
                if dep.name not in seen:
                    seen.add(dep.name)
                    add(dep)
            fd.CopyToProto(files.file.add())

        add(self.proto_class.DESCRIPTOR.file)
        return files.SerializeToString()


def _stamp(proto_timestamp, ns: int) -> None:
    proto_timestamp.seconds, proto_timestamp.nanos = divmod(int(ns), 1_000_000_000)


def _ns(proto_timestamp) -> int:
    return proto_timestamp.seconds * 1_000_000_000 + proto_timestamp.nanos


def _f32(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype="<f4").tobytes()


def _array(data: bytes, shape: tuple[int, ...]) -> np.ndarray:
    a = np.frombuffer(data, dtype="<f4")
    if a.size != int(np.prod(shape)):
        raise ValueError(f"{a.size} floats, expected shape {shape}")
    return a.reshape(shape).astype(np.float64)


# --- the project's own messages (tro.*) ---

def _joint_state_to(msg: m.JointState):
    p = PROTO["JointState"](frame_id=msg.frame_id, name=list(msg.names), position=np.asarray(msg.position, float),
                            velocity=np.asarray(msg.velocity, float), effort=np.asarray(msg.effort, float),
                            faults=list(msg.faults))
    _stamp(p.timestamp, msg.stamp_ns)
    return p


def _joint_state_from(p) -> m.JointState:
    return m.JointState(_ns(p.timestamp), p.frame_id, tuple(p.name), np.array(p.position), np.array(p.velocity),
                        np.array(p.effort), tuple(p.faults))


def _targets_to(msg: m.JointTargets):
    p = PROTO["JointTargets"](frame_id=msg.frame_id, name=list(msg.names), position=np.asarray(msg.position, float))
    _stamp(p.timestamp, msg.stamp_ns)
    return p


def _targets_from(p) -> m.JointTargets:
    return m.JointTargets(_ns(p.timestamp), p.frame_id, tuple(p.name), np.array(p.position))


def _grasps_to(msg: m.GraspCandidates):
    k, n, links = len(msg.joints), len(msg.joint_names), len(msg.link_names)
    for name, value, shape in (("joints", msg.joints, (k, n)), ("wrist_poses", msg.wrist_poses, (k, 4, 4)),
                               ("link_poses", msg.link_poses, (k, links, 4, 4)), ("scores", msg.scores, (k,))):
        if np.shape(value) != shape:
            raise ValueError(f"GraspCandidates.{name} has shape {np.shape(value)}, expected {shape}")
    p = PROTO["GraspCandidates"](frame_id=msg.frame_id, hand=msg.hand, joint_names=list(msg.joint_names),
                                 link_names=list(msg.link_names), count=len(msg.joints), joints=_f32(msg.joints),
                                 wrist_poses=_f32(msg.wrist_poses), link_poses=_f32(msg.link_poses),
                                 scores=np.asarray(msg.scores, float))
    _stamp(p.timestamp, msg.stamp_ns)
    return p


def _grasps_from(p) -> m.GraspCandidates:
    k, n, links = p.count, len(p.joint_names), len(p.link_names)
    return m.GraspCandidates(_ns(p.timestamp), p.frame_id, p.hand, tuple(p.joint_names), tuple(p.link_names),
                             _array(p.joints, (k, n)), _array(p.wrist_poses, (k, 4, 4)),
                             _array(p.link_poses, (k, links, 4, 4)), np.array(p.scores))


def _status_to(msg: m.Status):
    p = PROTO["Status"](node=msg.node, level=msg.level, event=msg.event, message=msg.message)
    _stamp(p.timestamp, msg.stamp_ns)
    return p


def _status_from(p) -> m.Status:
    return m.Status(_ns(p.timestamp), p.node, p.level, p.event, p.message)


def _heartbeat_to(msg: m.Heartbeat):
    p = PROTO["Heartbeat"](node=msg.node, pid=msg.pid, sequence=msg.sequence)
    for port, count in sorted(msg.drops.items()):
        p.drops.add(port=port, count=count)
    _stamp(p.timestamp, msg.stamp_ns)
    return p


def _heartbeat_from(p) -> m.Heartbeat:
    return m.Heartbeat(_ns(p.timestamp), p.node, p.pid, p.sequence, {d.port: d.count for d in p.drops})


def _clock_to(msg: m.ClockTick):
    p = PROTO["ClockTick"](step=msg.step, acting=list(msg.acting), ticking=list(msg.ticking))
    for name, count in sorted(msg.expected.items()):
        p.expected.add(name=name, count=count)
    _stamp(p.timestamp, msg.stamp_ns)
    return p


def _clock_from(p) -> m.ClockTick:
    return m.ClockTick(_ns(p.timestamp), p.step, tuple(p.acting), tuple(p.ticking),
                       {c.name: c.count for c in p.expected})


def _step_done_to(msg: m.StepDone):
    p = PROTO["StepDone"](node=msg.node, step=msg.step)
    for name, count in sorted(msg.published.items()):
        p.published.add(name=name, count=count)
    _stamp(p.timestamp, msg.stamp_ns)
    return p


def _step_done_from(p) -> m.StepDone:
    return m.StepDone(_ns(p.timestamp), p.node, p.step, {c.name: c.count for c in p.published})


def _safe_stop_to(msg: m.SafeStop):
    p = PROTO["SafeStop"](reason=msg.reason)
    _stamp(p.timestamp, msg.stamp_ns)
    return p


def _safe_stop_from(p) -> m.SafeStop:
    return m.SafeStop(_ns(p.timestamp), p.reason)


def _track_to(msg: m.ObjectTrack):
    p = PROTO["ObjectTrack"](frame_id=msg.frame_id, state=msg.state, detail=msg.detail, fitness=msg.fitness,
                             inlier_rmse=msg.inlier_rmse, has_pose=int(msg.pose is not None))
    if msg.pose is not None:
        p.pose.extend(np.asarray(msg.pose, dtype=float).ravel())
    if msg.points is not None:
        p.points = _f32(np.asarray(msg.points).reshape(-1, 3))
    if msg.support_plane is not None:
        p.support_plane.extend(np.asarray(msg.support_plane, dtype=float).reshape(4))
    _stamp(p.timestamp, msg.stamp_ns)
    _stamp(p.publish_time, msg.publish_ns)
    return p


def _track_from(p) -> m.ObjectTrack:
    pose = np.array(p.pose).reshape(4, 4) if p.has_pose else None
    points = _array(p.points, (len(p.points) // 12, 3)) if p.points else None
    support = np.array(p.support_plane) if len(p.support_plane) == 4 else None
    return m.ObjectTrack(_ns(p.timestamp), p.frame_id, p.state, p.detail, pose, points, p.fitness, p.inlier_rmse,
                         _ns(p.publish_time), support)


# --- Foxglove well-known schemas ---

def _depth_to(msg: m.DepthImage) -> FoxRawImage:
    depth = np.ascontiguousarray(msg.depth_mm, dtype="<u2")
    if depth.ndim != 2:
        raise ValueError(f"depth image must be (H, W), got shape {depth.shape}")
    p = FoxRawImage(frame_id=msg.frame_id, width=depth.shape[1], height=depth.shape[0], encoding="16UC1",
                    step=2 * depth.shape[1], data=depth.tobytes())
    _stamp(p.timestamp, msg.stamp_ns)
    return p


def _depth_from(p: FoxRawImage) -> m.DepthImage:
    if p.encoding != "16UC1":
        raise ValueError(f"depth images are 16UC1, got {p.encoding!r}")
    return m.DepthImage(_ns(p.timestamp), p.frame_id, np.frombuffer(p.data, "<u2").reshape(p.height, p.width).copy())


def _color_to(msg: m.ColorImage) -> FoxRawImage:
    rgb = np.ascontiguousarray(msg.rgb, dtype=np.uint8)
    p = FoxRawImage(frame_id=msg.frame_id, width=rgb.shape[1], height=rgb.shape[0], encoding="rgb8",
                    step=3 * rgb.shape[1], data=rgb.tobytes())
    _stamp(p.timestamp, msg.stamp_ns)
    return p


def _color_from(p: FoxRawImage) -> m.ColorImage:
    if p.encoding != "rgb8":
        raise ValueError(f"colour images are rgb8, got {p.encoding!r}")
    return m.ColorImage(_ns(p.timestamp), p.frame_id, np.frombuffer(p.data, np.uint8).reshape(p.height, p.width, 3).copy())


def _info_to(msg: m.CameraInfo) -> FoxCalibration:
    k = msg.intrinsics.matrix()
    projection = np.hstack([k, np.zeros((3, 1))])
    p = FoxCalibration(frame_id=msg.frame_id, width=msg.intrinsics.width, height=msg.intrinsics.height,
                       distortion_model="plumb_bob", D=[0.0] * 5, K=k.ravel(), R=np.eye(3).ravel(), P=projection.ravel())
    _stamp(p.timestamp, msg.stamp_ns)
    return p


def _info_from(p: FoxCalibration) -> m.CameraInfo:
    k = np.array(p.K).reshape(3, 3)
    return m.CameraInfo(_ns(p.timestamp), p.frame_id,
                        m.CameraIntrinsics(p.width, p.height, float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2])))


_XYZ = [PackedElementField(name=n, offset=4 * i, type=PackedElementField.FLOAT32) for i, n in enumerate("xyz")]


def _cloud_to(msg: m.PointCloud) -> FoxPointCloud:
    points = np.asarray(msg.points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"point clouds are (N, 3), got shape {points.shape}")
    p = FoxPointCloud(frame_id=msg.frame_id, point_stride=12, fields=_XYZ, data=_f32(points))
    p.pose.orientation.w = 1.0
    _stamp(p.timestamp, msg.stamp_ns)
    return p


def _cloud_from(p: FoxPointCloud) -> m.PointCloud:
    if p.point_stride != 12 or [f.name for f in p.fields] != ["x", "y", "z"]:
        raise ValueError("expected packed float32 x, y, z points")
    return m.PointCloud(_ns(p.timestamp), p.frame_id, np.frombuffer(p.data, "<f4").reshape(-1, 3).copy())


def _transforms_to(msg: m.Transforms) -> FoxTransforms:
    p = FoxTransforms()
    for t in msg.transforms:
        ft = p.transforms.add(parent_frame_id=t.parent, child_frame_id=t.child)
        _stamp(ft.timestamp, msg.stamp_ns)
        x, y, z = np.asarray(t.matrix)[:3, 3]
        ft.translation.x, ft.translation.y, ft.translation.z = float(x), float(y), float(z)
        qx, qy, qz, qw = Rotation.from_matrix(np.asarray(t.matrix)[:3, :3]).as_quat()
        ft.rotation.x, ft.rotation.y, ft.rotation.z, ft.rotation.w = float(qx), float(qy), float(qz), float(qw)
    return p


def _transforms_from(p: FoxTransforms) -> m.Transforms:
    out, stamp = [], 0
    for ft in p.transforms:
        matrix = np.eye(4)
        r = ft.rotation
        matrix[:3, :3] = Rotation.from_quat([r.x, r.y, r.z, r.w]).as_matrix()
        matrix[:3, 3] = ft.translation.x, ft.translation.y, ft.translation.z
        out.append(m.Transform(ft.parent_frame_id, ft.child_frame_id, matrix))
        stamp = _ns(ft.timestamp)
    return m.Transforms(stamp, tuple(out))


CODECS: dict[type, Codec] = {c.message_type: c for c in [
    Codec(m.JointState, PROTO["JointState"], _joint_state_to, _joint_state_from),
    Codec(m.JointTargets, PROTO["JointTargets"], _targets_to, _targets_from),
    Codec(m.GraspCandidates, PROTO["GraspCandidates"], _grasps_to, _grasps_from),
    Codec(m.Status, PROTO["Status"], _status_to, _status_from),
    Codec(m.Heartbeat, PROTO["Heartbeat"], _heartbeat_to, _heartbeat_from),
    Codec(m.SafeStop, PROTO["SafeStop"], _safe_stop_to, _safe_stop_from),
    Codec(m.ClockTick, PROTO["ClockTick"], _clock_to, _clock_from),
    Codec(m.StepDone, PROTO["StepDone"], _step_done_to, _step_done_from),
    Codec(m.ObjectTrack, PROTO["ObjectTrack"], _track_to, _track_from),
    Codec(m.DepthImage, FoxRawImage, _depth_to, _depth_from),
    Codec(m.ColorImage, FoxRawImage, _color_to, _color_from),
    Codec(m.CameraInfo, FoxCalibration, _info_to, _info_from),
    Codec(m.PointCloud, FoxPointCloud, _cloud_to, _cloud_from),
    Codec(m.Transforms, FoxTransforms, _transforms_to, _transforms_from),
]}

MESSAGE_TYPES: dict[str, type] = {t.__name__: t for t in CODECS}
"""Message dataclasses by name, as graph configs spell them."""


def codec_for(message_type: type | str) -> Codec:
    if isinstance(message_type, str):
        if message_type not in MESSAGE_TYPES:
            raise KeyError(f"unknown message type {message_type!r}; known: {sorted(MESSAGE_TYPES)}")
        message_type = MESSAGE_TYPES[message_type]
    if message_type not in CODECS:
        raise KeyError(f"no wire encoding for {message_type.__name__}")
    return CODECS[message_type]
