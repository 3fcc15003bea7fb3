"""Driver interfaces: the hardware drivers and the twin's simulated drivers
implement these, so a graph swaps one for the other by class path only.

Joints are named and ordered as in the robot config (radians); conversion to
device units happens only inside a driver.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from core.messages import JointState, JointTargets, RGBDFrame


class JointDriver(ABC):
    """An arm or a hand: position-controlled joints with state feedback."""

    joint_names: tuple[str, ...]

    @abstractmethod
    def connect(self) -> None:
        """Open the device and bring it to a state that accepts commands."""

    @abstractmethod
    def read_state(self) -> JointState:
        """Positions, velocities, efforts and active faults, timestamped."""

    @abstractmethod
    def command(self, targets: JointTargets) -> JointTargets:
        """Send position targets; returns what was actually sent after clamping to the limits."""

    @abstractmethod
    def hold(self) -> None:
        """Stop following targets: an arm holds its current position; a hand keeps its last targets
        (holding its measured position would release the grip on what it carries)."""

    @abstractmethod
    def disable(self) -> None:
        """Remove power from the joints (motors limp / brakes on)."""

    @abstractmethod
    def close(self) -> None:
        """Release the device; safe to call twice."""


class CameraDriver(ABC):
    """A depth camera (RealSense, the twin's, or a replay)."""

    frame_id: str

    @abstractmethod
    def connect(self) -> None:
        """Open the device and start streaming."""

    @abstractmethod
    def read_frame(self) -> RGBDFrame:
        """The newest frame: depth in mm, intrinsics, capture timestamp."""

    @abstractmethod
    def close(self) -> None:
        """Stop streaming and release the device; safe to call twice."""
