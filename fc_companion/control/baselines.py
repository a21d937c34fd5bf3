"""Baselines with the controller's interface (``reset()``, ``update(t, state, ref) -> Command``).

* fixed-gain ISMC-BL: the same sliding laws with the MPC and the fuzzy slopes off, switching gains
  held at k_min or at k_max (Table 2 bounds), slopes λ_φ = λ_θ = 1 (§4's "other slopes");
* a PX4-style cascade: position P → velocity PID → thrust vector (the same inversion and limits as
  the sliding controller) → attitude P → body-rate PID → torque. ``pid_px4_defaults`` flies PX4's
  default gains (``PidConfig()``); ``pid_cascade`` the gains of the config, which configs/paper.yaml
  sets from tools/tune_pid.py (equal effort, tuned on configs/tuning.yaml, not on the paper scenario).
"""
from __future__ import annotations

import dataclasses

from fc_common.frames import body_rates_from_euler, quat_to_euler, wrap_pi

from ..config import LEE_2010_GAINS, Channels, ControllerConfig, PidConfig
from ..datatypes import Command, Reference, VehicleState, make_command, make_diagnostics
from .allocation import bodyz_to_attitude, invert_thrust, thrust_direction
from .mpfismc import MPFISMC, check_inputs


def fixed_gains(cfg: ControllerConfig, k, fuzzy: bool = False) -> ControllerConfig:
    """``cfg`` with the MPC off and the switching gains held at ``k`` (one per channel); the fuzzy
    slopes off too unless ``fuzzy``."""
    return dataclasses.replace(cfg, sliding=dataclasses.replace(cfg.sliding, k_fixed=Channels.of(*k)),
                               mpc=dataclasses.replace(cfg.mpc, enabled=False),
                               fuzzy=cfg.fuzzy if fuzzy else dataclasses.replace(cfg.fuzzy, enabled=False))


def ismc_bl(cfg: ControllerConfig, gains: str = "min", control_period_s: float = 0.01,
            compiled: bool = False) -> MPFISMC:
    """Fixed-gain ISMC-BL with k = k_min (γ + η) or k = k_max of every channel."""
    if gains not in ("min", "max"):
        raise ValueError("gains must be 'min' or 'max'")
    k = cfg.mpc.k_min() if gains == "min" else cfg.mpc.k_max.as_tuple()
    fixed = dataclasses.replace(fixed_gains(cfg, k), kind="ismc_bl")
    return _ismc_class(compiled)(fixed, control_period_s, name=f"ismc_bl_k{gains}")


def _ismc_class(compiled: bool):
    """MPFISMC, or its tick compiled by numba (the same commands; mpfismc_compiled.py says when)."""
    if not compiled:
        return MPFISMC
    from .mpfismc_compiled import CompiledMPFISMC
    return CompiledMPFISMC


def plus_config(cfg: ControllerConfig) -> ControllerConfig:
    """The improved variant's configuration (``cfg.plus``; config.PlusConfig, paper fidelity: improved-variant),
    each option chosen by tools/tune_variant.py on the tuning campaign (configs/campaigns/tuning_variant.yaml):
    * MPC (eq. 29–35): ``plus.mpc_variant`` (faithful: σ frozen over the horizon; moving: σ = sat(s/β)
      integrated along the prediction, linearised about the gain in force), with μ_effort·Σk² added to
      eq. 29 in the effort and moving variants, the new gains ramped over T_s (``plus.gain_hold``) and
      ``plus.dhat_feedforward`` of the estimate d̂ subtracted in eq. 26–28 (0: the paper's laws);
    * sliding surfaces eq. 17–21: λ and k_I scaled (translational by pos_scale, rotational by
      att_scale; k_I by the square: the surfaces' damping kept; the z channel's λ × z_slope_scale and
      k_I × z_slope_scale² × z_integral_scale besides), boundary layers β × beta_scale, the
      integrals started at 0 (eq. 17–21) or so that s(0) = 0 (``plus.integral_start``) — §4's values
      replaced by the search's;
    * in torque mode without a design, ``plus.torque_link_delay_s`` > 0 flies the laws on the state
      predicted over that round trip (make_controller)."""
    p = cfg.plus
    lam, ki, beta = list(cfg.sliding.lam.as_tuple()), list(cfg.sliding.k_i.as_tuple()), list(cfg.sliding.beta.as_tuple())
    fz = cfg.fuzzy
    if cfg.design.applied_for in ("attitude", "rates"):
        # on an autopilot's inner loop the design rule has chosen the translational surfaces and
        # layers, and the rotational laws are the autopilot's (attitude) or sit on its rate loop
        # (rates): the scales tuned for the paper's own torque law do not apply
        fuzzy = fz
    else:
        for i in range(3):
            lam[i] *= p.pos_scale
            ki[i] *= p.pos_scale ** 2
        lam[2] *= p.z_slope_scale
        ki[2] *= p.z_slope_scale ** 2 * p.z_integral_scale
        for i in range(3, 6):
            lam[i] *= p.att_scale
            ki[i] *= p.att_scale ** 2
        beta = [b * p.beta_scale for b in beta]
        fuzzy = dataclasses.replace(fz, lambda_small=fz.lambda_small * p.att_scale,
                                    lambda_large=fz.lambda_large * p.att_scale,
                                    output_halfwidth=fz.output_halfwidth * p.att_scale)
    sliding = dataclasses.replace(cfg.sliding, lam=Channels.of(*lam), k_i=Channels.of(*ki), beta=Channels.of(*beta),
                                  integral_start=p.integral_start)
    mpc = dataclasses.replace(cfg.mpc, variant=p.mpc_variant, mu_effort=p.mu_effort, gain_hold=p.gain_hold,
                              disturbance_feedforward=p.dhat_feedforward, mu_k=p.mu_k)
    return dataclasses.replace(cfg, sliding=sliding, fuzzy=fuzzy, mpc=mpc)


