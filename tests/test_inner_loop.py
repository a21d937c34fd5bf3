"""The inner-loop model (first order + delay) and the outer-loop design rule (control/inner_loop.py)."""
import dataclasses
import math

import numpy as np
import pytest

from fc_companion.config import ControllerConfig, DesignConfig, InnerLoopConfig, load_mapping
from fc_companion.control import inner_loop as il
from fc_companion.datatypes import Reference, VehicleState

DT = 0.01


def analytic_response(t, times, levels, tau, delay):
    """Closed-form response of y' = (u(t − d) − y)/τ, y(0) = 0, to a staircase u that steps to
    levels[k] at times[k] (superposition of delayed first-order step responses)."""
    y = np.zeros_like(t)
    prev = 0.0
    for tk, lv in zip(times, levels):
        s = t - tk - delay
        y += (lv - prev) * np.where(s > 0.0, 1.0 - np.exp(-np.clip(s, 0.0, None) / tau), 0.0)
        prev = lv
    return y


def staircase(t, times, levels):
    u = np.zeros_like(t)
    for tk, lv in zip(times, levels):
        u[t >= tk - 1e-12] = lv
    return u


# ---------------------------------------------------------------- the fit
def test_simulation_is_exact_for_a_held_input():
    t = np.arange(0.0, 3.0, DT)
    times, levels = (0.2, 1.0, 1.6), (0.07, -0.05, 0.0)          # steps on the sample grid
    for tau, delay in ((0.15, 0.093), (0.03, 0.0), (0.4, 0.2357)):
        y = il.simulate_first_order_delay(staircase(t, times, levels), DT, tau, delay, 0.0)
        assert np.max(np.abs(y - analytic_response(t, times, levels, tau, delay))) < 1e-12


@pytest.mark.parametrize("tau,delay", [(0.154, 0.0956), (0.0917, 0.0591), (0.032, 0.008), (0.3, 0.15)])
def test_fit_recovers_tau_and_delay_from_doublets_with_noise(tau, delay):
    """Doublets (±0.08 rad, 1 s each) as identify flies them, the response from the closed form with
    Gaussian noise of 2 mrad and an offset of 0.01 rad: τ and d within 3 % (d within 3 ms)."""
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 8.0, DT)
    times, levels = (0.5, 1.5, 2.5, 4.5, 5.5, 6.5), (0.08, -0.08, 0.0, -0.08, 0.08, 0.0)
    u = staircase(t, times, levels)
    y = analytic_response(t, times, levels, tau, delay) + 0.01 + rng.normal(0.0, 0.002, t.size)
    f = il.fit_first_order_delay(t, u, y)
    assert f.tau_s == pytest.approx(tau, rel=0.03)
    assert f.delay_s == pytest.approx(delay, abs=max(0.003, 0.03 * delay))
    assert f.offset == pytest.approx(0.01, abs=0.002)
    assert f.r2 > 0.98


def test_fit_on_irregular_samples_and_bad_input():
    t = np.sort(np.concatenate([np.arange(0.0, 4.0, DT), np.arange(0.0, 4.0, DT)[5::7] + 0.003]))
    u = staircase(t, (0.3, 2.0), (0.05, 0.0))
    y = analytic_response(t, (0.3, 2.0), (0.05, 0.0), 0.12, 0.06)
    f = il.fit_first_order_delay(t, u, y, dt=0.005)
    assert f.tau_s == pytest.approx(0.12, rel=0.03) and f.delay_s == pytest.approx(0.06, abs=0.004)
    with pytest.raises(ValueError, match="does not move"):
        il.fit_first_order_delay(t, u, np.zeros_like(t))
    with pytest.raises(ValueError, match="non-finite"):
        il.fit_first_order_delay(t, u, np.where(t > 1.0, np.nan, 0.0))
    with pytest.raises(ValueError, match="increase"):
        il.fit_first_order_delay(t[::-1], u, y)


# ---------------------------------------------------------------- models from parameters
PX4_SIH = {"MC_ROLL_P": 4.0, "MC_PITCH_P": 4.0, "MC_YAW_P": 2.8, "MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_I": 0.2,
           "MC_ROLLRATE_D": 0.003, "MC_ROLLRATE_K": 1.0, "MC_PITCHRATE_P": 0.15, "MC_PITCHRATE_I": 0.2,
           "MC_PITCHRATE_D": 0.003, "MC_PITCHRATE_K": 1.0, "MC_YAWRATE_P": 0.2, "MC_YAWRATE_I": 0.1,
           "MC_YAWRATE_D": 0.0, "MC_YAWRATE_K": 1.0, "MC_RR_INT_LIM": 0.3, "MC_PR_INT_LIM": 0.3,
           "MC_YR_INT_LIM": 0.3, "MC_ROLLRATE_MAX": 220.0, "MC_PITCHRATE_MAX": 220.0, "MC_YAWRATE_MAX": 200.0,
           "IMU_DGYRO_CUTOFF": 20.0, "IMU_GYRO_CUTOFF": 40.0, "SIH_MASS": 1.0, "SIH_IXX": 0.025, "SIH_IYY": 0.025,
           "SIH_IZZ": 0.03, "SIH_T_MAX": 5.0, "SIH_L_ROLL": 0.2, "SIH_L_PITCH": 0.2, "SIH_Q_MAX": 0.1,
           "SIH_T_TAU": 0.05, "SIH_KDW": 0.025, "MPC_TILTMAX_AIR": 45.0}


