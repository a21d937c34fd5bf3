"""Geometric tracking control of a quadrotor on SE(3): Lee, Leok and McClamroch, "Geometric tracking
control of a quadrotor UAV on SE(3)", CDC 2010 (arXiv:1003.2005) — the position controller of most
research simulators (RotorS' ``lee_position_controller``, PX4's and Crazyflie's "Lee" controllers).

In the paper frame (z up: Lee's e₃ points down, hence the signs of gravity below), per tick:

    e_x = x − x_d,   e_v = v − v_d                                             (Lee eq. 6–7)
    F_d = −k_x e_x − k_v e_v + m g e₃ + m ẍ_d                                  (eq. 12, z up)
    f = F_d · R e₃                                                             (eq. 15)
    b₃d = F_d/‖F_d‖,  b₂d = b₃d × b₁c/‖b₃d × b₁c‖,  b₁d = b₂d × b₃d,  R_d = [b₁d b₂d b₃d]
          with b₁c = (cos ψ_ref, sin ψ_ref, 0)                                 (eq. 13–14, sec. III-A)
    e_R = ½ vee(R_dᵀR − RᵀR_d),   e_Ω = Ω − RᵀR_d Ω_d                          (eq. 10–11)
    M = −k_R e_R − k_Ω e_Ω + Ω × JΩ − J(Ω̂ RᵀR_d Ω_d − RᵀR_d Ω̇_d)               (eq. 16)

Deviations (docs/comparators.md, each a fidelity item):
* comparator-se3-limits: F_d limited as every controller's thrust vector is (control/allocation.py
  ``invert_thrust``: vertical part ≥ U_min/m, tilt ≤ tilt_max, ‖F‖ ≤ U_max with vertical priority),
  f clipped to [U_min, U_max], M to J·(the angular-acceleration limits) — Lee's law has no limits;
* comparator-se3-desired-rates: Ω_d, Ω̇_d (Lee: from the trajectory's jerk and snap, which the
  project's references do not carry) from R_d itself: the rotation between successive R_d over each
  sample interval, through a second-order filter (``desired_rate_filter_rad_s``; 0: Ω_d = the yaw-rate
  reference alone and Ω̇_d = 0, as RotorS does);
* comparator-se3-gains-normalised: the gains per unit mass and inertia (k_x = m·k_pos, k_R = J_i·k_att
  per body axis), tuned by tools/tune_comparators.py; Lee's own example gains, normalised by his
  vehicle's mass and inertia, are the variant ``se3_geometric_lee_gains``;
* comparator-se3-no-integral: none is added (Lee 2010 has none): under the paper's persistent force
  steps the position keeps an offset ≈ A/(m·k_pos);
* comparator-se3-attitude-setpoint: in attitude mode the setpoint sent (``Command.attitude_q``) is
  built from b₃d and ψ_ref as PX4's bodyzToAttitude (the autopilot's convention; its heading differs
  from Lee's b₁d by the projection only), its outer loop through the design rule (control/inner_loop);
* comparator-se3-paper-plant: on the paper plant (eq. 8: Euler-angle double integrators) M is applied
  as τ as every controller's torque is; the plant reads it as J·η̈, Lee's law assumes J·Ω̇ — equal
  at level attitude, apart by W(η) (eq. 6) when tilted; not compensated.
Pure: no I/O, no clock; non-finite inputs raise ValueError and change nothing."""
from __future__ import annotations

import math

from fc_common.frames import quat_to_euler, rotation_matrix, wrap_pi

from ..config import ControllerConfig, Se3Config
from ..datatypes import Command, Reference, VehicleState, make_command, make_diagnostics
from .allocation import SecondOrderFilter, bodyz_to_attitude, invert_thrust, thrust_direction
from .rotations import attitude_error, columns, cross, dot, mat_t, matmul, matvec, norm, reduced_attitude
from .tick import SampleGuard

__all__ = ["GeometricSE3", "scaled_gains", "desired_rotation"]

ZERO6 = (0.0,) * 6


