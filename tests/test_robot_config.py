from pathlib import Path

import pytest
import yaml

from core.config_loader import ConfigError
from core.robots.config import UnknownRobotError, configs_dir, load_robot_config
from core.robots.description import load_description

XARM = configs_dir() / "robots" / "xarm7.yaml"


@pytest.mark.parametrize("name,kind,dof", [("xarm7", "arm", 7), ("leap", "hand", 16), ("allegro", "hand", 16)])
def test_packaged_configs_load_and_match_their_urdf(name, kind, dof):
    desc = load_description(name, kind)
    assert desc.config.dof == dof
    assert desc.config.source.endswith(f"{name}.yaml")
    for j in desc.config.joints:
        assert j.lower < j.upper
    assert len(desc.config.home_vector()) == dof


def test_unknown_name_lists_known_ones():
    with pytest.raises(UnknownRobotError) as err:
        load_robot_config("ur5", "arm")
    assert "xarm7" in str(err.value) and err.value.known == ["xarm7"]
    with pytest.raises(UnknownRobotError, match="allegro, leap"):
        load_robot_config("shadow", "hand")
    with pytest.raises(UnknownRobotError):
        load_robot_config("leap", "arm")  # a hand is not an arm


def _write_modified(tmp_path: Path, edit) -> Path:
    data = yaml.safe_load(XARM.read_text())
    edit(data)
    path = tmp_path / "xarm7_bad.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(
    "edit,field,message",
    [
        (lambda d: d.pop("root_link"), "root_link", "missing required key"),
        (lambda d: d["joints"][2].__setitem__("upper", "high"), "joints[2].upper", "expected a number"),
        (lambda d: d["joints"][1].__setitem__("lower", 3.0), "joints[1].lower", "lower limit 3.0 > upper"),
        (lambda d: d["home"].__setitem__("joint9", 0.0), "home.joint9", "unknown joint"),
        (lambda d: d["home"].__setitem__("joint4", 5.0), "home.joint4", "outside limits"),
        (lambda d: d.__setitem__("colour", "red"), "colour", "unknown key"),
        (lambda d: d["joints"][0].__setitem__("velocity", -1.0), "joints[0].velocity", "must be > 0"),
        (lambda d: d.__setitem__("kind", "gripper"), "kind", "must be one of"),
        (lambda d: d["driver"]["device_ids"].__setitem__("joint8", 8), "driver.device_ids.joint8", "unknown joint"),
        (lambda d: d["driver"]["device_ids"].__setitem__("joint3", 2), "driver.device_ids.joint3", "id 2 is already joint 'joint2'"),
        (lambda d: d["joints"][0].__setitem__("effort", float("nan")), "joints[0].effort", "finite"),
    ],
)
def test_malformed_config_names_file_and_field(tmp_path, edit, field, message):
    path = _write_modified(tmp_path, edit)
    with pytest.raises(ConfigError) as err:
        load_description(path, "arm")
    assert err.value.field == field
    assert str(path) in str(err.value)
    assert message in str(err.value)


def test_joint_unknown_to_the_urdf(tmp_path):
    def rename(d):
        d["joints"][6]["name"] = "joint_seven"
        d["home"]["joint_seven"] = d["home"].pop("joint7")
        d["driver"]["device_ids"]["joint_seven"] = d["driver"]["device_ids"].pop("joint7")

    path = _write_modified(tmp_path, rename)
    with pytest.raises(ConfigError, match=r"joints\[6\].name: unknown joint 'joint_seven'"):
        load_description(path, "arm")


def test_limits_beyond_the_urdf(tmp_path):
    path = _write_modified(tmp_path, lambda d: d["joints"][1].__setitem__("upper", 2.5))
    with pytest.raises(ConfigError, match="exceed the URDF"):
        load_description(path, "arm")


def test_missing_and_unparsable_files(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_robot_config(tmp_path / "nope.yaml", "arm")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match="invalid YAML"):
        load_robot_config(bad, "arm")


def test_config_and_description_layer_imports_no_heavy_libraries():
    """Drivers and the twin import robot configs; that must stay cheap (no torch)."""
    import subprocess
    import sys

    code = "import sys, core.robots.description, deploy.cli; print(sorted(m for m in ('torch', 'pinocchio', 'open3d', 'sapien') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("joints,field,message", [
    ({"99": 0.1}, "bringup_grasp.joints.99", "unknown joint"),
    ({"1": 9.0}, "bringup_grasp.joints.1", "outside limits"),
])
def test_bringup_grasp_joints_are_checked(tmp_path, joints, field, message):
    data = yaml.safe_load((configs_dir() / "robots" / "leap.yaml").read_text())
    data["bringup_grasp"]["joints"] = joints
    path = tmp_path / "leap_bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as err:
        load_robot_config(str(path), "hand")
    assert err.value.field == field and message in str(err.value)


@pytest.mark.parametrize("bounds,field,message", [
    ({"max_height": 0.0}, "approaches[1].max_height", "must be > 0 m"),
    ({"min_height": "low"}, "approaches[1].min_height", "expected a number"),
    ({"min_height": 0.05, "max_height": 0.04}, "approaches[1].max_height", "not above min_height 0.05 m"),
])
def test_an_approach_height_bounds_are_checked(tmp_path, bounds, field, message):
    data = yaml.safe_load((configs_dir() / "robots" / "leap.yaml").read_text())
    data["approaches"][1].update(bounds)
    path = tmp_path / "leap_bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as err:
        load_robot_config(str(path), "hand")
    assert err.value.field == field and message in str(err.value)
