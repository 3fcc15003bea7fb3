"""The twin's depth camera: the CPU ray caster over the scene's collision
geometry, behind the camera driver interface.

SAPIEN's renderer needs a Vulkan GPU; on the CPU path depth comes from the
same shapes the physics uses (boxes, spheres, cylinders, capsules, convex
hulls and meshes), so what the camera sees is what the fingers touch.
There is no colour on this path.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import open3d as o3d
import sapien

from core.driver_interfaces import CameraDriver
from core.messages import CameraIntrinsics, RGBDFrame
from sim_twin.depth_camera import (
    D435_640x480, DepthNoise, RaycastDepthRenderer, TriangleMesh, apply_noise, look_at, to_millimetres,
)
from sim_twin.scene import TwinScene

# SAPIEN cylinders and capsules run along x; open3d's along z.
_Z_TO_X = np.array([[0, 0, 1, 0], [0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1]], dtype=float)


@dataclass(frozen=True)
class TwinCameraConfig:
    intrinsics: CameraIntrinsics = D435_640x480
    eye: tuple[float, float, float] = (0.95, 0.0, 0.65)
    """Camera position in the base frame (m): in front of the robot, above the table."""
    target: tuple[float, float, float] = (0.45, 0.0, 0.05)
    noise: DepthNoise = field(default_factory=DepthNoise)
    seed: int = 0
    min_depth: float = 0.1
    max_depth: float = 3.0
    frame_id: str = "camera_depth_optical_frame"

    def pose(self) -> np.ndarray:
        """base <- optical."""
        return look_at(self.eye, self.target)


def _shape_mesh(shape) -> tuple[TriangleMesh, np.ndarray]:
    """A collision shape's surface as a mesh, and shape-local <- mesh."""
    local = shape.get_local_pose().to_transformation_matrix()
    if isinstance(shape, sapien.physx.PhysxCollisionShapeBox):
        half = np.asarray(shape.half_size)
        mesh = o3d.geometry.TriangleMesh.create_box(*(2 * half))
        mesh.translate(-half)
    elif isinstance(shape, sapien.physx.PhysxCollisionShapeSphere):
        mesh = o3d.geometry.TriangleMesh.create_sphere(shape.radius, resolution=16)
    elif isinstance(shape, sapien.physx.PhysxCollisionShapeCylinder):
        mesh = o3d.geometry.TriangleMesh.create_cylinder(shape.radius, 2 * shape.half_length, resolution=32)
        local = local @ _Z_TO_X
    elif isinstance(shape, sapien.physx.PhysxCollisionShapeCapsule):
        mesh = o3d.geometry.TriangleMesh.create_cylinder(shape.radius, 2 * shape.half_length, resolution=32)
        for z in (-shape.half_length, shape.half_length):
            mesh += o3d.geometry.TriangleMesh.create_sphere(shape.radius, resolution=16).translate([0, 0, z])
        local = local @ _Z_TO_X
    elif isinstance(shape, (sapien.physx.PhysxCollisionShapeConvexMesh, sapien.physx.PhysxCollisionShapeTriangleMesh)):
        vertices = np.asarray(shape.get_vertices()) * np.asarray(shape.get_scale())
        return TriangleMesh(vertices, np.asarray(shape.get_triangles())), local
    else:
        raise TypeError(f"no depth mesh for collision shape {type(shape).__name__}")
    return TriangleMesh(np.asarray(mesh.vertices), np.asarray(mesh.triangles)), local


class TwinCamera(CameraDriver):
    def __init__(self, twin: TwinScene, config: TwinCameraConfig = TwinCameraConfig()):
        self.twin, self.config = twin, config
        self.frame_id = config.frame_id
        self.pose = config.pose()
        self.renderer = RaycastDepthRenderer(config.intrinsics, config.min_depth, config.max_depth)
        self._rng = np.random.default_rng(config.seed)
        self._meshes: list[tuple[TriangleMesh, np.ndarray, object]] = []

    def connect(self) -> None:
        """Collect every collision shape of the scene (call after the scene is built)."""
        self._meshes = []
        for entity in self.twin.scene.entities:
            for comp in entity.components:
                if isinstance(comp, sapien.physx.PhysxRigidBaseComponent):
                    for shape in comp.collision_shapes:
                        mesh, local = _shape_mesh(shape)
                        self._meshes.append((mesh, local, entity))

    def render_depth(self) -> np.ndarray:
        """Depth in metres (H, W), 0 = no reading, noise applied if configured."""
        meshes = [m for m, _, _ in self._meshes]
        poses = [e.pose.to_transformation_matrix() @ local for _, local, e in self._meshes]
        depth = self.renderer.render(meshes, poses, self.pose)
        return apply_noise(depth, self.config.noise, self._rng)

    def read_frame(self) -> RGBDFrame:
        if not self._meshes:
            raise RuntimeError("TwinCamera: read_frame before connect()")
        return RGBDFrame(
            stamp_ns=self.twin.clock.now_ns(), frame_id=self.frame_id,
            depth_mm=to_millimetres(self.render_depth()), intrinsics=self.config.intrinsics,
        )

    def close(self) -> None:
        self._meshes = []
