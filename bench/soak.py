"""Soak: twin episodes back to back for a while (an hour by default), each a full graph launch recorded to
MCAP. Checks what a long lab session needs: no crash (every graph ends as asked), every episode with a
verdict, no message lost (per-publisher sequence numbers in each log), and memory that stays flat - the peak
resident memory of every process, per episode, within 10 % of the first episodes'. Prints a table, writes
JSON and a PNG of the memory over the episodes.

Each episode is a `deploy run` of the graph, as a lab runs them (`--launch process`: the `deploy run`
process, its node processes, and this process, which reads each log back), or every graph launched from this
one process (`--launch in-process`: deploy.episodes.run_episode, the pipeline bench's way, where this process
is the launcher and supervisor).

    python bench/soak.py [--minutes 60] [--launch process|in-process] [--graph configs/graphs/twin_scripted_grasp.yaml]
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import psutil  # noqa: E402

from deploy.episodes import run_episode  # noqa: E402
from deploy.graph import load_graph  # noqa: E402
from deploy.mcap_log import read_log, summarise  # noqa: E402
from bench.figures import pyplot, write  # noqa: E402
from deploy.provenance import provenance  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TOLERANCE = 0.10


class MemorySampler:
    """Peak RSS (MiB) while it runs of this process (`launcher` when it launches the graph itself, `soak`
    otherwise), of a `deploy run` child, and of each node process (by its node group name)."""

    def __init__(self, me: str, period_s: float = 0.5):
        self.me, self.period_s, self.peaks, self._stop = me, period_s, {}, threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _sample(self) -> None:
        me = psutil.Process()
        for process in [me, *me.children(recursive=True)]:
            try:
                cmd = process.cmdline()
                # a child between fork and exec is still a copy of this process: named once it runs deploy.cli
                name = (self.me if process.pid == me.pid else cmd[cmd.index("--process") + 1] if "--process" in cmd
                        else "deploy run" if process.ppid() == me.pid and "deploy.cli" in cmd else "")
                if name:
                    self.peaks[name] = max(self.peaks.get(name, 0.0), process.memory_info().rss / 2**20)
            except (psutil.Error, ValueError, IndexError):
                continue

    def _run(self) -> None:
        while not self._stop.is_set():
            self._sample()
            self._stop.wait(self.period_s)

    def __enter__(self) -> MemorySampler:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(5.0)


def deploy_run(graph: Path, log_path: Path, timeout_s: float = 240.0) -> tuple[str, bool, str, float]:
    """One `deploy run` of the graph (it ends itself at the motion node's verdict): (verdict, whether the graph
    ended as asked, why it stopped, wall seconds)."""
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "deploy.cli", "run", "--graph", str(graph), "--log", str(log_path),
                           "--duration", str(timeout_s)], cwd=REPO, capture_output=True, text=True)
    stopped = re.search(r"^graph \S+ stopped: (.*)$", done.stdout, re.MULTILINE)
    verdict = re.search(r"^verdict: (\w+)", done.stdout, re.MULTILINE)
    reason = stopped.group(1) if stopped else f"exit {done.returncode}: {done.stderr.strip()[-200:]}"
    return verdict.group(1) if verdict else "none", reason == "requested", reason, time.monotonic() - start


def plot(path: Path, rows: list[dict]) -> None:
    plt = pyplot()

    names = sorted({n for r in rows for n in r["peak_rss_mib"]})
    fig, ax = plt.subplots(figsize=(8, 4))
    for name in names:
        ax.plot([r["episode"] for r in rows], [r["peak_rss_mib"].get(name, float("nan")) for r in rows], label=name)
    ax.set_xlabel("episode")
    ax.set_ylabel("peak RSS (MiB)")
    ax.set_title("soak: memory per episode")
    ax.legend(fontsize=7)
    write(fig, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--graph", type=Path, default=REPO / "configs" / "graphs" / "twin_scripted_grasp.yaml")
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--launch", choices=("process", "in-process"), default="process",
                        help="each episode a `deploy run` process (default), or every graph launched from this process")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "soak.json")
    args = parser.parse_args()
    graph = load_graph(args.graph)
    rows, end = [], time.monotonic() + 60.0 * args.minutes
    me = "launcher" if args.launch == "in-process" else "soak"
    print(f"{'#':>3} {'verdict':<18} {'graph':<10} {'lost':>5} {me + ' MiB':>12} {'largest other MiB':>22}")
    with tempfile.TemporaryDirectory() as tmp:
        while time.monotonic() < end:
            k = len(rows)
            log_path = Path(tmp) / f"episode_{k:03d}.mcap"
            with MemorySampler(me) as memory:
                try:
                    if args.launch == "in-process":
                        episode = run_episode(graph, log_path)
                        if episode.result.signal is not None:
                            raise KeyboardInterrupt
                        verdict, ok, reason, wall = episode.verdict, episode.result.ok, episode.result.reason, episode.wall_seconds
                    else:
                        verdict, ok, reason, wall = deploy_run(args.graph, log_path)
                except KeyboardInterrupt:  # the episode cut short is not counted; the report covers the rest
                    print(f"interrupted in episode {k}: not counted", flush=True)
                    break
            log = read_log(log_path)
            lost = sum(s.lost for s in summarise(log)) + (log.lost_messages or 0) + len(log.errors)
            rows.append(dict(episode=k, verdict=verdict, graph_ok=ok, graph_reason=reason, lost_messages=lost,
                             complete=log.complete, peak_rss_mib=dict(memory.peaks), wall_seconds=wall))
            largest = max(((n, v) for n, v in memory.peaks.items() if n != me), key=lambda x: x[1], default=("-", 0))
            print(f"{k:>3} {verdict:<18} {reason:<10} {lost:>5} "
                  f"{memory.peaks.get(me, 0):>12.0f} {largest[0]:>14} {largest[1]:>7.0f}", flush=True)
            log_path.unlink()
    if not rows:
        return
    first = rows[: max(1, min(3, len(rows)))]
    growth = {}
    for name in sorted({n for r in rows for n in r["peak_rss_mib"]}):
        base = max(r["peak_rss_mib"].get(name, 0.0) for r in first)
        last = max(r["peak_rss_mib"].get(name, 0.0) for r in rows[-len(first):])
        growth[name] = last / base - 1.0 if base else 0.0
    checks = dict(
        crashes=sum(not r["graph_ok"] for r in rows), without_verdict=sum(r["verdict"] == "none" for r in rows),
        lost_messages=sum(r["lost_messages"] for r in rows), memory_growth=growth,
        memory_flat=all(g <= TOLERANCE for g in growth.values()))
    print(f"{len(rows)} episodes: crashes {checks['crashes']}, without a verdict {checks['without_verdict']}, "
          f"lost messages {checks['lost_messages']}, memory growth (last vs first episodes) "
          + ", ".join(f"{n} {g:+.0%}" for n, g in growth.items()) + f"; flat within {TOLERANCE:.0%}: {checks['memory_flat']}")
    record = provenance(None, graph=str(args.graph), minutes=args.minutes, launch=args.launch)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(dict(record, checks=checks, episodes=rows), indent=1))
    plot(args.out.with_suffix(".png"), rows)
    print(f"wrote {args.out} and {args.out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
