"""Transport between nodes: Eclipse Zenoh across processes and hosts, and an
in-process bus for the thread launcher used by unit tests. Both move bytes;
every payload carries an attachment with the publish time and a per-publisher
sequence number (gaps in a log show up as skipped sequence numbers).

Zenoh defaults are closed: loopback endpoints only and multicast scouting off,
so nothing is reachable from the network unless a graph's hosts section names
endpoints (see docs/graph.md for TLS and access control on a lab network).
"""

from __future__ import annotations

import fnmatch
import json
import os
import socket
import stat
import struct
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

_ATTACHMENT = struct.Struct("<qQ")  # publish time (Unix ns), sequence


@dataclass(frozen=True)
class Envelope:
    topic: str
    payload: bytes
    publish_ns: int
    sequence: int


Callback = Callable[[Envelope], None]


class Publisher(Protocol):
    def put(self, payload: bytes) -> None: ...

    def matched(self) -> bool:
        """Whether at least one subscriber is connected."""
        ...


class Bus(Protocol):
    def publisher(self, topic: str, reliable: bool) -> Publisher: ...

    def subscribe(self, pattern: str, callback: Callback) -> None:
        """`pattern` is a topic or `prefix/**`."""
        ...

    def close(self) -> None: ...


class LocalBus:
    """Synchronous in-process delivery; thread-safe."""

    def __init__(self):
        self._subscribers: list[tuple[str, Callback]] = []
        self._lock = threading.Lock()

    def publisher(self, topic: str, reliable: bool = True) -> _LocalPublisher:
        return _LocalPublisher(self, topic)

    def subscribe(self, pattern: str, callback: Callback) -> None:
        with self._lock:
            self._subscribers.append((pattern, callback))

    def _targets(self, topic: str) -> list[Callback]:
        with self._lock:
            return [cb for p, cb in self._subscribers if _matches(p, topic)]

    def close(self) -> None:
        with self._lock:
            self._subscribers.clear()


class _LocalPublisher:
    def __init__(self, bus: LocalBus, topic: str):
        self.bus, self.topic, self.sequence = bus, topic, 0
        self._lock = threading.Lock()

    def put(self, payload: bytes) -> None:
        with self._lock:
            self.sequence += 1
            envelope = Envelope(self.topic, payload, time.time_ns(), self.sequence)
            for callback in self.bus._targets(self.topic):
                callback(envelope)

    def matched(self) -> bool:
        return bool(self.bus._targets(self.topic))


def _matches(pattern: str, topic: str) -> bool:
    if pattern.endswith("/**"):
        return topic.startswith(pattern[:-2])
    return fnmatch.fnmatchcase(topic, pattern) if "*" in pattern else pattern == topic


class BusError(RuntimeError):
    """The bus cannot be opened: an endpoint to listen on is taken, or nothing answers at one to connect to."""


PRIVATE = "private"
"""The default listen endpoint: a Unix socket in a folder only this user may enter (no other local user can
read the bus, publish on it, or catch its e-stops), named by the graph and the launcher's process."""
PRIVATE_FIXED = "private:fixed"
"""The same, at a path named by the graph alone: `deploy estop --graph G` finds the running graph there."""
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "[::1]", "::1")


def runtime_dir() -> Path:
    """The user's private folder for bus sockets: $XDG_RUNTIME_DIR/tro-deploy, else /tmp/tro-deploy-<uid>;
    created 0700, and refused when another user owns it or others may enter it."""
    base = os.environ.get("XDG_RUNTIME_DIR")
    folder = Path(base) / "tro-deploy" if base else Path(tempfile.gettempdir()) / f"tro-deploy-{os.getuid()}"
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    info = folder.lstat()
    if info.st_uid != os.getuid() or info.st_mode & 0o077 or not stat.S_ISDIR(info.st_mode):
        raise BusError(f"{folder} is not private to this user (owner {info.st_uid}, mode {oct(info.st_mode & 0o777)}): "
                       "remove it, or set XDG_RUNTIME_DIR")
    return folder


def _clear_stale(path: Path) -> None:
    """A socket file left by a run that did not exit cleanly: nobody accepts on it, so it is removed."""
    if not path.exists():
        return
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
        try:
            probe.connect(str(path))
        except OSError:
            path.unlink(missing_ok=True)


def resolve_endpoint(endpoint: str, graph: str, listening: bool = True) -> str:
    """A graph's endpoint as Zenoh takes it: `private` / `private:fixed` -> a Unix socket in `runtime_dir()`,
    `tcp/127.0.0.1:0` -> a free loopback port; anything else as written."""
    if endpoint in (PRIVATE, PRIVATE_FIXED):
        name = f"{graph}.sock" if endpoint == PRIVATE_FIXED else f"{graph}-{os.getpid()}.sock"
        path = runtime_dir() / name
        if listening:
            _clear_stale(path)
        return f"unixsock-stream/{path}"
    if endpoint == "tcp/127.0.0.1:0":
        return free_loopback_endpoint()
    return endpoint


def off_loopback(endpoint: str) -> bool:
    """A TCP/UDP endpoint another machine can reach (Unix sockets and loopback addresses cannot)."""
    if not endpoint.startswith(("tcp/", "udp/", "tls/", "quic/")):
        return False
    host = endpoint.split("/", 1)[1].rsplit(":", 1)[0]
    return host not in LOOPBACK_HOSTS


