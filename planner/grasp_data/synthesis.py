"""Grasp synthesis by batched, differentiable optimisation in the manner of
DexGraspNet (Wang et al. 2023), for any hand of the robot model layer.

Energy per hand (DexGraspNet's recipe, weights in `SynthesisConfig`):

    E = E_fc + 100 E_dis + 100 E_pen + 10 E_spen + E_joints (+ 100 E_table)

- E_fc: squared net wrench of unit normal forces at 4 contact points chosen
  among the hand's contact candidates (each resampled with probability 0.5 per
  step); torques about the object origin.
- E_dis: distance of those contacts to the object surface.
- E_pen: object surface points inside the hand (hand SDF) plus hand surface
  points inside the object (object SDF).
- E_spen: keypoints of different, non-adjacent links closer than 2 cm.
- E_joints: joint-limit violation.
- E_table: hand surface below the table the object rests on (table-top bias).

Update: an annealed, Metropolis-adjusted gradient step with per-candidate
RMSProp normalisation (a batch-shared RMS lets a few buried hands stall
everyone). DexGraspNet's 6,000-iteration schedule (step 0.005 decaying x0.95
every 50 iterations, temperature 18 decaying x0.95 every 30) is compressed
proportionally when running fewer iterations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from pytorch_kinematics.transforms import matrix_to_rotation_6d, rotation_6d_to_matrix
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from core.objects import ObjectShape, surface_points, triangle_mesh
from core.pointcloud import gather_points
from core.robots.hand_model import HandModel, SelfPenetration
from planner.grasp_data.object_field import ObjectField

REFERENCE_ITERATIONS = 6000  # DexGraspNet's schedule, which decay periods are relative to


@dataclass(frozen=True)
class SynthesisConfig:
    batch: int = 64
    iterations: int = 300
    contacts: int = 4
    switch_probability: float = 0.05
    """DexGraspNet: 0.5 per contact per step with 6,000 steps. A switch rides on the
    same Metropolis test as the pose step, so with few steps frequent switches
    veto most pose steps and the hands stall (measured: 0.05 passes more)."""
    step_size: float = 0.005
    step_decay: float = 0.95
    step_period: int = 50  # at REFERENCE_ITERATIONS
    temperature: float = 18.0
    temperature_decay: float = 0.95
    temperature_period: int = 30  # at REFERENCE_ITERATIONS
    rms_decay: float = 0.98
    w_dis: float = 100.0
    w_pen: float = 100.0
    w_spen: float = 10.0
    w_joints: float = 1.0
    w_table: float = 100.0
    self_penetration_margin: float = 0.02
    contact_tolerance: float = 0.001  # m of hand-in-object depth that costs nothing
    object_points: int = 256
    # initialisation
    distance: tuple[float, float] = (0.03, 0.07)
    """Palm distance from the object's convex hull at the start (m). DexGraspNet
    uses 0.2-0.3 with 6,000 iterations; a compressed schedule starts closer."""
    jitter_deg: float = 30.0
    min_approach_z: float = 0.0
    """Lowest z of the outward hull normal where hands start: 0 = upper hemisphere
    of the resting pose (what a table-top arm reaches); -1 = all around."""
    preshape: float = 0.25
    """Initial flexion as a fraction of each flexing joint's range beyond home."""
    seed: int = 0


@dataclass(frozen=True)
class SynthesisResult:
    wrist: torch.Tensor  # (B, 4, 4) hand root in the object frame
    joints: torch.Tensor  # (B, n)
    energy: torch.Tensor  # (B,)
    terms: dict[str, torch.Tensor]  # (B,) each, unweighted


def net_wrench_energy(points: torch.Tensor, normals: torch.Tensor) -> torch.Tensor:
    """E_fc for contacts (..., K, 3) with outward unit normals: the squared net wrench of unit forces pushing
    into the object at each contact (torques about the object frame's origin); 0 for a balanced grip."""
    force = -normals
    wrench = torch.cat([force.sum(-2), torch.cross(points, force, dim=-1).sum(-2)], dim=-1)
    return wrench.square().sum(-1)


