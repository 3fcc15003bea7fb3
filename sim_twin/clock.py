"""Twin clocks. Lockstep: simulation time only, as fast as possible
(deterministic: tests, benchmarks). Real time: simulation paced to the wall
clock (`deploy run --twin`)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Union


@dataclass
class LockstepClock:
    """Never waits; `now_ns` is simulation time."""

    sim_time: float = 0.0

    def advance(self, seconds: float) -> None:
        self.sim_time += seconds

    def now_ns(self) -> int:
        return int(round(self.sim_time * 1e9))


@dataclass
class RealTimeClock:
    """Sleeps in `advance` so simulation time never runs ahead of the wall clock.

    When the physics is slower than real time it does not sleep, and `lag`
    says by how much simulation trails the wall clock.
    """

    sim_time: float = 0.0
    _wall_start: float = field(default_factory=time.monotonic)
    _unix_start_ns: int = field(default_factory=time.time_ns)

    def advance(self, seconds: float) -> None:
        self.sim_time += seconds
        ahead = self.sim_time - (time.monotonic() - self._wall_start)
        if ahead > 0:
            time.sleep(ahead)

    @property
    def lag(self) -> float:
        return max(0.0, time.monotonic() - self._wall_start - self.sim_time)

    def now_ns(self) -> int:
        """Unix time of the current simulation instant (what messages are stamped with)."""
        return self._unix_start_ns + int(round(self.sim_time * 1e9))


Clock = Union[LockstepClock, RealTimeClock]
