"""Failsafes: stale state → level hover for a grace period, then HOLD/LAND requested; autopilot
heartbeat lost → stop commanding, keep listening (and after it: hold, land or resume); autopilot
reboot → controller reset, stop commanding; a pilot or GCS switching modes → yield for good; the
estimate reported bad, the vehicle leaving the safety envelope, or too many controller errors in a
row → control handed back (HOLD/LAND) with the reason; SIGINT/SIGTERM → HOLD (or LAND) requested
and acknowledged."""
from __future__ import annotations

import logging
import math

from ...link import M
from .core import EXIT_ABORTED, EXIT_OK, Phase

log = logging.getLogger("fc_companion.daemon")


class Failsafes:
    def _init_failsafes(self) -> None:
        self.last_link_trouble = -math.inf
        self.stale_since: float | None = None
        self.stale_stamp_ms: int | None = None      # the last sample's stamp when the state went stale
        self.consecutive_errors = 0
        self.failsafe_cause = ""
        self.handback_reason = ""
        self.handback_action = "hold"

    def controller_ok(self) -> None:
        self.consecutive_errors = 0

    def controller_failed(self, now: float) -> None:
        """A tick without the controller's command (an exception, a refused input, a non-finite
        output): after ``failsafe.max_consecutive_errors`` in a row, ``failsafe.action``."""
        self.consecutive_errors += 1
        if self.consecutive_errors >= self.cfg.failsafe.max_consecutive_errors:
            self.mode_cmd(self.cfg.failsafe.action)
            self.failsafe_cause = "errors"
            self.set_phase(Phase.FAILSAFE, now, f"{self.consecutive_errors} controller errors in a row")

    def hand_back(self, now: float, why: str, action: str) -> None:
        """Give the vehicle back to the autopilot (HOLD or LAND) with the reason."""
        self.handback_reason = why
        self.handback_action = action
        log.error("%s: %s requested", why, action.upper())
        self.mode_cmd(action)
        self.failsafe_cause = "handback"
        if action == "land":
            self.land_reason = f"{why}; LAND requested; landed"
            self.land_exit = EXIT_ABORTED
            self.set_phase(Phase.LAND, now, why)
        else:
            self.set_phase(Phase.FAILSAFE, now, why)

    def stream_starved(self, now: float, why: str) -> None:
        """A state message stayed below the rate the design needs after being asked for again
        (readiness.check_rates): before anything is armed, refuse to start (nothing armed, exit 1);
        once armed or flying, hand control back with the reason."""
        if not self.view.armed and self.engage_t is None:
            self.exit(EXIT_ABORTED, f"not starting: {why}; nothing armed", now)
        else:
            self.hand_back(now, why, self.cfg.failsafe.action)

    def _in_stale(self, now, events):
        fs = self.cfg.failsafe
        if not self.in_control_mode():
            if self.mode_settled(now):
                self.left_control_mode(now)
            return
        if self.clock.state_age() <= fs.stale_state_s:
            episode = now - self.stale_since + fs.stale_state_s
            # what the autopilot's own clock says the gap was (its samples' stamps): a SITL starved on
            # a loaded machine stops its clock with its messages (PX4 SIH at 2.5x: 16 ms of its time in
            # 0.74 s of wall) — nothing happened to the vehicle, that is no link trouble
            s_new, s_old = self.view.sample, self.stale_stamp_ms
            own = None if s_new is None or s_old is None else (s_new.stamp_ms - s_old) / 1000.0
            if own is not None and 0.0 <= own < episode:
                episode = own
            log.info("state fresh again after %.0f ms (%.0f ms of the autopilot's clock between its samples)",
                     (now - self.stale_since) * 1e3, episode * 1e3)
            if episode >= fs.link_trouble_min_s:
                self.last_link_trouble = now      # long enough for the autopilot's own loss timeout
            self.set_phase(Phase.FLY, now, "state fresh")
            return
        if now - self.phase_t >= fs.stale_grace_s:
            self.last_link_trouble = now
            self.mode_cmd(fs.action)
            self.failsafe_cause = "stale"
            self.set_phase(Phase.FAILSAFE, now, f"stale state: {fs.action.upper()} requested")

    def _in_failsafe(self, now, events):
        left = not self.in_control_mode()
        if left and not self.mode_settled(now):
            return
        if not left and self.ack(M.MAV_CMD_DO_SET_MODE) == "timeout" and now - self.phase_t <= 10.0:
            # the request was lost (the link is down): ask again until the link carries it
            self.mode_cmd(self.handback_action if self.failsafe_cause == "handback" else self.cfg.failsafe.action)
            return
        if not left and now - self.phase_t <= 10.0 and self.commands.waiting(M.MAV_CMD_DO_SET_MODE):
            return
        if left and self.failsafe_cause == "stale" and self.cfg.failsafe.after_link_loss != "hold":
            # out of OFFBOARD after the state went stale: the autopilot's offboard-loss failsafe or our
            # own request, either way a link loss: land or resume as configured
            self.left_control_mode(now)
        elif left or now - self.phase_t > 3.0:
            why = f": {self.handback_reason}" if self.handback_reason else ""
            self.exit(EXIT_ABORTED, f"aborted by a failsafe{why}; vehicle in {self.view.mode}", now)

    def left_control_mode(self, now: float) -> None:
        """The vehicle left OFFBOARD/GUIDED without us asking: autopilot failsafe or pilot/GCS."""
        fs = self.cfg.failsafe
        mode = self.view.mode
        if now - self.last_link_trouble <= fs.link_loss_memory_s or self.phase == Phase.STALE:
            log.warning("autopilot failsafe after link trouble: mode %s", mode)
            if fs.after_link_loss == "resume":
                self.fly_t_offset = self.flight_time(now)
                self.set_phase(Phase.STREAM, now, "resuming through the lifecycle")
            elif fs.after_link_loss == "land":
                self.mode_cmd("land")
                self.set_phase(Phase.LAND, now, "LAND after the autopilot's failsafe")
                self.land_reason = f"autopilot failsafe ({mode}) after link loss; landed"
                self.land_exit = EXIT_ABORTED
            else:
                self._ensure_safe()
                self.exit(EXIT_ABORTED, f"aborted by the autopilot's failsafe after link loss (mode {mode})", now)
        elif self.view.system_status in (M.MAV_STATE_CRITICAL, M.MAV_STATE_EMERGENCY):
            # a failsafe of the autopilot's own (its geofence, battery, estimator): PX4 and ArduPilot
            # report one in HEARTBEAT's system_status (CRITICAL; PX4 SIH's offboard loss, docs/sitl.md)
            status = "CRITICAL" if self.view.system_status == M.MAV_STATE_CRITICAL else "EMERGENCY"
            self.exit(EXIT_ABORTED, f"vehicle taken out of control mode by the autopilot's own failsafe (system "
                                    f"status {status}, mode {mode}): yielding"
                                    f"{self.reason_text(self.clock.wall - 2.0)}", now)
        else:
            self.exit(EXIT_ABORTED, f"vehicle taken out of control mode by the pilot or a ground station "
                                    f"(mode {mode}): yielding{self.reason_text(self.clock.wall - 2.0)}", now)

    def in_safe_mode(self) -> bool:
        """Hold, land or return: a mode the vehicle can be left in without a companion."""
        return self.dialect.in_safe_mode(self.view.custom_mode)

    def _ensure_safe(self) -> None:
        """Leaving the vehicle after a link loss: if the autopilot's own failsafe put it in a mode
        that needs a pilot (PX4's default offboard-loss action is POSCTL; PX4 returns to OFFBOARD
        once setpoints flow again), ask for the failsafe action before yielding."""
        if self.view.armed and not self.in_safe_mode():
            log.warning("the autopilot's failsafe left it in %s: %s requested before yielding",
                        self.view.mode, self.cfg.failsafe.action.upper())
            self.mode_cmd(self.cfg.failsafe.action)

    def _in_link_lost(self, now, events):
        v = self.view
        if self.clock.heartbeat_age() < 1.0 and self.mode_settled(now):
            log.info("autopilot heartbeat back (mode %s)", v.mode)
            if self.in_control_mode() and self.cfg.failsafe.after_link_loss == "resume":
                self.set_phase(Phase.FLY, now, "still in control mode")
            elif self.cfg.failsafe.after_link_loss == "resume":
                self.fly_t_offset = self.flight_time(now) if self.engage_t is not None else 0.0
                self.prepared = False
                self.params_asked_t = None
                self.set_phase(Phase.PREPARE, now, "lifecycle again")
            elif self.in_control_mode():
                # the autopilot kept offboard through the outage: we do not know the vehicle now
                self.mode_cmd(self.cfg.failsafe.action)
                self.exit(EXIT_ABORTED, f"link lost; {self.cfg.failsafe.action.upper()} requested", now)
            elif self.cfg.failsafe.after_link_loss == "land":
                self.mode_cmd("land")
                self.set_phase(Phase.LAND, now, "LAND after the link loss")
                self.land_reason = f"heartbeat lost, back in {v.mode}: LAND requested after link loss; landed"
                self.land_exit = EXIT_ABORTED
            else:
                self._ensure_safe()
                self.exit(EXIT_ABORTED, f"link lost; the autopilot is in {v.mode}: yielding", now)
        elif now - self.phase_t > self.cfg.link.connect_timeout_s:
            self.exit(EXIT_ABORTED, "autopilot heartbeat lost and not back", now)

    def on_reboot(self, now: float) -> None:
        log.error("autopilot reboot detected (its time went backwards): controller reset, not commanding")
        self.controllers.reset()
        self.commands.clear()                 # nothing we asked the vehicle we knew goes to this one
        self.last_link_trouble = now
        if self.phase in (Phase.CONNECT, Phase.DONE):
            return
        if self.cfg.failsafe.after_link_loss == "resume":
            self.engage_t = None
            self.fly_t_offset = 0.0
            self.traj = None
            self.prepared = False
            self.params_asked_t = None
            self.set_phase(Phase.CONNECT, now, "autopilot rebooted: lifecycle again")
        else:
            self.exit(EXIT_ABORTED, "autopilot rebooted mid-flight: not commanding a vehicle we no longer know", now)

    def on_signal(self, now: float) -> None:
        action = self.cfg.failsafe.on_signal
        if self.phase in (Phase.FLY, Phase.STALE, Phase.ENGAGE, Phase.STREAM) and self.view.known:
            self.mode_cmd(action)
            self.send_commands()
            log.info("signal %d: %s requested", self.signal, action.upper())
            self.exit(EXIT_OK, f"stopped by signal {self.signal}; {action.upper()} requested", now)
        else:
            self.exit(EXIT_OK, f"stopped by signal {self.signal}", now)
