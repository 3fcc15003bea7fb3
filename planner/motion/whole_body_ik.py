"""Whole-body IK for arm + hand with PlaCo.

One kinematics problem over all arm and hand joints: a 6D frame task on the
palm, position tasks on the fingertips and the other hand links of the target
grasp (6D targets on curled fingers wrap past pi and drive fingers to the
wrong limits, so position only), joint limits, joint velocity limits (a trust
region per iteration), table and self-collision avoidance over a pruned list
of link pairs (PlaCo's all-pairs default costs ~0.3 s per solve), and a posture
regulariser towards the current configuration.

PlaCo converges in a few iterations from a nearby seed, often not from a far
one: `solve` tries the seeds in order (the current arm with the grasp's finger
joints, then home with them, then bounded random restarts) and reports which
one won, or why none did.
"""

from __future__ import annotations

import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np
import placo

from core.robots.description import Assembly
from core.robots.geometry import Primitive, bounding_box, collision_primitives, origin_matrix
from core.robots.placo_model import WholeBodyModel
from core.robots.workcell import Table

TABLE_LINK = "table"


@dataclass(frozen=True)
class WholeBodyIKConfig:
    iterations: int = 30
    """Solver iterations per seed."""
    restarts: int = 2
    """Random restarts after the named seeds."""
    restart_noise: float = 0.4
    """rad, uniform, on the arm joints of the current configuration."""
    dt: float = 0.1
    """s per iteration: joint velocity limits x dt bound each step."""
    palm_position_tol: float = 1e-3
    palm_orientation_tol_deg: float = 1.0
    fingertip_tol: float = 1e-3
    link_weight: float = 0.1
    """Other hand links, relative to the palm and fingertips (weight 1)."""
    posture_weight: float = 1e-6
    """Small: the regulariser towards the current configuration only picks within the arm's
    null space; at 1e-4 it already biases the palm by ~1 mm."""
    collisions: bool = True
    collision_margin: float = 0.003
    """m kept between pruned pairs (table vs hand and forearm; hand vs arm)."""
    collision_trigger: float = 0.03
    table: Table = field(default_factory=Table)
    reach: float = 0.85
    """m from the shoulder beyond which a palm target is called unreachable without solving."""
    seed: int = 0


@dataclass(frozen=True)
class IKTarget:
    """A grasp in the base frame."""

    palm: np.ndarray
    """(4, 4) pose of the palm link."""
    links: dict[str, np.ndarray]
    """link -> (3,) origin position, fingertips and the other hand links."""
    hand_joints: np.ndarray | None = None
    """The grasp model's finger joints (hand config order), used as the finger seed."""


@dataclass(frozen=True)
class IKResult:
    joints: np.ndarray
    converged: bool
    reason: str
    """"" when converged; else unreachable, joint_limit, collision (with detail after a colon)."""
    palm_error_m: float
    palm_error_deg: float
    link_errors: dict[str, float]
    min_clearance: float
    """Smallest distance over the checked collision pairs (m); inf without collisions."""
    seed: str
    iterations: int
    seconds: float

    @property
    def max_fingertip_error(self) -> float:
        return max(self.link_errors.values(), default=0.0)


def _boxes_for_meshes(robot: ET.Element) -> None:
    """Replace each mesh collision by its oriented bounding box: conservative, and
    PlaCo's distance queries on boxes take ~0.1 ms against ~10 ms on the xArm meshes."""
    from scipy.spatial.transform import Rotation

    for link in robot.iter("link"):
        for collision in link.findall("collision"):
            geometry = collision.find("geometry")
            mesh = geometry.find("mesh") if geometry is not None else None
            if mesh is None:
                continue
            box = bounding_box(Primitive(link.get("name"), "mesh", origin_matrix(collision.find("origin")),
                                         mesh=mesh.get("filename")))
            if collision.find("origin") is None:
                ET.SubElement(collision, "origin")
            origin = collision.find("origin")
            origin.set("xyz", " ".join(f"{v:.6g}" for v in box.origin[:3, 3]))
            origin.set("rpy", " ".join(f"{v:.6g}" for v in Rotation.from_matrix(box.origin[:3, :3]).as_euler("xyz")))
            geometry.remove(mesh)
            ET.SubElement(geometry, "box", size=" ".join(f"{v:.6g}" for v in box.size))