def test_px4_torque_authority_is_the_allocators_normalised_pseudo_inverse():
    """Independently: PX4's effectiveness matrix of the SIH quad-X (CA_ROTOR*_PX/PY ±1, KM ±0.05),
    its pseudo-inverse normalised as ControlAllocationPseudoInverse does (roll/pitch columns to a
    squared norm of n/2, yaw to a maximum of 1), then SIH's moment equations on the motor commands."""
    px = np.array([1.0, -1.0, 1.0, -1.0])
    py = np.array([1.0, -1.0, -1.0, 1.0])
    km = np.array([0.05, 0.05, -0.05, -0.05])
    ct = 6.5
    B = np.vstack([-py * ct, px * ct, km * ct])                   # roll, pitch, yaw rows (FRD)
    mix = np.linalg.pinv(B)                                        # 4 × 3
    scale = math.sqrt(max(np.sum(mix[:, 0] ** 2), np.sum(mix[:, 1] ** 2)) / (4 / 2))
    mix[:, 0] /= scale
    mix[:, 1] /= scale
    mix[:, 2] /= np.max(mix[:, 2])
    # SIH: Mx = L·T·(−u0 + u1 + u2 − u3), My = L·T·(u0 − u1 + u2 − u3), Mz = Q·(u0 + u1 − u2 − u3)
    sx, sy, sz = np.array([-1, 1, 1, -1]), np.array([1, -1, 1, -1]), np.array([1, 1, -1, -1])
    mx = 0.2 * 5.0 * sx @ mix[:, 0]
    my = 0.2 * 5.0 * sy @ mix[:, 1]
    mz = 0.1 * sz @ mix[:, 2]
    auth = il.px4_sih_airframe(PX4_SIH).px4_authority_rad_s2()
    assert auth == pytest.approx((abs(mx) / 0.025, abs(my) / 0.025, abs(mz) / 0.03), rel=1e-9)
    roll = il.px4_cascades(PX4_SIH, il.px4_sih_airframe(PX4_SIH))[0]
    assert roll.rate_p_1_s == pytest.approx(0.15 * abs(mx) / 0.025) and roll.att_p_1_s == 4.0


def test_cascade_with_an_ideal_rate_loop_is_a_first_order_of_1_over_p():
    """Attitude P 5/s on a rate loop far faster than it (P 2000/s, motors 0.1 ms): τ = 1/P and no
    delay (the fit takes the command as held, so the hold is not in d), the textbook attitude loop."""
    ax = il.AxisCascade(5.0, 2000.0, 0.0, 0.0, 1e9, 100.0, 0.0, 1e-4, 0.0, 1e9, 20000.0)
    t, u, y = il.cascade_step_response(ax, 0.05, 3.0, DT)
    f = il.fit_first_order_delay(t, u, y, fit_offset=False)
    assert f.tau_s == pytest.approx(0.2, rel=0.01)
    assert f.delay_s < 0.0015


def test_px4_sih_model_is_slower_than_the_bundled_sims_default():
    """PX4's defaults on the SIH airframe (attitude P 4, rate 17/s in SI, motors 50 ms) against
    configs/sim.yaml's loops (P 6.5, rate 25/s, motors 30 ms)."""
    px4 = il.model_from_cascades(*il.px4_cascades(PX4_SIH, il.px4_sih_airframe(PX4_SIH)))
    sim = il.model_from_cascades(*il.sim_cascades(
        {"MC_ROLL_P": 6.5, "MC_PITCH_P": 6.5, "MC_YAW_P": 2.8, "MC_ROLLRATE_P": 25.0, "MC_ROLLRATE_I": 40.0,
         "MC_ROLLRATE_D": 0.3, "MC_PITCHRATE_P": 25.0, "MC_PITCHRATE_I": 40.0, "MC_PITCHRATE_D": 0.3,
         "MC_YAWRATE_P": 10.0, "MC_YAWRATE_I": 20.0, "MC_YAWRATE_D": 0.0}, motor_tau_s=0.03))
    assert px4.tau_s[0] + px4.delay_s[0] > 1.4 * (sim.tau_s[0] + sim.delay_s[0])
    assert 0.1 < px4.tau_s[0] < 0.25 and 0.05 < px4.delay_s[0] < 0.15


def test_ardupilot_model_from_its_input_time_constant():
    m = il.ardupilot_model({"ATC_INPUT_TC": 0.15, "ANGLE_MAX": 3000.0})
    assert m.tau_s == (0.15, 0.15, 0.15) and m.tilt_max_rad == pytest.approx(math.radians(30.0))
    m = il.ardupilot_model({"ATC_RATE_FF_ENAB": 0.0, "ATC_ANG_RLL_P": 4.5, "ATC_ANG_PIT_P": 5.0, "ATC_ANG_YAW_P": 4.0})
    assert m.tau_s == pytest.approx((1 / 4.5, 1 / 5.0, 1 / 4.0))


