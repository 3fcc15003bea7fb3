import subprocess
import sys

from deploy.cli import main


def test_robot_info_prints_dof_joints_limits_and_mount(capsys):
    assert main(["robot", "info", "--robot", "xarm7", "--hand", "leap"]) == 0
    out = capsys.readouterr().out
    assert "DoF: 7 + 16 = 23" in out
    assert "joint4" in out and "-0.192" in out and "3.927" in out
    assert "mount link7 -> base" in out


def test_robot_info_allegro(capsys):
    assert main(["robot", "info", "--robot", "xarm7", "--hand", "allegro"]) == 0
    out = capsys.readouterr().out
    assert "DoF: 7 + 16 = 23" in out and "joint_15.0" in out and "mount link7 -> palm_link" in out


def test_unknown_names_exit_non_zero_with_known_list(capsys):
    assert main(["robot", "info", "--robot", "xarm7", "--hand", "shadow"]) == 2
    assert "known hands: allegro, leap" in capsys.readouterr().err
    assert main(["robot", "info", "--robot", "panda"]) == 2
    assert "known arms: xarm7" in capsys.readouterr().err


def test_console_script_help():
    out = subprocess.run([sys.executable, "-m", "deploy.cli", "--help"], capture_output=True, text=True, check=True)
    assert "robot" in out.stdout


def test_export_collision_only(tmp_path, capsys):
    path = tmp_path / "out.urdf"
    assert main(["robot", "export", "--hand", "leap", "-o", str(path), "--no-visuals"]) == 0
    text = path.read_text()
    assert "<visual" not in text and "<material" not in text and 'name="hand_mount"' in text


def test_run_exit_status_is_the_verdict(capsys):
    """`deploy run` on a graph with a motion node exits 0 only when the object was lifted and held, and says
    so in one line; a graph without one exits on how the graph ran."""
    from core.messages import Status
    from deploy.cli.common import GRAPHS, TWIN_GRAPH
    from deploy.cli.run import _verdict
    from deploy.graph import load_graph
    from deploy.launcher import GraphResult

    twin = load_graph(TWIN_GRAPH)
    lifted = Status(5, "motion", 2, "verdict", "lifted: held 2.0 s with 3 fingers blocked")
    slipped = Status(5, "motion", 4, "verdict", "slipped: object slipped during the hold")
    assert _verdict(twin, GraphResult("requested", [lifted])) == 0
    assert capsys.readouterr().out.strip() == "verdict: lifted: held 2.0 s with 3 fingers blocked"
    assert _verdict(twin, GraphResult("requested", [slipped])) == 1
    assert _verdict(twin, GraphResult("node_failed", [lifted])) == 1
    assert _verdict(twin, GraphResult("requested", [])) == 1
    assert "verdict: none" in capsys.readouterr().out
    probe = load_graph(GRAPHS / "bus_probe.yaml")
    assert _verdict(probe, GraphResult("requested", [])) == 0
