"""Procedural graspable objects (about 4-15 cm, sized for a LEAP hand).

Families: box, cylinder, sphere, capsule (analytic: exact SDFs and collision),
ellipsoid, superquadric, bottle and mug-like solids of revolution, and simple
composites (mesh: watertight by construction, or by marching cubes on an exact
union SDF). Every object is built deterministically from a recipe (family +
parameters) and stored in its stable resting pose on a table: object frame at
the centroid, z up.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from core.objects import ObjectShape, cache_dir

FAMILIES = ("box", "cylinder", "sphere", "capsule", "ellipsoid", "superquadric", "bottle", "mug", "composite")
BUILDER_VERSION = 4  # bump when a mesh builder changes: cached meshes are keyed by it
UPRIGHT = {"bottle", "mug"}  # flat-bottomed: they stand on a table


@dataclass(frozen=True)
class ObjectRecipe:
    id: str
    family: str
    params: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"id": self.id, "family": self.family, "params": self.params}


def random_recipe(family: str, rng: np.random.Generator, object_id: str) -> ObjectRecipe:
    u = lambda lo, hi: round(float(rng.uniform(lo, hi)), 4)  # noqa: E731
    if family == "box":
        p = dict(x=u(0.04, 0.10), y=u(0.04, 0.10), z=u(0.05, 0.14))
    elif family == "cylinder":
        p = dict(radius=u(0.02, 0.045), height=u(0.05, 0.15))
    elif family == "sphere":
        p = dict(radius=u(0.025, 0.055))
    elif family == "capsule":
        p = dict(radius=u(0.02, 0.035), height=u(0.03, 0.09))
    elif family == "ellipsoid":
        p = dict(a=u(0.025, 0.06), b=u(0.025, 0.06), c=u(0.02, 0.06))
    elif family == "superquadric":
        p = dict(a=u(0.025, 0.05), b=u(0.025, 0.05), c=u(0.025, 0.06), e1=u(0.3, 1.4), e2=u(0.3, 1.4))
    elif family == "bottle":
        p = dict(radius=u(0.025, 0.042), height=u(0.10, 0.15), neck=u(0.35, 0.6), shoulder=u(0.55, 0.75))
    elif family == "mug":
        p = dict(radius=u(0.03, 0.045), height=u(0.07, 0.11), flare=u(1.0, 1.2))
    elif family == "composite":
        p = dict(stem_radius=u(0.015, 0.025), stem_length=u(0.08, 0.14), head_x=u(0.04, 0.08),
                 head_y=u(0.025, 0.04), head_z=u(0.025, 0.04), offset=u(0.0, 1.0))
    else:
        raise ValueError(f"unknown object family {family!r}; known: {FAMILIES}")
    return ObjectRecipe(object_id, family, p)


def build_object(recipe: ObjectRecipe) -> ObjectShape:
    """The recipe's object: analytic where possible, else a cached mesh file."""
    p = recipe.params
    if recipe.family == "box":
        return ObjectShape(recipe.id, "box", (p["x"], p["y"], p["z"]))
    if recipe.family == "cylinder":
        return ObjectShape(recipe.id, "cylinder", (p["radius"], p["height"]))
    if recipe.family == "sphere":
        return ObjectShape(recipe.id, "sphere", (p["radius"],))
    if recipe.family == "capsule":
        return ObjectShape(recipe.id, "capsule", (p["radius"], p["height"]))
    key = json.dumps({"builder": BUILDER_VERSION, **recipe.to_dict()}, sort_keys=True)
    digest = hashlib.sha1(key.encode()).hexdigest()[:12]
    path = cache_dir("objects") / f"{recipe.id}-{digest}.obj"  # regenerated from recipes; never committed
    if not path.is_file():
        vertices, triangles = resting_pose(*_mesh(recipe), upright=recipe.family in UPRIGHT)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        # full precision: rounding merges marching-cubes vertices that nearly touch into non-manifold ones
        lines = [f"v {x:.12g} {y:.12g} {z:.12g}" for x, y, z in vertices] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in triangles]
        tmp.write_text("\n".join(lines) + "\n")
        tmp.replace(path)  # atomic: parallel workers may build the same object
    return ObjectShape(recipe.id, "mesh", mesh_path=str(path))


# --- meshes ---------------------------------------------------------------------


def _unit_sphere(subdivisions: int = 4) -> tuple[np.ndarray, np.ndarray]:
    import open3d as o3d

    mesh = o3d.geometry.TriangleMesh.create_icosahedron(1.0).subdivide_loop(subdivisions)
    v = np.asarray(mesh.vertices)
    return v / np.linalg.norm(v, axis=1, keepdims=True), np.asarray(mesh.triangles)


def _revolve(profile: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Watertight solid of revolution of a profile polyline (radius, z), from the
    bottom axis point to the top axis point: marching cubes on the exact SDF of
    the revolved polygon (a mapped sphere grid self-intersects at sharp corners)."""
    rmax, z0, z1 = profile[:, 0].max(), profile[:, 1].min(), profile[:, 1].max()
    return _mesh_sdf(lambda g: _polygon_sdf(np.stack([np.linalg.norm(g[..., :2], axis=-1), g[..., 2]], -1), profile),
                     np.array([-rmax, -rmax, z0]), np.array([rmax, rmax, z1]))


def _polygon_sdf(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Signed distance from 2D points (..., 2) to a closed polygon (K, 2), negative inside."""
    dist = np.full(points.shape[:-1], np.inf)
    inside = np.zeros(points.shape[:-1], dtype=bool)
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0)):
        e, w = b - a, points - a
        t = np.clip((w @ e) / max(e @ e, 1e-18), 0.0, 1.0)
        dist = np.minimum(dist, np.linalg.norm(w - t[..., None] * e, axis=-1))
        # even-odd rule: count edges crossed by a ray towards +x
        crosses = (a[1] > points[..., 1]) != (b[1] > points[..., 1])
        x_at = a[0] + (points[..., 1] - a[1]) * e[0] / np.where(e[1] == 0, 1e-18, e[1])
        inside ^= crosses & (points[..., 0] < x_at)
    return np.where(inside, -dist, dist)


