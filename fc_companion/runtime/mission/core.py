"""The mission's core: its phases, the parts it acts on (explicit collaborators, each a unit of
``runtime``), and the machine that dispatches a step to the phase's handler.

Times: ``now`` is the mission clock — the autopilot's time in real time (``runtime.clock``), the
wall clock in lockstep (where the sim's time only moves when we answer); ages of the held state
and heartbeat are on it too (``MissionClock``). What lasts in the vehicle's time (the envelope's
persistence, the estimator's grace) reads ``mission_time``: the sim's in lockstep."""
from __future__ import annotations

import enum
import logging
from dataclasses import dataclass
from typing import Callable

from ...link import M

log = logging.getLogger("fc_companion.daemon")

# exit codes: 0 flown (or stopped by a signal), 1 aborted by a failsafe or refused by the autopilot,
# 2 a bad configuration, 3 an airborne vehicle not taken over (mission.on_airborne): a restart policy
# (systemd RestartPreventExitStatus=2 3) must not restart the daemon into it again
EXIT_OK, EXIT_ABORTED, EXIT_CONFIG, EXIT_REFUSED = 0, 1, 2, 3
LANDED_ON_GROUND, LANDED_IN_AIR = 1, 2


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
STREAMING_PHASES = (Phase.STREAM, Phase.ENGAGE, Phase.FLY, Phase.STALE)
# phases in which the state's delivered rate is checked (readiness.check_rates): from start-up's
# preparation to the end of the flight
RATE_CHECKED_PHASES = (Phase.PREPARE, Phase.ARM, Phase.TAKEOFF, Phase.STREAM, Phase.ENGAGE, Phase.FLY, Phase.STALE)


@dataclass
class MissionParts:
    """What the mission acts on: the daemon's units, each testable alone, named one by one."""
    cfg: object                  # CompanionConfig
    dialect: object              # the autopilot's dialect (fc_companion.autopilots)
    view: object                 # VehicleView: what we know of the autopilot
    commands: object             # CommandQueue: COMMAND_LONGs, retries, ACKs
    params: object               # ParamManager: reads, writes read back, put back at the end
    readiness: object            # Readiness: streams asked for, what start-up still waits for
    envelope: object             # Envelope: the companion's safety limits
    output: object               # Output: hover thrust, torque scale of the setpoints
    clock: object                # MissionClock: now, the tick's wall time, ages
    controllers: object          # ControllerHost: the controller, built off the loop
    send_commands: Callable[[], None]    # send what the command queue has due, now
    vehicle_state: object        # state_file.VehicleState: the last daemon's record, and ours