# ---------------------------------------------------------------- margins and the design rule
def test_margins_match_the_closed_form_of_an_integrator_with_lag_and_delay():
    """λ = k_I = 0, no command filter: the loop is (k/β)/s · e^{−s·D}/(τs + 1) with D the delay plus
    the hold; crossover ω solves ω·√(1 + ω²τ²) = K, PM = 90° − atan(ωτ) − ωD."""
    model = InnerLoopConfig(enabled=True, tau_s=(0.1, 0.1, 0.2), delay_s=(0.05, 0.05, 0.05))
    base = ControllerConfig()
    sl = dataclasses.replace(base.sliding, lam=base.sliding.lam.of(0.0, 0.0, 1.6, 1, 1, 1),
                             k_i=base.sliding.k_i.of(0.0, 0.0, 2.0, 1, 1, 0.14),
                             beta=base.sliding.beta.of(2.0, 2.0, 1, 1, 1, 1))
    cfg = dataclasses.replace(base, sliding=sl, command_filter=dataclasses.replace(base.command_filter, omega_rad_s=500.0))
    m = il.loop_margins(dataclasses.replace(cfg, command_filter=dataclasses.replace(cfg.command_filter)), model, "x")
    K, tau = 15.0 / 2.0, 0.1
    w = math.sqrt((-1 + math.sqrt(1 + 4 * K * K * tau * tau)) / (2 * tau * tau))
    filt = math.degrees(2 * w / 500.0)                              # the ζ = 1 filter's phase, ~2ω/ω_f
    pm = 90.0 - math.degrees(math.atan(w * tau)) - math.degrees(w * (0.05 + DT / 2)) - filt
    assert m.crossover_rad_s == pytest.approx(w, rel=2e-3)
    assert m.phase_margin_deg == pytest.approx(pm, abs=0.3)


MODELS = {   # the presets' figures (tools/inner_loop_figures.py; identify recovers them) and the SITL profiles'
    "sim_paper": InnerLoopConfig(enabled=True, tau_s=(0.0321, 0.0321, 0.0751), delay_s=(0.0079, 0.0079, 0.0242),
                                 thrust_tau_s=0.0, tilt_max_rad=0.785),
    "sim": InnerLoopConfig(enabled=True, tau_s=(0.0917, 0.0917, 0.2293), delay_s=(0.0591, 0.0591, 0.1048),
                           thrust_tau_s=0.03, tilt_max_rad=0.785),
    "sim_px4": InnerLoopConfig(enabled=True, tau_s=(0.1546, 0.1546, 0.2152), delay_s=(0.0951, 0.0951, 0.3017),
                               thrust_tau_s=0.05, tilt_max_rad=0.785),
    "px4_sih": InnerLoopConfig(enabled=True, tau_s=(0.148, 0.147, 0.214), delay_s=(0.100, 0.100, 0.301),
                               thrust_tau_s=0.05, tilt_max_rad=0.7854),
    "ardupilot": InnerLoopConfig(enabled=True, tau_s=(0.150, 0.148, 0.124), delay_s=(0.033, 0.029, 0.280),
                                 thrust_tau_s=0.05, tilt_max_rad=math.radians(30.0)),
}
DESIGN = dataclasses.replace(ControllerConfig(), design=DesignConfig(rule="separation"))
PREDICTED = dataclasses.replace(ControllerConfig(), design=DesignConfig(rule="separation", predict=True))


def loop_response(w, lam, ki, kk, tau, delay, wf=0.0, zf=1.0):
    """L(jω) written out here from the law inside the layer, u = −(λ + K)ė − (k_I + λK)e − K·k_I∫e,
    on ẍ = u through e^{−sD}/(τs + 1) and the second-order command filter (an independent
    transcription of the loop the design is meant to shape)."""
    s = 1j * np.asarray(w, float)
    pid = ((lam + kk) * s ** 2 + (ki + lam * kk) * s + kk * ki) / s ** 3
    g = np.exp(-s * delay) / (tau * s + 1.0)
    if wf:
        g = g * wf ** 2 / (s ** 2 + 2 * zf * wf * s + wf ** 2)
    return pid * g


def channel(d, model, i, dt, predicted):
    """(λ, k_I, K, τ, D, ω_f) of a designed channel: D as the design rule states it (module docstring
    step 1), not from the code's own helper."""
    lam, ki = d.sliding.lam.as_tuple()[i], d.sliding.k_i.as_tuple()[i]
    kk = d.mpc.k_max.as_tuple()[i] / d.sliding.beta.as_tuple()[i]
    eps = d.design.prediction_error if predicted else 1.0
    if i < 2:
        tau, delay, wf = max(model.tau_s[:2]), eps * max(model.delay_s[:2]) + dt / 2, d.command_filter.omega_rad_s
    else:
        tau, delay, wf = model.thrust_tau_s, eps * model.thrust_delay_s + dt / 2, 0.0
    return lam, ki, kk, tau, delay, wf


W = np.geomspace(1e-2, 3e3, 20000)


def sensitivity_peak(*args):
    return float(np.max(1.0 / np.abs(1.0 + loop_response(W, *args))))


