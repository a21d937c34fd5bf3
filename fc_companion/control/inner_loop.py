"""The autopilot's inner loop as the outer loop sees it, and the outer-loop design that respects it.

In the ``attitude`` and ``rates`` output modes the autopilot's own attitude/rate controller replaces
the paper's rotational laws (eq. 26–28): the translational ISMC (eq. 17–18, 23–25) then commands a
tilt that arrives late and slowly. This module models that loop and turns the model into the
outer-loop settings (issue 10 item 1). Pure: numbers in, numbers out; no I/O, no clock.

**Model** (``InnerLoopConfig``, config ``controller.inner_loop``): per axis (roll, pitch, yaw) the
response of the attitude to the attitude *command* is a first order with a pure delay,

    θ(s)/θ_cmd(s) = e^{−s·d} / (τ s + 1),

the command held between control ticks (zero-order hold): d is the delay after the hold (a fit on
records takes the command as held; the design adds the hold's T/2 itself). Figures come from

* ``fit_first_order_delay``: least squares on records (t, command, response) — what
  ``fc-companion identify`` runs on a flight's CSV;
* ``model_from_cascades``: the same fit on the step response of a linear model of the autopilot's
  cascade (attitude P → body-rate PID with filtered D → motor lag → rigid body), built from its
  parameters: the bundled sim's SI gains (``sim_cascades``), PX4's normalised gains with the
  airframe's torque authority (``px4_cascades``: MC_ROLL_P … MC_YAWRATE_K, the control allocator's
  normalisation, SIH_* figures); ArduPilot by its input time constant (``ardupilot_model``,
  approximate until identified).

**Design rule** (``design_outer_loop``, config ``controller.design``, rule ``separation``):

1. Effective lag of the tilt path T_eff = max(τ_φ, τ_θ) + max(d_φ, d_θ) + T/2 (hold of our own
   command) + 2ζ/ω_f (the command filter's low-frequency delay) + any extra delay (link). The
   thrust path (z) the same with the motor lag: T_eff,z = τ_T + d_T + T/2 + extra.
2. Bandwidth separation: the outer loop's crossover is ω_c = 1/(N·T_eff), N = ``separation``
   (default 2). On L(s) ≈ ω_c e^{−s·T_eff}/s the phase lag of the inner loop at crossover is then
   ≤ 1/N rad (29° for N = 2) and the delay margin ≥ (N·π/2 − 1)·T_eff.
3. The sliding surface's own dynamics s² + λs + k_I (eq. 17–18) sit below crossover: λ and √k_I
   are scaled by one factor a ≤ 1 (λ → aλ, k_I → a²k_I: the surface's damping is kept), never
   above ω_c/N_s (N_s = ``slope_separation``, default 1.5), and as fast as the phase margin of
   the loop on the model allows: the largest a with PM ≥ ``phase_margin_deg`` (45°), found by
   bisection on ``loop_margins`` (the exact loop: law linear in the layer at k_max/β, the
   inner-loop model, the command filter, the hold). The surface sets the low-frequency gain,
   i.e. how well a slowly moving disturbance (drag along a path, wind) is rejected.
4. Switching gains: k_max ≤ what the vehicle can deliver (g·tan(tilt_max) horizontally,
   U_max/m − g vertically: beyond it the command only saturates and winds the surface up).
5. Boundary layer: inside the layer the law is linear with gain λ + k/β on s, the loop's
   high-frequency gain, so β = k_max/(ω_c − λ) puts the crossover at ω_c at the largest gain the
   MPC may choose (never below the configured β: the design only widens the layer).
6. Tilt limit = min(configured, ``design.tilt_max_rad`` (0.5), the autopilot's own); slew limit of
   the raw tilt command ≤ tilt_max/T_eff (the inner loop cannot follow faster); the command filter
   (eq. 26–27's φ_d, θ_d; README fidelity 7) no slower than needed: its delay 2ζ/ω_f ≤ (τ + d)/10
   where the control rate allows (ω_f ≤ 1/T), never below the configured ω_f.
7. MPC sample time T_s ≥ T_eff (rounded up to whole control periods): the prediction ṡ = d − kσ
   assumes a gain change acts within one sample; the horizon keeps its length in seconds.

In ``torque`` mode there is no inner loop (the paper's own rotational laws fly the torques): the
design changes nothing, and the paper scenario never uses it.
"""
from __future__ import annotations

