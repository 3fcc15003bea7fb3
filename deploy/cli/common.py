"""What the CLI's command groups share: the default paths and the robot arguments."""

from __future__ import annotations

import argparse
from pathlib import Path

from core.robots.description import Assembly, load_assembly

REPO = Path(__file__).resolve().parents[2]

DEFAULT_DATASET = REPO / "data" / "grasps"
GRAPHS = REPO / "configs" / "graphs"
TWIN_GRAPH = GRAPHS / "twin_tro_grasp.yaml"
"""`deploy run --twin`: the hardware graphs' pipeline (perception, T(R,O), lift prediction, execution) on the twin."""


def add_robot_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="xarm7", help="arm name (configs/robots) or YAML path; 'none' for the hand alone")
    parser.add_argument("--hand", default="leap", help="hand name (configs/robots) or YAML path")


def assembly_of(args) -> Assembly:
    robot = None if args.robot in ("none", "") else args.robot
    return load_assembly(hand=args.hand, robot=robot)
