"""deploy CLI: running a graph: launch, preflight, e-stop."""

from __future__ import annotations

import sys
from pathlib import Path

from core.config_loader import ConfigError
from core.robots.config import UnknownRobotError
from core.robots.description import DescriptionError, load_assembly
from deploy.cli.common import GRAPHS, TWIN_GRAPH


def _default_log_path() -> Path:
    import time

    return Path("runs/logs") / time.strftime("run_%Y%m%d_%H%M%S.mcap")


def cmd_run(args) -> int:
    import logging
    import tempfile
    from dataclasses import replace

    from deploy.episodes import ends_an_attempt
    from deploy.graph import DRY_RUN_PREFIX, bringup, dry_run, load_graph, node_class, validate
    from deploy.launcher import ProcessLauncher
    from deploy.live_view import live_view_spec
    from deploy.preflight import format_checks, graph_checks, needs_hardware
    from deploy.recorder import recorder_spec
    from deploy.transport import BusError

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if args.graph is None and not args.twin:
        hardware = GRAPHS / f"grasp_{args.robot or 'xarm7'}_{args.hand or 'leap'}.yaml"
        if not hardware.is_file():
            print(f"deploy: error: no hardware graph for {args.robot or 'xarm7'} + {args.hand or 'leap'} "
                  f"({hardware.name}); run on the twin (--twin) or give a graph (--graph)", file=sys.stderr)
            return 2
        args.graph = hardware
    with tempfile.TemporaryDirectory(prefix="tro-run-") as tmp:
        try:
            source = args.graph or TWIN_GRAPH
            graph = load_graph(source)
            graph = replace(graph, robot=args.robot or graph.robot, hand=args.hand or graph.hand)
            if args.bringup:
                graph = bringup(graph)
                print(f"bring-up: the {graph.hand or 'hand'} config's bringup_grasp, in the tracked object's frame, "
                      "replaces the grasp model")
            if args.dry_run:
                graph = dry_run(graph)
                print(f"dry run: joint commands go to {DRY_RUN_PREFIX}/..., no driver receives them; the run "
                      "ends after the first planned attempt")
            validate(graph, source)
            if needs_hardware(graph) and not args.no_preflight:
                checks = graph_checks(graph)
                print(format_checks(checks))
                failed = sum(c.status == "fail" for c in checks)
                if failed:
                    print(f"deploy: not starting {graph.name}: {failed} preflight check(s) failed (fix them, then "
                          "`deploy doctor` re-runs the checks alone)", file=sys.stderr)
                    return 2
            attachments = {}
            robots = set()
            for name, spec in graph.nodes.items():
                params = graph.node_params(name, node_class(spec.cls))
                if "hand" in params:
                    robots.add((params.get("robot"), params["hand"]))
            for robot, hand in sorted(robots, key=str):
                urdf = load_assembly(hand, robot).export(Path(tmp) / f"{f'{robot}_' if robot else ''}{hand}.urdf")
                attachments[urdf.name] = str(urdf)
            if args.live is not None:
                graph = replace(graph, nodes={**graph.nodes, "live_view": live_view_spec(graph, args.live)})
                print(f"live view: open ws://127.0.0.1:{args.live} in Foxglove")
            if not args.no_log:
                path = args.log or _default_log_path()
                graph = replace(graph, nodes={"recorder": recorder_spec(graph, path, attachments), **graph.nodes})
                print(f"recording to {path}")
            launcher = ProcessLauncher(graph, args.host, insecure=args.insecure,
                                       stop_on=ends_an_attempt if args.dry_run else None)
        except (ConfigError, ValueError, ImportError, DescriptionError, UnknownRobotError, BusError) as exc:
            print(f"deploy: error: {exc}", file=sys.stderr)
            return 2
        result = launcher.run(args.duration)
    print(f"graph {graph.name} stopped: {result.reason}")
    if args.dry_run:  # nothing moved, so no verdict: the run is good when the graph ran
        return 0 if result.ok else 1
    return _verdict(graph, result)


def _verdict(graph, result) -> int:
    """A graph with a motion node succeeds when it lifted and held the object: one line says so."""
    if not any(s.cls == "planner.nodes.motion.MotionNode" for s in graph.nodes.values()):
        return 0 if result.ok else 1
    verdict = next((e for e in result.events if e.event == "verdict"), None)
    if verdict is None:
        print(f"verdict: none - the run ended ({result.reason}) before the motion node decided")
        return 1
    print(f"verdict: {verdict.message}")
    return 0 if result.ok and verdict.message.startswith("lifted:") else 1


def cmd_doctor(args) -> int:
    """The preflight of a hardware graph alone: every device and dependency, one line each, with the fix."""
    from deploy.graph import load_graph, validate
    from deploy.preflight import format_checks, graph_checks, needs_hardware

    graph_path = args.graph or GRAPHS / f"grasp_{args.robot}_{args.hand}.yaml"
    try:
        if not graph_path.is_file():
            raise ConfigError(f"no hardware graph for {args.robot} + {args.hand} ({graph_path.name}); give --graph")
        graph = load_graph(graph_path)
        validate(graph, graph_path)
    except (ConfigError, ValueError) as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    if not needs_hardware(graph):
        print(f"{graph.name} opens no devices: nothing to check")
        return 0
    checks = graph_checks(graph)
    print(format_checks(checks))
    return 1 if any(c.status == "fail" for c in checks) else 0


