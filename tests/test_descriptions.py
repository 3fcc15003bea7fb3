"""Our descriptions against the vendor-derived references in ../shared/robots,
through an independent FK (pinocchio on the reference, pytorch-kinematics on ours)."""

import numpy as np
import pinocchio as pin
import pytest
import torch

from core.robots.description import load_assembly
from core.robots.descriptions.build_leap_urdf import OUTPUT, build_urdf
from core.robots.kinematics import Kinematics

POS_TOL = 1e-4  # 0.1 mm
ROT_TOL = np.radians(0.1)
SAMPLES = 1000


class ReferenceFK:
    def __init__(self, path):
        self.model = pin.buildModelFromUrdf(str(path))
        self.data = self.model.createData()

    def poses(self, joints: dict[str, float], links: list[str]) -> dict[str, np.ndarray]:
        q = pin.neutral(self.model)
        for name, value in joints.items():
            jid = self.model.getJointId(name)
            q[self.model.idx_qs[jid]] = value
        pin.framesForwardKinematics(self.model, self.data, q)
        return {l: self.data.oMf[self.model.getFrameId(l)].homogeneous for l in links}


def _errors(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    pos = np.linalg.norm(a[:3, 3] - b[:3, 3])
    cos = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2
    return pos, float(np.arccos(np.clip(cos, -1, 1)))


def _random_joints(kin: Kinematics, n: int, seed: int) -> torch.Tensor:
    return kin.random_joints(n, torch.Generator().manual_seed(seed))


def _check(ours: np.ndarray, ref: np.ndarray, what: str):
    pos, rot = _errors(ours, ref)
    assert pos < POS_TOL and rot < ROT_TOL, f"{what}: {pos * 1e3:.3f} mm, {np.degrees(rot):.3f} deg"


def test_leap_matches_reference_on_random_joints(shared_robots):
    kin = Kinematics(load_assembly("leap"), dtype=torch.float64)
    ref = ReferenceFK(shared_robots / "hands/leap_hand/leap_hand_right.urdf")
    ref_links = {f.name for f in ref.model.frames if f.type == pin.FrameType.BODY}
    assert set(kin.link_names) == ref_links
    q = _random_joints(kin, SAMPLES, seed=1)
    poses = kin.forward(q).numpy()
    for b in range(SAMPLES):
        expected = ref.poses(dict(zip(kin.joint_names, q[b].tolist())), kin.link_names)
        for i, link in enumerate(kin.link_names):
            _check(poses[b, i], expected[link], f"sample {b} link {link}")


def test_xarm7_with_leap_matches_reference_arm_and_mount(shared_robots):
    assembly = load_assembly("leap", "xarm7")
    kin = Kinematics(assembly, dtype=torch.float64)
    arm_ref = ReferenceFK(shared_robots / "arms/xarm7/xarm7.urdf")
    hand_ref = ReferenceFK(shared_robots / "hands/leap_hand/leap_hand_right.urdf")
    m = assembly.mount
    mount = np.eye(4)
    mount[:3, :3] = pin.rpy.rpyToMatrix(*m.rpy)
    mount[:3, 3] = m.xyz
    arm_links = ["link_base"] + [f"link{i}" for i in range(1, 8)]
    hand_links = assembly.hand.link_names
    q = _random_joints(kin, SAMPLES, seed=2)
    poses = kin.forward(q).numpy()
    for b in range(len(q)):
        joints = dict(zip(kin.joint_names, q[b].tolist()))
        arm = arm_ref.poses({k: v for k, v in joints.items() if k.startswith("joint")}, arm_links)
        hand = hand_ref.poses({k: v for k, v in joints.items() if not k.startswith("joint")}, hand_links)
        for link in arm_links:
            _check(poses[b, kin.link_index(link)], arm[link], f"sample {b} {link}")
        for link in hand_links:
            _check(poses[b, kin.link_index(link)], arm["link7"] @ mount @ hand[link], f"sample {b} {link}")


def test_allegro_matches_reference_tips_moved_to_sphere_centres(shared_robots):
    """example-robot-data's palm_link is the reference's base_link; its `_tip`
    frames are the fingertip sphere centres, 12 mm short of the reference's."""
    kin = Kinematics(load_assembly("allegro"), dtype=torch.float64)
    ref = ReferenceFK(shared_robots / "hands/allegro_hand/allegro_hand_right.urdf")
    q = _random_joints(kin, SAMPLES, seed=3)
    poses = kin.forward(q).numpy()
    tip_offset = np.eye(4)
    tip_offset[2, 3] = 0.012
    for b in range(SAMPLES):
        expected = ref.poses(dict(zip(kin.joint_names, q[b].tolist())), ["base_link"] + kin.link_names[1:])
        for i, link in enumerate(kin.link_names):
            ref_pose = expected["base_link" if link == "palm_link" else link]
            if link.endswith("_tip"):
                _check(poses[b, i] @ tip_offset, ref_pose, f"sample {b} {link}")
            else:
                _check(poses[b, i], ref_pose, f"sample {b} {link}")


def test_committed_leap_urdf_is_the_generator_output():
    assert OUTPUT.read_text() == build_urdf(), "run python -m core.robots.descriptions.build_leap_urdf"


def test_leap_description_is_light_and_keeps_upstream_names():
    import xml.etree.ElementTree as ET

    root = ET.fromstring(load_assembly("leap").urdf())
    joints = [j.get("name") for j in root.findall("joint") if j.get("type") == "revolute"]
    assert sorted(joints, key=int) == [str(i) for i in range(16)]
    shapes = {g.tag for g in root.iter("geometry") for g in g}
    assert shapes <= {"box", "sphere"}, shapes
    for limit in root.iter("limit"):
        assert float(limit.get("effort")) == pytest.approx(0.95)
        assert float(limit.get("velocity")) == pytest.approx(6.0)  # config's operating limit written in
    names = {l.get("name") for l in root.findall("link")}
    assert {"base", "palm_lower", "mcp_joint", "pip_3", "thumb_fingertip", "index_tip_head", "thumb_tip_head"} <= names
