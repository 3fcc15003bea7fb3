import json

import numpy as np
import pytest

from core.robots.description import load_assembly
from deploy.cli import main
from sim_twin.evaluate import GraspFileError, evaluate_grasps, load_grasps, save_grasps
from sim_twin.harness import Grasp, GraspHarness
from tests.helpers import bringup, facing_cylinder, FINGERS


@pytest.fixture(scope="module")
def grasp_file(tmp_path_factory):
    harness = GraspHarness(load_assembly("leap"))
    open_hand = {n: 0.0 for n in harness.joint_names}
    power = harness.close_on_object(Grasp("cylinder", facing_cylinder(gap=0.002), open_hand), FINGERS)
    far = Grasp("cylinder", facing_cylinder(gap=0.10), open_hand)
    path = tmp_path_factory.mktemp("grasps") / "grasps.json"
    return save_grasps(path, [power, far, power])


def test_cli_writes_per_grasp_results_and_summary(grasp_file, tmp_path, capsys):
    out = tmp_path / "results.json"
    assert main(["eval", "grasps", str(grasp_file), "--hand", "leap", "--out", str(out), "--workers", "1", "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "cylinder" in printed and "66.7%" in printed
    data = json.loads(out.read_text())
    assert [r["success"] for r in data["results"]] == [True, False, True]
    assert set(data["results"][0]["displacement"]) == {"+x", "-x", "+y", "-y", "+z", "-z"}
    assert data["summary"][-1]["object"] == "all" and data["summary"][-1]["grasps"] == 3


def test_parallel_workers_give_the_same_verdicts(grasp_file):
    grasps = load_grasps(grasp_file)
    serial = evaluate_grasps("leap", grasps, workers=1, progress=False)
    parallel = evaluate_grasps("leap", grasps, workers=2, progress=False)
    assert serial == parallel


def test_malformed_grasp_files_are_clear_errors(tmp_path, capsys):
    missing = tmp_path / "nope.json"
    assert main(["eval", "grasps", str(missing), "--quiet"]) == 2
    assert "file not found" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"grasps": [{"object": "cylinder", "wrist_pose": np.eye(3).tolist(), "joints": {}}]}))
    with pytest.raises(GraspFileError, match=r"grasps\[0\].wrist_pose: expected a 4x4"):
        load_grasps(bad)
    bad.write_text("{not json")
    with pytest.raises(GraspFileError, match="invalid JSON"):
        load_grasps(bad)
    bad.write_text(json.dumps({"grasps": []}))  # once printed "nan%"
    with pytest.raises(GraspFileError, match="holds no grasps"):
        load_grasps(bad)
    joints = {n: 0.0 for n in load_assembly("leap").joint_names}
    for value, why in ((10.0, r"joints: outside the leap hand's limits: 1 10.000"), (float("nan"), "NaN")):
        bad.write_text(json.dumps({"grasps": [{"object": "cylinder", "wrist_pose": np.eye(4).tolist(),
                                               "joints": {**joints, "1": value}}]}))
        with pytest.raises(GraspFileError, match=why):
            load_grasps(bad)


def test_link_pose_grasps_go_through_hand_ik(grasp_file, tmp_path):
    import torch

    from core.robots.hand_model import HandModel

    model = HandModel(load_assembly("leap"), dtype=torch.float64)
    power = load_grasps(grasp_file)[0]
    q = torch.tensor([[power.joints[n] for n in model.joint_names]], dtype=torch.float64)
    poses = model.link_poses(q, torch.as_tensor(power.wrist_pose)[None])[0]
    entry = {"object": "cylinder", "link_poses": {n: poses[i].tolist() for i, n in enumerate(model.link_names)}}
    path = tmp_path / "links.json"
    path.write_text(json.dumps({"grasps": [entry]}))
    (solved,) = load_grasps(path, "leap")
    assert np.allclose(solved.wrist_pose, power.wrist_pose, atol=1e-9)
    assert max(abs(solved.joints[n] - power.joints[n]) for n in model.joint_names) < 0.02
    assert evaluate_grasps("leap", [solved], progress=False)[0].success
    # a fingertip moved 3 cm away from its finger is unreachable: refused with the residual
    entry["link_poses"]["fingertip"][0][3] += 0.03
    path.write_text(json.dumps({"grasps": [entry]}))
    with pytest.raises(GraspFileError, match=r"grasps\[0\]: link poses unreachable for leap \(IK residual"):
        load_grasps(path, "leap")


def test_cli_lift_check_beside_the_harness(tmp_path, capsys):
    """--lift: each grasp also run by the executor on the arm, object on the table under gravity; the LEAP
    bring-up grasp lifts the cylinder, the same hand 20 cm to the side finds nothing to hold."""

    grasps = [Grasp("cylinder", *bringup()), Grasp("cylinder", *bringup((0.0, -0.20, 0.0)))]
    path = save_grasps(tmp_path / "grasps.json", grasps)
    out = tmp_path / "results.json"
    assert main(["eval", "grasps", str(path), "--out", str(out), "--workers", "1", "--quiet", "--lift"]) == 0
    assert "lift" in capsys.readouterr().out.splitlines()[0]
    data = json.loads(out.read_text())
    assert [r["lift"]["outcome"] for r in data["results"]] == ["lifted", "no_contact"]
    assert data["summary"][-1]["lift_success_rate"] == 0.5