class MissionCore:
    """The machine: the phase, its entry time and why, the exit; the helpers every phase uses.
    The phases' handlers (``_in_<phase>``) live in startup.py, flight.py and failsafes.py."""

    def __init__(self, parts: MissionParts):
        p = parts
        self.cfg, self.dialect, self.view, self.commands, self.params = p.cfg, p.dialect, p.view, p.commands, p.params
        self.readiness, self.envelope, self.output = p.readiness, p.envelope, p.output
        self.clock, self.controllers, self.send_commands = p.clock, p.controllers, p.send_commands
        self.vehicle_state = p.vehicle_state
        self.mode_left: int | None = None           # the mode asked for at a hand-back (the vehicle left in it)
        self.phase = Phase.CONNECT
        self.phase_t = self.clock.now()
        self.phase_mt = self.phase_t
        self.exit_code: int | None = None
        self.exit_reason = ""
        self.signal: int | None = None
        self.timeline: list[tuple[float, str, bool, str]] = []   # (autopilot s, mode, armed, phase)
        self.phases: list[tuple[float, str, str]] = []             # (autopilot s, phase entered, why)
        self.engage_ack_hb: int | None = None
        self.engage_shown = False               # a heartbeat after the engage ACK showed the control mode
        self.expect_mode_change = False
        # what the daemon's control step last flew and saw (given with each step)
        self.last_ref = None
        self.last_jump: tuple[float, float, float] | None = None
        self._handlers = {ph: getattr(self, "_in_" + ph.value) for ph in Phase if ph != Phase.DONE}

    def set_phase(self, phase: Phase, now: float, why: str = "") -> None:
        if phase != self.phase:
            log.info("phase %s -> %s%s", self.phase.value, phase.value, f" ({why})" if why else "")
            self.phases.append((round(now, 3), phase.value, why))
            self.phase = phase
            self.phase_t = now
            self.phase_mt = self.mission_time(now)

    def exit(self, code: int, reason: str, now: float) -> None:
        if self.exit_code is None:
            self.exit_code = code
            self.exit_reason = reason
            (log.info if code == EXIT_OK else log.error)("mission end (exit %d): %s", code, reason)
            self.set_phase(Phase.DONE, now, reason)
            if self.engage_t is not None:           # the vehicle was ours: say how it was left
                self.vehicle_state.close(self.state_record(now, "exited"))
            restored = self.params.restore_all()
            if restored:
                log.info("putting back parameters %s", ", ".join(restored))

    def cmd(self, command: int, params: tuple, now_wall: float | None = None) -> None:
        p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
        self.commands.submit(command, p, self.clock.wall if now_wall is None else now_wall)

    def state_record(self, now: float, status: str):
        """What this daemon did to the vehicle, for the state file."""
        from ..state_file import VehicleRecord
        v = self.view
        mode = self.mode_left if status == "exited" and self.mode_left is not None else v.custom_mode
        return VehicleRecord(v.target_system, status, mode, self.dialect.mode_name(mode), v.armed,
                             round(self.autopilot_time() or 0.0, 3),
                             self.trajectory_time(now) if self.engage_t is not None else None, self.trajectory_id(),
                             self.exit_code, self.exit_reason)

    def autopilot_time(self) -> float | None:
        """The autopilot's own time (its newest sample's stamp), None before the first."""
        s = self.view.sample
        return None if s is None else s.stamp_ms / 1000.0

    def mode_cmd(self, kind: str) -> None:
        """Ask for a mode by role: offboard, hold, land (the dialect's numbers)."""
        main, sub = self.dialect.mode_request(kind, self.cfg.output.mode)
        self.cmd(M.MAV_CMD_DO_SET_MODE, (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub))
        if kind != "offboard":
            self.expect_mode_change = True
            self.mode_left = self.dialect.custom_mode_of(main, sub)

    def in_control_mode(self) -> bool:
        """In OFFBOARD / GUIDED(_NOGPS) per the newest heartbeat; after an accepted mode switch, also
        until the first heartbeat that follows the ACK (lockstep sims beat at 1 Hz of sim time), and
        through one more showing the old mode until one shows the new: a link that reorders (a
        router, jitter) can bring a heartbeat sent before the switch after its ACK (seen: 50 ± 20 ms
        of delay, the ACK ahead of a heartbeat 5 ms older, the flight yielded 19 ms after it began).
        A switch that did not take shows the old mode in the next heartbeat too."""
        v = self.view
        ack_hb = self.engage_ack_hb
        if ack_hb is not None and v.hb_count == ack_hb:
            return True
        if self.dialect.in_control_mode(v.custom_mode, self.cfg.output.mode):
            if ack_hb is not None:
                self.engage_shown = True
            return True
        return ack_hb is not None and not self.engage_shown and v.hb_count == ack_hb + 1

    def mode_settled(self, now: float) -> bool:
        """Act on the mode of the newest heartbeat only once a state received with or after it is
        held (or none came within stale_state_s): an autopilot that restarted shows it by its time
        going back in that state (a reboot), not in its heartbeat, and must not be taken for a pilot
        or a failsafe of the vehicle we knew."""
        v = self.view
        s = v.sample
        if s is None or v.hb_rx_s is None:
            return True
        return s.rx_s >= v.hb_rx_s or self.clock.age(v.hb_rx_s) > self.cfg.failsafe.stale_state_s

    def ack(self, command: int):
        return self.commands.result(command)

    def reason_text(self, since_wall: float) -> str:
        texts = [t for (rx, _sev, t) in self.view.statustext if rx >= since_wall]
        return f" (autopilot: {'; '.join(texts[-3:])})" if texts else ""

    def recent_texts(self, since_wall: float) -> list[str]:
        return [t for (rx, _sev, t) in self.view.statustext if rx >= since_wall]

    def mission_time(self, now: float) -> float:
        """Lockstep: autopilot (sim) time of the newest state; real time: the mission clock."""
        v = self.view
        if self.cfg.loop.lockstep and v.sample is not None:
            return v.sample.stamp_ms / 1000.0
        return now

    def state_fresh(self) -> bool:
        return self.clock.state_age() < self.cfg.failsafe.stale_state_s

    def step(self, now: float, events: list[str], last_ref=None, last_jump=None) -> None:
        """Advance the machine on this tick's events; ``last_ref`` / ``last_jump``: the reference
        the control step last flew, the last estimate jump (re-anchoring)."""
        self.last_ref, self.last_jump = last_ref, last_jump
        v, cfg, ph = self.view, self.cfg, self.phase
        if "mode_change" in events:
            self.timeline.append((round(now, 3), v.mode, v.armed, ph.value))
        if not self.fence_applied and "param" in events:
            self._apply_fence()
        if ph == Phase.DONE:
            return
        if self.signal is not None:
            self.on_signal(now)
            return
        hb_lost = v.known and self.clock.heartbeat_age() > cfg.link.heartbeat_timeout_s
        if hb_lost and ph == Phase.PREPARE:
            # nothing commanded yet (not armed by us, no setpoint): a companion booting with its
            # autopilot waits for it again, within the start-up timeout, instead of giving up
            log.warning("autopilot heartbeat lost for %.1f s while preparing (nothing commanded yet): "
                        "waiting for it again", self.clock.heartbeat_age())
            self._ready_since = None
            self.set_phase(Phase.CONNECT, now, "heartbeat lost while preparing")
            return
        if hb_lost and ph not in (Phase.CONNECT, Phase.LINK_LOST):
            self.last_link_trouble = now
            log.error("autopilot heartbeat lost for %.1f s: stop commanding, keep listening", self.clock.heartbeat_age())
            self.set_phase(Phase.LINK_LOST, now, "heartbeat lost")
            return
        if ph in RATE_CHECKED_PHASES:
            starved = self.readiness.check_rates(now)
            if starved is not None:
                self.stream_starved(now, starved)
                return
        self._handlers[ph](now, events)