def _clip(x: float, lim: float) -> float:
    return lim if x > lim else (-lim if x < -lim else x)


class CascadedPid:
    """PX4-style cascaded PID (mc_pos_control → mc_att_control → mc_rate_control structure)."""

    name = "pid_cascade"

    def __init__(self, cfg: ControllerConfig, control_period_s: float = 0.01):
        self.cfg = cfg
        self.p = cfg.pid
        self.dt_nominal = control_period_s
        self.reset()

    def reset(self) -> None:
        self._vel_i = [0.0, 0.0, 0.0]
        self._rate_i = [0.0, 0.0, 0.0]
        self._t_prev: float | None = None
        self._ts_prev: float | None = None
        self._last_cmd: Command | None = None
        self._vel_prev: tuple[float, float, float] | None = None
        self._rate_prev: tuple[float, float, float] | None = None
        self._freeze_vel = [False, False, False]
        self._freeze_rate = [False, False, False]

    @property
    def mpc_failures(self) -> int:
        return 0

    def update(self, t: float, state: VehicleState, ref: Reference) -> Command:
        check_inputs(t, state, ref)
        if self._t_prev is not None and t < self._t_prev:
            raise ValueError(f"time went backwards ({t} < {self._t_prev}): reset() the controller first")
        # integrals and derivatives on the samples' own timestamps; a repeated sample holds the
        # last command (as in MPFISMC.update)
        ts, ts_prev = state.t_s, self._ts_prev
        if ts_prev is not None:
            if ts < ts_prev:
                raise ValueError(f"sample older than the previous one ({ts} < {ts_prev}): refused")
            if ts == ts_prev and self._last_cmd is not None:
                self._t_prev = t
                return dataclasses.replace(self._last_cmd, t_s=t)
        dt = 0.0 if ts_prev is None else ts - ts_prev
        P, cfg, lim = self.p, self.cfg, self.cfg.limits
        pos, vel = state.pos_m, state.vel_m_s
        err = [pos[i] - ref.pos_m[i] for i in range(3)]
        # position P → velocity setpoint (with the reference velocity fed forward), clipped
        vsp = [_clip(ref.vel_m_s[i] - P.pos_p[i] * err[i], P.vel_max_m_s[i]) for i in range(3)]
        verr = [vsp[i] - vel[i] for i in range(3)]
        # velocity PID → acceleration setpoint; D acts on the measured acceleration (as PX4)
        acc_meas = ([(vel[i] - self._vel_prev[i]) / dt for i in range(3)]
                    if dt > 0.0 and self._vel_prev is not None else [0.0, 0.0, 0.0])
        if dt > 0.0:
            for i in range(3):
                if not self._freeze_vel[i]:
                    self._vel_i[i] = _clip(self._vel_i[i] + P.vel_i[i] * verr[i] * dt, P.vel_i_limit)
        acc = [ref.acc_m_s2[i] + P.vel_p[i] * verr[i] + self._vel_i[i] - P.vel_d[i] * acc_meas[i]
               for i in range(3)]
        phi, theta, psi = state.euler_rad
        ta = invert_thrust(acc[0], acc[1], acc[2], psi, cfg.mass_kg, cfg.gravity_m_s2,
                           lim.thrust_min_n, lim.thrust_max_n, lim.tilt_max_rad)
        self._freeze_vel = [ta.tilt_saturated or ta.thrust_saturated] * 2 + [ta.thrust_saturated]
        # attitude P → Euler-rate setpoint → body rates (yaw rate fed forward)
        att_err = (ta.roll_rad - phi, ta.pitch_rad - theta, wrap_pi(ref.yaw_rad - psi))
        deuler = (P.att_p[0] * att_err[0], P.att_p[1] * att_err[1], P.att_p[2] * att_err[2] + ref.yaw_rate_rad_s)
        rsp = body_rates_from_euler(phi, theta, *deuler)
        rmax = lim.rate_max_rad_s
        rsp = tuple(_clip(rsp[i], rmax[i]) for i in range(3))
        # body-rate PID → angular acceleration → torque τ = J·ω̇ (gyroscopic terms neglected)
        rates = state.body_rate_rad_s
        rerr = [rsp[i] - rates[i] for i in range(3)]
        dmeas = ([(rates[i] - self._rate_prev[i]) / dt for i in range(3)]
                 if dt > 0.0 and self._rate_prev is not None else [0.0, 0.0, 0.0])
        if dt > 0.0:
            for i in range(3):
                if not self._freeze_rate[i]:
                    self._rate_i[i] = _clip(self._rate_i[i] + P.rate_i[i] * rerr[i] * dt, P.rate_i_limit)
        umax = lim.ang_acc_max_rad_s2
        u_rot, sat_rot = [], []
        for i in range(3):
            u = P.rate_p[i] * rerr[i] + self._rate_i[i] - P.rate_d[i] * dmeas[i]
            sat_rot.append(abs(u) > umax[i])
            u_rot.append(_clip(u, umax[i]))
        self._freeze_rate = sat_rot
        J = cfg.inertia_kg_m2
        torque = (J[0] * u_rot[0], J[1] * u_rot[1], J[2] * u_rot[2])
        self._t_prev, self._vel_prev, self._rate_prev = t, tuple(vel), tuple(rates)
        self._ts_prev = ts
        e_att = (phi - ta.roll_rad, theta - ta.pitch_rad, wrap_pi(psi - ref.yaw_rad))
        zero6 = (0.0,) * 6
        diag = make_diagnostics(tuple(err) + e_att, zero6, zero6, zero6, tuple(acc) + tuple(u_rot), "off", 0,
                                ta.thrust_saturated, ta.tilt_saturated, any(sat_rot))
        # attitude-mode setpoint: the thrust direction with the yaw reference (bodyzToAttitude); the
        # torque law above tracks the reduced attitude (roll/pitch at the measured yaw) and yaw apart
        att_q = bodyz_to_attitude(*thrust_direction(ta.roll_rad, ta.pitch_rad, psi), ref.yaw_rad)
        cmd = make_command(t, ta.thrust_n, quat_to_euler(att_q), tuple(rsp), torque, tuple(u_rot), diag, att_q)
        self._last_cmd = cmd
        return cmd


