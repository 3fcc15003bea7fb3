"""Protobuf definitions of the project's own messages (package `tro`).

Declared here in Python rather than compiled from a .proto, so there is no
code-generation step; `proto_text()` prints the equivalent .proto (see
docs/graph.md) and every MCAP file carries the descriptors, so Foxglove and the
`mcap` readers decode these messages like the well-known ones. Large arrays are
`bytes` (little-endian float32), never repeated scalars in text.
"""

from __future__ import annotations

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory, timestamp_pb2

PACKAGE = "tro"
FILE_NAME = "tro/messages.proto"

_T = descriptor_pb2.FieldDescriptorProto
_SCALARS = {"string": _T.TYPE_STRING, "double": _T.TYPE_DOUBLE, "bytes": _T.TYPE_BYTES, "uint32": _T.TYPE_UINT32,
            "int32": _T.TYPE_INT32, "uint64": _T.TYPE_UINT64, "int64": _T.TYPE_INT64}

# message -> [(field, type, repeated)]; field numbers follow the order (append only: wire compatibility)
MESSAGES: dict[str, list[tuple[str, str, bool]]] = {
    "JointState": [("timestamp", ".google.protobuf.Timestamp", False), ("frame_id", "string", False),
                   ("name", "string", True), ("position", "double", True), ("velocity", "double", True),
                   ("effort", "double", True), ("faults", "string", True)],
    "JointTargets": [("timestamp", ".google.protobuf.Timestamp", False), ("frame_id", "string", False),
                     ("name", "string", True), ("position", "double", True)],
    "GraspCandidates": [("timestamp", ".google.protobuf.Timestamp", False), ("frame_id", "string", False),
                        ("hand", "string", False), ("joint_names", "string", True), ("link_names", "string", True),
                        ("count", "uint32", False), ("joints", "bytes", False), ("wrist_poses", "bytes", False),
                        ("link_poses", "bytes", False), ("scores", "double", True)],
    "Status": [("timestamp", ".google.protobuf.Timestamp", False), ("node", "string", False),
               ("level", "int32", False), ("event", "string", False), ("message", "string", False)],
    "DropCount": [("port", "string", False), ("count", "uint64", False)],
    "Heartbeat": [("timestamp", ".google.protobuf.Timestamp", False), ("node", "string", False),
                  ("pid", "int32", False), ("sequence", "uint64", False), ("drops", ".tro.DropCount", True)],
    "Count": [("name", "string", False), ("count", "uint64", False)],
    "ClockTick": [("timestamp", ".google.protobuf.Timestamp", False), ("step", "uint64", False),
                  ("acting", "string", True), ("ticking", "string", True), ("expected", ".tro.Count", True)],
    "StepDone": [("timestamp", ".google.protobuf.Timestamp", False), ("node", "string", False),
                 ("step", "uint64", False), ("published", ".tro.Count", True)],
    "SafeStop": [("timestamp", ".google.protobuf.Timestamp", False), ("reason", "string", False)],
    "ObjectTrack": [("timestamp", ".google.protobuf.Timestamp", False), ("frame_id", "string", False),
                    ("state", "string", False), ("detail", "string", False), ("has_pose", "uint32", False),
                    ("pose", "double", True), ("points", "bytes", False), ("fitness", "double", False),
                    ("inlier_rmse", "double", False), ("publish_time", ".google.protobuf.Timestamp", False),
                    ("support_plane", "double", True)],
}


def _file_proto() -> descriptor_pb2.FileDescriptorProto:
    f = descriptor_pb2.FileDescriptorProto(name=FILE_NAME, package=PACKAGE, syntax="proto3",
                                           dependency=["google/protobuf/timestamp.proto"])
    for name, fields in MESSAGES.items():
        m = f.message_type.add(name=name)
        for number, (field, kind, repeated) in enumerate(fields, start=1):
            fd = m.field.add(name=field, number=number,
                             label=_T.LABEL_REPEATED if repeated else _T.LABEL_OPTIONAL)
            if kind in _SCALARS:
                fd.type = _SCALARS[kind]
            else:
                fd.type, fd.type_name = _T.TYPE_MESSAGE, kind
    return f


def _build() -> dict[str, type]:
    pool = descriptor_pool.DescriptorPool()
    timestamp_file = descriptor_pb2.FileDescriptorProto()
    timestamp_pb2.DESCRIPTOR.CopyToProto(timestamp_file)
    pool.Add(timestamp_file)
    pool.Add(_file_proto())
    return {name: message_factory.GetMessageClass(pool.FindMessageTypeByName(f"{PACKAGE}.{name}"))
            for name in MESSAGES}


PROTO = _build()
"""Message classes by short name, e.g. PROTO["JointState"]."""


def proto_text() -> str:
    """The .proto equivalent of MESSAGES, for documentation."""
    lines = ['syntax = "proto3";', f"package {PACKAGE};", 'import "google/protobuf/timestamp.proto";', ""]
    for name, fields in MESSAGES.items():
        lines.append(f"message {name} {{")
        for number, (field, kind, repeated) in enumerate(fields, start=1):
            lines.append(f"  {'repeated ' if repeated else ''}{kind.lstrip('.')} {field} = {number};")
        lines += ["}", ""]
    return "\n".join(lines)
