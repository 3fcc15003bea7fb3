"""Collision geometry of a description: primitives per link, uniform surface
sampling of their union, and analytic signed distances (torch, differentiable).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from core.pointcloud import sample_mesh_surface
from core.robots.description import Assembly


@dataclass(frozen=True)
class Primitive:
    """One <collision> element. `origin` is link <- primitive (4x4)."""

    link: str
    kind: Literal["box", "sphere", "cylinder", "mesh"]
    origin: np.ndarray
    size: tuple[float, ...] = ()  # box: full extents; sphere: (r,); cylinder: (r, length)
    mesh: str = ""

    def surface_area(self) -> float:
        if self.kind == "box":
            x, y, z = self.size
            return 2 * (x * y + y * z + x * z)
        if self.kind == "sphere":
            return 4 * np.pi * self.size[0] ** 2
        if self.kind == "cylinder":
            r, h = self.size
            return 2 * np.pi * r * (r + h)
        vertices, triangles = _mesh_arrays(self.mesh)
        tri = vertices[triangles]
        return float(0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum())


def origin_matrix(elem: ET.Element | None) -> np.ndarray:
    """A URDF <origin> (xyz, rpy) as a 4x4 pose; identity when absent."""
    out = np.eye(4)
    if elem is not None:
        out[:3, 3] = [float(v) for v in elem.get("xyz", "0 0 0").split()]
        out[:3, :3] = Rotation.from_euler("xyz", [float(v) for v in elem.get("rpy", "0 0 0").split()]).as_matrix()
    return out


def collision_primitives(assembly: Assembly) -> dict[str, list[Primitive]]:
    """Link name -> its collision primitives, for links that have any (URDF order)."""
    root = ET.fromstring(assembly.urdf(visuals=False))
    out: dict[str, list[Primitive]] = {}
    for link in root.findall("link"):
        prims = []
        for col in link.findall("collision"):
            geom = col.find("geometry")
            shape = geom[0] if geom is not None and len(geom) else None
            if shape is None:
                continue
            origin = origin_matrix(col.find("origin"))
            name = link.get("name")
            if shape.tag == "box":
                prims.append(Primitive(name, "box", origin, tuple(float(v) for v in shape.get("size").split())))
            elif shape.tag == "sphere":
                prims.append(Primitive(name, "sphere", origin, (float(shape.get("radius")),)))
            elif shape.tag == "cylinder":
                prims.append(Primitive(name, "cylinder", origin, (float(shape.get("radius")), float(shape.get("length")))))
            elif shape.tag == "mesh":
                scale = shape.get("scale")
                if scale and any(abs(float(s) - 1.0) > 1e-9 for s in scale.split()):
                    raise ValueError(f"link {name}: scaled collision meshes are not supported")
                prims.append(Primitive(name, "mesh", origin, mesh=shape.get("filename")))
            else:
                raise ValueError(f"link {name}: unsupported collision geometry <{shape.tag}>")
        if prims:
            out[link.get("name")] = prims
    return out


def bounding_box(prim: Primitive) -> Primitive:
    """A mesh primitive as its oriented bounding box (conservative; analytic SDF and cheap distance queries);
    other primitives unchanged."""
    if prim.kind != "mesh":
        return prim
    import open3d as o3d

    vertices, _ = _mesh_arrays(prim.mesh)
    obb = o3d.geometry.OrientedBoundingBox.create_from_points(o3d.utility.Vector3dVector(vertices))
    local = np.eye(4)
    local[:3, :3] = np.asarray(obb.R)
    local[:3, 3] = np.asarray(obb.center)
    return Primitive(prim.link, "box", prim.origin @ local, tuple(float(v) for v in obb.extent))


# --- signed distance (primitive frame), torch ---------------------------------


def _box_like(q: torch.Tensor) -> torch.Tensor:
    """SDF from the per-axis excess q = |p| - half_extent (works in 2D and 3D)."""
    out_sq = q.clamp(min=0).square().sum(-1)
    outside = torch.where(out_sq > 0, out_sq.clamp(min=1e-24).sqrt(), torch.zeros_like(out_sq))
    return outside + q.max(-1).values.clamp(max=0)


def box_sdf(p: torch.Tensor, half: torch.Tensor) -> torch.Tensor:
    return _box_like(p.abs() - half)


def sphere_sdf(p: torch.Tensor, radius: torch.Tensor) -> torch.Tensor:
    return p.square().sum(-1).clamp(min=1e-24).sqrt() - radius


def cylinder_sdf(p: torch.Tensor, radius: torch.Tensor, half_length: torch.Tensor) -> torch.Tensor:
    """Cylinder along the primitive's z axis (URDF convention)."""
    rho = p[..., :2].square().sum(-1).clamp(min=1e-24).sqrt()
    q = torch.stack([rho - radius, p[..., 2].abs() - half_length], dim=-1)
    return _box_like(q)


