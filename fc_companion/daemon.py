"""``fc-companion run``: the fixed-rate MPFISMC-BL companion daemon.

One process, one thread. Each tick: drain the link (every datagram parsed alone, only the newest
sample of each message kept), advance the mission state machine, compute the controller, send the
commands the mission asks for and then the setpoint, log the tick. Real time: ticks on absolute
deadlines of a monotonic clock (no drift), overruns counted. Lockstep: a tick per new state of the
bundled sim, the setpoint echoing the state's stamp.

Mission lifecycle (``Phase``): CONNECT (autopilot heartbeat) → PREPARE (streams, parameters, health,
fresh state) → ARM → TAKEOFF (when landed) → STREAM (setpoints before the mode switch, as PX4 wants)
→ ENGAGE (OFFBOARD / GUIDED_NOGPS, ACK and heartbeat) → FLY (the trajectory) → LAND → DONE.
Failsafes: stale state → level hover for a grace period, then HOLD/LAND requested; autopilot
heartbeat lost → stop commanding, keep listening, back to CONNECT; autopilot reboot (time going
back) → controller reset, stop commanding; a pilot or GCS switching modes → yield for good;
non-finite controller output or an exception → level hover command, counted; SIGINT/SIGTERM →
HOLD (or LAND) requested, logs flushed, exit 0.
"""
from __future__ import annotations

import csv
import enum
import gc
import json
import logging
import math
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path

from fc_common.frames import euler_to_quat, quat_paper_to_ned

from . import metrics
from .config import CompanionConfig
from .link import M, MavLink
from .types import Command, Reference, VehicleState
from .vehicle import VehicleView

log = logging.getLogger(__name__)

EXIT_OK, EXIT_ABORTED, EXIT_CONFIG = 0, 1, 2

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5
RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
                5: "IN_PROGRESS", 6: "CANCELLED"}
LANDED_ON_GROUND, LANDED_IN_AIR = 1, 2

GC_EVERY_TICKS = 20                     # manual gen-0 collection, after a tick's setpoint
TYPE_MASK_ATTITUDE = 0b0000_0111        # body rates ignored: attitude + thrust
TYPE_MASK_RATES = 0b1000_0000           # ATTITUDE_IGNORE: body rates + thrust


class Phase(enum.Enum):
    CONNECT = "connect"
    PREPARE = "prepare"
    ARM = "arm"
    TAKEOFF = "takeoff"
    STREAM = "stream"
    ENGAGE = "engage"
    FLY = "fly"
    STALE = "stale"
    FAILSAFE = "failsafe"
    LAND = "land"
    LINK_LOST = "link_lost"
    DONE = "done"


# lockstep: phases in which the daemon echoes the sim's stamp without commanding (the vehicle is in
# an autopilot mode: preparing, arming, taking off, landing, in its failsafe)
ECHO_ONLY_PHASES = (Phase.PREPARE, Phase.ARM, Phase.TAKEOFF, Phase.LAND, Phase.FAILSAFE)


class CommandQueue:
    """COMMAND_LONG with acknowledgement: re-sent every ``timeout_s`` up to ``retries`` times, like
    MAVSDK. ``result(cmd)``: None while waiting, an MAV_RESULT, or 'timeout'."""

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

    def waiting(self, cmd: int) -> bool:
        return cmd in self._pending

    def clear(self) -> None:
        """Forget every pending command (they were meant for a vehicle we no longer know)."""
        self._pending.clear()
        self._results.clear()


@dataclass
class FlightStats:
    ticks: int = 0
    overruns: int = 0
    controller_errors: int = 0
    nonfinite_outputs: int = 0
    thrust_clipped: int = 0
    setpoints_sent: int = 0
    level_hover_ticks: int = 0
    lockstep_echoes: int = 0         # stamp echoes outside OFFBOARD (the autopilot ignores them)


