"""Preflight: before a hardware graph starts, every device and dependency its nodes need is checked, one line
each - present, missing, or present with advice - with the fix, so a lab's first hour is a table, not a
traceback. `deploy run` refuses to start a graph that fails it; `deploy doctor` runs it alone. Nothing moves:
the devices are opened and read only (the `deploy drivers check` probes, which are its per-device parts).

Devices are found from the graph's driver and camera nodes and their parameters; other nodes need nothing.
The probes use the real client libraries; tests point them at the protocol-level fakes.
"""

from __future__ import annotations

import grp
import importlib
import os
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

HARDWARE_EXTRA = 'pip install -e ".[hardware]"'
XARM_PORT = 502
"""The xArm controller's command port (TCP): the SDK's first connection."""


@dataclass(frozen=True)
class Check:
    item: str
    status: Literal["ok", "warn", "fail"]
    detail: str
    fix: str = ""


def _importable(module: str) -> bool:
    import contextlib
    import io

    try:
        with contextlib.redirect_stdout(io.StringIO()):  # the xArm SDK prints its version on import
            importlib.import_module(module)
        return True
    except ImportError:
        return False


def check_xarm(node: str, ip: str, robot: str = "xarm7", port: int = XARM_PORT, api_factory: Callable | None = None,
               timeout_s: float = 1.0, probe_timeout_s: float = 3.0) -> list[Check]:
    """The controller answers on its command port, then (the SDK's probe) reads its state and error code."""
    item = f"{node}: xArm at {ip}"
    if not _importable("xarm"):
        return [Check(item, "fail", "the xArm SDK (xarm-python-sdk) is not installed", "pip install -e .")]
    try:
        socket.create_connection((ip, port), timeout_s).close()
    except OSError as exc:
        return [Check(item, "fail", f"does not answer on TCP {port} ({exc.strerror or exc})",
                      "check the Ethernet cable, that the control box is on, and the controller's IP (this PC "
                      "needs an address in its subnet, e.g. 192.168.1.x); or set the arm node's ip")]
    from core.robots.config import load_robot_config
    from drivers.xarm7 import XArm7Driver, XArmDriverConfig

    extra = {} if api_factory is None else {"api_factory": api_factory}
    driver = XArm7Driver(load_robot_config(robot, "arm"), XArmDriverConfig(ip=ip), **extra)
    outcome: dict = {}

    def probe() -> None:
        try:
            outcome["report"] = driver.probe()
        except Exception as exc:  # a controller that accepts TCP but not the SDK: say what it said
            outcome["error"] = exc

    # the SDK retries for about 13 s against something that accepts the connection but does not answer
    worker = threading.Thread(target=probe, daemon=True, name="xarm-probe")
    worker.start()
    worker.join(probe_timeout_s)
    if "report" not in outcome:
        why = outcome.get("error", f"no answer within {probe_timeout_s:.0f} s")
        return [Check(item, "fail", f"accepts TCP {port} but does not answer as an xArm controller: {why}",
                      "check that this IP is the control box (not another device), and power-cycle it")]
    report = outcome["report"]
    state = f"firmware {report['version']}, mode {report['mode']}, state {report['state']}"
    if report["error"]:
        return [Check(item, "fail", f"{state}, error {report['error']}",
                      f"clear it: deploy robot recover --ip {ip} (after removing the cause)")]
    if report["warning"]:
        return [Check(item, "warn", f"{state}, warning {report['warning']}", "")]
    return [Check(item, "ok", state)]


def check_serial(node: str, port: str, device: str) -> list[Check]:
    """The port exists, this user may open it, and its latency timer suits a 100 Hz loop."""
    from drivers.leap_hand import LATENCY_ADVICE, latency_timer_ms

    item = f"{node}: {device} serial port {port}"
    path = Path(port)
    if not path.exists():
        found = sorted(str(p) for p in Path("/dev/serial/by-id").glob("*")) if Path("/dev/serial/by-id").is_dir() else []
        return [Check(item, "fail", "no such device" + (f" (serial devices: {', '.join(found)})" if found else ""),
                      f"plug the {device}'s USB adapter in, or set the node's port (ls /dev/serial/by-id/)")]
    if not os.access(port, os.R_OK | os.W_OK):
        group = grp.getgrgid(path.stat().st_gid).gr_name
        return [Check(item, "fail", f"no read/write permission (owned by group {group})",
                      f"sudo usermod -aG {group} $USER, then log out and in (or the udev rule in docs/bringup.md)")]
    checks = [Check(item, "ok", "present, readable and writable")]
    latency = latency_timer_ms(port)
    if latency is not None and latency > 1:
        checks.append(Check(f"{node}: {port} latency timer", "warn", f"{latency} ms", LATENCY_ADVICE.format(ms=latency)))
    return checks


