"""``fc-companion run``: the MPFISMC-BL companion daemon — the wiring of its units.

One process, one thread. The units live in ``fc_companion.runtime`` (each testable alone):
clock (the autopilot's time, the mission clock, the link's round trip), commands, params,
readiness (start-up), envelope, output (setpoints), controller (chosen, designed, built off the
loop), records, mission (phases and failsafes, given its parts one by one), loop. This module owns
them and runs one tick:

    service(mono):  drain the link (every datagram parsed alone, stamped by the kernel on arrival),
                    feed the vehicle view and the autopilot clock, advance the mission, send due
                    commands, parameter reads/writes, heartbeat and TIMESYNC;
    control(...):   when a new state arrived (phase lock) or the fallback deadline passed: the
                    controller's command (or the level-hover/idle setpoint) as the output mode's
                    setpoint, stamped with the state's time (the lockstep echo); the tick recorded.

Real time: the loop waits on the socket until a state arrives or the fallback deadline, on the
autopilot's clock (``loop.clock``), so the state's age at send is our processing time. Lockstep
(bundled sim): a control tick per state, the setpoint echoing its stamp.
"""
from __future__ import annotations

import gc
import json
import logging
import math
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from .autopilots import dialect
from .config import CompanionConfig
from .link import M, MavLink
from .runtime.clock import AutopilotClock, MissionClock, TimeSync
from .runtime.commands import CommandQueue
from .runtime.controller import ControllerHost
from .runtime.envelope import Envelope
from .runtime.mission import (ECHO_ONLY_PHASES, EXIT_ABORTED, EXIT_CONFIG, EXIT_OK, EXIT_REFUSED, LANDED_ON_GROUND,
                              STREAMING_PHASES, Mission, MissionParts, Phase)
from .runtime.output import Output
from .runtime.params import ParamManager
from .runtime.readiness import Readiness, effective_rate_hz
from .runtime.stream_rates import StreamRates
from .runtime.state_file import VehicleState
from .runtime.records import CSV_COLUMNS, Records
from .datatypes import Command, Reference, make_reference
from .vehicle import VehicleView

log = logging.getLogger("fc_companion.daemon")

__all__ = ["Daemon", "Phase", "FlightStats", "install_signal_handlers", "write_summary", "CSV_COLUMNS",
           "EXIT_OK", "EXIT_ABORTED", "EXIT_CONFIG", "EXIT_REFUSED"]

GC_EVERY_TICKS = 20                     # manual gen-0 collection, after a tick's setpoint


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
    timesync_answered: int = 0