import cmath
import dataclasses
import math
from dataclasses import dataclass
from typing import Mapping, NamedTuple, Sequence

from ..config import Channels, ControllerConfig, InnerLoopConfig

__all__ = ["FitResult", "fit_first_order_delay", "simulate_first_order_delay", "AxisCascade",
           "QuadAirframe", "cascade_step_response", "model_from_cascades", "sim_cascades", "px4_cascades",
           "px4_sih_airframe", "ardupilot_model", "design_outer_loop", "apply_design", "loop_margins",
           "effective_lag"]


# ====================================================================== fitting
class FitResult(NamedTuple):
    tau_s: float
    delay_s: float
    offset: float          # constant added to the command (trim), same unit as the command
    rmse: float            # of the response, same unit
    r2: float              # 1 − SSE/SST of the response about its mean
    n: int                 # samples used


def _uniform(t, u, y, dt):
    """Records on a uniform grid of period dt: the command as a zero-order hold (the last value
    sent), the response linearly interpolated."""
    import numpy as np
    t = np.asarray(t, float)
    u = np.asarray(u, float)
    y = np.asarray(y, float)
    grid = np.arange(t[0], t[-1] + 0.5 * dt, dt)
    idx = np.searchsorted(t, grid + 1e-9, side="right") - 1
    return grid, u[np.clip(idx, 0, len(u) - 1)], np.interp(grid, t, y)


def simulate_first_order_delay(u, dt: float, tau_s: float, delay_s: float, y0: float, offset: float = 0.0):
    """Response at the sample instants of y' = (u(t − d) + offset − y)/τ to the zero-order-held
    samples ``u`` (period dt), exact for the held input (the delayed input changes inside a
    period at the fraction δ of d = m·dt + δ; both pieces are integrated exactly). Before the
    first sample the input is taken as u[0]."""
    import numpy as np
    u = np.asarray(u, float) + offset
    n = len(u)
    m = int(math.floor(delay_s / dt + 1e-12))
    frac = delay_s - m * dt
    # input on [t_j, t_j + frac): u[j − m − 1]; on [t_j + frac, t_{j+1}): u[j − m]
    ua = np.concatenate([np.full(m + 1, u[0]), u])[:n]
    ub = np.concatenate([np.full(m, u[0]), u])[:n]
    ea = math.exp(-frac / tau_s)
    eb = math.exp(-(dt - frac) / tau_s)
    y = np.empty(n)
    y[0] = y0
    yj = y0
    # y_{j+1} = ub + (ua + (yj − ua)·ea − ub)·eb
    for j in range(n - 1):
        mid = ua[j] + (yj - ua[j]) * ea
        yj = ub[j] + (mid - ub[j]) * eb
        y[j + 1] = yj
    return y


