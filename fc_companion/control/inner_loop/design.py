"""The outer-loop design rule (``controller.design``, rule ``separation``): surfaces, layers, gain
bounds, tilt limit, command filter and MPC sample time chosen from the inner loop's model so that
every channel keeps its margins on the autopilot's loop (the overview is the package's docstring).
Pure: configurations in, configurations out."""
from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple, Sequence

from ...config import Channels, ControllerConfig, FuzzyConfig, InnerLoopConfig, Se3Config
from .margins import (Margins, Path, _filter_omega, _margins_vec, _predicted, channel_path, effective_lag, loop_margins,
                      pd_margins_vec)

__all__ = ["ChannelDesign", "design_channel", "design_outer_loop", "rate_path_delay_s", "apply_design",
           "design_torque_layers", "design_se3", "Se3Design"]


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


class ChannelDesign(NamedTuple):
    lam: float
    k_i: float
    gain: float            # K = k_max/β, the law's gain on s inside the layer
    margins: "Margins"
    feasible: bool         # False: no surface met the bounds; the slowest one tried is returned


def design_channel(path: Path, lam0: float, ki0: float, *, max_sensitivity: float, phase_margin_deg: float,
                   crossover_max_rad_s: float, gain_max: float, slope_max_rad_s: float) -> ChannelDesign:
    """The rule's search for one channel (module docstring, step 2): surfaces λ = a·λ₀, k_I = a²·k_I₀
    (the paper's surface shape), and for each the largest layer gain K ≤ gain_max with the loop
    within the bounds (M_s ≤ max_sensitivity, PM ≥ phase_margin_deg, crossover ≤
    crossover_max_rad_s); the pair with the largest integral gain K·k_I wins (Åström and
    Hägglund's MIGO: the best rejection of a load disturbance — wind, drag, a thrust-vector bias — at
    a given robustness). Pure numpy."""
    import numpy as np
    ws = np.geomspace(1e-2, 1e3, 400)

    def ok(a: float, kk: float):
        m = _margins_vec(ws, a * lam0, a * a * ki0, kk, path)
        good = (m.max_sensitivity <= max_sensitivity and m.phase_margin_deg >= phase_margin_deg
                and m.crossover_rad_s <= crossover_max_rad_s)
        return good, m

    def best_gain(a: float):
        good, m = ok(a, 1e-6)
        if not good:
            return None
        lo, hi = 1e-6, gain_max
        g_hi, m_hi = ok(a, hi)
        if g_hi:
            return hi, m_hi
        m_lo = m
        for _ in range(22):
            mid = 0.5 * (lo + hi)
            g, mm = ok(a, mid)
            if g:
                lo, m_lo = mid, mm
            else:
                hi = mid
        return lo, m_lo

    if lam0 <= 0.0 or ki0 <= 0.0:
        raise ValueError("the design needs a surface with λ > 0 and k_I > 0 to scale")
    a_max = min(slope_max_rad_s / lam0, slope_max_rad_s / math.sqrt(ki0))
    best = None
    grid = [a_max * float(f) for f in np.geomspace(0.01, 1.0, 25)]
    for a in grid:
        r = best_gain(a)
        if r is not None and (best is None or r[0] * a * a > best[0]):
            best = (r[0] * a * a, a, r[0], r[1])
    if best is None:
        a = grid[0]
        kk = 1e-3
        return ChannelDesign(a * lam0, a * a * ki0, kk, _margins_vec(ws, a * lam0, a * a * ki0, kk, path), False)
    # refine a around the best grid point (golden section on the integral gain)
    i = grid.index(best[1])
    lo_a, hi_a = grid[max(0, i - 1)], grid[min(len(grid) - 1, i + 1)]
    gr = (math.sqrt(5.0) - 1.0) / 2.0

    def score(a):
        r = best_gain(a)
        return (-1.0, None) if r is None else (r[0] * a * a, r)
    for _ in range(14):
        a1, a2 = hi_a - gr * (hi_a - lo_a), lo_a + gr * (hi_a - lo_a)
        s1, s2 = score(a1)[0], score(a2)[0]
        if s1 >= s2:
            hi_a = a2
        else:
            lo_a = a1
    a = 0.5 * (lo_a + hi_a)
    s, r = score(a)
    if r is not None and s > best[0]:
        best = (s, a, r[0], r[1])
    _, a, kk, m = best
    return ChannelDesign(float(a * lam0), float(a * a * ki0), float(kk), m, True)