def test_the_papers_gains_have_no_margin_on_slow_inner_loops():
    """Why the limit cycle of the paper's gains on an autopilot's loop: the faithful gains (k 15, β 1) cross over near 9–11 rad/s,
    where the bundled sim's default loop and PX4's leave a negative phase margin."""
    for name in ("sim", "sim_px4", "px4_sih"):
        assert il.loop_margins(ControllerConfig(), MODELS[name], "x").phase_margin_deg < 0.0


@pytest.mark.parametrize("predicted", [False, True])
@pytest.mark.parametrize("name", list(MODELS))
def test_one_rule_puts_every_inner_loop_within_its_bounds_and_respects_the_limits(name, predicted):
    model = MODELS[name]
    base = PREDICTED if predicted else DESIGN
    b = base.design
    d = il.design_outer_loop(model, base, output_mode="attitude", control_period_s=DT)
    for i, ch in ((0, "x"), (2, "z")):
        lam, ki, kk, tau, delay, wf = channel(d, model, i, DT, predicted)
        # the bounds, on the loop written out independently: M_s, and at every gain the MPC may
        # choose below k_max (K from k_min/β up to k_max/β) too
        for f in (1.0, 0.5, d.mpc.k_min()[i] / d.mpc.k_max.as_tuple()[i]):
            assert sensitivity_peak(lam, ki, f * kk, tau, delay, wf) <= b.max_sensitivity + 0.01, (name, ch, f)
        L = loop_response(W, lam, ki, kk, tau, delay, wf)
        j = np.nonzero(np.abs(L) >= 1.0)[0][-1]
        wc = W[j]
        t_eff = tau + delay + (2 * d.command_filter.zeta / wf if wf else 0.0)
        assert wc <= min(1.0 / (b.separation * t_eff), 2 * math.pi / (10 * DT)) * 1.01, (name, ch)
        m = il.loop_margins(d, model, ch, DT)
        assert m.crossover_rad_s == pytest.approx(wc, rel=0.01)
        assert m.phase_margin_deg >= b.phase_margin_deg - 0.5 and m.max_sensitivity <= b.max_sensitivity + 0.01
        # the surface keeps the paper's shape (its damping ratio λ/(2√k_I))
        lam0, ki0 = base.sliding.lam.as_tuple()[i], base.sliding.k_i.as_tuple()[i]
        assert lam / (2 * math.sqrt(ki)) == pytest.approx(lam0 / (2 * math.sqrt(ki0)))
    assert d.sliding.lam.y == d.sliding.lam.x and d.sliding.beta.y == d.sliding.beta.x
    lag = il.effective_lag(model, base, DT)
    assert d.limits.tilt_max_rad <= min(0.5, model.tilt_max_rad) + 1e-12
    assert d.mpc.k_max.x <= base.gravity_m_s2 * math.tan(d.limits.tilt_max_rad) + 1e-9
    assert d.mpc.k_max.z <= base.limits.thrust_max_n / base.mass_kg - base.gravity_m_s2 + 1e-9
    assert d.mpc.k_max.x >= d.mpc.k_min()[0]
    assert all(bb >= 1.0 for bb in d.sliding.beta.as_tuple())          # the layer only widens
    assert d.mpc.sample_time_s >= min(lag.tilt_s, 10 * DT) - 1e-9
    assert d.mpc.horizon * d.mpc.sample_time_s == pytest.approx(1.0, abs=d.mpc.sample_time_s)
    assert d.command_filter.slew_rad_s == base.command_filter.slew_rad_s
    # rotational channels are the autopilot's in attitude mode: untouched
    assert d.sliding.beta.as_tuple()[3:] == base.sliding.beta.as_tuple()[3:]


@pytest.mark.parametrize("name", ["sim_px4", "ardupilot"])
def test_the_rule_maximises_the_integral_gain_within_the_bounds(name):
    """MIGO: no surface of the paper's shape with a layer gain reaches a larger integral gain K·k_I
    within the same bounds — checked by brute force over (a, K) on the independently written loop."""
    model = MODELS[name]
    d = il.design_outer_loop(model, DESIGN, control_period_s=DT)
    b = d.design
    lam, ki, kk, tau, delay, wf = channel(d, model, 0, DT, False)
    best = kk * ki
    t_eff = tau + delay + 2 * d.command_filter.zeta / wf
    wc_max = 1.0 / (b.separation * t_eff)
    ws = np.geomspace(1e-2, 1e3, 3000)
    for a in np.geomspace(0.2, wc_max / b.slope_separation, 24):
        for K in np.linspace(0.05, 6.0, 60):
            L = loop_response(ws, a, a * a, K, tau, delay, wf)
            if K * a * a <= best * 1.02:
                continue
            above = np.nonzero(np.abs(L) >= 1.0)[0]
            wc = ws[above[-1]] if above.size else 0.0
            ms = float(np.max(1.0 / np.abs(1.0 + L)))
            assert ms > b.max_sensitivity or wc > wc_max or K > d.mpc.k_max.x, (a, K, ms, wc)