def fit_first_order_delay(t: Sequence[float], u: Sequence[float], y: Sequence[float], *,
                          dt: float | None = None, tau_bounds=(0.005, 3.0), delay_bounds=(0.0, 0.5),
                          fit_offset: bool = True) -> FitResult:
    """Least-squares (τ, d[, offset]) of y' = (u(t − d) + offset − y)/τ on records of a command u and
    the response y at times t (any excitation: steps, doublets, a closed-loop flight). The records
    are put on a uniform grid (``dt``: the median spacing by default); the fit starts from the best
    point of a coarse grid over (τ, d) and is refined by ``scipy.optimize.least_squares``."""
    import numpy as np
    from scipy.optimize import least_squares
    t = np.asarray(t, float)
    if len(t) < 10:
        raise ValueError("need at least 10 samples to fit a first order + delay")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise ValueError("non-finite samples in the records")
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("time must increase strictly")
    dt = float(np.median(np.diff(t))) if dt is None else dt
    grid, ug, yg = _uniform(t, u, y, dt)
    sst = float(np.sum((yg - yg.mean()) ** 2))
    if sst <= 0.0:
        raise ValueError("the response does not move: nothing to fit")
    y0 = float(yg[0])

    def resid(p):
        tau, d = p[0], p[1]
        off = p[2] if fit_offset else 0.0
        return simulate_first_order_delay(ug, dt, tau, d, y0, off) - yg

    best = None
    for tau in np.geomspace(max(tau_bounds[0], 0.01), tau_bounds[1], 14):
        for d in np.linspace(delay_bounds[0], delay_bounds[1], 11):
            p = [tau, d, 0.0] if fit_offset else [tau, d]
            c = float(np.sum(resid(p) ** 2))
            if best is None or c < best[0]:
                best = (c, p)
    lo = [tau_bounds[0], delay_bounds[0]] + ([-np.inf] if fit_offset else [])
    hi = [tau_bounds[1], delay_bounds[1]] + ([np.inf] if fit_offset else [])
    sol = least_squares(resid, best[1], bounds=(lo, hi), x_scale=[0.05, 0.01] + ([0.01] if fit_offset else []),
                        xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000)
    r = sol.fun
    sse = float(np.sum(r * r))
    return FitResult(float(sol.x[0]), float(sol.x[1]), float(sol.x[2]) if fit_offset else 0.0,
                     math.sqrt(sse / len(r)), 1.0 - sse / sst, len(r))


# ====================================================================== the autopilot's cascade
@dataclass(frozen=True)
class AxisCascade:
    """One axis of an attitude cascade in SI units: rate setpoint = att_p·(θ_cmd − θ), clipped;
    angular acceleration demand α = rate_p·e + ∫rate_i·e − rate_d·ω̇_f (e = rate error, ω̇_f the
    measured rate's derivative through a first-order low-pass at d_cutoff_hz); the actuators deliver
    α through a first-order lag motor_tau_s; the body adds damping −damping_1_s·ω."""

    att_p_1_s: float
    rate_p_1_s: float
    rate_i_1_s2: float = 0.0
    rate_d: float = 0.0
    rate_i_limit_rad_s2: float = 1e9
    d_cutoff_hz: float = 30.0
    gyro_cutoff_hz: float = 0.0          # 2nd-order Butterworth on the measured rate (0: none)
    motor_tau_s: float = 0.03
    damping_1_s: float = 0.0
    rate_max_rad_s: float = 1e9
    loop_rate_hz: float = 1000.0         # rate at which the autopilot's loops (and this model) run


def cascade_step_response(ax: AxisCascade, amplitude_rad: float = 0.05, duration_s: float = 3.0,
                          control_period_s: float = 0.01, lead_s: float = 0.2):
    """Samples (t, command, angle) at the control period of the linear cascade's response to a step of
    the command held by a zero-order hold (as our setpoints are), the loops integrated at
    ``loop_rate_hz``. The step comes ``lead_s`` after the start."""
    import numpy as np
    h = 1.0 / ax.loop_rate_hz
    sub = max(1, int(round(control_period_s / h)))
    h = control_period_s / sub
    n = int(round(duration_s / control_period_s))
    th = w = acc = integ = df = 0.0
    w_prev = 0.0
    g1 = g2 = 0.0                          # gyro filter states (Butterworth, bilinear)
    if ax.gyro_cutoff_hz > 0.0:
        wc = math.tan(math.pi * ax.gyro_cutoff_hz * h)
        k1 = math.sqrt(2.0) * wc
        k2 = wc * wc
        a0 = 1.0 + k1 + k2
        bq = (k2 / a0, 2.0 * k2 / a0, k2 / a0, 2.0 * (k2 - 1.0) / a0, (1.0 - k1 + k2) / a0)
    wcd = 2.0 * math.pi * ax.d_cutoff_hz * h
    al = wcd / (1.0 + wcd)
    x1 = x2 = y1 = y2 = 0.0
    ts, us, ys = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        t = i * control_period_s
        cmd = amplitude_rad if t >= lead_s - 1e-12 else 0.0
        ts[i], us[i], ys[i] = t, cmd, th
        for _ in range(sub):
            if ax.gyro_cutoff_hz > 0.0:
                b0, b1, b2, a1, a2 = bq
                wm = b0 * w + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2
                x2, x1, y2, y1 = x1, w, y1, wm
            else:
                wm = w
            rsp = ax.att_p_1_s * (cmd - th)
            rsp = min(max(rsp, -ax.rate_max_rad_s), ax.rate_max_rad_s)
            e = rsp - wm
            df += al * ((wm - w_prev) / h - df)
            w_prev = wm
            demand = ax.rate_p_1_s * e + integ - ax.rate_d * df
            integ = min(max(integ + ax.rate_i_1_s2 * e * h, -ax.rate_i_limit_rad_s2), ax.rate_i_limit_rad_s2)
            # motor lag (exact for the held demand), then the body (semi-implicit Euler at h)
            acc = demand + (acc - demand) * math.exp(-h / ax.motor_tau_s)
            w += (acc - ax.damping_1_s * w) * h
            th += w * h
    return ts, us, ys