def design_outer_loop(model: InnerLoopConfig, base: ControllerConfig, *, output_mode: str = "attitude",
                      control_period_s: float = 0.01, extra_delay_s: float | None = None) -> ControllerConfig:
    """The outer-loop settings for the inner loop ``model`` (module docstring, rule ``separation``),
    starting from ``base`` (whose ``design`` section gives the bounds). Pure; returns a new
    ControllerConfig. ``torque`` mode: ``base`` unchanged (no inner loop)."""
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
    pred = _predicted(base, output_mode)
    cf = base.command_filter
    omega_f = _filter_omega(model, cf.omega_rad_s, cf.zeta, control_period_s)
    trial = dataclasses.replace(base, command_filter=dataclasses.replace(cf, omega_rad_s=omega_f))
    sl, mpc = base.sliding, base.mpc
    lam, ki, beta, kmax = list(sl.lam.as_tuple()), list(sl.k_i.as_tuple()), list(sl.beta.as_tuple()), \
        list(mpc.k_max.as_tuple())
    kmin = mpc.k_min()
    caps = (g * math.tan(tilt), g * math.tan(tilt), lim.thrust_max_n / m - g)
    rates = output_mode == "rates" and all(t > 0.0 for t in model.rate_tau_s)
    fuzzy = base.fuzzy
    if rates:
        # rates mode: the attitude loop is our roll/pitch laws over the rate loop, designed for it
        fuzzy = _design_rates_rotation(model, base, control_period_s, extra, lam, ki)
    for i in (0, 2):
        path = channel_path(model, trial, i, control_period_s, extra, predicted=pred)
        kmax[i] = max(kmin[i], min(kmax[i], caps[i]))
        # bandwidth separation from the inner loop, and a tenth of the sampling frequency (the
        # model's T/2 stands for the hold only well below it)
        wc_max = min(1.0 / (d.separation * path.lag_s()), 2.0 * math.pi / (10.0 * control_period_s))
        cd = design_channel(path, lam[i], ki[i], max_sensitivity=d.max_sensitivity,
                            phase_margin_deg=d.phase_margin_deg, crossover_max_rad_s=wc_max,
                            gain_max=kmax[i] / beta[i], slope_max_rad_s=wc_max / d.slope_separation)
        lam[i], ki[i], beta[i] = cd.lam, cd.k_i, max(beta[i], kmax[i] / cd.gain)
        if i == 0:
            lam[1], ki[1], beta[1], kmax[1] = lam[0], ki[0], beta[0], max(kmin[1], min(mpc.k_max.y, caps[1]))
    # MPC: a sample no shorter than the lag (the model assumes a gain acts within one sample)
    lag = effective_lag(model, base, control_period_s, extra, output_mode)
    periods = max(1, math.ceil(lag.tilt_s / control_period_s - 1e-9))
    ts = max(mpc.sample_time_s, periods * control_period_s)
    horizon_s = mpc.horizon * mpc.sample_time_s
    n_p = max(mpc.control_horizon, int(round(horizon_s / ts)))
    # the integral's clamp (an anti-windup backstop the paper does not have: eq. 17–18's ∫e unbounded)
    # never below what the vehicle's authority needs: the integral term alone (K·k_I·∫e inside the
    # layer, eq. 23) able to command 1.25 × the channel's cap (g·tan(tilt), U_max/m − g). A slow
    # design has a small K·k_I: with the configured 2 m·s the clamp held the wind's drag off (on the
    # ArduPilot personality with ATC_INPUT_TC 0.3 in 5 m/s wind: a steady 0.29 m offset in hover)
    ilim = list(sl.integral_limit.as_tuple())
    for i in (0, 1, 2):
        kk = kmax[i] / beta[i] * ki[i]
        if kk > 0.0:
            ilim[i] = max(ilim[i], 1.25 * caps[i] / kk)
    # (rotational entries 3–5: as configured unless rates mode scaled roll/pitch above)
    new = dataclasses.replace(
        base,
        sliding=dataclasses.replace(sl, lam=Channels.of(*lam), k_i=Channels.of(*ki), beta=Channels.of(*beta),
                                    integral_limit=Channels.of(*ilim)),
        mpc=dataclasses.replace(mpc, k_max=Channels.of(*kmax), sample_time_s=ts, horizon=n_p),
        limits=dataclasses.replace(lim, tilt_max_rad=tilt),
        command_filter=dataclasses.replace(cf, omega_rad_s=omega_f),
        fuzzy=fuzzy,
        design=dataclasses.replace(d, applied_for=output_mode, extra_delay_s=extra))
    if rates:
        new = dataclasses.replace(new, rate_loop_bandwidth_rad_s=tuple(1.0 / t for t in model.rate_tau_s))
    # the geometric controller's outer loop by the same rule (its own section; the sliding channels
    # above are MPFISMC-BL's): its position gains within the same bounds on the same loop model
    se3 = design_se3(model, dataclasses.replace(base, limits=new.limits), control_period_s, extra, predicted=pred)
    return dataclasses.replace(new, se3=se3.gains)