def test_a_slower_inner_loop_gets_a_slower_outer_loop_and_prediction_a_faster_one():
    fast = il.design_outer_loop(MODELS["sim"], DESIGN)
    slow = il.design_outer_loop(MODELS["sim_px4"], DESIGN)
    wf = il.loop_margins(fast, MODELS["sim"], "x").crossover_rad_s
    ws = il.loop_margins(slow, MODELS["sim_px4"], "x").crossover_rad_s
    assert ws < 0.8 * wf
    assert slow.sliding.lam.x < fast.sliding.lam.x and slow.sliding.beta.x > fast.sliding.beta.x
    pred = il.design_outer_loop(MODELS["sim_px4"], PREDICTED)
    wp = il.loop_margins(pred, MODELS["sim_px4"], "x").crossover_rad_s
    assert wp > 1.2 * ws
    # the margins of the predicted design count only prediction_error of the delay: on the loop
    # without prediction the same gains would leave less margin
    unpred = il.loop_margins(pred, MODELS["sim_px4"], "x", predicted=False)
    assert unpred.max_sensitivity > pred.design.max_sensitivity + 0.3


def test_predict_flies_the_designed_faithful_controller_on_the_predicted_state():
    from fc_companion.control.baselines import make_controller
    from fc_companion.control.mpfismc import MPFISMC
    from fc_companion.control.prediction import PredictedController
    cfg = dataclasses.replace(PREDICTED, inner_loop=MODELS["px4_sih"])
    att = il.apply_design(cfg, "attitude", DT, extra_delay_s=0.004)
    for name in ("mpfismc_bl", "ismc_bl_kmax"):
        c = make_controller(att, name, DT)
        assert isinstance(c, PredictedController) and c.name == name and not c.bias_feedforward
        assert c.horizon_s() == pytest.approx(0.004 + 0.100)
    assert isinstance(make_controller(att, "pid_cascade", DT), type(make_controller(cfg, "pid_cascade", DT)))
    # rates mode, or no prediction asked: the controller itself
    assert isinstance(make_controller(il.apply_design(cfg, "rates", DT), "mpfismc_bl", DT), MPFISMC)
    # torque mode: the paper's own laws and surfaces, on the state predicted over the link's delay
    # only, with the torques in flight (any rule, no inner-loop model needed)
    for c in (cfg, dataclasses.replace(ControllerConfig(), design=DesignConfig(predict=True))):
        tq = il.apply_design(c, "torque", DT, extra_delay_s=0.1)
        assert tq.mpc == c.mpc and tq.design.applied_for == "torque"
        assert tq.sliding.lam == c.sliding.lam and tq.sliding.k_i == c.sliding.k_i and tq.fuzzy == c.fuzzy
        if c.design.rule == "none":
            assert tq.sliding == c.sliding
        p = make_controller(tq, "mpfismc_bl", DT)
        assert isinstance(p, PredictedController) and p.output == "torque" and p.horizon_s() == pytest.approx(0.1)
        plus = make_controller(tq, "mpfismc_bl_plus", DT)
        assert isinstance(plus, PredictedController) and plus.inner.cfg.sliding.lam.x == pytest.approx(
            c.sliding.lam.x * c.plus.pos_scale)                       # the variant's own scales kept
    assert isinstance(make_controller(il.apply_design(ControllerConfig(), "torque", DT), "mpfismc_bl", DT), MPFISMC)
    plain = il.apply_design(dataclasses.replace(DESIGN, inner_loop=MODELS["px4_sih"]), "attitude", DT)
    assert isinstance(make_controller(plain, "mpfismc_bl", DT), MPFISMC)


def test_design_is_off_in_torque_mode_and_without_a_model():
    base = DESIGN
    assert il.design_outer_loop(MODELS["sim"], base, output_mode="torque") is base
    assert il.apply_design(ControllerConfig(), "attitude", DT) == ControllerConfig()        # rule none
    off = dataclasses.replace(base, inner_loop=InnerLoopConfig(enabled=False))
    assert il.apply_design(off, "attitude", DT) is off
    on = dataclasses.replace(base, inner_loop=MODELS["sim"])
    assert il.apply_design(on, "attitude", DT) == il.design_outer_loop(MODELS["sim"], on, control_period_s=DT)
    with pytest.raises(ValueError):
        il.design_outer_loop(MODELS["sim"], base, output_mode="nope")


def test_rates_mode_takes_the_rate_loop_bandwidth_from_the_model():
    m = dataclasses.replace(MODELS["sim"], rate_tau_s=(0.04, 0.04, 0.1))
    d = il.design_outer_loop(m, DESIGN, output_mode="rates")
    assert d.rate_loop_bandwidth_rad_s == pytest.approx((25.0, 25.0, 10.0))


def test_config_sections_validate():
    cfg = load_mapping(ControllerConfig, {"inner_loop": {"enabled": True, "tau_s": [0.1, 0.1, 0.2],
                                                         "delay_s": [0.05, 0.05, 0.1], "source": "test"},
                                          "design": {"rule": "separation", "separation": 2.5}}, "t.yaml")
    assert cfg.inner_loop.tau_s == (0.1, 0.1, 0.2) and cfg.design.separation == 2.5
    from fc_companion.config import ConfigError
    with pytest.raises(ConfigError, match="inner_loop.tau_s"):
        load_mapping(ControllerConfig, {"inner_loop": {"tau_s": [0.1, 0.1]}}, "t.yaml")
    with pytest.raises(ConfigError, match="design.rule"):
        load_mapping(ControllerConfig, {"design": {"rule": "magic"}}, "t.yaml")