class Daemon:
    """The companion daemon. ``run()`` is the process main loop; ``tick(mono)`` one iteration (unit
    tests drive it with a fake link and a fake clock)."""

    def __init__(self, cfg: CompanionConfig, link: MavLink | None = None, clock=time.monotonic,
                 controller=None, progress: bool = False):
        self.cfg = cfg
        self.clock = clock
        lc = cfg.link
        self.link = link if link is not None else MavLink(lc.connect, lc.source_system, lc.source_component,
                                                          lc.signing_key_file, clock=clock)
        self.link.accept_only(VehicleView.handled_ids())
        self.rate_hz = effective_rate_hz(cfg, getattr(self.link.transport, "baud", None))
        self.period = 1.0 / self.rate_hz
        self.use_apclock = not cfg.loop.lockstep and cfg.loop.clock == "autopilot"
        self.apclock = AutopilotClock()
        self.dialect = dialect(cfg.profile)
        self.view = VehicleView(self.dialect, lc.target_system, lc.target_component,
                                lc.reboot_backstep_s, lc.state_source, lc.source_system, lc.source_component,
                                clock=self.apclock if self.use_apclock else None,
                                position_extrapolation_s=0.0 if cfg.loop.lockstep else lc.position_extrapolation_s)
        il = cfg.controller.inner_loop
        self.view.thrust_tau_s = il.thrust_tau_s if il.enabled else 0.0
        self.mission_clock = MissionClock(self.apclock, self.use_apclock, self.view, clock())
        self.timesync = TimeSync()
        self.commands = CommandQueue(lc.command_timeout_s, lc.command_retries)
        self.params = ParamManager(self.view, self._send_param_read, self._send_param_set)
        self.stream_rates = StreamRates(lc.stream_rate_window_s)
        self.view.rates = self.stream_rates          # every new state stamp counted (O(1))
        self.readiness = Readiness(self.view, lc.state_source, self.rate_hz, self._send_interval,
                                   report_every_s=cfg.mission.report_every_s, send_data_stream=self._send_data_stream,
                                   rates=self.stream_rates, min_rate_fraction=lc.stream_rate_min_fraction,
                                   rate_timeout_s=lc.stream_rate_timeout_s)
        c = cfg.controller
        self.output = Output(self.link, cfg.output.mode, c.mass_kg, c.gravity_m_s2, cfg.output.hover_thrust,
                             tuple(cfg.output.torque_max_nm))
        self.envelope = Envelope(cfg.envelope)
        self.records = Records()
        self.stats = FlightStats()
        self.controllers = ControllerHost(cfg, self.period, self.timesync, self.apclock, self.use_apclock,
                                          lambda: self.clock_rate, instance=controller,
                                          sample_rate=self.readiness.design_rate_hz,
                                          sample_rate_known=self.readiness.design_rate_known,
                                          reference_at=self._reference)
        self.mission = Mission(MissionParts(cfg, self.dialect, self.view, self.commands, self.params,
                                            self.readiness, self.envelope, self.output, self.mission_clock,
                                            self.controllers, self.send_due_commands,
                                            VehicleState(cfg.mission.state_file)))
        self.last_cmd: Command | None = None
        self.last_ref: Reference | None = None
        self.last_jump: tuple[float, float, float] | None = None
        self.progress = progress
        self._asked_off: set[int] = set()
        self._t0 = self.mono
        self._hb_next = -math.inf
        self._ts_next = -math.inf
        self._last_trigger_mono = -math.inf
        self._next_control_t = -math.inf
        self._progress_next = self.mono + 1.0
        self._prev_sample = None

    # ================================================================== compatibility views
    phase = property(lambda self: self.mission.phase)
    exit_code = property(lambda self: self.mission.exit_code)
    exit_reason = property(lambda self: self.mission.exit_reason)
    traj = property(lambda self: self.mission.traj)
    history = property(lambda self: self.records.history)
    lateness_us = property(lambda self: self.records.lateness_us)
    compute_us = property(lambda self: self.records.compute_us)

    @property
    def hover_thrust(self) -> float:
        return self.output.hover_thrust

    @hover_thrust.setter
    def hover_thrust(self, v: float) -> None:
        self.output.hover_thrust = v

    def thrust_norm(self, thrust_n: float) -> float:
        return self.output.thrust_norm(thrust_n)[0]

    def flight_time(self, mono: float | None = None) -> float:
        return self.mission.flight_time(self.now(self.mono if mono is None else mono))

    # ================================================================== clocks (the mission clock's)
    mono = property(lambda self: self.mission_clock.wall)

    @mono.setter
    def mono(self, v: float) -> None:
        self.mission_clock.wall = v

    def now(self, mono: float | None = None) -> float:
        """The mission clock: the autopilot's time (real time, ``loop.clock: autopilot``), else ours."""
        return self.mission_clock.now(mono)

    clock_rate = property(lambda self: self.mission_clock.rate)

    def state_age(self) -> float:
        return self.mission_clock.state_age()

    # ================================================================== the controller (runtime/controller.py)
    controller = property(lambda self: self.controllers.instance)

    def open_records(self, log_dir: str | Path) -> None:
        d = Path(log_dir)
        d.mkdir(parents=True, exist_ok=True)
        self.link.open_tlog(d / "flight.tlog")
        self.records.open(d)

    # ================================================================== sends
    def _target(self) -> tuple[int, int]:
        return self.view.target_system, self.view.target_component

    def _send_interval(self, msg_id: int, interval_us: int) -> None:
        ts, tc = self._target()
        self.link.send(self.link.mav.command_long_encode(ts, tc, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id,
                                                         interval_us, 0, 0, 0, 0, 0))

    def _send_data_stream(self, stream_id: int, hz: float, msg_id: int) -> None:
        """REQUEST_DATA_STREAM for the group that carries ``msg_id`` (the way a router resets it, the
        way to get it back); the group's other members the daemon had asked off, off again."""
        ts, tc = self._target()
        self.link.send(self.link.mav.request_data_stream_encode(ts, tc, stream_id, max(1, int(round(hz))), 1))
        for mid in self.dialect.data_streams.get(stream_id, ()):
            if mid != msg_id and mid in self._asked_off:
                self._send_interval(mid, -1)

    def _send_param_read(self, name: str) -> None:
        ts, tc = self._target()
        self.link.send(self.link.mav.param_request_read_encode(ts, tc, name.encode(), -1))

    def _send_param_set(self, name: str, value: float, ptype: int) -> None:
        ts, tc = self._target()
        self.link.send(self.link.mav.param_set_encode(ts, tc, name.encode(), value, ptype))

    # message ids that are not streams (sent on events), never worth a SET_MESSAGE_INTERVAL
    _NOT_STREAMS = frozenset({410, 411, 22, 77, 253, 111})   # EVENT, CURRENT_EVENT_SEQUENCE, PARAM_VALUE, ...

    def _streams_off(self) -> None:
        """Ask the autopilot once to stop each stream of its own that the daemon skips unparsed (a
        known message type it sent at least 3 times: a stream). Only the autopilot's own frames are
        counted (link.watch_source): another sender's are never a reason to send anything."""
        for mid, n in self.link.skipped_from_source.items():
            if n < 3 or mid in self._asked_off:
                continue
            self._asked_off.add(mid)
            if mid not in self._NOT_STREAMS and mid in M.mavlink_map:
                self._send_interval(mid, -1)

    def send_due_commands(self) -> None:
        v = self.view
        for cmd, p, tries in self.commands.due(self.mono):
            if v.target_system == 0:
                continue
            self.link.send(self.link.mav.command_long_encode(v.target_system, v.target_component, cmd, tries, *p))

    def _heartbeat(self, now: float) -> None:
        """1 Hz of the mission clock (what the autopilot's GCS failsafe counts); until a send
        succeeds (udpin knows no peer before the autopilot writes) every tick."""
        if now >= self._hb_next:
            if self.link.send(self.link.mav.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID,
                                                             0, 0, M.MAV_STATE_ACTIVE)):
                self._hb_next = now + 1.0

    def _timesync(self, now: float) -> None:
        iv = self.cfg.link.timesync_interval_s
        if iv > 0 and self.view.known and now >= self._ts_next:
            self._ts_next = now + iv
            ts1 = self.timesync.request(int(self.mono * 1e9))
            self.link.send(self.link.mav.timesync_encode(0, ts1))

    def _on_timesync(self, msg, rx: float) -> None:
        if msg.tc1 == 0:             # the autopilot syncs to us: answer with our clock
            self.link.send(self.link.mav.timesync_encode(int(self.mono * 1e9), msg.ts1))
            self.stats.timesync_answered += 1
        else:
            self.timesync.on_response(msg.ts1, int(rx * 1e9))

    # ================================================================== one tick
    def drain(self, mono: float) -> list[str]:
        events = []
        v = self.view
        now = None
        for msg, t_rx, addr in self.link.receive():
            ev = v.handle(msg, t_rx, addr)
            if not ev and v.target_system == 0:
                continue
            if now is None:
                now = self.now(mono)
            self.readiness.seen(msg.get_type(), now)
            if "heartbeat" in ev and addr is not None:
                self.link.transport.set_peer(addr)
            if "ack" in ev:
                self.commands.on_ack(msg.command, msg.result, t_rx)
                if msg.result not in (0, 5):
                    from .runtime.commands import RESULT_NAMES
                    log.warning("command %d refused: %s", msg.command, RESULT_NAMES.get(msg.result, msg.result))
            if "statustext" in ev:
                log.info("autopilot: %s", v.statustext[-1][2])
            if "timesync" in ev:
                self._on_timesync(msg, t_rx)
            if "state" in ev:
                self._check_jump(ev)
            events.extend(ev)
        return events

    def _check_jump(self, ev: list[str]) -> None:
        """A position step beyond what the velocity explains (or an ODOMETRY reset) is an estimator
        reset: the jump is kept for re-anchoring."""
        s, p = self.view.sample, self._prev_sample
        self._prev_sample = s
        if p is None or s is None:
            return
        dt = (s.stamp_ms - p.stamp_ms) / 1000.0
        (px, py, pz), (vx, vy, vz) = p.state.pos_m, p.state.vel_m_s
        sx, sy, sz = s.state.pos_m
        # (unrolled: the same floats as the element-wise sums, without three generators a state)
        jump = (sx - (px + vx * dt), sy - (py + vy * dt), sz - (pz + vz * dt))
        self.last_jump = jump
        jx, jy, jz = jump
        if "estimator_reset" not in ev and math.sqrt(jx * jx + jy * jy + jz * jz) > self.cfg.failsafe.position_jump_m:
            ev.append("position_jump")

    def service(self, mono: float) -> list[str]:
        """Drain the link and advance everything but the setpoint (the linger after the end, tests)."""
        events = self._receive(mono)
        self._housekeeping(self.now(mono), events)
        return events

    def _receive(self, mono: float) -> list[str]:
        self.mono = mono
        events = self.drain(mono)
        if "reboot" in events:
            self._prev_sample = None
            self.mission.on_reboot(self.now(mono))
        return events

    def _housekeeping(self, now: float, events: list[str]) -> None:
        """Heartbeat, TIMESYNC, streams off, the mission's step, parameters and commands."""
        self._heartbeat(now)
        self._timesync(now)
        # (not before the start-up has decided to act at all: asking streams off is a command)
        if self.cfg.link.disable_unused_streams and self.view.target_system and self.mission.phase != Phase.CONNECT:
            if self.link.watch_source is None:
                self.link.watch_source = (self.view.target_system, self.view.target_component)
            elif len(self.link.skipped_from_source) > len(self._asked_off):
                self._streams_off()
            if self.view.saw_odometry and self.cfg.link.state_source != "attitude_position" \
                    and M.MAVLINK_MSG_ID_LOCAL_POSITION_NED not in self._asked_off:
                # ODOMETRY is the state: the attitude and position streams are not read either
                for mid in (M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
                    self._asked_off.add(mid)
                    self._send_interval(mid, -1)
        self.mission.step(now, events, last_ref=self.last_ref, last_jump=self.last_jump)
        self.params.poll(self.mono)
        self.send_due_commands()

    def tick(self, mono: float, lateness_s: float | None = None) -> None:
        """One iteration: drain the link; the control tick if it is due (before the housekeeping, so
        that a state's setpoint leaves as soon as it can: the mission's step, parameters, commands,
        heartbeat follow); then the housekeeping. Real time, phase-locked: on a new state arriving
        at least half a period after the last tick's trigger, or at the fallback deadline.
        Lockstep: the housekeeping, then a control tick on a state (new, or the sim re-announcing
        its frozen time)."""
        events = self._receive(mono)
        now = self.now(mono)
        if self.cfg.loop.lockstep:
            # Lockstep: the housekeeping first. The sim steps on our echo of its stamp; what the
            # mission's step sends after the echo (the engage's DO_SET_MODE) reached it before or after
            # that step, and an ACK read with the next state took effect a tick late, as the two
            # datagrams happened to be scheduled: the scenario's start and the first controlled tick
            # were a period apart in some flights only (y ISE 17.4 or 25.5, one configuration). Before
            # the echo, the command is always handled at the state it was sent with, and a phase the
            # ACK starts is this tick's. (Real time keeps the setpoint first: its latency counts.)
            self._housekeeping(now, events)
            if "state" in events or "state_repeat" in events:
                self.control(now, mono, "state" in events, 0.0 if lateness_s is None else lateness_s)
            return
        trigger = self._control_due(now, mono, events)
        if trigger is not None:
            self.control(now, mono, "state" in events, mono - trigger if lateness_s is None else lateness_s)
        self._housekeeping(now, events)

    def _control_due(self, now: float, mono: float, events: list[str]) -> float | None:
        """The monotonic time of what triggers this control tick, or None when none is due."""
        new_state = "state" in events
        # Phase lock: a new state is a tick's trigger when it arrived at least half a period after what
        # triggered the last tick (a state's kernel arrival stamp, or a deadline), both on the monotonic
        # clock: not after the last tick's run, which a late wake-up delays while the next state comes on
        # time (measured: each wake-up ~2 ms late at 250 Hz cost the following state's tick).
        fresh = self.cfg.loop.phase_lock and new_state and \
            (self.view.sample.rx_s - self._last_trigger_mono) * self.clock_rate >= 0.5 * self.period
        due = now >= self._next_control_t
        if not (fresh or due):
            return None
        if fresh:
            trigger = self.view.sample.rx_s
            self._next_control_t = now + self.cfg.loop.fallback_periods * self.period
        else:
            # the deadline's wall time; keep the grid when not phase-locked
            trigger = mono - max(0.0, now - self._next_control_t) / self.clock_rate
            if self.cfg.loop.phase_lock or self._next_control_t == -math.inf:
                self._next_control_t = now + self.period
            else:                       # fixed rate: keep the grid, skipped deadlines counted
                nxt = self._next_control_t + self.period
                if now > nxt:
                    missed = int((now - nxt) / self.period) + 1
                    self.stats.overruns += missed
                    nxt += missed * self.period
                self._next_control_t = nxt
        self._last_trigger_mono = trigger
        return trigger

    def control(self, now: float, mono: float, new_state: bool, lateness_s: float) -> None:
        """This tick's setpoint, if the phase streams one (also while arming in the control mode,
        where the dialect arms there: ArduPilot in GUIDED_NOGPS). Level hover (idle on the ground) before engagement, the controller's
        command in flight; the tick recorded."""
        m, v = self.mission, self.view
        ph = m.phase
        streaming = ph in STREAMING_PHASES or (
            ph == Phase.ARM and self.dialect.arms_in_control_mode and m.in_control_mode())
        if streaming and ph in (Phase.FLY, Phase.STALE) and not m.in_control_mode():
            streaming = False               # out of OFFBOARD/GUIDED (this tick's heartbeat): the
            #                                 mission's step decides why; no setpoint meanwhile
        self.stats.ticks += 1
        if not streaming or v.sample is None:
            self.last_cmd = None
            if self.cfg.loop.lockstep and v.sample is not None and ph in ECHO_ONLY_PHASES \
                    and not m.in_control_mode():
                # lockstep: the sim advances only on an echo of its stamp. A level-hover setpoint
                # echoes it; outside OFFBOARD the autopilot does not fly it (it is not a command).
                self.output.send(None, v.sample.state, v.sample.stamp_ms, self._target())
                self.stats.lockstep_echoes += 1
            return
        sample = v.sample
        state = sample.state
        cmd = ref = None
        thrust = None
        position_mode = self.cfg.output.mode == "position"
        t = None
        if ph == Phase.FLY and self.state_age() <= self.cfg.failsafe.stale_state_s and not m.spooling(now):
            t = m.flight_time(now)
            ref = self._reference(t)
            self.last_ref = ref
            if not position_mode:
                setter = getattr(self.controller, "set_link_delay", None)
                if setter is not None:
                    setter(self._link_delay(now, state))
                cmd = self._run_controller(t, state, ref, now)
        if cmd is not None:
            thrust, clipped = self.output.thrust_norm(cmd.thrust_n)
            if clipped:
                self.stats.thrust_clipped += 1
        elif not position_mode and (v.landed_state == LANDED_ON_GROUND or m.spooling(now)):
            thrust = self.cfg.mission.idle_thrust         # level setpoint on the ground: idle
        self.last_cmd = cmd
        # a position carried between slow LOCAL_POSITION_NEDs follows the thrust commanded (vehicle.py)
        v.note_thrust(None if cmd is None else cmd.thrust_n, self.period)
        sent = self.output.send(cmd, state, sample.stamp_ms, self._target(), ref=ref, thrust=thrust)
        t_send = self.clock()
        handed = getattr(self.link.transport, "handed_at", None)
        if sent and handed is not None and self.clock is time.monotonic and handed <= t_send:
            t_send = handed                 # when the setpoint was handed to the socket
        if sent:
            self.stats.setpoints_sent += 1
        if cmd is None and ph in (Phase.FLY, Phase.STALE) and not position_mode:
            self.stats.level_hover_ticks += 1
        if ph in (Phase.FLY, Phase.STALE) and self.last_ref is not None:
            tr = t if t is not None else m.flight_time(now)
            self.records.tick(tr, sample, ph.value, v.mode, self.last_ref, cmd,
                              thrust if thrust is not None else self.output.hover_thrust, lateness_s,
                              t_send - mono, t_send - sample.rx_s, now, m.segment(tr), new_state)
        if self.progress:
            self._progress(now, t_send)

    def _reference(self, t: float) -> Reference:
        """The mission's trajectory at flight time ``t``, moved by its anchor (a re-anchoring after an
        estimator reset)."""
        m = self.mission
        ref = m.traj(t)
        a = m.anchor
        if a != (0.0, 0.0, 0.0):
            p = ref.pos_m
            ref = make_reference(ref.t_s, (p[0] + a[0], p[1] + a[1], p[2] + a[2]), ref.vel_m_s, ref.acc_m_s2,
                            ref.yaw_rad, ref.yaw_rate_rad_s, ref.yaw_acc_rad_s2)
        return ref

    def _link_delay(self, now: float, state) -> float:
        """From a sample's stamp to its setpoint taking effect at the autopilot (autopilot seconds):
        the uplink and the downlink (the TIMESYNC round trip) and the time the sample has waited
        here since it arrived, bounded to [0, 2] s."""
        rtt = self.timesync.rtt_s
        s = self.view.sample
        # arrival -> now, autopilot s (of the state's newest part: a position carried forward to the
        # attitude's stamp is as old as the attitude)
        here = self.mission_clock.age(s.rx_s) if s is not None else 0.0
        return min(2.0, max(0.0, here + (rtt if rtt is not None else 0.0) * self.clock_rate))

    def _run_controller(self, t: float, state, ref: Reference, now: float) -> Command | None:
        """The controller's command, or None (a level hover) when it fails: each failure counted,
        and told to the mission (which hands back after too many in a row)."""
        try:
            cmd = self.controller.update(t, state, ref)     # the controller's time is t, not state.t_s
        except ValueError as exc:         # refused input (non-finite state, time backwards)
            self.stats.controller_errors += 1
            log.error("controller refused its input at t=%.3f: %s", t, exc)
        except Exception:  # noqa: BLE001 - one failing tick must not stop the loop
            self.stats.controller_errors += 1
            log.exception("controller exception at t=%.3f: level hover command", t)
        else:
            if _finite_command(cmd):
                self.mission.controller_ok()
                return cmd
            self.stats.nonfinite_outputs += 1
            log.error("non-finite controller output at t=%.3f: level hover command", t)
        self.mission.controller_failed(now)
        return None

    def _progress(self, now: float, mono: float) -> None:
        if mono < self._progress_next:
            return
        m = self.mission
        tty = sys.stderr.isatty()
        self._progress_next = mono + (1.0 if tty else 10.0)
        s, r = self.view.sample, self.last_ref
        err = math.dist(s.state.pos_m, r.pos_m) if (s is not None and r is not None) else float("nan")
        t = m.flight_time(now) if m.engage_t is not None else 0.0
        line = (f"{m.phase.value:8s} t {t:6.1f} / {m.duration():.1f} s  position error {err:5.2f} m  "
                f"state age {self.state_age() * 1e3:5.1f} ms  x{self.clock_rate:.2g}")
        if tty:
            sys.stderr.write("\r" + line + "   ")
            sys.stderr.flush()
        else:
            log.info("%s", line)

    # ------------------------------------------------------------------ records
    def flush(self) -> None:
        self.records.flush()
        self.link.flush()

    def close(self) -> None:
        self.flush()
        self.records.close()
        self.link.close()

    def request_stop(self, signum: int) -> None:
        self.mission.signal = signum

    # ================================================================== main loops
    def calibrate_timer(self, duration_s: float) -> None:
        """A bare timer loop at the control rate with the same sleep as the flight loop."""
        from .runtime.loop import calibrate_timer
        calibrate_timer(self, duration_s)

    def run(self) -> int:
        from .runtime.loop import run
        return run(self)

    def wall_until_next_control(self) -> float:
        """Wall seconds until the next control deadline (for the loop's wait)."""
        if self._next_control_t == -math.inf:
            return 0.0
        return max(0.0, (self._next_control_t - self.now(self.clock())) / self.clock_rate)

    # ================================================================== summary
    def summary(self) -> dict:
        m = self.mission
        out = {"exit_code": m.exit_code, "reason": m.exit_reason, "profile": self.cfg.profile_name,
               "output_mode": self.cfg.output.mode, "lockstep": self.cfg.loop.lockstep,
               "rate_hz": self.rate_hz, "trajectory": self.cfg.trajectory.kind,
               "controller": getattr(self.controller, "name", None) if self.cfg.output.mode != "position"
               else "autopilot_position"}
        fw = m.fly_wall
        flight = self.records.flight_summary((fw[1] - fw[0]) if fw and fw[1] else None)
        if flight is not None:
            # the flight's span on this computer's monotonic clock (CLOCK_MONOTONIC, shared by every
            # process here): what another process measured meanwhile can be matched to it
            flight["monotonic_s"] = list(fw) if fw and fw[1] else None
            out["flight"] = flight
        rtt = self.timesync.rtt_s
        out["loop"] = {"ticks": self.stats.ticks, "overruns": self.stats.overruns,
                       "autopilot_clock_rate": self.clock_rate if self.use_apclock else None,
                       "link_rtt_ms": None if rtt is None else rtt * 1e3, **self.records.loop_summary()}
        out["startup"] = {"ready_s": None, "timeline": [list(x) for x in m.timeline],
                          "phases": [list(x) for x in m.phases],
                          "arm_refusals": m.arm_refusals}
        out["state_rates"] = {"messages": self.readiness.rate_summary(self.now(self.mono)),
                              "needed_hz": round(self.readiness.needed_hz, 2),
                              "design_rate_hz": self.controllers.design_rate_hz}
        out["envelope"] = self.envelope.limits()
        out["params_changed"] = {k: list(v) for k, v in self.params.changed().items()}
        out["counters"] = {"controller_errors": self.stats.controller_errors,
                           "nonfinite_outputs": self.stats.nonfinite_outputs,
                           "level_hover_ticks": self.stats.level_hover_ticks,
                           "thrust_clipped": self.stats.thrust_clipped,
                           "setpoints_sent": self.stats.setpoints_sent,
                           "estimator_resets": m.estimator_resets,
                           "mpc_failures": getattr(self.controller, "mpc_failures", 0),
                           "refused_frames": dict(self.link.refused),
                           "skipped_frames": self.link.skipped,
                           "kernel_drops": self.link.kernel_drops,
                           "vehicle": dict(self.view.counters),
                           "sent": dict(self.link.sent), "received": dict(self.link.received)}
        return out


def _finite_command(cmd: Command) -> bool:
    """One sum: a NaN or an infinity anywhere makes it non-finite (inf − inf is NaN)."""
    return math.isfinite(cmd.thrust_n + sum(cmd.attitude_rad) + sum(cmd.body_rate_rad_s) + sum(cmd.torque_nm))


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


_ = (gc, EXIT_CONFIG, EXIT_REFUSED)
