"""Transport and recorder benchmarks over the real graph runtime (one OS
process per node, Zenoh through the host's router, protobuf encoding):

- one-way latency p50/p99 between two processes, ~1 KB joint messages at 100 Hz
  and 640x480 16-bit depth images at 30 Hz;
- messages per second, ~1 KB, publisher as fast as it can;
- the MCAP recorder at 30 Hz depth + camera info + 20k-point cloud: MB/s
  written and messages lost (by sequence number).

    python bench/bus.py [--seconds 10] [--out bench/results/bus.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from deploy.graph import graph_from_dict
from deploy.launcher import ProcessLauncher
from deploy.mcap_log import read_log, summarise
from deploy.recorder import recorder_spec


def probe_graph(payload: str, rate: float, count: int, out: Path, queue: str = "fifo") -> dict:
    port = "joints" if payload == "joints" else "depth"
    return {"name": f"bench{os.getpid()}", "nodes": {
        "source": {"class": "deploy.probe_nodes.ProbeSource", "rate_hz": rate,
                   "params": {"payload": payload, "count": count},
                   "publishes": {"joints": "/probe/joints", "depth": "/camera/depth", "info": "/camera/info",
                                 "cloud": "/camera/cloud"}},
        "sink": {"class": "deploy.probe_nodes.ProbeSink", "params": {"out": str(out)},
                 "subscribes": {port: {"topic": "/probe/joints" if port == "joints" else "/camera/depth",
                                       "queue": queue, "depth": 10_000}}}}}


def run_latency(payload: str, rate: float, seconds: float, tmp: Path) -> dict:
    out = tmp / f"{payload}_{rate}.npy"
    count = int(rate * seconds)
    ProcessLauncher(graph_from_dict(probe_graph(payload, rate, count, out))).run(duration_s=1.5 * seconds + 2.0)
    lat = np.load(out)
    return {"payload": payload, "rate_hz": rate, "sent": count, "received": int(lat.size),
            "p50_ms": float(np.percentile(lat, 50) * 1e3), "p99_ms": float(np.percentile(lat, 99) * 1e3)}


def run_throughput(seconds: float, tmp: Path) -> dict:
    out = tmp / "throughput.npy"
    count = 1_000_000
    # 10 kHz tick request: the runner's loop, codec and transport set the real ceiling
    ProcessLauncher(graph_from_dict(probe_graph("joints", 10_000.0, count, out))).run(duration_s=seconds)
    lat = np.load(out)
    return {"payload": "joints", "messages_per_s": float(lat.size / seconds), "p50_ms": float(np.median(lat) * 1e3)}


def run_recorder(seconds: float, tmp: Path) -> dict:
    path = tmp / "rec.mcap"
    graph = graph_from_dict(probe_graph("rgbd_cloud", 30.0, int(30 * seconds), tmp / "rec.npy", queue="latest"))
    graph = replace(graph, nodes={"recorder": recorder_spec(graph, path), **graph.nodes})
    ProcessLauncher(graph).run(duration_s=1.5 * seconds + 2.0)
    log = read_log(path)
    topics = {s.topic: s for s in summarise(log)}
    data = [t for t in ("/camera/depth", "/camera/info", "/camera/cloud")]
    recorded = sum(topics[t].count for t in data if t in topics)
    lost = sum(topics[t].lost for t in data if t in topics)
    span = (log.messages[-1].log_ns - log.messages[0].log_ns) / 1e9
    payload_mb = sum(len(m.payload) for m in log.messages) / 1e6
    return {"stream": "30 Hz depth 640x480 + info + 20k-point cloud", "published": 3 * int(30 * seconds),
            "recorded": recorded, "lost": lost, "payload_MB_per_s": payload_mb / span,
            "file_MB_per_s": path.stat().st_size / 1e6 / span, "zstd_ratio": payload_mb / (path.stat().st_size / 1e6)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--out", type=Path, default=Path("bench/results/bus.json"))
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        latency = [run_latency("joints", 100.0, args.seconds, tmp), run_latency("depth", 30.0, args.seconds, tmp)]
        throughput = run_throughput(args.seconds, tmp)
        recorder = run_recorder(args.seconds, tmp)
    print(f"{'payload':<8} {'rate Hz':>8} {'sent':>6} {'recv':>6} {'p50 ms':>8} {'p99 ms':>8}")
    for r in latency:
        print(f"{r['payload']:<8} {r['rate_hz']:>8.0f} {r['sent']:>6} {r['received']:>6} {r['p50_ms']:>8.2f} {r['p99_ms']:>8.2f}")
    print(f"throughput (1 KB): {throughput['messages_per_s']:.0f} msg/s")
    print(f"recorder: {recorder['recorded']}/{recorder['published']} messages, lost {recorder['lost']}, "
          f"{recorder['payload_MB_per_s']:.1f} MB/s payload, {recorder['file_MB_per_s']:.1f} MB/s to disk")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"machine": f"{platform.machine()}, {os.cpu_count()} cores", "date": time.strftime("%Y-%m-%d"),
                                    "latency": latency, "throughput": throughput, "recorder": recorder}, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