def scaled_gains(g: Se3Config, s_pos: float = 1.0, s_att: float = 1.0) -> Se3Config:
    """The gains with the position loop's bandwidth × s_pos (k_vel × s, k_pos × s²: its damping kept)
    and the attitude loop's × s_att (k_rate × s, k_att × s²) — the tuning's and the design's scaling."""
    import dataclasses
    return dataclasses.replace(g, k_pos_1_s2=tuple(k * s_pos * s_pos for k in g.k_pos_1_s2),
                               k_vel_1_s=tuple(k * s_pos for k in g.k_vel_1_s),
                               k_att_1_s2=tuple(k * s_att * s_att for k in g.k_att_1_s2),
                               k_rate_1_s=tuple(k * s_att for k in g.k_rate_1_s))


def desired_rotation(b3d, yaw_rad: float):
    """R_d = [b₁d b₂d b₃d] from the thrust direction and the heading (Lee sec. III-A):
    b₂d = b₃d × b₁c normalised, b₁d = b₂d × b₃d, b₁c = (cos ψ, sin ψ, 0)."""
    b1c = (math.cos(yaw_rad), math.sin(yaw_rad), 0.0)
    b2 = cross(b3d, b1c)
    n = norm(b2)
    if n < 1e-9:                    # b₃d along b₁c (a 90° tilt: beyond every limit here)
        b2 = (-math.sin(yaw_rad), math.cos(yaw_rad), 0.0)
        n = 1.0
    b2 = (b2[0] / n, b2[1] / n, b2[2] / n)
    b1 = cross(b2, b3d)
    return columns(b1, b2, b3d)


def _rotation_vector(m) -> tuple[float, float, float]:
    """log of the rotation matrix m as a rotation vector (angle·axis)."""
    w = (0.5 * (m[2][1] - m[1][2]), 0.5 * (m[0][2] - m[2][0]), 0.5 * (m[1][0] - m[0][1]))
    s = norm(w)
    c = 0.5 * (m[0][0] + m[1][1] + m[2][2] - 1.0)
    if s < 1e-12:
        return w
    a = math.atan2(s, c) / s
    return (w[0] * a, w[1] * a, w[2] * a)


