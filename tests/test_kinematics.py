import numpy as np
import pytest
import torch

from core.robots.description import load_assembly
from core.robots.kinematics import Kinematics, pose_matrix
from core.robots.placo_model import WholeBodyModel


@pytest.fixture(scope="module")
def xarm_leap():
    return load_assembly("leap", "xarm7")


@pytest.mark.parametrize("hand", ["leap", "allegro"])
def test_placo_fk_equals_torch_fk(hand):
    assembly = load_assembly(hand, "xarm7")
    kin = Kinematics(assembly, dtype=torch.float64)
    body = WholeBodyModel(assembly)
    q = kin.random_joints(20, torch.Generator().manual_seed(0))
    poses = kin.forward(q).numpy()
    for b in range(len(q)):
        body.set_joints(q[b].tolist())
        np.testing.assert_allclose(body.joints(), q[b].numpy(), atol=1e-12)
        for i, link in enumerate(kin.link_names):
            if link == "world":
                continue
            np.testing.assert_allclose(body.frame_pose(link), poses[b, i], atol=1e-6, err_msg=link)


def test_joint_order_is_the_configs_not_the_librarys(xarm_leap):
    """pytorch-kinematics orders LEAP joints 1,0,2,3,...; inputs follow the config (0,1,2,...)."""
    kin = Kinematics(xarm_leap, dtype=torch.float64)
    assert kin.joint_names[7:10] == ["0", "1", "2"]
    assert kin.chain.get_joint_parameter_names()[7:9] == ["1", "0"]
    q = torch.zeros(1, kin.dof, dtype=torch.float64)
    q[0, kin.joint_names.index("1")] = 1.0  # index MCP flexion
    moved = kin.forward(q)[0, kin.link_index("index_tip_head")] - kin.forward(torch.zeros_like(q))[0, kin.link_index("index_tip_head")]
    q2 = torch.zeros_like(q)
    q2[0, kin.joint_names.index("0")] = 1.0  # index side-to-side
    sideways = kin.forward(q2)[0, kin.link_index("index_tip_head")] - kin.forward(torch.zeros_like(q))[0, kin.link_index("index_tip_head")]
    # flexion moves the fingertip further than abduction of the same angle (longer lever)
    assert moved[:3, 3].norm() > 0.1 and sideways[:3, 3].norm() < moved[:3, 3].norm()


def test_float32_agrees_with_float64_and_batches(xarm_leap):
    k64 = Kinematics(xarm_leap, dtype=torch.float64)
    k32 = Kinematics(xarm_leap, dtype=torch.float32)
    q = k64.random_joints(64, torch.Generator().manual_seed(1))
    p64, p32 = k64.forward(q), k32.forward(q.float())
    assert p32.dtype == torch.float32 and p32.shape == (64, len(k64.link_names), 4, 4)
    assert (p64 - p32.double()).abs().max() < 1e-5
    single = k64.forward(q[5:6])
    assert torch.allclose(single[0], p64[5])


def test_floating_wrist_transforms_every_link():
    kin = Kinematics(load_assembly("leap"), dtype=torch.float64)
    q = kin.random_joints(8, torch.Generator().manual_seed(2))
    wrist = pose_matrix(torch.randn(8, 3, dtype=torch.float64), torch.randn(8, 3, dtype=torch.float64))
    local, world = kin.forward(q), kin.forward(q, wrist)
    assert torch.allclose(world, wrist[:, None] @ local)
    assert torch.allclose(world[:, kin.link_index("base")], wrist)  # the root is the wrist


def test_gradients_flow_to_joints_and_wrist():
    kin = Kinematics(load_assembly("leap"), dtype=torch.float64)
    q = kin.random_joints(4).requires_grad_()
    t = torch.zeros(4, 3, dtype=torch.float64, requires_grad=True)
    r = torch.full((4, 3), 0.3, dtype=torch.float64, requires_grad=True)
    tip = kin.forward(q, pose_matrix(t, r))[:, kin.link_index("thumb_tip_head"), :3, 3]
    tip.sum().backward()
    assert q.grad.abs().sum() > 0 and torch.allclose(t.grad, torch.ones_like(t)) and r.grad.abs().sum() > 0
    # analytic joint gradient against finite differences
    eps = 1e-6
    j = kin.joint_names.index("15")
    dq = torch.zeros_like(q)
    dq[:, j] = eps
    with torch.no_grad():
        fd = (kin.forward(q + dq, pose_matrix(t, r)) - kin.forward(q - dq, pose_matrix(t, r)))[:, kin.link_index("thumb_tip_head"), :3, 3]
    assert torch.allclose(q.grad[:, j], fd.sum(-1) / (2 * eps), atol=1e-6)


def test_wrong_joint_count_is_a_clear_error(xarm_leap):
    kin = Kinematics(xarm_leap)
    with pytest.raises(ValueError, match=r"expected joints of shape \(B, 23\)"):
        kin.forward(torch.zeros(2, 16))


@pytest.mark.gpu
def test_cuda_matches_cpu(xarm_leap):
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    cpu = Kinematics(xarm_leap)
    gpu = Kinematics(xarm_leap, device="cuda")
    q = cpu.random_joints(256)
    assert torch.allclose(gpu.forward(q.cuda()).cpu(), cpu.forward(q), atol=1e-5)
