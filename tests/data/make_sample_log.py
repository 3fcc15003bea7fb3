"""Writes tests/data/sample_run.mcap: a short recorded run of the test chain graph
(source -> doubler -> sink over Zenoh, one process per node), used by the log and
replay tests. Run from the repository root: python tests/data/make_sample_log.py"""

from __future__ import annotations

import sys
import tempfile
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from deploy.graph import graph_from_dict  # noqa: E402
from deploy.launcher import ProcessLauncher  # noqa: E402
from deploy.recorder import recorder_spec  # noqa: E402


def main() -> None:
    out = REPO / "tests" / "data" / "sample_run.mcap"
    with tempfile.TemporaryDirectory() as tmp:
        graph = graph_from_dict({"name": "sample", "nodes": {
            "src": {"class": "tests.graph_nodes.CountingSource", "params": {"count": 40}, "rate_hz": 20.0,
                    "publishes": {"out": "/a"}},
            "dbl": {"class": "tests.graph_nodes.Doubler", "publishes": {"out": "/b"},
                    "subscribes": {"in": {"topic": "/a", "queue": "fifo"}}},
            "sink": {"class": "tests.graph_nodes.FileSink", "params": {"path": f"{tmp}/sink.txt"},
                     "subscribes": {"in": {"topic": "/b", "queue": "fifo"}}}}})
        graph = replace(graph, nodes={"recorder": recorder_spec(graph, out), **graph.nodes})
        result = ProcessLauncher(graph).run(duration_s=3.0)
    print(f"{out}: {out.stat().st_size} bytes, graph stopped: {result.reason}")


if __name__ == "__main__":
    main()
