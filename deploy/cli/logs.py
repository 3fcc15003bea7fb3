"""deploy CLI: run logs: inspect, export, replay."""

from __future__ import annotations

import sys
from pathlib import Path

from core.config_loader import ConfigError


def cmd_log_info(args) -> int:
    from deploy.mcap_log import LogError, format_info, read_log

    try:
        log = read_log(args.file)
    except (FileNotFoundError, LogError) as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    print(format_info(log))
    return 0 if log.intact else 1  # something was lost (or never written): say so in the exit status too


def cmd_log_export(args) -> int:
    from deploy.mcap_log import LogError, export_topic, read_log

    try:
        log = read_log(args.file)
        out = export_topic(log, args.topic, args.output)
    except (FileNotFoundError, LogError, KeyError, ValueError) as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {len(log.topic(args.topic))} messages of {args.topic} to {out}")
    for e in log.errors:
        print(f"warning: {e}", file=sys.stderr)
    return 0


def cmd_replay(args) -> int:
    import logging

    from deploy.launcher import ProcessLauncher
    from deploy.mcap_log import LogError, read_log
    from deploy.replay import compare, format_diff, replay_graph

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        recorded = read_log(args.file)
        for e in recorded.errors:
            print(f"warning: {e}", file=sys.stderr)
        out = args.out or args.file.with_name(args.file.stem + "_replay.mcap")
        graph, produced, ignored = replay_graph(recorded, [n for n in args.rerun.split(",") if n], out, args.speed,
                                                args.start, args.end, tuple(args.allow_module))
        for item in ignored:
            print(f"ignored from the log: {item}")
        launcher = ProcessLauncher(graph)
    except (FileNotFoundError, LogError, ConfigError, ValueError) as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    result = launcher.run()
    if not result.ok:
        print(f"deploy: replay stopped: {result.reason}", file=sys.stderr)
        return 1
    print(f"replayed into {out}")
    print(format_diff(compare(recorded, read_log(out), produced)))
    return 0


def add_commands(sub) -> None:
    """The `log`, `replay` commands."""
    logs = sub.add_parser("log", help="inspect and export run logs (MCAP)")
    log_sub = logs.add_subparsers(dest="log_command", required=True)
    log_info = log_sub.add_parser("info", help="topics, counts, rates, gaps, drops, status events, errors")
    log_info.add_argument("file", type=Path)
    log_info.set_defaults(func=cmd_log_info)
    log_export = log_sub.add_parser("export", help="one topic to CSV (joint messages) or NPZ")
    log_export.add_argument("file", type=Path)
    log_export.add_argument("--topic", required=True)
    log_export.add_argument("-o", "--output", type=Path, required=True, help="*.csv or *.npz")
    log_export.set_defaults(func=cmd_log_export)

    replay = sub.add_parser("replay", help="re-run chosen nodes on a log's recorded inputs and diff their outputs")
    replay.add_argument("file", type=Path)
    replay.add_argument("--rerun", required=True, help="comma-separated node names")
    replay.add_argument("--speed", type=float, default=1.0)
    replay.add_argument("--start", type=float, default=0.0, help="seconds from the start of the log")
    replay.add_argument("--end", type=float, default=0.0, help="seconds from the start of the log (0 = end)")
    replay.add_argument("--out", type=Path, help="new MCAP (default: FILE_replay.mcap)")
    replay.add_argument("--allow-module", action="append", default=[], metavar="MODULE",
                        help="also re-run node classes of this module (a log is data: only this project's node classes are imported unasked)")
    replay.set_defaults(func=cmd_replay)
