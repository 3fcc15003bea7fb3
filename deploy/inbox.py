"""A node's input queues: one per port with its policy, delivered in arrival
order to the node's thread. Latest-only ports keep only the newest pending
message (a slow consumer skips stale frames instead of lagging); FIFO ports
keep up to `depth` and drop the oldest when full. Every drop is counted.
"""

from __future__ import annotations

import threading
from collections import deque
from typing import Any


class Inbox:
    def __init__(self, policies: dict[str, tuple[str, int]]):
        """policies: port -> ("latest" | "fifo", depth)."""
        self._policies = policies
        self._queues: dict[str, deque] = {p: deque() for p in policies}
        self._order: deque[str] = deque()  # one token per pending message, by arrival
        self.drops: dict[str, int] = {p: 0 for p in policies}
        self._ready = threading.Condition()
        self._woken = False

    def put(self, port: str, item: Any) -> None:
        policy, depth = self._policies[port]
        with self._ready:
            queue = self._queues[port]
            if policy == "latest":
                if queue:
                    queue[0] = item  # its token is already in line
                    self.drops[port] += 1
                    return
            elif len(queue) >= depth:
                queue.popleft()  # its token stays; get() skips tokens of emptied queues
                self.drops[port] += 1
            queue.append(item)
            self._order.append(port)
            self._ready.notify()

    def get(self, timeout: float) -> tuple[str, Any] | None:
        """The next (port, item) in arrival order, or None after `timeout` seconds."""
        with self._ready:
            while True:
                while self._order:
                    port = self._order.popleft()
                    if self._queues[port]:
                        return port, self._queues[port].popleft()
                if self._woken:
                    self._woken = False
                    return None
                if not self._ready.wait(timeout):
                    return None
                timeout = 0.0  # woken: take what arrived, do not wait twice

    def wake(self) -> None:
        """The next get() returns at once (None if nothing is queued), also when nobody waits yet."""
        with self._ready:
            self._woken = True
            self._ready.notify_all()
