"""The live view: a node that serves the running graph to Foxglove (its WebSocket protocol, through the
`foxglove-sdk` server) as the recorder writes it to MCAP - every topic, undecoded, with its protobuf schema
(Foxglove's well-known ones where they exist, so depth images, clouds, transforms and logs show as they are).
Loopback only by default: the bus's privacy (docs/graph.md) is not given away by a viewer.

    deploy run --twin --live            # then open ws://127.0.0.1:8765 in Foxglove
"""

from __future__ import annotations

from dataclasses import dataclass

from core.messages import Level
from core.node import Node, RawMessage
from deploy.codec import codec_for
from deploy.graph import GraphConfig, NodeSpec


@dataclass(frozen=True)
class LiveViewParams:
    topic_types: dict[str, str]
    """topic -> message type name (the graph's); other topics are not served."""
    host: str = "127.0.0.1"
    port: int = 8765
    """0: any free port (the chosen one is reported on /status)."""
    name: str = "tro-deploy"


class LiveView(Node):
    Params = LiveViewParams

    def start(self) -> None:
        import foxglove

        if self.params.host not in ("127.0.0.1", "localhost", "::1"):
            raise ValueError(f"the live view serves loopback only (got host {self.params.host!r}): the bus's data "
                             "must not leave the machine unasked; tunnel it (ssh -L) to view it elsewhere")
        self._foxglove = foxglove
        self.context = foxglove.Context()
        self.server = foxglove.start_server(name=self.params.name, host=self.params.host, port=self.params.port,
                                            context=self.context)
        self.channels: dict[str, object] = {}
        self.served = 0
        self.io.report(Level.INFO, "live_view", f"Foxglove WebSocket at ws://{self.params.host}:{self.server.port}")

    def raw_topics(self) -> list[str]:
        return ["/**"]

    def _channel(self, topic: str):
        if topic not in self.channels:
            type_name = self.params.topic_types.get(topic)
            if type_name is None:
                return None
            codec = codec_for(type_name)
            schema = self._foxglove.Schema(name=codec.schema_name, encoding="protobuf", data=codec.file_descriptor_set())
            self.channels[topic] = self._foxglove.Channel(topic, schema=schema, message_encoding="protobuf",
                                                          context=self.context)
        return self.channels[topic]

    def on_raw(self, message: RawMessage) -> None:
        channel = self._channel(message.topic)
        if channel is not None:
            channel.log(message.payload, log_time=message.receive_ns)
            self.served += 1

    def close(self) -> None:
        if hasattr(self, "server"):
            self.server.stop()


def live_view_spec(graph: GraphConfig, port: int = 8765) -> NodeSpec:
    """The live-view node for `graph`."""
    return NodeSpec(cls="deploy.live_view.LiveView", process="live_view",
                    params=dict(topic_types=graph.topic_types(), port=port))
