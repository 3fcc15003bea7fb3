"""Helpers several test modules share (tests import them from here, never from each other)."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import torch

from core.poses import pose_from_xyz_rpy
from core.robots.description import load_assembly
from core.robots.hand_model import HandModel
from core.robots.kinematics import pose_matrix
from planner.nodes.grasping import _hand_status
from sim_twin.depth_camera import D435_640x480, RaycastDepthRenderer, TriangleMesh, look_at, to_millimetres

CAMERA = look_at((0.95, 0.0, 0.65), (0.45, 0.0, 0.05))
"""The twin graph's camera pose (base frame)."""


# --- a node's io, kept ------------------------------------------------------------------------------------


class Collector:
    """The node's io: keeps what it publishes."""

    name = "perception"

    def __init__(self):
        self.out: list[tuple[str, object]] = []
        self.events: list[tuple[int, str, str]] = []

    def publish(self, port, message):
        self.out.append((port, message))

    def publish_raw(self, topic, payload):
        raise AssertionError("perception publishes typed messages only")

    def now_ns(self):
        return time.time_ns()

    def report(self, level, event, message):
        self.events.append((level, event, message))


# --- graphs of the test nodes (tests/graph_nodes.py) ------------------------------------------------------


def chain(sink: Path, count: int = 50, rate: float = 100.0, **source) -> dict:
    return {"name": f"t{os.getpid()}", "nodes": {
        "src": {"class": "tests.graph_nodes.CountingSource", "params": {"count": count, **source},
                "rate_hz": rate, "publishes": {"out": "/a"}},
        "dbl": {"class": "tests.graph_nodes.Doubler", "publishes": {"out": "/b"},
                "subscribes": {"in": {"topic": "/a", "queue": "fifo"}}},
        "sink": {"class": "tests.graph_nodes.FileSink", "params": {"path": str(sink)},
                 "subscribes": {"in": {"topic": "/b", "queue": "fifo"}}}}}


def values(path: Path) -> list[str]:
    return path.read_text().split("\n")[:-1] if path.exists() else []


def wait_for(predicate, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


# --- depth frames of boxes on the table ------------------------------------------------------------------


def box_mesh(size) -> TriangleMesh:
    import open3d as o3d

    mesh = o3d.geometry.TriangleMesh.create_box(*size)
    mesh.translate(-np.asarray(size) / 2)
    return TriangleMesh(np.asarray(mesh.vertices), np.asarray(mesh.triangles))


TABLE = box_mesh((1.0, 1.2, 0.05))
TABLE_POSE = np.eye(4)
TABLE_POSE[:3, 3] = [0.45, 0.0, -0.025]


def render(objects: list[tuple[TriangleMesh, np.ndarray]], intrinsics=D435_640x480) -> np.ndarray:
    meshes = [TABLE] + [m for m, _ in objects]
    poses = [TABLE_POSE] + [p for _, p in objects]
    return to_millimetres(RaycastDepthRenderer(intrinsics).render(meshes, poses, CAMERA))


def box_at(xyz, yaw=0.0) -> np.ndarray:
    pose = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    pose[:2, :2] = [[c, -s], [s, c]]
    pose[:3, 3] = xyz
    return pose


# --- grasps -----------------------------------------------------------------------------------------------


FINGERS = ["1", "2", "3", "5", "6", "7", "9", "10", "11"]  # LEAP flexion joints
PALM_FRONT = 0.0347  # LEAP palmar face, along the `base` x axis (m)


def facing_cylinder(gap: float, height: float = 0.10) -> np.ndarray:
    """Wrist pose whose palm faces the 6 cm cylinder's axis from +X, fingers
    curling around it (base y = cylinder axis, base x = -X, base z = +Y)."""
    rot = np.stack([[-1, 0, 0], [0, 0, 1], [0, 1, 0]], axis=1).astype(float)
    pose = np.eye(4)
    pose[:3, :3] = rot
    pose[:3, 3] = -rot @ np.array([PALM_FRONT + 0.03 + gap, 0.0, height])
    return pose


def bringup(offset=(0.0, 0.0, 0.0)):
    """The LEAP config's side grasp of the cylinder (palm in the object frame), as a wrist pose and joints."""
    hand = HandModel(load_assembly("leap"))
    grasp = hand.kinematics.assembly.hand.config.bringup_grasp
    palm = pose_from_xyz_rpy(np.add(grasp.palm_xyz, offset), grasp.palm_rpy)
    q, wrist, _ = _hand_status(hand, palm, grasp.joints)
    return wrist, dict(zip(hand.joint_names, map(float, q)))  # every joint, as grasp files give them


def random_grasps(hand, n, seed):
    """n random hand configurations near a point 10 cm up, with random clouds: (clouds (n, 256, 3), link poses)."""
    g = torch.Generator().manual_seed(seed)
    q = hand.kinematics.random_joints(n, g)
    wrist = pose_matrix(torch.randn(n, 3, generator=g) * 0.02 + torch.tensor([0.0, 0.0, 0.1]), torch.randn(n, 3, generator=g))
    cloud = torch.randn(n, 256, 3, generator=g) * 0.03
    return cloud, hand.link_poses(q, wrist)


# --- a lab's TLS certificates -----------------------------------------------------------------------------


def lab_certificates(folder: Path, hosts: tuple[str, ...], ca_name: str = "lab ca") -> dict[str, dict[str, str]]:
    """A CA and, per host, a key and a certificate it signed for localhost / 127.0.0.1 (server and client
    use), as PEM files in `folder` (keys 0600): host -> {root_ca, certificate, private_key}."""
    import datetime
    import ipaddress

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = datetime.datetime.now(datetime.timezone.utc)
    folder.mkdir(parents=True, exist_ok=True)

    def certificate(subject: str, key, issuer: x509.Name, signer, ca: bool):
        builder = (x509.CertificateBuilder().subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)]))
                   .issuer_name(issuer).public_key(key.public_key()).serial_number(x509.random_serial_number())
                   .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=1))
                   .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True))
        if ca:
            builder = builder.add_extension(x509.KeyUsage(True, False, False, False, False, True, True, False, False),
                                            critical=True)
        else:
            builder = builder.add_extension(x509.SubjectAlternativeName(
                [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]), critical=False)
            builder = builder.add_extension(x509.ExtendedKeyUsage(
                [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
        return builder.sign(signer, hashes.SHA256())

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, ca_name)])
    ca_cert = certificate(ca_name, ca_key, ca_subject, ca_key, ca=True)
    ca_path = folder / "ca.pem"
    ca_path.write_bytes(ca_cert.public_bytes(serialization.Encoding.PEM))
    out = {}
    for host in hosts:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = certificate(host, key, ca_subject, ca_key, ca=False)
        key_path, cert_path = folder / f"{host}.key", folder / f"{host}.pem"
        key_path.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                               serialization.NoEncryption()))
        key_path.chmod(0o600)
        cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        out[host] = dict(root_ca=str(ca_path), certificate=str(cert_path), private_key=str(key_path))
    return out
