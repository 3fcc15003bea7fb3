"""Grasping graph nodes: grasp candidates in the object frame for the motion node.

- `GraspModelNode`: the tracked object's points -> a grasp model (T(R,O), conditioned on approach hand statuses
  and the previous best grasp; or DGTR, unconditioned) -> candidates ranked by kinematic consistency, those
  through the table last.
- `ScriptedGraspNode`: publishes one hand-made grasp, for runs without a grasp model (bring-up, hardware
  checks, the twin demo).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.messages import GraspCandidates, Level, ObjectTrack, Transforms
from core.node import Node
from core.poses import pose_from_xyz_rpy
from core.robots.config import Approach
from planner.grasp_models.config import ABTTAConfig, SamplingConfig


def _hand_status(hand, palm_pose: np.ndarray, joints: dict[str, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A hand status from its palm pose: joint vector (config order; joints not named at the hand's home),
    wrist (hand root) pose and poses (K, 4, 4) of `hand.kinematics.link_names` that put the palm link (the
    hand's tip_link) at `palm_pose`, all in palm_pose's frame."""
    import torch

    config = hand.kinematics.assembly.hand.config
    unknown = sorted(set(joints) - set(config.joint_names))
    if unknown:
        raise ValueError(f"{config.name} has no joints {unknown}")
    q = np.array([joints.get(n, h) for n, h in zip(config.joint_names, config.home_vector())])
    with torch.no_grad():
        links = hand.kinematics.forward(torch.as_tensor(q, dtype=torch.float32)[None])[0].double().numpy()
    wrist = palm_pose @ np.linalg.inv(links[hand.kinematics.link_names.index(config.tip_link)])
    return q, wrist, wrist @ links


@dataclass(frozen=True)
class ScriptedGraspParams:
    hand: str = "leap"
    palm_xyz: tuple[float, float, float] | None = None
    """Palm link position in the object frame (m); default: the hand config's bringup_grasp."""
    palm_rpy: tuple[float, float, float] | None = None
    """Palm link orientation in the object frame (roll, pitch, yaw; rad); default: the bringup_grasp's."""
    joints: dict[str, float] | None = None
    """Hand joints of the grasp by name, the rest at the hand's home; default: the bringup_grasp's."""
    frame_id: str = "object"


class ScriptedGraspNode(Node):
    Params = ScriptedGraspParams
    outputs = {"grasps": GraspCandidates}

    def start(self) -> None:
        from core.robots.description import load_assembly
        from core.robots.hand_model import HandModel

        hand = HandModel(load_assembly(self.params.hand))
        config = hand.kinematics.assembly.hand.config
        p, default = self.params, config.bringup_grasp
        if default is None and None in (p.palm_xyz, p.palm_rpy, p.joints):
            raise ValueError(f"scripted grasp: {config.name}'s config has no bringup_grasp; give palm_xyz, "
                             "palm_rpy and joints in the node's params")
        joints = p.joints if p.joints is not None else default.joints
        palm_xyz = p.palm_xyz if p.palm_xyz is not None else default.palm_xyz
        palm_rpy = p.palm_rpy if p.palm_rpy is not None else default.palm_rpy
        try:
            q, wrist, links = _hand_status(hand, pose_from_xyz_rpy(palm_xyz, palm_rpy), joints)
        except ValueError as exc:
            raise ValueError(f"scripted grasp: {exc}") from None
        names = hand.kinematics.link_names  # links with geometry, then the fingertip frames
        self.message = lambda stamp: GraspCandidates(
            stamp, self.params.frame_id, config.name, tuple(config.joint_names), tuple(names), q[None],
            wrist[None], links[None], np.zeros(1))

    def tick(self, now_ns: int) -> None:
        self.io.publish("grasps", self.message(now_ns))


