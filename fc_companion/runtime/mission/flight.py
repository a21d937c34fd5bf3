"""Flying: the trajectory from where the vehicle is (a smooth climb and transit in front, never a
step), its time since engagement, the checks of each tick in the control mode (stale state,
estimator resets and health, the safety envelope), the end of the trajectory and the landing."""
from __future__ import annotations

import logging

from ...link import M
from ...trajectory import Prelude, Shifted, make_trajectory
from ..commands import MAV_RESULT_ACCEPTED
from .core import EXIT_ABORTED, EXIT_OK, Phase

log = logging.getLogger("fc_companion.daemon")


class Flight:
    def _init_flight(self) -> None:
        self.traj = None
        self.engage_stamp_ms: int | None = None
        self.engage_t: float | None = None
        self.fly_t_offset = 0.0
        self.fly_wall: list | None = None
        self.spool_until: float | None = None       # controller climb: idle thrust until then
        self.estimator_bad_since: float | None = None
        self.anchor = (0.0, 0.0, 0.0)               # reference offset after estimator resets
        self.estimator_resets = 0
        self.land_reason = "landed"
        self.land_exit = EXIT_OK
        self._state_due: float | None = None         # the state file's next in-flight record

    def _start_flight(self, now: float, climb: bool = False) -> None:
        ms = self.cfg.mission
        s = self.view.sample
        self.controllers.reset()
        # trajectory time 0 = the autopilot time at which it engaged: in lockstep the sim switches
        # mode while it holds the state our command was sent with
        if self.cfg.loop.lockstep and self.engage_cmd_stamp_ms is not None:
            self.engage_stamp_ms = self.engage_cmd_stamp_ms
        else:
            self.engage_stamp_ms = s.stamp_ms if s else 0
        self.engage_t = now
        self.fly_wall = [self.clock.wall, None]
        self.spool_until = now + ms.climb_delay_s if climb and ms.climb_delay_s > 0 else None
        if self.traj is None:
            self.traj = self._build_trajectory(s, climb)
        self._state_due = now
        self._climb_pending = False
        self.set_phase(Phase.FLY, now, "mode switch accepted" if not climb else "armed: climbing")

    def _build_trajectory(self, s, climb: bool):
        """The configured trajectory; from where the vehicle is (``start_from: engaged``) with a
        smooth climb (a take-off flown by the controller) and transit in front, never a step."""
        ms = self.cfg.mission
        pos = s.state.pos_m if s else (0.0, 0.0, 0.0)
        yaw = s.state.euler_rad[2] if s else 0.0
        start = ms.start_from
        if start == "auto":
            start = "reference" if self.cfg.trajectory.kind == "paper" else "engaged"
        if start == "reference" and not climb and not self.resume_at_s:
            return make_trajectory(self.cfg.trajectory, pos, yaw)
        # the trajectory from its own start (its first waypoint), or from where a resumed one was
        # left, reached by the transit
        inner = make_trajectory(self.cfg.trajectory, None, None)
        if self.resume_at_s:
            inner = Shifted(inner, self.resume_at_s)
        legs = []
        if climb:
            legs.append(((pos[0], pos[1], ms.takeoff_alt_m), ms.takeoff_speed_m_s, ms.takeoff_accel_m_s2, "climb"))
        legs.append((None, ms.transit_speed_m_s, ms.transit_accel_m_s2, "transit"))
        pre = Prelude(inner, pos, yaw, legs)
        if pre.prelude_s > 0:
            log.info("trajectory: %.1f s of %s before the %s trajectory", pre.prelude_s,
                     " + ".join(lbl for *_x, lbl in pre._legs), self.cfg.trajectory.kind)
        return pre

    def flight_time(self, now: float) -> float:
        """Trajectory time: since engagement (sim time in lockstep), plus time flown before a resume;
        a controller climb's idle spool-up is not part of it."""
        v = self.view
        if self.cfg.loop.lockstep and v.sample is not None:
            t = (v.sample.stamp_ms - self.engage_stamp_ms) / 1000.0
        else:
            t = now - self.engage_t
        if self.spool_until is not None:
            t -= self.spool_until - self.engage_t
        return self.fly_t_offset + t

    def trajectory_time(self, now: float) -> float:
        """Time on the configured trajectory itself (its prelude not counted; a resumed one from
        where it was resumed): what a successor resumes from."""
        pre = getattr(self.traj, "prelude_s", 0.0)
        return self.resume_at_s + max(0.0, self.flight_time(now) - pre)

    def spooling(self, now: float) -> bool:
        return self.spool_until is not None and now < self.spool_until

    def duration(self) -> float:
        pre = getattr(self.traj, "prelude_s", 0.0)
        return pre + self.cfg.trajectory.duration_s - self.resume_at_s

    def segment(self, t: float) -> str:
        seg = getattr(self.traj, "segment", None)
        return seg(t) if seg is not None else "main"

    def keep_state(self, now: float) -> None:
        """About once a second of mission time while the vehicle is ours: the state file's record
        (written by its own thread)."""
        if self._state_due is not None and now >= self._state_due and self.engage_t is not None:
            self._state_due = now + 1.0
            self.vehicle_state.record(self.state_record(now, "flying"))

    def _in_fly(self, now, events):
        self.keep_state(now)
        v, fs = self.view, self.cfg.failsafe
        if not self.in_control_mode():
            if self.mode_settled(now):
                self.left_control_mode(now)
            return
        if self.clock.state_age() > fs.stale_state_s:
            # not yet link trouble: a mode change while stale, or after an episode of at least
            # failsafe.link_trouble_min_s, or once the grace ran out, is the link's; one after a
            # shorter episode (a stall of this process under load: 0.55 s of autopilot time at a
            # 5x speed-up) is the pilot's or a ground station's
            self.stale_since = now
            self.stale_stamp_ms = v.sample.stamp_ms if v.sample is not None else None
            log.warning("state stale (%.0f ms): level hover for %.2f s", self.clock.state_age() * 1e3, fs.stale_grace_s)
            self.set_phase(Phase.STALE, now, "stale state")
            return
        if "estimator_reset" in events or "position_jump" in events:
            self.reanchor(now, "estimator reset (ODOMETRY reset_counter)" if "estimator_reset" in events
                          else "position jump")
        # the estimator's grace and the envelope's persistence are the vehicle's time: the sim's in
        # lockstep (the mission clock is the wall there, and a lockstep flight runs ~45x: 0.1 s of wall
        # let a vehicle leaving the envelope at 0.5 m/s fly 2 m on, past the autopilot's own fence)
        t_ap = self.mission_time(now)
        est = v.estimator_ok
        if est is False:
            if self.estimator_bad_since is None:
                self.estimator_bad_since = t_ap
            elif t_ap - self.estimator_bad_since >= fs.estimator_grace_s:
                self.hand_back(now, "the autopilot reports its estimate bad", self.cfg.failsafe.action)
                return
        else:
            self.estimator_bad_since = None
        if self.spooling(now):
            return
        s = v.sample
        ref = self.last_ref
        if s is not None:
            why = self.envelope.check(t_ap, s.state.pos_m, s.state.euler_rad, ref.pos_m if ref is not None else None)
            if why is not None:
                self.hand_back(now, f"left the safety envelope: {why}", self.cfg.envelope.action)
                return
        if self.flight_time(now) >= self.duration():
            self.complete(now)

    def reanchor(self, now: float, why: str) -> None:
        """The estimate jumped (a reset): restart the controller's integrators and filters, and
        shift the reference by the jump so that the error does not."""
        self.estimator_resets += 1
        jump = self.last_jump
        if jump is not None:
            self.anchor = tuple(a + j for a, j in zip(self.anchor, jump))
        self.controllers.reset()
        log.warning("%s: controller re-anchored, reference shifted by %s m", why,
                    tuple(round(j, 3) for j in (jump or (0.0, 0.0, 0.0))))

    def complete(self, now: float) -> None:
        if self.fly_wall is not None:
            self.fly_wall[1] = self.clock.wall
        if self.cfg.mission.on_complete == "land":
            self.mode_cmd("land")
            self.land_reason = "mission flown; landed"
            self.land_exit = EXIT_OK
            self.set_phase(Phase.LAND, now, "trajectory complete")
        else:
            self.mode_cmd("hold")
            self.exit(EXIT_OK, "mission flown; HOLD requested", now)

    def _in_land(self, now, events):
        v = self.view
        if not v.armed and now - self.phase_t > 0.2:
            self.exit(self.land_exit, self.land_reason, now)
        elif now - self.phase_t > self.cfg.mission.land_timeout_s:
            s = v.sample
            z = f"altitude {s.state.pos_m[2]:.2f} m, vz {s.state.vel_m_s[2]:.2f} m/s" if s else "no state"
            landed = {0: "unknown", 1: "on ground", 2: "in air", 3: "taking off", 4: "landing"}.get(v.landed_state,
                                                                                                  v.landed_state)
            self.exit(EXIT_ABORTED, f"not disarmed within {self.cfg.mission.land_timeout_s:g} s of LAND: mode {v.mode}, "
                                    f"{'armed' if v.armed else 'disarmed'}, landed state {landed}, {z}", now)
        elif self.ack(M.MAV_CMD_DO_SET_MODE) not in (None, MAV_RESULT_ACCEPTED):
            self.exit(EXIT_ABORTED, f"LAND refused by the autopilot{self.reason_text(self.clock.wall - 2.0)}", now)
