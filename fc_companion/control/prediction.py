"""Latency compensation: the state predicted forward to the moment a setpoint sent
now takes effect, from the commands still in flight. Pure: no clock, no I/O.

A state sample stamped t_s reaches us late, and the setpoint we answer with reaches the autopilot
later still: with a link round trip of L (TIMESYNC) the setpoint computed from the sample t_s acts
from t_s + L on, and the attitude answers it only after the inner loop's delay d (the inner-loop
model, control/inner_loop.py). Every command sent before is still flying the vehicle meanwhile and
is known. ``StatePredictor`` integrates the vehicle from the sample over a horizon H (typically
L + d) with

* attitude (roll, pitch, yaw): the inner-loop model per axis, φ̇ = (φ_cmd(t − L − d) − φ)/τ, the
  command in effect at autopilot time t being the one computed for the last sample ≤ t − L;
* thrust: first order τ_T after the same link delay;
* translation: eq. 5 (paper frame, z up): v̇ = (U/m)·R(φ, θ, ψ)·e_z − g·e_z + b, with b an
  acceleration bias (drag, wind, thrust scale) learnt from the prediction's own one-sample
  errors, low-pass filtered (``bias_tau_s``);
* body rates from the model's Euler rates (inverse of eq. 6).

In torque mode (``output="torque"``: the paper's full law, SET_ACTUATOR_CONTROL_TARGET) there is no
inner loop: the rotation is integrated from the torques in flight through the rigid body,
J·ω̇ = τ(t − L) − ω × Jω (eq. 8 with the gyroscopic term; B = I), the Euler angles from the body
rates by eq. 6, the thrust as commanded (its lag ``model.thrust_tau_s`` when a model is given).

The daemon calls, per tick: ``pred = p.predict(state, horizon_s, link_delay_s)`` → the controller
with ``pred`` and the reference at t + horizon_s → ``p.record(state.t_s, cmd)``.
"""
from __future__ import annotations

import math
from collections import deque

from fc_common.frames import body_rates_from_euler, wrap_pi

from ..config import InnerLoopConfig
from ..datatypes import Command, VehicleState, make_state

__all__ = ["StatePredictor"]


