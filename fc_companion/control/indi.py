"""Incremental nonlinear dynamic inversion (INDI): Smeur, Chu and de Croon, "Adaptive incremental
nonlinear dynamic inversion for attitude control of micro air vehicles", JGCD 39(3) 2016
(doi:10.2514/1.G001490, open access), and its cascaded position loop, Smeur, de Croon and Chu,
"Cascaded incremental nonlinear dynamic inversion for MAV disturbance rejection", Control
Engineering Practice 73 (2018) (doi:10.1016/j.conengprac.2018.01.003; as implemented in the
Crazyflie firmware's position_controller_indi.c).

Attitude (2016). With Ω̇ = F(x) + G·u the effectiveness G (here J⁻¹ of the torque), the increment
    u_c = u_f + G⁻¹(ν − Ω̇_f)                                                   (2016, eq. 9–11)
where Ω̇_f is the measured angular acceleration (the rate difference over each sample interval)
through a second-order low-pass H(s), and u_f the actuators' effect over the same interval (their
modelled output: a first-order lag ``actuator_tau_s`` of the command, clipped at the limits it meets)
through the *same* filter — the synchronisation that lets the increment cancel everything but G·u
(eq. 12–13). ν = K_ω(Ω_ref − Ω), Ω_ref = K_η·e_att (attitude error as the quaternion's vector part,
2·sign(w)·vec(q⁻¹ ⊗ q_d)), the yaw-rate reference fed forward. With ``adaptive`` the diagonal of G is
adapted by normalised LMS on the filtered increments (2016, sec. IV: G ← G − μ(GΔu_f − ΔΩ̇_f)Δu_fᵀ).

Position (2018). a_ref = ẍ_d + K_v(v_d + K_p(x_d − x) − v); the thrust vector is incremented from
the measured acceleration a_f (the velocity difference over each interval, through the same H(s)) and
the modelled specific thrust s_f = U_f·b₃/m (the same filter): s_c = s_f + (a_ref − a_f), i.e.
s_c − g e₃ = a_ref − (the filtered residual: wind, drag, gusts, thrust error). The thrust and the
attitude then follow from s_c by the project's inversion with its limits (control/allocation.py).

Deviations (docs/comparators.md): comparator-indi-acceleration-estimate (no accelerometer or
angular-acceleration sensor in a VehicleState: both accelerations are differences of the sampled
velocity and rates, which is what INDI's filtered derivative of a gyro is at the sample rate);
comparator-indi-euler-axes (``axes: euler`` on the paper plant: eq. 8 is Euler-angle double
integrators, G = J⁻¹ of the Euler rates there, J⁻¹ of the body rates on the rigid body);
comparator-indi-vector-outer-loop (the 2018 increment of (φ, θ, T) through the linearised G of
the thrust vector, taken here on the thrust vector itself, exact instead of linearised);
comparator-indi-torque-mode-only (over MAVLink: the increment needs the actuators' torque);
comparator-indi-not-predicted (never flown on a predicted state: the increment is the measurement);
comparator-indi-actuator-model (the actuators a first-order lag per axis and on the thrust, configured
per plant: 0 on the paper plant, the motor time constant on the rigid body; clipped at the limits it
knows: the angular-acceleration limits × J and, over MAVLink, the sim's SIM_TQ_MAX); comparator-indi-
adaptation-off (the adaptive effectiveness is implemented and tested, off by default: tuned and flown
with G = J⁻¹).
Pure: no I/O, no clock."""
from __future__ import annotations

import math

from fc_common.frames import body_rates_from_euler, euler_to_quat, quat_to_euler, wrap_pi

from ..config import ControllerConfig, IndiConfig
from ..datatypes import Command, Reference, VehicleState, make_command, make_diagnostics
from .allocation import SecondOrderFilter, bodyz_to_attitude, invert_thrust, thrust_direction
from .rotations import quat_error_vector, reduced_attitude
from .tick import SampleGuard

__all__ = ["IndiController", "scaled_gains", "lag_average"]

ZERO6 = (0.0,) * 6
_exp = math.exp


def scaled_gains(g: IndiConfig, s_pos: float = 1.0, s_att: float = 1.0) -> IndiConfig:
    """The outer loop's bandwidth × s_pos (K_p and K_v × s), the attitude loop's × s_att (K_η, K_ω × s)."""
    import dataclasses
    return dataclasses.replace(g, k_pos_1_s=tuple(k * s_pos for k in g.k_pos_1_s),
                               k_vel_1_s=tuple(k * s_pos for k in g.k_vel_1_s),
                               k_att_1_s=tuple(k * s_att for k in g.k_att_1_s),
                               k_rate_1_s=tuple(k * s_att for k in g.k_rate_1_s))


