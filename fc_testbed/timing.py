"""Timing in tests without timed assertions: a bare timer loop measured in the same run, and the
check of a telemetry stream against the sender's own clock.

``BareLoop``: a bare timer loop measured in the same run.

Tests never assert absolute timing (the VM stalls tens of ms; another job may hold both cores).
Where a real-time figure matters, the test runs this loop as its own process beside the one under
test: it sleeps to absolute deadlines of the monotonic clock at the same rate and does nothing
else (or holds the CPU for ``work_us`` a tick), skipping the deadlines it overran (the grid kept,
like the daemon's fallback timer), so its fraction of deadlines met is what the machine allowed a
loop of that rate while the test ran. The test then compares the real loop's fraction with it,
with a margin, over the whole run or over the span compared (``fraction_between``).

    with BareLoop(250.0) as bare:
        ...                                  # the flight
    bare.fraction                            # ticks run / deadlines elapsed, in [0, 1]
    bare.fraction_between(t0, t1)            # of the deadlines in [t0, t1] (monotonic s)

``stream_on_grid(stamps_us, interval_us)``: a stream checked in the sender's time, not the
receiver's: the bundled sim publishes each stream on a grid of its own clock (``publish_due`` at
``next_us += interval``; in real time, when it runs late, it catches up event by event on the same
grid), so the stamps of what arrives sit on that grid (to one plant step) whatever the load; a loaded
receiver can only lose datagrams (counted), never move them.
"""
from __future__ import annotations

import json
import signal
import subprocess
import sys

_LOOP = r"""
import json, select, signal, sys, time
period = 1.0 / float(sys.argv[1])
work_s = float(sys.argv[2]) * 1e-6
stop = []
signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
t0 = time.monotonic()
nxt = t0 + period
ticks = 0
missed = []                                         # the deadlines skipped, monotonic s (at most 20000)
sys.stdout.write("ready\n"); sys.stdout.flush()
while not stop:
    now = time.monotonic()
    if now < nxt:
        select.select([], [], [], nxt - now)
        continue
    ticks += 1
    nxt += period
    if work_s > 0.0:                                # the tick's work: CPU held for work_s
        end = time.monotonic() + work_s
        while time.monotonic() < end:
            pass
    now = time.monotonic()
    if now > nxt:                                   # overran: keep the grid, skip the missed deadlines
        n = int((now - nxt) / period) + 1
        if len(missed) < 20000:
            missed.extend(nxt + i * period for i in range(min(n, 20000 - len(missed))))
        nxt += n * period
elapsed = time.monotonic() - t0
sys.stdout.write(json.dumps({"ticks": ticks, "deadlines": int(elapsed / period), "elapsed_s": elapsed,
                             "t0": t0, "missed": missed}) + "\n")
"""


class BareLoop:
    """``nice``: the loop's niceness (that of the process it is compared with); ``work_us``: CPU
    time each tick holds (a busy spin), so that the loop needs of the scheduler what the loop it is
    compared with needs (0: a bare timer)."""

    def __init__(self, rate_hz: float, nice: int | None = None, work_us: float = 0.0):
        self.rate_hz = rate_hz
        self.nice = nice
        self.work_us = work_us
        self.result: dict | None = None
        self._proc: subprocess.Popen | None = None

    def __enter__(self) -> "BareLoop":
        from fc_testbed.harness import niced
        self._proc = subprocess.Popen(niced([sys.executable, "-c", _LOOP, repr(self.rate_hz), repr(self.work_us)],
                                                    self.nice),
                                      stdout=subprocess.PIPE, text=True)
        assert self._proc.stdout.readline().strip() == "ready"
        return self

    def __exit__(self, *exc) -> None:
        p = self._proc
        if p is None:
            return
        p.send_signal(signal.SIGTERM)
        try:
            out, _ = p.communicate(timeout=10)
            self.result = json.loads(out.strip().splitlines()[-1])
        except (subprocess.TimeoutExpired, ValueError, IndexError):
            p.kill()
            p.communicate()
            if exc[0] is None:
                raise

    @property
    def fraction(self) -> float:
        assert self.result is not None, "the bare loop has not finished"
        return min(1.0, self.result["ticks"] / max(1, self.result["deadlines"]))

    def fraction_between(self, t0_s: float, t1_s: float) -> float:
        """The fraction of its deadlines in [t0_s, t1_s] (monotonic s, as another process on this
        computer reads it) that the loop met: what the machine allowed it while that process did
        what is compared (a flight, not its start-up)."""
        assert self.result is not None, "the bare loop has not finished"
        period = 1.0 / self.rate_hz
        start = max(t0_s, self.result["t0"])
        end = min(t1_s, self.result["t0"] + self.result["elapsed_s"])
        deadlines = int((end - start) / period)
        if deadlines <= 0:
            return 0.0
        missed = sum(1 for t in self.result["missed"] if start <= t <= end)
        return max(0.0, 1.0 - missed / deadlines)


def message_stamp_us(m) -> int | None:
    """The sender's time stamp of a message, µs (``time_usec`` or ``time_boot_ms``), or None."""
    t = getattr(m, "time_usec", None)
    if t:
        return int(t)
    t = getattr(m, "time_boot_ms", None)
    return int(t) * 1000 if t else None


def stream_on_grid(stamps_us: list[int], interval_us: int, tol_us: int = 1000) -> dict:
    """{"n", "off_grid", "missing", "loss"}: every stamp must sit on the grid t0 + k·interval (k a
    whole number, increasing), within ``tol_us`` — one plant step of the sim (1 ms): it publishes at
    a step, so a due time between two steps comes out one step early or late, never drifting;
    "missing" counts the grid points between the first and the last stamp that did not arrive."""
    s = sorted(set(stamps_us))
    if not s:
        return {"n": 0, "off_grid": [], "missing": 0, "loss": 0.0}
    t0 = s[0]
    off, ks = [], []
    for t in s:
        k = round((t - t0) / interval_us)
        if abs(t - t0 - k * interval_us) > tol_us or (ks and k <= ks[-1]):
            off.append(t - t0)
        else:
            ks.append(k)
    missing = (ks[-1] - ks[0] + 1) - len(ks)
    return {"n": len(s), "off_grid": off[:10], "missing": missing, "loss": missing / max(1, len(ks) + missing)}