def test_the_plus_variant_on_an_inner_loop_keeps_the_design_and_flies_on_the_predicted_state():
    from fc_companion.control.baselines import make_controller
    from fc_companion.control.mpfismc import MPFISMC
    from fc_companion.control.prediction import PredictedController
    cfg = dataclasses.replace(DESIGN, inner_loop=MODELS["sim_px4"])
    att = il.apply_design(cfg, "attitude", DT)
    assert att.design.applied_for == "attitude"
    c = make_controller(att, "mpfismc_bl_plus", DT)
    assert isinstance(c, PredictedController) and c.name == "mpfismc_bl_plus"
    assert c.inner.cfg.sliding.lam.x == att.sliding.lam.x and c.inner.cfg.sliding.beta.x == att.sliding.beta.x
    assert c.horizon_s() == pytest.approx(MODELS["sim_px4"].delay_s[0])
    c.set_link_delay(0.05)
    assert c.horizon_s() == pytest.approx(0.05 + MODELS["sim_px4"].delay_s[0])
    with pytest.raises(ValueError):
        c.set_link_delay(-1.0)
    from fc_companion.datatypes import Reference, VehicleState
    cmd = c.update(0.0, VehicleState(0.0, (0.0, 0.0, 1.0), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3),
                   Reference(0.0, (0.1, 0.0, 1.0), (0.0,) * 3, (0.0,) * 3))
    assert cmd.attitude_q is not None and math.isfinite(cmd.thrust_n)
    # torque mode: no inner loop, the variant's own scales, on the state predicted over its assumed
    # round trip (plus.torque_link_delay_s; a measured one replaces it through set_link_delay)
    tq = il.apply_design(cfg, "torque", DT)
    c2 = make_controller(tq, "mpfismc_bl_plus", DT)
    assert cfg.plus.torque_link_delay_s > 0.0
    assert isinstance(c2, PredictedController) and c2.output == "torque" and c2.name == "mpfismc_bl_plus"
    assert c2.horizon_s() == pytest.approx(cfg.plus.torque_link_delay_s)
    assert isinstance(c2.inner, MPFISMC)
    assert c2.inner.cfg.sliding.lam.x == pytest.approx(cfg.sliding.lam.x * cfg.plus.pos_scale)
    off = dataclasses.replace(tq, plus=dataclasses.replace(tq.plus, torque_link_delay_s=0.0))
    assert isinstance(make_controller(off, "mpfismc_bl_plus", DT), MPFISMC)


# ---------------------------------------------------------------- flown on the bundled sim's PX4 preset
def fly_square(ccfg, name, period=0.02, delay_ticks=0):
    """The SITL mission's hover and 4 m square (configs/px4_sih.yaml's waypoints: 1 m/s, the velocity
    stepping at the corners) in attitude mode on configs/sim_px4.yaml's firmware and rigid body
    (PX4's inner-loop gains on SIH's airframe), in-process (``fc_companion.inprocess.fly_firmware``:
    state at t → command → the firmware flies it for one period, ``delay_ticks`` periods later).
    Returns (t, position error, attitude error roll/pitch, tilt saturated) per tick."""
    from fc_common.paths import bundled_config
    from fc_common.schema import load_file
    from fc_companion.config import CompanionConfig
    from fc_companion.control.baselines import make_controller
    from fc_companion.inprocess import fly_firmware
    from fc_companion.trajectory import make_trajectory
    prof = load_file(CompanionConfig, bundled_config("px4_sih.yaml"))
    traj = make_trajectory(prof.trajectory, (0.0, 0.0, 2.0), 0.0)
    rec = fly_firmware("sim_px4.yaml", make_controller(ccfg, name, period), traj, prof.trajectory.duration_s,
                       control_period_s=period, disturbances=False, delay_ticks=delay_ticks)
    err = rec["euler"][:, :2] - rec["att_cmd"][:, :2]
    return np.column_stack([rec["t"], np.linalg.norm(rec["pos"] - rec["ref"], axis=1), err, rec["tilt_sat"]])


def square_figures(rec, dwell=25.0):
    t, e = rec[:, 0], rec[:, 1]
    hov = (t >= 5.0) & (t <= dwell)
    sq = t > dwell
    return {"hover_att_rms": float(np.sqrt(np.mean(rec[hov, 2] ** 2 + rec[hov, 3] ** 2) / 2)),
            "hover_tilt_sat": float(np.mean(rec[hov, 4])), "square_rms": float(np.sqrt(np.mean(e[sq] ** 2))),
            "att_rms": float(np.sqrt(np.mean(rec[:, 2] ** 2 + rec[:, 3] ** 2) / 2)), "tilt_sat": float(np.mean(rec[:, 4]))}


