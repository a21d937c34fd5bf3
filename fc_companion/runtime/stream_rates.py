"""The rate at which each state message is actually delivered, on the autopilot's clock.

A router between the autopilot and the companion can starve one stream while another flows: MAVProxy
sends REQUEST_DATA_STREAM (every stream group at ``--streamrate``, 4 Hz by default, every 15 s), and
ArduPilot resets each group's messages to that rate — LOCAL_POSITION_NED (group POSITION) drops to
4 Hz while ATTITUDE_QUATERNION (in no group) stays at 50 Hz. A link's bandwidth does it too.

:class:`StreamRates` measures it, O(1) a message: every new sample's stamp (time_boot_ms /
time_usec, the autopilot's own time: load on this computer or in the router does not change it)
counts in a window of ``window_s`` of autopilot time; when the window is full its rate is the
number of samples over the time they span. A window overdue (nothing new for longer) gives an upper
bound of the rate meanwhile, against the newest stamp of any monitored message. Pure: stamps in,
rates out."""
from __future__ import annotations

import math


class _Window:
    __slots__ = ("start_s", "count", "last_s", "rate_hz", "min_hz", "max_hz", "windows", "samples", "first_s")

    def __init__(self, stamp_s: float):
        self.start_s = stamp_s
        self.count = 0
        self.last_s = stamp_s
        self.rate_hz: float | None = None
        self.min_hz = math.inf
        self.max_hz = 0.0
        self.windows = 0
        self.samples = 1
        self.first_s = stamp_s


class StreamRates:
    """Delivered rates (Hz of the autopilot's clock) of the messages observed."""

    def __init__(self, window_s: float = 1.0):
        self.window_s = window_s
        self._w: dict[str, _Window] = {}
        self.newest_s = -math.inf           # the newest stamp of any message observed

    def observe(self, name: str, stamp_s: float) -> None:
        """A new sample of ``name`` stamped ``stamp_s`` (autopilot seconds; newer than the last)."""
        w = self._w.get(name)
        if stamp_s > self.newest_s:
            self.newest_s = stamp_s
        if w is None:
            self._w[name] = _Window(stamp_s)
            return
        w.count += 1
        w.samples += 1
        w.last_s = stamp_s
        span = stamp_s - w.start_s
        if span >= self.window_s:
            r = w.count / span
            w.rate_hz = r
            w.windows += 1
            if r < w.min_hz:
                w.min_hz = r
            if r > w.max_hz:
                w.max_hz = r
            w.start_s = stamp_s
            w.count = 0

    def rate(self, name: str) -> float | None:
        """The delivered rate of ``name`` (Hz), or None before a full window of it. A window
        overdue against the newest stamp of any monitored message (nothing new of ``name`` while the
        others flow) caps it at what that gap allows."""
        w = self._w.get(name)
        if w is None:
            return None
        span = self.newest_s - w.start_s
        if span >= 1.5 * self.window_s:
            bound = (w.count + 1) / span
            return bound if w.rate_hz is None else min(w.rate_hz, bound)
        return w.rate_hz

    def stats(self, name: str) -> dict | None:
        """What the summary reports of ``name``: the last window's rate, the lowest and highest
        window, the mean over everything seen, the windows counted."""
        w = self._w.get(name)
        if w is None:
            return None
        span = w.last_s - w.first_s
        return {"delivered_hz": _r(self.rate(name)), "min_hz": _r(w.min_hz if w.windows else None),
                "max_hz": _r(w.max_hz if w.windows else None),
                "mean_hz": _r((w.samples - 1) / span if span > 0 else None), "windows": w.windows,
                "samples": w.samples}

    def names(self) -> list[str]:
        return list(self._w)

    def windows(self, name: str) -> int:
        """Full windows of ``name`` measured so far (0 before the first)."""
        w = self._w.get(name)
        return 0 if w is None else w.windows

    def reset(self) -> None:
        """The autopilot rebooted (its time went back): measure afresh."""
        self._w.clear()
        self.newest_s = -math.inf


def _r(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else round(v, 2)
