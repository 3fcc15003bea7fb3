"""Grasp success harness: the simulation protocol behind the T(R,O) / D(R,O)
success rates (their Isaac Gym validator), reproduced in SAPIEN.

Per grasp: gravity off; the hand alone with its wrist fixed at the grasp pose,
every joint position-driven; start at outer_q (opened a little), drive to
inner_q (closed a little) for `squeeze_seconds`; then, from that state, push
the object with `push_acceleration` x its mass along +-x, +-y, +-z for
`push_seconds` each. The protocol verdict: the object moves less than
`success_distance` from its pose at the end of the squeeze in every
direction. Our verdict also requires the grasp to start with the object
penetrating the hand by less than `max_penetration`, since the protocol alone
passes hands that start deep inside the object (physics pushes the object
into the fingers during the squeeze).
"""

from __future__ import annotations

import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import sapien
import torch
from scipy.spatial import cKDTree

from core.object_set import named_object
from core.objects import ObjectSDF, ObjectShape, surface_points
from core.robots.description import Assembly
from core.robots.hand_model import HandModel
from sim_twin.objects import ObjectPhysics, build_object
from sim_twin.scene import ROBOT_COLLISION_ID, ROBOT_IGNORE_BIT

DIRECTIONS = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1), "-z": (0, 0, -1)}


@dataclass(frozen=True)
class HarnessConfig:
    stiffness: float = 1000.0  # N m / rad
    damping: float = 200.0  # N m s / rad
    cap_at_effort_limit: bool = True
    """Isaac Gym caps drives at the URDF effort; SAPIEN must be told (uncapped, LEAP squeezes with ~180 N m)."""
    friction: float = 3.0  # hand and object, static and dynamic
    object_density: float = 500.0  # kg/m^3
    control_hz: float = 100.0
    substeps: int = 2  # physics steps per control step
    outer_fraction: float = 0.25  # outer_q = q + 0.25 (open_limit - q)
    inner_fraction: float = 0.15  # inner_q = q + 0.15 (close_limit - q)
    squeeze_seconds: float = 1.0
    push_acceleration: float = 0.5  # m/s^2: force = 0.5 x object mass
    push_seconds: float = 1.0
    success_distance: float = 0.02  # m
    max_penetration: float = 0.005  # m, as DGTR's valid Q1
    closing_probe: float = 0.05  # rad, joint perturbation that finds closing directions
    object_points: int = 2048  # surface samples for penetration and closing directions
    stop_early: bool = True
    """Stop pushing at the first direction that fails: the verdict cannot change."""


@dataclass(frozen=True)
class Grasp:
    object: str
    """A named object or a mesh path."""
    wrist_pose: np.ndarray
    """4x4 pose of the hand root link in the object frame."""
    joints: dict[str, float]


@dataclass(frozen=True)
class GraspResult:
    success: bool
    """Protocol verdict and penetration at start below the threshold."""
    protocol_success: bool
    penetration: float
    """Deepest object surface point inside the hand at the grasp pose (m)."""
    squeeze_drift: float
    """Object motion during the squeeze (m): large values flag grasps the physics "repaired"."""
    displacement: dict[str, float] = field(default_factory=dict)
    """Per push direction, object displacement from its post-squeeze pose (m); directions not run are absent."""

    def to_dict(self) -> dict:
        return asdict(self)