class Se3Design(NamedTuple):
    gains: Se3Config
    scale: tuple[float, float]            # a of the x/y and of the z channel
    margins: tuple[Margins, Margins]
    feasible: bool


def design_se3(model: InnerLoopConfig, cfg: ControllerConfig, control_period_s: float, extra_delay_s: float, *,
               predicted: bool) -> Se3Design:
    """The geometric controller (control/se3_geometric.py) on an autopilot's inner loop: the rule that
    designs MPFISMC-BL's outer loop (``design_outer_loop``, module docstring) applied to its
    translational law a = ẍ_d − k_vel·ė − k_pos·e, a PD whose loop on the model is
    L = (k_vel·s + k_pos)/s²·e^{−sD}/(τs + 1) (no command filter: its attitude setpoint goes to the
    autopilot as it is). Its gains keep their shape — k_vel × a, k_pos × a² (the damping of the
    configured gains, as the rule keeps the surfaces' shape) — and a is the largest (the stiffest
    position loop: without an integral the largest k_pos is the best load rejection, MIGO's criterion
    for a PD) with M_s ≤ max_sensitivity, PM ≥ phase_margin_deg, crossover ≤ 1/(N·T_eff) and ≤ a tenth
    of the sampling frequency, per path (x and y: the tilt path; z: the thrust path). The tilt limit is
    the design's (``design_outer_loop``: ≤ 0.5 rad and ≤ the autopilot's own); the attitude gains stay
    (the autopilot flies the attitude)."""
    import numpy as np
    d = cfg.design
    g = cfg.se3
    kp, kv = list(g.k_pos_1_s2), list(g.k_vel_1_s)
    ws = np.geomspace(1e-2, 1e3, 400)
    scales, margins, feasible = [], [], True
    for i in (0, 2):
        path = channel_path(model, cfg, i, control_period_s, extra_delay_s, predicted=predicted, filter_omega_rad_s=0.0)
        wc_max = min(1.0 / (d.separation * path.lag_s()), 2.0 * math.pi / (10.0 * control_period_s))

        def ok(a: float, i=i, path=path, wc_max=wc_max):
            m = pd_margins_vec(ws, a * a * kp[i], a * kv[i], path)
            return (m.max_sensitivity <= d.max_sensitivity and m.phase_margin_deg >= d.phase_margin_deg
                    and m.crossover_rad_s <= wc_max), m
        grid = [float(a) for a in np.geomspace(1e-3, 1e2, 61)]
        good = [a for a in grid if ok(a)[0]]
        if not good:
            a, feasible = grid[0], False
        else:
            lo = good[-1]
            j = grid.index(lo)
            hi = grid[j + 1] if j + 1 < len(grid) else lo
            for _ in range(30):
                mid = math.sqrt(lo * hi)
                if ok(mid)[0]:
                    lo = mid
                else:
                    hi = mid
            a = lo
        scales.append(a)
        margins.append(ok(a)[1])
        idx = (0, 1) if i == 0 else (2,)
        for k in idx:
            kp[k] *= a * a
            kv[k] *= a
    gains = dataclasses.replace(g, k_pos_1_s2=tuple(kp), k_vel_1_s=tuple(kv))
    return Se3Design(gains, (scales[0], scales[1]), (margins[0], margins[1]), feasible)