def model_from_cascades(roll: AxisCascade, pitch: AxisCascade, yaw: AxisCascade, *, control_period_s: float = 0.01,
                        thrust_tau_s: float = 0.0, tilt_max_rad: float = 0.0, source: str = "",
                        amplitude_rad: float = 0.05, duration_s: float = 3.0) -> InnerLoopConfig:
    """Inner-loop figures from the autopilot's cascade: the first order + delay fitted (the same fit
    as ``fc-companion identify``) to each axis's step response of the linear model."""
    taus, delays = [], []
    for ax in (roll, pitch, yaw):
        t, u, y = cascade_step_response(ax, amplitude_rad, duration_s, control_period_s)
        f = fit_first_order_delay(t, u, y, fit_offset=False)
        taus.append(round(f.tau_s, 4))
        delays.append(round(f.delay_s, 4))
    rate_tau = tuple(round(1.0 / ax.rate_p_1_s, 4) if ax.rate_p_1_s > 0 else 0.0 for ax in (roll, pitch, yaw))
    return InnerLoopConfig(enabled=True, source=source, tau_s=tuple(taus), delay_s=tuple(delays),
                           rate_tau_s=rate_tau, thrust_tau_s=thrust_tau_s, thrust_delay_s=0.0,
                           tilt_max_rad=tilt_max_rad)


def sim_cascades(params: Mapping[str, float], *, motor_tau_s: float, d_cutoff_hz: float = 30.0,
                 rate_max_rad_s: Sequence[float] = (3.84, 3.84, 3.49),
                 rate_i_limit_rad_s2: Sequence[float] = (30.0, 30.0, 15.0),
                 damping_1_s: Sequence[float] = (0.0, 0.0, 0.0)) -> tuple[AxisCascade, ...]:
    """The bundled sim's cascade from its parameters (MC_ROLL_P … MC_YAWRATE_D, SI units: rate gains
    in angular acceleration per rad/s, J-independent) and its airframe's motor lag."""
    out = []
    for i, (a, r) in enumerate((("ROLL", "ROLL"), ("PITCH", "PITCH"), ("YAW", "YAW"))):
        out.append(AxisCascade(params[f"MC_{a}_P"], params[f"MC_{r}RATE_P"], params[f"MC_{r}RATE_I"],
                               params[f"MC_{r}RATE_D"], rate_i_limit_rad_s2[i], d_cutoff_hz, 0.0, motor_tau_s,
                               damping_1_s[i], rate_max_rad_s[i], 1000.0))
    return tuple(out)


