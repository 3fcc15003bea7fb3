"""The `deploy` command: one module per command group (robot, grasp, data, run, logs, hardware), each adding
its subcommands; this is the composition root, the one place that wires every layer together."""

from __future__ import annotations

import argparse
import sys

from core.config_loader import ConfigError
from core.robots.config import UnknownRobotError
from core.robots.description import DescriptionError
from deploy.cli import data, grasp, hardware, logs, robot, run


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="deploy", description="Dexterous grasping deployment stack (xArm7 + LEAP/Allegro).")
    sub = parser.add_subparsers(dest="command", required=True)
    for group in (robot, grasp, data, run, logs, hardware):
        group.add_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (UnknownRobotError, ConfigError, DescriptionError) as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