def rate_path_delay_s(model: InnerLoopConfig, axes: Sequence[int], extra_delay_s: float, control_period_s: float) -> float:
    """The delay of the rate-level loop (rates mode) over ``axes``: what of the attitude loop's
    identified delay its rate loop's lag does not explain (the autopilot's pipeline: estimator,
    scheduling, output), the link's delay and the hold's T/2."""
    pipeline = max(max(0.0, model.delay_s[i] - model.rate_tau_s[i]) for i in axes)
    return pipeline + extra_delay_s + 0.5 * control_period_s


def _design_rates_rotation(model: InnerLoopConfig, base: ControllerConfig, control_period_s: float, extra: float,
                           lam: list, ki: list) -> FuzzyConfig:
    """Rates mode: the attitude loop is ours — the paper's roll and pitch laws (eq. 26–27) through the
    rate-level form over the autopilot's rate loop. With the paper's λ = 1–3, k_I = 1 the law's own
    (equivalent-control) part −λė − k_I·e decays an attitude error in about a second, and the
    switching part k·sat(s/β) adds stiffness only while the MPC keeps k high: on PX4 SIH it chose
    k ≈ 1.4 of 10 and the roll lagged its command by 0.4 rad at the square's corners (the rate-mode
    missions flaky, 2 of 6 suite runs). The surfaces are scaled as the translational ones are — the
    paper's shape, λ = a·λ₀ and k_I = a²·k_I₀, the fuzzy slopes λ_φ, λ_θ scaled by the same a — with
    the largest a ≥ 1 (never slower than the paper) for which the loop on the rate-level model
    (``Path.rate_omega_rad_s``) meets the design's bounds (M_s, PM, crossover ≤ ω_r/N and ≤ a tenth
    of the sampling frequency) at the configured layer K = k_max/β, at both fuzzy slopes. Yaw is left
    as configured. Updates lam, ki (indices 3, 4) in place; returns the fuzzy configuration with its
    output scaled."""
    import numpy as np
    d = base.design
    fz = base.fuzzy
    sl, mpc = base.sliding, base.mpc
    w_r = 1.0 / max(model.rate_tau_s[0], model.rate_tau_s[1])
    path = Path(0.0, rate_path_delay_s(model, (0, 1), extra, control_period_s), 0.0, 1.0, w_r)
    wc_max = min(w_r / d.separation, 2.0 * math.pi / (10.0 * control_period_s))
    kk = min(mpc.k_max.as_tuple()[3] / sl.beta.as_tuple()[3], mpc.k_max.as_tuple()[4] / sl.beta.as_tuple()[4])
    slopes = (fz.lambda_small * fz.output_scale, fz.lambda_large * fz.output_scale) if fz.enabled else (lam[3],)
    ki0 = max(ki[3], ki[4])
    ws = np.geomspace(1e-2, 1e3, 400)

    def ok(a: float) -> bool:
        for l0 in slopes:
            m = _margins_vec(ws, a * l0, a * a * ki0, kk, path)
            if not (m.max_sensitivity <= d.max_sensitivity and m.phase_margin_deg >= d.phase_margin_deg
                    and m.crossover_rad_s <= wc_max):
                return False
        return a * max(slopes) <= wc_max / d.slope_separation or a == 1.0

    a = 1.0
    if ok(1.0):
        hi = 2.0
        while ok(hi) and hi < 64.0:
            a, hi = hi, 2.0 * hi
        for _ in range(20):
            mid = 0.5 * (a + hi)
            a, hi = (mid, hi) if ok(mid) else (a, mid)
    for j in (3, 4):
        lam[j] = lam[j] * a
        ki[j] = ki[j] * a * a
    return dataclasses.replace(fz, output_scale=fz.output_scale * a)


def apply_design(cfg: ControllerConfig, output_mode: str, control_period_s: float,
                 extra_delay_s: float | None = None) -> ControllerConfig:
    """What the daemon calls once at start: ``cfg`` with ``design_outer_loop`` applied when
    ``cfg.design.rule`` is not ``none`` and ``cfg.inner_loop`` is enabled; in torque mode with
    ``design.predict`` (whatever the rule) ``cfg`` marked for torque-mode prediction over the link's
    delay (``applied_for`` torque: no inner loop, nothing designed); ``cfg`` itself otherwise."""
    if output_mode == "torque" and cfg.design.predict:
        extra = cfg.design.extra_delay_s if extra_delay_s is None else extra_delay_s
        out = dataclasses.replace(cfg, design=dataclasses.replace(cfg.design, applied_for="torque", extra_delay_s=extra))
        return out if cfg.design.rule == "none" else design_torque_layers(out, control_period_s, extra)
    if cfg.design.rule == "none" or not cfg.inner_loop.enabled:
        return cfg
    return design_outer_loop(cfg.inner_loop, cfg, output_mode=output_mode, control_period_s=control_period_s,
                             extra_delay_s=extra_delay_s)


