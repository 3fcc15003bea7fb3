"""The node contract: a small class with typed ports, in the manner of Drake's
systems. A node only subscribes, calls library code and publishes; the runner
(deploy/runner.py) owns threads, queues, transport and heartbeats, so the same
node runs under every launcher and under replay.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

from core.config_loader import from_dict

END_OF_INPUT = "end_of_input"
"""Status event of a node whose run is over (a replay out of messages, a verdict reached): the supervisor
stops the graph."""


@dataclass(frozen=True)
class NoParams:
    pass


class NodeIO(Protocol):
    """What a node may do with the outside world."""

    name: str

    def publish(self, port: str, message: Any) -> None: ...

    def publish_raw(self, topic: str, payload: bytes) -> None:
        """Already-encoded bytes on one of the node's raw_outputs() (replay)."""
        ...

    def now_ns(self) -> int:
        """Unix time in nanoseconds (the stamp for messages a node originates)."""
        ...

    def report(self, level: int, event: str, message: str) -> None:
        """A status event on /status (see core.messages.Status)."""
        ...


@dataclass(frozen=True)
class RawMessage:
    """A message as it travels: for nodes that move bytes without decoding them (recorder, replay)."""

    topic: str
    payload: bytes
    publish_ns: int
    sequence: int
    receive_ns: int


class Node:
    Params: ClassVar[type] = NoParams
    inputs: ClassVar[dict[str, type]] = {}
    """input port -> message dataclass"""
    outputs: ClassVar[dict[str, type]] = {}
    """output port -> message dataclass"""

    def __init__(self, params: Any, io: NodeIO):
        self.params = params
        self.io = io

    @classmethod
    def make_params(cls, data: dict, source: str = "<params>", field: str = "params") -> Any:
        if not dataclasses.is_dataclass(cls.Params):
            raise TypeError(f"{cls.__name__}.Params must be a dataclass")
        return from_dict(cls.Params, data, source, field)

    @classmethod
    def needed_inputs(cls, params: Any) -> dict[str, str]:
        """Input ports these params cannot work without, each with why: the graph refuses a node that leaves one
        unsubscribed (a setting that would otherwise do nothing, silently)."""
        return {}

    def start(self) -> None:
        """Open devices, load models; called once in the node's own thread before any message."""

    def on_message(self, port: str, message: Any) -> None:
        """A decoded message on an input port."""

    def tick(self, now_ns: int) -> None:
        """Called at the node's rate_hz, if it has one."""

    def raw_topics(self) -> list[str]:
        """Topics (or `prefix/**` patterns) to receive undecoded through on_raw."""
        return []

    def raw_outputs(self) -> list[str]:
        """Topics this node publishes already-encoded payloads on, through io.publish_raw."""
        return []

    def on_raw(self, message: RawMessage) -> None:
        """An undecoded message on one of raw_topics()."""

    def on_safe_stop(self, reason: str) -> None:
        """The graph is stopping because something failed: drivers hold, then disable."""

    def close(self) -> None:
        """Release everything; called once, also after a failure."""