@dataclass(frozen=True)
class GraspModelParams:
    hand: str = "leap"
    model: str = "tro"
    """The grasp model: "tro" (T(R,O) graph diffusion, conditioned) or "dgtr" (DGTR set prediction, one pass,
    unconditioned: no closed-loop conditioning, its approaches by selection, `oversample`)."""
    checkpoint: str = ""
    """Default: the model's shipped checkpoint for the hand (planner.grasp_models.SHIPPED_CHECKPOINTS)."""
    count: int = 16
    closed_loop: bool = True
    """Condition each update on the previous best grasp (T(R,O) Sec. III-C): the closed-loop step."""
    approach: bool = True
    """Condition the first update (no previous grasp yet) on an approach hand status at the tracked object,
    as T(R,O) does for table-top grasping (Sec. IV-C): unconditioned samples come from every side, and for
    an object on a table most put the arm's forearm into the table. A model that takes no condition keeps
    the proposals nearest the approaches instead."""
    oversample: int = 4
    """For a model that takes no condition (DGTR): propose this many times `count` grasps and keep the `count`
    whose palm is nearest an approach (a forward pass gives 16 for 65 ms, AB-TTA then refines only those kept)."""
    approaches: list[Approach] = field(default_factory=list)
    """The approach hand statuses, the batch split evenly between those the object takes (by the height of its
    top above the table: `Approach.takes`); default: the hand config's approaches (configs/robots/<hand>.yaml:
    a side approach for all but low objects, a steep one for every object - flat ones' side grasps put the
    robot's wrist into the table - and one from above for objects lying low), else its bringup grasp's palm."""
    threads: int = 1
    period_s: float = 0.0
    """At least this long between updates on the node's clock (0: one per track). In a lockstep graph
    sampling costs no simulated time; this stands in for what an update takes on the robot's computer."""
    table_tolerance: float = 0.003
    """m: a grasp whose hand reaches this far below the support plane goes through the table: ranked last."""
    refine: ABTTAConfig = ABTTAConfig(penetration_margin=0.0)
    """AB-TTA's settings (planner.grasp_models.config), here without its clearance margin: the refinement's
    default, 3 mm, passes the harness's penetration gate (5 mm on a denser sample than the cloud) far more
    often, but the executor closes position-driven fingers onto the object and lifts it against gravity, and
    a hand refined clear of the object dropped the standing cylinder in the twin (0 of 3 lifts with 1.5 mm
    and with 3 mm, 4 of 8 without; docs/benchmarks.md)."""
    sampling: SamplingConfig = SamplingConfig()
    """The T(R,O) sampler's steps, noise and palm guidance (planner.grasp_models.config)."""
    complete_view: bool = False
    """AB-TTA keeps the hand out of, and in contact with, the view completed behind it - its mirror image,
    both dropped onto the table (perception.shape_completion.completed_points, the solid the motion node's
    lift prediction simulates) - rather than the visible points alone, which let fingers sink into the side
    the camera never saw. Needs the tf input (the camera's pose in the base frame; a graph without it is
    refused); until the first transforms arrive, the view alone. Off by default: it lifts the harness's
    one-view success with AB-TTA from 62.1 to 85.0 % (30 test objects x 8, bench/grasp_models.py --partial
    --complete refine), but in the twin pipeline it lifts fewer: 42 of the 50 placements against 44 with the
    view alone, the same weights on the same machine (bench/results/pipeline_complete_view_e65e5bd.json,
    pipeline_073f43e.json; with the weights before, 15 of the first 18 against 18: boxes, whose generous
    mirrored back pushes the fingers off them); with the shipped weights, 46 against 48
    (pipeline_complete_view_52c6dc94.json)."""
    camera_frame: str = "camera_depth_optical_frame"
    """The camera's frame in the tf input (complete_view mirrors the view across its line of sight)."""