def cmd_estop(args) -> int:
    import time

    from core.messages import SafeStop, Status
    from deploy.codec import codec_for
    from deploy.graph import SAFE_STOP_TOPIC, STATUS_TOPIC, load_graph
    from deploy.launcher import ESTOP_ACK
    from deploy.transport import PRIVATE, BusError, ZenohBus, resolve_endpoint, tls_files

    try:
        graph = load_graph(args.graph)
    except ConfigError as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    fixed = [e for e in graph.hosts[args.host].listen if e not in (PRIVATE, "tcp/127.0.0.1:0")]
    if not fixed:
        print(f"deploy: error: {args.graph}: host {args.host!r} listens on an endpoint named per run; give it a fixed "
              "one (hosts: {local: {listen: [private:fixed]}}) to reach it from outside", file=sys.stderr)
        return 2
    try:
        endpoints = [resolve_endpoint(e, graph.name, listening=False) for e in fixed]
        if graph.hosts[args.host].tls is not None:
            tls_files(graph.hosts[args.host].tls)  # a missing certificate is not "no graph running"
    except BusError as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    try:
        bus = ZenohBus(graph.name, "client", [], endpoints, graph.hosts[args.host].tls)
    except BusError:
        print(f"deploy: error: no graph {graph.name} is running: nothing listens at {', '.join(endpoints)}",
              file=sys.stderr)
        return 1
    acks: list[str] = []
    status = codec_for(Status)
    bus.subscribe(STATUS_TOPIC, lambda env: acks.append(m.message) if (m := status.decode(env.payload)).event == ESTOP_ACK else None)
    publisher = bus.publisher(SAFE_STOP_TOPIC)
    deadline = time.monotonic() + 2.0
    while not publisher.matched() and time.monotonic() < deadline:
        time.sleep(0.01)
    if not publisher.matched():
        bus.close()
        print(f"deploy: error: no graph {graph.name} answers at {endpoints}", file=sys.stderr)
        return 1
    stop = SafeStop(time.time_ns(), args.reason)
    deadline = time.monotonic() + 2.0
    while not any(a.startswith(f"{stop.stamp_ns} ") for a in acks) and time.monotonic() < deadline:
        publisher.put(codec_for(SafeStop).encode(stop))  # repeated against a lost packet; the drivers act on the first
        time.sleep(0.1)
    bus.close()
    if not any(a.startswith(f"{stop.stamp_ns} ") for a in acks):
        print(f"deploy: error: the e-stop reached {', '.join(endpoints)} but no supervisor of {graph.name} acknowledged "
              "it within 2 s: something else may hold that port. Use the hardware e-stop.", file=sys.stderr)
        return 1
    print(f"e-stop acknowledged by {graph.name}'s supervisor: every driver holds, then disables; the graph stops")
    return 0


def add_commands(sub) -> None:
    """The `run`, `doctor`, `estop` commands."""
    run = sub.add_parser("run", help="launch a node graph (one OS process per node group), recorded to MCAP")
    run.add_argument("--graph", type=Path, help="graph YAML (configs/graphs/); default with --twin: the twin graph")
    run.add_argument("--twin", action="store_true",
                     help="the SAPIEN digital twin instead of the hardware (configs/graphs/twin_tro_grasp.yaml)")
    run.add_argument("--bringup", action="store_true",
                     help="the hand config's bring-up grasp instead of the grasp model: a first supervised grasp "
                          "that moves as its operator expects")
    run.add_argument("--robot", default=None, help="the graph's arm, for every node (default: the graph's own)")
    run.add_argument("--hand", default=None, help="the graph's hand, for every node (default: the graph's own)")
    run.add_argument("--log", type=Path, help="MCAP path (default: runs/logs/run_<time>.mcap)")
    run.add_argument("--no-log", action="store_true", help="do not record")
    run.add_argument("--no-preflight", action="store_true", help="start a hardware graph without checking its devices")
    run.add_argument("--live", type=int, nargs="?", const=8765, default=None, metavar="PORT",
                     help="serve the running graph to Foxglove over WebSocket on 127.0.0.1 (default port 8765)")
    run.add_argument("--dry-run", action="store_true",
                     help="everything runs and the drivers connect and report, but no joint command reaches them "
                          "(they are logged under /dry_run); the run ends after the motion node's first attempt")
    run.add_argument("--insecure", action="store_true",
                     help="let a host listen off loopback although the bus authenticates nobody (isolated lab networks)")
    run.add_argument("--host", default="local", help="run this host's nodes of a multi-host graph")
    run.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: Ctrl-C)")
    run.set_defaults(func=cmd_run)

    doctor = sub.add_parser("doctor", help="check a hardware graph's devices and dependencies, one line each, with fixes")
    doctor.add_argument("--graph", type=Path, help="default: configs/graphs/grasp_ROBOT_HAND.yaml")
    doctor.add_argument("--robot", default="xarm7")
    doctor.add_argument("--hand", default="leap")
    doctor.set_defaults(func=cmd_doctor)

    estop = sub.add_parser("estop", help="safe-stop a running graph: every driver holds, then disables")
    estop.add_argument("--graph", type=Path, default=GRAPHS / "grasp_xarm7_leap.yaml")
    estop.add_argument("--host", default="local")
    estop.add_argument("--reason", default="e-stop from the command line")
    estop.set_defaults(func=cmd_estop)
