import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from core.messages import JointTargets
from core.robots.description import load_assembly
from core.robots.limits import JointLimits
from core.safety import CommandError
from planner.motion.trajectory import plan
from sim_twin.drivers import SimJointDriver
from sim_twin.scene import TwinScene


@pytest.fixture(scope="module")
def assembly():
    return load_assembly("leap", "xarm7")


def _drivers(assembly):
    scene = TwinScene(assembly)
    arm, hand = SimJointDriver(scene, assembly.arm.config), SimJointDriver(scene, assembly.hand.config)
    arm.connect()
    hand.connect()
    return scene, arm, hand


def test_home_is_held_and_targets_are_reached(assembly):
    scene, arm, hand = _drivers(assembly)
    scene.step(120)
    assert np.abs(scene.qpos() - assembly.home()).max() < 1e-3
    home = np.array(assembly.arm.config.home_vector())
    target = home + np.array([0.2, -0.1, 0.0, 0.3, 0.0, -0.2, 0.5])
    with pytest.raises(CommandError, match="rad/s"):  # a 0.5 rad jump is refused by the driver's rate check
        arm.command(JointTargets(0, "base", arm.joint_names, target))
    limits = JointLimits.from_joints(assembly.arm.config.joints)
    trajectory = plan(limits, home, target)  # streamed along a jerk-limited trajectory at 120 Hz instead
    for k in range(1, int(trajectory.duration * 120) + 2):
        arm.command(JointTargets(0, "base", arm.joint_names, np.array(trajectory.at_time(min(k / 120, trajectory.duration))[0])))
        scene.step(2)
    # LEAP: curl every finger halfway, by name ("1" is index MCP flexion, "12" thumb)
    curl = {"1": 0.8, "2": 0.6, "5": 0.8, "9": 0.8, "12": 1.0, "13": 0.5}
    for k in range(1, 11):  # hand targets stream too: at most 1.6 rad/s here
        hand.command(JointTargets(0, "base", tuple(curl), np.array(list(curl.values())) * k / 10))
        scene.step(12)
    scene.step(120)
    state = arm.read_state()
    assert np.abs(state.position - target).max() < 5e-3
    hstate = hand.read_state()
    for name, value in curl.items():
        assert hstate.position[hstate.names.index(name)] == pytest.approx(value, abs=0.02), name


def test_commands_are_clamped_and_bad_ones_refused(assembly):
    scene, arm, hand = _drivers(assembly)
    sent = arm.command(JointTargets(0, "base", ("joint7",), np.array([9.0])))
    assert sent.position.tolist() == [6.283185]
    with pytest.raises(CommandError, match="outside the workspace box"):  # folded back: the palm leaves the box
        arm.command(JointTargets(0, "base", ("joint4", "joint2"), np.array([9.0, -9.0])))
    assert arm.guard.rejections == {"workspace": 1}
    sent = hand.command(JointTargets(0, "base", ("15",), np.array([5.0])))
    assert sent.position.tolist() == [1.88]
    with pytest.raises(CommandError, match="unknown joints"):
        hand.command(JointTargets(0, "base", ("joint1",), np.array([0.0])))
    with pytest.raises(CommandError, match="non-finite"):
        arm.command(JointTargets(0, "base", ("joint1",), np.array([np.nan])))


def test_hand_drive_is_capped_at_the_effort_limit(assembly):
    """A 1.5 rad step asks the PD drive for ~15 N m; the LEAP motors give 0.95."""
    scene, arm, hand = _drivers(assembly)
    hand.command(JointTargets(0, "base", hand.joint_names, np.full(16, 1.0)))
    scene.step(1)
    effort = hand.read_state().effort
    assert np.abs(effort).max() <= 0.95 + 1e-9
    proximal = [hand.joint_names.index(n) for n in ("1", "5", "9", "12")]  # heavy links: still far from target
    assert np.allclose(effort[proximal], 0.95)


def test_hold_freezes_the_arm_keeps_the_grip_and_disable_goes_limp(assembly):
    scene, arm, hand = _drivers(assembly)
    arm.command(JointTargets(0, "base", ("joint1",), np.array([0.0])))
    for k in range(1, 25):  # joint1 moving at ~1 rad/s
        arm.command(JointTargets(0, "base", ("joint1",), np.array([k / 240.0])))
        scene.step(1)
    for k in range(1, 11):  # the index finger closing towards 1.5 rad
        hand.command(JointTargets(0, "base", ("1",), np.array([0.15 * k])))
        scene.step(12)
    arm.hold()
    hand.hold()
    held = arm.read_state().position.copy()
    scene.step(120)
    assert np.abs(arm.read_state().position - held).max() < 2e-3  # the arm stopped where it was
    index = hand.joint_names.index("1")
    assert hand.read_state().position[index] == pytest.approx(1.5, abs=0.02)  # the hand still closes on its target
    with pytest.raises(RuntimeError, match="before connect"):
        hand.disable()
        hand.command(JointTargets(0, "base", ("1",), np.array([0.0])))


