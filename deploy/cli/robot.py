"""deploy CLI: robot descriptions (info, export), an xArm fault cleared, the twin on its own."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from core.robots.description import Assembly
from deploy.cli.common import add_robot_args, assembly_of


def format_robot_info(assembly: Assembly) -> str:
    lines = [f"assembly {assembly.name}"]
    dofs = " + ".join(str(p.config.dof) for p in assembly.parts)
    lines.append(f"DoF: {dofs} = {len(assembly.joint_names)}")
    for part in assembly.parts:
        cfg = part.config
        lines.append("")
        lines.append(f"{cfg.kind} {cfg.name}: {cfg.dof} joints, root {cfg.root_link}, tip {cfg.tip_link}")
        lines.append(f"  config {cfg.source}")
        lines.append(f"  URDF   {part.path}")
        header = f"  {'joint':<12}{'lower':>9}{'upper':>9}{'vel':>8}{'acc':>8}{'jerk':>8}{'effort':>8}{'home':>8}"
        lines.append(header + "   (rad, rad/s, rad/s^2, rad/s^3, N m)")
        for j, home in zip(cfg.joints, cfg.home_vector()):
            lines.append(
                f"  {j.name:<12}{j.lower:>9.3f}{j.upper:>9.3f}{j.velocity:>8.2f}{j.acceleration:>8.1f}"
                f"{j.jerk:>8.0f}{j.effort:>8.2f}{home:>8.3f}"
            )
    if assembly.mount:
        m = assembly.mount
        deg = ", ".join(f"{math.degrees(v):.1f}" for v in m.rpy)
        lines.append("")
        lines.append(
            f"mount {m.parent_link} -> {assembly.hand.config.root_link}: "
            f"xyz [{', '.join(f'{v:.4f}' for v in m.xyz)}] m, rpy [{deg}] deg"
        )
    return "\n".join(lines)


def cmd_robot_info(args) -> int:
    print(format_robot_info(assembly_of(args)))
    return 0


def cmd_robot_export(args) -> int:
    path = assembly_of(args).export(args.output, visuals=not args.no_visuals)
    print(f"wrote {path}")
    return 0


def cmd_robot_recover(args) -> int:
    from core.robots.config import load_robot_config
    from drivers.xarm7 import XArm7Driver, XArmDriverConfig

    if not args.yes:
        answer = input(f"Clear the errors of the xArm at {args.ip} and re-enable its motors? The arm may hold or move "
                       "to its last target. Type yes: ")
        if answer.strip().lower() != "yes":
            print("not recovered")
            return 1
    driver = XArm7Driver(load_robot_config(args.robot, "arm"), XArmDriverConfig(ip=args.ip))
    try:
        driver.connect()  # clear -> enable -> mode -> state, then the controller's safety settings
        print(f"xArm at {args.ip} recovered: mode {driver.api.mode}, state {driver.api.state}")
        return 0
    except Exception as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    finally:
        driver.close()


def cmd_twin(args) -> int:
    from core.objects import ObjectError
    from sim_twin.demo import run_twin_demo  # sapien/open3d: imported only when used

    if args.robot in ("none", ""):
        print("deploy: error: the twin needs an arm (--robot xarm7)", file=sys.stderr)
        return 2
    try:
        report = run_twin_demo(assembly_of(args), args.object, args.out, realtime=args.realtime)
    except ObjectError as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    print(report.summary())
    return 0


def add_commands(sub) -> None:
    """The `robot`, `twin` commands."""
    robot = sub.add_parser("robot", help="robot descriptions and configs")
    robot_sub = robot.add_subparsers(dest="robot_command", required=True)
    info = robot_sub.add_parser("info", help="print DoF, joints, limits and mount of an arm + hand")
    add_robot_args(info)
    info.set_defaults(func=cmd_robot_info)
    export = robot_sub.add_parser("export", help="write the composed URDF (for PlaCo, SAPIEN, viewers)")
    add_robot_args(export)
    export.add_argument("-o", "--output", type=Path, required=True)
    export.add_argument("--no-visuals", action="store_true", help="collision-only copy (SAPIEN without a renderer)")
    export.set_defaults(func=cmd_robot_export)
    recover = robot_sub.add_parser("recover", help="clear an xArm fault: clear -> enable -> mode -> state (asks first)")
    recover.add_argument("--robot", default="xarm7")
    recover.add_argument("--ip", required=True)
    recover.add_argument("--yes", action="store_true", help="do not ask")
    recover.set_defaults(func=cmd_robot_recover)

    twin = sub.add_parser("twin", help="build the digital twin, move the arm home and back, write a depth frame")
    add_robot_args(twin)
    twin.add_argument("--object", default="cylinder", help="cylinder, box, sphere, capsule, or an OBJ/STL/GLB path")
    twin.add_argument("--out", type=Path, default=Path("runs/twin"), help="where the depth PNGs go")
    twin.add_argument("--realtime", action="store_true", help="pace the simulation to the wall clock")
    twin.set_defaults(func=cmd_twin)