def check_leap(node: str, port: str, hand: str = "leap") -> list[Check]:
    checks = check_serial(node, port, "LEAP hand")
    if any(c.status == "fail" for c in checks):
        return checks
    from core.robots.config import load_robot_config
    from drivers.leap_hand import LeapDriverConfig, LeapHandDriver

    item = f"{node}: LEAP hand motors on {port}"
    try:
        report = LeapHandDriver(load_robot_config(hand, "hand"), LeapDriverConfig(port=port)).probe()
    except Exception as exc:
        return checks + [Check(item, "fail", str(exc), "check the hand's 5 V supply and the U2D2 cable")]
    motors = report["motors"]
    silent = [n for n, m in motors.items() if not m["answers"]]
    errors = {n: m["hardware_errors"] for n, m in motors.items() if m["hardware_errors"]}
    if silent:
        return checks + [Check(item, "fail", f"{len(motors) - len(silent)}/{len(motors)} answer (silent: joints "
                                             f"{', '.join(silent)})", "check the hand's power and the daisy chain; "
                                             f"deploy drivers check --hand leap --port {port} lists each motor")]
    if errors:
        return checks + [Check(item, "fail", f"hardware errors {errors}", "power-cycle the hand (the errors latch)")]
    return checks + [Check(item, "ok", f"{len(motors)}/{len(motors)} motors answer")]


def check_allegro(node: str, interface: str, channel: str, hand: str = "allegro") -> list[Check]:
    item = f"{node}: Allegro hand on {interface}:{channel}"
    if interface == "socketcan":
        link = Path("/sys/class/net") / channel
        if not link.exists():
            return [Check(item, "fail", f"no CAN interface {channel}",
                          "plug the CAN adapter in (PEAK PCAN-USB: the peak_usb driver), or set the node's channel")]
        state = (link / "operstate").read_text().strip() if (link / "operstate").exists() else "unknown"
        if state == "down":
            return [Check(item, "fail", f"{channel} is down",
                          f"sudo ip link set {channel} up type can bitrate 1000000")]
    from core.robots.config import load_robot_config
    from drivers.allegro_hand import AllegroDriverConfig, AllegroHandDriver

    try:
        report = AllegroHandDriver(load_robot_config(hand, "hand"),
                                   AllegroDriverConfig(interface=interface, channel=channel)).probe()
    except Exception as exc:
        return [Check(item, "fail", str(exc), "check the hand's power supply and the CAN cable and terminator")]
    silent = [str(f) for f, r in report["fingers"].items() if not r["answers"]]
    if silent or report["faults"]:
        return [Check(item, "fail", f"silent fingers {silent}, faults {report['faults']}", "power-cycle the hand")]
    return [Check(item, "ok", f"firmware {report['firmware']}, 4 fingers answer")]


def check_realsense(node: str, serial: str = "", rs=None) -> list[Check]:
    item = f"{node}: RealSense camera{f' {serial}' if serial else ''}"
    if rs is None:
        try:
            import pyrealsense2 as rs
        except ImportError:
            return [Check(item, "fail", "pyrealsense2 is not installed", HARDWARE_EXTRA)]
    devices = list(rs.context().query_devices())
    serials = [d.get_info(rs.camera_info.serial_number) for d in devices]
    if not devices:
        return [Check(item, "fail", "no camera found", "plug the camera into a USB 3 port (blue), directly or via a "
                                                       "powered hub; check `rs-enumerate-devices`")]
    if serial and serial not in serials:
        return [Check(item, "fail", f"not found (cameras: {', '.join(serials)})", "set the camera node's serial")]
    device = devices[serials.index(serial)] if serial else devices[0]
    usb = ""
    if hasattr(rs.camera_info, "usb_type_descriptor"):
        usb = str(device.get_info(rs.camera_info.usb_type_descriptor))
    if usb.startswith("2"):
        return [Check(item, "warn", f"on USB {usb}", "USB 2 limits depth to low rates: use a USB 3 port and cable")]
    return [Check(item, "ok", f"serial {serials[devices.index(device)]}" + (f", USB {usb}" if usb else ""))]


