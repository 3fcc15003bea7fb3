"""The MCAP recorder: a node in its own process that writes every message on
the bus, undecoded, with its schema (Foxglove's well-known protobuf schemas and
the project's own), chunk-compressed. The resolved graph config and software
versions are metadata; the robot description is an attachment.

Crash safety: the file is written unbuffered, so a recorder killed with
SIGKILL leaves everything up to its last completed chunk readable
(deploy/mcap_log.py reads such files); `chunk_size` bounds what is lost.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from mcap.writer import CompressionType, Writer

from core.node import Node, RawMessage
from deploy.codec import codec_for
from deploy.graph import GraphConfig, NodeSpec, graph_to_json

LIBRARY = "tro-deploy"


@dataclass(frozen=True)
class RecorderParams:
    path: str
    topic_types: dict[str, str]
    """topic -> message type name; topics not listed are counted as unknown, not written."""
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    """MCAP metadata records by name (e.g. "graph", "versions")."""
    attachments: dict[str, str] = field(default_factory=dict)
    """attachment name -> file to embed (e.g. the robot URDF)."""
    compression: Literal["zstd", "lz4", "none"] = "zstd"
    chunk_size: int = 1 << 20


class Recorder(Node):
    Params = RecorderParams

    def start(self) -> None:
        path = Path(self.params.path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self._file = _UnbufferedFile(path)
        compression = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        self.writer = Writer(self._file, chunk_size=self.params.chunk_size,
                             compression=compression[self.params.compression])
        self.writer.start(profile="", library=LIBRARY)
        for name, data in self.params.metadata.items():
            self.writer.add_metadata(name, data)
        now = time.time_ns()
        for name, file in self.params.attachments.items():
            self.writer.add_attachment(now, now, name, _media_type(name), Path(file).read_bytes())
        self._channels: dict[str, int] = {}
        self.unknown_topics: dict[str, int] = {}
        self.written = 0

    def raw_topics(self) -> list[str]:
        return ["/**"]

    def _channel(self, topic: str) -> int | None:
        if topic not in self._channels:
            type_name = self.params.topic_types.get(topic)
            if type_name is None:
                return None
            codec = codec_for(type_name)
            schema = self.writer.register_schema(codec.schema_name, "protobuf", codec.file_descriptor_set())
            self._channels[topic] = self.writer.register_channel(topic, "protobuf", schema)
        return self._channels[topic]

    def on_raw(self, message: RawMessage) -> None:
        channel = self._channel(message.topic)
        if channel is None:
            self.unknown_topics[message.topic] = self.unknown_topics.get(message.topic, 0) + 1
            return
        self.writer.add_message(channel, log_time=message.receive_ns, data=message.payload,
                                publish_time=message.publish_ns or message.receive_ns, sequence=message.sequence)
        self.written += 1

    def close(self) -> None:
        if hasattr(self, "writer"):
            self.writer.finish()
            self._file.close()


class _UnbufferedFile:
    """Every write goes straight to the OS (a raw file the mcap Writer would wrap in a buffer)."""

    def __init__(self, path: Path):
        self._raw = path.open("wb", buffering=0)

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            view = view[self._raw.write(view):]
        return len(data)

    def tell(self) -> int:
        return self._raw.tell()

    def flush(self) -> None:
        """Nothing is buffered here."""

    def close(self) -> None:
        self._raw.close()


def versions() -> dict[str, str]:
    import platform
    from importlib import metadata

    out = {"python": platform.python_version()}
    for package in ("tro-deploy", "eclipse-zenoh", "mcap", "numpy", "torch", "sapien", "placo", "ruckig"):
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = "absent"
    return out


def recorder_spec(graph: GraphConfig, path: Path, attachments: dict[str, str] | None = None,
                  chunk_size: int = 1 << 20) -> NodeSpec:
    """The recorder node for `graph` (put it first: it starts before and stops after the rest)."""
    return NodeSpec(cls="deploy.recorder.Recorder", process="recorder", params=dict(
        path=str(path), topic_types=graph.topic_types(), chunk_size=chunk_size, attachments=dict(attachments or {}),
        metadata={"graph": {"json": graph_to_json(graph)}, "versions": versions()}))


def _media_type(name: str) -> str:
    return {".urdf": "application/xml", ".json": "application/json", ".yaml": "application/yaml"}.get(
        Path(name).suffix, "application/octet-stream")
