"""Integral backstepping on the paper's model — the paper's third column ("Back Stepping [75]").

The original of that column is not accessible (docs/comparators.md, comparator-bs-reconstructed):
this is the integral backstepping of Bouabdallah and Siegwart, "Full control of a quadrotor",
IROS 2007 (the backstepping of their 2005 ICRA paper with an integral of the tracking error, the
form quadrotor backstepping comparisons of that time use), on the paper's own model: eq. 10
(ẍ = u_x + d_x, …) for x, y, z and eq. 8 (φ̈ = τ_φ/J_x + …) for φ, θ, ψ, with the same thrust
inversion (eq. 9–13, control/allocation.py) and the same filtered φ_d, θ_d (paper fidelity:
command-filter; control/attitude_reference.py) as MPFISMC-BL. Per channel, q the output:

    e₁ = q_d − q,   χ = ∫e₁ dt,   α = q̇_d + c₁e₁ + λχ   (the virtual rate),   e₂ = α − q̇
    u = q̈_d + (1 − c₁² + λ)e₁ + (c₁ + c₂)e₂ − c₁λχ                              (Bouabdallah 2007)
    V = ½e₁² + ½λχ² + ½e₂²,   V̇ = −c₁e₁² − c₂e₂² ≤ 0   on q̈ = u                 (``lyapunov``)

u_x, u_y, u_z are the accelerations of eq. 10; u_φ, u_θ, u_ψ the angular accelerations of eq. 8,
τ = J·u. Deviations: comparator-bs-reconstructed (above); comparator-bs-limits (the thrust and tilt
limits, the angular-acceleration limits and the anti-windup of the other controllers: χ frozen
while its channel saturates, clamped); comparator-bs-gains (c₁, c₂, λ tuned by
tools/tune_comparators.py, not [75]'s). Pure: no I/O, no clock."""
from __future__ import annotations

import dataclasses
import math

from fc_common.frames import body_rates_from_euler, quat_to_euler, wrap_pi

from ..config import BacksteppingConfig, Channels, ControllerConfig
from ..datatypes import Command, Reference, VehicleState, make_command, make_diagnostics
from .allocation import bodyz_to_attitude, invert_thrust, thrust_direction
from .attitude_reference import FilteredAttitude
from .sliding import integrate
from .tick import SampleGuard

__all__ = ["IntegralBackstepping", "backstep_law", "lyapunov", "scaled_gains"]

ZERO6 = (0.0,) * 6


def backstep_law(e1: float, de1: float, chi: float, acc_d: float, c1: float, c2: float, lam: float):
    """(u, e₂) of one channel: e₁ = q_d − q, ė₁ = q̇_d − q̇, χ = ∫e₁, q̈_d (module docstring)."""
    e2 = de1 + c1 * e1 + lam * chi
    return acc_d + (1.0 - c1 * c1 + lam) * e1 + (c1 + c2) * e2 - c1 * lam * chi, e2


def lyapunov(e1: float, e2: float, chi: float, lam: float) -> float:
    """V = ½e₁² + ½λχ² + ½e₂² (its derivative on q̈ = u is −c₁e₁² − c₂e₂²)."""
    return 0.5 * (e1 * e1 + lam * chi * chi + e2 * e2)


def scaled_gains(g: BacksteppingConfig, s_pos: float = 1.0, s_att: float = 1.0) -> BacksteppingConfig:
    """Translational bandwidth × s_pos (c₁, c₂ × s, λ × s²), rotational × s_att likewise."""
    def sc(ch: Channels, sp: float, sa: float) -> Channels:
        v = ch.as_tuple()
        return Channels.of(*(v[i] * (sp if i < 3 else sa) for i in range(6)))
    return dataclasses.replace(g, c1=sc(g.c1, s_pos, s_att), c2=sc(g.c2, s_pos, s_att),
                               lam=sc(g.lam, s_pos * s_pos, s_att * s_att))