class GraspHarness:
    """Evaluates grasps of one hand; objects are built per grasp (a fresh scene
    each time, so a verdict depends on the grasp alone, not on evaluation order)."""

    def __init__(self, hand: Assembly, config: HarnessConfig = HarnessConfig()):
        if hand.arm is not None:
            raise ValueError("the harness takes a hand alone (load_assembly(hand))")
        self.hand, self.config = hand, config
        self.model = HandModel(hand, dtype=torch.float64)
        self.joint_names = hand.joint_names
        self._lower = np.array([j.lower for j in hand.joints])
        self._upper = np.array([j.upper for j in hand.joints])
        self._effort = np.array([j.effort for j in hand.joints])
        self._moved = [
            [self.model.link_names.index(l) for l in hand.moved_links(j) if l in self.model.link_names]
            for j in self.joint_names
        ]
        self._urdf_dir = tempfile.TemporaryDirectory(prefix="tro_harness_")
        self._urdf = str(hand.export(Path(self._urdf_dir.name) / f"{hand.name}.urdf", visuals=False))
        self._points: dict[str, tuple[np.ndarray, cKDTree]] = {}
        self._sdfs: dict[str, ObjectSDF] = {}

    # --- geometry checks (torch, no physics) ---------------------------------

    def _object_points(self, shape: ObjectShape) -> tuple[np.ndarray, cKDTree]:
        key = shape.mesh_path or f"{shape.kind}{shape.size}"
        if key not in self._points:
            points = surface_points(shape, self.config.object_points, seed=0)[0]
            self._points[key] = points, cKDTree(points)
        return self._points[key]

    def joint_vector(self, grasp: Grasp) -> np.ndarray:
        missing = set(self.joint_names) - set(grasp.joints)
        unknown = set(grasp.joints) - set(self.joint_names)
        if missing or unknown:
            raise ValueError(f"grasp joints: missing {sorted(missing)}, unknown {sorted(unknown)}")
        q = np.array([grasp.joints[n] for n in self.joint_names], dtype=float)
        if not np.isfinite(q).all() or not np.isfinite(grasp.wrist_pose).all():
            raise ValueError("grasp has non-finite joints or wrist pose")
        return q

    def penetration(self, grasp: Grasp, shape: ObjectShape) -> float:
        """Deepest interpenetration at the grasp pose (m): DGTR's object-into-hand
        depth or hand surface points inside the object, whichever is deeper (one
        direction alone saturates at half a thin part's thickness)."""
        q = self.joint_vector(grasp)
        q_batch = torch.as_tensor(q)[None]
        wrist = torch.as_tensor(grasp.wrist_pose, dtype=torch.float64)[None]
        object_in_hand = float(self.model.penetration_depth(q_batch, wrist, self._object_points(shape)[0])[0])
        poses = self.model.link_poses(q_batch, wrist)
        hand_pts = self.model.surface_points(poses)[0].numpy()
        hand_in_object = float(np.clip(-self._object_sdf(shape)(hand_pts), 0, None).max())
        return max(object_in_hand, hand_in_object)

    def _object_sdf(self, shape: ObjectShape) -> ObjectSDF:
        key = shape.mesh_path or f"{shape.kind}{shape.size}"
        if key not in self._sdfs:
            self._sdfs[key] = ObjectSDF(shape)
        return self._sdfs[key]

    def closing_directions(self, grasp: Grasp, shape: ObjectShape) -> np.ndarray:
        """+1 or -1 per joint: the sign of motion that brings the links it moves
        closer to the object (a joint's child-link origin lies on its axis, so
        the links' collision geometry decides, not the origins)."""
        q = self.joint_vector(grasp)
        n, delta = len(q), self.config.closing_probe
        probes = np.repeat(q[None], 2 * n, axis=0)
        probes[np.arange(n), np.arange(n)] += delta
        probes[n + np.arange(n), np.arange(n)] -= delta
        wrist = torch.as_tensor(grasp.wrist_pose, dtype=torch.float64).expand(2 * n, 4, 4)
        poses = self.model.link_poses(torch.as_tensor(probes), wrist)
        hand_pts = (torch.einsum("blij,lnj->blni", poses[..., :3, :3], self.model.link_points)
                    + poses[:, :, None, :3, 3]).numpy()
        tree = self._object_points(shape)[1]
        directions = np.ones(n)
        for j in range(n):
            links = self._moved[j]
            if not links:
                continue
            plus = tree.query(hand_pts[j, links].reshape(-1, 3))[0].mean()
            minus = tree.query(hand_pts[n + j, links].reshape(-1, 3))[0].mean()
            directions[j] = 1.0 if plus <= minus else -1.0
        return directions

    # --- physics -------------------------------------------------------------

    def _build_scene(self, grasp: Grasp, shape: ObjectShape):
        cfg = self.config
        scene = sapien.Scene([sapien.physx.PhysxCpuSystem()])
        scene.set_timestep(1.0 / (cfg.control_hz * cfg.substeps))
        obj = build_object(scene, shape, sapien.Pose(),
                           ObjectPhysics(density=cfg.object_density, static_friction=cfg.friction,
                                         dynamic_friction=cfg.friction))
        body = obj.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
        body.disable_gravity = True
        loader = scene.create_urdf_loader()
        loader.fix_root_link = True
        loader.set_material(cfg.friction, cfg.friction, 0.0)
        robot = loader.load(self._urdf)
        robot.set_root_pose(sapien.Pose(grasp.wrist_pose))
        for link in robot.get_links():
            link.disable_gravity = True
            for shape_ in link.get_collision_shapes():
                g = shape_.get_collision_groups()
                shape_.set_collision_groups([g[0], g[1], g[2] | ROBOT_IGNORE_BIT, ROBOT_COLLISION_ID])
        joints = {j.name: j for j in robot.get_active_joints()}
        ordered = [joints[n] for n in self.joint_names]
        sapien_order = [j.name for j in robot.get_active_joints()]
        to_sapien = np.array([self.joint_names.index(n) for n in sapien_order])
        for joint, effort in zip(ordered, self._effort):
            limit = effort if cfg.cap_at_effort_limit else 1e6
            joint.set_drive_property(cfg.stiffness, cfg.damping, force_limit=limit)
        return scene, robot, ordered, to_sapien, obj, body

    def close_on_object(self, grasp: Grasp, joints: list[str] | None = None, seconds: float = 1.0) -> Grasp:
        """The grasp with `joints` (default all) closed onto the object held fixed,
        under the capped drives: how enveloping grasps are made in simulation."""
        cfg, shape = self.config, named_object(grasp.object)
        q = self.joint_vector(grasp)
        closing = self.closing_directions(grasp, shape)
        target = q.copy()
        for i, name in enumerate(self.joint_names):
            if joints is None or name in joints:
                target[i] = self._upper[i] if closing[i] > 0 else self._lower[i]
        scene, robot, ordered, to_sapien, obj, body = self._build_scene(grasp, shape)
        body.kinematic = True
        robot.set_qpos(q[to_sapien])
        for joint, value in zip(ordered, target):
            joint.set_drive_target(float(value))
        for _ in range(int(round(seconds * cfg.control_hz * cfg.substeps))):
            scene.step()
        closed = robot.get_qpos()[np.argsort(to_sapien)]
        return Grasp(grasp.object, grasp.wrist_pose, dict(zip(self.joint_names, map(float, closed))))

    def evaluate(self, grasp: Grasp) -> GraspResult:
        cfg = self.config
        shape = named_object(grasp.object)
        q = self.joint_vector(grasp)
        penetration = self.penetration(grasp, shape)
        closing = self.closing_directions(grasp, shape)
        close_limit = np.where(closing > 0, self._upper, self._lower)
        open_limit = np.where(closing > 0, self._lower, self._upper)
        outer_q = q + cfg.outer_fraction * (open_limit - q)
        inner_q = q + cfg.inner_fraction * (close_limit - q)

        scene, robot, joints, to_sapien, obj, body = self._build_scene(grasp, shape)
        robot.set_qpos(outer_q[to_sapien])
        robot.set_qvel(np.zeros(len(q)))
        for joint, target in zip(joints, inner_q):
            joint.set_drive_target(float(target))
        start = obj.pose.p.copy()
        physics_steps = lambda seconds: int(round(seconds * cfg.control_hz * cfg.substeps))  # noqa: E731
        for _ in range(physics_steps(cfg.squeeze_seconds)):
            scene.step()
        held = obj.pose.p.copy()
        squeeze_drift = float(np.linalg.norm(held - start))
        state = scene.physx_system.pack()
        force = cfg.push_acceleration * body.mass

        displacement: dict[str, float] = {}
        for name, direction in DIRECTIONS.items():
            scene.physx_system.unpack(state)
            for _ in range(physics_steps(cfg.push_seconds)):
                body.add_force_torque(force * np.asarray(direction, dtype=float), np.zeros(3))
                scene.step()
            displacement[name] = float(np.linalg.norm(obj.pose.p - held))
            if cfg.stop_early and displacement[name] >= cfg.success_distance:
                break
        protocol = len(displacement) == len(DIRECTIONS) and max(displacement.values()) < cfg.success_distance
        return GraspResult(
            success=protocol and penetration < cfg.max_penetration,
            protocol_success=protocol, penetration=penetration,
            squeeze_drift=squeeze_drift, displacement=displacement,
        )


