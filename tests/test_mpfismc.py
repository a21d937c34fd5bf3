"""The composed controller: input checks, resets, fixed-gain baseline, anti-windup, gains bounds."""
import dataclasses
import math

import pytest

from fc_companion.config import ControllerConfig
from fc_companion.control.baselines import CascadedPid, ismc_bl, make_controller
from fc_companion.control.mpfismc import MPFISMC
from fc_companion.datatypes import Reference, VehicleState


def hover_state(t, z=1.0, roll=0.0):
    return VehicleState(t, (0.0, 0.0, z), (0.0, 0.0, 0.0), (roll, 0.0, 0.0), (0.0, 0.0, 0.0))


REF = Reference(0.0, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@pytest.fixture(scope="module")
def cfg():
    return ControllerConfig()


@pytest.fixture(scope="module")
def fuzzy(cfg):
    from fc_companion.control.fuzzy_slope import FuzzySlope
    return FuzzySlope(cfg.fuzzy)


def test_hover_at_equilibrium_commands_mg_level(cfg, fuzzy):
    c = MPFISMC(cfg, 0.01, fuzzy=fuzzy)
    for i in range(50):
        cmd = c.update(i * 0.01, hover_state(i * 0.01), REF)
    assert cmd.thrust_n == pytest.approx(cfg.mass_kg * cfg.gravity_m_s2, rel=1e-9)
    assert cmd.attitude_rad == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert cmd.torque_nm == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_nonfinite_input_refused_and_changes_nothing(cfg, fuzzy):
    a, b = MPFISMC(cfg, 0.01, fuzzy=fuzzy), MPFISMC(cfg, 0.01, fuzzy=fuzzy)
    for i in range(20):
        ca = a.update(i * 0.01, hover_state(i * 0.01, z=0.8, roll=0.1), REF)
        if i == 10:
            bad = VehicleState(i * 0.01, (math.nan, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
            with pytest.raises(ValueError, match="non-finite"):
                b.update(i * 0.01, bad, REF)
            with pytest.raises(ValueError):
                b.update(i * 0.01, hover_state(i * 0.01), dataclasses.replace(REF, yaw_rad=math.inf))
        cb = b.update(i * 0.01, hover_state(i * 0.01, z=0.8, roll=0.1), REF)
        assert (ca.thrust_n, ca.torque_nm, ca.attitude_rad) == (cb.thrust_n, cb.torque_nm, cb.attitude_rad)


def test_time_backwards_refused_until_reset(cfg, fuzzy):
    c = MPFISMC(cfg, 0.01, fuzzy=fuzzy)
    c.update(1.0, hover_state(1.0), REF)
    with pytest.raises(ValueError, match="backwards"):
        c.update(0.5, hover_state(0.5), REF)
    c.reset()
    c.update(0.5, hover_state(0.5), REF)


def test_reset_reproduces_the_first_run(cfg, fuzzy):
    c = MPFISMC(cfg, 0.01, fuzzy=fuzzy)
    run1 = [c.update(i * 0.01, hover_state(i * 0.01, z=0.5, roll=0.3), REF).torque_nm for i in range(100)]
    c.reset()
    run2 = [c.update(i * 0.01, hover_state(i * 0.01, z=0.5, roll=0.3), REF).torque_nm for i in range(100)]
    assert run1 == run2


def test_fixed_gain_baseline_uses_bounds_and_fixed_slopes(cfg):
    lo, hi = ismc_bl(cfg, "min"), ismc_bl(cfg, "max")
    clo = lo.update(0.0, hover_state(0.0, z=0.5, roll=0.3), REF)
    chi = hi.update(0.0, hover_state(0.0, z=0.5, roll=0.3), REF)
    assert clo.diag.k == cfg.mpc.k_min() and chi.diag.k == cfg.mpc.k_max.as_tuple()
    assert clo.diag.lam[3:5] == (cfg.sliding.lam.phi, cfg.sliding.lam.theta)
    assert clo.diag.mpc_status == "off"


def test_mpc_gains_stay_in_bounds_and_fuzzy_slopes_in_range(cfg, fuzzy):
    c = MPFISMC(cfg, 0.01, fuzzy=fuzzy)
    kmin, kmax = cfg.mpc.k_min(), cfg.mpc.k_max.as_tuple()
    statuses = set()
    for i in range(300):
        t = i * 0.01
        st = VehicleState(t, (0.3 * math.sin(t), -0.2, 0.7), (0.1, 0.0, 0.0), (0.2 * math.cos(3 * t), 0.05, 0.1),
                          (0.0, 0.1, 0.0))
        cmd = c.update(t, st, REF)
        statuses.add(cmd.diag.mpc_status)
        assert all(lo - 1e-9 <= k <= hi + 1e-9 for k, lo, hi in zip(cmd.diag.k, kmin, kmax))
        assert cfg.fuzzy.lambda_small - 1e-9 <= cmd.diag.lam[3] <= cfg.fuzzy.lambda_large + 1e-9
    assert {"solved", "held"} <= statuses and c.mpc_failures == 0


def test_thrust_saturation_freezes_the_z_integral(cfg, fuzzy):
    c = MPFISMC(cfg, 0.01, fuzzy=fuzzy)
    far_below = Reference(0.0, (0.0, 0.0, 50.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    for i in range(200):
        cmd = c.update(i * 0.01, hover_state(i * 0.01, z=0.0), far_below)
    assert cmd.diag.thrust_saturated and cmd.thrust_n == pytest.approx(cfg.limits.thrust_max_n)
    # the integral stopped after the first saturated tick instead of winding up for 2 s
    assert abs(c.integrals[2]) < 50.0 * 0.02


def test_rate_command_realises_the_sliding_acceleration(cfg, fuzzy):
    """ω_c = ω + u/ω_r: with ω = 0 the roll-rate command is u_φ/ω_r (docs/controller.md#rates-mode)."""
    c = MPFISMC(cfg, 0.01, fuzzy=fuzzy)
    cmd = c.update(0.0, hover_state(0.0, roll=0.05), REF)
    assert cmd.body_rate_rad_s[0] == pytest.approx(cmd.ang_acc_rad_s2[0] / cfg.rate_loop_bandwidth_rad_s[0])
    c.set_rate_loop_bandwidth((100.0, 100.0, 40.0))
    cmd2 = c.update(0.01, hover_state(0.01, roll=0.05), REF)
    assert cmd2.body_rate_rad_s[0] == pytest.approx(cmd2.ang_acc_rad_s2[0] / 100.0)
    with pytest.raises(ValueError):
        c.set_rate_loop_bandwidth((0.0, 1.0, 1.0))


def test_every_controller_has_the_interface(cfg, fuzzy):
    for name in ("mpfismc_bl", "mpfismc_bl_effort", "ismc_bl_kmin", "ismc_bl_kmax", "pid_cascade", "pid_px4_defaults"):
        c = make_controller(cfg, name, 0.01, fuzzy=fuzzy)
        c.reset()
        cmd = c.update(0.0, hover_state(0.0), REF)
        assert math.isfinite(cmd.thrust_n) and c.name == name
    assert isinstance(make_controller(cfg, "pid_cascade"), CascadedPid)
    with pytest.raises(ValueError):
        make_controller(cfg, "nope")


def test_reaching_time_of_the_composed_controller(cfg):
    """The controller itself (fixed gain k, no MPC) on ẍ = u_x + d: s_x enters the boundary layer
    within |s₀|/(k − |d|), the bound of ṡ = d − k·sat(s/β) outside the layer."""
    import dataclasses as dc
    from fc_companion.config import Channels
    k, d, dt = 4.0, 1.5, 0.001
    # limits wide enough that u_x never saturates and ∫e is never clamped (both stop the integral:
    # anti-windup, which changes ṡ by −k_I·e)
    big = Channels.of(1e3, 1e3, 1e3, 1e3, 1e3, 1e3)
    fixed = dc.replace(cfg, sliding=dc.replace(cfg.sliding, k_fixed=Channels.of(k, k, k, k, k, k), integral_limit=big),
                       mpc=dc.replace(cfg.mpc, enabled=False), fuzzy=dc.replace(cfg.fuzzy, enabled=False),
                       limits=dc.replace(cfg.limits, tilt_max_rad=1.3, thrust_max_n=100.0))
    c = MPFISMC(fixed, dt)
    x, v = 5.0, 0.0                                   # s0 = λ e0 = 5 (λ_x = 1), d pushes s up
    t, s0, t_reach = 0.0, None, None
    while t < 10.0:
        cmd = c.update(t, VehicleState(t, (x, 0.0, 1.0), (v, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), REF)
        s = cmd.diag.s[0]
        s0 = s if s0 is None else s0
        if abs(s) <= 1.0:
            t_reach = t
            break
        a = cmd.diag.u[0] + d
        x, v, t = x + v * dt + 0.5 * a * dt * dt, v + a * dt, t + dt
    assert s0 == pytest.approx(5.0)
    bound = (abs(s0) - 1.0) / (k - d)
    assert t_reach is not None and t_reach <= bound + 2 * dt
    assert t_reach == pytest.approx(bound, rel=0.05)     # tight: d opposes the motion


# ---------------------------------------------------------------- geometry and timing
def _body_z(q):
    w, x, y, z = q
    return (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))


def _unit(v):
    n = math.sqrt(sum(c * c for c in v))
    return tuple(c / n for c in v)


def _yawed_state(t, yaw):
    return VehicleState(t, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, yaw), (0.0, 0.0, 0.0))


@pytest.mark.parametrize("name", ["mpfismc_bl", "pid_cascade"])
def test_commanded_thrust_direction_is_the_desired_one_with_yaw_off_by_30_degrees(cfg, fuzzy, name):
    """ψ − ψ_ref = 30°, position error in x and y: the attitude setpoint's body z is the direction of
    the translational law's acceleration (u_x, u_y, u_z + g) — the direction the controller asks
    for — and the old construction (φ_d, θ_d solved at the measured ψ, sent with ψ_ref) is not."""
    from fc_common.frames import euler_to_quat
    c = make_controller(cfg, name, 0.01, fuzzy=fuzzy)
    ref = Reference(0.0, (0.4, -0.3, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), yaw_rad=0.2)
    cmd = c.update(0.0, _yawed_state(0.0, 0.2 + math.radians(30.0)), ref)
    u = cmd.diag.u
    want = _unit((u[0], u[1], u[2] + cfg.gravity_m_s2))
    assert want[0] > 0.05 and want[1] < -0.05                  # a real horizontal demand
    assert _unit(_body_z(cmd.attitude_q)) == pytest.approx(want, abs=1e-9)
    assert cmd.attitude_rad[2] == pytest.approx(ref.yaw_rad, abs=1e-12)
    # the Euler angles in the command are the same attitude as the quaternion
    assert _body_z(euler_to_quat(*cmd.attitude_rad)) == pytest.approx(want, abs=1e-9)
    # the pre-fix setpoint: angles solved at the measured yaw, sent with the yaw reference
    from fc_companion.control.allocation import invert_thrust
    ta = invert_thrust(u[0], u[1], u[2], 0.2 + math.radians(30.0), cfg.mass_kg, cfg.gravity_m_s2,
                       cfg.limits.thrust_min_n, cfg.limits.thrust_max_n, cfg.limits.tilt_max_rad)
    old = _body_z(euler_to_quat(ta.roll_rad, ta.pitch_rad, ref.yaw_rad))
    assert max(abs(a - b) for a, b in zip(old, want)) > 0.02


def test_torque_law_tracks_the_thrust_direction_at_the_current_yaw(cfg, fuzzy):
    """Torque mode tracks the same setpoint with tilt first (as PX4's reduced attitude): its roll and
    pitch targets at the measured yaw put body z on the desired direction now; yaw is tracked apart."""
    from fc_companion.control.allocation import thrust_direction
    c = MPFISMC(cfg, 0.01, fuzzy=fuzzy)
    psi = 0.2 + math.radians(30.0)
    ref = Reference(0.0, (0.4, -0.3, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), yaw_rad=0.2)
    cmd = c.update(0.0, _yawed_state(0.0, psi), ref)
    e = cmd.diag.error                                          # φ − φ_d, θ − θ_d (φ = θ = 0)
    u = cmd.diag.u
    want = _unit((u[0], u[1], u[2] + cfg.gravity_m_s2))
    assert thrust_direction(-e[3], -e[4], psi) == pytest.approx(want, abs=1e-9)
    assert e[5] == pytest.approx(math.radians(30.0), abs=1e-12)


@pytest.mark.parametrize("name", ["mpfismc_bl", "pid_cascade"])
def test_repeated_sample_is_not_new_information(cfg, fuzzy, name):
    """The same sample twice (same t_s), the second at a later tick: the command is held and the
    controller's memory (integrals, filter, MPC) does not move — the next fresh sample gives what
    a controller that never saw the repeat gives."""
    a, b = make_controller(cfg, name, 0.01, fuzzy=fuzzy), make_controller(cfg, name, 0.01, fuzzy=fuzzy)
    ref = Reference(0.0, (0.3, 0.2, 1.2), (0.1, 0.0, 0.0), (0.0, 0.0, 0.0))

    def st(ts):
        return VehicleState(ts, (0.1 * ts, 0.0, 1.0), (0.1, 0.0, 0.0), (0.05, -0.02, 0.1), (0.1, 0.0, 0.0))
    for i in range(30):
        ca = a.update(i * 0.01, st(i * 0.01), ref)
        cb = b.update(i * 0.01, st(i * 0.01), ref)
        if i in (10, 20):
            held = b.update(i * 0.01 + 0.004, st(i * 0.01), ref)     # the same sample again
            assert (held.thrust_n, held.torque_nm, held.attitude_q) == (cb.thrust_n, cb.torque_nm, cb.attitude_q)
        assert (ca.thrust_n, ca.torque_nm, ca.attitude_q, ca.diag.k) == (cb.thrust_n, cb.torque_nm, cb.attitude_q,
                                                                          cb.diag.k)


@pytest.mark.parametrize("name", ["mpfismc_bl", "pid_cascade"])
def test_integrals_run_on_sample_time_not_tick_time(cfg, fuzzy, name):
    """Ticks with jitter (the loop's lateness) over evenly spaced samples: the same commands as ticks
    on the sample grid; and evenly spaced ticks over samples 20 ms apart integrate twice as much as
    over samples 10 ms apart (the integral sees the samples' spacing)."""
    a, b = make_controller(cfg, name, 0.01, fuzzy=fuzzy), make_controller(cfg, name, 0.01, fuzzy=fuzzy)
    ref = Reference(0.0, (0.3, 0.2, 1.2), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    jitter = [0.0, 0.004, 0.001, 0.007, 0.0, 0.003, 0.006, 0.002] * 10
    for i, j in enumerate(jitter):
        ts = i * 0.01
        s = VehicleState(ts, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        ca = a.update(ts, s, ref)
        cb = b.update(ts + j, s, ref)
        assert (ca.thrust_n, ca.torque_nm, ca.attitude_q) == (cb.thrust_n, cb.torque_nm, cb.attitude_q)
    if name == "mpfismc_bl":
        c10, c20 = MPFISMC(cfg, 0.01, fuzzy=fuzzy), MPFISMC(cfg, 0.01, fuzzy=fuzzy)
        for i in range(5):
            s10 = VehicleState(i * 0.01, (0.0, 0.0, 1.0), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
            s20 = VehicleState(i * 0.02, (0.0, 0.0, 1.0), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
            c10.update(i * 0.01, s10, ref)
            c20.update(i * 0.01, s20, ref)
        # ∫e_x dt with e_x = −0.3 held: 4 intervals of 10 ms vs 20 ms (frozen flags aside)
        assert c10.integrals[0] == pytest.approx(-0.3 * 0.04) and c20.integrals[0] == pytest.approx(-0.3 * 0.08)


def test_the_flying_disturbance_estimate_recovers_a_known_disturbance_in_a_transient(cfg, fuzzy):
    """Closed loop on ẍ = u_x + d (zero-order hold, exact), d = 0.8 m/s², 0.25 m off, k_x ≥ 12 (so that
    s moves fast inside the boundary layer): the d̂ the controller hands its MPC (``last_d_hat``,
    from gains_mpc.estimate_disturbance) is d within 0.05 at every update of the first 2 s. With the
    σ that *ends* each interval instead of the one held over it, the first estimate is off by
    k·Δσ ≈ 0.29 (measured)."""
    from fc_companion.config import Channels
    hi = dataclasses.replace(cfg, mpc=dataclasses.replace(cfg.mpc, gamma=Channels.of(12.0, 1.0, 1.0, 1.0, 1.0, 1.0)))
    c = MPFISMC(hi, 0.01, fuzzy=fuzzy)
    d, dt = 0.8, 0.01
    x, v = -0.25, 0.0
    errs = []
    for i in range(200):
        t = i * dt
        cmd = c.update(t, VehicleState(t, (x, 0.0, 1.0), (v, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), REF)
        assert not cmd.diag.tilt_saturated and not cmd.diag.thrust_saturated
        if cmd.diag.mpc_status == "solved" and i > 0:
            errs.append(abs(c.last_d_hat[0] - d))
        a = cmd.diag.u[0] + d
        x, v = x + v * dt + 0.5 * a * dt * dt, v + a * dt
    assert len(errs) == 19
    assert max(errs) < 0.05


# ---------------------------------------------------------------- the improved variant mpfismc_bl_plus
def test_plus_variant_structure(cfg):
    """Registered by name; its MPC's prediction, gain hold, d̂ feed-forward and integral start are
    controller.plus's (tools/tune_variant.py's choice); its surfaces are the faithful ones scaled."""
    c = make_controller(cfg, "mpfismc_bl_plus", 0.01)
    p = cfg.plus
    c = getattr(c, "inner", c)                  # on the predicted state when plus.torque_link_delay_s > 0
    assert c.name == "mpfismc_bl_plus" and c.cfg.mpc.variant == p.mpc_variant
    assert c.cfg.mpc.gain_hold == p.gain_hold and c.cfg.mpc.disturbance_feedforward == p.dhat_feedforward
    assert c.cfg.sliding.integral_start == p.integral_start
    assert c.cfg.sliding.lam.x == pytest.approx(cfg.sliding.lam.x * p.pos_scale)
    assert c.cfg.sliding.k_i.x == pytest.approx(cfg.sliding.k_i.x * p.pos_scale ** 2)
    assert c.cfg.sliding.k_i.z == pytest.approx(cfg.sliding.k_i.z * (p.pos_scale * p.z_slope_scale) ** 2
                                                * p.z_integral_scale)
    assert c.cfg.sliding.lam.z == pytest.approx(cfg.sliding.lam.z * p.pos_scale * p.z_slope_scale)
    assert c.cfg.sliding.k_i.psi == pytest.approx(cfg.sliding.k_i.psi * p.att_scale ** 2)
    assert c.cfg.sliding.beta.y == pytest.approx(cfg.sliding.beta.y * p.beta_scale)
    assert c.cfg.fuzzy.lambda_large == pytest.approx(cfg.fuzzy.lambda_large * p.att_scale)
    cmd = c.update(0.0, hover_state(0.0), REF)
    assert math.isfinite(cmd.thrust_n)


def test_the_variants_z_options_act_on_the_z_surface_only(cfg):
    """plus.z_integral_scale multiplies k_I of z alone, plus.z_slope_scale λ of z and k_I of z by its
    square (on top of pos_scale): x, y, the layers and the rotational channels are those of the
    variant without them."""
    def inner(zi, zs):
        c2 = dataclasses.replace(cfg, plus=dataclasses.replace(cfg.plus, z_integral_scale=zi, z_slope_scale=zs))
        c = make_controller(c2, "mpfismc_bl_plus", 0.01)
        return getattr(c, "inner", c).cfg.sliding
    one, half, soft = inner(1.0, 1.0), inner(0.5, 1.0), inner(1.0, 0.5)
    assert one.k_i.z == pytest.approx(cfg.sliding.k_i.z * cfg.plus.pos_scale ** 2)
    assert one.lam.z == pytest.approx(cfg.sliding.lam.z * cfg.plus.pos_scale)
    assert half.k_i.z == pytest.approx(0.5 * one.k_i.z) and half.lam == one.lam
    assert soft.lam.z == pytest.approx(0.5 * one.lam.z) and soft.k_i.z == pytest.approx(0.25 * one.k_i.z)
    for s in (half, soft):
        assert (s.k_i.x, s.k_i.y, s.k_i.phi, s.k_i.theta, s.k_i.psi) == (
            one.k_i.x, one.k_i.y, one.k_i.phi, one.k_i.theta, one.k_i.psi)
        assert (s.lam.x, s.lam.y, s.lam.phi, s.lam.theta, s.lam.psi) == (
            one.lam.x, one.lam.y, one.lam.phi, one.lam.theta, one.lam.psi)
        assert s.beta == one.beta


def test_the_variant_with_its_mpc_off_holds_k_max_and_keeps_the_rest(cfg):
    """ismc_bl_plus_kmax: the variant's surfaces, layers, fuzzy slopes and prediction, no MPC, k = k_max
    on every tick."""
    plus = make_controller(cfg, "mpfismc_bl_plus", 0.01)
    off = make_controller(cfg, "ismc_bl_plus_kmax", 0.01)
    assert type(off) is type(plus) and off.name == "ismc_bl_plus_kmax"
    p, o = getattr(plus, "inner", plus), getattr(off, "inner", off)
    assert o._mpc is None and p._mpc is not None
    assert o.cfg.sliding.lam == p.cfg.sliding.lam and o.cfg.sliding.k_i == p.cfg.sliding.k_i
    assert o.cfg.sliding.beta == p.cfg.sliding.beta and o.cfg.fuzzy == p.cfg.fuzzy
    for i in range(30):
        cmd = off.update(i * 0.01, hover_state(i * 0.01, z=0.7, roll=0.1), REF)
        assert cmd.diag.k == pytest.approx(cfg.mpc.k_max.as_tuple()) and cmd.diag.mpc_status == "off"


def test_gain_ramp_reaches_the_plan_linearly_over_one_sample(cfg, fuzzy):
    ramp = dataclasses.replace(cfg, mpc=dataclasses.replace(cfg.mpc, gain_hold="ramp"))
    c = MPFISMC(ramp, 0.01, fuzzy=fuzzy)
    ks, targets = [], []
    for i in range(40):
        t = i * 0.01
        cmd = c.update(t, hover_state(t, z=0.6, roll=0.2), REF)
        ks.append(cmd.diag.k[2])
        if cmd.diag.mpc_status == "solved":
            targets.append((i, c._mpc.k[2]))
    (i1, k1), (i2, k2) = targets[1], targets[2]
    # after the update at tick i1 the applied gain moves by (k1 − k_before)/10 per tick, reaching k1 at i1 + 9
    k0 = ks[i1 - 1]
    for j in range(10):
        assert ks[i1 + j] == pytest.approx(k0 + (k1 - k0) * min(1.0, (j + 1) / 10.0), abs=1e-9)


def test_rotational_disturbance_estimate_is_fed_forward(cfg, fuzzy):
    """φ̈ = u_φ + d with d = 1 rad/s² (the paper's A_p): with d̂ fed forward the estimate converges to d
    and the switching term is left with nothing to carry (s_φ → 0); without it, σ must carry d
    (|s_φ| ≈ β·d/k)."""
    def run(weights):
        c2 = dataclasses.replace(cfg, mpc=dataclasses.replace(cfg.mpc, disturbance_feedforward=cfg.mpc.gamma.of(*weights)))
        c = MPFISMC(c2, 0.01, fuzzy=fuzzy)
        phi, dphi, d, dt = 0.0, 0.0, 1.0, 0.01
        for i in range(800):
            t = i * dt
            cmd = c.update(t, VehicleState(t, (0.0, 0.0, 1.0), (0.0,) * 3, (phi, 0.0, 0.0), (dphi, 0.0, 0.0)), REF)
            a = cmd.ang_acc_rad_s2[0] + d
            phi, dphi = phi + dphi * dt + 0.5 * a * dt * dt, dphi + a * dt
        return c, cmd
    c, cmd = run((0, 0, 0, 1, 1, 1))
    assert c._dff[3] == pytest.approx(1.0, abs=0.02)
    assert abs(cmd.diag.s[3]) < 0.01
    c0, cmd0 = run((0, 0, 0, 0, 0, 0))
    assert c0._dff[3] == 0.0 and abs(cmd0.diag.s[3]) > 5 * abs(cmd.diag.s[3])


def test_surface_start_puts_every_channel_on_its_surface_at_the_first_tick(cfg, fuzzy):
    """integral_start 'surface' (the variant): s(0) = ė + λe + k_I·I(0) = 0 on all six channels for an
    offset start (0.5 m in x, y, z, φ = 0.2 rad: within the integral clamps), where the faithful start
    has |s| ≈ λ|e| on each; beyond a clamp the integral stops at it."""
    start = VehicleState(0.0, (0.0, 0.5, 0.5), (0.1, 0.0, -0.1), (0.2, 0.0, 0.1), (0.2, 0.0, 0.0))
    ref = Reference(0.0, (0.5, 0.0, 1.0), (0.0, 0.25, 0.125), (0.0, 0.0, 0.0))
    surf = dataclasses.replace(cfg, sliding=dataclasses.replace(cfg.sliding, integral_start="surface"))
    s_on = MPFISMC(surf, 0.01, fuzzy=fuzzy).update(0.0, start, ref).diag.s
    s_off = MPFISMC(cfg, 0.01, fuzzy=fuzzy).update(0.0, start, ref).diag.s
    assert s_on == pytest.approx((0.0,) * 6, abs=1e-12)
    assert min(abs(v) for v in s_off[:5]) > 0.05
    far = dataclasses.replace(start, euler_rad=(0.5, 0.0, 0.1))         # I_φ would be −1.7: clamped at −1
    c = MPFISMC(surf, 0.01, fuzzy=fuzzy)
    c.update(0.0, far, ref)
    assert c.integrals[3] == -cfg.sliding.integral_limit.phi


def _gap_flight(cfg, fuzzy, gap_s, gap_handling=True):
    """Rates mode at 50 Hz, the vehicle held at the origin while the reference walks away at 0.1 m/s
    along y (the roll command ramps), then no new sample for ``gap_s``: the roll-rate commands of the
    ticks before the gap, of the first sample after it, and the controller."""
    c = MPFISMC(cfg, 0.02, fuzzy=fuzzy)
    c.set_rate_loop_bandwidth((17.0, 17.0, 2.7))
    if not gap_handling:
        c._gap_s = math.inf            # every interval treated as jitter: the filter held over the gap

    def tick(t):
        ref = Reference(t, (0.0, 0.1 * t, 1.0), (0.0, 0.1, 0.0), (0.0, 0.0, 0.0))
        return c.update(t, hover_state(t), ref).body_rate_rad_s[0]
    before = [tick(0.02 * i) for i in range(50)]
    after = tick(0.02 * 49 + gap_s)
    return before, after, c


def test_a_stall_of_the_sample_stream_does_not_kick_the_rate_command(cfg, fuzzy):
    """After 0.26 s without a new sample (a stalled link or autopilot) the desired attitude has moved
    on; the command filter is advanced over the gap with its input interpolated (first-order hold),
    so the first new sample does not reach the filter as a step of ω_f²Δ feedforward — on PX4 SIH
    that step commanded 3.5 rad/s of roll rate with the attitude error near zero (rates mode)."""
    before, after, c = _gap_flight(cfg, fuzzy, 0.26)
    before_off, after_off, held = _gap_flight(cfg, fuzzy, 0.26, gap_handling=False)
    assert before_off == before                     # no gap yet: the same commands
    kick, kick_off = abs(after - before[-1]), abs(after_off - before[-1])
    assert kick_off > 4.0 * kick and kick_off > 1.0, (kick, kick_off)
    # the filter left moving with the ramp of its input (held, it would have come to rest)
    assert abs(c.command_filter[0][1]) > 0.05 and abs(held.command_filter[0][1]) < 0.01
    # a short interval (jitter) is not a gap: the ordinary hold, also over 3 periods (0.06 s < 0.1 s:
    # a jittery link's refused samples leave such intervals)
    for short_s in (0.04, 0.06):
        b2, a2, _ = _gap_flight(cfg, fuzzy, short_s)
        b3, a3, _ = _gap_flight(cfg, fuzzy, short_s, gap_handling=False)
        assert a2 == a3, short_s


# ---------------------------------------------------------------- the compiled tick
@pytest.fixture(scope="module")
def paper_inputs():
    """The (t, state, reference) of every tick of the paper scenario flown in-process, then the
    stream spoiled as links spoil it: gaps of 50–400 ms (beyond the gap rule's 0.1 s), samples
    repeated (a tick without a new state), sample times jittered by up to ±3 ms."""
    import random

    from fc_companion.control import mpfismc_compiled
    from fc_companion.inprocess import fly, load_scenario
    sc = load_scenario()
    seen = []
    update = mpfismc_compiled.CompiledMPFISMC.update

    def recording(self, t, s, r):
        seen.append((t, s, r))
        return update(self, t, s, r)

    mpfismc_compiled.CompiledMPFISMC.update = recording
    try:
        fly(sc, "mpfismc_bl")
    finally:
        mpfismc_compiled.CompiledMPFISMC.update = update
    rng = random.Random(3)
    out, i, last = [], 0, -1.0
    while i < len(seen):
        t, s, r = seen[i]
        u = rng.random()
        if u < 0.01:
            i += rng.randint(5, 40)
            continue
        if u < 0.03:
            out += [(t, s, r), (t + 0.001, s, r)]
        else:
            if u < 0.05 and i + 1 < len(seen):
                s = dataclasses.replace(s, t_s=s.t_s + rng.uniform(-0.003, 0.003))
            if s.t_s >= last:
                out.append((t, s, r))
                last = s.t_s
        i += 1
    return sc, out


def _variants(c0):
    from fc_companion.control.baselines import plus_config
    cf = c0.command_filter
    return {
        "mpfismc_bl": c0,
        "feedforward instant": dataclasses.replace(c0, command_filter=dataclasses.replace(cf, feedforward="instant")),
        "feedforward none": dataclasses.replace(c0, command_filter=dataclasses.replace(cf, feedforward="none")),
        "no slew limit": dataclasses.replace(c0, command_filter=dataclasses.replace(cf, slew_rad_s=0.0)),
        "mpfismc_bl_plus": plus_config(c0),
        "ismc_bl (no MPC, no fuzzy)": dataclasses.replace(c0, mpc=dataclasses.replace(c0.mpc, enabled=False),
                                                          fuzzy=dataclasses.replace(c0.fuzzy, enabled=False)),
    }


@pytest.mark.parametrize("variant", list(_variants(ControllerConfig())))
def test_the_compiled_tick_gives_every_command_to_the_bit(paper_inputs, variant):
    """CompiledMPFISMC (the in-process flights') against MPFISMC (the daemon's), one sequence of
    samples with gaps, repeats and jitter, twice with a reset between: every command and every
    diagnostic equal, not close."""
    from fc_companion.control.mpfismc_compiled import CompiledMPFISMC
    sc, inputs = paper_inputs
    cfg = _variants(sc.controller)[variant]
    a, b = MPFISMC(cfg, 0.01), CompiledMPFISMC(cfg, 0.01)
    gaps = sum(1 for (_, s0, _), (_, s1, _) in zip(inputs, inputs[1:]) if s1.t_s - s0.t_s > 0.1)
    held = sum(1 for (_, s0, _), (_, s1, _) in zip(inputs, inputs[1:]) if s1.t_s == s0.t_s)
    assert gaps > 10 and held > 10
    for _ in range(2):
        for t, s, r in inputs:
            ca, cb = a.update(t, s, r), b.update(t, s, r)
            assert ca == cb and ca.diag == cb.diag, (t, ca, cb)
        assert a.integrals == b.integrals and a.command_filter == b.command_filter
        a.reset()
        b.reset()


def test_the_compiled_tick_refuses_what_the_python_tick_refuses(cfg, fuzzy):
    from fc_companion.control.mpfismc_compiled import CompiledMPFISMC
    a, b = MPFISMC(cfg, 0.01, fuzzy=fuzzy), CompiledMPFISMC(cfg, 0.01, fuzzy=fuzzy)
    for c in (a, b):
        c.update(0.0, hover_state(0.0), REF)
        c.update(0.01, hover_state(0.01), REF)
    bad = [(0.02, hover_state(0.02, z=math.nan)), (0.005, hover_state(0.02)), (0.03, hover_state(0.005))]
    for t, s in bad:
        errs = []
        for c in (a, b):
            with pytest.raises(ValueError) as e:
                c.update(t, s, REF)
            errs.append(str(e.value))
        assert errs[0] == errs[1]
    ca, cb = a.update(0.02, hover_state(0.02), REF), b.update(0.02, hover_state(0.02), REF)
    assert ca == cb and ca.diag == cb.diag


def test_a_compiled_controller_loads_every_kernel_signature_its_flights_use():
    """``CompiledMPFISMC.__init__`` loads the kernels with the argument types of a flight
    (``ismc_kernel.load``): no flight compiles or loads one inside its timed loop."""
    from fc_companion.control import ismc_kernel as K
    from fc_companion.control.mpfismc_compiled import CompiledMPFISMC
    from fc_companion.inprocess import fly, load_scenario
    sc = load_scenario()
    CompiledMPFISMC(sc.controller, 0.01)
    kernels = (K.tick, K.pre, K.post_t, K.post_r, K.post, K.accumulate, K.hold)
    before = [list(k.signatures) for k in kernels]
    for name in ("mpfismc_bl", "mpfismc_bl_plus", "ismc_bl_kmax"):
        assert fly(sc, name).status == "ok"
    assert [list(k.signatures) for k in kernels] == before
