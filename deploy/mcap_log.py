"""Reading run logs: every message of an MCAP file, also from a truncated or
corrupt one (a crashed recorder, a disk that filled up): records are read in
file order, chunk by chunk, and what cannot be read is reported with its byte
offset instead of failing the whole file. `log_info` and `export_topic` are
what `deploy log info|export` print and write.
"""

from __future__ import annotations

import csv
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.records import Attachment, Channel, Chunk, Message, Metadata, Schema, Statistics
from mcap.stream_reader import StreamReader, breakup_chunk

from core.messages import Heartbeat, Status
from deploy.codec import MESSAGE_TYPES, codec_for
from deploy.graph import SYSTEM_PREFIX, STATUS_TOPIC


class LogError(ValueError):
    """A file that is not an MCAP log at all (wrong magic, empty)."""


@dataclass(frozen=True)
class LogMessage:
    topic: str
    schema: str
    log_ns: int
    publish_ns: int
    sequence: int
    payload: bytes


@dataclass
class RunLog:
    path: Path
    messages: list[LogMessage] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)
    """Unreadable parts, each naming its byte offset; empty for an intact file."""
    complete: bool = False
    """The file ends with a valid footer (the recorder finished)."""
    recorded_messages: int | None = None
    """The message count the recorder wrote in the file's statistics (None: no summary, e.g. a killed recorder)."""

    @property
    def lost_messages(self) -> int | None:
        """Messages the file says it holds but that could not be read; None when it does not say."""
        return None if self.recorded_messages is None else self.recorded_messages - len(self.messages)

    @property
    def intact(self) -> bool:
        return self.complete and not self.errors and not self.lost_messages

    def topic(self, name: str) -> list[LogMessage]:
        return [m for m in self.messages if m.topic == name]

    def decode(self, message: LogMessage):
        return codec_for(_type_for_schema(message.topic, message.schema)).decode(message.payload)


_SCHEMA_TYPES: dict[str, list[str]] = {}
for _name, _type in MESSAGE_TYPES.items():
    _SCHEMA_TYPES.setdefault(codec_for(_type).schema_name, []).append(_name)


def _type_for_schema(topic: str, schema: str) -> str:
    """Message type of a topic: unique per schema except RawImage (depth 16UC1 or colour rgb8)."""
    names = _SCHEMA_TYPES.get(schema)
    if not names:
        raise KeyError(f"{topic}: unknown schema {schema!r}")
    if len(names) > 1:
        return "DepthImage" if "depth" in topic else "ColorImage"
    return names[0]


def read_log(path: Path) -> RunLog:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"log not found: {path}")
    log = RunLog(path)
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}

    def take(record, offset: int) -> None:
        if isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Channel):
            channels[record.id] = (record.topic, schemas.get(record.schema_id, ""))
        elif isinstance(record, Message):
            if record.channel_id not in channels:
                log.errors.append(f"offset {offset}: message on undeclared channel {record.channel_id}")
                return
            topic, schema = channels[record.channel_id]
            log.messages.append(LogMessage(topic, schema, record.log_time, record.publish_time, record.sequence,
                                           bytes(record.data)))
        elif isinstance(record, Metadata):
            log.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Attachment):
            log.attachments[record.name] = bytes(record.data)

    with path.open("rb") as f:
        if f.read(8) != b"\x89MCAP0\r\n":
            raise LogError(f"{path}: not an MCAP file (bad magic at offset 0)")
        f.seek(0)
        reader = StreamReader(f, emit_chunks=True, validate_crcs=True)
        offset = 0
        try:
            for record in reader.records:
                if isinstance(record, Chunk):
                    try:
                        for inner in breakup_chunk(record, validate_crc=True):
                            take(inner, offset)
                    except Exception as exc:  # a damaged chunk: skip it, keep reading the next ones
                        span = (record.message_end_time - record.message_start_time) / 1e9
                        log.errors.append(f"offset {offset}: unreadable chunk, its messages from "
                                          f"{record.message_start_time} ns ({span:.2f} s) lost "
                                          f"({type(exc).__name__}: {exc})")
                elif isinstance(record, Statistics):
                    log.recorded_messages = record.message_count
                else:
                    take(record, offset)
                    if type(record).__name__ == "Footer":
                        log.complete = True
                offset = f.tell()
        except Exception as exc:
            if log.complete and offset >= path.stat().st_size - 8:  # the reader trips on the closing magic
                return _sorted(log)
            log.errors.append(f"offset {offset}: log ends in a truncated or corrupt record "
                              f"({type(exc).__name__}: {exc}); {path.stat().st_size - offset} bytes unread")
    return _sorted(log)


def _sorted(log: RunLog) -> RunLog:
    log.messages.sort(key=lambda m: m.log_ns)
    return log


@dataclass(frozen=True)
class TopicSummary:
    topic: str
    schema: str
    count: int
    first_ns: int
    last_ns: int
    rate_hz: float
    max_gap_s: float
    lost: int
    """Messages missing by sequence number (per-publisher counters; system topics excluded)."""


