"""Start-up like a companion that boots with its autopilot: what the autopilot must show before the
daemon acts, the streams it asks for (again, until they come), and what it still waits for, said
every few seconds.

The pieces, in order: a fresh vehicle state (ODOMETRY, or ATTITUDE_QUATERNION + LOCAL_POSITION_NED:
ArduPilot sends a local position only once its EKF has an origin), the parameters the daemon
reads, healthy sensors (SYS_STATUS), a usable estimate (ESTIMATOR_STATUS flags, else the AHRS bit),
and — when it must arm — the pre-arm check bit of SYS_STATUS. Pure logic: message arrival times
and the clocks come in; requests go out through ``send_interval``.

Serial links: the streams and the control rate are sized from the baud rate (a 57600-baud radio
carries ~5.7 kB/s each way): :func:`budget_rate_hz`.
"""
from __future__ import annotations

import logging

from collections import Counter

from ..link import M
from .stream_rates import StreamRates

EST_POS_HORIZ_ABS = 16          # ESTIMATOR_STATUS: absolute horizontal position (GPS)

log = logging.getLogger(__name__)

# bytes of one frame on the wire (MAVLink 2 header 10 + CRC 2 + payload, unsigned, untruncated)
FRAME_BYTES = {"ODOMETRY": 12 + 232, "ATTITUDE_QUATERNION": 12 + 48, "LOCAL_POSITION_NED": 12 + 28,
               "SET_ATTITUDE_TARGET": 12 + 39, "SET_POSITION_TARGET_LOCAL_NED": 12 + 53}
HOUSEKEEPING_BYTES_S = 300.0     # heartbeats, SYS_STATUS, EXTENDED_SYS_STATE, STATUSTEXT, acks


def budget_rate_hz(baud: int, state_source: str, fraction: float) -> float:
    """The fastest state stream (Hz) that fits ``fraction`` of a serial link's byte rate (10 bits a
    byte) beside the housekeeping traffic; the setpoints go the other way and are smaller."""
    per_state = FRAME_BYTES["ODOMETRY"] if state_source == "odometry" else \
        FRAME_BYTES["ATTITUDE_QUATERNION"] + FRAME_BYTES["LOCAL_POSITION_NED"]
    return max(1.0, (fraction * baud / 10.0 - HOUSEKEEPING_BYTES_S) / per_state)


def effective_rate_hz(cfg, baud: int | None) -> float:
    """The control (and state stream) rate: the configured one, capped on a serial link to what its
    baud rate carries (``link.stream_budget_fraction`` of it)."""
    rate = cfg.loop.rate_hz
    if baud:
        cap = budget_rate_hz(baud, cfg.link.state_source, cfg.link.stream_budget_fraction)
        if cap < rate:
            log.info("serial link at %d baud: control and state stream at %.0f Hz instead of %g Hz", baud, cap, rate)
            return float(int(cap))
    return rate