class GraspModelNode(Node):
    """The grasp generator (T(R,O) or DGTR) on the tracked object: object points (object frame) in, K ranked
    grasps out."""

    Params = GraspModelParams
    inputs = {"track": ObjectTrack, "tf": Transforms}
    outputs = {"grasps": GraspCandidates}

    @classmethod
    def needed_inputs(cls, params: GraspModelParams) -> dict[str, str]:
        return {"tf": "complete_view mirrors the view across the camera's line of sight, from the camera's pose"} \
            if params.complete_view else {}

    def start(self) -> None:
        import torch

        from planner.grasp_models import model_checkpoint
        from planner.grasp_models.inference import GraspGenerator

        if self.params.threads:
            torch.set_num_threads(self.params.threads)
        self.generator = GraspGenerator.from_checkpoint(model_checkpoint(self.params.model, self.params.checkpoint, self.params.hand),
                                                        self.params.refine, self.params.sampling, self.params.model)
        self.previous: np.ndarray | None = None
        self.camera: np.ndarray | None = None
        """The camera's position in the base frame, from the tf input."""
        self.updates = 0
        self.last_update_ns: int | None = None
        self.approach_palms: list[tuple[np.ndarray, Approach]] = []
        """Palm poses of the approaches relative to the object's centre, base-frame axes, with the approach."""
        p = self.params
        if p.approach:
            hand = self.generator.hands[p.hand]
            config = hand.kinematics.assembly.hand.config
            default = config.bringup_grasp
            approaches = p.approaches or config.approaches
            if default is None and not approaches:
                raise ValueError(f"grasp model: {p.hand}'s config has neither approaches nor a bringup_grasp; give "
                                 "approaches in the node's params, or approach: false")
            self.approach_joints = default.joints if default is not None else {}
            approaches = approaches or [Approach(default.palm_xyz, default.palm_rpy)]
            if all(a.min_height is not None or a.max_height is not None for a in approaches):
                raise ValueError(f"grasp model: every approach of {p.hand} has a min_height or a max_height: give at "
                                 "least one neither, so that an object of any height has an approach")
            self.approach_palms = [(pose_from_xyz_rpy(a.palm_xyz, a.palm_rpy), a) for a in approaches]

    def approach_palm_poses(self, object_pose: np.ndarray, height: float | None = None) -> np.ndarray:
        """(A, 4, 4) the palm poses, in the object frame, of the approaches an object at `object_pose` (base <-
        object) whose top is `height` above the table takes (`Approach.takes`; None: not known): approaches are
        set along the base frame's axes, the object's own frame may be turned any way (the tracker's model
        frame)."""
        at_object = np.eye(4)
        at_object[:3, 3] = object_pose[:3, 3]
        return np.stack([np.linalg.inv(object_pose) @ at_object @ palm for palm, approach in self.approach_palms
                         if approach.takes(height)])

    def approach_condition(self, object_pose: np.ndarray, height: float | None = None) -> np.ndarray:
        """Link poses (A, L, 4, 4) in the object frame of the approach hand statuses (approach_palm_poses)."""
        hand = self.generator.hands[self.params.hand]
        return np.stack([_hand_status(hand, palm, self.approach_joints)[2][: len(hand.link_names)]
                         for palm in self.approach_palm_poses(object_pose, height)])

    @staticmethod
    def height(track: ObjectTrack) -> float | None:
        """m: how high the track's highest point stands above the table; None without a table or a pose."""
        plane = GraspModelNode.support(track)
        if plane is None or track.points is None or not len(track.points):
            return None
        return float(np.max(track.points @ plane[:3] + plane[3]))

    def conditions(self, track: ObjectTrack) -> np.ndarray | None:
        """(count, L, 4, 4): the batch split evenly between the previous best grasp (closed loop) and the
        approaches the object takes; None to sample unconditioned (always, for a model that takes no
        condition)."""
        if not self.generator.conditioned:
            return None
        options = [self.previous[None]] if self.params.closed_loop and self.previous is not None else []
        if self.approach_palms and track.pose is not None:
            options.append(self.approach_condition(track.pose, self.height(track)))
        if not options:
            return None
        options = np.concatenate(options)
        return options[np.arange(self.params.count) * len(options) // self.params.count]

    @staticmethod
    def support(track: ObjectTrack) -> np.ndarray | None:
        """The table under the object in the object frame: n.x + d = 0 with x = R x_o + t is
        (R^T n).x_o + (n.t + d) = 0."""
        if track.support_plane is None or track.pose is None:
            return None
        normal, offset = np.asarray(track.support_plane[:3]), float(track.support_plane[3])
        rotation, origin = track.pose[:3, :3], track.pose[:3, 3]
        return np.append(rotation.T @ normal, normal @ origin + offset)

    def completed_view(self, track: ObjectTrack) -> np.ndarray | None:
        """The track's points completed behind (object frame), or None without a camera pose or a pose."""
        from perception.shape_completion import completed_points

        if not self.params.complete_view or self.camera is None or track.pose is None:
            return None
        rotation, origin = track.pose[:3, :3], track.pose[:3, 3]
        base = track.points @ rotation.T + origin
        table_z = base[:, 2].min()
        if track.support_plane is not None and abs(track.support_plane[2]) > 1e-6:
            a, b, c, d = track.support_plane
            table_z = -(d + a * origin[0] + b * origin[1]) / c  # the table under the object's centre
        try:
            solid = completed_points(base, self.camera, table_z)
        except ValueError:  # the camera straight above the object: no line of sight to mirror across
            return None
        return (solid - origin) @ rotation

    def on_message(self, port: str, message: ObjectTrack | Transforms) -> None:
        if port == "tf":
            for t in message.transforms:
                if t.child == self.params.camera_frame:
                    self.camera = np.asarray(t.matrix)[:3, 3]
            return
        track = message
        if track.state not in ("initialised", "tracking", "redetected") or track.points is None:
            return
        if track.state == "initialised":  # a new object frame: the previous grasp is in the old one
            self.previous = None
        now = self.io.now_ns()
        if self.last_update_ns is not None and now - self.last_update_ns < self.params.period_s * 1e9:
            return
        self.last_update_ns = now
        # a model that takes no approach as a condition is steered by selection: more grasps proposed, those
        # whose palm is nearest an approach kept
        select = not self.generator.conditioned and bool(self.approach_palms) and track.pose is not None
        try:
            grasps = self.generator.generate(track.points, self.params.hand, self.params.count, seed=self.updates,
                                             condition=self.conditions(track), support=self.support(track),
                                             palms=self.approach_palm_poses(track.pose, self.height(track)) if select else None,
                                             oversample=self.params.oversample if select else 1,
                                             refine_cloud=self.completed_view(track))
        except (ValueError, RuntimeError) as exc:  # a degenerate cloud, NaN model outputs: skip this frame
            self.io.report(Level.ERROR, "grasp_model_error", str(exc))
            return
        self.updates += 1
        # most kinematically consistent first, grasps through the table last; the next update is conditioned on
        # the best one clear of the table (conditioned on one under it, the closed loop would stay there)
        through = (grasps.support_clearance < -self.params.table_tolerance if grasps.support_clearance is not None
                   else np.zeros(len(grasps.ik_error), bool))
        order = np.lexsort((grasps.ik_error, through))
        self.previous = None if through[order[0]] else grasps.link_poses[order[0]]
        self.io.publish("grasps", GraspCandidates(
            track.stamp_ns, "object", grasps.hand, tuple(grasps.joint_names), tuple(grasps.link_names),
            grasps.joints[order], grasps.wrist_pose[order], grasps.link_poses[order], -grasps.ik_error[order]))