@pytest.mark.slow
def test_designed_outer_loop_flies_the_px4_preset_where_the_papers_gains_limit_cycle():
    """On PX4's inner loop (the bundled sim's PX4 preset, from the square's start at rest) the paper's
    gains limit-cycle against the tilt limit; the one rule, from the preset's figures, flies the
    hover and the square without tilt-limit saturation, the attitude within 0.03 rad of what was
    sent in hover; flown on the predicted state (design.predict) the square's error is below the
    PX4-default PID's on the same flight (measured: 0.34 m against 0.54), also when the setpoints
    arrive 2 ticks (40 ms) late and the design is told so (0.40); without prediction the rule's
    loop is bounded, within 1.2x the PID's (0.57)."""
    from fc_companion.config import PidConfig
    base = dataclasses.replace(ControllerConfig(), mass_kg=1.0, inertia_kg_m2=(0.025, 0.025, 0.03),
                               limits=dataclasses.replace(ControllerConfig().limits, thrust_max_n=20.0, tilt_max_rad=0.5),
                               inner_loop=MODELS["sim_px4"])
    paper = square_figures(fly_square(base, "mpfismc_bl"))
    assert paper["tilt_sat"] > 0.05 and paper["att_rms"] > 0.1, paper          # the limit cycle of the paper's gains
    pid = square_figures(fly_square(dataclasses.replace(base, pid=PidConfig()), "pid_cascade"))
    for predict, delay_ticks in ((False, 0), (True, 0), (True, 2)):
        c = dataclasses.replace(base, design=DesignConfig(rule="separation", predict=predict))
        d = il.apply_design(c, "attitude", 0.02, extra_delay_s=0.02 * delay_ticks)
        f = square_figures(fly_square(d, "mpfismc_bl", delay_ticks=delay_ticks))
        assert f["hover_tilt_sat"] == 0.0 and f["hover_att_rms"] < 0.03, (predict, delay_ticks, f)
        assert f["tilt_sat"] == 0.0 and f["att_rms"] < 0.06, (predict, delay_ticks, f)
        assert f["square_rms"] < (1.0 if predict else 1.2) * pid["square_rms"], (predict, delay_ticks, f, pid)


def test_torque_mode_layers_widened_for_what_the_predictor_cannot_know():
    """Torque mode over a link: the paper's surfaces, gains and slopes kept; each layer widened just
    enough that the in-layer loop (rotation on 1/s², translation on the rotational loop) keeps
    M_s ≤ 2 with the residual delay torque_prediction_error·L + link_jitter_s + T/2 — never narrowed,
    wider for a more jittery link, unchanged without jitter on a short link."""
    base = dataclasses.replace(ControllerConfig(), design=DesignConfig(rule="separation", predict=True,
                                                                       torque_prediction_error=0.25))
    quiet = il.apply_design(base, "torque", DT, extra_delay_s=0.002)
    assert quiet.sliding.beta == base.sliding.beta
    prev = None
    for jitter in (0.04, 0.08):
        c = dataclasses.replace(base, design=dataclasses.replace(base.design, link_jitter_s=jitter))
        d = il.apply_design(c, "torque", DT, extra_delay_s=0.05)
        b = d.sliding.beta.as_tuple()
        assert all(x >= y for x, y in zip(b, base.sliding.beta.as_tuple()))
        if prev is not None:
            assert all(x >= y for x, y in zip(b, prev)) and b[0] > prev[0] and b[3] > prev[3]
        prev = b
        D = 0.25 * 0.05 + jitter + DT / 2         # torque_prediction_error 0.25 here (default 0)
        # rotation: the fuzzy rule's steepest slope λ_L, at the layer gain k_max/β, on 1/s² with D
        kk = d.mpc.k_max.phi / b[3]
        if b[3] > 1.0:
            assert sensitivity_peak(c.fuzzy.lambda_large, 1.0, kk, 0.0, D) == pytest.approx(2.0, abs=0.02)
        else:
            assert sensitivity_peak(c.fuzzy.lambda_large, 1.0, kk, 0.0, D) <= 2.0
    # by default the layers do not count the link delay itself (the predictor's rigid body is the plant's)
    c = dataclasses.replace(base, design=dataclasses.replace(base.design, link_jitter_s=0.08, torque_prediction_error=0.0))
    far = il.apply_design(c, "torque", DT, extra_delay_s=0.10).sliding.beta.as_tuple()
    near = il.apply_design(c, "torque", DT, extra_delay_s=0.0).sliding.beta.as_tuple()
    assert far == near


def test_a_rate_loop_model_takes_precedence_over_a_parameter_read_as_bandwidth():
    """Rates mode designed from the model's rate loop (PX4: 1/(MC_ROLLRATE_K·P·authority)): the
    daemon's parameter read (MC_ROLLRATE_P, SI only on the bundled sim; 0.15 on PX4) is refused and
    the designed bandwidth kept; without a rate-loop model the parameters are used as before."""
    from fc_companion.control.baselines import make_controller
    m = dataclasses.replace(MODELS["px4_sih"], rate_tau_s=(0.0589, 0.0589, 0.375))
    d = il.apply_design(dataclasses.replace(DESIGN, inner_loop=m), "rates", DT)
    c = make_controller(d, "mpfismc_bl", DT)
    assert c.set_rate_loop_bandwidth((0.15, 0.15, 0.2)) is False
    assert c._wr == pytest.approx((1 / 0.0589, 1 / 0.0589, 1 / 0.375))
    plain = make_controller(il.apply_design(dataclasses.replace(DESIGN, inner_loop=MODELS["sim"]), "rates", DT),
                            "mpfismc_bl", DT)
    assert plain.set_rate_loop_bandwidth((20.0, 20.0, 8.0)) is True and plain._wr == (20.0, 20.0, 8.0)