@dataclass(frozen=True)
class QuadAirframe:
    """A quad-X airframe as PX4's control allocation and a rotor-level simulator see it."""

    mass_kg: float
    inertia_kg_m2: tuple[float, float, float]
    rotor_thrust_max_n: float            # per rotor, at full command
    arm_roll_m: float                    # |y| of each rotor (roll moment arm)
    arm_pitch_m: float                   # |x| of each rotor
    rotor_torque_max_nm: float           # reaction torque per rotor at full command
    motor_tau_s: float
    rot_damping_nm_s: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def px4_authority_rad_s2(self) -> tuple[float, float, float]:
        """Angular acceleration per unit of PX4's normalised torque command. PX4's allocator
        (ControlAllocationPseudoInverse, normalize_rpy) scales the roll/pitch columns of the
        pseudo-inverse to a norm² of n/2 (n = 4 rotors: ±1/√2 per rotor) and the yaw column to a
        maximum of 1: a roll command u moves each rotor by ±u/√2 of full thrust."""
        k = 1.0 / math.sqrt(2.0)
        jx, jy, jz = self.inertia_kg_m2
        return (4.0 * k * self.rotor_thrust_max_n * self.arm_roll_m / jx,
                4.0 * k * self.rotor_thrust_max_n * self.arm_pitch_m / jy,
                4.0 * self.rotor_torque_max_nm / jz)


def px4_sih_airframe(params: Mapping[str, float]) -> QuadAirframe:
    """PX4 SIH's quadrotor from its parameters: M_roll = SIH_L_ROLL·SIH_T_MAX·(−u0 + u1 + u2 − u3),
    yaw SIH_Q_MAX per rotor, thrust SIH_T_MAX per rotor, motor lag SIH_T_TAU, damping SIH_KDW."""
    kdw = params.get("SIH_KDW", 0.0)
    return QuadAirframe(params["SIH_MASS"], (params["SIH_IXX"], params["SIH_IYY"], params["SIH_IZZ"]),
                        params["SIH_T_MAX"], params["SIH_L_ROLL"], params["SIH_L_PITCH"], params["SIH_Q_MAX"],
                        params["SIH_T_TAU"], (kdw, kdw, kdw))


def px4_cascades(params: Mapping[str, float], airframe: QuadAirframe) -> tuple[AxisCascade, ...]:
    """PX4's cascade in SI: attitude P (MC_ROLL_P, 1/s) as is; the rate PID's normalised gains
    (MC_ROLLRATE_P/I/D × MC_ROLLRATE_K, torque command per rad/s) times the airframe's authority
    (rad/s² per unit command); the D term on the gyro derivative low-passed at IMU_DGYRO_CUTOFF,
    the gyro itself at IMU_GYRO_CUTOFF; integrator limit MC_RR_INT_LIM; rate limits MC_*RATE_MAX."""
    auth = airframe.px4_authority_rad_s2()
    out = []
    names = (("ROLL", "ROLLRATE", "MC_RR_INT_LIM"), ("PITCH", "PITCHRATE", "MC_PR_INT_LIM"),
             ("YAW", "YAWRATE", "MC_YR_INT_LIM"))
    for i, (a, r, lim) in enumerate(names):
        k = params.get(f"MC_{r}_K", 1.0) * auth[i]
        damp = airframe.rot_damping_nm_s[i] / airframe.inertia_kg_m2[i]
        out.append(AxisCascade(params[f"MC_{a}_P"], k * params[f"MC_{r}_P"], k * params[f"MC_{r}_I"],
                               k * params.get(f"MC_{r}_D", 0.0), k * params.get(lim, 0.3),
                               params.get("IMU_DGYRO_CUTOFF", 20.0), params.get("IMU_GYRO_CUTOFF", 0.0),
                               airframe.motor_tau_s, damp, math.radians(params.get(f"MC_{r}_MAX", 220.0)), 1000.0))
    return tuple(out)