class Daemon:
    """The companion daemon. ``run()`` is the process main loop; ``tick(now)`` one iteration (unit
    tests drive it with a fake link and a fake clock)."""

    def __init__(self, cfg: CompanionConfig, link: MavLink | None = None, clock=time.monotonic,
                 controller=None):
        self.cfg = cfg
        self.clock = clock
        lc = cfg.link
        self.link = link if link is not None else MavLink(lc.connect, lc.source_system, lc.source_component,
                                                          lc.signing_key_file, clock=clock)
        self.view = VehicleView(cfg.profile.autopilot, lc.target_system, lc.target_component,
                                lc.reboot_backstep_s, lc.state_source, lc.source_system, lc.source_component)
        self.commands = CommandQueue(lc.command_timeout_s, lc.command_retries)
        self.controller = controller
        self.traj = None
        self.phase = Phase.CONNECT
        self.phase_t = clock()
        self.phase_mt = self.phase_t              # mission time at the phase start (lockstep: sim time)
        self.exit_code: int | None = None
        self.exit_reason = ""
        self.stats = FlightStats()
        self.hover_thrust = cfg.output.hover_thrust
        self.torque_max = tuple(cfg.output.torque_max_nm)
        self._t0 = clock()
        self._hb_next = self._t0
        self._last_link_trouble = -math.inf
        self._expect_mode_change = False
        self._engage_stamp_ms: int | None = None
        self._engage_t: float | None = None
        self._fly_t_offset = 0.0                  # trajectory time already flown before a resume
        self._stale_since: float | None = None
        self._consecutive_errors = 0
        self._signal: int | None = None
        self._params_wanted: list[str] = []
        self._param_asked: dict[str, float] = {}
        self._streams_requested = False
        self._odometry_fallback_t: float | None = None
        self._streams_t = -math.inf
        self._engage_ack_hb: int | None = None     # heartbeat count when our mode switch was ACKed
        self._engage_cmd_stamp_ms: int | None = None
        self._guid_set = False
        self._land_reason = "landed"
        self._fly_wall: list | None = None          # wall clock at engage and at trajectory end
        self._land_exit = EXIT_OK
        self._failsafe_cause = ""                 # "stale" (link trouble) or "errors" (controller)
        # records
        self.csv = None
        self._csv_file = None
        self.history: list[tuple] = []
        self.lateness_us: list[float] = []
        self.compute_us: list[float] = []
        self.latency_us: list[float] = []
        self.bare_lateness_us: list[float] = []
        self._last_cmd: Command | None = None
        self._last_ref: Reference | None = None

    # ================================================================== setup
    def build_controller(self) -> None:
        """Controller and trajectory (imports numpy/osqp, builds the fuzzy table; after the first
        heartbeat so that the autopilot sees us quickly)."""
        if self.controller is None:
            from .control.baselines import make_controller
            name = {"mpfismc_bl": "mpfismc_bl", "ismc_bl": "ismc_bl_kmax", "pid": "pid_cascade"}[self.cfg.controller.kind]
            fuzzy = None
            if self.cfg.controller.fuzzy.enabled and name.startswith("mpfismc"):
                from .fuzzy_cache import cached_fuzzy_slope
                fuzzy = cached_fuzzy_slope(self.cfg.controller.fuzzy)
            self.controller = make_controller(self.cfg.controller, name, 1.0 / self.cfg.loop.rate_hz, fuzzy=fuzzy)

    def open_records(self, log_dir: str | Path) -> None:
        d = Path(log_dir)
        d.mkdir(parents=True, exist_ok=True)
        self.link.open_tlog(d / "flight.tlog")
        self._csv_file = open(d / "flight.csv", "w", newline="", buffering=1 << 16)
        self.csv = csv.writer(self._csv_file)
        self.csv.writerow(CSV_COLUMNS)

    # ================================================================== helpers
    def _set_phase(self, phase: Phase, now: float, why: str = "") -> None:
        if phase != self.phase:
            log.info("phase %s -> %s%s", self.phase.value, phase.value, f" ({why})" if why else "")
            self.phase = phase
            self.phase_t = now
            self.phase_mt = self.mission_time(now)

    def _exit(self, code: int, reason: str, now: float) -> None:
        if self.exit_code is None:
            self.exit_code = code
            self.exit_reason = reason
            (log.info if code == EXIT_OK else log.error)("mission end (exit %d): %s", code, reason)
            self._set_phase(Phase.DONE, now, reason)

    def _cmd(self, cmd: int, params: tuple, now: float) -> None:
        p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
        self.commands.submit(cmd, p, now)

    def _send_due_commands(self, now: float) -> None:
        v = self.view
        for cmd, p, tries in self.commands.due(now):
            if v.target_system == 0:
                continue
            self.link.send(self.link.mav.command_long_encode(v.target_system, v.target_component, cmd, tries, *p))

    def _mode_cmd(self, kind: str, now: float) -> None:
        """Ask for a mode by role: offboard, hold, land (profile-specific numbers)."""
        pr = self.cfg.profile
        if pr.autopilot == "px4":
            main, sub = {"offboard": (pr.offboard_main_mode, 0), "hold": (4, 3), "land": (4, 6)}[kind]
        else:
            main, sub = {"offboard": pr.guided_mode, "hold": pr.hold_mode, "land": pr.land_mode}[kind], 0
        self._cmd(M.MAV_CMD_DO_SET_MODE, (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub), now)
        if kind != "offboard":
            self._expect_mode_change = True

    def _in_control_mode(self) -> bool:
        """In OFFBOARD / GUIDED_NOGPS per the newest heartbeat; after an accepted mode switch, also
        until the first heartbeat that follows the ACK (lockstep sims beat at 1 Hz of sim time)."""
        pr = self.cfg.profile
        if self._engage_ack_hb is not None and self.view.hb_count == self._engage_ack_hb:
            return True
        return self.view.in_mode(pr.offboard_main_mode, pr.guided_mode)

    def _mode_settled(self, now: float) -> bool:
        """Act on the mode of the newest heartbeat only once a state received with or after it is
        held (or none came within stale_state_s): an autopilot that restarted shows it by its time
        going back in that state (a reboot), not in its heartbeat, and must not be taken for a pilot
        or a failsafe of the vehicle we knew."""
        v = self.view
        s = v.sample
        if s is None or v.hb_rx_s is None:
            return True
        return s.rx_s >= v.hb_rx_s or now - v.hb_rx_s > self.cfg.failsafe.stale_state_s

    def _ack(self, cmd: int):
        return self.commands.result(cmd)

    def _reason_text(self, since: float) -> str:
        texts = [t for (rx, _sev, t) in self.view.statustext if rx >= since]
        return f" (autopilot: {'; '.join(texts[-3:])})" if texts else ""

    def mission_time(self, now: float) -> float:
        """Lockstep: autopilot (sim) time of the newest state; real time: our monotonic clock."""
        if self.cfg.loop.lockstep and self.view.sample is not None:
            return self.view.sample.stamp_ms / 1000.0
        return now

    # ================================================================== one tick
    def drain(self, now: float) -> list[str]:
        events = []
        for msg, t_rx, addr in self.link.receive():
            ev = self.view.handle(msg, t_rx, addr)
            if "heartbeat" in ev and addr is not None:
                self.link.transport.set_peer(addr)
            if "ack" in ev:
                self.commands.on_ack(msg.command, msg.result, t_rx)
                if msg.result not in (MAV_RESULT_ACCEPTED, MAV_RESULT_IN_PROGRESS):
                    log.warning("command %d refused: %s", msg.command, RESULT_NAMES.get(msg.result, msg.result))
            if "statustext" in ev:
                log.info("autopilot: %s", self.view.statustext[-1][2])
            events.extend(ev)
        return events

    def tick(self, now: float, lateness_s: float = 0.0) -> None:
        """One iteration. In lockstep the controller runs and a setpoint goes out only on a state
        (new, or the sim re-announcing its frozen time); otherwise only housekeeping happens."""
        t_tick = now
        events = self.drain(now)
        if "reboot" in events:
            self._on_reboot(now)
        self._heartbeat(now)
        self._mission(now, events)
        self._send_due_commands(now)
        new_state = "state" in events
        if self.cfg.loop.lockstep and not (new_state or "state_repeat" in events):
            return
        self._setpoint(now, new_state)
        t_end = self.clock()
        self.stats.ticks += 1
        if self.phase in (Phase.FLY, Phase.STALE):
            self.lateness_us.append(lateness_s * 1e6)
            self.compute_us.append((t_end - t_tick) * 1e6)
        self._record(now, lateness_s, t_end - t_tick)

    def _heartbeat(self, now: float) -> None:
        """1 Hz; until a send succeeds (udpin knows no peer before the autopilot writes) every tick."""
        if now >= self._hb_next:
            if self.link.send(self.link.mav.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID,
                                                             0, 0, M.MAV_STATE_ACTIVE)):
                self._hb_next = now + 1.0

    # ------------------------------------------------------------------ mission state machine
    def _mission(self, now: float, events: list[str]) -> None:
        v, cfg, ph = self.view, self.cfg, self.phase
        if ph == Phase.DONE:
            return
        if self._signal is not None:
            self._on_signal(now)
            return
        hb_lost = v.known and v.heartbeat_age(now) > cfg.link.heartbeat_timeout_s
        if hb_lost and ph not in (Phase.CONNECT, Phase.LINK_LOST):
            self._last_link_trouble = now
            log.error("autopilot heartbeat lost for %.1f s: stop commanding, keep listening",
                      v.heartbeat_age(now))
            self._set_phase(Phase.LINK_LOST, now, "heartbeat lost")
            return
        getattr(self, "_ph_" + ph.value)(now, events)

    def _ph_connect(self, now, events):
        if self.view.known and self.view.heartbeat_age(now) < self.cfg.link.heartbeat_timeout_s:
            log.info("autopilot sysid %d compid %d, mode %s, %s", self.view.target_system,
                     self.view.target_component, self.view.mode, "armed" if self.view.armed else "disarmed")
            self._streams_requested = False
            self._set_phase(Phase.PREPARE, now)
        elif now - self.phase_t > self.cfg.link.connect_timeout_s:
            self._exit(EXIT_ABORTED, f"no autopilot heartbeat within {self.cfg.link.connect_timeout_s:g} s", now)

    def _request_streams(self, now: float) -> None:
        rate = self.cfg.loop.rate_hz
        interval = int(round(1e6 / rate))
        src = self.cfg.link.state_source
        wanted = []
        if src in ("auto", "odometry"):
            wanted.append((M.MAVLINK_MSG_ID_ODOMETRY, interval))
        if src == "attitude_position":
            wanted += [(M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, interval), (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, interval)]
        wanted += [(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 200_000), (M.MAVLINK_MSG_ID_SYS_STATUS, 500_000)]
        v = self.view
        for msg_id, us in wanted:     # fire-and-forget per stream: SET_MESSAGE_INTERVAL is idempotent
            self.link.send(self.link.mav.command_long_encode(v.target_system, v.target_component,
                                                             M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, us,
                                                             0, 0, 0, 0, 0))
        self._streams_requested = True
        self._streams_t = now
        if self._odometry_fallback_t is None and src == "auto" and not self.view.saw_odometry:
            self._odometry_fallback_t = now + 1.0

    def _ph_prepare(self, now, events):
        cfg, v = self.cfg, self.view
        if not self._streams_requested or (v.sample is None and now - self._streams_t > 2.0):
            self._request_streams(now)          # again every 2 s until a state arrives
            self._params_wanted = self._wanted_params()
        if self._odometry_fallback_t is not None and now > self._odometry_fallback_t and not v.saw_odometry:
            # no ODOMETRY: ask for ATTITUDE_QUATERNION + LOCAL_POSITION_NED (ArduPilot, older PX4)
            interval = int(round(1e6 / cfg.loop.rate_hz))
            for msg_id in (M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
                self.link.send(self.link.mav.command_long_encode(v.target_system, v.target_component,
                                                                 M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id,
                                                                 interval, 0, 0, 0, 0, 0))
            self._odometry_fallback_t = None
        self._ask_params(now)
        missing = [p for p in self._params_wanted if p not in v.params]
        fresh = v.state_age(now) < cfg.failsafe.stale_state_s
        healthy = v.sensors_ok is not False
        if fresh and healthy and not missing:
            if self.controller is None:
                self.build_controller()
            if not self._apply_params(now):
                return
            self._decide_start(now)
            return
        if missing and now - self.phase_t > 3.0:
            log.warning("parameters %s not received: using configured values", ", ".join(missing))
            self._params_wanted = [p for p in self._params_wanted if p in v.params]
        if now - self.phase_t > cfg.mission.health_timeout_s:
            what = "no fresh state" if not fresh else "sensors unhealthy"
            self._exit(EXIT_ABORTED, f"autopilot not ready within {cfg.mission.health_timeout_s:g} s: {what}", now)

    def _wanted_params(self) -> list[str]:
        out = []
        o = self.cfg.output
        if o.hover_thrust_param:
            out.append(o.hover_thrust_param)
        if o.mode == "torque":
            out += [p for p in o.torque_max_params if p]
        if o.mode == "rates":
            out += [p for p in o.rate_bandwidth_params if p]
        if self.cfg.profile.autopilot == "ardupilot":
            out.append("GUID_OPTIONS")
        return out

    def _ask_params(self, now: float) -> None:
        v = self.view
        for name in self._params_wanted:
            if name in v.params:
                continue
            if now - self._param_asked.get(name, -math.inf) >= 0.5:
                self._param_asked[name] = now
                self.link.send(self.link.mav.param_request_read_encode(v.target_system, v.target_component,
                                                                       name.encode(), -1))

    def _apply_params(self, now: float) -> bool:
        """Hover thrust, torque scale; ArduPilot: thrust must be thrust (GUID_OPTIONS bit 3)."""
        v, o = self.view, self.cfg.output
        if o.hover_thrust_param and o.hover_thrust_param in v.params:
            h = v.params[o.hover_thrust_param]
            if 0.05 <= h <= 0.95:
                if abs(h - self.hover_thrust) > 1e-6:
                    log.info("hover thrust %.3f from %s", h, o.hover_thrust_param)
                self.hover_thrust = h
            else:
                log.warning("%s = %g is implausible: keeping %.3f", o.hover_thrust_param, h, self.hover_thrust)
        if o.mode == "torque":
            got = [v.params.get(p) for p in o.torque_max_params]
            if all(g is not None and g > 0 for g in got):
                self.torque_max = tuple(got)
        if o.mode == "rates" and len(o.rate_bandwidth_params) == 3:
            got = [v.params.get(p) for p in o.rate_bandwidth_params]
            setter = getattr(self.controller, "set_rate_loop_bandwidth", None)
            if all(g is not None and g > 0 for g in got) and setter is not None:
                log.info("rate-loop bandwidth %s rad/s from %s", got, ", ".join(o.rate_bandwidth_params))
                setter(tuple(got))
        if self.cfg.profile.autopilot == "ardupilot":
            opts = int(v.params.get("GUID_OPTIONS", 0))
            if not opts & 8:
                if not self.cfg.profile.allow_thrust_option:
                    self._exit(EXIT_ABORTED, "ArduPilot GUID_OPTIONS bit 3 is not set: SET_ATTITUDE_TARGET thrust "
                                             "would be a climb rate; set it or allow_thrust_option", now)
                    return False
                if not self._guid_set:
                    self._guid_set = True
                    log.info("setting GUID_OPTIONS %d -> %d (thrust as thrust)", opts, opts | 8)
                    self.link.send(self.link.mav.param_set_encode(v.target_system, v.target_component,
                                                                  b"GUID_OPTIONS", float(opts | 8),
                                                                  M.MAV_PARAM_TYPE_REAL32))
                v.params.pop("GUID_OPTIONS", None)       # read back the value the autopilot took
                return False
        return True

    def _decide_start(self, now: float) -> None:
        v, mc = self.view, self.cfg.mission
        airborne = v.armed and v.landed_state != LANDED_ON_GROUND
        if airborne:
            self._set_phase(Phase.STREAM, now, "airborne: engage in the air")
        elif mc.on_ground == "abort":
            self._exit(EXIT_ABORTED, "vehicle on the ground and mission.on_ground is abort", now)
        elif self.cfg.profile.autopilot == "ardupilot":
            self._set_phase(Phase.STREAM, now, "ArduPilot: mode first, then arm")
        else:
            self._cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, (1,), now)
            self._set_phase(Phase.ARM, now)

    def _ph_arm(self, now, events):
        res = self._ack(M.MAV_CMD_COMPONENT_ARM_DISARM)
        if res is None:
            return
        if res != MAV_RESULT_ACCEPTED:
            self._exit(EXIT_ABORTED, f"arming refused: {RESULT_NAMES.get(res, res)}{self._reason_text(self.phase_t)}", now)
            return
        if not self.view.armed:
            if now - self.phase_t > 3.0:
                self._exit(EXIT_ABORTED, "arming acknowledged but the heartbeat never showed armed", now)
            return
        if self.cfg.profile.autopilot == "ardupilot":
            self._start_flight(now)             # GUIDED_NOGPS already engaged; the climb is ours
            return
        if self.cfg.mission.takeoff_by == "controller":
            self._set_phase(Phase.STREAM, now, "armed; the controller flies the climb")
            return
        v = self.view
        self.link.send(self.link.mav.param_set_encode(v.target_system, v.target_component, b"MIS_TAKEOFF_ALT",
                                                      float(self.cfg.mission.takeoff_alt_m), M.MAV_PARAM_TYPE_REAL32))
        self._cmd(M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, math.nan, math.nan, math.nan), now)
        self._set_phase(Phase.TAKEOFF, now)

    def _ph_takeoff(self, now, events):
        res = self._ack(M.MAV_CMD_NAV_TAKEOFF)
        if res is not None and res != MAV_RESULT_ACCEPTED:
            self._exit(EXIT_ABORTED, f"takeoff refused: {RESULT_NAMES.get(res, res)}{self._reason_text(self.phase_t)}", now)
            return
        v, s = self.view, self.view.sample
        alt = self.cfg.mission.takeoff_alt_m
        # done when the autopilot says so (in air, out of its takeoff mode: PX4 goes to HOLD) and the
        # climb has stopped, or at 90 % of the height; PX4's HOLD keeps where the climb ended
        in_takeoff_mode = v.autopilot == "px4" and v.in_mode(4, -1) and (v.custom_mode >> 24) & 0xFF == 2
        if s is not None and v.landed_state == LANDED_IN_AIR and abs(s.state.vel_m_s[2]) < 0.3 and (
                s.state.pos_m[2] >= 0.9 * alt or (not in_takeoff_mode and s.state.pos_m[2] >= 0.5 * alt)):
            self._set_phase(Phase.STREAM, now, f"took off to {s.state.pos_m[2]:.2f} m")
        elif now - self.phase_t > self.cfg.mission.takeoff_timeout_s:
            self._exit(EXIT_ABORTED, "takeoff did not reach its altitude in time", now)

    def _ph_stream(self, now, events):
        # level-hover setpoints flow from _setpoint(); after pre_stream_s ask for the mode
        if self.mission_time(now) - self.phase_mt >= self.cfg.mission.pre_stream_s:
            self._mode_cmd("offboard", now)
            self._engage_ack_hb = None
            self._engage_cmd_stamp_ms = self.view.sample.stamp_ms if self.view.sample else None
            self._set_phase(Phase.ENGAGE, now)

    def _ph_engage(self, now, events):
        cmd = M.MAV_CMD_DO_SET_MODE
        res = self._ack(cmd)
        if res is not None and res != MAV_RESULT_ACCEPTED:
            self._exit(EXIT_ABORTED, f"mode switch refused: {RESULT_NAMES.get(res, res)}{self._reason_text(self.phase_t)}", now)
            return
        if res == MAV_RESULT_ACCEPTED and self._engage_ack_hb is None:
            self._engage_ack_hb = self.view.hb_count
        if res == MAV_RESULT_ACCEPTED and self._in_control_mode():
            if self.cfg.profile.autopilot == "ardupilot" and not self.view.armed:
                self._cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, (1,), now)
                self._set_phase(Phase.ARM, now, "ArduPilot: arm in GUIDED_NOGPS")
                return
            self._start_flight(now)
        elif now - self.phase_t > self.cfg.mission.engage_timeout_s:
            self._exit(EXIT_ABORTED, f"the autopilot did not enter {'OFFBOARD' if self.cfg.profile.autopilot == 'px4' else 'GUIDED_NOGPS'} "
                                     f"within {self.cfg.mission.engage_timeout_s:g} s (mode {self.view.mode})"
                                     f"{self._reason_text(self.phase_t)}", now)

    def _start_flight(self, now: float) -> None:
        from .trajectory import make_trajectory
        s = self.view.sample
        self.controller.reset()
        # trajectory time 0 = the autopilot time at which it engaged: in lockstep the sim switches
        # mode while it holds the state our command was sent with
        if self.cfg.loop.lockstep and self._engage_cmd_stamp_ms is not None:
            self._engage_stamp_ms = self._engage_cmd_stamp_ms
        else:
            self._engage_stamp_ms = s.stamp_ms if s else 0
        self._engage_t = now
        self._fly_wall = [time.monotonic(), None]
        if self.traj is None:
            self.traj = make_trajectory(self.cfg.trajectory, s.state.pos_m if s else None,
                                        s.state.euler_rad[2] if s else None)
        self._set_phase(Phase.FLY, now, "mode switch accepted")

    def flight_time(self, now: float) -> float:
        """Trajectory time: since engagement (sim time in lockstep), plus time flown before a resume."""
        if self.cfg.loop.lockstep and self.view.sample is not None:
            return self._fly_t_offset + (self.view.sample.stamp_ms - self._engage_stamp_ms) / 1000.0
        return self._fly_t_offset + (now - self._engage_t)

    def _ph_fly(self, now, events):
        v, fs = self.view, self.cfg.failsafe
        if not self._in_control_mode():
            if self._mode_settled(now):
                self._left_control_mode(now)
            return
        if v.state_age(now) > fs.stale_state_s:
            self._last_link_trouble = now
            self._stale_since = now
            log.warning("state stale (%.0f ms): level hover for %.2f s", v.state_age(now) * 1e3, fs.stale_grace_s)
            self._set_phase(Phase.STALE, now, "stale state")
            return
        if self.flight_time(now) >= self.cfg.trajectory.duration_s:
            self._complete(now)

    def _ph_stale(self, now, events):
        v, fs = self.view, self.cfg.failsafe
        if not self._in_control_mode():
            if self._mode_settled(now):
                self._left_control_mode(now)
            return
        if v.state_age(now) <= fs.stale_state_s:
            log.info("state fresh again after %.0f ms", (now - self._stale_since) * 1e3)
            self._set_phase(Phase.FLY, now, "state fresh")
            return
        if now - self.phase_t >= fs.stale_grace_s:
            self._mode_cmd(fs.action, now)
            self._failsafe_cause = "stale"
            self._set_phase(Phase.FAILSAFE, now, f"stale state: {fs.action.upper()} requested")

    def _ph_failsafe(self, now, events):
        left = not self._in_control_mode()
        if left and not self._mode_settled(now):
            return
        if left and self._failsafe_cause == "stale" and self.cfg.failsafe.after_link_loss != "hold":
            # out of OFFBOARD after the state went stale: the autopilot's offboard-loss failsafe or our
            # own request, either way a link loss: land or resume as configured
            self._left_control_mode(now)
        elif left or now - self.phase_t > 3.0:
            self._exit(EXIT_ABORTED, f"aborted by a failsafe; vehicle in {self.view.mode}", now)

    def _left_control_mode(self, now: float) -> None:
        """The vehicle left OFFBOARD/GUIDED without us asking: autopilot failsafe or pilot/GCS."""
        fs = self.cfg.failsafe
        mode = self.view.mode
        if now - self._last_link_trouble <= fs.link_loss_memory_s or self.phase == Phase.STALE:
            log.warning("autopilot failsafe after link trouble: mode %s", mode)
            if fs.after_link_loss == "resume":
                self._fly_t_offset = self.flight_time(now)
                self._set_phase(Phase.STREAM, now, "resuming through the lifecycle")
            elif fs.after_link_loss == "land":
                self._mode_cmd("land", now)
                self._set_phase(Phase.LAND, now, "LAND after the autopilot's failsafe")
                self._land_reason = f"autopilot failsafe ({mode}) after link loss; landed"
                self._land_exit = EXIT_ABORTED
            else:
                self._exit(EXIT_ABORTED, f"aborted by the autopilot's failsafe after link loss (mode {mode})", now)
        else:
            self._exit(EXIT_ABORTED, f"vehicle taken out of control mode by the pilot or a ground station "
                                     f"(mode {mode}): yielding{self._reason_text(now - 2.0)}", now)

    def _complete(self, now: float) -> None:
        if self._fly_wall is not None:
            self._fly_wall[1] = time.monotonic()
        if self.cfg.mission.on_complete == "land":
            self._mode_cmd("land", now)
            self._land_reason = "mission flown; landed"
            self._land_exit = EXIT_OK
            self._set_phase(Phase.LAND, now, "trajectory complete")
        else:
            self._mode_cmd("hold", now)
            self._exit(EXIT_OK, "mission flown; HOLD requested", now)

    def _ph_land(self, now, events):
        v = self.view
        if not v.armed and now - self.phase_t > 0.2:
            self._exit(self._land_exit, self._land_reason, now)
        elif now - self.phase_t > self.cfg.mission.land_timeout_s:
            self._exit(EXIT_ABORTED, f"not disarmed within {self.cfg.mission.land_timeout_s:g} s of LAND", now)
        elif self._ack(M.MAV_CMD_DO_SET_MODE) not in (None, MAV_RESULT_ACCEPTED):
            self._exit(EXIT_ABORTED, "LAND refused by the autopilot", now)

    def _ph_link_lost(self, now, events):
        v = self.view
        if v.heartbeat_age(now) < 1.0 and self._mode_settled(now):
            log.info("autopilot heartbeat back (mode %s)", v.mode)
            if self._in_control_mode() and self.cfg.failsafe.after_link_loss == "resume":
                self._set_phase(Phase.FLY, now, "still in control mode")
            elif self.cfg.failsafe.after_link_loss == "resume":
                self._fly_t_offset = self.flight_time(now) if self._engage_t is not None else 0.0
                self._set_phase(Phase.PREPARE, now, "lifecycle again")
            elif self._in_control_mode():
                # the autopilot kept offboard through the outage: we do not know the vehicle now
                self._mode_cmd(self.cfg.failsafe.action, now)
                self._exit(EXIT_ABORTED, f"link lost; {self.cfg.failsafe.action.upper()} requested", now)
            elif self.cfg.failsafe.after_link_loss == "land":
                self._mode_cmd("land", now)
                self._set_phase(Phase.LAND, now, "LAND after the link loss")
                self._land_reason = f"heartbeat lost, back in {v.mode}: LAND requested after link loss; landed"
                self._land_exit = EXIT_ABORTED
            else:
                self._exit(EXIT_ABORTED, f"link lost; the autopilot is in {v.mode}: yielding", now)
        elif now - self.phase_t > self.cfg.link.connect_timeout_s:
            self._exit(EXIT_ABORTED, "autopilot heartbeat lost and not back", now)

    def _on_reboot(self, now: float) -> None:
        log.error("autopilot reboot detected (its time went backwards): controller reset, not commanding")
        if self.controller is not None:
            self.controller.reset()
        self.commands.clear()                 # nothing we asked the vehicle we knew goes to this one
        self._last_link_trouble = now
        if self.phase in (Phase.CONNECT, Phase.DONE):
            return
        if self.cfg.failsafe.after_link_loss == "resume":
            self._engage_t = None
            self._fly_t_offset = 0.0
            self.traj = None
            self._set_phase(Phase.CONNECT, now, "autopilot rebooted: lifecycle again")
        else:
            self._exit(EXIT_ABORTED, "autopilot rebooted mid-flight: not commanding a vehicle we no longer know", now)

    def request_stop(self, signum: int) -> None:
        self._signal = signum

    def _on_signal(self, now: float) -> None:
        action = self.cfg.failsafe.on_signal
        if self.phase in (Phase.FLY, Phase.STALE, Phase.ENGAGE, Phase.STREAM) and self.view.known:
            self._mode_cmd(action, now)
            self._send_due_commands(now)
            log.info("signal %d: %s requested", self._signal, action.upper())
            self._exit(EXIT_OK, f"stopped by signal {self._signal}; {action.upper()} requested", now)
        else:
            self._exit(EXIT_OK, f"stopped by signal {self._signal}", now)

    # ------------------------------------------------------------------ setpoints
    def _setpoint(self, now: float, new_state: bool) -> None:
        """Send this tick's setpoint if the phase streams one (ArduPilot: also while arming in
        GUIDED_NOGPS). Level hover before engagement, the controller's command in flight."""
        ph = self.phase
        v = self.view
        streaming = ph in (Phase.STREAM, Phase.ENGAGE, Phase.FLY, Phase.STALE) or (
            ph == Phase.ARM and self.cfg.profile.autopilot == "ardupilot" and self._in_control_mode())
        if not streaming or v.sample is None:
            self._last_cmd = None
            if self.cfg.loop.lockstep and v.sample is not None and ph in ECHO_ONLY_PHASES \
                    and not self._in_control_mode():
                # lockstep: the sim advances only on an echo of its stamp. A level-hover setpoint
                # echoes it; outside OFFBOARD the autopilot does not fly it (it is not a command).
                self._send_setpoint(None, v.sample.state, v.sample.stamp_ms)
                self.stats.lockstep_echoes += 1
            return
        sample = v.sample
        state = sample.state
        cmd = None
        if ph == Phase.FLY and v.state_age(now) <= self.cfg.failsafe.stale_state_s:
            t = self.flight_time(now)
            ref = self.traj(t)
            self._last_ref = ref
            try:
                cmd = self.controller.update(t, state, ref)     # the controller's time is t, not state.t_s
                if not _finite_command(cmd):
                    self.stats.nonfinite_outputs += 1
                    log.error("non-finite controller output at t=%.3f: level hover command", t)
                    cmd = None
                    self._consecutive_errors += 1
                else:
                    self._consecutive_errors = 0
            except ValueError as exc:         # refused input (non-finite state, time backwards)
                self.stats.controller_errors += 1
                self._consecutive_errors += 1
                log.error("controller refused its input at t=%.3f: %s", t, exc)
            except Exception:  # noqa: BLE001 - one failing tick must not stop the loop
                self.stats.controller_errors += 1
                self._consecutive_errors += 1
                log.exception("controller exception at t=%.3f: level hover command", t)
            if self._consecutive_errors >= self.cfg.failsafe.max_consecutive_errors:
                self._mode_cmd(self.cfg.failsafe.action, now)
                self._failsafe_cause = "errors"
                self._set_phase(Phase.FAILSAFE, now, f"{self._consecutive_errors} controller errors in a row")
        self._last_cmd = cmd
        sent = self._send_setpoint(cmd, state, sample.stamp_ms)
        t_send = self.clock()
        if sent:
            self.stats.setpoints_sent += 1
        if cmd is None:
            self.stats.level_hover_ticks += 1 if ph in (Phase.FLY, Phase.STALE) else 0
        if ph == Phase.FLY and new_state:      # read off the socket this tick → sent
            self.latency_us.append((t_send - sample.rx_s) * 1e6)

    def thrust_norm(self, thrust_n: float) -> float:
        """Newtons → 0..1: hover thrust ↔ m·g, linear (PX4 MPC_THR_HOVER / ArduPilot MOT_THST_HOVER)."""
        c = self.cfg.controller
        x = thrust_n / (c.mass_kg * c.gravity_m_s2) * self.hover_thrust
        if x > 1.0 or x < 0.0:
            self.stats.thrust_clipped += 1
            return 1.0 if x > 1.0 else 0.0
        return x

    def _send_setpoint(self, cmd: Command | None, state: VehicleState, stamp_ms: int) -> bool:
        """The MAVLink setpoint of the output mode, stamped with the state's time (the lockstep echo);
        ``cmd`` None → level hover at the current yaw with the hover thrust."""
        v, link, mode = self.view, self.link, self.cfg.output.mode
        ts, tc = v.target_system, v.target_component
        if cmd is None:
            thrust = self.hover_thrust
            if mode == "torque":
                return link.send_actuator_controls(stamp_ms * 1000, ts, tc, (0.0, 0.0, 0.0, thrust, 0.0, 0.0, 0.0, 0.0))
            if mode == "rates":
                return link.send_attitude_target(stamp_ms, ts, tc, TYPE_MASK_RATES, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0,
                                                 thrust)
            q = quat_paper_to_ned(euler_to_quat(0.0, 0.0, state.euler_rad[2]))
            return link.send_attitude_target(stamp_ms, ts, tc, TYPE_MASK_ATTITUDE, q, 0.0, 0.0, 0.0, thrust)
        thrust = self.thrust_norm(cmd.thrust_n)
        if mode == "attitude":
            q = quat_paper_to_ned(euler_to_quat(*cmd.attitude_rad))
            return link.send_attitude_target(stamp_ms, ts, tc, TYPE_MASK_ATTITUDE, q, 0.0, 0.0, 0.0, thrust)
        if mode == "rates":
            p, q_, r = cmd.body_rate_rad_s          # FLU → FRD
            return link.send_attitude_target(stamp_ms, ts, tc, TYPE_MASK_RATES, (1.0, 0.0, 0.0, 0.0), p, -q_, -r, thrust)
        tx, ty, tz = cmd.torque_nm                   # FLU → FRD, normalised by the torque at ±1
        tm = self.torque_max
        return link.send_actuator_controls(stamp_ms * 1000, ts, tc, (_clip1(tx / tm[0]), _clip1(-ty / tm[1]),
                                                                    _clip1(-tz / tm[2]), thrust, 0.0, 0.0, 0.0, 0.0))

    # ------------------------------------------------------------------ records
    def _record(self, now: float, lateness_s: float, compute_s: float) -> None:
        if self.phase not in (Phase.FLY, Phase.STALE):
            return
        s = self.view.sample
        cmd, ref = self._last_cmd, self._last_ref
        if s is None or ref is None:
            return
        st = s.state
        t = self.flight_time(now)
        if cmd is not None:
            d = cmd.diag
            self.history.append((t, st.pos_m, ref.pos_m, st.euler_rad, cmd.attitude_rad, d.error, cmd.thrust_n,
                                 cmd.torque_nm, cmd.ang_acc_rad_s2, d.s, d.k, d.lam))
        if self.csv is not None:
            if cmd is not None:
                d = cmd.diag
                row = (t, s.stamp_ms, self.phase.value, self.view.mode, *st.pos_m, *st.vel_m_s, *st.euler_rad,
                       *st.body_rate_rad_s, *ref.pos_m, *ref.vel_m_s, ref.yaw_rad, cmd.thrust_n,
                       self.thrust_norm(cmd.thrust_n), *cmd.attitude_rad, *cmd.body_rate_rad_s, *cmd.torque_nm,
                       *d.error, *d.s, *d.k, *d.lam, d.mpc_status, lateness_s * 1e6, compute_s * 1e6)
            else:
                row = (t, s.stamp_ms, self.phase.value, self.view.mode, *st.pos_m, *st.vel_m_s, *st.euler_rad,
                       *st.body_rate_rad_s, *ref.pos_m, *ref.vel_m_s, ref.yaw_rad, "", self.hover_thrust,
                       *([""] * 9), *([""] * 24), "level_hover", lateness_s * 1e6, compute_s * 1e6)
            self.csv.writerow(row)

    def flush(self) -> None:
        if self._csv_file is not None:
            self._csv_file.flush()
        self.link.flush()

    def close(self) -> None:
        self.flush()
        if self._csv_file is not None:
            self._csv_file.close()
            self._csv_file = None
        self.link.close()

    # ================================================================== main loops
    def calibrate_timer(self, duration_s: float) -> None:
        """A bare timer loop at the control rate with the same sleep as the flight loop."""
        if duration_s <= 0:
            return
        period = 1.0 / self.cfg.loop.rate_hz
        n = int(duration_s / period)
        nxt = self.clock() + period
        for _ in range(n):
            _sleep_until(nxt, self.clock)
            self.bare_lateness_us.append((self.clock() - nxt) * 1e6)
            nxt += period

    def run(self) -> int:
        """Real-time or lockstep loop until the mission ends; returns the exit status.

        Python's cyclic garbage collector is switched off for the loop and run by hand after a
        tick's setpoint is out (the tick allocates no cycles; an automatic gen-0 pass in the middle
        of a tick would land between reading the state and sending the setpoint)."""
        gc.collect()
        gc.freeze()
        gc.disable()
        try:
            if self.cfg.loop.lockstep:
                return self._run_lockstep()
            return self._run_real_time()
        finally:
            gc.enable()

    def _run_real_time(self) -> int:
        period = 1.0 / self.cfg.loop.rate_hz
        clock = self.clock
        nxt = clock()
        overrun_log = self.cfg.loop.overrun_log_every
        while self.exit_code is None:
            _sleep_until(nxt, clock)
            wake = clock()
            self.tick(wake, wake - nxt)
            nxt += period
            now = clock()
            if now > nxt:                    # overran one or more deadlines: keep the grid, skip them
                missed = int((now - nxt) / period) + 1
                self.stats.overruns += missed
                if self.phase == Phase.FLY and (self.stats.overruns - missed) // overrun_log != self.stats.overruns // overrun_log:
                    log.warning("control tick overran its deadline (%d overruns so far)", self.stats.overruns)
                nxt += missed * period
            if self.stats.ticks % 100 == 0:
                self.flush()
            if self.stats.ticks % GC_EVERY_TICKS == 0:
                gc.collect(0)
        self._linger()
        return self.exit_code

    def _run_lockstep(self) -> int:
        """A tick per new state (or a repeat of the current one); housekeeping ticks when idle."""
        clock = self.clock
        while self.exit_code is None:
            self.link.wait(0.05)
            self.tick(clock())
            if self.stats.ticks % 200 == 0:
                self.flush()
            if self.stats.ticks % GC_EVERY_TICKS == 0:
                gc.collect(0)
        self._linger()
        return self.exit_code

    def _linger(self) -> None:
        """After the end: let pending commands (HOLD/LAND) go out and be acknowledged (≤ 1 s)."""
        t_end = self.clock() + 1.0
        while self.clock() < t_end and any(self.commands.waiting(c) for c in (M.MAV_CMD_DO_SET_MODE,)):
            self.link.wait(0.05)
            now = self.clock()
            self.drain(now)
            self._send_due_commands(now)
        self.flush()

    # ================================================================== summary
    def summary(self) -> dict:
        out = {"exit_code": self.exit_code, "reason": self.exit_reason, "profile": self.cfg.profile_name,
               "output_mode": self.cfg.output.mode, "lockstep": self.cfg.loop.lockstep,
               "rate_hz": self.cfg.loop.rate_hz, "trajectory": self.cfg.trajectory.kind,
               "controller": getattr(self.controller, "name", None)}
        if self.history:
            cols = list(zip(*self.history))
            import numpy as np
            t = np.asarray(cols[0])
            err = np.asarray(cols[5])
            thr = np.asarray(cols[6])
            tq = np.asarray(cols[7])
            errors = {n: err[:, i] for i, n in enumerate(metrics.STATES)}
            signals = {"U": thr, "tau_phi": tq[:, 0], "tau_theta": tq[:, 1], "tau_psi": tq[:, 2]}
            fw = self._fly_wall
            out["flight"] = {"ticks": int(t.size), "t_end_s": float(t[-1]),
                             "wall_s": (fw[1] - fw[0]) if fw and fw[1] else None,
                             "whole_run": metrics.tracking_indices(t, errors, signals),
                             "window_0_40": metrics.tracking_indices(t, errors, signals, 0.0, 40.0),
                             "max_abs_error": {n: float(np.max(np.abs(err[:, i]))) for i, n in enumerate(metrics.STATES)}}
        out["loop"] = {"ticks": self.stats.ticks, "overruns": self.stats.overruns,
                       "lateness_us": metrics.timing_stats(self.lateness_us),
                       "bare_timer_lateness_us": metrics.timing_stats(self.bare_lateness_us),
                       "compute_us": metrics.timing_stats(self.compute_us),
                       "state_to_setpoint_us": metrics.timing_stats(self.latency_us)}
        out["counters"] = {"controller_errors": self.stats.controller_errors,
                           "nonfinite_outputs": self.stats.nonfinite_outputs,
                           "level_hover_ticks": self.stats.level_hover_ticks,
                           "thrust_clipped": self.stats.thrust_clipped,
                           "setpoints_sent": self.stats.setpoints_sent,
                           "mpc_failures": getattr(self.controller, "mpc_failures", 0),
                           "refused_frames": dict(self.link.refused),
                           "vehicle": dict(self.view.counters),
                           "sent": dict(self.link.sent), "received": dict(self.link.received)}
        return out


