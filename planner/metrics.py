"""Grasp-quality and diversity metrics shared by every grasp model and benchmark.

Quality follows DGTR (Sec. 4.1) and its evaluation code (`utils/eval_utils.py`,
`config/test_default.yaml`: mu 1, 8 cone edges, torque scale 10, 1 cm contact
threshold, 5 mm penetration threshold): Ferrari-Canny Q1 over one contact per
hand link, the maximal penetration of object points into the hand, valid Q1,
the non-penetration and torque-balance ratios. Diversity: T(R,O)'s joint
standard deviation (Sec. IV-A) and DGTR's occupancy proportions delta_t,
delta_r, delta_q.

Conventions: everything is in the object frame (object at the origin, metres,
radians); object normals given to this module point out of the object; contact
normals returned and taken here point into the object (the direction the
finger pushes). Single-grasp functions take numpy arrays; only the hand model
queries use torch.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import ArrayLike
from scipy.spatial import ConvexHull, QhullError, cKDTree
from scipy.spatial.transform import Rotation

from core.robots.hand_model import HandModel

CONTACT_THRESHOLD = 0.01  # m, DGTR / DexGraspNet contact distance
MAX_PENETRATION = 0.005  # m, DGTR's valid-Q1 and non-penetration threshold
OCCUPANCY_BINS = 16  # DGTR's xi
_Q1_TOL = 1e-10  # an origin closer than this to a facet is on the boundary: no force closure
_CHUNK = 32  # grasps per hand-model query, bounds the (B, primitives, N, 3) SDF tensor


# --- Ferrari-Canny Q1 -----------------------------------------------------------


def _tangent_basis(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """DGTR's tangent frame per normal: u = (-n_y, n_x, 0) (or x when n is along z),
    v = u x n. Kept identical so that the 8 cone edges, hence Q1, match DGTR's."""
    u = np.stack([-normals[:, 1], normals[:, 0], np.zeros(len(normals))], axis=1)
    along_z = np.linalg.norm(u, axis=1) <= 1e-8
    u[along_z] = (1.0, 0.0, 0.0)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u, np.cross(u, normals)


