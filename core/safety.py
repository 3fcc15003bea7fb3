"""Safety limits enforced in the driver layer, independent of the planner.

Every command a driver sends passes a `CommandGuard`: unknown joints and
non-finite values are rejected; positions are clamped into the joint limits;
a step that implies a joint velocity or acceleration beyond the limits (with a
margin for timing jitter) is rejected; a palm outside the workspace box is
rejected; a rejected command is never sent and is counted by reason. The
watchdog tells the driver to hold when commands stop arriving. The motion
controller runs the same guard before it publishes, so a bad command is
caught twice.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from core.messages import JointTargets
from core.robots.description import Assembly
from core.robots.limits import JointLimits
from core.robots.workcell import Workspace


class CommandError(ValueError):
    """A command that cannot be sent safely; nothing was sent."""

    def __init__(self, reason: str, message: str):
        self.reason = reason
        super().__init__(message)


@dataclass(frozen=True)
class SafetyConfig:
    velocity_margin: float = 1.2
    """Reject a step implying more than this x the velocity limit (timing jitter allowance)."""
    acceleration_margin: float = 2.0
    acceleration_window_s: float = 0.1
    """Acceleration is judged from velocities over windows this long: second differences of commands
    one control period apart turn a millimetre of offset or a late packet into hundreds of rad/s^2."""
    watchdog_s: float = 0.2
    """Hold when no command arrived for this long."""
    max_step_interval_s: float = 0.1
    """Rates are judged over at most this interval: after a pause, a far target is still a jump."""
    workspace: Workspace = field(default_factory=Workspace)
    """Box the palm must stay inside (checked on arm commands)."""


PalmCheck = Callable[[dict[str, float]], str]
"""joint name -> position of the commanded configuration -> "" if allowed, else why not."""


def palm_workspace_check(assembly: Assembly, box: Workspace) -> PalmCheck:
    """Forward kinematics of the palm (joints not in the command at their home values) against `box`."""
    from core.robots.placo_model import WholeBodyModel

    model = WholeBodyModel(assembly)
    home = dict(zip(assembly.joint_names, assembly.home()))

    def check(configuration: dict[str, float]) -> str:
        model.set_joints([configuration.get(n, home[n]) for n in assembly.joint_names])
        palm = model.frame_pose(assembly.palm_link)[:3, 3]
        if box.contains(palm):
            return ""
        return (f"palm at ({palm[0]:.3f}, {palm[1]:.3f}, {palm[2]:.3f}) m is outside the workspace box "
                f"{box.lower} .. {box.upper}")

    return check


@dataclass
class CommandGuard:
    limits: JointLimits
    config: SafetyConfig = field(default_factory=SafetyConfig)
    workspace: PalmCheck | None = None
    rejections: dict[str, int] = field(default_factory=dict)
    _last: dict[str, tuple[float, float, float, float]] = field(default_factory=dict)
    """joint -> (arrival time s, stamp s, position, command time s) of the last sent command; command time
    advances by the longer of the arrival and stamp intervals (transport jitter does not compress it)."""
    _history: dict[str, deque] = field(default_factory=dict)
    """joint -> recent (command time s, position) of sent commands, for the windowed acceleration."""
    _last_command_s: float | None = None

    def clamp(self, targets: JointTargets) -> JointTargets:
        """Names and values checked, positions clamped into the limits (no rate checks)."""
        try:
            idx = self.limits.index(targets.names)
        except KeyError as exc:
            raise self._reject("unknown_joint", str(exc)) from None
        position = np.asarray(targets.position, dtype=float)
        if position.shape != (len(targets.names),):
            raise self._reject("malformed", f"{len(targets.names)} joint names but positions of shape {position.shape}")
        if not np.isfinite(position).all():
            bad = [n for n, v in zip(targets.names, position) if not np.isfinite(v)]
            raise self._reject("non_finite", f"non-finite targets for joints {bad}; nothing sent")
        return replace(targets, position=np.clip(position, self.limits.lower[idx], self.limits.upper[idx]))

    def check(self, targets: JointTargets, now_s: float) -> JointTargets:
        """`clamp`, then the rate and workspace checks against the last sent command; returns what to send."""
        sent = self.clamp(targets)
        idx = self.limits.index(sent.names)
        stamp_s = sent.stamp_ns / 1e9
        command_time = {}
        for name, i, q in zip(sent.names, idx, sent.position):
            if name not in self._last:
                command_time[name] = now_s
                continue
            t0, s0, q0, c0 = self._last[name]
            # the longer of the arrival and the stamp intervals: a burst of commands delayed by the transport
            # is judged at the pace it was sent, and stamps cannot make a real jump look slow
            interval = max(now_s - t0, stamp_s - s0, 0.0)
            command_time[name] = c0 + interval
            dt = min(interval, self.config.max_step_interval_s)
            if dt <= 0:
                continue
            v = (q - q0) / dt
            if abs(v) > self.config.velocity_margin * self.limits.velocity[i]:
                raise self._reject("velocity", f"joint {name}: step {q - q0:+.4f} rad in {dt * 1e3:.1f} ms is "
                                               f"{abs(v):.2f} rad/s (limit {self.limits.velocity[i]:.2f})")
            a = self._window_acceleration(name, command_time[name], q)
            if a is not None and abs(a) > self.config.acceleration_margin * self.limits.acceleration[i]:
                raise self._reject("acceleration", f"joint {name}: {abs(a):.1f} rad/s^2 over "
                                                   f"{self.config.acceleration_window_s * 1e3:.0f} ms windows "
                                                   f"(limit {self.limits.acceleration[i]:.1f})")
        if self.workspace is not None:
            configuration = {n: q for n, (_, _, q, _) in self._last.items()}
            configuration.update(zip(sent.names, map(float, sent.position)))
            why = self.workspace(configuration)
            if why:
                raise self._reject("workspace", why)
        horizon = 3 * self.config.acceleration_window_s
        for name, q in zip(sent.names, sent.position):
            t = command_time[name]
            self._last[name] = (now_s, stamp_s, float(q), t)
            history = self._history.setdefault(name, deque())
            history.append((t, float(q)))
            while history and t - history[0][0] > horizon:
                history.popleft()
        self._last_command_s = now_s
        return sent

    def reset(self, names, position, now_s: float) -> None:
        """Start rate checks from the measured state (on connect, after a hold)."""
        for name, q in zip(names, position):
            self._last[name] = (now_s, float("inf"), float(q), now_s)  # no stamp yet: arrival time only
            self._history[name] = deque([(now_s, float(q))])
        self._last_command_s = None

    def _window_acceleration(self, name: str, now_s: float, q: float) -> float | None:
        """(v over the last window - v over the window before) / window, or None without enough history."""
        window = self.config.acceleration_window_s
        history = self._history.get(name, ())
        a = next(((t, p) for t, p in reversed(history) if now_s - t >= window), None)
        if a is None:
            return None
        b = next(((t, p) for t, p in reversed(history) if a[0] - t >= window), None)
        if b is None:
            return None
        v1, v0 = (q - a[1]) / (now_s - a[0]), (a[1] - b[1]) / (a[0] - b[0])
        return (v1 - v0) / (0.5 * (now_s - b[0]))

    def watchdog_expired(self, now_s: float) -> bool:
        """Commands were flowing and stopped for longer than watchdog_s."""
        return self._last_command_s is not None and now_s - self._last_command_s > self.config.watchdog_s

    def _reject(self, reason: str, message: str) -> CommandError:
        self.rejections[reason] = self.rejections.get(reason, 0) + 1
        return CommandError(reason, message)
