"""`deploy` command line. Subcommands are thin: parse, call a library function, print."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from core.config_loader import ConfigError
from core.robots.config import UnknownRobotError
from core.robots.description import Assembly, DescriptionError, load_assembly
from planner.grasp_models import DEFAULT_CHECKPOINT


DEFAULT_DATASET = Path(__file__).resolve().parents[1] / "data" / "grasps"


def _add_robot_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="xarm7", help="arm name (configs/robots) or YAML path; 'none' for the hand alone")
    parser.add_argument("--hand", default="leap", help="hand name (configs/robots) or YAML path")


def _assembly(args) -> Assembly:
    robot = None if args.robot in ("none", "") else args.robot
    return load_assembly(hand=args.hand, robot=robot)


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
    print(format_robot_info(_assembly(args)))
    return 0


def cmd_robot_export(args) -> int:
    path = _assembly(args).export(args.output, visuals=not args.no_visuals)
    print(f"wrote {path}")
    return 0


def cmd_twin(args) -> int:
    from core.objects import ObjectError
    from sim_twin.demo import run_twin_demo  # sapien/open3d: imported only when used

    if args.robot in ("none", ""):
        print("deploy: error: the twin needs an arm (--robot xarm7)", file=sys.stderr)
        return 2
    try:
        report = run_twin_demo(_assembly(args), args.object, args.out, realtime=args.realtime)
    except ObjectError as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    print(report.summary())
    return 0


def cmd_eval_grasps(args) -> int:
    from core.config_loader import from_dict, load_yaml
    from core.objects import ObjectError
    from sim_twin.evaluate import GraspFileError, evaluate_grasps, format_summary, load_grasps, summarize, write_results
    from sim_twin.harness import HarnessConfig

    try:
        config = from_dict(HarnessConfig, load_yaml(args.config), args.config) if args.config else HarnessConfig()
        grasps = load_grasps(args.file, args.hand)
        results = evaluate_grasps(args.hand, grasps, config, workers=args.workers, progress=not args.quiet)
        lifts = None
        if args.lift:
            from tqdm import tqdm

            from core.object_set import named_object
            from planner.motion.lift_check import LiftCheck
            from sim_twin.grasp_world import TwinGraspWorlds

            assembly = load_assembly(args.hand, args.robot)
            check = LiftCheck(assembly, TwinGraspWorlds(assembly))
            lifts = [check(named_object(g.object), g.wrist_pose, g.joints)
                     for g in tqdm(grasps, desc="lift check", unit="grasp", disable=args.quiet)]
    except (GraspFileError, ObjectError, ValueError, DescriptionError, UnknownRobotError) as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    out = args.out or args.file.with_name(args.file.stem + "_results.json")
    write_results(out, grasps, results, lifts)
    print(format_summary(summarize(grasps, results, lifts)))
    print(f"wrote {out}")
    return 0


def _shard(text: str) -> tuple[int, int]:
    try:
        index, count = (int(v) for v in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected i/n (e.g. 0/2), got {text!r}") from None
    if not 0 <= index < count:
        raise argparse.ArgumentTypeError(f"shard {text}: need 0 <= i < n")
    return index, count


def cmd_data_generate(args) -> int:
    import torch

    from core.object_set import load_object_set
    from core.robots.hand_model import HandModel
    from planner.grasp_data.pipeline import generate
    from planner.grasp_data.synthesis import SynthesisConfig
    from sim_twin.evaluate import RefiningValidator

    if args.threads:
        torch.set_num_threads(args.threads)
    objects = load_object_set()
    try:
        ids = [r.id for token in args.objects.split(",")
               for r in (objects.recipes(token) if token in ("train", "val", "test", "all") else [objects.recipe(token)])]
    except KeyError as exc:
        print(f"deploy: error: {exc.args[0]}", file=sys.stderr)
        return 2
    config = SynthesisConfig(batch=args.batch, iterations=args.iterations, seed=args.seed)
    if args.ray is not None:
        from planner.grasp_data.ray_backend import generate_on_ray

        if args.shard != (0, 1):
            print("deploy: error: --ray schedules every object itself; drop --shard", file=sys.stderr)
            return 2
        try:
            reports = generate_on_ray(args.hand, ids, RefiningValidator, args.out, config, args.round,
                                      address=None if args.ray == "local" else args.ray, threads=args.threads or 1)
        except RuntimeError as exc:
            print(f"deploy: error: {exc}", file=sys.stderr)
            return 2
    else:
        hand = HandModel(load_assembly(args.hand))
        reports = generate(hand, args.hand, objects, ids, RefiningValidator(args.hand), args.out, config,
                           shard=args.shard, round_index=args.round)
    done = [r for r in reports if not r.skipped and not r.error]
    for r in reports:
        if r.error:
            print(f"{r.object_id}: failed: {r.error}", file=sys.stderr)
    grasps, candidates = sum(r.successes for r in done), sum(r.candidates for r in done)
    seconds = sum(r.seconds for r in done)
    print(f"{len(done)} objects generated, {len(reports) - len(done)} skipped (already done); "
          f"{grasps} grasps from {candidates} candidates ({grasps / max(candidates, 1):.0%} pass), "
          f"{grasps / max(seconds, 1e-9) * 3600:.0f} validated grasps/hour in this process")
    return 0


def cmd_data_info(args) -> int:
    from planner.grasp_data.dataset import DatasetError
    from planner.grasp_data.info import dataset_report

    try:
        text = dataset_report(args.path, args.hand, args.png)
    except (DatasetError, FileNotFoundError) as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    print(text)
    return 0


def cmd_train_grasp(args) -> int:
    from core.config_loader import from_dict, load_yaml
    from planner.grasp_models.train import TrainConfig, Trainer

    from sim_twin.evaluate import HarnessValidation

    try:
        config = from_dict(TrainConfig, load_yaml(args.config), args.config)
        validation = HarnessValidation(config.hands, config.validation_objects, config.validation_grasps)
        trainer = Trainer(config, validation if config.validate_every else None)
    except (ConfigError, FileNotFoundError, ValueError) as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    path = trainer.run()
    if trainer.rank == 0:
        print(f"trained {trainer.epoch} epochs ({trainer.step} steps); checkpoint {path}")
    return 0


def cmd_train_patches(args) -> int:
    from core.config_loader import from_dict, load_yaml
    from planner.grasp_models.pretrain_patches import PatchPretrainConfig, PatchPretrainer

    try:
        trainer = PatchPretrainer(from_dict(PatchPretrainConfig, load_yaml(args.config), args.config))
    except (ConfigError, FileNotFoundError, ValueError) as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    path = trainer.run()
    print(f"pretrained the patch VQ-VAE for {trainer.epoch} epochs; checkpoint {path}")
    return 0


GRASPABLE_EXTENT = (0.01, 0.40)
"""m: the largest extent of an object a dexterous hand can grasp (a 1 mm "object" gave grasps 94 mm off)."""


def cmd_grasp(args) -> int:
    import json

    import numpy as np

    from core.object_set import named_object
    from core.objects import ObjectError
    from core.pointcloud import farthest_point_indices, load_cloud
    from planner.grasp_data.loader import object_cloud
    from planner.grasp_models.inference import GraspGenerator, plot_grasps

    centroid = None
    try:
        from planner.grasp_models.refine import ABTTAConfig

        generator = GraspGenerator.from_checkpoint(args.checkpoint, refine=None if args.no_refine else ABTTAConfig())
        points = generator.model.config.points
        if args.cloud is not None:  # the object frame: the cloud's own axes, origin at its centroid
            raw = load_cloud(args.cloud)
            centroid = raw.mean(0)
            cloud = (raw - centroid)[farthest_point_indices(raw, points)] if len(raw) > points else raw - centroid
        else:
            cloud = object_cloud(named_object(args.object), points, np.random.default_rng(args.seed), args.partial)
        extent = float(np.ptp(cloud, axis=0).max())
        if not GRASPABLE_EXTENT[0] <= extent <= GRASPABLE_EXTENT[1]:
            raise ValueError(f"the object is {extent * 100:.1f} cm across: a hand grasps objects of "
                             f"{GRASPABLE_EXTENT[0] * 100:.0f}-{GRASPABLE_EXTENT[1] * 100:.0f} cm (is it in metres?)")
        condition = None
        if args.condition:
            data = json.loads(args.condition.read_text())
            condition = np.asarray([data["link_poses"][n] for n in generator.hands[args.hand].link_names], dtype=float)
        grasps = generator.generate(cloud, args.hand, args.n, seed=args.seed, condition=condition)
    except (FileNotFoundError, ObjectError, ValueError, KeyError, RuntimeError) as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    name = args.object if args.cloud is None else args.cloud.stem
    record = grasps.to_grasp_file(name)
    if centroid is not None:
        record["cloud"] = {"file": str(args.cloud), "centroid": centroid.tolist(),
                           "frame": "the cloud file's axes, origin at this centroid (m)"}
    (args.out / "grasps.json").write_text(json.dumps(record, indent=1))
    np.savez_compressed(args.out / "grasps.npz", wrist_pose=grasps.wrist_pose, joints=grasps.joints,
                        link_poses=grasps.link_poses, ik_error=grasps.ik_error, object_points=cloud)
    png = plot_grasps(args.out / "grasps.png", cloud, grasps, generator.hands[args.hand])
    print(f"{args.n} {args.hand} grasps for {name} in {grasps.seconds:.2f} s (including IK"
          f"{'' if args.no_refine else ' and AB-TTA'}); "
          f"IK residual median {np.median(grasps.ik_error) * 1e3:.2f} mm, max {grasps.ik_error.max() * 1e3:.2f} mm")
    print(f"wrote {args.out / 'grasps.json'} (deploy eval grasps reads it), grasps.npz, {png}")
    return 0


def _default_log_path() -> Path:
    import time

    return Path("runs/logs") / time.strftime("run_%Y%m%d_%H%M%S.mcap")


GRAPHS = Path(__file__).resolve().parents[1] / "configs" / "graphs"
TWIN_GRAPH = GRAPHS / "twin_scripted_grasp.yaml"


def cmd_run(args) -> int:
    import logging
    import tempfile
    from dataclasses import replace

    from deploy.graph import DRY_RUN_PREFIX, dry_run, load_graph, node_class, validate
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
            if args.dry_run:
                graph = dry_run(graph)
                print(f"dry run: joint commands go to {DRY_RUN_PREFIX}/..., no driver receives them")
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
            launcher = ProcessLauncher(graph, args.host, insecure=args.insecure)
        except (ConfigError, ValueError, ImportError, DescriptionError, UnknownRobotError, BusError) as exc:
            print(f"deploy: error: {exc}", file=sys.stderr)
            return 2
        result = launcher.run(args.duration)
    print(f"graph {graph.name} stopped: {result.reason}")
    if args.dry_run:  # nothing moved, so no verdict: the run is good when the graph ran
        return 0 if result.ok else 1
    return _verdict(graph, result)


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


def _verdict(graph, result) -> int:
    """A graph with a motion node succeeds when it lifted and held the object: one line says so."""
    if not any(s.cls == "planner.nodes.MotionNode" for s in graph.nodes.values()):
        return 0 if result.ok else 1
    verdict = next((e for e in result.events if e.event == "verdict"), None)
    if verdict is None:
        print(f"verdict: none - the run ended ({result.reason}) before the motion node decided")
        return 1
    print(f"verdict: {verdict.message}")
    return 0 if result.ok and verdict.message.startswith("lifted:") else 1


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


def cmd_calibrate_camera(args) -> int:
    import cv2
    import numpy as np
    import yaml

    from core.messages import CameraIntrinsics
    from core.poses import pose_from_xyz_rpy
    from perception.calibration import CalibrationError, CharucoBoardSpec, camera_extrinsics

    spec = CharucoBoardSpec(args.squares[0], args.squares[1], args.square, args.marker, args.dictionary)
    board = pose_from_xyz_rpy(args.board_pose[:3], args.board_pose[3:])
    try:
        if args.images is not None:
            files = sorted(p for p in args.images.iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
            if not files:
                raise CalibrationError(f"no PNG/JPEG images in {args.images}")
            images = [cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB) for f in files]
            if args.intrinsics is None:
                raise CalibrationError("--images needs --intrinsics FX FY CX CY (the camera's, at the images' size)")
            h, w = images[0].shape[:2]
            intrinsics = CameraIntrinsics(w, h, *args.intrinsics)
        else:
            from perception.realsense import RealSenseCamera, RealSenseConfig

            camera = RealSenseCamera(RealSenseConfig(serial=args.serial))
            camera.connect()
            try:
                frames = [camera.read_frame() for _ in range(args.live)]
            finally:
                camera.close()
            images, intrinsics = [f.color for f in frames], frames[0].intrinsics
        result = camera_extrinsics(images, intrinsics, board, spec)
    except Exception as exc:  # no images, no board found, no camera: a message, not a traceback
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    xyz, rpy = result.xyz_rpy()
    print(f"base <- camera from {result.images} image(s): xyz {np.round(xyz, 4).tolist()} m, "
          f"rpy {np.round(rpy, 4).tolist()} rad; reprojection {result.reprojection_px:.2f} px RMS, "
          f"spread {result.spread_mm:.1f} mm")
    args.out.write_text(yaml.safe_dump({"extrinsic_xyz": [round(v, 5) for v in xyz],
                                        "extrinsic_rpy": [round(v, 5) for v in rpy],
                                        "reprojection_px": round(result.reprojection_px, 3),
                                        "images": result.images}, sort_keys=False))
    print(f"wrote {args.out}: put extrinsic_xyz and extrinsic_rpy into the camera node's params")
    return 0


def cmd_estop(args) -> int:
    import time

    from core.messages import SafeStop, Status
    from deploy.codec import codec_for
    from deploy.graph import SAFE_STOP_TOPIC, STATUS_TOPIC, load_graph
    from deploy.launcher import ESTOP_ACK
    from deploy.transport import PRIVATE, BusError, ZenohBus, resolve_endpoint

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
    except BusError as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2
    try:
        bus = ZenohBus(graph.name, "client", [], endpoints)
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


def _check_allegro(args) -> int:
    from core.robots.config import load_robot_config
    from drivers.allegro_hand import AllegroDriverConfig, AllegroHandDriver

    config = AllegroDriverConfig(interface=args.interface, channel=args.channel)
    try:
        report = AllegroHandDriver(load_robot_config("allegro", "hand"), config).probe()
    except Exception as exc:  # no interface, nobody answering: say so, switch nothing on
        print(f"deploy: error: {args.interface}:{args.channel}: {exc}", file=sys.stderr)
        return 2
    side = "left" if report["left"] else "right"
    print(f"Allegro ({side}) on {report['bus']}: hardware {report['hardware']}, firmware {report['firmware']}, "
          f"palm {report['palm_temperature']} C, motors {'on' if report['motor_on'] else 'off'}, "
          f"faults {', '.join(report['faults']) or 'none'}")
    for finger, f in report["fingers"].items():
        joints = "  ".join(f"{n} {v:+.3f}" for n, v in f["joints"].items())
        temps = "/".join(map(str, f["temperatures_c"])) if f["temperatures_c"] else "?"
        print(f"  finger {finger}: {'answers' if f['answers'] else 'SILENT'}  {joints}  temperatures {temps} C")
    print("nothing was switched on")
    silent = [k for k, f in report["fingers"].items() if not f["answers"]]
    return 1 if silent or report["faults"] else 0


def cmd_drivers_check(args) -> int:
    from core.robots.config import load_robot_config

    if args.arm is not None:
        from drivers.xarm7 import XArm7Driver, XArmDriverConfig

        if args.ip is None:
            print("deploy: error: --arm needs --ip", file=sys.stderr)
            return 2
        try:
            report = XArm7Driver(load_robot_config(args.arm, "arm"), XArmDriverConfig(ip=args.ip)).probe()
        except Exception as exc:
            print(f"deploy: error: {args.ip}: {exc}", file=sys.stderr)
            return 2
        print(f"xArm at {report['ip']}: firmware {report['version']}, mode {report['mode']}, state {report['state']}, "
              f"error {report['error'] or 'none'}, warning {report['warning'] or 'none'}; nothing was written")
        print("  " + "  ".join(f"{n} {v:+.3f}" for n, v in report["joints"].items()))
        return 0 if not report["error"] else 1
    if args.hand == "allegro":
        return _check_allegro(args)
    if args.hand != "leap":
        print(f"deploy: error: no hardware driver for hand {args.hand!r} (leap, allegro)", file=sys.stderr)
        return 2
    from drivers.leap_hand import LATENCY_ADVICE, LeapDriverConfig, LeapHandDriver

    try:
        report = LeapHandDriver(load_robot_config(args.hand, "hand"), LeapDriverConfig(port=args.port)).probe()
    except Exception as exc:  # a missing port, a bus that does not answer: say so, move nothing
        print(f"deploy: error: {args.port}: {exc}", file=sys.stderr)
        return 2
    motors = report["motors"]
    print(f"{'joint':>5} {'id':>3} {'answers':>7} {'model':>6} {'mode':>4} {'torque':>6} {'joint rad':>9} "
          f"{'current mA':>10}  errors")
    for name, m in motors.items():
        print(f"{name:>5} {m['id']:>3} {str(m['answers']):>7} {m['model']:>6} {m['operating_mode']:>4} "
              f"{'on' if m['torque'] else 'off':>6} {m['joint_rad']:>9.3f} {m['current_ma']:>10.0f}  "
              f"{', '.join(m['hardware_errors']) or '-'}")
    answering = sum(m["answers"] for m in motors.values())
    torque = "torque on" if any(m["torque"] for m in motors.values()) else "torque off"
    print(f"{report['port']}: {answering}/{len(motors)} motors answer, {torque}; nothing was written")
    latency = report["latency_timer_ms"]
    if latency is not None and latency > 1:
        print(LATENCY_ADVICE.format(ms=latency))
    return 0 if answering == len(motors) else 1


def build_parser() -> argparse.ArgumentParser:
    from drivers.allegro_hand import AllegroDriverConfig
    from drivers.leap_hand import LeapDriverConfig

    parser = argparse.ArgumentParser(prog="deploy", description="Dexterous grasping deployment stack (xArm7 + LEAP/Allegro).")
    sub = parser.add_subparsers(dest="command", required=True)

    robot = sub.add_parser("robot", help="robot descriptions and configs")
    robot_sub = robot.add_subparsers(dest="robot_command", required=True)
    info = robot_sub.add_parser("info", help="print DoF, joints, limits and mount of an arm + hand")
    _add_robot_args(info)
    info.set_defaults(func=cmd_robot_info)
    export = robot_sub.add_parser("export", help="write the composed URDF (for PlaCo, SAPIEN, viewers)")
    _add_robot_args(export)
    export.add_argument("-o", "--output", type=Path, required=True)
    export.add_argument("--no-visuals", action="store_true", help="collision-only copy (SAPIEN without a renderer)")
    export.set_defaults(func=cmd_robot_export)
    recover = robot_sub.add_parser("recover", help="clear an xArm fault: clear -> enable -> mode -> state (asks first)")
    recover.add_argument("--robot", default="xarm7")
    recover.add_argument("--ip", required=True)
    recover.add_argument("--yes", action="store_true", help="do not ask")
    recover.set_defaults(func=cmd_robot_recover)

    twin = sub.add_parser("twin", help="build the digital twin, move the arm home and back, write a depth frame")
    _add_robot_args(twin)
    twin.add_argument("--object", default="cylinder", help="cylinder, box, sphere, capsule, or an OBJ/STL/GLB path")
    twin.add_argument("--out", type=Path, default=Path("runs/twin"), help="where the depth PNGs go")
    twin.add_argument("--realtime", action="store_true", help="pace the simulation to the wall clock")
    twin.set_defaults(func=cmd_twin)

    evaluate = sub.add_parser("eval", help="evaluate grasps in simulation")
    eval_sub = evaluate.add_subparsers(dest="eval_command", required=True)
    grasps = eval_sub.add_parser("grasps", help="success harness (T(R,O)/D(R,O) protocol) over a grasp file")
    grasps.add_argument("file", type=Path, help="JSON grasp file (see sim_twin/evaluate.py)")
    grasps.add_argument("--hand", default="leap")
    grasps.add_argument("--out", type=Path, help="results JSON (default: FILE_results.json)")
    grasps.add_argument("--workers", type=int, default=max(1, (os.cpu_count() or 1)), help="processes (one per core)")
    grasps.add_argument("--config", type=Path, help="YAML overriding HarnessConfig fields")
    grasps.add_argument("--quiet", action="store_true", help="no progress bar")
    grasps.add_argument("--lift", action="store_true", help="also the lift check: the object on the table under "
                        "gravity, the grasp run by the pipeline's executor on the arm (planner/motion/lift_check.py)")
    grasps.add_argument("--robot", default="xarm7", help="the arm the lift check plans with")
    grasps.set_defaults(func=cmd_eval_grasps)

    data = sub.add_parser("data", help="grasp dataset generation and inspection")
    data_sub = data.add_subparsers(dest="data_command", required=True)
    gen = data_sub.add_parser("generate", help="optimise, validate in the twin, write shards (resumable)")
    gen.add_argument("--hand", default="leap")
    gen.add_argument("--objects", default="train", help="comma-separated splits (train, val, test, all) and/or object ids")
    gen.add_argument("--out", type=Path, default=DEFAULT_DATASET)
    gen.add_argument("--shard", type=_shard, default=(0, 1), help="i/n: this process takes objects i, i+n, ...")
    gen.add_argument("--batch", type=int, default=64, help="optimiser candidates per object and round")
    gen.add_argument("--iterations", type=int, default=300)
    gen.add_argument("--round", type=int, default=0, help="generation round: more grasps per object, another seed")
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("--threads", type=int, default=0, help="torch threads (1 when running one process per core)")
    gen.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                     help="one Ray task per object across a cluster (ADDRESS: 'auto', 'ray://head:10001'; "
                          "alone: a local Ray); needs `pip install ray`")
    gen.set_defaults(func=cmd_data_generate)
    info = data_sub.add_parser("info", help="grasps per hand, split and object, pass rates, metrics, histogram PNG")
    info.add_argument("path", type=Path, nargs="?", default=DEFAULT_DATASET)
    info.add_argument("--hand", default=None, help="one hand (default: every hand in the dataset)")
    info.add_argument("--png", type=Path, default=None, help="histogram PNG (default: PATH/<hand>_metrics.png)")
    info.set_defaults(func=cmd_data_info)

    train = sub.add_parser("train", help="train models")
    train_sub = train.add_subparsers(dest="train_command", required=True)
    tro = train_sub.add_parser("grasp", help="train the T(R,O) grasp model (resumes from OUT if present)")
    tro.add_argument("--config", type=Path, required=True, help="YAML of TrainConfig fields (configs/models/*.yaml)")
    tro.set_defaults(func=cmd_train_grasp)
    patches = train_sub.add_parser("patches", help="pretrain the patch VQ-VAE (T(R,O)'s frozen object tokens; resumes)")
    patches.add_argument("--config", type=Path, required=True, help="YAML of PatchPretrainConfig fields")
    patches.set_defaults(func=cmd_train_patches)

    grasp = sub.add_parser("grasp", help="generate grasps for an object with the T(R,O) model")
    grasp.add_argument("--hand", default="leap")
    source = grasp.add_mutually_exclusive_group(required=True)
    source.add_argument("--object", help="a named or procedural object id, or a mesh file (repaired if broken)")
    source.add_argument("--cloud", type=Path, help="the object's point cloud instead (PLY, PCD, XYZ or NPY (N, 3); m)")
    grasp.add_argument("--partial", action="store_true", help="condition on one camera's view of the object")
    grasp.add_argument("--condition", type=Path, help='JSON {"link_poses": {link: 4x4}}: initial hand status')
    grasp.add_argument("-n", type=int, default=16, help="grasps to generate")
    grasp.add_argument("--seed", type=int, default=0)
    grasp.add_argument("--no-refine", action="store_true", help="the model's grasps without AB-TTA refinement")
    grasp.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    grasp.add_argument("--out", type=Path, default=Path("runs/grasp"))
    grasp.set_defaults(func=cmd_grasp)

    run = sub.add_parser("run", help="launch a node graph (one OS process per node group), recorded to MCAP")
    run.add_argument("--graph", type=Path, help="graph YAML (configs/graphs/); default with --twin: the twin graph")
    run.add_argument("--twin", action="store_true", help="the SAPIEN digital twin instead of the hardware")
    run.add_argument("--robot", default=None, help="the graph's arm, for every node (default: the graph's own)")
    run.add_argument("--hand", default=None, help="the graph's hand, for every node (default: the graph's own)")
    run.add_argument("--log", type=Path, help="MCAP path (default: runs/logs/run_<time>.mcap)")
    run.add_argument("--no-log", action="store_true", help="do not record")
    run.add_argument("--no-preflight", action="store_true", help="start a hardware graph without checking its devices")
    run.add_argument("--live", type=int, nargs="?", const=8765, default=None, metavar="PORT",
                     help="serve the running graph to Foxglove over WebSocket on 127.0.0.1 (default port 8765)")
    run.add_argument("--dry-run", action="store_true",
                     help="everything runs and the drivers connect and report, but no joint command reaches them "
                          "(they are logged under /dry_run)")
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

    estop = sub.add_parser("estop", help="safe-stop a running graph: every driver holds, then disables")
    estop.add_argument("--graph", type=Path, default=GRAPHS / "grasp_xarm7_leap.yaml")
    estop.add_argument("--host", default="local")
    estop.add_argument("--reason", default="e-stop from the command line")
    estop.set_defaults(func=cmd_estop)

    calibrate = sub.add_parser("calibrate", help="calibration")
    calibrate_sub = calibrate.add_subparsers(dest="calibrate_command", required=True)
    cam = calibrate_sub.add_parser("camera", help="camera extrinsics from a ChArUco board of known pose")
    source = cam.add_mutually_exclusive_group(required=True)
    source.add_argument("--images", type=Path, help="folder of colour images of the board")
    source.add_argument("--live", type=int, help="grab this many frames from the RealSense")
    cam.add_argument("--serial", default="", help="RealSense serial (--live)")
    cam.add_argument("--intrinsics", type=float, nargs=4, metavar=("FX", "FY", "CX", "CY"), help="with --images")
    cam.add_argument("--board-pose", type=float, nargs=6, required=True, metavar=("X", "Y", "Z", "R", "P", "YAW"),
                     help="the board frame (OpenCV's: top-left corner, x along the rows, y down the page) in base, m/rad")
    cam.add_argument("--squares", type=int, nargs=2, default=[7, 5], metavar=("X", "Y"))
    cam.add_argument("--square", type=float, default=0.04, help="square side, m")
    cam.add_argument("--marker", type=float, default=0.03, help="marker side, m")
    cam.add_argument("--dictionary", default="DICT_5X5_100")
    cam.add_argument("--out", type=Path, default=Path("camera_extrinsic.yaml"))
    cam.set_defaults(func=cmd_calibrate_camera)

    drivers = sub.add_parser("drivers", help="hardware drivers")
    drivers_sub = drivers.add_subparsers(dest="drivers_command", required=True)
    check = drivers_sub.add_parser("check", help="connect, print the device state, move nothing")
    check.add_argument("--hand", default="leap")
    check.add_argument("--port", default=LeapDriverConfig.port, help="the LEAP hand's USB serial port")
    check.add_argument("--interface", default=AllegroDriverConfig.interface, help="the Allegro hand's python-can interface")
    check.add_argument("--channel", default=AllegroDriverConfig.channel, help="the Allegro hand's CAN channel")
    check.add_argument("--arm", default=None, help="check the arm instead (xarm7)")
    check.add_argument("--ip", default=None, help="the arm controller's address")
    check.set_defaults(func=cmd_drivers_check)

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
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (UnknownRobotError, ConfigError, DescriptionError) as exc:
        print(f"deploy: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
