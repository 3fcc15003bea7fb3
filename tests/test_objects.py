"""Object meshes as scanners make them, and point-cloud files: repaired or refused with a reason."""

import json

import numpy as np
import pytest

from core.objects import MeshTopologyError, load_mesh_object, triangle_mesh
from deploy.cli import main


@pytest.fixture
def scanned_mesh(tmp_path, monkeypatch):
    """A 6 x 5 x 10 cm box as a scan gives it: a small hole (one triangle missing), a second shell
    overlapping it, and a fin (an edge shared by three triangles)."""
    import open3d as o3d

    monkeypatch.setenv("TRO_CACHE", str(tmp_path / "cache"))
    box = o3d.geometry.TriangleMesh.create_box(0.06, 0.05, 0.10).subdivide_midpoint(4)
    shell = o3d.geometry.TriangleMesh.create_box(0.03, 0.03, 0.03).translate((0.04, 0.03, 0.02))
    v, t = np.asarray(box.vertices), np.asarray(box.triangles)[1:]
    vertices = np.concatenate([v, np.asarray(shell.vertices), [[0.03, -0.01, 0.05]]])
    triangles = np.concatenate([t, np.asarray(shell.triangles) + len(v), [[t[5][0], t[5][1], len(vertices) - 1]]])
    path = tmp_path / "scan.obj"
    o3d.io.write_triangle_mesh(str(path), o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices),
                                                                    o3d.utility.Vector3iVector(triangles)))
    return path


def test_a_scanned_mesh_is_remeshed_watertight_with_a_warning(scanned_mesh):
    import open3d as o3d

    with pytest.raises(MeshTopologyError, match="not manifold"):
        load_mesh_object(scanned_mesh, repair=False)
    with pytest.warns(UserWarning, match="watertight remesh"):
        shape = load_mesh_object(scanned_mesh)
    assert shape.name == "scan" and shape.mesh_path != str(scanned_mesh)
    vertices, triangles = triangle_mesh(shape)  # validates: a closed 2-manifold now
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(triangles))
    assert mesh.is_watertight()
    # the box and the shell's part outside it (315 cm^3), the remesh up to a voxel outside the surface
    assert 0.30e-3 < mesh.get_volume() < 0.37e-3
    assert np.ptp(vertices, axis=0) == pytest.approx([0.07, 0.07, 0.10], abs=0.0035)  # the fin reaches y -1 cm
    with pytest.warns(UserWarning, match="watertight remesh"):  # a second load reads the remesh from the cache
        again = load_mesh_object(scanned_mesh)
    assert again.mesh_path == shape.mesh_path


def test_grasps_from_a_scanned_mesh_and_from_point_cloud_files(scanned_mesh, tmp_path, capsys):
    import open3d as o3d

    out = tmp_path / "mesh"
    with pytest.warns(UserWarning, match="watertight remesh"):
        assert main(["grasp", "--object", str(scanned_mesh), "-n", "2", "--no-refine", "--out", str(out)]) == 0
    assert len(json.loads((out / "grasps.json").read_text())["grasps"]) == 2
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, (3000, 3))
    points = 0.04 * points / np.linalg.norm(points, axis=1, keepdims=True) + [0.5, 0.1, 0.04]  # a ball, off origin
    np.save(tmp_path / "ball.npy", points)
    ply = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    o3d.io.write_point_cloud(str(tmp_path / "ball.ply"), ply)
    for name in ("ball.npy", "ball.ply"):
        out = tmp_path / name.replace(".", "_")
        assert main(["grasp", "--cloud", str(tmp_path / name), "-n", "2", "--no-refine", "--out", str(out)]) == 0
        record = json.loads((out / "grasps.json").read_text())
        assert len(record["grasps"]) == 2 and record["grasps"][0]["object"] == "ball"
        assert record["cloud"]["centroid"] == pytest.approx([0.5, 0.1, 0.04], abs=0.005)
    capsys.readouterr()
    np.save(tmp_path / "mm.npy", points * 1000)
    np.save(tmp_path / "nan.npy", np.where(np.arange(len(points))[:, None] == 3, np.nan, points))
    for name, why in (("mm.npy", "in metres"), ("nan.npy", "1 points are NaN"), ("none.ply", "not found")):
        assert main(["grasp", "--cloud", str(tmp_path / name), "--out", str(tmp_path / "x")]) == 2
        assert why in capsys.readouterr().err


def test_an_object_no_hand_can_grasp_is_refused(tmp_path, capsys):
    points = np.random.default_rng(0).uniform(-0.0005, 0.0005, (600, 3))  # a 1 mm speck
    np.save(tmp_path / "speck.npy", points)
    assert main(["grasp", "--cloud", str(tmp_path / "speck.npy"), "--out", str(tmp_path / "x")]) == 2
    assert "0.1 cm across" in capsys.readouterr().err