def ardupilot_model(params: Mapping[str, float], *, delay_s: float = 0.04, thrust_tau_s: float = 0.05,
                    source: str = "") -> InnerLoopConfig:
    """ArduPilot Copter, approximately: with ATC_RATE_FF_ENAB (default on) an attitude target is
    shaped by a first order of time constant ATC_INPUT_TC (AC_AttitudeControl input shaping) and
    the angle P loop corrects what is left, so τ ≈ ATC_INPUT_TC; without feed-forward τ ≈ 1/ATC_ANG_*_P.
    The delay (rate loop, motors) cannot be had from the parameters alone (the rate gains are
    normalised against an airframe the parameters do not describe): ``delay_s`` is a placeholder
    until ``fc-companion identify`` measures it. Tilt limit: ANGLE_MAX (centidegrees)."""
    ff = params.get("ATC_RATE_FF_ENAB", 1.0) >= 0.5
    tc = params.get("ATC_INPUT_TC", 0.15)
    taus = tuple(tc if ff else 1.0 / params.get(f"ATC_ANG_{a}_P", 4.5) for a in ("RLL", "PIT", "YAW"))
    angle_max = params.get("ANGLE_MAX", params.get("ATC_ANGLE_MAX", 3000.0))
    return InnerLoopConfig(enabled=True, source=source or "ArduPilot parameters (approximate)", tau_s=taus,
                           delay_s=(delay_s,) * 3, thrust_tau_s=thrust_tau_s,
                           tilt_max_rad=math.radians(angle_max / 100.0))


# ====================================================================== the design rule
class Lag(NamedTuple):
    tilt_s: float          # T_eff of the tilt path (x, y channels)
    thrust_s: float        # T_eff of the thrust path (z channel)


def _filter_omega(model: InnerLoopConfig, omega: float, zeta: float, control_period_s: float) -> float:
    """Command filter frequency: its delay 2ζ/ω_f at most a tenth of the inner loop's τ + d, where the
    control rate allows it (ω_f ≤ 1/T); never below the configured ω."""
    lag = max(model.tau_s[0], model.tau_s[1]) + max(model.delay_s[0], model.delay_s[1])
    return max(omega, min(20.0 * zeta / lag, 1.0 / control_period_s))


def effective_lag(model: InnerLoopConfig, cfg: ControllerConfig, control_period_s: float,
                  extra_delay_s: float = 0.0) -> Lag:
    """T_eff of the tilt and thrust paths (module docstring, step 1), with the command filter the
    design chooses (step 6)."""
    cf = cfg.command_filter
    omega_f = _filter_omega(model, cf.omega_rad_s, cf.zeta, control_period_s)
    tilt = (max(model.tau_s[0], model.tau_s[1]) + max(model.delay_s[0], model.delay_s[1])
            + 0.5 * control_period_s + 2.0 * cf.zeta / omega_f + extra_delay_s)
    thrust = model.thrust_tau_s + model.thrust_delay_s + 0.5 * control_period_s + extra_delay_s
    return Lag(tilt, thrust)


def _with_channel(cfg: ControllerConfig, i: int, lam: float, ki: float, beta: float, kmax: float) -> ControllerConfig:
    """``cfg`` with channel i's λ, k_I, β and k_max replaced."""
    def put(ch: Channels, v: float) -> Channels:
        vals = list(ch.as_tuple())
        vals[i] = v
        return Channels.of(*vals)
    sl, mpc = cfg.sliding, cfg.mpc
    return dataclasses.replace(cfg, sliding=dataclasses.replace(sl, lam=put(sl.lam, lam), k_i=put(sl.k_i, ki),
                                                                beta=put(sl.beta, beta)),
                               mpc=dataclasses.replace(mpc, k_max=put(mpc.k_max, kmax)))


