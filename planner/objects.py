"""Graspable objects: analytic primitives and imported meshes, with one
watertight triangle mesh each (for depth rendering, SDFs and decomposition).

Object frame: origin at the centroid of the shape, z up in its resting pose
on a table (cylinders and capsules stand on their end).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from planner.pointcloud import sample_mesh_surface

MAX_EXTENT = 0.5  # m; a larger "object" is almost always a mesh in millimetres


class ObjectError(ValueError):
    """A mesh file is missing, empty, not watertight, or of implausible size."""


@dataclass(frozen=True)
class ObjectShape:
    name: str
    kind: Literal["box", "sphere", "cylinder", "capsule", "mesh"]
    size: tuple[float, ...] = ()
    """box: full extents (x, y, z); sphere: (radius,); cylinder: (radius, height);
    capsule: (radius, height of the straight part). Axes along z."""
    mesh_path: str = ""

    def half_height(self) -> float:
        """Height of the object's origin above the table in its resting pose."""
        if self.kind == "box":
            return self.size[2] / 2
        if self.kind == "sphere":
            return self.size[0]
        if self.kind == "cylinder":
            return self.size[1] / 2
        if self.kind == "capsule":
            return self.size[1] / 2 + self.size[0]
        return float(-triangle_mesh(self)[0][:, 2].min())


# Named objects for the CLI and tests (graspable by a LEAP hand).
NAMED_OBJECTS = {
    "cylinder": ObjectShape("cylinder", "cylinder", (0.03, 0.12)),
    "box": ObjectShape("box", "box", (0.05, 0.05, 0.10)),
    "sphere": ObjectShape("sphere", "sphere", (0.035,)),
    "capsule": ObjectShape("capsule", "capsule", (0.025, 0.07)),
}


def named_object(name: str) -> ObjectShape:
    """A named primitive, a path to an OBJ/STL/GLB mesh file, or an id of the object set."""
    if name in NAMED_OBJECTS:
        return NAMED_OBJECTS[name]
    if Path(name).suffix.lower() in (".obj", ".stl", ".glb", ".gltf", ".ply"):
        return load_mesh_object(name)
    from planner.grasp_data.object_set import load_object_set  # the project's generated objects, by id

    try:
        return load_object_set().shape(name)
    except KeyError:
        raise ObjectError(
            f"unknown object {name!r}; known: {', '.join(NAMED_OBJECTS)}, an object-set id, or a mesh file path"
        ) from None


def load_mesh_object(path: str | Path, name: str | None = None) -> ObjectShape:
    """Validate a mesh file (metres) and wrap it; the mesh is re-centred on its centroid."""
    path = Path(path)
    if not path.is_file():
        raise ObjectError(f"mesh file not found: {path}")
    shape = ObjectShape(name or path.stem, "mesh", mesh_path=str(path.resolve()))
    triangle_mesh(shape)  # validates
    return shape


def triangle_mesh(shape: ObjectShape, resolution: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3), triangles (F, 3)) of the object surface in the object frame."""
    import open3d as o3d

    if shape.kind == "box":
        mesh = o3d.geometry.TriangleMesh.create_box(*shape.size)
        mesh.translate(-np.asarray(shape.size) / 2)
    elif shape.kind == "sphere":
        mesh = o3d.geometry.TriangleMesh.create_sphere(shape.size[0], resolution=resolution // 2)
    elif shape.kind == "cylinder":
        mesh = o3d.geometry.TriangleMesh.create_cylinder(shape.size[0], shape.size[1], resolution=resolution, split=1)
    elif shape.kind == "capsule":
        mesh = _capsule(shape.size[0], shape.size[1], resolution)
    else:
        mesh = o3d.io.read_triangle_mesh(shape.mesh_path)
        if not mesh.has_triangles():
            raise ObjectError(f"{shape.mesh_path}: empty or unreadable mesh")
        mesh.remove_duplicated_vertices()
        mesh.remove_unreferenced_vertices()
        if not (mesh.is_edge_manifold(allow_boundary_edges=True) and mesh.is_vertex_manifold()):
            raise ObjectError(f"{shape.mesh_path}: mesh is not manifold; repair it (e.g. remove T-junctions)")
        # Closed 2-manifold is what volumes, SDF signs and decomposition need; a
        # stray self-intersecting sliver (marching cubes makes them) is harmless.
        if not mesh.is_edge_manifold(allow_boundary_edges=False):
            raise ObjectError(f"{shape.mesh_path}: mesh is not watertight (it has boundary edges); fill its holes")
        extent = np.ptp(np.asarray(mesh.vertices), axis=0).max()
        if extent > MAX_EXTENT or extent <= 0:
            raise ObjectError(f"{shape.mesh_path}: largest extent {extent:.3g} m; meshes must be in metres")
        mesh.translate(-mesh.get_center())
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.triangles, dtype=np.int64)


def _capsule(radius: float, height: float, resolution: int):
    """Capsule along z: a cylinder of `height` with hemispherical caps (watertight)."""
    import open3d as o3d

    sphere = o3d.geometry.TriangleMesh.create_sphere(radius, resolution=resolution // 2)
    v = np.asarray(sphere.vertices).copy()
    v[:, 2] += np.sign(v[:, 2]) * height / 2  # split the sphere at its equator and pull the halves apart
    sphere.vertices = o3d.utility.Vector3dVector(v)
    return sphere


def surface_points(shape: ObjectShape, count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """`count` points uniformly (by area) on the object surface and their outward normals, object frame."""
    return sample_mesh_surface(*triangle_mesh(shape), count, np.random.default_rng(seed))


class ObjectSDF:
    """Exact signed distance to the object's (watertight) surface, negative inside."""

    def __init__(self, shape: ObjectShape):
        import open3d as o3d

        vertices, triangles = triangle_mesh(shape)
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(triangles.astype(np.uint32)))

    def __call__(self, points: np.ndarray) -> np.ndarray:
        import open3d as o3d

        query = o3d.core.Tensor(np.ascontiguousarray(points, dtype=np.float32))
        return self._scene.compute_signed_distance(query).numpy().astype(np.float64)