def free_loopback_endpoint() -> str:
    """A TCP endpoint on 127.0.0.1 with a port the OS just reported free (Zenoh cannot report
    the port it picked for `:0`, and node processes must know where to connect)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def zenoh_config(mode: str, listen: list[str], connect: list[str], tls=None, denials: dict[str, list[str]] | None = None):
    """`tls` (deploy.graph.TLSSpec): mutual TLS on the `tls/` endpoints, peers checked against the CA;
    `denials`: peer certificate common name -> key expressions that peer's puts are dropped on (Zenoh's access
    control, on what enters this router)."""
    import zenoh

    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")
    # no shared memory: every session's implicit-SHM pool (16 MiB in /dev/shm) stayed mapped in the router after
    # its client left (+19 MiB per node process, for good) and its file stayed in /dev/shm; our frames (<= 1 MB
    # at <= 30 Hz) cost nothing measurable to copy over the socket (bench/results/bus_shared_memory.json)
    config.insert_json5("transport/shared_memory/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("connect/endpoints", json.dumps(connect))
    if tls is not None:
        files = tls_files(tls)
        config.insert_json5("transport/link/tls", json.dumps({
            "root_ca_certificate": files["root_ca"], "enable_mtls": True, "verify_name_on_connect": True,
            "listen_certificate": files["certificate"], "listen_private_key": files["private_key"],
            "connect_certificate": files["certificate"], "connect_private_key": files["private_key"],
        }))
    if denials:
        # allow by default (this host's own clients, on its private socket, carry no certificate); a deny rule
        # wins over any allow, so each peer's forbidden keys are listed rather than its permitted ones
        peers = sorted(p for p, keys in denials.items() if keys)
        config.insert_json5("access_control", json.dumps({
            "enabled": True, "default_permission": "allow",
            "rules": [{"id": f"not {p}'s topics", "permission": "deny", "flows": ["ingress"],
                       "messages": ["put", "delete"], "key_exprs": denials[p]} for p in peers],
            "subjects": [{"id": p, "cert_common_names": [p]} for p in peers],
            "policies": [{"rules": [f"not {p}'s topics"], "subjects": [p]} for p in peers],
        }))
    return config


def tls_files(tls) -> dict[str, str]:
    """The TLS spec's files, checked: each present, the private key readable by this user alone."""
    files = {"root_ca": tls.root_ca, "certificate": tls.certificate, "private_key": tls.private_key}
    for what, name in files.items():
        path = Path(name).expanduser()
        if not path.is_file():
            raise BusError(f"tls {what}: no file {path}")
        files[what] = str(path.resolve())
    mode = Path(files["private_key"]).stat().st_mode
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise BusError(f"tls private_key {files['private_key']} is readable by others (mode {stat.filemode(mode)}): "
                       "chmod 600 it")
    return files


class ZenohBus:
    """One Zenoh session per process. Each host's supervisor is a router (the only
    listener); node processes are clients of their host's router, and routers of
    different hosts connect by the endpoints in the graph's hosts section.
    Key expressions are `tro/<graph>/<topic>`."""

    def __init__(self, graph: str, mode: str, listen: list[str], connect: list[str], tls=None,
                 peer_denials: dict[str, list[str]] | None = None):
        """`peer_denials`: peer host (its certificate's common name) -> topics its puts are dropped on."""
        import zenoh

        self._zenoh = zenoh
        self.prefix = f"tro/{graph}"
        denials = {peer: [self.key(t) for t in topics] for peer, topics in (peer_denials or {}).items()}
        config = zenoh_config(mode, listen, connect, tls, denials)
        try:
            self.session = zenoh.open(config)
        except zenoh.ZError as exc:
            where = (f"cannot listen on {', '.join(listen)} (in use: another graph running? `deploy estop` stops it)"
                     if listen else f"nothing answers at {', '.join(connect)}")
            raise BusError(f"{where}: {str(exc).split(' at ')[0]}") from None
        self._keep: list = []  # declared subscribers live as long as the bus

    def key(self, topic: str) -> str:
        return f"{self.prefix}/{topic.lstrip('/')}"

    def topic(self, key: str) -> str:
        return "/" + key[len(self.prefix) + 1:]

    def publisher(self, topic: str, reliable: bool = True) -> _ZenohPublisher:
        z = self._zenoh
        # reliable topics block the publisher when a consumer's link is congested rather than dropping
        congestion = z.CongestionControl.BLOCK if reliable else z.CongestionControl.DROP
        return _ZenohPublisher(self.session.declare_publisher(self.key(topic), congestion_control=congestion), topic)

    def subscribe(self, pattern: str, callback: Callback) -> None:
        def on_sample(sample) -> None:
            publish_ns, sequence = _ATTACHMENT.unpack(sample.attachment.to_bytes()) if sample.attachment else (0, 0)
            callback(Envelope(self.topic(str(sample.key_expr)), sample.payload.to_bytes(), publish_ns, sequence))

        self._keep.append(self.session.declare_subscriber(self.key(pattern), on_sample))

    def close(self) -> None:
        for sub in self._keep:
            sub.undeclare()
        self._keep.clear()
        self.session.close()


class _ZenohPublisher:
    def __init__(self, publisher, topic: str):
        self._publisher, self.topic, self.sequence = publisher, topic, 0
        self._lock = threading.Lock()

    def put(self, payload: bytes) -> None:
        with self._lock:
            self.sequence += 1
            self._publisher.put(payload, attachment=_ATTACHMENT.pack(time.time_ns(), self.sequence))

    def matched(self) -> bool:
        return self._publisher.matching_status.matching