def design_torque_layers(cfg: ControllerConfig, control_period_s: float, extra_delay_s: float) -> ControllerConfig:
    """Torque mode flown on the predicted state over a link (``design.predict``; the paper's full law,
    no inner loop): the same bounds as the attitude-mode rule on what the predictor leaves in the
    loop, D = torque_prediction_error·(link delay) + link_jitter_s + T/2 (the predictor integrates the
    commanded torques through the controller's own rigid body: its error is not a fraction of the
    delay as the inner-loop model's is; torque_prediction_error defaults to 0) — the paper's surfaces, gains and
    slopes kept, only the boundary layers widened (β = k_max/K, K the largest layer gain within
    M_s, PM and 2π/(10T)): the rotational channels on the rigid body 1/s² (φ and θ at the fuzzy
    rule's steepest slope λ_L), the translational ones on the rotational loop as a first order of
    1/(its crossover). A jittery link reorders the setpoints (the autopilot flies whichever arrived
    last): a law switching inside that window turns the reordering into actuator noise, a law
    linear there does not. Returns ``cfg`` with the layers widened (never narrowed)."""
    import numpy as np
    d = cfg.design
    D = d.torque_prediction_error * extra_delay_s + d.link_jitter_s + 0.5 * control_period_s
    ws = np.geomspace(1e-2, 1e3, 400)
    wmax = 2.0 * math.pi / (10.0 * control_period_s)

    def largest_gain(lam: float, ki: float, path: Path, cap: float) -> tuple[float, Margins]:
        def ok(kk):
            m = _margins_vec(ws, lam, ki, kk, path)
            return (m.max_sensitivity <= d.max_sensitivity and m.phase_margin_deg >= d.phase_margin_deg
                    and m.crossover_rad_s <= wmax), m
        good, m = ok(cap)
        if good:
            return cap, m
        lo, m_lo = 1e-6, ok(1e-6)[1]
        hi = cap
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            g, mm = ok(mid)
            if g:
                lo, m_lo = mid, mm
            else:
                hi = mid
        return lo, m_lo
    sl, mpc = cfg.sliding, cfg.mpc
    lam, ki, beta, kmax = list(sl.lam.as_tuple()), list(sl.k_i.as_tuple()), list(sl.beta.as_tuple()), mpc.k_max.as_tuple()
    lam_l = cfg.fuzzy.lambda_large * cfg.fuzzy.output_scale
    lam_rot = [lam_l if cfg.fuzzy.enabled else lam[3], lam_l if cfg.fuzzy.enabled
               else lam[4], lam[5]]
    rot_wc = []
    for j, i in enumerate((3, 4, 5)):
        kk, m = largest_gain(lam_rot[j], ki[i], Path(0.0, D, 0.0, 1.0), kmax[i] / beta[i])
        beta[i] = max(beta[i], kmax[i] / kk)
        rot_wc.append(m.crossover_rad_s)
    tau_rot = 1.0 / min(rot_wc[0], rot_wc[1])
    for i in (0, 1, 2):
        path = Path(tau_rot if i < 2 else (cfg.inner_loop.thrust_tau_s if cfg.inner_loop.enabled else 0.0), D, 0.0, 1.0)
        kk, _ = largest_gain(lam[i], ki[i], path, kmax[i] / beta[i])
        beta[i] = max(beta[i], kmax[i] / kk)
    return dataclasses.replace(cfg, sliding=dataclasses.replace(sl, beta=Channels.of(*beta)))


# the controllers whose outer-loop gains the rule chooses: the sliding channels (MPFISMC-BL, the
# fixed-gain ISMC-BL, the improved variant) and the geometric controller's PD (design_se3)
SLIDING_KINDS = ("mpfismc_bl", "ismc_bl", "mpfismc_bl_plus", "excitation")
SE3_KINDS = ("se3_geometric",)


