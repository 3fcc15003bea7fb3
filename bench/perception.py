"""Perception benchmarks on twin sequences with known ground truth: a static
object and the two T(R,O) motion scripts (5 cm/s constant velocity; random
1.25 cm / 30 deg jumps every 0.25 s), each through depth rendering (D435-like
noise), segmentation and tracking, for both registration back-ends, and for
the default one with the prior on the directions a view leaves free
(`TrackerConfig.degenerate_ratio`, as the conveyor graph runs it; a cylinder's
spin about its axis).
Reports median / p95 translation and rotation error of the tracked pose, its
surface error ADD-S (the mean distance from each point of the object's surface
posed by the truth to the nearest point of it posed by the tracker: blind to the
object's symmetries - a 5 x 5 x 10 cm box turned 90 deg about its long axis is
the same box - where the rotation error is not), the lost-track rate, and the
latency per frame (depth image in, pose out) at 640x480 and 320x240. Tracking
under the random jumps is chaotic - which of a box's symmetric poses the fit and
the fused model settle in turns on the last bits of a fit - so that sequence
runs with several seeds (`--jump-seeds`), its frames pooled.

    python bench/perception.py [--objects box,cylinder] [--jump-seeds 0,1,2,3] [--out bench/results/perception.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

# run as a script, this file's folder comes first on sys.path and its name would hide the perception package
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
# as the graphs run the perception node (configs/graphs: env OMP_NUM_THREADS=1); set before open3d loads
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from core.object_set import named_object  # noqa: E402
from core.objects import surface_points  # noqa: E402
from core.robots.description import load_assembly  # noqa: E402
from deploy.provenance import provenance  # noqa: E402
from perception.cloud import SegmentationConfig, segment_object  # noqa: E402
from perception.self_filter import RobotSelfFilter  # noqa: E402
from perception.tracking import ObjectTracker, TrackerConfig  # noqa: E402
from sim_twin.camera import TwinCamera, TwinCameraConfig  # noqa: E402
from sim_twin.depth_camera import D435_640x480, DepthNoise  # noqa: E402
from sim_twin.object_motion import ConstantVelocity, RandomPerturbation  # noqa: E402
from sim_twin.scene import TwinScene  # noqa: E402

FPS = 30.0


def truth_sequence(kind: str, start: np.ndarray, seconds: float = 7.5, seed: int = 0) -> list[np.ndarray]:
    """Object pose at every camera frame."""
    frames = int(seconds * FPS)
    if kind == "static":
        return [start.copy() for _ in range(frames)]
    if kind == "constant_velocity":
        script = ConstantVelocity(velocity=(0.0, 0.05, 0.0))  # across the table: 37 cm in 7.5 s, in view throughout
        out = []
        for k in range(frames):
            pose = start.copy()
            pose[:3, 3] += np.asarray(script.velocity) * k / FPS
            out.append(pose)
        return out
    steps = RandomPerturbation().poses(start, seed=seed)
    return [steps[min(int(k / FPS / 0.25), len(steps) - 1)] for k in range(frames)]


def pose_errors(estimates: list, truths: list) -> tuple[np.ndarray, np.ndarray]:
    """Translation (m) and rotation (deg) error per frame, with the object frame's offset fixed at frame 0."""
    offset = np.linalg.inv(truths[0]) @ estimates[0]  # truth object frame -> tracker object frame
    t_err, r_err = [], []
    for est, truth in zip(estimates, truths):
        predicted = truth @ offset
        delta = np.linalg.inv(predicted) @ est
        t_err.append(np.linalg.norm(est[:3, 3] - predicted[:3, 3]))
        r_err.append(np.degrees(np.arccos(np.clip((np.trace(delta[:3, :3]) - 1) / 2, -1, 1))))
    return np.array(t_err), np.array(r_err)


def surface_errors(estimates: list, truths: list, surface: np.ndarray) -> np.ndarray:
    """ADD-S per frame (m): the mean distance from the object's surface points (N, 3, object frame) posed by
    the truth to the nearest of them posed by the estimate, with the object frame's offset fixed at frame 0
    (as `pose_errors`)."""
    from scipy.spatial import cKDTree

    offset = np.linalg.inv(truths[0]) @ estimates[0]
    out = []
    for est, truth in zip(estimates, truths):
        seen = surface @ (est @ np.linalg.inv(offset))[:3, :3].T + (est @ np.linalg.inv(offset))[:3, 3]
        out.append(cKDTree(seen).query(surface @ truth[:3, :3].T + truth[:3, 3])[0].mean())
    return np.array(out)


