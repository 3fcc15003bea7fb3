"""Graspable objects: analytic primitives and imported meshes, with one
watertight triangle mesh each (for depth rendering, SDFs and decomposition).

Object frame: origin at the centroid of the shape, z up in its resting pose
on a table (cylinders and capsules stand on their end).
"""

from __future__ import annotations

import hashlib
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from core.pointcloud import sample_mesh_surface

MAX_EXTENT = 0.5  # m; a larger "object" is almost always a mesh in millimetres
REPAIR_VOXEL = 0.002
"""m: the voxel size of the watertight remesh of a broken mesh (the repair is within about one voxel)."""
CLOSE_ITERATIONS = 3
"""Morphological closing steps of the remesh: holes up to about 2 x 3 voxels across are closed; a larger hole
leaves the inside connected to the outside, and the remesh a thin double-walled shell."""


class ObjectError(ValueError):
    """A mesh file is missing, empty, not watertight, or of implausible size."""


class MeshTopologyError(ObjectError):
    """A mesh that is not a closed 2-manifold: T-junctions, holes, non-manifold edges (what scanners make)."""


def cache_dir(kind: str) -> Path:
    """Where derived files of one kind (generated objects, repaired meshes, convex decompositions) are kept
    between runs: $TRO_CACHE, else $XDG_CACHE_HOME/tro-deploy, else ~/.cache/tro-deploy; then `kind`."""
    root = os.environ.get("TRO_CACHE") or Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "tro-deploy"
    return Path(root) / kind


@dataclass(frozen=True)
class ObjectShape:
    name: str
    kind: Literal["box", "sphere", "cylinder", "capsule", "mesh"]
    size: tuple[float, ...] = ()
    """box: full extents (x, y, z); sphere: (radius,); cylinder: (radius, height);
    capsule: (radius, height of the straight part). Axes along z."""
    mesh_path: str = ""
    convex_parts: bool = False
    """mesh: each connected piece of the file is convex and is simulated as it is (a solid completed from a
    view, perception.shape_completion.view_parts), not decomposed again."""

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


def load_mesh_object(path: str | Path, name: str | None = None, repair: bool = True) -> ObjectShape:
    """Validate a mesh file (metres) and wrap it; the mesh is re-centred on its centroid. A mesh that is not a
    closed 2-manifold (a scan's T-junctions, holes, several overlapping shells) is replaced, with a warning, by
    a watertight remesh (`repaired_mesh`), unless `repair` is False."""
    path = Path(path)
    if not path.is_file():
        raise ObjectError(f"mesh file not found: {path}")
    shape = ObjectShape(name or path.stem, "mesh", mesh_path=str(path.resolve()))
    try:
        triangle_mesh(shape)  # validates
    except MeshTopologyError as exc:
        if not repair:
            raise
        fixed = repaired_mesh(path)
        warnings.warn(f"{exc}: using a watertight remesh of it ({REPAIR_VOXEL * 1e3:.0f} mm voxels, within about "
                      f"that of the original surface), kept at {fixed}", stacklevel=2)
        shape = ObjectShape(shape.name, "mesh", mesh_path=str(fixed))
        triangle_mesh(shape)
    return shape