class StatePredictor:
    def __init__(self, model: InnerLoopConfig, mass_kg: float, gravity_m_s2: float = 9.81, *,
                 step_s: float = 0.002, history_s: float = 2.0, bias_tau_s: float = 1.0,
                 hover_thrust_n: float | None = None, output: str = "attitude",
                 inertia_kg_m2: tuple[float, float, float] | None = None):
        if output not in ("attitude", "torque"):
            raise ValueError(f"the predictor models the attitude or the torque output, not {output!r}")
        if output == "attitude" and not model.enabled:
            raise ValueError("the predictor needs an inner-loop model (controller.inner_loop.enabled)")
        if output == "torque" and not (inertia_kg_m2 and len(inertia_kg_m2) == 3 and all(j > 0 for j in inertia_kg_m2)):
            raise ValueError("torque-mode prediction needs the inertia (three positive values)")
        self.model = model
        self.output = output
        self.J = tuple(inertia_kg_m2) if inertia_kg_m2 else None
        self.m = mass_kg
        self.g = gravity_m_s2
        self.h = step_s
        self.history_s = history_s
        self.bias_tau_s = bias_tau_s
        self.hover_thrust_n = hover_thrust_n if hover_thrust_n is not None else mass_kg * gravity_m_s2
        self.reset()

    def reset(self) -> None:
        self._cmds: deque[tuple] = deque()        # (sample time, attitude, thrust, torque)
        self._bias = [0.0, 0.0, 0.0]
        self._last: tuple[float, VehicleState] | None = None   # (sample time, state) of the last call
        self._thrust = self.hover_thrust_n

    # ------------------------------------------------------------------ commands in flight
    def record(self, sample_t_s: float, cmd: Command) -> None:
        """The command computed for the sample stamped ``sample_t_s`` (it acts from
        sample_t_s + link delay on)."""
        if self._cmds and sample_t_s < self._cmds[-1][0]:
            raise ValueError("commands must be recorded in sample order")
        self._cmds.append((sample_t_s, tuple(cmd.attitude_rad), cmd.thrust_n, tuple(cmd.torque_nm)))
        while len(self._cmds) > 2 and self._cmds[1][0] < sample_t_s - self.history_s:
            self._cmds.popleft()

    def _command_at(self, t: float, link_delay_s: float, state: VehicleState):
        """(attitude, thrust, torque) in effect at autopilot time t: the last command computed for a
        sample ≤ t − L; before any, level at the measured yaw, the hover thrust, no torque."""
        tc = t - link_delay_s
        for ts, att, thr, tq in reversed(self._cmds):
            if ts <= tc + 1e-12:
                return att, thr, tq
        return (0.0, 0.0, state.euler_rad[2]), self.hover_thrust_n, (0.0, 0.0, 0.0)

    # ------------------------------------------------------------------ prediction
    def predict(self, state: VehicleState, horizon_s: float, link_delay_s: float = 0.0) -> VehicleState:
        """``state`` moved forward by ``horizon_s`` (≥ 0) with the commands in flight; the returned
        state is stamped state.t_s + horizon_s."""
        if not (math.isfinite(horizon_s) and horizon_s >= 0.0 and math.isfinite(link_delay_s) and link_delay_s >= 0.0):
            raise ValueError(f"horizon and link delay must be finite and >= 0 (got {horizon_s}, {link_delay_s})")
        self._learn_bias(state, link_delay_s)
        pos, vel, att, thr, omega = self._integrate(state, horizon_s, link_delay_s, self._thrust)
        self._last = (state.t_s, state)
        if horizon_s == 0.0:
            return state
        phi, theta, psi = att[0], att[1], att[2]
        t_end = state.t_s + horizon_s
        if self.output == "torque":
            return make_state(t_end, tuple(pos), tuple(vel), (phi, theta, wrap_pi(psi)), tuple(omega))
        tau, d = self.model.tau_s, self.model.delay_s
        rates_e = []
        for i in range(3):
            c = self._command_at(t_end - d[i], link_delay_s, state)[0][i]
            err = wrap_pi(c - att[i]) if i == 2 else c - att[i]
            rates_e.append(err / tau[i])
        body = body_rates_from_euler(phi, theta, *rates_e)
        return make_state(t_end, tuple(pos), tuple(vel), (phi, theta, wrap_pi(psi)), body)

    def _integrate(self, state: VehicleState, horizon_s: float, link_delay_s: float, thrust0: float):
        m, g, b = self.m, self.g, self._bias
        tau, d = self.model.tau_s, self.model.delay_s
        enabled = self.model.enabled
        tt = self.model.thrust_tau_s if enabled else 0.0
        td = self.model.thrust_delay_s if enabled else 0.0
        torque = self.output == "torque"
        pos = list(state.pos_m)
        vel = list(state.vel_m_s)
        att = list(state.euler_rad)
        om = list(state.body_rate_rad_s)
        thr = thrust0
        n = max(1, int(math.ceil(horizon_s / self.h - 1e-9))) if horizon_s > 0.0 else 0
        h = horizon_s / n if n else 0.0
        t = state.t_s
        for _ in range(n):
            if torque:
                # eq. 8 with the gyroscopic term: J·ω̇ = τ − ω × Jω (semi-implicit: rates first)
                tq = self._command_at(t, link_delay_s, state)[2]
                jx, jy, jz = self.J
                p_, q_, r_ = om
                om[0] += h * (tq[0] - (jz - jy) * q_ * r_) / jx
                om[1] += h * (tq[1] - (jx - jz) * r_ * p_) / jy
                om[2] += h * (tq[2] - (jy - jx) * p_ * q_) / jz
                sr_, cr_ = math.sin(att[0]), math.cos(att[0])
                tp_ = math.tan(att[1])
                cp_ = math.cos(att[1])
                att[0] += h * (om[0] + sr_ * tp_ * om[1] + cr_ * tp_ * om[2])      # eq. 6
                att[1] += h * (cr_ * om[1] - sr_ * om[2])
                att[2] += h * ((sr_ * om[1] + cr_ * om[2]) / cp_)
            else:
                cmds = [self._command_at(t - d[i], link_delay_s, state)[0][i] for i in range(3)]
                for i in range(3):
                    err = wrap_pi(cmds[i] - att[i]) if i == 2 else cmds[i] - att[i]
                    att[i] += err * (1.0 - math.exp(-h / tau[i]))          # exact for the held command
            u_thr = self._command_at(t - td, link_delay_s, state)[1]
            thr = thr + (u_thr - thr) * (1.0 - math.exp(-h / tt)) if tt > 0.0 else u_thr
            cr, sr = math.cos(att[0]), math.sin(att[0])
            cp, sp = math.cos(att[1]), math.sin(att[1])
            cy, sy = math.cos(att[2]), math.sin(att[2])
            k = thr / m
            acc = ((cy * sp * cr + sy * sr) * k + b[0], (sy * sp * cr - cy * sr) * k + b[1], cp * cr * k - g + b[2])
            for i in range(3):
                pos[i] += h * vel[i] + 0.5 * h * h * acc[i]
                vel[i] += h * acc[i]
            t += h
        return pos, vel, att, thr, om

    def _learn_bias(self, state: VehicleState, link_delay_s: float) -> None:
        """One-sample prediction error of the velocity → acceleration bias (low-pass); also carries
        the modelled thrust to this sample."""
        last = self._last
        if last is None:
            return
        t0, s0 = last
        dt = state.t_s - t0
        if not dt > 0.0 or dt > 0.5:
            return
        _, vel, _, thr, _ = self._integrate(s0, dt, link_delay_s, self._thrust)
        self._thrust = thr
        a = min(1.0, dt / self.bias_tau_s) if self.bias_tau_s > 0.0 else 0.0
        for i in range(3):
            err = (state.vel_m_s[i] - vel[i]) / dt
            self._bias[i] += a * err

    @property
    def bias_m_s2(self) -> tuple[float, float, float]:
        return tuple(self._bias)