def _planning_urdf(urdf: str, table: Table, root_link: str) -> str:
    """The assembly as PlaCo plans with it: mesh collisions as boxes, plus the table as a fixed link."""
    robot = ET.fromstring(urdf.split("?>", 1)[-1])
    _boxes_for_meshes(robot)
    link = ET.SubElement(robot, "link", name=TABLE_LINK)
    collision = ET.SubElement(link, "collision")
    ET.SubElement(collision, "origin", xyz=" ".join(f"{v:.6g}" for v in table.center()), rpy="0 0 0")
    ET.SubElement(ET.SubElement(collision, "geometry"), "box", size=" ".join(f"{v:.6g}" for v in table.size))
    joint = ET.SubElement(robot, "joint", name=f"{TABLE_LINK}_fixed", type="fixed")
    ET.SubElement(joint, "parent", link=root_link)
    ET.SubElement(joint, "child", link=TABLE_LINK)
    return ET.tostring(robot, encoding="unicode")


def collision_pairs(assembly: Assembly) -> list[tuple[str, str]]:
    """The pruned pair list: the table against the hand and the forearm, and the
    palm and fingertips against the upper arm. Neighbouring links and the
    fingers among themselves are left out (the hand's parts nest at its joints)."""
    shaped = collision_primitives(assembly)
    hand_links = [l for l in assembly.hand.link_names if l in shaped]
    arm = assembly.arm.config.joint_names if assembly.arm else []
    arm_links = [c for j in arm[-3:] for c in [_child(assembly, j)]]
    upper_arm = [_child(assembly, j) for j in arm[2:4]]
    distal = [assembly.palm_link, *assembly.hand.config.fingertip_links]
    distal = [l for l in hand_links if l in distal or any(l == _parent_link(assembly, t) for t in distal)]
    pairs = [(TABLE_LINK, l) for l in hand_links + arm_links]
    pairs += [(h, a) for h in distal for a in upper_arm]
    return pairs


def _child(assembly: Assembly, joint: str) -> str:
    for part in assembly.parts:
        if joint in part.joints:
            return part.joints[joint].find("child").get("link")
    raise KeyError(joint)


def _parent_link(assembly: Assembly, link: str) -> str:
    for part in assembly.parts:
        for elem in part.joints.values():
            if elem.find("child").get("link") == link:
                return elem.find("parent").get("link")
    return ""