def repaired_mesh(path: str | Path, voxel: float = REPAIR_VOXEL) -> Path:
    """A watertight remesh of a broken mesh file, as a voxel remesher does it: the voxels the surface passes
    through, gaps closed (`CLOSE_ITERATIONS`), the enclosed inside filled, and marching cubes around that
    solid (about half a voxel outside the original surface). Kept under cache_dir("repaired") by the file's
    and the voxel's hash."""
    import open3d as o3d
    from scipy import ndimage
    from skimage.measure import marching_cubes

    path = Path(path)
    data = path.read_bytes()
    out = cache_dir("repaired") / f"{hashlib.sha256(data + repr(voxel).encode()).hexdigest()[:32]}.obj"
    if out.is_file():
        return out
    mesh = o3d.io.read_triangle_mesh(str(path))
    if not mesh.has_triangles():
        raise ObjectError(f"{path}: empty or unreadable mesh")
    vertices = np.asarray(mesh.vertices)
    lo, hi = vertices.min(0), vertices.max(0)
    if (hi - lo).max() > MAX_EXTENT:
        raise ObjectError(f"{path}: largest extent {(hi - lo).max():.3g} m; meshes must be in metres")
    pad = 4
    origin = lo - pad * voxel
    shape = np.ceil((hi - lo) / voxel).astype(int) + 2 * pad + 1
    grid = origin + voxel * np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1).reshape(-1, 3)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    distance = scene.compute_distance(o3d.core.Tensor(grid.astype(np.float32))).numpy().reshape(shape)
    # the voxels the surface passes through, gaps (holes, cracks) up to about 6 voxels closed, the inside filled
    solid = ndimage.binary_closing(distance < 0.5 * voxel, ndimage.generate_binary_structure(3, 1),
                                   iterations=CLOSE_ITERATIONS, border_value=0)
    solid = ndimage.binary_fill_holes(solid)
    field = ndimage.gaussian_filter(solid.astype(float), 0.7)
    verts, faces, _, _ = marching_cubes(field, level=0.5, spacing=(voxel,) * 3, allow_degenerate=False)
    fixed = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(verts + origin), o3d.utility.Vector3iVector(faces))
    fixed.remove_duplicated_vertices()
    fixed.remove_degenerate_triangles()
    fixed.remove_unreferenced_vertices()
    if not (fixed.is_edge_manifold(allow_boundary_edges=False) and fixed.is_vertex_manifold()):
        raise ObjectError(f"{path}: not watertight, and the automatic remesh did not close it; repair it "
                          "(e.g. MeshLab: Remove T-vertices, Close holes; or a voxel remesh)")
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(f"{out.stem}.{os.getpid()}.tmp.obj")  # written whole, then renamed: no half files
    o3d.io.write_triangle_mesh(str(partial), fixed)
    partial.replace(out)
    return out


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
            raise MeshTopologyError(f"{shape.mesh_path}: mesh is not manifold (T-junctions or edges of more "
                                    "than two triangles)")
        # Closed 2-manifold is what volumes, SDF signs and decomposition need; a
        # stray self-intersecting sliver (marching cubes makes them) is harmless.
        if not mesh.is_edge_manifold(allow_boundary_edges=False):
            raise MeshTopologyError(f"{shape.mesh_path}: mesh is not watertight (it has boundary edges)")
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


def write_obj(path: Path, vertices: np.ndarray, triangles: np.ndarray) -> Path:
    """A triangle mesh as a Wavefront OBJ file (vertices (V, 3), triangles (F, 3) 0-based)."""
    return write_obj_pieces(path, [(vertices, triangles)])


def mesh_pieces(vertices: np.ndarray, triangles: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The connected pieces of a triangle mesh (pieces share no vertex), each re-indexed."""
    parent = np.arange(len(vertices))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b, c in triangles:
        ra, rb, rc = root(a), root(b), root(c)
        parent[rb] = ra
        parent[root(rc)] = ra
    roots = np.array([root(i) for i in range(len(vertices))])
    pieces = []
    for r in np.unique(roots[np.unique(triangles)]):
        keep = np.flatnonzero(roots == r)
        index = np.full(len(vertices), -1)
        index[keep] = np.arange(len(keep))
        faces = triangles[roots[triangles[:, 0]] == r]
        pieces.append((vertices[keep], index[faces]))
    return pieces


def write_obj_pieces(path: Path, pieces: list[tuple[np.ndarray, np.ndarray]]) -> Path:
    """Several triangle meshes as one Wavefront OBJ file (their vertices numbered on)."""
    lines, offset = [], 0
    for vertices, triangles in pieces:
        lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in vertices]
        lines += [f"f {a + 1 + offset} {b + 1 + offset} {c + 1 + offset}" for a, b, c in triangles]
        offset += len(vertices)
    path.write_text("\n".join(lines) + "\n")
    return path
