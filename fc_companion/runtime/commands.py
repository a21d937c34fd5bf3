"""COMMAND_LONG with acknowledgement, re-sent like MAVSDK does (0.5 s, 3 retries), on the wall
clock: a command's round trip is a property of the link, not of the autopilot's clock."""
from __future__ import annotations

import math

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_FAILED = 4
MAV_RESULT_IN_PROGRESS = 5
RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
                5: "IN_PROGRESS", 6: "CANCELLED"}


class CommandQueue:
    """``submit`` a command; ``due(now)`` gives what to (re)send; ``on_ack`` takes the answer.
    ``result(cmd)``: None while waiting, an MAV_RESULT, or 'timeout'."""

    def __init__(self, timeout_s: float, retries: int):
        self.timeout_s = timeout_s
        self.retries = retries
        self._pending: dict[int, list] = {}          # cmd -> [params, last_sent, tries, sent_t0]
        self._results: dict[int, object] = {}

    def submit(self, cmd: int, params: tuple, now: float) -> None:
        self._pending[cmd] = [params, -math.inf, 0, now]
        self._results.pop(cmd, None)

    def on_ack(self, cmd: int, result: int, t_ack: float) -> None:
        p = self._pending.get(cmd)
        if p is None or t_ack < p[3]:
            return
        if result == MAV_RESULT_IN_PROGRESS:
            p[1] = t_ack                               # keep waiting, do not resend yet
            return
        self._results[cmd] = result
        del self._pending[cmd]

    def due(self, now: float) -> list[tuple[int, tuple, int]]:
        out = []
        for cmd, p in list(self._pending.items()):
            if now - p[1] >= self.timeout_s:
                if p[2] > self.retries:
                    self._results[cmd] = "timeout"
                    del self._pending[cmd]
                    continue
                out.append((cmd, p[0], p[2]))
                p[1] = now
                p[2] += 1
        return out

    def result(self, cmd: int):
        return self._results.get(cmd)

    def forget(self, cmd: int) -> None:
        """Drop a command's result (before submitting it again)."""
        self._results.pop(cmd, None)

    def waiting(self, cmd: int) -> bool:
        return cmd in self._pending

    def clear(self) -> None:
        """Forget every pending command (they were meant for a vehicle we no longer know)."""
        self._pending.clear()
        self._results.clear()
