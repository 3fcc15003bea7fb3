import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from core.object_set import named_object
from core.robots.description import load_assembly
from sim_twin.clock import LockstepClock, RealTimeClock
from sim_twin.object_motion import ConstantVelocity, RandomPerturbation
from sim_twin.scene import TwinScene


def test_constant_velocity_moves_5cm_per_second():
    poses = ConstantVelocity().poses(np.eye(4))
    assert len(poses) == 31
    steps = np.diff([p[:3, 3] for p in poses], axis=0)
    assert np.allclose(steps, [0.05 * 0.25, 0, 0])
    assert np.allclose(poses[-1][:3, 3], [0.05 * 7.5, 0, 0])


def test_random_perturbation_bounds_and_seed():
    script = RandomPerturbation()
    a, b, c = script.poses(np.eye(4), seed=1), script.poses(np.eye(4), seed=1), script.poses(np.eye(4), seed=2)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.allclose(a[-1], c[-1])
    shifts, angles = [], []
    for p, q in zip(a[:-1], a[1:]):
        shifts.append(np.linalg.norm(q[:3, 3] - p[:3, 3]))
        angles.append(np.degrees(Rotation.from_matrix(q[:3, :3] @ p[:3, :3].T).magnitude()))
    assert max(shifts) <= 0.0125 + 1e-12 and max(angles) <= 30 + 1e-9
    assert max(shifts) > 0.008 and max(angles) > 20  # the bounds are used, not just respected


def test_lockstep_never_waits_and_real_time_paces():
    lock = LockstepClock()
    t0 = time.monotonic()
    for _ in range(1000):
        lock.advance(0.01)
    assert time.monotonic() - t0 < 0.1 and lock.now_ns() == 10_000_000_000
    rt = RealTimeClock()
    t0 = time.monotonic()
    for _ in range(10):
        rt.advance(0.02)
    elapsed = time.monotonic() - t0
    assert 0.19 < elapsed < 0.5


def test_scripted_object_follows_the_motion_script():
    twin = TwinScene(load_assembly("leap", "xarm7"))
    twin.add_object(named_object("box"), (0.5, -0.2), scripted=True)
    start = twin.object_pose("box")
    script = ConstantVelocity(interval=0.25, steps=4)
    for pose in script.poses(start)[1:]:
        twin.move_object("box", pose)
        twin.step(60)  # 0.25 s at 240 Hz
    assert np.allclose(twin.object_pose("box")[:3, 3], start[:3, 3] + [0.05, 0, 0], atol=1e-4)
    twin.add_object(named_object("sphere"), (0.5, 0.2))
    with pytest.raises(ValueError, match="not scripted"):
        twin.move_object("sphere", start)