@dataclass(frozen=True)
class RobustConfig:
    """The perturbations of the robust verdict: a few millimetres of geometry flip a marginal grasp, and a real
    hand is not the model's boxes. (The fingertips' collision shapes are not varied: they are the hand
    description's fixed primitives.)"""

    trials: int = 8
    wrist_mm: float = 3.0
    """Each trial moves the hand by up to this much (a random direction)..."""
    wrist_deg: float = 3.0
    """...and turns it by up to this much about the object's centre (a random axis): an error of the object's
    pose estimate, which is what puts a hand off its grasp on a robot."""
    joints_rad: float = 0.05
    """Each joint moved by up to this much, either way."""
    friction: tuple[float, float] = (0.6, 1.2)
    """Hand and object friction, uniform per trial (the plain verdict uses HarnessConfig.friction)."""
    mass_scale: tuple[float, float] = (0.5, 2.0)
    """The object's density scaled by a log-uniform factor per trial."""
    object_points: int = 6000
    """Surface samples for the penetration check (finer than the plain verdict's)."""
    seed: int = 0


@dataclass(frozen=True)
class RobustResult:
    robust: bool
    """The grasp itself passes (penetration on the finer sample) and the protocol holds in every trial."""
    passed: int
    """Trials whose protocol held."""
    trials: int