class GeometricSE3:
    name = "se3_geometric"

    def __init__(self, cfg: ControllerConfig, control_period_s: float = 0.01, gains: Se3Config | None = None,
                 name: str | None = None):
        if not control_period_s > 0.0:
            raise ValueError("control_period_s must be > 0")
        self.cfg = cfg
        self.gains = g = gains if gains is not None else cfg.se3
        if name:
            self.name = name
        self.dt_nominal = control_period_s
        self._m, self._g = cfg.mass_kg, cfg.gravity_m_s2
        self._J = tuple(cfg.inertia_kg_m2)
        lim = cfg.limits
        self._lim = lim
        self._kx, self._kv = tuple(g.k_pos_1_s2), tuple(g.k_vel_1_s)
        self._kr = tuple(self._J[i] * g.k_att_1_s2[i] for i in range(3))
        self._kw = tuple(self._J[i] * g.k_rate_1_s[i] for i in range(3))
        self._umax = tuple(lim.ang_acc_max_rad_s2)
        self._rmax = tuple(lim.rate_max_rad_s)
        self._wf = g.desired_rate_filter_rad_s
        self._filt = tuple(SecondOrderFilter(self._wf, 1.0) for _ in range(3)) if self._wf > 0.0 else ()
        self._guard = SampleGuard()
        self.reset()

    def reset(self) -> None:
        self._guard.reset()
        self._rd_prev = None
        for f in self._filt:
            f.reset(0.0)

    @property
    def mpc_failures(self) -> int:
        return 0

    def update(self, t: float, state: VehicleState, ref: Reference) -> Command:
        dt, first, held = self._guard.begin(t, state, ref)
        if held is not None:
            return held
        m, g, J, lim = self._m, self._g, self._J, self._lim
        kx, kv, kr, kw = self._kx, self._kv, self._kr, self._kw
        phi, theta, psi = state.euler_rad
        R = rotation_matrix(phi, theta, psi)
        om = state.body_rate_rad_s
        ex = tuple(state.pos_m[i] - ref.pos_m[i] for i in range(3))
        ev = tuple(state.vel_m_s[i] - ref.vel_m_s[i] for i in range(3))
        # F_d/m − g e₃ (eq. 12 with z up): the acceleration asked for
        acc = tuple(-kx[i] * ex[i] - kv[i] * ev[i] + ref.acc_m_s2[i] for i in range(3))
        # the limits every controller's thrust vector has (comparator-se3-limits): invert_thrust at
        # heading 0 returns the limited vector's length and direction
        ta = invert_thrust(acc[0], acc[1], acc[2], 0.0, m, g, lim.thrust_min_n, lim.thrust_max_n, lim.tilt_max_rad)
        b3d = thrust_direction(ta.roll_rad, ta.pitch_rad, 0.0)
        b3 = (R[0][2], R[1][2], R[2][2])
        f = ta.thrust_n * dot(b3d, b3)                                  # eq. 15
        thrust_sat = ta.thrust_saturated
        if f < lim.thrust_min_n:
            f, thrust_sat = lim.thrust_min_n, True
        elif f > lim.thrust_max_n:
            f, thrust_sat = lim.thrust_max_n, True
        Rd = desired_rotation(b3d, ref.yaw_rad)
        eR = attitude_error(Rd, R)                                      # eq. 10
        # Ω_d, Ω̇_d (comparator-se3-desired-rates): Ω_d = vee(R_dᵀṘ_d) from the rotation between
        # successive R_d over the sample interval, filtered (the filter's rate state is Ω̇_d)
        if self._filt:
            if not first and dt > 0.0:
                raw = _rotation_vector(matmul(mat_t(self._rd_prev), Rd))
                for i in range(3):
                    self._filt[i].advance(raw[i] / dt, dt)
            om_d = tuple(f_.x for f_ in self._filt)
            dom_d = tuple(f_.v for f_ in self._filt)
        else:
            om_d = (0.0, 0.0, ref.yaw_rate_rad_s)
            dom_d = (0.0, 0.0, 0.0)
        self._rd_prev = Rd
        RtRd = matmul(mat_t(R), Rd)
        om_d_b = matvec(RtRd, om_d)                                     # RᵀR_d Ω_d
        dom_d_b = matvec(RtRd, dom_d)
        ew = tuple(om[i] - om_d_b[i] for i in range(3))                 # eq. 11
        Jw = (J[0] * om[0], J[1] * om[1], J[2] * om[2])
        gyro = cross(om, Jw) if self.gains.gyroscopic else (0.0, 0.0, 0.0)
        w_x_od = cross(om, om_d_b)                                      # Ω̂ RᵀR_d Ω_d
        M = tuple(-kr[i] * eR[i] - kw[i] * ew[i] + gyro[i] - J[i] * (w_x_od[i] - dom_d_b[i]) for i in range(3))
        ang, tq_sat = [], False
        for i in range(3):
            a = M[i] / J[i]
            u = self._umax[i]
            if a > u or a < -u:
                a, tq_sat = (u if a > 0.0 else -u), True
            ang.append(a)
        torque = (J[0] * ang[0], J[1] * ang[1], J[2] * ang[2])
        # rate-level command (rates mode): the desired rate with the attitude error's P part
        rates = tuple(min(max(om_d_b[i] - (kr[i] / kw[i] if kw[i] > 0.0 else 0.0) * eR[i], -self._rmax[i]),
                          self._rmax[i]) for i in range(3))
        # the setpoint of an autopilot's attitude loop (comparator-se3-attitude-setpoint)
        att_q = bodyz_to_attitude(b3d[0], b3d[1], b3d[2], ref.yaw_rad)
        phid, thd = reduced_attitude(b3d, psi)
        err = ex + (phi - phid, theta - thd, wrap_pi(psi - ref.yaw_rad))
        diag = make_diagnostics(err, ZERO6, ZERO6, ZERO6, acc + tuple(ang), "off", 0,
                                thrust_sat, ta.tilt_saturated, tq_sat)
        cmd = make_command(t, f, quat_to_euler(att_q), rates, torque, tuple(ang), diag, att_q)
        return self._guard.commit(t, state, cmd)