def test_same_inputs_give_identical_trajectories(assembly):
    runs = []
    for _ in range(2):
        scene, arm, hand = _drivers(assembly)
        trace = []
        for k in range(60):
            arm.command(JointTargets(0, "base", ("joint1",), np.array([0.002 * k])))
            hand.command(JointTargets(0, "base", ("1", "5"), np.array([0.02 * k, 0.01 * k])))
            scene.step(4)
            trace.append(scene.qpos())
        runs.append(np.array(trace))
    assert np.array_equal(runs[0], runs[1])


def test_a_mesh_is_decomposed_once_and_kept_on_disk(tmp_path, monkeypatch):
    """The convex parts of a mesh object are written under the cache folder by the mesh's hash; a fresh
    process (the per-process cache cleared) reads them back instead of decomposing again."""
    from core.object_set import load_object_set
    from core.objects import cache_dir
    from sim_twin.objects import convex_decomposition

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    mesh = load_object_set().shape("composite_002").mesh_path
    convex_decomposition.cache_clear()
    parts = convex_decomposition(mesh)
    files = list(cache_dir("convex").glob("*.npz"))
    assert cache_dir("convex").is_relative_to(tmp_path) and len(files) == 1
    with np.load(files[0]) as data:
        stored = dict(data)
    assert len(stored) == 2 * len(parts) and np.array_equal(stored["v0"], parts[0][0])
    stored["v0"] = 2.0 * stored["v0"]  # marked, so that reading it back shows the file was used
    np.savez(files[0], **stored)
    convex_decomposition.cache_clear()
    again = convex_decomposition(mesh)
    assert np.array_equal(again[0][0], 2.0 * parts[0][0]) and np.array_equal(again[1][1], parts[1][1])
    convex_decomposition.cache_clear()


def test_a_conveyor_carries_its_object_at_its_velocity_from_its_start(assembly):
    from core.object_set import named_object
    from sim_twin.object_motion import Conveyor

    scene = TwinScene(assembly)
    scene.add_object(named_object("cylinder"), (0.5, -0.1))
    scene.add_object(named_object("sphere"), (0.4, 0.2))  # beside it, on the table: stays put
    scene.add_conveyor("cylinder", Conveyor(velocity=(0.02, 0.05), start_s=0.5))
    start = scene.object_pose("cylinder")[:3, 3].copy()
    rest = scene.object_pose("sphere")[:3, 3].copy()
    scene.step(int(0.5 / scene.config.timestep))
    assert np.linalg.norm(scene.object_pose("cylinder")[:3, 3] - start) < 1e-3  # not before its start
    scene.step(int(2.0 / scene.config.timestep))
    moved = scene.object_pose("cylinder")[:3, 3] - start
    assert np.allclose(moved[:2], [0.04, 0.10], atol=3e-3) and abs(moved[2]) < 1e-3  # 2 s at (2, 5) cm/s, upright
    assert np.linalg.norm(scene.object_pose("sphere")[:3, 3] - rest) < 1e-3


def test_a_nudging_tray_shifts_and_turns_its_object_within_the_bounds_smoothly(assembly):
    """A tray's random nudges (T(R,O)'s perturbation as an object on a table takes it): each within its
    bounds, the bounds used, the same for one seed, run smoothly (no jump in any physics step), and the box
    on the tray shifted and turned with it."""
    from core.object_set import named_object
    from sim_twin.object_motion import Conveyor

    nudged = Conveyor(velocity=(0.0, 0.0), nudge_translation=0.0125, nudge_rotation_deg=30.0, seed=3)
    ends = [nudged.tray_offset(0.25 * k) for k in range(41)]
    shifts = [np.linalg.norm(b[0] - a[0]) for a, b in zip(ends, ends[1:])]
    turns = [abs(b[1] - a[1]) for a, b in zip(ends, ends[1:])]
    assert max(shifts) <= 0.0125 + 1e-12 and max(turns) <= np.radians(30) + 1e-12
    assert max(shifts) > 0.009 and max(turns) > np.radians(22)
    fine = [nudged.tray_offset(t) for t in np.arange(0, 2.0, 1 / 240)]
    assert max(abs(b[1] - a[1]) for a, b in zip(fine, fine[1:])) < 2 * np.radians(30) / 60  # smoothstep: <= 1.5x the mean rate
    again = Conveyor(velocity=(0.0, 0.0), nudge_translation=0.0125, nudge_rotation_deg=30.0, seed=3)
    assert again.tray_offset(3.3)[1] == nudged.tray_offset(3.3)[1]
    assert Conveyor(velocity=(0.0, 0.0), nudge_rotation_deg=30.0, seed=4).tray_offset(3.3)[1] != nudged.tray_offset(3.3)[1]
    with pytest.raises(ValueError, match="interval"):
        Conveyor(nudge_interval=0.0)

    scene = TwinScene(assembly)
    scene.add_object(named_object("box"), (0.5, -0.1))
    scene.add_conveyor("box", nudged)
    start = scene.object_pose("box")
    scene.step(int(2.5 / scene.config.timestep))
    shift, yaw = nudged.tray_offset(scene.time)
    pose = scene.object_pose("box")
    assert abs(yaw) > np.radians(10)
    assert np.allclose(pose[:2, 3] - start[:2, 3], shift, atol=2e-3)
    turned = Rotation.from_matrix(pose[:3, :3] @ start[:3, :3].T).as_rotvec()
    assert abs(turned[2] - yaw) < np.radians(2) and np.linalg.norm(turned[:2]) < np.radians(1)  # upright
