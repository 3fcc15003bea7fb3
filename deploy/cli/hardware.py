"""deploy CLI: hardware: camera calibration, driver checks."""

from __future__ import annotations

import sys
from pathlib import Path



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


def add_commands(sub) -> None:
    """The `calibrate`, `drivers` commands."""
    from drivers.allegro_hand import AllegroDriverConfig
    from drivers.leap_hand import LeapDriverConfig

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