def _predicted(cfg: ControllerConfig, c):
    """``c`` flown on the predicted state (``controller.design.predict``; attitude mode with the outer
    loop designed for an inner-loop model, or torque mode): latency compensation for the faithful
    laws too (paper fidelity: design-on-inner-loop), the learnt bias fed forward only if asked."""
    d = cfg.design
    if not d.predict:
        return c
    from .prediction import PredictedController
    if d.applied_for == "attitude" and cfg.inner_loop.enabled:
        p = PredictedController(c, cfg.inner_loop, cfg.mass_kg, cfg.gravity_m_s2, link_delay_s=d.extra_delay_s,
                                bias_feedforward=d.predict_bias_feedforward, bias_tau_s=d.predict_bias_tau_s)
    elif d.applied_for == "torque":
        # the paper's full law: the torques in flight integrated through the rigid body
        p = PredictedController(c, cfg.inner_loop, cfg.mass_kg, cfg.gravity_m_s2, link_delay_s=d.extra_delay_s,
                                bias_feedforward=d.predict_bias_feedforward, bias_tau_s=d.predict_bias_tau_s,
                                output="torque", inertia_kg_m2=tuple(cfg.inertia_kg_m2))
    else:
        return c
    p.name = c.name
    return p


def make_controller(cfg: ControllerConfig, name: str, control_period_s: float = 0.01, fuzzy=None, mpc=None,
                    compiled: bool = False):
    """Controllers by name: mpfismc_bl, mpfismc_bl_effort, ismc_bl_kmin, ismc_bl_kmax, pid_cascade,
    pid_px4_defaults; mpfismc_bl_plus (the improved variant) and ismc_bl_plus_kmax (it with the MPC
    off, k = k_max); the comparators (docs/comparators.md) se3_geometric (and se3_geometric_lee_gains:
    Lee et al.'s example gains, normalised), indi, backstepping, mpc_hinf; ``excitation``:
    ``cfg.excitation.inner`` with the identify steps on top. ``compiled``: the MPFISMC family's tick
    in numba (``mpfismc_compiled.py``: the same commands, for the in-process flights)."""
    if name == "excitation":
        from .excitation import ExcitationController
        if cfg.excitation.inner == "excitation":
            raise ValueError("excitation.inner cannot be 'excitation'")
        return ExcitationController(make_controller(cfg, cfg.excitation.inner, control_period_s, fuzzy, mpc, compiled),
                                    cfg.excitation)
    if name == "mpfismc_bl":
        return _predicted(cfg, _ismc_class(compiled)(cfg, control_period_s, fuzzy=fuzzy, mpc=mpc, name=name))
    if name == "mpfismc_bl_effort":
        eff = dataclasses.replace(cfg, mpc=dataclasses.replace(cfg.mpc, variant="effort"))
        return _predicted(cfg, _ismc_class(compiled)(eff, control_period_s, fuzzy=fuzzy, mpc=mpc, name=name))
    if name in ("mpfismc_bl_plus", "ismc_bl_plus_kmax"):
        pc = plus_config(cfg)
        if name == "ismc_bl_plus_kmax":
            # the variant with its MPC off and k held at k_max (Table 2), everything else its own: what
            # the variant's online gains are worth (docs/findings.md)
            pc, mpc = fixed_gains(pc, pc.mpc.k_max.as_tuple(), fuzzy=True), None
        c = _ismc_class(compiled)(pc, control_period_s, fuzzy=None, mpc=mpc, name=name)
        if cfg.design.applied_for == "attitude" and cfg.inner_loop.enabled and cfg.plus.predict:
            # on an autopilot's inner loop: fly on the state predicted over the commands in flight,
            # the model's residual fed forward (control/prediction.py; paper fidelity: improved-variant)
            from .prediction import PredictedController
            c = PredictedController(c, cfg.inner_loop, cfg.mass_kg, cfg.gravity_m_s2,
                                    link_delay_s=cfg.design.extra_delay_s, bias_tau_s=cfg.plus.bias_tau_s)
            c.name = name
            return c
        if cfg.plus.torque_link_delay_s > 0.0 and cfg.design.applied_for in ("", "torque") and not cfg.design.predict:
            # deviation (paper fidelity: improved-variant): eq. 17-28 evaluated on the state predicted over an
            # assumed round trip with the torques in flight (eq. 8 integrated through the rigid body,
            # control/prediction.py) instead of on the delayed sample; no bias fed forward (the integrals
            # of eq. 17-21 and the MPC's d-hat carry the residual)
            from .prediction import PredictedController
            c = PredictedController(c, cfg.inner_loop, cfg.mass_kg, cfg.gravity_m_s2,
                                    link_delay_s=cfg.plus.torque_link_delay_s, bias_feedforward=False,
                                    bias_tau_s=cfg.plus.bias_tau_s, output="torque",
                                    inertia_kg_m2=tuple(cfg.inertia_kg_m2))
            c.name = name
            return c
        return _predicted(cfg, c)
    if name == "ismc_bl_kmin":
        return _predicted(cfg, ismc_bl(cfg, "min", control_period_s, compiled))
    if name == "ismc_bl_kmax":
        return _predicted(cfg, ismc_bl(cfg, "max", control_period_s, compiled))
    if name == "pid_cascade":
        return CascadedPid(cfg, control_period_s)
    if name == "pid_px4_defaults":
        pid = CascadedPid(dataclasses.replace(cfg, pid=PidConfig()), control_period_s)
        pid.name = name
        return pid
    if name in ("se3_geometric", "se3_geometric_lee_gains"):
        from .se3_geometric import GeometricSE3
        gains = cfg.se3 if name == "se3_geometric" else dataclasses.replace(cfg.se3, **LEE_2010_GAINS)
        # on an autopilot's loop: its outer-loop gains from the design (control/inner_loop, design_se3),
        # flown on the predicted state when asked, as every designed controller
        return _predicted(cfg, GeometricSE3(cfg, control_period_s, gains=gains, name=name))
    if name == "indi":
        # never on a predicted state: the increment is the measurement (comparator-indi-not-predicted)
        from .indi import IndiController
        return IndiController(cfg, control_period_s)
    if name == "backstepping":
        from .backstepping import IntegralBackstepping
        return _predicted(cfg, IntegralBackstepping(cfg, control_period_s))
    if name == "mpc_hinf":
        from .mpc_hinf import MpcHinf
        return _predicted(cfg, MpcHinf(cfg, control_period_s))
    raise ValueError(f"unknown controller {name!r} (known: {', '.join(CONTROLLER_NAMES)})")


CONTROLLER_NAMES = ("mpfismc_bl", "mpfismc_bl_effort", "ismc_bl_kmin", "ismc_bl_kmax", "pid_cascade",
                    "pid_px4_defaults", "mpfismc_bl_plus", "ismc_bl_plus_kmax", "se3_geometric",
                    "se3_geometric_lee_gains", "indi", "backstepping", "mpc_hinf")