class PredictedController:
    """Any controller flown on the predicted state (latency compensation): each tick
    the state is predicted over ``horizon`` = link delay + the inner loop's delay (max of roll and
    pitch) with the commands in flight, the reference is taken ``horizon`` ahead (Taylor from the
    reference's velocity and acceleration, or from the trajectory: ``set_reference_source``), the
    predictor's learnt acceleration bias b is fed forward (the reference acceleration minus b: a
    disturbance observer on the model's residual), and the command is recorded as in flight.
    Controller interface; pure."""

    def __init__(self, inner, model: InnerLoopConfig, mass_kg: float, gravity_m_s2: float = 9.81, *,
                 link_delay_s: float = 0.0, bias_feedforward: bool = True, bias_tau_s: float = 1.0,
                 output: str = "attitude", inertia_kg_m2: tuple[float, float, float] | None = None):
        self.inner = inner
        self.model = model
        self.output = output
        self.predictor = StatePredictor(model, mass_kg, gravity_m_s2, bias_tau_s=bias_tau_s, output=output,
                                        inertia_kg_m2=inertia_kg_m2)
        self.link_delay_s = link_delay_s
        self.bias_feedforward = bias_feedforward
        self.reference_at = None
        self.name = f"predicted({getattr(inner, 'name', 'controller')})"

    @property
    def mpc_failures(self) -> int:
        return getattr(self.inner, "mpc_failures", 0)

    def set_link_delay(self, link_delay_s: float) -> None:
        """The daemon's estimate of the round trip (TIMESYNC) from a sample's stamp to the setpoint
        taking effect at the autopilot."""
        if not (math.isfinite(link_delay_s) and 0.0 <= link_delay_s <= 2.0):
            raise ValueError(f"link delay must be in [0, 2] s, got {link_delay_s!r}")
        self.link_delay_s = link_delay_s

    def set_reference_source(self, reference_at) -> None:
        """The trajectory itself, ``reference_at(t) -> Reference`` (the flier's time base, as the
        ``ref`` given to :meth:`update`), or None: the reference ``horizon`` ahead is then read from it
        instead of extrapolated from the reference's velocity and acceleration. Where the velocity
        steps (the corners of a waypoint path flown at constant speed) the extrapolation runs on past
        the corner for a whole horizon and the vehicle turns a horizon late; read from the
        trajectory the turn is commanded when it takes effect."""
        self.reference_at = reference_at

    def reset(self) -> None:
        self.inner.reset()
        self.predictor.reset()

    def horizon_s(self) -> float:
        """The link's delay plus the inner loop's (max of roll and pitch; none in torque mode)."""
        if self.output == "torque":
            return self.link_delay_s
        return self.link_delay_s + max(self.model.delay_s[0], self.model.delay_s[1])

    def update(self, t: float, state: VehicleState, ref):
        """The inner controller runs on the predicted state and the reference ``horizon`` ahead, but
        on the samples' own time base: the predicted state keeps the sample's stamp and the tick
        keeps ``t`` (the horizon moves with the measured link delay from tick to tick; stamping with
        t + horizon would make the inner controller's time go backwards whenever it shrinks, and its
        integrals would run on the horizon's jitter instead of the sample interval)."""
        from ..datatypes import Reference
        h = self.horizon_s()
        pred = self.predictor.predict(state, h, self.link_delay_s)
        if h > 0.0:
            pred = make_state(state.t_s, pred.pos_m, pred.vel_m_s, pred.euler_rad, pred.body_rate_rad_s)
        b = self.predictor.bias_m_s2 if self.bias_feedforward else (0.0, 0.0, 0.0)
        r = self.reference_at(ref.t_s + h) if (self.reference_at is not None and h > 0.0) else None
        if r is not None:
            a = r.acc_m_s2
            ahead = Reference(ref.t_s + h, r.pos_m, r.vel_m_s, tuple(a[i] - b[i] for i in range(3)),
                              r.yaw_rad, r.yaw_rate_rad_s, r.yaw_acc_rad_s2)
        else:
            p, v, a = ref.pos_m, ref.vel_m_s, ref.acc_m_s2
            ahead = Reference(ref.t_s + h, tuple(p[i] + v[i] * h + 0.5 * a[i] * h * h for i in range(3)),
                              tuple(v[i] + a[i] * h for i in range(3)), tuple(a[i] - b[i] for i in range(3)),
                              ref.yaw_rad + ref.yaw_rate_rad_s * h, ref.yaw_rate_rad_s, ref.yaw_acc_rad_s2)
        cmd = self.inner.update(t, pred, ahead)
        self.predictor.record(state.t_s, cmd)
        return cmd
