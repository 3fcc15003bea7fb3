"""A solid for an object seen from one camera: what the planner can simulate a grasp on before executing it.

One view shows the object's near side (and, from above, its top); the rest is guessed with the symmetry
prior of shape completion (Bohg et al., "Mind the gap", ICRA 2011): most household objects are mirror
symmetric about a vertical plane, here a plane across the line of sight, half the object's depth behind its
nearest visible point (the depth at least its width). The visible points, their mirror image, and both dropped onto the table they
stand on, wrapped in their convex hull: a closed, convex, slightly generous solid. Checked on the pipeline's
own candidates (bench/candidate_lifts.py), a lift simulated on this hull predicts the lift on the true object
with an ROC AUC of 0.86. A concave object (a hammer lying down) is completed as two convex parts instead
(`view_parts`), and a ball as a ball (`resting_sphere`): the hull of its cap, flat where it was dropped onto
the table, stands still where the ball rolls.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError


def view_hull(points: np.ndarray, camera: np.ndarray, table_z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """points (N, 3) of one object in the base frame (z up, the table at `table_z`), camera (3,) the camera's
    position in that frame -> (vertices (V, 3), triangles (F, 3)) of the completed solid, wound outward."""
    return convex_hull(completed_points(points, camera, table_z))


def view_parts(points: np.ndarray, camera: np.ndarray, table_z: float = 0.0,
               concavity: float = 1.15) -> list[tuple[np.ndarray, np.ndarray]]:
    """The completed solid as convex parts: one (the view hull) for a convex object, two for one whose hull
    would bridge a concavity (a hammer lying on the table: the hull fills the corners between head and
    handle, fingers close on solid that is not there). The completed points are split in two across the
    table (k-means on x, y); the split is kept when the one hull's volume exceeds the two parts' by
    `concavity`: on the twin's first views every test object but the composites stays at or below 1.10, the
    composites are 1.17-1.29."""
    solid = completed_points(points, camera, table_z)
    whole = convex_hull(solid)
    label = _split_in_two(solid[:, :2])
    parts = [solid[label == k] for k in range(2)]
    if min(len(p) for p in parts) < 8:
        return [whole]
    try:
        hulls = [convex_hull(p) for p in parts]
    except QhullError:  # a flat part (all its points in one plane): keep the single hull
        return [whole]
    if _volume(*whole) <= concavity * sum(_volume(*h) for h in hulls):
        return [whole]
    return hulls


def completed_points(points: np.ndarray, camera: np.ndarray, table_z: float | None = 0.0) -> np.ndarray:
    """The visible points, their mirror image, and both dropped onto the table (`table_z` None: an object
    with nothing under it, no drop). The mirror plane stands across
    the line of sight, behind the nearest visible point by half the object's depth, the depth taken as at
    least its width across the line of sight: a round object shows only its front half (mirrored across the
    middle of what is seen, a bottle's hidden back came out 2 cm short - the side the arm approaches from),
    a box seen face-on shows no depth at all."""
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 4 or not np.isfinite(points).all():
        raise ValueError(f"a view hull needs at least 4 finite (N, 3) points, got {points.shape}")
    sight = points.mean(0) - np.asarray(camera, dtype=float)
    sight[2] = 0.0
    if np.linalg.norm(sight) < 1e-6:
        raise ValueError("the camera is straight above the object: no line of sight to mirror across")
    sight /= np.linalg.norm(sight)
    depth = points @ sight
    across = points[:, :2] @ np.array([-sight[1], sight[0]])
    middle = depth.min() + 0.5 * max(np.ptp(depth), np.ptp(across))
    mirrored = points - 2.0 * (depth - middle)[:, None] * sight
    solid = np.concatenate([points, mirrored])
    if table_z is None:
        return solid
    dropped = solid.copy()
    dropped[:, 2] = table_z
    return np.concatenate([solid, dropped])


def convex_hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, triangles) of the points' convex hull, wound outward."""
    hull = ConvexHull(points)
    used = np.unique(hull.simplices)
    index = np.full(len(points), -1)
    index[used] = np.arange(len(used))
    vertices, triangles = points[used], index[hull.simplices]
    normal = np.cross(vertices[triangles[:, 1]] - vertices[triangles[:, 0]], vertices[triangles[:, 2]] - vertices[triangles[:, 0]])
    inward = np.einsum("ij,ij->i", normal, vertices[triangles[:, 0]] - vertices.mean(0)) < 0
    triangles[inward] = triangles[inward][:, ::-1]
    return vertices, triangles


def _volume(vertices: np.ndarray, triangles: np.ndarray) -> float:
    a, b, c = (vertices[triangles[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _split_in_two(xy: np.ndarray, iterations: int = 20) -> np.ndarray:
    """0/1 labels of 2-means on the points, seeded at the two ends of their principal axis (deterministic)."""
    centre = xy.mean(0)
    axis = np.linalg.svd(xy - centre, full_matrices=False)[2][0]
    along = (xy - centre) @ axis
    centres = np.stack([centre + 0.5 * along.min() * axis, centre + 0.5 * along.max() * axis])
    label = np.zeros(len(xy), dtype=int)
    for _ in range(iterations):
        label = np.argmin(((xy[:, None] - centres[None]) ** 2).sum(-1), axis=1)
        if label.min() == label.max():
            break
        centres = np.stack([xy[label == k].mean(0) for k in range(2)])
    return label


def resting_sphere(points: np.ndarray, table_z: float = 0.0, tolerance: float = 0.002) -> tuple[np.ndarray, float] | None:
    """(centre (3,), radius) of the sphere resting on the table that the points of one view lie on, within
    `tolerance` (m, RMS), else None. A ball rolls where its convex view hull - flat where it was dropped onto
    the table - stands still, so a lift simulated on the hull misses how a push sends a ball away."""
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 10 or not np.isfinite(points).all():
        return None
    # |p - c|^2 = r^2 is linear in (c, r^2 - |c|^2): one least-squares solve
    a = np.column_stack([2.0 * points, np.ones(len(points))])
    solution, *_ = np.linalg.lstsq(a, (points**2).sum(1), rcond=None)
    centre = solution[:3]
    radius_sq = solution[3] + centre @ centre
    if radius_sq <= 0.0:
        return None
    radius = float(np.sqrt(radius_sq))
    residual = np.sqrt(np.mean((np.linalg.norm(points - centre, axis=1) - radius) ** 2))
    if residual > tolerance or abs(centre[2] - radius - table_z) > 2.5 * tolerance:
        return None
    return centre, radius
