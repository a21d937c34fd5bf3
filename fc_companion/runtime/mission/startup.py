"""Start-up, like a companion that boots with its autopilot: connect (heartbeat) → prepare
(streams, parameters, health, estimate; the profile's and the dialect's parameters written and
read back) → arm (once the pre-arm checks pass; refusals with a pre-arm reason retried) → take-off
(the autopilot's own, or a climb flown by the controller) → stream (setpoints before the mode
switch, as PX4 wants) → engage (OFFBOARD / GUIDED_NOGPS: the ACK, then the heartbeat). The order
of arming, take-off and engaging is the dialect's (``arms_in_control_mode``)."""
from __future__ import annotations

import logging

from ...link import M
from ..commands import MAV_RESULT_ACCEPTED, RESULT_NAMES
from ..readiness import is_prearm_refusal
from .core import EXIT_ABORTED, EXIT_REFUSED, LANDED_IN_AIR, LANDED_ON_GROUND, Phase

log = logging.getLogger("fc_companion.daemon")


class StartUp:
    def _init_startup(self) -> None:
        self.start_t: float | None = None          # first heartbeat, our clock (start-up timeout from here)
        self.arm_retry_at: float | None = None
        self.arm_refusals = 0
        self.prepared = False
        self.params_asked_t: float | None = None
        self.arm_asked_t = 0.0
        self.engage_cmd_stamp_ms: int | None = None
        self.takeoff_attempts = 0
        self.fence_applied = not (self.cfg.envelope.enabled and self.cfg.envelope.use_autopilot_fence)
        self._arm_asked_wall = 0.0
        self._engage_asked_wall = 0.0
        self._takeoff_sent_wall = 0.0
        self._takeoff_wait_param = False
        self._takeoff_abandoned = False
        self._climb_pending = False
        self._optional_params: list[str] = []
        self._ready_since: float | None = None
        self._airborne_decided = False
        self._airborne_since: float | None = None
        self._asked_companion_loss = False
        self._previous: tuple | None = None          # (the last daemon's record or None,) once read
        self.resume_at_s = 0.0                      # resumed after a restart: the trajectory from here

    def _held(self, now: float, missing: list[str]) -> list[str]:
        """Readiness must last ``mission.ready_hold_s`` without a break (an autopilot just booted
        flickers: a GPS fix, an estimator flag)."""
        if missing:
            self._ready_since = None
            return missing
        if self._ready_since is None:
            self._ready_since = now
        hold = self.cfg.mission.ready_hold_s
        if now - self._ready_since < hold:
            return [f"waiting for the autopilot to stay ready for {hold:g} s"]
        return missing

    def _startup_expired(self, now: float) -> bool:
        to = self.cfg.mission.startup_timeout_s
        # an age from the first heartbeat (wall time × the clock's rate), not a difference of mission
        # times: the mission's clock jumps to the autopilot's uptime at its first stamped message,
        # which can follow the first heartbeat (ArduPilot streams nothing else until asked)
        return to > 0 and self.start_t is not None and self.clock.age(self.start_t) > to

    def _in_connect(self, now, events):
        v = self.view
        if v.known and self.clock.heartbeat_age() < self.cfg.link.heartbeat_timeout_s:
            if self.start_t is None:
                log.info("autopilot sysid %d compid %d, mode %s, %s", v.target_system, v.target_component, v.mode,
                         "armed" if v.armed else "disarmed")
                self.start_t = self.clock.wall
            if v.armed and not self._airborne_decided and not self._airborne_decision(now):
                return                                  # still looking, or refused (exited)
            self.set_phase(Phase.PREPARE, now)
        elif now - self.phase_t > self.cfg.link.connect_timeout_s:
            self.exit(EXIT_ABORTED, f"no autopilot heartbeat within {self.cfg.link.connect_timeout_s:g} s", now)

    def _airborne_decision(self, now: float) -> bool:
        """An armed vehicle at start (a restart in flight): before anything is asked of it (no
        stream request, no parameter write, no mode), find out whether it is airborne and whose it
        is — then ``mission.on_airborne``: refuse (exit 3), or engage / resume, but only in a mode the
        last daemon left it in (the state file) or the autopilot's own failsafe for a silent
        companion: any other mode is a pilot's or a ground station's choice, never taken over.
        True: go on with the start-up."""
        v, dl = self.view, self.dialect
        # the waits here are for answers over the link: on our monotonic clock. (The mission's clock
        # is the autopilot's once a stamped message is in, and ours before: it jumps to the
        # autopilot's time since boot at the first stamp, which came after the first heartbeat in a
        # loaded run, and "3 s without the parameter" was decided 55 ms after asking.)
        wall = self.clock.wall
        if self._airborne_since is None:
            self._airborne_since = wall
            log.info("the vehicle is armed (mode %s): finding out whether it is airborne and whose it is", v.mode)
        waited = wall - self._airborne_since
        if v.landed_state == 0 and waited < 1.0:                 # EXTENDED_SYS_STATE, if it streams unasked
            return False
        if v.landed_state == LANDED_ON_GROUND:
            log.info("armed on the ground: the usual start-up")
            self._airborne_decided = True
            return True
        policy = self.cfg.mission.on_airborne
        if policy == "refuse":
            self.exit(EXIT_REFUSED, f"the vehicle is armed and airborne (mode {v.mode}) and mission.on_airborne is "
                                    "refuse: nothing commanded", now)
            return False
        if self._previous is None:
            self._previous = (self.vehicle_state.previous(v.target_system, self.autopilot_time()),)
        rec = self._previous[0]
        ours, why = self._whose(rec, final=False)
        if ours is None:                      # the autopilot's failsafe mode decides: read it (reads only)
            if not self._asked_companion_loss:
                self._asked_companion_loss = True
                self.params.want(*dl.companion_loss_params)
            if any(p in self.params.missing() for p in dl.companion_loss_params) \
                    and waited < self.cfg.mission.param_timeout_s:
                return False
            ours, why = self._whose(rec, final=True)
        self._airborne_decided = True
        if not ours:
            self.exit(EXIT_REFUSED, f"the vehicle is armed and airborne in {v.mode}, {why}: never taken over, "
                                    "nothing commanded", now)
            return False
        if policy == "resume":
            self.resume_at_s = self._resume_time(rec)
        log.info("the vehicle is airborne in %s, %s: %s%s", v.mode, why, policy,
                 f" the trajectory at t = {self.resume_at_s:.1f} s" if self.resume_at_s else "")
        return True

    def _whose(self, rec, final: bool) -> tuple[bool | None, str]:
        """Whether the airborne vehicle is ours to take (and why); None while it takes the
        autopilot's failsafe mode (its parameters) to tell and ``final`` is not set."""
        v, dl = self.view, self.dialect
        mode = v.custom_mode
        if dl.in_control_mode(mode, self.cfg.output.mode):
            return True, "still in the control mode"
        if rec is not None and mode == rec.custom_mode:
            return True, f"the mode the last daemon left it in ({rec.reason or rec.status})"
        if rec is not None and rec.status != "flying":
            return False, f"not the mode the last daemon left it in ({rec.mode}): a pilot's or a ground station's choice"
        if not final:
            return None, ""
        unread = [p for p in dl.companion_loss_params if p not in v.params]
        if unread:
            # refused all the same, but for what it is: the failsafe could not be told, not a pilot's choice
            return False, (f"its failsafe for a silent companion unknown ({', '.join(unread)} not read within "
                           f"{self.cfg.mission.param_timeout_s:g} s): not taken for the autopilot's own")
        failsafe = dl.companion_loss_modes(v.params)
        if rec is not None:
            if mode in failsafe:
                return True, "the autopilot's own failsafe after the last daemon stopped answering"
            return False, f"not the mode the last daemon left it in ({rec.mode}): a pilot's or a ground station's choice"
        if mode in failsafe:
            return True, "the autopilot's own failsafe mode for a silent companion"
        return False, ("with no record of a daemon flying it and not in the autopilot's own failsafe mode: a pilot's "
                       "or a ground station's choice")

    def _resume_time(self, rec) -> float:
        """Where to continue the trajectory: the last daemon's trajectory time (the same trajectory),
        else the time of the trajectory's point nearest to the vehicle."""
        from ...trajectory import make_trajectory
        tc = self.cfg.trajectory
        if rec is not None and rec.flight_time_s is not None and rec.trajectory == self.trajectory_id():
            return min(max(0.0, rec.flight_time_s), tc.duration_s)
        s = self.view.sample
        if s is None:
            return 0.0
        traj = make_trajectory(tc, None, None)
        times = [i * 0.1 for i in range(int(tc.duration_s / 0.1) + 1)]
        return min(times, key=lambda t: sum((a - b) ** 2 for a, b in zip(traj(t).pos_m, s.state.pos_m)))

    def trajectory_id(self) -> str:
        """What the trajectory is, to resume the same one (its kind, duration and settings)."""
        import hashlib
        tc = self.cfg.trajectory
        return f"{tc.kind}:{tc.duration_s:g}:{hashlib.sha256(repr(tc).encode()).hexdigest()[:12]}"

    def wanted_params(self) -> tuple[list[str], list[str], list[str]]:
        """Parameters to read: (required, optional, background). Required ones are waited for (the
        daemon writes them, or cannot fly right without them); optional ones for at most
        ``mission.param_timeout_s`` (then the configured values stand); background ones are read
        but never waited for (the autopilot's fence, the originals of values written later)."""
        o, pr, ms = self.cfg.output, self.cfg.profile, self.cfg.mission
        required = [p.name for p in pr.set_params if not p.alt_names]
        optional, background = [p.name for p in pr.set_params if p.alt_names], []
        for p in pr.set_params:
            optional += list(p.alt_names)
        if o.hover_thrust_param and o.mode != "position":
            optional.append(o.hover_thrust_param)
        if o.mode == "torque":
            optional += [p for p in o.torque_max_params if p]
        if o.mode == "rates":
            optional += [p for p in o.rate_bandwidth_params if p]
        dl = self.dialect
        required += dl.required_params(o.mode)
        if dl.takeoff_alt_param and ms.takeoff_by == "autopilot":
            background.append(dl.takeoff_alt_param)
        if self.cfg.envelope.enabled and self.cfg.envelope.use_autopilot_fence:
            background += list(dl.fence_params)
        if self.controllers.needs_model():
            # the inner loop's model from the autopilot's own parameters (those it does not answer
            # for within mission.param_timeout_s take its defaults, said so)
            optional += [n for n in dl.inner_loop_params() if n not in optional]
        return required, optional, background

    def _derive_inner_loop(self) -> None:
        """Once the inner loop's parameters are in (or given up), the model from them (the dialect's
        ``inner_loop_from_params``) handed to the controller's build."""
        host = self.controllers
        if not host.model_pending():
            return
        names = self.dialect.inner_loop_params()
        if any(n in self.params.missing() for n in names):
            return
        params = self.view.params
        why = f"{self.dialect.name}: the dialect derives no model from its parameters"
        try:
            derived = self.dialect.inner_loop_from_params({n: params[n] for n in names if n in params})
        except (ValueError, ArithmeticError) as exc:
            derived, why = None, str(exc)
        host.provide_model(derived, why)

    def _in_prepare(self, now, events):
        cfg = self.cfg
        self.readiness.request_streams(now)
        if self.params_asked_t is None:
            required, optional, background = self.wanted_params()
            self.params.want(*required, *optional)
            self.params.background(*background)         # asked, not waited for
            self._optional_params = optional
            self.params_asked_t = self.clock.wall        # a wait for the link's answers: our clock
        elif self.clock.wall - self.params_asked_t > cfg.mission.param_timeout_s:
            late = [p for p in self._optional_params if p in self.params.missing()]
            if late:
                log.warning("parameters %s not received: using configured values", ", ".join(late))
                self.params.give_up(late)
        if self.params_asked_t is not None:
            self._derive_inner_loop()
        missing = self.readiness.missing(now, self.state_fresh(), self.params.missing(), need_prearm=False)
        if self.controllers.error is not None:
            err = self.controllers.error
            if type(err).__name__ == "DesignRefused":
                self.exit(EXIT_ABORTED, f"refusing to arm: {err}", now)
            else:
                self.exit(EXIT_ABORTED, f"the controller could not be built: {err}", now)
            return
        if not self.controllers.ready():
            missing.append("waiting for the controller to be built (imports, fuzzy table)")
        missing = self._held(now, missing)
        if not missing and not self.prepared:
            if self.controllers.instance is None and cfg.output.mode != "position":
                from ..controller import DesignRefused
                try:
                    self.controllers.build()
                except DesignRefused as exc:
                    self.exit(EXIT_ABORTED, f"refusing to arm: {exc}", now)
                    return
            if not self._apply_params(now):
                return
            self.prepared = True
        if not missing and self.prepared:
            pending = self.params.pending()
            if pending:
                missing = [f"waiting for the autopilot to take parameters {', '.join(pending)}"]
            elif self.params.failed():
                self.exit(EXIT_ABORTED, f"the autopilot did not take parameters {', '.join(self.params.failed())}", now)
                return
            else:
                self._decide_start(now)
                return
        self.readiness.report(now, missing)
        if self._startup_expired(now):
            self.exit(EXIT_ABORTED, f"autopilot not ready within {cfg.mission.startup_timeout_s:g} s: "
                                    f"{'; '.join(missing) or 'unknown'}", now)

    def _apply_fence(self) -> None:
        """The autopilot's fence tightens the envelope once all its parameters are known."""
        dl = self.dialect
        names = dl.fence_params
        params = self.view.params
        if not names:
            self.fence_applied = True
            return
        enable = names[0]
        if enable in params and (params[enable] <= 0 or all(n in params for n in names)):
            h, vt = dl.fence_limits(params)
            self.envelope.apply_fence(h, vt)
            self.fence_applied = True
            log.info("safety envelope: %s", self.envelope.limits())

    def _apply_params(self, now: float) -> bool:
        """Hover thrust, torque scale, rate bandwidth, the autopilot's fence; the profile's
        parameters and the dialect's own (ArduPilot's GUID_OPTIONS bit 3: thrust as thrust) written
        (read back later)."""
        o, pr = self.cfg.output, self.cfg.profile
        params = self.view.params
        if o.hover_thrust_param and o.hover_thrust_param in params:
            h = params[o.hover_thrust_param]
            if 0.05 <= h <= 0.95:
                if abs(h - self.output.hover_thrust) > 1e-6:
                    log.info("hover thrust %.3f from %s", h, o.hover_thrust_param)
                self.output.hover_thrust = h
            else:
                log.warning("%s = %g is implausible: keeping %.3f", o.hover_thrust_param, h, self.output.hover_thrust)
        if o.mode == "torque":
            got = [params.get(p) for p in o.torque_max_params]
            if all(g is not None and g > 0 for g in got):
                self.output.torque_max = tuple(got)
            # a controller that models its actuators (INDI) learns where they saturate: the torque at
            # ±1 of the actuator-control group, beyond which the output clips (output.py)
            setter = getattr(self.controllers.instance, "set_torque_limits", None)
            if setter is not None:
                setter(tuple(self.output.torque_max))
        if o.mode == "rates" and len(o.rate_bandwidth_params) == 3:
            got = [params.get(p) for p in o.rate_bandwidth_params]
            setter = getattr(self.controllers.instance, "set_rate_loop_bandwidth", None)
            if all(g is not None and g > 0 for g in got) and setter is not None:
                # a rate-loop model in the profile takes precedence (the setter says so): PX4's
                # MC_*RATE_P are normalised gains, not bandwidths
                if setter(tuple(got)) is not False:
                    log.info("rate-loop bandwidth %s rad/s from %s", got, ", ".join(o.rate_bandwidth_params))
        writes, refusal = self.dialect.params_to_set(params, o.mode)
        if refusal is not None:
            self.exit(EXIT_ABORTED, refusal, now)
            return False
        for name, value, why in writes:
            log.info("setting %s", why)
            self.params.set(name, value)
        for p in pr.set_params:
            name = next((n for n in (p.name, *p.alt_names) if n in params), None)
            if name is None:
                self.exit(EXIT_ABORTED, f"the autopilot has no parameter {' or '.join((p.name, *p.alt_names))} "
                                        f"(profile.set_params)", now)
                return False
            if params.get(name) != p.value:
                log.info("setting %s %s -> %g", name, params.get(name), p.value)
            self.params.set(name, p.value)
        return True

    def _decide_start(self, now: float) -> None:
        v, mc = self.view, self.cfg.mission
        airborne = v.armed and v.landed_state != LANDED_ON_GROUND
        if airborne:
            self.set_phase(Phase.STREAM, now, "airborne: engage in the air")
        elif mc.on_ground == "abort":
            self.exit(EXIT_ABORTED, "vehicle on the ground and mission.on_ground is abort", now)
        elif self.dialect.arms_in_control_mode:
            self.set_phase(Phase.STREAM, now, "the control mode first, then arm")
        else:
            self.set_phase(Phase.ARM, now, "on the ground: arm when ready")
            self.arm_retry_at = now

    def _in_arm(self, now, events):
        v = self.view
        if v.armed and not self.commands.waiting(M.MAV_CMD_COMPONENT_ARM_DISARM):
            self._armed(now)
            return
        if self.arm_retry_at is not None:        # not asked yet (or retrying after a refusal)
            # PX4's own take-off flies to a global position: it needs GPS, not only the pre-arm checks
            need_global = self.cfg.mission.takeoff_by == "autopilot" and self.view.landed_state != LANDED_IN_AIR
            missing = self.readiness.missing(now, self.state_fresh(), [], need_prearm=True, need_global=need_global)
            missing = self._held(now, missing)
            if missing:
                self.readiness.report(now, missing)
                if self._startup_expired(now):
                    self.exit(EXIT_ABORTED, f"autopilot not ready to arm within "
                                            f"{self.cfg.mission.startup_timeout_s:g} s: {'; '.join(missing)}", now)
                return
            if now >= self.arm_retry_at:
                self.arm_retry_at = None
                self._arm_asked_wall = self.clock.wall
                self.commands.forget(M.MAV_CMD_COMPONENT_ARM_DISARM)
                self.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, (1,))
                self.arm_asked_t = now
            return
        res = self.ack(M.MAV_CMD_COMPONENT_ARM_DISARM)
        if res is None:
            return
        if res != MAV_RESULT_ACCEPTED:
            texts = self.recent_texts(self._arm_asked_wall - 1.0)
            why = f"{RESULT_NAMES.get(res, res)}{self.reason_text(self._arm_asked_wall - 1.0)}"
            if res != "timeout" and is_prearm_refusal(res, texts) and not self._startup_expired(now):
                self.arm_refusals += 1
                if self.arm_refusals == 1 or self.arm_refusals % 5 == 0:
                    log.warning("arming refused: %s, retrying in %g s", why, self.cfg.mission.arm_retry_s)
                self.arm_retry_at = now + self.cfg.mission.arm_retry_s
                return
            self.exit(EXIT_ABORTED, f"arming refused: {why}", now)
            return
        if not v.armed and now - self.arm_asked_t > 3.0:
            self.exit(EXIT_ABORTED, "arming acknowledged but the heartbeat never showed armed", now)

    def _armed(self, now: float) -> None:
        ms = self.cfg.mission
        log.info("armed after %.1f s of start-up%s", 0.0 if self.start_t is None else self.clock.age(self.start_t),
                 f" ({self.arm_refusals} refusals)" if self.arm_refusals else "")
        dl = self.dialect
        if dl.arms_in_control_mode:
            # armed in the control mode (ArduPilot GUIDED_NOGPS): the climb is ours, unless position
            # targets cannot lift it off the ground (ArduPilot GUIDED: its own take-off does)
            if ms.takeoff_by == "autopilot" or (self.cfg.output.mode == "position" and not dl.position_targets_take_off):
                self._takeoff(now)
            else:
                self._start_flight(now, climb=True)
            return
        if ms.takeoff_by == "controller":
            self._climb_pending = True
            self.set_phase(Phase.STREAM, now, "armed; the controller flies the climb")
            return
        if dl.takeoff_alt_param:
            self.params.set(dl.takeoff_alt_param, float(ms.takeoff_alt_m))
            self._takeoff_wait_param = True
            self.set_phase(Phase.TAKEOFF, now, "armed")
        else:
            self._takeoff(now)

    def _takeoff(self, now: float) -> None:
        alt = self.cfg.mission.takeoff_alt_m
        self.cmd(M.MAV_CMD_NAV_TAKEOFF, self.dialect.takeoff_params(alt))
        self._takeoff_wait_param = False
        self._takeoff_abandoned = False
        self._takeoff_sent_wall = self.clock.wall
        self.set_phase(Phase.TAKEOFF, now, f"take-off to {alt:g} m asked")

    def _in_takeoff(self, now, events):
        v = self.view
        if self._takeoff_wait_param:
            p = self.dialect.takeoff_alt_param
            if self.params.confirmed(p) or p in self.params.failed() \
                    or self.view.params.get(p) is None and p not in self.params.pending():
                self._takeoff(now)
            elif now - self.phase_t > 3.0:
                log.warning("%s not read back: taking off anyway", p)
                self._takeoff(now)
            return
        res = self.ack(M.MAV_CMD_NAV_TAKEOFF)
        if not v.armed and now - self.phase_t > 1.0:
            # the autopilot gave up its own take-off (a failsafe of its own: PX4 SIH loses its GPS
            # now and then after boot) and disarmed: start up again, a few times
            self.takeoff_attempts += 1
            why = self.reason_text(self._takeoff_sent_wall - 1.0)
            if self.takeoff_attempts < self.cfg.mission.takeoff_attempts:
                log.warning("the autopilot disarmed during its take-off%s: start-up again (%d of %d)", why,
                            self.takeoff_attempts + 1, self.cfg.mission.takeoff_attempts)
                self._ready_since = None
                self.set_phase(Phase.PREPARE, now, "take-off abandoned by the autopilot")
            else:
                self.exit(EXIT_ABORTED, f"the autopilot disarmed during take-off {self.takeoff_attempts} times{why}", now)
            return
        if self.dialect.landing_during_takeoff(v.custom_mode) and now - self.phase_t > 0.5:
            # the autopilot landing during its own take-off: its failsafe (PX4 SIH under load loses
            # its GPS: "invalid setpoints", "blind land"); wait for the landing, then start up again
            if not self._takeoff_abandoned:
                self._takeoff_abandoned = True
                log.warning("the autopilot abandoned its take-off and lands%s: waiting for it to disarm",
                            self.reason_text(self._takeoff_sent_wall - 1.0))
            if now - self.phase_t > self.cfg.mission.land_timeout_s:
                self.exit(EXIT_ABORTED, "the autopilot abandoned its take-off and did not disarm", now)
            return
        if res is not None and res != MAV_RESULT_ACCEPTED:
            self.exit(EXIT_ABORTED, f"takeoff refused: {RESULT_NAMES.get(res, res)}"
                                    f"{self.reason_text(self._takeoff_sent_wall - 1.0)}", now)
            return
        s = v.sample
        alt = self.cfg.mission.takeoff_alt_m
        # done when the autopilot says so (in air, out of its takeoff mode: PX4 goes to HOLD) and the
        # climb has stopped, or at 90 % of the height; PX4's HOLD keeps where the climb ended
        in_takeoff_mode = self.dialect.in_takeoff_mode(v.custom_mode)
        if s is not None and v.landed_state == LANDED_IN_AIR and abs(s.state.vel_m_s[2]) < 0.3 and (
                s.state.pos_m[2] >= 0.9 * alt or (not in_takeoff_mode and s.state.pos_m[2] >= 0.5 * alt)):
            if self.dialect.takeoff_ends_in_control_mode:
                self._start_flight(now)                 # already in the control mode (ArduPilot GUIDED)
            else:
                self.set_phase(Phase.STREAM, now, f"took off to {s.state.pos_m[2]:.2f} m")
        elif now - self.phase_t > self.cfg.mission.takeoff_timeout_s:
            z = f"{s.state.pos_m[2]:.2f} m" if s is not None else "no state"
            self.exit(EXIT_ABORTED, f"takeoff did not reach its altitude in {self.cfg.mission.takeoff_timeout_s:g} s "
                                    f"(at {z}, mode {v.mode})", now)

    def _in_stream(self, now, events):
        # level-hover setpoints flow from the control step; after pre_stream_s ask for the mode —
        # not while the autopilot reports its estimate bad (it may have lost its GPS since arming)
        if self.view.estimator_ok is False:
            self.readiness.report(now, ["waiting for the estimator before engaging"])
            if self._startup_expired(now):
                self.exit(EXIT_ABORTED, "the autopilot's estimate stayed bad: not engaging", now)
            return
        if self.mission_time(now) - self.phase_mt >= self.cfg.mission.pre_stream_s:
            self.mode_cmd("offboard")
            self.engage_ack_hb = None
            self.engage_shown = False
            s = self.view.sample
            self.engage_cmd_stamp_ms = s.stamp_ms if s else None
            self._engage_asked_wall = self.clock.wall
            self.set_phase(Phase.ENGAGE, now)

    def _in_engage(self, now, events):
        res = self.ack(M.MAV_CMD_DO_SET_MODE)
        dl = self.dialect
        if res is not None and res != MAV_RESULT_ACCEPTED:
            self.exit(EXIT_ABORTED, f"mode switch refused: {RESULT_NAMES.get(res, res)}"
                                    f"{self.reason_text(self._engage_asked_wall - 1.0)}", now)
            return
        if res == MAV_RESULT_ACCEPTED and self.engage_ack_hb is None:
            self.engage_ack_hb = self.view.hb_count
        if res == MAV_RESULT_ACCEPTED and self.in_control_mode():
            if dl.arms_in_control_mode and not self.view.armed:
                self.set_phase(Phase.ARM, now, "arm in " + self.view.mode)
                self.arm_retry_at = now
                return
            self._start_flight(now, climb=self._climb_pending)
        elif now - self.phase_t > self.cfg.mission.engage_timeout_s:
            name = dl.control_mode_label(self.cfg.output.mode)
            self.exit(EXIT_ABORTED, f"the autopilot did not enter {name} within {self.cfg.mission.engage_timeout_s:g} s "
                                    f"(mode {self.view.mode}){self.reason_text(self._engage_asked_wall - 1.0)}", now)