def design_outer_loop(model: InnerLoopConfig, base: ControllerConfig, *, output_mode: str = "attitude",
                      control_period_s: float = 0.01, extra_delay_s: float | None = None) -> ControllerConfig:
    """The outer-loop settings for the inner loop ``model`` (module docstring, rule ``separation``),
    starting from ``base`` (whose ``design`` section gives N, N_s and the tilt cap). Pure; returns a
    new ControllerConfig. ``torque`` mode: ``base`` unchanged (no inner loop)."""
    if output_mode not in ("attitude", "rates", "torque"):
        raise ValueError(f"unknown output mode {output_mode!r}")
    if output_mode == "torque" or not model.enabled:
        return base
    d = base.design
    extra = d.extra_delay_s if extra_delay_s is None else extra_delay_s
    g, m = base.gravity_m_s2, base.mass_kg
    lim = base.limits
    tilt = min(lim.tilt_max_rad, d.tilt_max_rad)
    if model.tilt_max_rad > 0.0:
        tilt = min(tilt, model.tilt_max_rad)
    lag = effective_lag(model, base, control_period_s, extra)
    wc_xy = 1.0 / (d.separation * lag.tilt_s)
    wc_z = 1.0 / (d.separation * lag.thrust_s)
    sl, mpc = base.sliding, base.mpc
    lam, ki, beta, kmax = list(sl.lam.as_tuple()), list(sl.k_i.as_tuple()), list(sl.beta.as_tuple()), \
        list(mpc.k_max.as_tuple())
    kmin = mpc.k_min()
    caps = (g * math.tan(tilt), g * math.tan(tilt), lim.thrust_max_n / m - g)
    cf = base.command_filter
    omega_f = _filter_omega(model, cf.omega_rad_s, cf.zeta, control_period_s)
    trial_base = dataclasses.replace(base, command_filter=dataclasses.replace(cf, omega_rad_s=omega_f))
    for i, wc in ((0, wc_xy), (2, wc_z)):
        kmax[i] = max(kmin[i], min(kmax[i], caps[i]))
        lam0, ki0, beta0 = lam[i], ki[i], beta[i]
        w_s = wc / d.slope_separation
        a_max = min(1.0, w_s / lam0 if lam0 > 0 else 1.0, w_s / math.sqrt(ki0) if ki0 > 0 else 1.0)

        def trial(a, i=i, wc=wc, lam0=lam0, ki0=ki0, beta0=beta0):
            la, kia = lam0 * a, ki0 * a * a
            be = max(beta0, kmax[i] / (wc - la))
            return la, kia, be

        def pm(a, i=i):
            la, kia, be = trial(a)
            c = _with_channel(trial_base, i, la, kia, be, kmax[i])
            return loop_margins(c, model, "xyz"[i], control_period_s, extra).phase_margin_deg

        a = a_max
        if pm(a) < d.phase_margin_deg:
            lo_a, hi_a = 0.0, a_max          # PM falls as the surface gets faster: bisect
            for _ in range(25):
                mid = 0.5 * (lo_a + hi_a)
                if pm(mid) >= d.phase_margin_deg:
                    lo_a = mid
                else:
                    hi_a = mid
            a = max(lo_a, 0.02 * a_max)
        lam[i], ki[i], beta[i] = trial(a)
        if i == 0:
            lam[1], ki[1], beta[1], kmax[1] = lam[0], ki[0], beta[0], max(kmin[1], min(mpc.k_max.y, caps[1]))
    # MPC: a sample no shorter than the lag (the model assumes a gain acts within one sample)
    periods = max(1, math.ceil(lag.tilt_s / control_period_s - 1e-9))
    ts = max(mpc.sample_time_s, periods * control_period_s)
    horizon_s = mpc.horizon * mpc.sample_time_s
    n_p = max(mpc.control_horizon, int(round(horizon_s / ts)))
    slew = min(base.command_filter.slew_rad_s, tilt / lag.tilt_s) if base.command_filter.slew_rad_s > 0 else \
        tilt / lag.tilt_s
    new = dataclasses.replace(
        base,
        sliding=dataclasses.replace(sl, lam=Channels.of(*lam[:3], *sl.lam.as_tuple()[3:]),
                                    k_i=Channels.of(*ki[:3], *sl.k_i.as_tuple()[3:]),
                                    beta=Channels.of(*beta[:3], *sl.beta.as_tuple()[3:])),
        mpc=dataclasses.replace(mpc, k_max=Channels.of(*kmax[:3], *mpc.k_max.as_tuple()[3:]),
                                sample_time_s=ts, horizon=n_p),
        limits=dataclasses.replace(lim, tilt_max_rad=tilt),
        command_filter=dataclasses.replace(cf, slew_rad_s=slew, omega_rad_s=omega_f),
        design=dataclasses.replace(d, applied_for=output_mode, extra_delay_s=extra))
    if output_mode == "rates" and all(t > 0.0 for t in model.rate_tau_s):
        new = dataclasses.replace(new, rate_loop_bandwidth_rad_s=tuple(1.0 / t for t in model.rate_tau_s))
    return new