class IntegralBackstepping:
    name = "backstepping"

    def __init__(self, cfg: ControllerConfig, control_period_s: float = 0.01,
                 gains: BacksteppingConfig | None = None, name: str | None = None):
        if not control_period_s > 0.0:
            raise ValueError("control_period_s must be > 0")
        self.cfg = cfg
        self.gains = g = gains if gains is not None else cfg.backstepping
        if name:
            self.name = name
        self.dt_nominal = control_period_s
        self._c1, self._c2, self._lam = g.c1.as_tuple(), g.c2.as_tuple(), g.lam.as_tuple()
        self._ilim = g.integral_limit.as_tuple()
        self._J = tuple(cfg.inertia_kg_m2)
        self._att = FilteredAttitude(cfg.command_filter, control_period_s)
        self._guard = SampleGuard()
        self.reset()

    def reset(self) -> None:
        self._guard.reset()
        self._att.reset()
        self._chi = [0.0] * 6
        self._freeze = [False] * 6
        self.last_channels: tuple = ()          # (e₁, e₂, χ) per channel at the last tick

    @property
    def mpc_failures(self) -> int:
        return 0

    def update(self, t: float, state: VehicleState, ref: Reference) -> Command:
        dt, first, held = self._guard.begin(t, state, ref)
        if held is not None:
            return held
        cfg, lim = self.cfg, self.cfg.limits
        c1, c2, lam, chi, fr = self._c1, self._c2, self._lam, self._chi, self._freeze
        e1t = [ref.pos_m[i] - state.pos_m[i] for i in range(3)]
        de1t = [ref.vel_m_s[i] - state.vel_m_s[i] for i in range(3)]
        # the integrals over the interval now ending (frozen while their output saturated)
        phi, theta, psi = state.euler_rad
        p, q, r = state.body_rate_rad_s
        sr, cr = math.sin(phi), math.cos(phi)
        cp, tp = math.cos(theta), math.tan(theta)
        dphi, dtheta, dpsi = p + sr * tp * q + cr * tp * r, cr * q - sr * r, (sr * q + cr * r) / cp   # eq. 6
        u_t, chans = [], []
        for i in range(3):
            if dt > 0.0:
                chi[i] = integrate(chi[i], e1t[i], dt, fr[i], self._ilim[i])
            u, e2 = backstep_law(e1t[i], de1t[i], chi[i], ref.acc_m_s2[i], c1[i], c2[i], lam[i])
            u_t.append(u)
            chans.append((e1t[i], e2, chi[i]))
        ta = invert_thrust(u_t[0], u_t[1], u_t[2], psi, cfg.mass_kg, cfg.gravity_m_s2, lim.thrust_min_n,
                           lim.thrust_max_n, lim.tilt_max_rad)
        (phid, dphid, ddphid), (thd, dthd, ddthd) = self._att.step(ta.roll_rad, ta.pitch_rad, dt)
        rot = ((phid - phi, dphid - dphi, ddphid), (thd - theta, dthd - dtheta, ddthd),
               (wrap_pi(ref.yaw_rad - psi), ref.yaw_rate_rad_s - dpsi, ref.yaw_acc_rad_s2))
        umax = lim.ang_acc_max_rad_s2
        u_r, sat = [], []
        for j, (e1, de1, acc_d) in enumerate(rot):
            i = 3 + j
            if dt > 0.0:
                chi[i] = integrate(chi[i], e1, dt, fr[i], self._ilim[i])
            u, e2 = backstep_law(e1, de1, chi[i], acc_d, c1[i], c2[i], lam[i])
            s = u > umax[j] or u < -umax[j]
            u_r.append(min(max(u, -umax[j]), umax[j]))
            sat.append(s)
            chans.append((e1, e2, chi[i]))
        fr[0] = fr[1] = ta.tilt_saturated or ta.thrust_saturated
        fr[2] = ta.thrust_saturated
        fr[3], fr[4], fr[5] = sat
        self.last_channels = tuple(chans)
        J = self._J
        torque = (J[0] * u_r[0], J[1] * u_r[1], J[2] * u_r[2])
        rmax = lim.rate_max_rad_s
        rates = body_rates_from_euler(phi, theta, dphid, dthd, ref.yaw_rate_rad_s)
        rates = tuple(min(max(rates[i], -rmax[i]), rmax[i]) for i in range(3))
        att_q = bodyz_to_attitude(*thrust_direction(phid, thd, psi), ref.yaw_rad)
        err = tuple(-c[0] for c in chans)              # actual − desired (eq. 22), as the records have it
        diag = make_diagnostics(err, ZERO6, ZERO6, ZERO6, tuple(u_t) + tuple(u_r), "off", 0,
                                ta.thrust_saturated, ta.tilt_saturated, any(sat))
        cmd = make_command(t, ta.thrust_n, quat_to_euler(att_q), rates, torque, tuple(u_r), diag, att_q)
        return self._guard.commit(t, state, cmd)