class WholeBodyIK:
    def __init__(self, assembly: Assembly, config: WholeBodyIKConfig = WholeBodyIKConfig()):
        if assembly.arm is None:
            raise ValueError("whole-body IK needs an arm + hand assembly")
        self.assembly, self.config = assembly, config
        self.joint_names = assembly.joint_names
        self.arm_joints = assembly.arm.config.joint_names
        self.hand_joints = assembly.hand.config.joint_names
        self.pairs = collision_pairs(assembly) if config.collisions else []
        self.model = WholeBodyModel(assembly, self.pairs,
                                    _planning_urdf(assembly.urdf(visuals=False), config.table, assembly.root_link))
        self.robot = self.model.robot
        self.lower = np.array([j.lower for j in assembly.joints])
        self.upper = np.array([j.upper for j in assembly.joints])
        self.home = np.asarray(assembly.home(), dtype=float)
        self.fingertips = list(assembly.hand.config.fingertip_links)
        self._rng = np.random.default_rng(config.seed)
        self._solver = None
        self._shoulder = self._frame_at(self.home, _child(assembly, self.arm_joints[1]))[:3, 3]

    # --- kinematics helpers ---
    def _frame_at(self, q: np.ndarray, frame: str) -> np.ndarray:
        self.model.set_joints(q)
        return self.model.frame_pose(frame)

    def forward(self, q: np.ndarray, frames: list[str]) -> dict[str, np.ndarray]:
        """Frame poses (4x4, base frame) at configuration q."""
        self.model.set_joints(np.asarray(q, dtype=float))
        return {f: self.model.frame_pose(f).copy() for f in frames}

    def clearance(self, q: np.ndarray) -> float:
        """m between the closest collision pair (links, table) at configuration q."""
        self.model.set_joints(np.asarray(q, dtype=float))
        return self.min_clearance()

    def min_clearance(self) -> float:
        if not self.pairs:
            return float("inf")
        return float(min(d.min_distance for d in self.robot.distances()))

    # --- the problem ---
    def _build(self, target: IKTarget, posture: np.ndarray):
        c = self.config
        solver = placo.KinematicsSolver(self.robot)
        solver.mask_fbase(True)
        solver.enable_joint_limits(True)
        solver.enable_velocity_limits(True)
        solver.dt = c.dt
        palm = solver.add_frame_task(self.assembly.palm_link, np.asarray(target.palm, dtype=float))
        palm.configure("palm", "soft", 1.0, 1.0)
        for link, xyz in target.links.items():
            if link == self.assembly.palm_link:
                continue
            task = solver.add_position_task(link, np.asarray(xyz, dtype=float))
            task.configure(f"link:{link}", "soft", 1.0 if link in self.fingertips else c.link_weight)
        regulariser = solver.add_joints_task()
        regulariser.set_joints({n: float(v) for n, v in zip(self.joint_names, posture)})
        regulariser.configure("posture", "soft", c.posture_weight)
        if self.pairs:
            avoid = solver.add_avoid_self_collisions_constraint()
            avoid.self_collisions_margin = c.collision_margin
            avoid.self_collisions_trigger = c.collision_trigger
            avoid.configure("collisions", "hard")
        return solver

    def errors(self, target: IKTarget) -> tuple[float, float, dict[str, float]]:
        """Palm position (m), palm orientation (deg) and fingertip errors at the current solver state."""
        palm = np.asarray(self.robot.get_T_world_frame(self.assembly.palm_link))
        dp = float(np.linalg.norm(palm[:3, 3] - target.palm[:3, 3]))
        cos = (np.trace(palm[:3, :3].T @ target.palm[:3, :3]) - 1.0) / 2.0
        dr = float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
        tips = {l: float(np.linalg.norm(np.asarray(self.robot.get_T_world_frame(l))[:3, 3] - target.links[l]))
                for l in self.fingertips if l in target.links}
        return dp, dr, tips

    def _converged(self, dp: float, dr: float, tips: dict[str, float]) -> bool:
        c = self.config
        return dp <= c.palm_position_tol and dr <= c.palm_orientation_tol_deg and all(
            e <= c.fingertip_tol for e in tips.values())

    def seeds(self, target: IKTarget, current: np.ndarray) -> list[tuple[str, np.ndarray]]:
        hand_idx = [self.joint_names.index(n) for n in self.hand_joints]
        arm_idx = [self.joint_names.index(n) for n in self.arm_joints]

        def with_fingers(q: np.ndarray) -> np.ndarray:
            q = q.copy()
            if target.hand_joints is not None:
                q[hand_idx] = target.hand_joints
            return np.clip(q, self.lower, self.upper)

        out = [("current", with_fingers(current)), ("home", with_fingers(self.home))]
        for k in range(self.config.restarts):
            q = with_fingers(current)
            q[arm_idx] += self._rng.uniform(-self.config.restart_noise, self.config.restart_noise, len(arm_idx))
            out.append((f"restart{k + 1}", np.clip(q, self.lower, self.upper)))
        return out

    def solve(self, target: IKTarget, current: np.ndarray) -> IKResult:
        start = time.perf_counter()
        current = np.asarray(current, dtype=float)
        precheck = self._precheck(target)
        if precheck:
            return IKResult(current.copy(), False, precheck, float("inf"), float("inf"), {}, float("inf"), "", 0,
                            time.perf_counter() - start)
        best, iterations = None, 0
        # the posture pulls joints no task constrains: the arm to where it is, the fingers to the grasp's
        posture = self.seeds(target, current)[0][1]
        for name, seed in self.seeds(target, current):
            self.model.set_joints(seed)
            solver = self._build(target, posture)
            for _ in range(self.config.iterations):
                try:
                    solver.solve(True)
                except RuntimeError:  # infeasible QP: the seed violates a hard constraint (in collision)
                    break
                self.robot.update_kinematics()
                iterations += 1
                dp, dr, tips = self.errors(target)
                if self._converged(dp, dr, tips):
                    break
            dp, dr, tips = self.errors(target)
            score = dp + np.radians(dr) * 0.1 + sum(tips.values())
            q = self.model.joints()
            candidate = (score, name, q, dp, dr, tips, self.min_clearance())
            if best is None or score < best[0]:
                best = candidate
            if self._converged(dp, dr, tips):
                break
        score, name, q, dp, dr, tips, clearance = best
        self.model.set_joints(q)
        converged = self._converged(dp, dr, tips)
        reason = "" if converged else self._reason(q, dp, dr, clearance)
        return IKResult(q, converged, reason, dp, dr, tips, clearance, name, iterations, time.perf_counter() - start)

    def _precheck(self, target: IKTarget) -> str:
        palm = np.asarray(target.palm, dtype=float)
        if palm.shape != (4, 4) or not np.isfinite(palm).all():
            return "unreachable: palm target is not a finite 4x4 pose"
        distance = float(np.linalg.norm(palm[:3, 3] - self._shoulder))
        if distance > self.config.reach:
            return f"unreachable: palm target {distance:.2f} m from the shoulder (reach {self.config.reach} m)"
        low = min([palm[2, 3], *[float(np.asarray(p)[2]) for p in target.links.values()]])
        if low < 0.0:
            return f"collision: target {-low * 1e3:.0f} mm inside the table"
        return ""

    def _reason(self, q: np.ndarray, dp: float, dr: float, clearance: float) -> str:
        at_limit = [n for n, v, lo, hi in zip(self.joint_names, q, self.lower, self.upper)
                    if min(v - lo, hi - v) < 1e-3]
        if clearance <= self.config.collision_margin + 1e-4:
            return f"collision: {clearance * 1e3:.1f} mm clearance (margin {self.config.collision_margin * 1e3:.0f} mm)"
        if at_limit:
            return f"joint_limit: {', '.join(at_limit)} at a limit (palm off by {dp * 1e3:.1f} mm, {dr:.1f} deg)"
        return f"unreachable: palm off by {dp * 1e3:.1f} mm, {dr:.1f} deg"