def design_check(designed: ControllerConfig, model: InnerLoopConfig, output_mode: str, control_period_s: float,
                 extra_delay_s: float) -> tuple[bool, list[str], str]:
    """The design ``designed`` (``apply_design``'s result) on the inner loop ``model``, checked
    against its own bounds: per translational channel (x and y: the tilt path; z: the thrust path)
    the crossover, phase margin and M_s of the loop the controller flown (``designed.kind``) closes,
    each within ``design.max_sensitivity`` and ``design.phase_margin_deg`` (a 1 % tolerance on the
    frequency grid) and its crossover finite and at least ``design.min_crossover_rad_s``.
    Returns (ok, the lines to log, why not). Pure."""
    import numpy as np
    d = designed.design
    kind = designed.kind
    lines, bad = [], []
    pred = _predicted(designed, output_mode)
    ws = np.geomspace(1e-3, 1e4, 4000)
    lag = effective_lag(model, designed, control_period_s, extra_delay_s, output_mode)
    lines.append(f"loop seen by the outer loop: T_eff tilt {lag.tilt_s:.3f} s, thrust {lag.thrust_s:.3f} s "
                 f"(inner loop + {'prediction_error ' + format(d.prediction_error, 'g') + ' x ' if pred else ''}"
                 f"(delay + link {extra_delay_s * 1e3:.1f} ms) + hold T/2 {control_period_s * 500:.1f} ms)")
    for name, i in (("x, y", 0), ("z", 2)):
        if kind in SE3_KINDS:
            path = channel_path(model, designed, i, control_period_s, extra_delay_s, predicted=pred,
                                filter_omega_rad_s=0.0)
            m = pd_margins_vec(ws, designed.se3.k_pos_1_s2[i], designed.se3.k_vel_1_s[i], path)
            gains = f"k_pos {designed.se3.k_pos_1_s2[i]:.3f} 1/s^2, k_vel {designed.se3.k_vel_1_s[i]:.3f} 1/s"
        elif kind in SLIDING_KINDS:
            m = loop_margins(designed, model, "x" if i == 0 else "z", control_period_s, extra_delay_s, predicted=pred)
            sl = designed.sliding
            gains = (f"lambda {sl.lam.as_tuple()[i]:.3f}, k_I {sl.k_i.as_tuple()[i]:.3f}, beta {sl.beta.as_tuple()[i]:.3f}, "
                     f"k_max {designed.mpc.k_max.as_tuple()[i]:.2f}")
        else:
            lines.append(f"{name}: {kind}'s gains are not chosen by the rule (margins not checked)")
            continue
        wc_max = min(1.0 / (d.separation * channel_path(model, designed, i, control_period_s, extra_delay_s,
                                                         predicted=pred).lag_s()),
                     2.0 * math.pi / (10.0 * control_period_s))
        lines.append(f"{name}: crossover {m.crossover_rad_s:.2f} rad/s (bound {wc_max:.2f}), phase margin "
                     f"{m.phase_margin_deg:.1f} deg (>= {d.phase_margin_deg:g}), M_s {m.max_sensitivity:.2f} "
                     f"(<= {d.max_sensitivity:g}), delay margin {m.delay_margin_s * 1e3:.0f} ms; {gains}")
        if not math.isfinite(m.crossover_rad_s):
            bad.append(f"{name}: the loop has no crossover")
        elif m.crossover_rad_s < d.min_crossover_rad_s:
            bad.append(f"{name}: crossover {m.crossover_rad_s:.2f} rad/s below design.min_crossover_rad_s "
                       f"{d.min_crossover_rad_s:g} (the inner loop is too slow: T_eff {lag.tilt_s if i == 0 else lag.thrust_s:.2f} s)")
        if m.phase_margin_deg < 0.99 * d.phase_margin_deg:
            bad.append(f"{name}: phase margin {m.phase_margin_deg:.1f} deg < {d.phase_margin_deg:g}")
        if m.max_sensitivity > 1.01 * d.max_sensitivity:
            bad.append(f"{name}: M_s {m.max_sensitivity:.2f} > {d.max_sensitivity:g}")
    why = ""
    if bad:
        why = ("the outer loop cannot meet its margins on the inner loop's model (" + (model.source or "configured")
               + "): " + "; ".join(bad))
    return not bad, lines, why