def _rates_model(name):
    return dataclasses.replace(MODELS[name], rate_tau_s={"px4_sih": (0.0589, 0.0589, 0.375),
                                                         "ardupilot": (0.071, 0.069, 0.112)}[name])


def test_rates_mode_designs_the_roll_and_pitch_laws_on_the_rate_loop():
    """Rates mode: our own attitude loop (the paper's roll/pitch laws through the rate-level form) is
    scaled like the translational surfaces (λ = a·λ₀, k_I = a²·k_I₀, the fuzzy slopes by the same a)
    with the largest a ≥ 1 within the bounds on the rate-level model, at both fuzzy slopes and the
    configured layer; yaw and the attitude-mode design are left as configured."""
    m = _rates_model("px4_sih")
    base = DESIGN
    d = il.design_outer_loop(m, base, output_mode="rates", control_period_s=0.02, extra_delay_s=0.004)
    a = d.fuzzy.output_scale
    assert 1.5 < a < 10.0
    lam0, ki0 = base.sliding.lam.as_tuple(), base.sliding.k_i.as_tuple()
    assert d.sliding.lam.as_tuple()[3:5] == pytest.approx((a * lam0[3], a * lam0[4]))
    assert d.sliding.k_i.as_tuple()[3:5] == pytest.approx((a * a * ki0[3], a * a * ki0[4]))
    assert d.sliding.lam.as_tuple()[5] == lam0[5] and d.sliding.k_i.as_tuple()[5] == ki0[5]
    assert d.sliding.beta.as_tuple()[3:] == base.sliding.beta.as_tuple()[3:]
    D = il.rate_path_delay_s(m, (0, 1), 0.004, 0.02)
    assert D == pytest.approx(0.100 - 0.0589 + 0.004 + 0.01)
    path = il.Path(0.0, D, 0.0, 1.0, 1 / 0.0589)
    kk = base.mpc.k_max.as_tuple()[3] / base.sliding.beta.as_tuple()[3]
    ws = np.geomspace(1e-2, 1e3, 400)
    for lam_f in (base.fuzzy.lambda_small, base.fuzzy.lambda_large):
        mm = il.margins._margins_vec(ws, a * lam_f, a * a * ki0[3], kk, path)
        assert mm.max_sensitivity <= base.design.max_sensitivity + 1e-6
        assert mm.phase_margin_deg >= base.design.phase_margin_deg - 1e-6
    # the flown controller takes the scaled slopes: λ_φ = a·(the rule's output)
    from fc_companion.control.mpfismc import MPFISMC
    from fc_companion.control.fuzzy_slope import FuzzySlope
    fz = FuzzySlope(base.fuzzy)
    c = MPFISMC(d, 0.02, fuzzy=fz)
    st = VehicleState(0.0, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.1, 0.0, 0.0), (0.0, 0.0, 0.0))
    diag = c.update(0.0, st, Reference(0.0, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))).diag
    assert diag.lam[3] == pytest.approx(a * fz(diag.error[3])) and diag.lam[3] > 1.5 * fz(diag.error[3])
    # attitude mode: the rotational laws are the autopilot's, nothing of them is changed
    att = il.design_outer_loop(m, base, output_mode="attitude", control_period_s=0.02, extra_delay_s=0.004)
    assert att.fuzzy == base.fuzzy and att.sliding.lam.as_tuple()[3:] == lam0[3:]


def test_rates_mode_keeps_the_papers_slopes_where_the_rate_loop_allows_no_faster():
    """ArduPilot's rate loop at the configured layer (K = 10) already crosses over at the bound with
    the paper's slopes: a = 1, nothing changed (never slower than the paper)."""
    d = il.design_outer_loop(_rates_model("ardupilot"), DESIGN, output_mode="rates", control_period_s=0.02,
                             extra_delay_s=0.004)
    assert d.fuzzy.output_scale == 1.0
    assert d.sliding.lam.as_tuple()[3:] == DESIGN.sliding.lam.as_tuple()[3:]
    assert d.sliding.k_i.as_tuple()[3:] == DESIGN.sliding.k_i.as_tuple()[3:]


def test_rate_level_path_model():
    """θ̈/u = s·e^{−sD}/(s + ω_r(1 − e^{−sD})): with D = 0 the acceleration is realised exactly (the
    first order with τ = 0); with a delay only 1/(1 + ω_r·D) of it at low frequency."""
    ws = np.geomspace(1e-2, 1e3, 400)
    a = il.margins._margins_vec(ws, 3.0, 1.0, 10.0, il.Path(0.0, 0.0, 0.0, 1.0, 17.0))
    b = il.margins._margins_vec(ws, 3.0, 1.0, 10.0, il.Path(0.0, 0.0, 0.0, 1.0))
    assert a == b
    # low-frequency gain: |L| of the delayed form / |L| undelayed → 1/(1 + ω_r D)
    w_r, D, w = 17.0, 0.05, 1e-3
    s = 1j * w
    acc = s * np.exp(-s * D) / (s + w_r * (1 - np.exp(-s * D)))
    assert abs(acc) == pytest.approx(1.0 / (1.0 + w_r * D), rel=1e-3)