def render_sequence(object_name: str, kind: str, width: int, seed: int = 0):
    """(frames: (depth frame, joints) per camera frame, truths, camera, robot self-filter), rendered before any
    timing: the ray caster's worker threads would otherwise compete with perception. `seed`: the depth noise's
    and the random jumps'."""
    scene = TwinScene(load_assembly("leap", "xarm7"))
    shape = named_object(object_name)
    scene.add_object(shape, (0.55, -0.18 if kind == "constant_velocity" else 0.0), scripted=True)
    start = scene.object_pose(shape.name)
    intrinsics = D435_640x480.scaled(width, width * 3 // 4)
    camera = TwinCamera(scene, TwinCameraConfig(intrinsics=intrinsics, noise=DepthNoise(enabled=True), seed=seed))
    camera.connect()
    truths = truth_sequence(kind, start, seed=seed)
    frames = []
    for truth in truths:
        scene.move_object(shape.name, truth)
        scene.step(1)
        frames.append((camera.read_frame(), scene.qpos()))
    return frames, truths, camera, RobotSelfFilter(scene.assembly)


def track_sequence(rendered, config: TrackerConfig, surface: np.ndarray) -> dict:
    """Per-frame figures of one tracked sequence: errors of the frames tracked, the lost count, latencies."""
    frames, truths, camera, robot = rendered
    tracker = ObjectTracker(config)
    stride = 2 if frames[0][0].intrinsics.width >= 640 else 1
    estimates, states, latency = [], [], []
    for frame, joints in frames:
        t0 = time.perf_counter()
        seg = segment_object(frame.depth_mm, frame.intrinsics, camera.pose, SegmentationConfig(pixel_stride=stride),
                             not_robot=lambda p: robot.keep(p, joints))
        result = tracker.update(seg.points)
        latency.append(time.perf_counter() - t0)
        states.append(result.state)
        estimates.append(result.pose if result.pose is not None else np.full((4, 4), np.nan))
    good = [i for i, s in enumerate(states) if s in ("tracking", "initialised", "redetected")]
    t_err, r_err = pose_errors([estimates[i] for i in good], [truths[i] for i in good])
    add_s = surface_errors([estimates[i] for i in good], [truths[i] for i in good], surface)
    return dict(frames=len(truths), tracked=len(good), t_err=t_err, r_err=r_err, add_s=add_s, latency=np.array(latency))


def summary(runs: list[dict]) -> dict:
    """Median / p95 over the frames of one or more runs of a sequence pooled."""
    pooled = {k: np.concatenate([r[k] for r in runs]) for k in ("t_err", "r_err", "add_s", "latency")}
    frames = sum(r["frames"] for r in runs)
    out = {"frames": frames, "lost_rate": 1.0 - sum(r["tracked"] for r in runs) / frames}
    for key, name, scale in (("t_err", "t_err_mm", 1e3), ("r_err", "r_err_deg", 1.0), ("add_s", "add_s_mm", 1e3),
                             ("latency", "latency_ms", 1e3)):
        out[f"{name}_median"] = float(np.median(pooled[key]) * scale)
        out[f"{name}_p95"] = float(np.percentile(pooled[key], 95) * scale)
    if len(runs) > 1:
        out["add_s_mm_median_per_seed"] = [float(np.median(r["add_s"]) * 1e3) for r in runs]
        out["r_err_deg_median_per_seed"] = [float(np.median(r["r_err"])) for r in runs]
    return out


TRACKERS = {"open3d GICP": TrackerConfig(backend="open3d"),
            "open3d GICP, prior": TrackerConfig(backend="open3d", degenerate_ratio=0.01),
            "kiss-icp": TrackerConfig(backend="kiss")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--objects", default="box,cylinder", help="named objects, comma-separated")
    parser.add_argument("--jump-seeds", default="0,1,2,3", help="seeds of the random-jump sequence, comma-separated")
    parser.add_argument("--out", type=Path, default=Path("bench/results/perception.json"))
    args = parser.parse_args()
    jump_seeds = [int(s) for s in args.jump_seeds.split(",")]
    rows = []
    for object_name in args.objects.split(","):
        surface = surface_points(named_object(object_name), 500, seed=0)[0]
        runs = [(kind, 640, TRACKERS, [0]) for kind in ("static", "constant_velocity")]
        runs.append(("random_perturbation", 640, TRACKERS, jump_seeds))
        runs.append(("constant_velocity", 320, {k: TRACKERS[k] for k in ("open3d GICP", "kiss-icp")}, [0]))
        for kind, width, trackers, seeds in runs:
            rendered = [render_sequence(object_name, kind, width, seed) for seed in seeds]
            for name, config in trackers.items():
                rows.append(dict(object=object_name, sequence=kind, tracker=name, resolution=f"{width}x{width * 3 // 4}",
                                 seeds=seeds, **summary([track_sequence(r, config, surface) for r in rendered])))
                print(rows[-1])
    print(f"{'object':<9} {'sequence':<20} {'tracker':<22} {'res':<8} {'lost':>5} {'t p50 mm':>9} {'t p95':>7} "
          f"{'r p50 deg':>10} {'r p95':>7} {'ADD-S p50':>10} {'p95':>6} {'ms p50':>7} {'ms p95':>7}")
    for r in rows:
        print(f"{r['object']:<9} {r['sequence']:<20} {r['tracker']:<22} {r['resolution']:<8} {r['lost_rate']:>5.2f} "
              f"{r['t_err_mm_median']:>9.2f} {r['t_err_mm_p95']:>7.2f} {r['r_err_deg_median']:>10.2f} "
              f"{r['r_err_deg_p95']:>7.2f} {r['add_s_mm_median']:>10.2f} {r['add_s_mm_p95']:>6.2f} "
              f"{r['latency_ms_median']:>7.1f} {r['latency_ms_p95']:>7.1f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    record = provenance(None, objects=args.objects, omp_num_threads=os.environ["OMP_NUM_THREADS"],
                        trackers={k: asdict(v) for k, v in TRACKERS.items()})
    args.out.write_text(json.dumps(dict(record, date=time.strftime("%Y-%m-%d"), rows=rows), indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