class GraspSynthesizer:
    def __init__(self, hand: HandModel, config: SynthesisConfig = SynthesisConfig()):
        self.hand, self.config = hand, config
        self.dtype = hand.dtype
        kin = hand.kinematics
        self.lower, self.upper = kin.lower, kin.upper
        home = torch.tensor(kin.assembly.home(), dtype=self.dtype)
        self.home = home
        self.flexing = hand.flexing
        self.self_penetration = SelfPenetration(hand, config.self_penetration_margin)
        self.palm_index = hand.link_names.index(kin.assembly.palm_link)
        palm_cfg = kin.assembly.hand.config.contact.links[kin.assembly.palm_link]
        self.palm_normal = torch.tensor(palm_cfg, dtype=self.dtype)  # palm link frame

    # --- initialisation ---------------------------------------------------------

    def initial_state(self, shape: ObjectShape, generator: np.random.Generator):
        cfg = self.config
        vertices, _ = triangle_mesh(shape)
        hull = ConvexHull(vertices)
        eq = hull.equations
        up = eq[:, 2] >= cfg.min_approach_z
        if not up.any():
            raise ValueError(f"{shape.name}: no hull facet faces the allowed approach directions")
        facets = np.flatnonzero(up)
        areas = np.array([_triangle_area(vertices[hull.simplices[f]]) for f in facets])
        chosen = generator.choice(facets, size=cfg.batch, p=areas / areas.sum())
        a, b = generator.uniform(size=(2, cfg.batch))
        flip = a + b > 1
        a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
        tri = vertices[hull.simplices[chosen]]
        points = tri[:, 0] + a[:, None] * (tri[:, 1] - tri[:, 0]) + b[:, None] * (tri[:, 2] - tri[:, 0])
        normals = eq[chosen, :3]
        distance = generator.uniform(*cfg.distance, size=cfg.batch)
        palm_pos = points + normals * distance[:, None]

        # palm normal (link frame) along -n, random spin about it, then jitter within jitter_deg
        palm_rest = self.hand.link_poses(self.home[None], torch.eye(4, dtype=self.dtype)[None])[0, self.palm_index]
        palm_normal_root = (palm_rest[:3, :3] @ self.palm_normal).numpy()
        rots = []
        for n in normals:
            align, _ = Rotation.align_vectors([-n], [palm_normal_root])
            spin = Rotation.from_rotvec(-n * generator.uniform(0, 2 * np.pi))
            axis = generator.normal(size=3)
            jitter = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(cfg.jitter_deg) * generator.uniform())
            rots.append((jitter * spin * align).as_matrix())
        rot = torch.as_tensor(np.stack(rots), dtype=self.dtype)
        # wrist so that the palm's front face centre sits at palm_pos
        palm_face = palm_rest[:3, 3] + palm_rest[:3, :3] @ self._palm_face_offset()
        translation = torch.as_tensor(palm_pos, dtype=self.dtype) - (rot @ palm_face)

        u = torch.as_tensor(generator.uniform(size=(cfg.batch, len(self.home))), dtype=self.dtype)
        flex = self.home + cfg.preshape * u * (self.upper - self.home)
        side = self.home + 0.1 * (2 * u - 1) * (self.upper - self.lower) / 2
        q = torch.where(self.flexing, flex, side).clamp(self.lower, self.upper)
        contacts = torch.as_tensor(generator.integers(0, len(self.hand.contact_points), size=(cfg.batch, cfg.contacts)))
        return translation, matrix_to_rotation_6d(rot), q, contacts

    def _palm_face_offset(self) -> torch.Tensor:
        """Centre of the palm's palmar face in the palm link frame."""
        pts = self.hand.link_points[self.palm_index]
        along = pts @ self.palm_normal
        return pts[along >= along.max() - 2e-3].mean(0)

    # --- energy -----------------------------------------------------------------

    def energy(self, translation, rot6d, q, contacts, field: ObjectField, object_points, table_z):
        cfg = self.config
        wrist = torch.zeros(q.shape[0], 4, 4, dtype=self.dtype)
        wrist[:, :3, :3] = rotation_6d_to_matrix(rot6d)
        wrist[:, :3, 3] = translation
        wrist[:, 3, 3] = 1.0
        poses = self.hand.link_poses(q, wrist)
        candidates = self.hand.contact_candidates(poses)  # (B, C, 3)
        x = gather_points(candidates, contacts)  # (B, K, 3)
        d = field.sdf(x)
        e_fc = net_wrench_energy(x, field.normals(x).detach())
        e_dis = d.abs().sum(-1)
        e_pen_obj = (-self.hand.signed_distance(object_points.expand(q.shape[0], -1, -1), poses)).clamp(min=0).sum(-1)
        surface = self.hand.surface_points(poses)
        # hand surface inside the object beyond a contact tolerance (contacts touch; the harness gate is 5 mm)
        e_pen_hand = (-field.sdf(surface) - cfg.contact_tolerance).clamp(min=0).sum(-1)
        e_pen = e_pen_obj + e_pen_hand
        e_spen = self.self_penetration(poses)
        e_joints = ((q - self.upper).clamp(min=0) + (self.lower - q).clamp(min=0)).sum(-1)
        e_table = (table_z - surface[..., 2]).clamp(min=0).sum(-1)
        total = e_fc + cfg.w_dis * e_dis + cfg.w_pen * e_pen + cfg.w_spen * e_spen + cfg.w_joints * e_joints + cfg.w_table * e_table
        terms = dict(fc=e_fc, dis=e_dis, pen=e_pen, spen=e_spen, joints=e_joints, table=e_table)
        return total, terms, wrist

    # --- optimisation -----------------------------------------------------------

    def synthesize(self, shape: ObjectShape, field: ObjectField | None = None, progress=None) -> SynthesisResult:
        cfg = self.config
        rng = np.random.default_rng(cfg.seed)
        torch_gen = torch.Generator().manual_seed(cfg.seed)
        field = field or ObjectField(shape, dtype=self.dtype)
        object_points = torch.as_tensor(surface_points(shape, cfg.object_points, seed=cfg.seed)[0], dtype=self.dtype)[None]
        table_z = -shape.half_height()
        translation, rot6d, q, contacts = self.initial_state(shape, rng)
        state = [translation, rot6d, q]
        scale = REFERENCE_ITERATIONS / cfg.iterations
        ema = [torch.zeros_like(s) for s in state]

        def evaluate(st, c):
            st = [s.detach().requires_grad_() for s in st]
            energy, terms, wrist = self.energy(*st, c, field, object_points, table_z)
            grads = torch.autograd.grad(energy.sum(), st)
            return st, energy.detach(), grads, terms, wrist

        state, energy, grads, terms, wrist = evaluate(state, contacts)
        for it in range(cfg.iterations):
            step = cfg.step_size * cfg.step_decay ** int(it * scale // cfg.step_period)
            temperature = cfg.temperature * cfg.temperature_decay ** int(it * scale // cfg.temperature_period)
            proposal = []
            for i, (x, g) in enumerate(zip(state, grads)):
                ema[i] = cfg.rms_decay * ema[i] + (1 - cfg.rms_decay) * g.square()  # per candidate
                proposal.append(x.detach() - step * g / (ema[i].sqrt() + 1e-6))
            switch = torch.rand(contacts.shape, generator=torch_gen) < cfg.switch_probability
            new_contacts = torch.where(
                switch, torch.randint(0, len(self.hand.contact_points), contacts.shape, generator=torch_gen), contacts)
            new_state, new_energy, new_grads, new_terms, new_wrist = evaluate(proposal, new_contacts)
            accept = torch.rand(energy.shape, generator=torch_gen, dtype=self.dtype) < torch.exp(
                ((energy - new_energy) / temperature).clamp(max=0.0))
            a = accept[:, None]
            state = [torch.where(a, n, o.detach()) for n, o in zip(new_state, state)]
            grads = [torch.where(a, n, o) for n, o in zip(new_grads, grads)]
            contacts = torch.where(a, new_contacts, contacts)
            energy = torch.where(accept, new_energy, energy)
            terms = {k: torch.where(accept, new_terms[k].detach(), terms[k].detach()) for k in terms}
            wrist = torch.where(accept[:, None, None], new_wrist.detach(), wrist.detach())
            if progress is not None:
                progress(it)
        return SynthesisResult(wrist=wrist.detach(), joints=state[2].detach(), energy=energy, terms=terms)


def _triangle_area(tri: np.ndarray) -> float:
    return float(0.5 * np.linalg.norm(np.cross(tri[1] - tri[0], tri[2] - tri[0])))
