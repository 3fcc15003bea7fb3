"""Objects in a SAPIEN scene: analytic collision for primitives, CoACD convex
decomposition for meshes."""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import sapien

from core.objects import ObjectShape, cache_dir, mesh_pieces, triangle_mesh, write_obj

# SAPIEN's (PhysX's) cylinders and capsules run along x; ours run along z.
_Z_TO_X = sapien.Pose(q=[np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0])


@dataclass(frozen=True)
class ObjectPhysics:
    density: float = 500.0  # kg/m^3
    static_friction: float = 1.0
    dynamic_friction: float = 1.0
    restitution: float = 0.0


def build_object(
    scene: sapien.Scene, shape: ObjectShape, pose: sapien.Pose, physics: ObjectPhysics = ObjectPhysics(),
    kinematic: bool = False,
) -> sapien.Entity:
    material = sapien.physx.PhysxMaterial(physics.static_friction, physics.dynamic_friction, physics.restitution)
    builder = scene.create_actor_builder()
    kw = dict(material=material, density=physics.density)
    if shape.kind == "box":
        builder.add_box_collision(half_size=np.asarray(shape.size) / 2, **kw)
    elif shape.kind == "sphere":
        builder.add_sphere_collision(radius=shape.size[0], **kw)
    elif shape.kind == "cylinder":
        builder.add_cylinder_collision(pose=_Z_TO_X, radius=shape.size[0], half_length=shape.size[1] / 2, **kw)
    elif shape.kind == "capsule":
        builder.add_capsule_collision(pose=_Z_TO_X, radius=shape.size[0], half_length=shape.size[1] / 2, **kw)
    builder.set_initial_pose(pose)
    if kinematic:
        builder.set_physx_body_type("kinematic")
    if shape.kind != "mesh":
        return builder.build(name=f"object:{shape.name}")
    # SAPIEN reads convex pieces from files at build time.
    with tempfile.TemporaryDirectory(prefix="tro_obj_") as tmp:
        pieces = mesh_pieces(*triangle_mesh(shape)) if shape.convex_parts else convex_decomposition(shape.mesh_path)
        for i, (vertices, triangles) in enumerate(pieces):
            path = write_obj(Path(tmp) / f"part{i}.obj", vertices, triangles)
            builder.add_convex_collision_from_file(str(path), **kw)
        return builder.build(name=f"object:{shape.name}")


COACD = dict(threshold=0.05, seed=0)


@lru_cache(maxsize=64)
def convex_decomposition(mesh_path: str) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """CoACD convex parts of a mesh object (object frame). Seconds per mesh, more on a loaded machine (a twin
    that decomposes at start-up can outlast the graph's start-up timeout), so kept on disk by the hash of the
    mesh file and the parameters, and per process."""
    import hashlib

    digest = hashlib.sha256(Path(mesh_path).read_bytes() + repr(sorted(COACD.items())).encode()).hexdigest()[:32]
    cached = cache_dir("convex") / f"{digest}.npz"
    if cached.is_file():
        with np.load(cached) as data:
            return tuple((data[f"v{i}"], data[f"f{i}"]) for i in range(len(data.files) // 2))
    import coacd

    coacd.set_log_level("error")
    vertices, triangles = triangle_mesh(ObjectShape("mesh", "mesh", mesh_path=mesh_path))
    parts = tuple((np.asarray(v), np.asarray(f)) for v, f in coacd.run_coacd(coacd.Mesh(vertices, triangles), **COACD))
    cached.parent.mkdir(parents=True, exist_ok=True)
    partial = cached.with_name(f"{digest}.{os.getpid()}.tmp.npz")  # written whole, then renamed: no half files
    np.savez(partial, **{f"v{i}": v for i, (v, _) in enumerate(parts)}, **{f"f{i}": f for i, (_, f) in enumerate(parts)})
    partial.replace(cached)
    return parts