def _mesh_sdf(sdf, lo: np.ndarray, hi: np.ndarray, voxel: float = 0.003) -> tuple[np.ndarray, np.ndarray]:
    """Marching cubes of an exact SDF over [lo, hi] (grid offset by a fraction of a
    voxel so no grid point lies exactly on the surface: no degenerate triangles)."""
    from skimage.measure import marching_cubes

    lo = lo - 3.37 * voxel
    axes = [np.arange(a, b + 3 * voxel, voxel) for a, b in zip(lo, hi)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    vertices, faces, _, _ = marching_cubes(sdf(grid), level=0.0, spacing=(voxel,) * 3)
    return vertices + lo, faces  # counter-clockwise seen from outside (tested: positive volume)


def _mesh(recipe: ObjectRecipe) -> tuple[np.ndarray, np.ndarray]:
    p = recipe.params
    if recipe.family == "ellipsoid":
        v, t = _unit_sphere()
        return v * [p["a"], p["b"], p["c"]], t
    if recipe.family == "superquadric":
        v, t = _unit_sphere()
        # radial distance of the superquadric surface along each unit direction
        x, y, z = np.abs(v / [p["a"], p["b"], p["c"]]).T
        f = (x ** (2 / p["e2"]) + y ** (2 / p["e2"])) ** (p["e2"] / p["e1"]) + z ** (2 / p["e1"])
        return v * f[:, None] ** (-p["e1"] / 2), t
    if recipe.family == "bottle":
        r, h, neck, sh = p["radius"], p["height"], p["neck"] * p["radius"], p["shoulder"] * p["height"]
        profile = np.array([[0, 0], [r * 0.92, 0], [r, 0.008], [r, sh], [neck, sh + 0.25 * (h - sh)],
                            [neck, h - 0.004], [neck * 0.9, h], [0, h]])
        return _revolve(profile)
    if recipe.family == "mug":
        r, h, top = p["radius"], p["height"], p["radius"] * p["flare"]
        profile = np.array([[0, 0], [r * 0.9, 0], [r, 0.006], [top, h - 0.004], [top * 0.97, h], [0, h]])
        return _revolve(profile)
    if recipe.family == "composite":
        return _composite(p)
    raise ValueError(f"family {recipe.family!r} has no mesh builder")


def _composite(p: dict) -> tuple[np.ndarray, np.ndarray]:
    """A hammer/T-like union of a cylinder stem and a box head (exact union SDF)."""
    half = np.array([p["head_x"], p["head_y"], p["head_z"]]) / 2
    length, radius = p["stem_length"], p["stem_radius"]
    head_center = np.array([(p["offset"] - 0.5) * (p["head_x"] - 2 * radius), 0.0, length / 2])

    def sdf(grid):
        rho = np.linalg.norm(grid[..., :2], axis=-1)
        d = np.stack([rho - radius, np.abs(grid[..., 2]) - length / 2], -1)
        d_stem = np.linalg.norm(np.maximum(d, 0), axis=-1) + np.minimum(d.max(-1), 0)
        q = np.abs(grid - head_center) - half
        d_head = np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)
        return np.minimum(d_stem, d_head)

    lo = np.array([-half[0] - radius, -max(half[1], radius), -length / 2])
    hi = np.array([half[0] + radius, max(half[1], radius), length / 2 + half[2]])
    return _mesh_sdf(sdf, lo, hi)


def resting_pose(vertices: np.ndarray, triangles: np.ndarray, upright: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Rotate onto the most stable convex-hull facet (lowest centroid among the
    facets the centroid projects into), or keep the built pose for objects that
    stand on a flat bottom (`upright`: bottles and mugs, as they stand on a
    table), then centre on the centroid, z up."""
    centroid = _volume_centroid(vertices, triangles)
    if upright:
        return vertices - centroid, triangles
    hull = ConvexHull(vertices)
    best, best_height = None, np.inf
    for eq, simplex in zip(hull.equations, hull.simplices):
        normal, offset = eq[:3], eq[3]
        height = -(normal @ centroid + offset)  # centroid's distance above this facet plane
        if height < best_height and _projects_inside(centroid, normal, vertices[simplex]):
            best, best_height = normal, height
    if best is None:
        best = hull.equations[np.argmin(-(hull.equations[:, :3] @ centroid + hull.equations[:, 3])), :3]
    rotation, _ = Rotation.align_vectors([[0, 0, -1]], [best])
    v = rotation.apply(vertices - centroid)
    return v, triangles


def _projects_inside(point: np.ndarray, normal: np.ndarray, tri: np.ndarray) -> bool:
    p = point - (point - tri[0]) @ normal * normal
    signs = [np.dot(np.cross(tri[(i + 1) % 3] - tri[i], p - tri[i]), normal) for i in range(3)]
    return all(s >= 0 for s in signs) or all(s <= 0 for s in signs)


def _volume_centroid(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    tri = vertices[triangles]
    vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
    return (vol[:, None] * tri.sum(1) / 4.0).sum(0) / vol.sum()