class RobustHarness:
    """The robust verdict: the grasp as given passes the harness with penetration measured on the finer sample,
    and the protocol (squeeze, six pushes) holds under `RobustConfig.trials` perturbed physics (one harness per
    trial) and perturbed grasps (seeded by the grasp's index, so a verdict is reproducible and independent of
    order). A perturbed wrist may start a little deeper in the object; the squeeze resolves that as execution
    would, so the trials judge the protocol alone."""

    def __init__(self, hand: Assembly, base: HarnessConfig = HarnessConfig(), config: RobustConfig = RobustConfig()):
        from dataclasses import replace

        self.config = config
        rng = np.random.default_rng(config.seed)
        self.harnesses = []
        for _ in range(config.trials):
            friction = float(rng.uniform(*config.friction))
            mass = float(np.exp(rng.uniform(*np.log(config.mass_scale))))
            self.harnesses.append(GraspHarness(hand, replace(base, friction=friction, object_density=base.object_density * mass,
                                                             object_points=config.object_points)))

    def perturbed(self, grasp: Grasp, rng: np.random.Generator) -> Grasp:
        from scipy.spatial.transform import Rotation

        c = self.config
        axis, direction = rng.normal(size=3), rng.normal(size=3)
        move = np.eye(4)
        move[:3, :3] = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(rng.uniform(0, c.wrist_deg))).as_matrix()
        move[:3, 3] = direction / np.linalg.norm(direction) * rng.uniform(0, c.wrist_mm) * 1e-3
        wrist = move @ np.asarray(grasp.wrist_pose, dtype=float)  # about the object frame's origin, its centre
        harness = self.harnesses[0]
        q = harness.joint_vector(grasp) + rng.uniform(-c.joints_rad, c.joints_rad, len(harness.joint_names))
        q = np.clip(q, harness._lower, harness._upper)
        return Grasp(grasp.object, wrist, dict(zip(harness.joint_names, map(float, q))))

    def evaluate(self, grasp: Grasp, index: int = 0) -> RobustResult:
        rng = np.random.default_rng([self.config.seed, index])
        plain = self.harnesses[0].penetration(grasp, named_object(grasp.object)) < self.harnesses[0].config.max_penetration
        passed = sum(harness.evaluate(self.perturbed(grasp, rng)).protocol_success for harness in self.harnesses)
        return RobustResult(plain and passed == len(self.harnesses), passed, len(self.harnesses))
