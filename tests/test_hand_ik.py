import pytest
import torch

from core.robots.description import load_assembly
from core.robots.hand_ik import solve_hand_ik
from core.robots.hand_model import HandModel
from core.robots.kinematics import pose_matrix


@pytest.mark.parametrize("hand", ["leap", "allegro"])
def test_recovers_wrist_and_joints_from_link_poses(hand):
    model = HandModel(load_assembly(hand), dtype=torch.float64)
    g = torch.Generator().manual_seed(5)
    q = model.kinematics.random_joints(32, g)  # anywhere in the joint ranges, not only grasp-like
    wrist = pose_matrix(torch.randn(32, 3, generator=g, dtype=torch.float64) * 0.1,
                        torch.randn(32, 3, generator=g, dtype=torch.float64))
    result = solve_hand_ik(model, model.link_poses(q, wrist))
    assert torch.allclose(result.wrist, wrist, atol=1e-9)
    assert result.position_error.max() < 1e-3
    assert ((result.joints >= model.kinematics.lower) & (result.joints <= model.kinematics.upper)).all()


def test_rejects_malformed_targets():
    model = HandModel(load_assembly("leap"), dtype=torch.float64)
    with pytest.raises(ValueError, match=r"expected link poses \(B, 17, 4, 4\)"):
        solve_hand_ik(model, torch.zeros(2, 5, 4, 4, dtype=torch.float64))
    bad = torch.eye(4, dtype=torch.float64).expand(1, 17, 4, 4).clone()
    bad[0, 3, 0, 3] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        solve_hand_ik(model, bad)