def primitive_sdf(points: torch.Tensor, prim: Primitive) -> torch.Tensor:
    """Signed distance of link-frame points (..., 3) to one primitive (negative inside)."""
    inv = np.linalg.inv(prim.origin)
    rot = torch.as_tensor(inv[:3, :3], dtype=points.dtype, device=points.device)
    p = points @ rot.T + torch.as_tensor(inv[:3, 3], dtype=points.dtype, device=points.device)
    size = torch.as_tensor(prim.size, dtype=points.dtype, device=points.device)
    if prim.kind == "box":
        return box_sdf(p, size / 2)
    if prim.kind == "sphere":
        return sphere_sdf(p, size[0])
    if prim.kind == "cylinder":
        return cylinder_sdf(p, size[0], size[1] / 2)
    raise ValueError(f"link {prim.link}: no analytic SDF for a {prim.kind}")


# --- surface sampling (link frame), numpy --------------------------------------


def _mesh_arrays(path: str) -> tuple[np.ndarray, np.ndarray]:
    import open3d as o3d  # heavy; only meshes need it

    mesh = o3d.io.read_triangle_mesh(path)
    if not mesh.has_triangles():
        raise ValueError(f"mesh {path} is empty or unreadable")
    return np.asarray(mesh.vertices), np.asarray(mesh.triangles)


def _sample_primitive(prim: Primitive, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """n points uniformly on the primitive's surface and their outward normals, primitive frame."""
    if prim.kind == "box":
        half = np.asarray(prim.size) / 2
        face_areas = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]]).repeat(2)
        face = rng.choice(6, size=n, p=face_areas / face_areas.sum())
        axis, sign = face // 2, np.where(face % 2 == 0, 1.0, -1.0)
        pts = rng.uniform(-half, half, size=(n, 3))
        pts[np.arange(n), axis] = sign * half[axis]
        normals = np.zeros((n, 3))
        normals[np.arange(n), axis] = sign
        return pts, normals
    if prim.kind == "sphere":
        normals = rng.normal(size=(n, 3))
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        return normals * prim.size[0], normals
    if prim.kind == "cylinder":
        r, h = prim.size
        side = rng.uniform(size=n) < h / (r + h)  # side area 2 pi r h vs caps 2 pi r^2
        theta = rng.uniform(0, 2 * np.pi, size=n)
        rho = np.where(side, r, r * np.sqrt(rng.uniform(size=n)))
        z = np.where(side, rng.uniform(-h / 2, h / 2, size=n), np.where(rng.uniform(size=n) < 0.5, h / 2, -h / 2))
        pts = np.stack([rho * np.cos(theta), rho * np.sin(theta), z], axis=1)
        normals = np.where(side[:, None], np.stack([np.cos(theta), np.sin(theta), np.zeros(n)], 1),
                           np.stack([np.zeros(n), np.zeros(n), np.sign(z)], 1))
        return pts, normals
    return sample_mesh_surface(*_mesh_arrays(prim.mesh), n, rng)


def sample_link_surface(
    prims: list[Primitive], n: int, rng: np.random.Generator, oversample: int = 4
) -> tuple[np.ndarray, np.ndarray]:
    """n points uniformly on the surface of the union of a link's primitives, link frame.

    Samples every primitive by area, drops points buried inside another
    primitive of the link, then draws n of the survivors, so the density is
    uniform over the visible surface.
    """
    areas = np.array([p.surface_area() for p in prims])
    counts = rng.multinomial(n * oversample, areas / areas.sum())
    pts_all, nrm_all = [], []
    for i, (prim, count) in enumerate(zip(prims, counts)):
        if count == 0:
            continue
        pts, nrm = _sample_primitive(prim, int(count), rng)
        pts = pts @ prim.origin[:3, :3].T + prim.origin[:3, 3]
        nrm = nrm @ prim.origin[:3, :3].T
        keep = np.ones(len(pts), dtype=bool)
        for j, other in enumerate(prims):
            if j != i and other.kind != "mesh":
                keep &= primitive_sdf(torch.from_numpy(pts), other).numpy() > -1e-5
        pts_all.append(pts[keep])
        nrm_all.append(nrm[keep])
    pts, nrm = np.concatenate(pts_all), np.concatenate(nrm_all)
    if len(pts) < n:
        raise ValueError(f"link {prims[0].link}: only {len(pts)} surface samples survived, need {n}")
    pick = rng.choice(len(pts), size=n, replace=False)
    return pts[pick], nrm[pick]