def apply_design(cfg: ControllerConfig, output_mode: str, control_period_s: float,
                 extra_delay_s: float | None = None) -> ControllerConfig:
    """What the daemon calls once at start: ``cfg`` with ``design_outer_loop`` applied when
    ``cfg.design.rule`` is not ``none`` and ``cfg.inner_loop`` is enabled; ``cfg`` itself otherwise."""
    if cfg.design.rule == "none" or not cfg.inner_loop.enabled:
        return cfg
    return design_outer_loop(cfg.inner_loop, cfg, output_mode=output_mode, control_period_s=control_period_s,
                             extra_delay_s=extra_delay_s)


# ====================================================================== margins (analysis, tests)
class Margins(NamedTuple):
    crossover_rad_s: float
    phase_margin_deg: float
    delay_margin_s: float


def _loop(w: float, lam: float, ki: float, kk: float, tau: float, delay: float, cf_w: float, cf_z: float) -> complex:
    s = 1j * w
    c = ((lam + kk) * s * s + (ki + lam * kk) * s + kk * ki) / s ** 3
    g = cmath.exp(-s * delay) / (tau * s + 1.0)
    if cf_w > 0.0:
        g *= cf_w * cf_w / (s * s + 2.0 * cf_z * cf_w * s + cf_w * cf_w)
    return c * g


def loop_margins(cfg: ControllerConfig, model: InnerLoopConfig, channel: str = "x", control_period_s: float = 0.01,
                 extra_delay_s: float = 0.0) -> Margins:
    """Crossover, phase margin and delay margin of one translational channel, the law linear inside
    its boundary layer at the largest gain (k_max/β), on ẍ = a with the acceleration delivered
    through the inner loop (x, y: the tilt path with the command filter; z: the thrust path) and
    the hold of our own command (T/2 of delay)."""
    i = {"x": 0, "y": 1, "z": 2}[channel]
    lam, ki = cfg.sliding.lam.as_tuple()[i], cfg.sliding.k_i.as_tuple()[i]
    kk = cfg.mpc.k_max.as_tuple()[i] / cfg.sliding.beta.as_tuple()[i]
    if i < 2:
        tau = max(model.tau_s[0], model.tau_s[1]) if model.enabled else 0.0
        delay = (max(model.delay_s[0], model.delay_s[1]) if model.enabled else 0.0)
        cf_w, cf_z = cfg.command_filter.omega_rad_s, cfg.command_filter.zeta
    else:
        tau = model.thrust_tau_s if model.enabled else 0.0
        delay = model.thrust_delay_s if model.enabled else 0.0
        cf_w, cf_z = 0.0, 1.0
    delay += 0.5 * control_period_s + extra_delay_s
    # |L| decreases through 1 once: bisect on log ω
    lo, hi = 1e-3, 1e4
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        if abs(_loop(mid, lam, ki, kk, tau, delay, cf_w, cf_z)) > 1.0:
            lo = mid
        else:
            hi = mid
    wc = math.sqrt(lo * hi)
    # the phase, tracked continuously from low frequency where it is −270° (three integrators: the
    # plant's two and the surface's ∫e) or −180° without the integral term
    ws = [wc * (10.0 ** (-4 + 4 * j / 1200)) for j in range(1201)]
    prev = cmath.phase(_loop(ws[0], lam, ki, kk, tau, delay, cf_w, cf_z))
    start = -1.5 * math.pi if ki > 0.0 else -math.pi
    acc = prev - 2.0 * math.pi * round((prev - start) / (2.0 * math.pi))
    for w in ws[1:]:
        p = cmath.phase(_loop(w, lam, ki, kk, tau, delay, cf_w, cf_z))
        dp = p - prev
        dp -= 2.0 * math.pi * round(dp / (2.0 * math.pi))
        acc += dp
        prev = p
    pm = math.degrees(acc) + 180.0
    return Margins(wc, pm, math.radians(pm) / wc if pm > 0 else 0.0)