def contact_wrenches(
    contacts: ArrayLike,
    normals: ArrayLike,
    friction: float = 1.0,
    cone_edges: int = 8,
    torque_scale: float = 10.0,
    centre: ArrayLike = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """(K * cone_edges, 6) primitive wrenches [f, torque_scale * (p - centre) x f].

    Each edge is f = n + mu (cos t u + sin t v) with a unit normal component: the
    linearised friction cone with the normal force bounded by 1 (Ferrari-Canny's
    L1 grasp), exactly as DGTR builds it. `normals` (K, 3) point into the object.
    """
    p = np.asarray(contacts, dtype=float).reshape(-1, 3)
    n = np.asarray(normals, dtype=float).reshape(-1, 3)
    if p.shape != n.shape:
        raise ValueError(f"contacts {p.shape} and normals {n.shape} differ")
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    u, v = _tangent_basis(n)
    theta = np.linspace(0.0, 2.0 * np.pi, cone_edges, endpoint=False)[:, None, None]
    forces = (n + friction * (np.cos(theta) * u + np.sin(theta) * v)).reshape(-1, 3)  # edge-major
    arms = np.tile(p - np.asarray(centre, dtype=float), (cone_edges, 1))
    return np.concatenate([forces, torque_scale * np.cross(arms, forces)], axis=1)


def q1_epsilon(
    contacts: ArrayLike,
    normals: ArrayLike,
    friction: float = 1.0,
    cone_edges: int = 8,
    torque_scale: float = 10.0,
    centre: ArrayLike = (0.0, 0.0, 0.0),
) -> float:
    """Ferrari-Canny epsilon: radius of the largest origin-centred ball inside the
    convex hull of the primitive contact wrenches (`contact_wrenches`).

    contacts (K, 3) on the object surface, normals (K, 3) pointing into the object
    (the pushing direction; flipping all normals at once gives the same value,
    since it maps the wrench set to its mirror image -W). Torques are about
    `centre` (the object origin) times `torque_scale`. 0 without force closure
    (origin not strictly inside the hull), for fewer than 2 contacts, non-finite
    input, or a flat wrench set (rank < 6, e.g. two point contacts, which cannot
    resist torque about the line through them). Unlike DGTR's loop, which starts
    from 1, the value is not capped at 1.
    """
    p = np.asarray(contacts, dtype=float).reshape(-1, 3)
    n = np.asarray(normals, dtype=float).reshape(-1, 3)
    if p.shape != n.shape:
        raise ValueError(f"contacts {p.shape} and normals {n.shape} differ")
    if len(p) < 2 or not (np.isfinite(p).all() and np.isfinite(n).all()) or (np.linalg.norm(n, axis=1) == 0).any():
        return 0.0  # DGTR returns 0 for NaN contacts; one contact never balances
    wrenches = contact_wrenches(p, n, friction, cone_edges, torque_scale, centre)
    try:
        hull = ConvexHull(wrenches)
    except QhullError:
        # Qhull cannot build a 6-D hull from a flat (or too small) point set; a set
        # of rank < 6 has empty interior, so no ball fits: no force closure.
        return 0.0
    # equations: unit outward normal a and offset b with a.x + b <= 0 inside, so
    # the origin's distance to facet i is -b_i, positive iff the origin is inside it.
    depth = float(-hull.equations[:, -1].max())
    return depth if depth > _Q1_TOL else 0.0


def q1_valid(q1: float, penetration: float, max_penetration: float = MAX_PENETRATION) -> float:
    """DGTR's valid Q1: Q1 counts only when the maximal penetration is below 5 mm, else 0."""
    return float(q1) if penetration < max_penetration else 0.0


# --- contacts and penetration from the hand model --------------------------------


def _as_batch(hand_model: HandModel, joints: ArrayLike, wrist_poses: ArrayLike) -> tuple[torch.Tensor, torch.Tensor]:
    q = torch.as_tensor(np.asarray(joints, dtype=float), dtype=hand_model.dtype, device=hand_model.device)
    w = torch.as_tensor(np.asarray(wrist_poses, dtype=float), dtype=hand_model.dtype, device=hand_model.device)
    q, w = q.reshape(-1, hand_model.dof), w.reshape(-1, 4, 4)
    if len(q) != len(w):
        raise ValueError(f"{len(q)} joint vectors but {len(w)} wrist poses")
    return q, w


@torch.no_grad()
def _contacts_batch(
    hand_model: HandModel,
    q: torch.Tensor,
    wrist: torch.Tensor,
    tree: cKDTree,
    object_points: np.ndarray,
    object_normals: np.ndarray,
    threshold: float,
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(contacts, inward normals, link indices) per grasp; see `grasp_contacts`."""
    poses = hand_model.link_poses(q, wrist)
    n_links, per_link = hand_model.link_points.shape[:2]
    hand = hand_model.surface_points(poses).cpu().numpy().reshape(-1, 3)  # (B * L * n, 3)
    dist, idx = tree.query(hand)
    # Sign from the outward normal of the nearest object point (right for a densely
    # sampled closed surface): hand points inside the object rank closer than any
    # point outside, like DGTR's argmax of the signed mesh distance, so a deeply
    # penetrating link still counts as a contact.
    outside = np.einsum("ij,ij->i", hand - object_points[idx], object_normals[idx]) >= 0
    signed = np.where(outside, dist, -dist).reshape(len(q), n_links, per_link)
    idx = idx.reshape(len(q), n_links, per_link)
    best = signed.argmin(-1)  # DGTR's per-link "nms": the link's point nearest the object
    out = []
    for b in range(len(q)):
        nearest = signed[b, np.arange(n_links), best[b]]
        links = np.flatnonzero(nearest < threshold)
        obj = idx[b, links, best[b, links]]
        # The force acts at the object's surface point, pushing along -outward normal.
        out.append((object_points[obj], -object_normals[obj], links))
    return out


def _object_cloud(object_points: ArrayLike, object_normals: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    pts = np.asarray(object_points, dtype=float).reshape(-1, 3)
    nrm = np.asarray(object_normals, dtype=float).reshape(-1, 3)
    if pts.shape != nrm.shape or len(pts) == 0:
        raise ValueError(f"object points {pts.shape} and normals {nrm.shape} must be the same non-empty (N, 3)")
    return pts, nrm / np.linalg.norm(nrm, axis=1, keepdims=True)


def grasp_contacts(
    hand_model: HandModel,
    joints: ArrayLike,
    wrist_pose: ArrayLike,
    object_points: ArrayLike,
    object_normals: ArrayLike,
    threshold: float = CONTACT_THRESHOLD,
    *,
    return_links: bool = False,
) -> tuple[np.ndarray, np.ndarray] | tuple[np.ndarray, np.ndarray, np.ndarray]:
    """DGTR's contact selection: at most one contact per hand link.

    For each link, its surface sample (`hand_model.link_points`) nearest the object
    cloud; if that distance is below `threshold` (or the point is inside the
    object), the contact is the nearest object point and its normal the object's
    outward normal there, flipped to point into the object. Joints (n,) in config
    order, wrist_pose (4, 4) in the object frame, object_points / object_normals
    (N, 3) with outward normals. Returns contacts (K, 3), normals (K, 3) (and the
    link indices (K,) into `hand_model.link_names` with return_links).
    """
    pts, nrm = _object_cloud(object_points, object_normals)
    q, w = _as_batch(hand_model, joints, wrist_pose)
    if len(q) != 1:
        raise ValueError("grasp_contacts takes one grasp; use evaluate_quality for a batch")
    contacts, normals, links = _contacts_batch(hand_model, q, w, cKDTree(pts), pts, nrm, threshold)[0]
    return (contacts, normals, links) if return_links else (contacts, normals)


@torch.no_grad()
def max_penetration(hand_model: HandModel, joints: ArrayLike, wrist_pose: ArrayLike, object_points: ArrayLike) -> float:
    """DGTR's Pen.: the deepest object surface point inside the hand (m, >= 0),
    from the hand's analytic signed distance. Only this direction, as DGTR; the
    twin harness also checks hand points inside the object."""
    q, w = _as_batch(hand_model, joints, wrist_pose)
    if len(q) != 1:
        raise ValueError("max_penetration takes one grasp; use evaluate_quality for a batch")
    return float(hand_model.penetration_depth(q, w, object_points)[0])


# --- batch summary ---------------------------------------------------------------


@dataclass(frozen=True)
class GraspQuality:
    """Per-grasp values (G,) and DGTR's aggregates over one batch (ratios in [0, 1])."""

    q1: np.ndarray  # raw Ferrari-Canny epsilon
    penetration: np.ndarray  # maximal penetration depth, m
    valid_q1: np.ndarray  # q1 where penetration < max_penetration, else 0
    mean_q1: float  # DGTR's "Mean Q1": mean of valid_q1 (zeros included)
    mean_penetration: float  # DGTR's "Pen.": mean of the per-grasp maximal depth, m
    non_penetration_ratio: float  # eta_np: share with penetration < max_penetration
    torque_balance_ratio: float  # eta_tb: share with raw Q1 > 0
    success_rate: float | None  # eta_success, when success flags are given


def summarize_quality(
    q1: ArrayLike,
    penetration: ArrayLike,
    success: ArrayLike | None = None,
    max_penetration: float = MAX_PENETRATION,
) -> GraspQuality:
    """Aggregate per-grasp Q1 and penetration (G,) into a `GraspQuality`.

    eta_tb uses the raw Q1, not the valid one: DGTR's Table 3 reports eta_tb 96.8 %
    with eta_np 7.7 %, impossible if penetrating grasps were zeroed first.
    """
    q1 = np.asarray(q1, dtype=float).reshape(-1)
    pen = np.asarray(penetration, dtype=float).reshape(-1)
    if len(q1) == 0 or len(q1) != len(pen):
        raise ValueError(f"need the same non-zero number of q1 ({len(q1)}) and penetration ({len(pen)}) values")
    ok = pen < max_penetration
    valid = np.where(ok, q1, 0.0)
    rate = None
    if success is not None:
        flags = np.asarray(success, dtype=bool).reshape(-1)
        if len(flags) != len(q1):
            raise ValueError(f"{len(flags)} success flags for {len(q1)} grasps")
        rate = float(flags.mean())
    return GraspQuality(
        q1=q1, penetration=pen, valid_q1=valid,
        mean_q1=float(valid.mean()), mean_penetration=float(pen.mean()),
        non_penetration_ratio=float(ok.mean()), torque_balance_ratio=float((q1 > 0).mean()),
        success_rate=rate,
    )


def evaluate_quality(
    hand_model: HandModel,
    joints: ArrayLike,
    wrist_poses: ArrayLike,
    object_points: ArrayLike,
    object_normals: ArrayLike,
    success: ArrayLike | None = None,
    *,
    friction: float = 1.0,
    cone_edges: int = 8,
    torque_scale: float = 10.0,
    contact_threshold: float = CONTACT_THRESHOLD,
    max_penetration: float = MAX_PENETRATION,
) -> GraspQuality:
    """Q1 and penetration of G grasps of one object: joints (G, n), wrist_poses
    (G, 4, 4) in the object frame, object cloud (N, 3) with outward normals,
    optional success flags (G,) (e.g. from the twin harness). Per grasp, the same
    values as `q1_epsilon(*grasp_contacts(...))` and `max_penetration(...)`; the
    hand model is queried in chunks of grasps. Diversity of the successful
    grasps: `joint_std(joints[success])`.
    """
    pts, nrm = _object_cloud(object_points, object_normals)
    q, w = _as_batch(hand_model, joints, wrist_poses)
    tree = cKDTree(pts)
    q1, pen = np.zeros(len(q)), np.zeros(len(q))
    for start in range(0, len(q), _CHUNK):
        sl = slice(start, start + _CHUNK)
        contacts = _contacts_batch(hand_model, q[sl], w[sl], tree, pts, nrm, contact_threshold)
        q1[sl] = [q1_epsilon(c, n, friction, cone_edges, torque_scale) for c, n, _ in contacts]
        pen[sl] = hand_model.penetration_depth(q[sl], w[sl], pts)
    return summarize_quality(q1, pen, success, max_penetration)


# --- diversity -------------------------------------------------------------------


def joint_std(joints: ArrayLike) -> float:
    """T(R,O)'s diversity (rad): the standard deviation of each joint across the
    grasps (population std, ddof 0; the paper does not say), averaged over joints.
    Pass the successful grasps only, as T(R,O) does."""
    q = np.asarray(joints, dtype=float)
    if q.ndim != 2 or len(q) == 0:
        raise ValueError(f"joints must be (G, n) with G >= 1, got {q.shape}")
    # Shifting by the first grasp leaves the std unchanged but makes identical grasps
    # exactly 0 (no rounding in the mean) and avoids cancellation for large offsets.
    return float((q - q[0]).std(axis=0).mean())


def fibonacci_directions(count: int) -> np.ndarray:
    """(count, 3) near-uniform unit vectors (Fibonacci / golden-angle sphere), DGTR's delta_t bins."""
    i = np.arange(count) + 0.5
    z = 1.0 - 2.0 * i / count
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    r = np.sqrt(1.0 - z**2)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _occupancy(values: np.ndarray, lower: np.ndarray, upper: np.ndarray, bins: int) -> float:
    """Mean over columns of (occupied bins / bins), each column of values (G, D) cut
    into `bins` equal bins over [lower, upper] (out-of-range values clip to the end bins)."""
    span = np.where(upper > lower, upper - lower, 1.0)
    idx = np.clip(np.floor((values - lower) / span * bins), 0, bins - 1).astype(np.int64)
    return float(np.mean([len(np.unique(col)) for col in idx.T]) / bins)


def occupancy_deltas(
    wrist_translations: ArrayLike,
    wrist_rotations: ArrayLike,
    joints: ArrayLike,
    bins: int = OCCUPANCY_BINS,
    *,
    joint_limits: ArrayLike | None = None,
    euler: str = "xyz",
) -> dict[str, float]:
    """DGTR's occupancy proportions (Sec. 4.1) of G grasps of one object, as
    fractions in [1/bins, 1] (the paper prints percent).

    delta_t: `bins` Fibonacci directions on the unit sphere; each grasp goes to the
      direction of highest cosine similarity with its wrist translation (object
      frame, object centred at the origin); occupied directions / bins.
    delta_r: the rotations (G, 3, 3) or axis-angle (G, 3) as Euler angles
      (`euler`, scipy's extrinsic "xyz" by default; the paper names no convention),
      each angle cut into `bins` over its range ([-pi, pi], [-pi/2, pi/2] or [0, pi]
      for proper Euler sequences, [-pi, pi]);
      occupied bins / bins per angle, averaged over the three angles.
    delta_q: the same per joint over `joint_limits` (n, 2), averaged over joints.
      Pass the hand's limits (`hand_model.kinematics.lower / upper`), as DGTR's
      joint statistics do; without them every joint is cut over [-pi, pi].
    Per-dimension averaging is what the paper's numbers imply: one grasp per
    object (DDG, Table 1) scores 6.25 % = 1/16 on all three, where a joint grid
    over the dimensions would give 1/16^3.
    """
    t = np.asarray(wrist_translations, dtype=float).reshape(-1, 3)
    r = np.asarray(wrist_rotations, dtype=float)
    q = np.asarray(joints, dtype=float)
    q = q.reshape(len(q), -1)
    if len(t) == 0 or not (len(t) == len(r) == len(q)):
        raise ValueError(f"need the same non-zero number of translations ({len(t)}), rotations ({len(r)}), joints ({len(q)})")

    directions = fibonacci_directions(bins)
    unit = t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)  # a zero translation goes to bin 0
    delta_t = len(np.unique((unit @ directions.T).argmax(1))) / bins

    rot = Rotation.from_matrix(r) if r.shape[1:] == (3, 3) else Rotation.from_rotvec(r.reshape(-1, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock: the angles are still a valid bin key
        angles = rot.as_euler(euler)
    # scipy's second angle: [-pi/2, pi/2] for Tait-Bryan sequences, [0, pi] for proper Euler ("zyz").
    middle = (0.0, np.pi) if euler[0].lower() == euler[2].lower() else (-np.pi / 2, np.pi / 2)
    delta_r = _occupancy(angles, np.array([-np.pi, middle[0], -np.pi]), np.array([np.pi, middle[1], np.pi]), bins)

    if joint_limits is None:
        lower, upper = np.full(q.shape[1], -np.pi), np.full(q.shape[1], np.pi)
    else:
        lim = np.asarray(joint_limits, dtype=float).reshape(-1, 2)
        if len(lim) != q.shape[1]:
            raise ValueError(f"{len(lim)} joint limits for {q.shape[1]} joints")
        lower, upper = lim[:, 0], lim[:, 1]
    delta_q = _occupancy(q, lower, upper, bins)
    return {"delta_t": float(delta_t), "delta_r": delta_r, "delta_q": delta_q}
