"""The autopilot's clock, seen from the companion (pure: arrival times come in as arguments).

A real autopilot runs on its own clock: a SITL faster than the wall clock (PX4 SIH with
PX4_SIM_SPEED_FACTOR, ArduPilot --speedup), a flight controller whose crystal drifts. The daemon's
tick period, timeouts, failsafe timers and trajectory time follow the **autopilot's** time, which is
what its own failsafes count (COM_OF_LOSS_T, FS_GCS_TIMEOUT) and what is right on hardware too.

:class:`AutopilotClock` is fed (autopilot time of a message, our arrival time) pairs from every
time-stamped message (ODOMETRY, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, SYSTEM_TIME, TIMESYNC, ...).
Its rate (autopilot seconds per wall second) is the slope over a sliding window of a few wall
seconds; ``now(mono)`` is the newest stamp extrapolated at that rate, so while nothing arrives (an
outage) the autopilot's time goes on at its last measured rate. The output never goes backwards
(a stalled autopilot holds our estimate until its stamps catch up). Before any stamp arrives the
clock runs at ``default_rate`` from the first reading.

:class:`TimeSync` estimates the link's round trip from TIMESYNC exchanges (both PX4 and ArduPilot
answer a request with tc1 = 0 by echoing ts1 beside their own time in tc1).
"""
from __future__ import annotations

import math
from collections import deque

__all__ = ["AutopilotClock", "TimeSync"]


class AutopilotClock:
    def __init__(self, window_s: float = 5.0, min_baseline_s: float = 0.5, default_rate: float = 1.0,
                 rate_bounds: tuple[float, float] = (0.01, 1000.0), reboot_backstep_s: float = 2.0):
        self.window_s = window_s
        self.reboot_backstep_s = reboot_backstep_s
        self.min_baseline_s = min_baseline_s
        self.default_rate = default_rate
        self.rate_bounds = rate_bounds
        self.generation = -1                 # counts resets: stamps of before are void
        self.reset()

    def reset(self) -> None:
        """Forget everything (the autopilot rebooted: its time starts again from zero)."""
        self.generation += 1
        self._samples: deque[tuple[float, float]] = deque()   # (mono, autopilot s), increasing
        self._rate = self.default_rate
        self._origin: tuple[float, float] | None = None       # (mono, autopilot s) before any stamp
        self._last_now = -math.inf
        self.stamps = 0

    # ------------------------------------------------------------------ input
    def observe(self, autopilot_s: float, mono_s: float) -> None:
        """One message stamped ``autopilot_s`` arrived at ``mono_s``. Stamps not newer than the
        newest held are ignored (a slower stream's older sample, a duplicate); one older by more than
        ``reboot_backstep_s`` means the autopilot restarted: the clock starts again from it."""
        s = self._samples
        if s and autopilot_s <= s[-1][1]:
            if s[-1][1] - autopilot_s <= self.reboot_backstep_s:
                return
            self.reset()
            s = self._samples
        s.append((mono_s, autopilot_s))
        self.stamps += 1
        while len(s) > 2 and mono_s - s[0][0] > self.window_s:
            s.popleft()
        base = s[-1][0] - s[0][0]
        if base >= self.min_baseline_s:
            r = (s[-1][1] - s[0][1]) / base
            lo, hi = self.rate_bounds
            self._rate = lo if r < lo else (hi if r > hi else r)

    # ------------------------------------------------------------------ output
    @property
    def rate(self) -> float:
        """Autopilot seconds per wall second (1 on hardware, the speed-up of a SITL)."""
        return self._rate

    @property
    def synced(self) -> bool:
        return bool(self._samples)

    @property
    def rate_measured(self) -> bool:
        """The rate comes from stamps over at least ``min_baseline_s`` (not the default)."""
        s = self._samples
        return len(s) >= 2 and s[-1][0] - s[0][0] >= self.min_baseline_s

    def now(self, mono_s: float) -> float:
        """The autopilot's time now (s since its boot), never decreasing."""
        s = self._samples
        if s:
            m, a = s[-1]
            t = a + (mono_s - m) * self._rate
        else:
            if self._origin is None:
                self._origin = (mono_s, 0.0)
            t = self._origin[1] + (mono_s - self._origin[0]) * self._rate
        if t < self._last_now:
            t = self._last_now
        self._last_now = t
        return t

    @property
    def newest_stamp(self) -> float | None:
        """The newest autopilot time received (s), None before any."""
        return self._samples[-1][1] if self._samples else None

    def stamped_now(self, mono_s: float) -> float | None:
        """The autopilot's time from its newest stamp, extrapolated only over the wall time since that
        stamp arrived (no hold, no smoothing); None before any stamp. An interval between two of
        these readings is what the autopilot's own clock advanced — a stall of the autopilot (its
        clock stopped, its messages late) is not counted as its time while its stamps say otherwise."""
        s = self._samples
        if not s:
            return None
        m, a = s[-1]
        return a + (mono_s - m) * self._rate

    def wall_s(self, autopilot_dt_s: float) -> float:
        """Wall seconds for an interval of autopilot time (sleeping until an autopilot deadline)."""
        return autopilot_dt_s / self._rate