@dataclass(frozen=True)
class RankedGrasp:
    index: int
    """Position in the candidate list."""
    result: IKResult
    score: float
    """Lower is better; inf for infeasible candidates."""
    why: str
    """The terms of the score, or why the candidate was dropped (logged)."""


@dataclass(frozen=True)
class RankingWeights:
    residual: float = 100.0
    """per metre of palm + worst fingertip residual"""
    limit_margin: float = 1.0
    """per radian below `margin_floor` of the smallest distance to a joint limit"""
    margin_floor: float = 0.2
    motion: float = 0.1
    """per radian of joint-space distance from the current configuration"""


def rank_grasps(ik: WholeBodyIK, candidates: list[IKTarget], current: np.ndarray,
                weights: RankingWeights = RankingWeights()) -> list[RankedGrasp]:
    """Solve every candidate; feasible ones first, best first, each with the reasons for its score."""
    ranked = []
    for i, target in enumerate(candidates):
        r = ik.solve(target, current)
        if not r.converged:
            ranked.append(RankedGrasp(i, r, float("inf"), f"infeasible: {r.reason}"))
            continue
        residual = r.palm_error_m + r.max_fingertip_error
        margin = float(np.min(np.minimum(r.joints - ik.lower, ik.upper - r.joints)))
        motion = float(np.linalg.norm(r.joints - current))
        terms = (weights.residual * residual, weights.limit_margin * max(0.0, weights.margin_floor - margin),
                 weights.motion * motion)
        ranked.append(RankedGrasp(i, r, float(sum(terms)),
                                  f"residual {residual * 1e3:.2f} mm, limit margin {margin:.2f} rad, "
                                  f"motion {motion:.2f} rad (seed {r.seed})"))
    return sorted(ranked, key=lambda g: (g.score, g.index))