def lag_average(x0: float, u: float, dt: float, tau: float) -> tuple[float, float]:
    """A first-order lag ẋ = (u − x)/τ from x0 with u held over dt: (x at the end, the mean of x over
    dt), exactly; τ = 0: (u, u)."""
    if tau <= 0.0:
        return u, u
    e = _exp(-dt / tau)
    return u + (x0 - u) * e, u + (x0 - u) * tau / dt * (1.0 - e)


class IndiController:
    name = "indi"

    def __init__(self, cfg: ControllerConfig, control_period_s: float = 0.01, gains: IndiConfig | None = None,
                 name: str | None = None):
        if not control_period_s > 0.0:
            raise ValueError("control_period_s must be > 0")
        self.cfg = cfg
        self.gains = g = gains if gains is not None else cfg.indi
        if name:
            self.name = name
        self.dt_nominal = control_period_s
        self._m, self._g = cfg.mass_kg, cfg.gravity_m_s2
        self._J = tuple(cfg.inertia_kg_m2)
        self._lim = cfg.limits
        self._tq_max = tuple(self._J[i] * cfg.limits.ang_acc_max_rad_s2[i] for i in range(3))
        self._euler = g.axes == "euler"
        w, z = g.filter_omega_rad_s, g.filter_zeta
        # rotational: Ω̇ and the modelled torque; translational: a and the modelled specific thrust
        self._f_acc = tuple(SecondOrderFilter(w, z) for _ in range(3))
        self._f_tq = tuple(SecondOrderFilter(w, z) for _ in range(3))
        self._f_lin = tuple(SecondOrderFilter(w, z) for _ in range(3))
        self._f_thr = tuple(SecondOrderFilter(w, z) for _ in range(3))
        self._guard = SampleGuard()
        self.reset()

    def reset(self) -> None:
        self._guard.reset()
        m, g = self._m, self._g
        for f in self._f_acc + self._f_tq + self._f_lin:
            f.reset(0.0)
        # hover: the specific thrust g e₃ balances gravity, the acceleration is zero
        for i, f in enumerate(self._f_thr):
            f.reset(g if i == 2 else 0.0)
        self._tq_cmd = (0.0, 0.0, 0.0)            # torque commanded over the interval now ending
        self._tq_act = [0.0, 0.0, 0.0]            # the actuator model's torque
        self._thr_cmd = m * g
        self._thr_act = m * g
        self._rates_prev = None
        self._vel_prev = None
        self._b3_prev = None
        self._G = [1.0 / j for j in self._J]       # effectiveness estimate (adaptive INDI)
        self._df_prev = None                       # (Δ of the filtered torque, of the filtered Ω̇)
        self._filt_prev = None
        self._tq_limit = list(self._tq_max)

    def set_torque_limits(self, torque_max_nm) -> None:
        """The torque at which the actuators saturate (e.g. the bundled sim's SIM_TQ_MAX_*, read by the
        daemon in torque mode): the actuator model, and the command, are clipped there too."""
        if len(torque_max_nm) != 3 or not all(math.isfinite(v) and v > 0.0 for v in torque_max_nm):
            raise ValueError(f"torque limits must be three positive values, got {torque_max_nm!r}")
        self._tq_limit = [min(self._tq_max[i], float(torque_max_nm[i])) for i in range(3)]

    @property
    def mpc_failures(self) -> int:
        return 0

    @property
    def effectiveness(self) -> tuple[float, float, float]:
        """The diagonal of G in use (J⁻¹ unless adapted)."""
        return tuple(self._G)

    def _rates(self, state: VehicleState) -> tuple[float, float, float]:
        if not self._euler:
            return state.body_rate_rad_s
        phi, theta, _ = state.euler_rad
        p, q, r = state.body_rate_rad_s
        sr, cr = math.sin(phi), math.cos(phi)
        cp, tp = math.cos(theta), math.tan(theta)
        return (p + sr * tp * q + cr * tp * r, cr * q - sr * r, (sr * q + cr * r) / cp)     # eq. 6

    def update(self, t: float, state: VehicleState, ref: Reference) -> Command:
        dt, first, held = self._guard.begin(t, state, ref)
        if held is not None:
            return held
        gn = self.gains
        m, g, J, lim = self._m, self._g, self._J, self._lim
        phi, theta, psi = state.euler_rad
        rates = self._rates(state)
        cr, sr, cp, sp = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
        cy, sy = math.cos(psi), math.sin(psi)
        b3 = (cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr)
        vel = state.vel_m_s
        if not first and dt > 0.0:
            # what acted over the interval now ending: the modelled actuators (mean over the interval)
            tq_mean = []
            for i in range(3):
                self._tq_act[i], mean = lag_average(self._tq_act[i], self._tq_cmd[i], dt, gn.actuator_tau_s)
                tq_mean.append(mean)
            self._thr_act, thr_mean = lag_average(self._thr_act, self._thr_cmd, dt, gn.actuator_tau_s)
            b3m = tuple(0.5 * (self._b3_prev[i] + b3[i]) for i in range(3))
            before = (tuple(f.x for f in self._f_tq), tuple(f.x for f in self._f_acc))
            for i in range(3):
                # the measured accelerations over the same interval, through the same filter
                self._f_acc[i].advance((rates[i] - self._rates_prev[i]) / dt, dt)
                self._f_tq[i].advance(tq_mean[i], dt)
                self._f_lin[i].advance((vel[i] - self._vel_prev[i]) / dt, dt)
                self._f_thr[i].advance(thr_mean * b3m[i] / m, dt)
            if gn.adaptive:
                self._adapt(before)
        tq_f = tuple(f.x for f in self._f_tq)
        acc_f = tuple(f.x for f in self._f_acc)

        # position loop (2018): acceleration reference, thrust vector incremented from the measurement
        kp, kv = gn.k_pos_1_s, gn.k_vel_1_s
        ex = tuple(state.pos_m[i] - ref.pos_m[i] for i in range(3))
        a_ref = tuple(ref.acc_m_s2[i] + kv[i] * (ref.vel_m_s[i] - kp[i] * ex[i] - vel[i]) for i in range(3))
        if gn.outer == "indi":
            s_c = tuple(self._f_thr[i].x + a_ref[i] - self._f_lin[i].x for i in range(3))
        else:
            s_c = (a_ref[0], a_ref[1], a_ref[2] + g)
        ta = invert_thrust(s_c[0], s_c[1], s_c[2] - g, 0.0, m, g, lim.thrust_min_n, lim.thrust_max_n,
                           lim.tilt_max_rad)
        b3d = thrust_direction(ta.roll_rad, ta.pitch_rad, 0.0)
        q_d = bodyz_to_attitude(b3d[0], b3d[1], b3d[2], ref.yaw_rad)
        phid, thd = reduced_attitude(b3d, psi)

        # attitude loop (2016): rate reference, ν, the increment
        ka, kw = gn.k_att_1_s, gn.k_rate_1_s
        if self._euler:
            e_att = (phid - phi, thd - theta, wrap_pi(ref.yaw_rad - psi))
            w_ref = (ka[0] * e_att[0], ka[1] * e_att[1], ka[2] * e_att[2] + ref.yaw_rate_rad_s)
            nu = tuple(kw[i] * (w_ref[i] - rates[i]) for i in range(3))
            nu = (nu[0], nu[1], nu[2] + ref.yaw_acc_rad_s2)
        else:
            e_att = quat_error_vector(euler_to_quat(phi, theta, psi), q_d)
            ff = body_rates_from_euler(phi, theta, 0.0, 0.0, ref.yaw_rate_rad_s)
            w_ref = tuple(ka[i] * e_att[i] + ff[i] for i in range(3))
            nu = tuple(kw[i] * (w_ref[i] - rates[i]) for i in range(3))
        G = self._G
        tq, tq_sat = [], False
        for i in range(3):
            u = tq_f[i] + (nu[i] - acc_f[i]) / G[i]                     # eq. 11
            lim_i = self._tq_limit[i]
            if u > lim_i or u < -lim_i:
                u, tq_sat = (lim_i if u > 0.0 else -lim_i), True
            tq.append(u)
        torque = tuple(tq)
        self._tq_cmd = torque
        self._thr_cmd = ta.thrust_n
        self._rates_prev, self._vel_prev, self._b3_prev = rates, vel, b3
        ang = (torque[0] / J[0], torque[1] / J[1], torque[2] / J[2])
        rmax = lim.rate_max_rad_s
        if self._euler:
            w_ref_b = body_rates_from_euler(phi, theta, *w_ref)
        else:
            w_ref_b = w_ref
        rate_cmd = tuple(min(max(w_ref_b[i], -rmax[i]), rmax[i]) for i in range(3))
        err = ex + (phi - phid, theta - thd, wrap_pi(psi - ref.yaw_rad))
        diag = make_diagnostics(err, ZERO6, ZERO6, ZERO6, a_ref + tuple(nu), "off", 0,
                                ta.thrust_saturated, ta.tilt_saturated, tq_sat)
        cmd = make_command(t, ta.thrust_n, quat_to_euler(q_d), rate_cmd, torque, ang, diag, q_d)
        return self._guard.commit(t, state, cmd)

    def _adapt(self, before) -> None:
        """Normalised LMS on the effectiveness (Smeur et al. 2016, sec. IV), per axis, on the increments
        of the filtered torque and angular acceleration over the last interval; G kept within a factor
        of 5 of J⁻¹."""
        mu = self.gains.adapt_rate
        tq0, acc0 = before
        for i in range(3):
            du = self._f_tq[i].x - tq0[i]
            da = self._f_acc[i].x - acc0[i]
            eps = 1e-3 * self._tq_max[i]          # below this torque increment nothing is learnt
            den = eps * eps + du * du
            gi = self._G[i] - mu * (self._G[i] * du - da) * du / den
            g0 = 1.0 / self._J[i]
            self._G[i] = min(max(gi, 0.2 * g0), 5.0 * g0)