def summarise(log: RunLog) -> list[TopicSummary]:
    out = []
    for topic in sorted({m.topic for m in log.messages}):
        msgs = log.topic(topic)
        times = np.array([m.log_ns for m in msgs], dtype=np.int64)
        span = (times[-1] - times[0]) / 1e9
        lost = 0
        if not topic.startswith(SYSTEM_PREFIX):
            seqs = np.array([m.sequence for m in msgs if m.sequence > 0])
            lost = int(seqs.max() - seqs.min() + 1 - len(np.unique(seqs))) if len(seqs) else 0
        out.append(TopicSummary(topic, msgs[0].schema, len(msgs), int(times[0]), int(times[-1]),
                                (len(msgs) - 1) / span if span > 0 else 0.0,
                                float(np.diff(times).max() / 1e9) if len(times) > 1 else 0.0, lost))
    return out


def status_events(log: RunLog) -> list[Status]:
    return [log.decode(m) for m in log.topic(STATUS_TOPIC)]


def drop_counts(log: RunLog) -> dict[str, dict[str, int]]:
    """node -> input port -> messages dropped, from each node's last heartbeat."""
    drops: dict[str, dict[str, int]] = {}
    for m in log.messages:
        if m.topic == SYSTEM_PREFIX + "heartbeat":
            beat: Heartbeat = log.decode(m)
            drops[beat.node] = {port: n for port, n in beat.drops.items() if n}
    return {n: d for n, d in drops.items() if d}


FAILURE_EVENTS = ("node_failed", "node_died", "heartbeat_lost", "startup_timeout")
"""The supervisor's and the runners' events that stop a graph (deploy/launcher.py, deploy/runner.py)."""


def format_info(log: RunLog) -> str:
    if log.intact:
        state = "complete"
    else:
        lost = log.lost_messages
        state = ", ".join(filter(None, [
            "" if log.complete else "INCOMPLETE (no footer: the recorder did not finish)",
            f"DAMAGED: {len(log.errors)} unreadable part(s)" if log.errors else "",
            f"{lost} of {log.recorded_messages} recorded messages lost" if lost else ""]))
    lines = [f"{log.path}: {len(log.messages)} messages, {state}"]
    if log.messages:
        t0, t1 = log.messages[0].log_ns, log.messages[-1].log_ns
        lines.append(f"time range: {t0} .. {t1} ns (Unix), {(t1 - t0) / 1e9:.2f} s")
    lines.append(f"{'topic':<28} {'schema':<26} {'count':>7} {'rate Hz':>8} {'max gap s':>9} {'lost':>5}")
    for s in summarise(log):
        lines.append(f"{s.topic:<28} {s.schema:<26} {s.count:>7} {s.rate_hz:>8.1f} {s.max_gap_s:>9.3f} {s.lost:>5}")
    drops = drop_counts(log)
    if drops:
        lines.append("dropped by subscribers (queue policy):")
        lines += [f"  {node}.{port}: {n}" for node, ports in sorted(drops.items()) for port, n in sorted(ports.items())]
    events = status_events(log)
    verdicts = [e for e in events if e.event == "verdict"]
    failures = [e for e in events if e.event in FAILURE_EVENTS]
    if verdicts:
        v = verdicts[-1]
        lines.insert(1, f"verdict ({v.node}, at {v.stamp_ns / 1e9:.2f} s): {v.message}")
    elif failures:  # the graph stopped on a failure before any verdict: the first one is why
        f = failures[0]
        lines.insert(1, f"stopped by a failure: {f.event} {f.node}: {f.message}")
    if events:
        lines.append("status events:")
        lines += [f"  {e.stamp_ns} level {e.level} {e.event} {e.node}: {e.message}" for e in events]
    if log.metadata:
        lines.append(f"metadata: {', '.join(sorted(log.metadata))}")
    if log.attachments:
        lines.append(f"attachments: {', '.join(sorted(log.attachments))}")
    if log.errors:
        lines.append("errors:")
        lines += [f"  {e}" for e in log.errors]
    return "\n".join(lines)


def _rows(log: RunLog, topic: str) -> Iterator[tuple[int, object]]:
    for m in log.topic(topic):
        yield m.log_ns, log.decode(m)


def export_topic(log: RunLog, topic: str, out: Path) -> Path:
    """One topic to CSV (joint states, targets: a column per joint) or NPZ (any message: an array per field)."""
    msgs = list(_rows(log, topic))
    if not msgs:
        raise KeyError(f"{log.path}: no messages on {topic} (topics: {sorted({m.topic for m in log.messages})})")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix == ".csv":
        first = msgs[0][1]
        if not hasattr(first, "names") or not hasattr(first, "position"):
            raise ValueError(f"{topic}: CSV export covers joint messages; use .npz for {type(first).__name__}")
        with out.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["log_ns", "stamp_ns", *[f"{n}.position" for n in first.names]])
            for log_ns, msg in msgs:
                w.writerow([log_ns, msg.stamp_ns, *map(float, msg.position)])
        return out
    arrays: dict[str, np.ndarray] = {"log_ns": np.array([t for t, _ in msgs], dtype=np.int64)}
    for name, value in vars(msgs[0][1]).items():
        values = [getattr(msg, name) for _, msg in msgs]
        if isinstance(value, (int, float, np.ndarray)):
            try:
                arrays[name] = np.stack([np.asarray(v) for v in values])
            except ValueError:  # ragged (e.g. clouds of varying size): an object array
                arrays[name] = np.array(values, dtype=object)
        elif isinstance(value, (str, tuple)):
            arrays[name] = np.array([str(v) for v in values])
    np.savez(out, **arrays)
    return out
