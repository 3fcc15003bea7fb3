"""Entry point of one node process: `python -m deploy.node_process --graph G.json
--process GROUP --connect ENDPOINT` (started by deploy.launcher, not by hand).

The process exits on SIGTERM after closing its nodes, and dies with its
supervisor (PR_SET_PDEATHSIG on Linux, and the runners' supervisor-heartbeat
watchdog everywhere), so a killed launcher leaves no orphans.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import logging
import os
import signal
import sys
import threading
from pathlib import Path

from deploy.graph import graph_from_dict
from deploy.runner import NodeRunner
from deploy.transport import ZenohBus


def _die_with_parent(parent: int) -> None:
    if sys.platform.startswith("linux"):
        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != parent:  # the parent died before prctl took effect
        sys.exit(1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--graph", type=Path, required=True)
    parser.add_argument("--process", required=True)
    parser.add_argument("--host", default="local")
    parser.add_argument("--connect", required=True, help="the host supervisor's Zenoh endpoint")
    parser.add_argument("--parent", type=int, required=True)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format=f"[{args.process}] %(levelname)s %(name)s: %(message)s")
    _die_with_parent(args.parent)

    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    graph = graph_from_dict(json.loads(args.graph.read_text()), args.graph)
    nodes = graph.processes(args.host)[args.process]
    bus = ZenohBus(graph.name, "client", [], [args.connect])
    runners = [NodeRunner(n, graph, bus, args.host) for n in nodes]
    for r in runners:
        r.start()
    while not stop.is_set() and all(r.thread.is_alive() for r in runners):
        stop.wait(0.05)
    for r in runners:
        r.stop()
    for r in runners:
        r.join(graph.shutdown_timeout_s * 0.8)
    failed = any(r.failed for r in runners)
    bus.close()
    return 1 if failed else 0


def _exit_now(code: int) -> None:
    """Exit without interpreter finalisation: it stops daemon threads still inside native libraries
    (torch, zenoh, SAPIEN) by unwinding them, which aborts the process ("terminate called without an
    active exception"). The nodes are closed by then; only the streams need flushing."""
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    _exit_now(main())