def _sleep_until(deadline: float, clock) -> None:
    """Sleep to an absolute deadline: coarse sleep, then a short spin for the last 0.2 ms."""
    while True:
        rem = deadline - clock()
        if rem <= 0.0:
            return
        if rem > 0.0005:
            time.sleep(rem - 0.0002)
        # spin the last fraction of a millisecond


def _clip1(x: float) -> float:
    return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)


def _finite_command(cmd: Command) -> bool:
    """One sum: a NaN or an infinity anywhere makes it non-finite (inf − inf is NaN)."""
    return math.isfinite(cmd.thrust_n + sum(cmd.attitude_rad) + sum(cmd.body_rate_rad_s) + sum(cmd.torque_nm))


CSV_COLUMNS = (["t_s", "stamp_ms", "phase", "mode", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s",
                "phi_rad", "theta_rad", "psi_rad", "p_rad_s", "q_rad_s", "r_rad_s",
                "x_ref_m", "y_ref_m", "z_ref_m", "vx_ref_m_s", "vy_ref_m_s", "vz_ref_m_s", "psi_ref_rad",
                "thrust_n", "thrust_norm", "phi_cmd_rad", "theta_cmd_rad", "psi_cmd_rad",
                "p_cmd_rad_s", "q_cmd_rad_s", "r_cmd_rad_s", "tau_phi_nm", "tau_theta_nm", "tau_psi_nm"]
               + [f"e_{c}" for c in metrics.STATES] + [f"s_{c}" for c in metrics.STATES]
               + [f"k_{c}" for c in metrics.STATES] + [f"lam_{c}" for c in metrics.STATES]
               + ["mpc_status", "lateness_us", "compute_us"])


def install_signal_handlers(daemon: Daemon) -> None:
    def handler(signum, _frame):
        daemon.request_stop(signum)
    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


def write_summary(daemon: Daemon, path: str | Path) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(daemon.summary(), indent=2, default=float) + "\n")
    os.replace(tmp, p)