class TimeSync:
    """Round-trip time of the link from TIMESYNC request/response pairs (ns, our monotonic clock)."""

    def __init__(self, keep: int = 15):
        self._rtt: deque[float] = deque(maxlen=keep)
        self._pending: dict[int, int] = {}
        self.responses = 0

    def request(self, mono_ns: int) -> int:
        """The ts1 to send with tc1 = 0 (our clock, ns); remembered for its answer."""
        self._pending[mono_ns] = mono_ns
        if len(self._pending) > 20:
            for k in sorted(self._pending)[:-20]:
                del self._pending[k]
        return mono_ns

    def on_response(self, ts1_ns: int, mono_rx_ns: int) -> float | None:
        """An answer echoing our ts1: the round trip (s), or None if it is not one of ours."""
        if self._pending.pop(ts1_ns, None) is None:
            return None
        rtt = (mono_rx_ns - ts1_ns) * 1e-9
        if rtt < 0.0:
            return None
        self._rtt.append(rtt)
        self.responses += 1
        return rtt

    @property
    def rtt_s(self) -> float | None:
        """Median of the recent round trips (robust to one slow answer), None before any."""
        if not self._rtt:
            return None
        v = sorted(self._rtt)
        return v[len(v) // 2]


class MissionClock:
    """The mission's clock and the ages the mission reads on it.

    ``wall`` is this tick's monotonic time (set by the loop); ``now()`` the mission time: the
    autopilot's (real time, ``loop.clock: autopilot``) or ours; an age is wall time since arrival ×
    the autopilot clock's rate. ``view`` is the vehicle view (its newest state and heartbeat)."""

    def __init__(self, apclock: AutopilotClock, use_apclock: bool, view, wall: float = 0.0):
        self.apclock = apclock
        self.use_apclock = use_apclock
        self.view = view
        self.wall = wall

    def now(self, mono: float | None = None) -> float:
        m = self.wall if mono is None else mono
        return self.apclock.now(m) if self.use_apclock else m

    @property
    def rate(self) -> float:
        return self.apclock.rate if self.use_apclock else 1.0

    def age(self, rx_mono: float | None) -> float:
        """How old something received at ``rx_mono`` is now, in mission-clock seconds."""
        if rx_mono is None:
            return math.inf
        return (self.wall - rx_mono) * self.rate

    def heartbeat_age(self) -> float:
        """Since the autopilot's last heartbeat, in mission-clock seconds. On the autopilot's clock
        (real time, ``loop.clock: autopilot``) the smaller of the wall time since it arrived × the
        clock's rate and what the autopilot's own stamps say its clock advanced meanwhile: an
        autopilot starved for a moment (a SITL on a loaded machine: 1.2 s of wall at 2.5x, its
        odometry flowing again before its next 1 Hz heartbeat) has not lost its link, and a link that
        is down delivers no stamps either, so an outage counts as before."""
        v = self.view
        wall = self.age(v.hb_rx_s)
        if not self.use_apclock:
            return wall
        own = v.heartbeat_age_autopilot(self.wall)
        return wall if own is None else min(wall, own)

    def state_age(self) -> float:
        s = self.view.sample
        return math.inf if s is None else self.age(s.fresh_rx_s)