def check_grasp_model(node: str, model: str, checkpoint: str, hand: str) -> list[Check]:
    """The weights a grasp node will load: there, readable, trained for the hand, and - for the shipped file -
    the weights its model card (and the benchmarks) describe."""
    import re

    from deploy.provenance import file_sha256
    from planner.grasp_models import SHIPPED_CHECKPOINTS, model_checkpoint
    from planner.grasp_models.weights import checkpoint_metadata

    item = f"{node}: {model} weights for {hand}"
    try:
        path = model_checkpoint(model, checkpoint, hand)
    except ValueError as exc:  # no such model, or none shipped for this hand
        return [Check(item, "fail", str(exc), "train one (deploy train) and set the grasp node's params.checkpoint")]
    try:
        meta = checkpoint_metadata(path)
    except FileNotFoundError as exc:
        return [Check(item, "fail", str(exc), "restore the shipped file (git checkout -- <path>) or set the grasp "
                                              "node's params.checkpoint to weights you trained")]
    except ValueError as exc:
        return [Check(item, "fail", str(exc), "the file is damaged: restore it or retrain")]
    hands = meta.get("hands", [meta.get("hand")])
    if hand not in hands:
        return [Check(item, "fail", f"{path.name} is trained for {hands}, not {hand}",
                      "set the grasp node's params.checkpoint to weights trained for this hand")]
    digest = file_sha256(path)
    card = path.with_suffix(".md")
    if path.resolve() in {p.resolve() for p in SHIPPED_CHECKPOINTS.get(model, {}).values()} and card.is_file():
        quoted = re.search(r"sha256: `([0-9a-f]{64})`", card.read_text())
        if quoted is None or quoted.group(1) != digest:
            return [Check(item, "warn", f"{path.name} sha256 {digest[:16]}... is not the weights {card.name} "
                                        "describes", "restore the shipped file (git checkout -- <path>)")]
        return [Check(item, "ok", f"{path.name}, sha256 {digest[:16]}... (as its model card)")]
    return [Check(item, "ok", f"{path}, sha256 {digest[:16]}... (not a shipped file: no benchmark describes it)")]


def graph_checks(graph, rs=None, xarm_api_factory: Callable | None = None, xarm_port: int = XARM_PORT) -> list[Check]:
    """The checks of every device a graph's nodes open and of the grasp model's weights (`rs`,
    `xarm_api_factory`, `xarm_port`: where tests put the fakes)."""
    from deploy.graph import node_class

    checks = []
    for name, spec in graph.nodes.items():
        if spec.cls not in DEVICE_NODES + (GRASP_MODEL_NODE,):
            continue
        cls = node_class(spec.cls)
        p = cls.make_params(graph.node_params(name, cls), graph.name, f"nodes.{name}.params")  # the node's defaults
        if spec.cls == GRASP_MODEL_NODE:
            checks += check_grasp_model(name, p.model, p.checkpoint, p.hand)
        elif spec.cls == "drivers.nodes.XArmNode":
            checks += check_xarm(name, p.driver.ip, p.robot, xarm_port, xarm_api_factory)
        elif spec.cls == "drivers.nodes.LeapHandNode":
            checks += check_leap(name, p.driver.port, p.hand)
        elif spec.cls == "drivers.nodes.AllegroHandNode":
            checks += check_allegro(name, p.driver.interface, p.driver.channel, p.hand)
        else:
            checks += check_realsense(name, p.serial, rs)
    return checks


DEVICE_NODES = ("drivers.nodes.XArmNode", "drivers.nodes.LeapHandNode", "drivers.nodes.AllegroHandNode",
                "perception.nodes.RealSenseNode")
"""The node classes that open a device, and so have preflight checks."""
GRASP_MODEL_NODE = "planner.nodes.grasping.GraspModelNode"
"""Checked too in a graph that needs hardware: the weights it loads."""


def needs_hardware(graph) -> bool:
    return any(spec.cls in DEVICE_NODES for spec in graph.nodes.values())


def format_checks(checks: list[Check]) -> str:
    marks = {"ok": "ok  ", "warn": "warn", "fail": "FAIL"}
    width = max((len(c.item) for c in checks), default=0)
    lines = []
    for c in checks:
        lines.append(f"[{marks[c.status]}] {c.item:<{width}}  {c.detail}")
        if c.fix:
            lines.append(f"       {'':<{width}}  fix: {c.fix}")
    failed = sum(c.status == "fail" for c in checks)
    lines.append(f"preflight: {len(checks) - failed} of {len(checks)} passed" + (f", {failed} failed" if failed else ""))
    return "\n".join(lines)