class Readiness:
    """Tracks the streams and answers "what is still missing?"."""

    def __init__(self, view, state_source: str, rate_hz: float, send_interval,
                 request_every_s: float = 2.0, report_every_s: float = 5.0, send_data_stream=None,
                 rates: StreamRates | None = None, min_rate_fraction: float = 0.8, rate_timeout_s: float = 5.0):
        self.view = view
        self.state_source = state_source
        self.rate_hz = rate_hz
        self.send_interval = send_interval          # f(msg_id, interval_us)
        self.request_every_s = request_every_s
        self.report_every_s = report_every_s
        self.last_rx: dict[str, float] = {}         # message type -> autopilot time of its last arrival
        self._asked: dict[int, float] = {}          # msg id -> autopilot time of the last request
        self._fallback_at: float | None = None      # auto: ask ATT_Q + LPOS if no ODOMETRY by then
        self._use_att_pos = state_source == "attitude_position"
        self._last_report: float | None = None
        self._waiting: set[str] = set()             # what the last report waited for
        self._said: dict[str, float] = {}           # line -> when it was last logged
        # the delivered rates (runtime/stream_rates.py): what the design needs, and what is asked
        # again when a state message comes slower
        self.rates = rates if rates is not None else StreamRates()
        self.send_data_stream = send_data_stream    # f(stream id, Hz, msg id): REQUEST_DATA_STREAM
        self.min_rate_fraction = min_rate_fraction
        self.rate_timeout_s = rate_timeout_s
        self.slow_lines: list[str] = []              # what is below, as start-up's "waiting for" lines
        self.slow_episodes: Counter = Counter()     # message -> times it fell below
        self.re_requests: Counter = Counter()       # message -> times it was asked for again
        self.below_s: Counter = Counter()           # message -> time it spent below (episodes ended)
        self._slow_since: dict[str, float] = {}
        self._reasked: dict[str, float] = {}

    # ------------------------------------------------------------------ streams
    def seen(self, msg_type: str, now: float) -> None:
        self.last_rx[msg_type] = now

    def wanted_streams(self) -> list[tuple[int, str, int]]:
        """(msg id, name, interval µs) of every stream the daemon needs."""
        iv = int(round(1e6 / self.rate_hz))
        out = []
        if self._use_att_pos:
            out += [(M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, "ATTITUDE_QUATERNION", iv),
                    (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, "LOCAL_POSITION_NED", iv)]
        else:
            out.append((M.MAVLINK_MSG_ID_ODOMETRY, "ODOMETRY", iv))
        out += [(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, "EXTENDED_SYS_STATE", 200_000),
                (M.MAVLINK_MSG_ID_SYS_STATUS, "SYS_STATUS", 500_000)]
        return out

    def optional_streams(self) -> list[tuple[int, str, int]]:
        """Asked for once (an autopilot without them refuses; the daemon does without): the
        autopilot's dialect says which."""
        return list(self.view.dialect.optional_streams)

    def request_streams(self, now: float, force: bool = False) -> None:
        """Ask (SET_MESSAGE_INTERVAL) for every wanted stream once (at our rate, whatever the
        autopilot streams by default), then again for each one not seen within
        ``request_every_s``, at most once per ``request_every_s`` each; ``auto`` falls back from
        ODOMETRY to ATTITUDE_QUATERNION + LOCAL_POSITION_NED when no ODOMETRY came within 1 s."""
        if self.state_source == "auto" and not self._use_att_pos and not self.view.saw_odometry:
            if self._fallback_at is None:
                self._fallback_at = now + 1.0
            elif now >= self._fallback_at:
                log.info("no ODOMETRY from the autopilot: asking for ATTITUDE_QUATERNION + LOCAL_POSITION_NED")
                self._use_att_pos = True
        for msg_id, _name, iv in self.optional_streams():
            if msg_id not in self._asked:
                self._asked[msg_id] = now
                self.send_interval(msg_id, iv)
        for msg_id, name, iv in self.wanted_streams():
            fresh = now - self.last_rx.get(name, -1e18) < self.request_every_s
            if fresh and not force and msg_id in self._asked:
                continue
            if force or now - self._asked.get(msg_id, -1e18) >= self.request_every_s:
                self._asked[msg_id] = now
                self.send_interval(msg_id, iv)

    # ------------------------------------------------------------------ delivered rates
    def state_messages(self) -> list[str]:
        """The messages the vehicle state is made of now."""
        return ["ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"] if self._use_att_pos else ["ODOMETRY"]

    @property
    def needed_hz(self) -> float:
        """The slowest a state message may come: ``link.stream_rate_min_fraction`` of the control
        rate (with phase lock the controller ticks on each new state: its sample period, the one
        the outer-loop design's hold and crossover bounds assume)."""
        return self.min_rate_fraction * self.rate_hz

    # full windows of a state message before its rate counts for the design: the first one straddles
    # the autopilot's default rate and the one asked for (a delayed link: ODOMETRY's first window read
    # 32.9 Hz where 66 came after, and the torque layers designed on it came out 10x too wide)
    DESIGN_WINDOWS = 2

    def design_rate_hz(self) -> float:
        """The rate the controller's samples come at: the control rate, or the slowest state
        message's delivered rate when that is below it (a message's rate counted from its second
        full window: ``design_rate_known``)."""
        got = [self.rates.rate(n) for n in self.state_messages() if self.rates.windows(n) >= self.DESIGN_WINDOWS]
        got = [g for g in got if g is not None]
        return min([self.rate_hz, *got])

    def design_rate_known(self) -> bool:
        """Every state message's rate measured past the stream request (or no rate check)."""
        return self.min_rate_fraction <= 0 or all(self.rates.windows(n) >= self.DESIGN_WINDOWS
                                                  for n in self.state_messages())

    def rates_unmeasured(self) -> list[str]:
        """State messages without a full window of their rate yet (start-up waits for one)."""
        if self.min_rate_fraction <= 0:
            return []
        return [n for n in self.state_messages() if n in self.last_rx and self.rates.rate(n) is None]

    def rate_cause(self, name: str) -> str:
        need = self.needed_hz
        flowing = [(n, r) for n in self.state_messages() if n != name
                   for r in (self.rates.rate(n),) if r is not None and r >= need]
        router = ("a router's stream-rate request (REQUEST_DATA_STREAM sets an autopilot's stream groups: for "
                  "MAVProxy its --streamrate option, 4 Hz by default; --streamrate -1 leaves the rates alone)")
        if flowing:
            n, r = flowing[0]
            return f"{router}, as {n} still comes at {r:.0f} Hz; or the link's bandwidth"
        return f"the link's bandwidth, or {router}"

    def rate_text(self, name: str, hz: float) -> str:
        return (f"{name} delivered at {hz:.1f} Hz of the autopilot's clock, below the {self.needed_hz:.0f} Hz the "
                f"control design needs (wanted {self.rate_hz:g} Hz); likely cause: {self.rate_cause(name)}")

    def check_rates(self, now: float) -> str | None:
        """Each state message's delivered rate against what the design needs: one that falls below
        is said (a warning naming it, its rate and the likely cause) and asked for again at once, both
        ways (SET_MESSAGE_INTERVAL; and the stream group that carries it where the dialect has
        groups: REQUEST_DATA_STREAM), then every ``request_every_s`` while it stays below. Returns
        the reason when one stayed below for ``rate_timeout_s`` after being asked again (start-up
        refuses, a flight hands back), else None; ``slow_lines`` says what is below."""
        self.slow_lines = []
        if self.min_rate_fraction <= 0:
            return None
        need = self.needed_hz
        expired = None
        for name in self.state_messages():
            hz = self.rates.rate(name)
            since = self._slow_since.get(name)
            if hz is None or hz >= need:
                if since is not None and hz is not None:
                    log.info("%s delivered at %.1f Hz again (%.1f s below %.0f Hz)", name, hz, now - since, need)
                    self.below_s[name] += now - since
                    del self._slow_since[name]
                continue
            if since is None:
                since = self._slow_since[name] = now
                self.slow_episodes[name] += 1
                log.warning("%s: asking for it again", self.rate_text(name, hz))
                self._reask(name, now)
            elif now - self._reasked.get(name, -1e18) >= self.request_every_s:
                self._reask(name, now)
            self.slow_lines.append(f"waiting for {name} at {need:.0f} Hz or more: {hz:.1f} Hz delivered")
            if expired is None and now - since >= self.rate_timeout_s:
                expired = f"{self.rate_text(name, hz)}; still below {now - since:.0f} s after asking for it again"
        return expired

    def _reask(self, name: str, now: float) -> None:
        msg_id = getattr(M, "MAVLINK_MSG_ID_" + name)
        self._reasked[name] = now
        self.re_requests[name] += 1
        hz = self.rate_hz
        group = self.view.dialect.data_stream_of(msg_id)
        if group is not None and self.send_data_stream is not None:
            self.send_data_stream(group, hz, msg_id)
        self._asked[msg_id] = now
        self.send_interval(msg_id, int(round(1e6 / hz)))

    def rate_summary(self, now: float | None = None) -> dict:
        """Per state message (and any other that fell below): its rates, how often and how long it
        was below, how often it was asked for again."""
        out = {}
        for name in self.rates.names():
            if name not in self.state_messages() and not self.slow_episodes[name]:
                continue
            st = self.rates.stats(name) or {}
            since = self._slow_since.get(name)
            below = self.below_s[name] + (now - since if since is not None and now is not None else 0.0)
            out[name] = {**st, "wanted_hz": self.rate_hz, "needed_hz": round(self.needed_hz, 2),
                         "below_episodes": self.slow_episodes[name], "below_s": round(below, 3),
                         "re_requests": self.re_requests[name]}
        return out

    # ------------------------------------------------------------------ what is missing
    def missing(self, now: float, state_fresh: bool, params_missing: list[str], need_prearm: bool,
                need_global: bool = False) -> list[str]:
        """What the daemon still waits for, each as the line it logs."""
        v = self.view
        out = []
        if not state_fresh:
            if self._use_att_pos:
                if "ATTITUDE_QUATERNION" not in self.last_rx:
                    out.append("waiting for ATTITUDE_QUATERNION: no attitude yet")
                if "LOCAL_POSITION_NED" not in self.last_rx or now - self.last_rx["LOCAL_POSITION_NED"] > 1.0:
                    out.append("waiting for LOCAL_POSITION_NED: no position estimate yet")
                if not out:
                    out.append("waiting for a fresh state")
            else:
                out.append("waiting for ODOMETRY: no state yet" if "ODOMETRY" not in self.last_rx
                           else "waiting for a fresh ODOMETRY")
        else:
            out += self.slow_lines
            out += [f"waiting for a full {self.rates.window_s:g} s of {n} to measure its rate"
                    for n in self.rates_unmeasured()]
        if params_missing:
            out.append("waiting for parameters " + ", ".join(params_missing))
        if v.sensors_ok is None:
            out.append("waiting for SYS_STATUS: sensor health not known yet")
        elif v.sensors_ok is False:
            out.append("waiting for healthy sensors: " + (", ".join(v.unhealthy_sensors) or "unhealthy") + " not healthy")
        if v.estimator_ok is False:
            flags = v.estimator_flags
            out.append("waiting for the estimator: " + (f"ESTIMATOR_STATUS flags 0x{flags:x}" if flags is not None
                                                        else "AHRS not healthy"))
        if need_global and v.estimator_flags is not None and not v.estimator_flags & EST_POS_HORIZ_ABS:
            out.append("waiting for an absolute horizontal position (GPS): the autopilot's take-off needs one")
        if need_prearm and v.prearm_ok is False:
            out.append("waiting for the pre-arm checks" + self._prearm_reason())
        return out

    def _prearm_reason(self) -> str:
        texts = [t for (_rx, _sev, t) in self.view.statustext if _is_prearm_text(t)]
        return f" (autopilot: {texts[-1]})" if texts else ""

    def report(self, now: float, missing: list[str]) -> None:
        """One line per change of what start-up waits for: a thing waited for is said when it starts
        (and not again if it comes back within ``report_every_s``: readiness that flickers for a few
        ticks is one line, not a burst), and while anything is missing one line every
        ``report_every_s`` says all of it."""
        new = [m for m in missing if m not in self._waiting
               and now - self._said.get(m, -1e18) >= self.report_every_s]
        for line in new:
            log.info("%s", line)
            self._said[line] = now
        if self._last_report is None or new:
            self._last_report = now
        elif missing and now - self._last_report >= self.report_every_s:
            log.info("still %s", "; ".join(missing))
            self._last_report = now
            for line in missing:
                self._said[line] = now
        self._waiting = set(missing)


def _is_prearm_text(text: str) -> bool:
    t = text.lower()
    return t.startswith(("prearm", "arm:")) or "arming denied" in t or "resolve system health" in t or "preflight" in t


def is_prearm_refusal(result: int, texts: list[str]) -> bool:
    """An arming refusal that comes with a pre-arm reason (retried): PX4's TEMPORARILY_REJECTED, or
    a refusal with a "PreArm:"/"Arming denied" STATUSTEXT (ArduPilot answers FAILED)."""
    if result == 1:                   # MAV_RESULT_TEMPORARILY_REJECTED (PX4: health not ready yet)
        return True
    # ArduPilot: MAV_RESULT_FAILED with its "PreArm: ..." / "Arm: ..." reasons; a DENIED is final
    return result == 4 and any(t.lower().startswith(("prearm", "arm:")) for t in texts)
