"""Switching-gain MPC (eq. 29–35) against answers obtained without the module: the cost is evaluated
by simulating the prediction model s[j+1] = s[j] + T_s·(d̂ − σ·k[j]) directly, and its minimiser
over the box of eq. 35 is found by KKT enumeration (exact) or by a refined brute-force grid."""
import itertools
import logging
import math
import time

import numpy as np
import pytest

from fc_companion.config import ConfigError, MpcConfig, OsqpConfig, load_mapping
from fc_companion.control.gains_mpc import SwitchingGainMpc, estimate_disturbance

log = logging.getLogger(__name__)

CFG = MpcConfig()
KMIN = np.array(CFG.k_min())
KMAX = np.array(CFG.k_max.as_tuple())
OSQP_DEFAULTS = OsqpConfig(eps_abs=1e-3, eps_rel=1e-3, polish=False, check_termination=25,
                           adaptive_rho_interval=50, scaling=10)     # OSQP 1.x's own settings


# ---------------------------------------------------------------- independent reference
def predict(s0, sigma, d, plan, ts, n_p):
    """s[0..N_p] by the recursion of the prediction model, the last gain held after the plan."""
    s = [s0]
    for j in range(n_p):
        k = plan[min(j, len(plan) - 1)]
        s.append(s[-1] + ts * (d - sigma * k))
    return s


def cost(cfg, s0, sigma, d, plan, k_prev, effort=False):
    """Eq. 29 as written: Σ_{j=0}^{N_p} μ_s s[j]² + Σ_j μ_k (k[j] − k[j−1])², k[−1] = k_prev
    (the Δk terms past the control horizon vanish under the hold); plus the effort term."""
    s = predict(s0, sigma, d, plan, cfg.sample_time_s, cfg.horizon)
    j_cost = sum(cfg.mu_s * x * x for x in s)
    prev = k_prev
    for k in plan:
        j_cost += cfg.mu_k * (k - prev) ** 2
        prev = k
    if effort:
        j_cost += cfg.mu_effort * sum(plan[min(j, len(plan) - 1)] ** 2 for j in range(cfg.horizon))
    return j_cost


def quadratic_of(fun, n):
    """H, g with fun(x) = ½xᵀHx + gᵀx + c, read off an exactly quadratic function by evaluating it
    at 0, ±e_i and e_i + e_j (exact up to rounding)."""
    e = np.eye(n)
    c = fun(np.zeros(n))
    fp = [fun(e[i]) for i in range(n)]
    fm = [fun(-e[i]) for i in range(n)]
    g = np.array([(fp[i] - fm[i]) / 2.0 for i in range(n)])
    h = np.zeros((n, n))
    for i in range(n):
        h[i, i] = fp[i] + fm[i] - 2.0 * c
        for j in range(i + 1, n):
            h[i, j] = h[j, i] = fun(e[i] + e[j]) - fp[i] - fp[j] + c
    return h, g


def box_qp_by_kkt(h, g, lo, hi):
    """Exact minimiser of ½xᵀHx + gᵀx over lo ≤ x ≤ hi (H ≻ 0) by enumerating active sets: every
    variable at its lower bound, its upper bound or free (for N_c = 2: the interior, the 4 edges
    and the 4 corners of the rectangle); on each the free variables solve the stationarity
    condition; the feasible candidate of least cost is the optimum (it is among them)."""
    n = len(g)
    best, best_val = None, math.inf
    for pattern in itertools.product((0, 1, 2), repeat=n):
        x = np.where(np.array(pattern) == 0, lo, hi).astype(float)
        free = [i for i, p in enumerate(pattern) if p == 2]
        fixed = [i for i, p in enumerate(pattern) if p != 2]
        if free:
            rhs = -(g[free] + h[np.ix_(free, fixed)] @ x[fixed]) if fixed else -g[free]
            x[free] = np.linalg.solve(h[np.ix_(free, free)], rhs)
        if np.any(x < lo - 1e-12) or np.any(x > hi + 1e-12):
            continue
        val = 0.5 * x @ h @ x + g @ x
        if val < best_val:
            best, best_val = x, val
    return best


def exact_plan(cfg, s0, sigma, d, k_prev, lo, hi, effort=False):
    nc = cfg.control_horizon
    h, g = quadratic_of(lambda x: cost(cfg, s0, sigma, d, list(x), k_prev, effort), nc)
    return box_qp_by_kkt(h, g, np.full(nc, lo), np.full(nc, hi))


def compare_update(mpc, cfg, s, sigma, d, k_prev, effort=False):
    """Max |plan − exact| over the six channels of one update; also which cases were interior."""
    err, interior = 0.0, []
    for i in range(6):
        ref = exact_plan(cfg, s[i], sigma[i], d[i], k_prev[i], KMIN[i], KMAX[i], effort)
        got = np.array(mpc.plan[i])
        err = max(err, float(np.max(np.abs(got - ref))))
        interior.append(bool(np.all((ref > KMIN[i] + 1e-6) & (ref < KMAX[i] - 1e-6))))
    return err, interior


def random_case(rng):
    s = rng.uniform(-2.0, 2.0, 6)
    sigma = np.clip(s, -1.0, 1.0)          # β = 1
    pick = rng.uniform(size=6)
    sigma = np.where(pick < 0.3, rng.uniform(-1.0, 1.0, 6), sigma)  # σ not tied to s sometimes
    d = rng.uniform(-3.0, 3.0, 6)
    k_prev = rng.uniform(KMIN, KMAX)
    return tuple(s), tuple(sigma), tuple(d), tuple(k_prev)


def run_random_cases(cfg, n_updates, seed):
    mpc = SwitchingGainMpc(cfg)
    rng = np.random.default_rng(seed)
    errs, interior = [], []
    for _ in range(n_updates):
        s, sigma, d, k_prev = random_case(rng)
        mpc.reset(k_prev)
        k, status = mpc.update(s, sigma, d)
        assert status == "solved"
        e, inter = compare_update(mpc, cfg, s, sigma, d, k_prev)
        errs.append(e)
        interior += inter
    return np.array(errs), interior


# ---------------------------------------------------------------- (a) closed form
def test_matches_kkt_enumeration_on_random_cases():
    errs, interior = run_random_cases(CFG, 40, seed=1)      # 240 channel cases
    log.info("vs KKT enumeration: max error %.2e over %d cases (%d interior)", errs.max(),
             6 * len(errs), sum(interior))
    assert sum(interior) >= 20 and len(interior) - sum(interior) >= 20   # both regimes covered
    assert errs.max() <= 1e-4


# ---------------------------------------------------------------- (b) brute force
def grid_minimiser(cfg, s0, sigma, d, k_prev, lo, hi):
    """Minimise the simulated cost over a grid of (k[0], k[1]), then refine around the best point
    five times (step 0.05 → 5e-7). Vectorised simulation of the prediction model."""
    ts, n_p, mu_s, mu_k = cfg.sample_time_s, cfg.horizon, cfg.mu_s, cfg.mu_k

    def j_cost(k0, k1):
        s = np.full_like(k0, s0)
        total = mu_s * s * s
        for j in range(n_p):
            s = s + ts * (d - sigma * (k0 if j == 0 else k1))
            total = total + mu_s * s * s
        return total + mu_k * ((k0 - k_prev) ** 2 + (k1 - k0) ** 2)

    step = 0.05
    a0, a1 = np.arange(lo, hi + 1e-9, step), np.arange(lo, hi + 1e-9, step)
    for _ in range(6):
        k0, k1 = np.meshgrid(np.clip(a0, lo, hi), np.clip(a1, lo, hi), indexing="ij")
        vals = j_cost(k0, k1)
        i = np.unravel_index(np.argmin(vals), vals.shape)
        best = np.array([k0[i], k1[i]])
        a0 = np.linspace(best[0] - 3 * step, best[0] + 3 * step, 61)
        a1 = np.linspace(best[1] - 3 * step, best[1] + 3 * step, 61)
        step /= 10.0
    return best, float(vals[i]), step * 10.0


def test_matches_brute_force_grid():
    mpc = SwitchingGainMpc(CFG)
    rng = np.random.default_rng(5)
    worst = 0.0
    for _ in range(3):
        s, sigma, d, k_prev = random_case(rng)
        mpc.reset(k_prev)
        mpc.update(s, sigma, d)
        for i in range(6):
            best, best_val, h = grid_minimiser(CFG, s[i], sigma[i], d[i], k_prev[i], KMIN[i], KMAX[i])
            got = mpc.plan[i]
            got_val = cost(CFG, s[i], sigma[i], d[i], got, k_prev[i])
            # as good as the best grid point, and at it to the grid's resolution (h = 5e-7; an
            # ill-conditioned quadratic's grid argmin may sit a few h from the optimum)
            # (cost: OSQP stops within ~1e-8 of an active bound, where the gradient is O(10))
            assert got_val <= best_val + 1e-6 * (1.0 + abs(best_val))
            assert np.max(np.abs(np.array(got) - best)) <= max(1e-4, 100 * h)
            worst = max(worst, float(np.max(np.abs(np.array(got) - best))))
    log.info("vs brute-force grid: max difference %.2e", worst)


# ---------------------------------------------------------------- (c) why the tight settings
def test_osqp_default_settings_miss_the_optimum():
    errs, _ = run_random_cases(MpcConfig(osqp=OSQP_DEFAULTS), 40, seed=1)
    log.info("OSQP default settings: max error %.2e (median %.2e)", errs.max(), np.median(errs))
    assert errs.max() > 1e-4          # this is why OsqpConfig tightens eps to 1e-8


def test_polishing_does_not_rescue_loose_tolerances_when_no_bound_is_active():
    """The settings OsqpConfig had before (eps 1e-6 with polishing): OSQP skips polishing when no
    bound is active (all twelve gains interior; it prints "Polishing not needed" to stdout then),
    and eps 1e-6 alone leaves errors above 1e-4 on such problems of a closed-loop-like sequence."""
    loose = MpcConfig(osqp=OsqpConfig(eps_abs=1e-6, eps_rel=1e-6, polish=True, check_termination=5,
                                      adaptive_rho_interval=50))
    worst = {}
    for name, cfg in (("loose", loose), ("tight", CFG)):
        mpc = SwitchingGainMpc(cfg)
        worst[name], n_interior = 0.0, 0
        for x in closed_loop_inputs(1500, seed=1):
            k_prev = mpc.k
            mpc.update(*x)
            if all(KMIN[c] + 1e-6 < v < KMAX[c] - 1e-6 for c in range(6) for v in mpc.plan[c]):
                n_interior += 1
                worst[name] = max(worst[name], compare_update(mpc, cfg, *x, k_prev)[0])
        assert n_interior >= 3
    log.info("all-interior updates: eps 1e-6 + polishing error %.2e, tight settings %.2e",
             worst["loose"], worst["tight"])
    assert worst["loose"] > 1e-4
    assert worst["tight"] <= 1e-5


# ---------------------------------------------------------------- (d) failures
def test_non_finite_inputs_are_refused_and_counted():
    mpc = SwitchingGainMpc(CFG)
    mpc.reset((3.0, 4.0, 5.0, 6.0, 7.0, 8.0))
    k0 = mpc.k
    good = ((0.2,) * 6, (0.2,) * 6, (1.0,) * 6)
    for bad in (((math.nan,) + (0.2,) * 5, (0.2,) * 6, (1.0,) * 6),
                ((0.2,) * 6, (0.2,) * 5 + (math.inf,), (1.0,) * 6),
                ((0.2,) * 6, (0.2,) * 6, (1.0, -math.inf, 1.0, 1.0, math.inf, 1.0))):
        k, status = mpc.update(*bad)
        assert status == "failed" and k == k0 and mpc.k == k0
        assert mpc.last_reason == "non-finite input" and mpc.last_iterations == 0
    assert mpc.failures == 3 and mpc.solves == 0
    k, status = mpc.update((1e300,) * 6, (1e300,) * 6, (1e300,) * 6)   # finite, overflows in q
    assert status == "failed" and k == k0 and mpc.last_reason == "non-finite input"
    assert mpc.failures == 4
    k, status = mpc.update(*good)
    assert status == "solved" and mpc.solves == 1 and mpc.failures == 4 and k != k0
    with pytest.raises(ValueError):
        mpc.update((0.0,) * 5, (0.0,) * 6, (0.0,) * 6)


def test_failed_solve_keeps_previous_gains():
    cfg = MpcConfig(osqp=OsqpConfig(max_iter=10, eps_abs=1e-11, eps_rel=1e-11, polish=False))
    mpc = SwitchingGainMpc(cfg)
    k0 = (2.0, 3.0, 4.0, 5.0, 6.0, 7.0)
    mpc.reset(k0)
    for n in range(1, 4):
        k, status = mpc.update((0.4, -0.3, 0.2, 0.5, -0.6, 0.1), (0.4, -0.3, 0.2, 0.5, -0.6, 0.1),
                               (2.0, -1.0, 0.5, 1.5, -2.5, 0.3))
        assert status == "failed" and k == k0 and mpc.k == k0 and mpc.failures == n
        assert mpc.last_status == "failed" and mpc.last_reason != "solved"
        assert mpc.last_iterations == 10
    log.info("forced failure: OSQP status %r", mpc.last_reason)


def test_solver_exception_keeps_previous_gains():
    mpc = SwitchingGainMpc(CFG)
    mpc.reset((4.0,) * 6)

    def boom():
        raise ValueError("simulated binding error")
    mpc._solve = boom
    k, status = mpc.update((0.1,) * 6, (0.1,) * 6, (1.0,) * 6)
    assert status == "failed" and k == (4.0,) * 6 and mpc.failures == 1
    assert "osqp error" in mpc.last_reason


# ---------------------------------------------------------------- (e) bounds
def test_bounds_always_respected_under_extreme_inputs():
    mpc = SwitchingGainMpc(CFG)
    rng = np.random.default_rng(9)
    seen_min = seen_max = False
    for _ in range(300):
        s = rng.uniform(-50.0, 50.0, 6) * rng.choice([1e-3, 1.0, 10.0])
        sigma = np.clip(s, -1.0, 1.0)
        d = rng.uniform(-100.0, 100.0, 6)
        k, status = mpc.update(tuple(s), tuple(sigma), tuple(d))
        assert status == "solved"
        for i in range(6):
            assert KMIN[i] <= k[i] <= KMAX[i]
            assert all(KMIN[i] <= v <= KMAX[i] for v in mpc.plan[i])
        seen_min |= any(k[i] == KMIN[i] for i in range(6))
        seen_max |= any(k[i] == KMAX[i] for i in range(6))
    assert seen_min and seen_max
    assert KMAX[3] == KMAX[4] == 10.0 and KMAX[0] == 15.0 and KMIN[0] == 1.0     # Table 2


def test_saturated_sigma_reuses_p_and_stays_exact():
    """|s| > β on every channel: σ = ±1 does not change P, which is then not rewritten."""
    mpc = SwitchingGainMpc(CFG)
    rng = np.random.default_rng(4)
    for _ in range(30):
        k_prev = mpc.k
        s = rng.uniform(1.2, 3.0, 6) * rng.choice([-1.0, 1.0], 6)
        sigma = np.sign(s)
        d = rng.uniform(-3.0, 3.0, 6)
        mpc.update(tuple(s), tuple(sigma), tuple(d))
        assert compare_update(mpc, CFG, s, sigma, d, k_prev)[0] <= 1e-4


# ---------------------------------------------------------------- (f) σ = 0
def test_sigma_zero_keeps_the_gain_and_is_well_posed():
    mpc = SwitchingGainMpc(CFG)
    k0 = (5.0, 7.0, 3.0, 4.0, 9.0, 2.0)
    mpc.reset(k0)
    k, status = mpc.update((0.0,) * 6, (0.0,) * 6, (2.0, -3.0, 1.0, 0.5, -1.0, 3.0))
    assert status == "solved"
    assert np.max(np.abs(np.array(k) - k0)) < 1e-6       # k does not act on s: Δk = 0 is optimal
    # σ = 0 on some channels only
    k, status = mpc.update((0.0, 0.5, 0.0, -0.4, 0.0, 0.2), (0.0, 0.5, 0.0, -0.4, 0.0, 0.2),
                           (2.0, 2.0, 1.0, -2.0, -1.0, 3.0))
    assert status == "solved"
    assert abs(k[0] - k0[0]) < 1e-6 and abs(k[2] - k0[2]) < 1e-6 and abs(k[4] - k0[4]) < 1e-6
    assert abs(k[1] - k0[1]) > 1e-3


# ---------------------------------------------------------------- (g) horizons
@pytest.mark.parametrize("n_p,n_c", [(10, 1), (10, 3), (5, 5), (20, 4), (1, 1), (3, 2)])
def test_other_horizons(n_p, n_c):
    cfg = MpcConfig(horizon=n_p, control_horizon=n_c)
    errs, _ = run_random_cases(cfg, 6, seed=n_p * 10 + n_c)
    assert all(len(p) == n_c for p in SwitchingGainMpc(cfg).plan)
    assert errs.max() <= 1e-4


@pytest.mark.parametrize("weights", [dict(mu_s=5.0, mu_k=0.02, sample_time_s=0.05),
                                     dict(mu_s=100.0, mu_k=0.001),            # ill-conditioned P
                                     dict(mu_k=0.001, horizon=50),
                                     dict(mu_s=0.0)])                         # only Δk: k = k_prev
def test_other_weights_and_sample_time(weights):
    cfg = MpcConfig(**weights)
    errs, _ = run_random_cases(cfg, 10, seed=3)
    assert errs.max() <= 1e-4


# ---------------------------------------------------------------- (h) effort variant
def test_effort_variant_lowers_a_saturated_gain():
    s = (0.1,) * 6                   # σ = 0.1 and d̂ = 3: k = d̂/σ = 30 would hold s at zero
    d = (3.0,) * 6
    faithful = SwitchingGainMpc(CFG)
    faithful.reset(tuple(KMAX))      # in the steady state the faithful MPC sits at k_max ...
    k_f, _ = faithful.update(s, s, d)
    assert np.max(np.abs(np.array(k_f) - KMAX)) < 1e-6   # ... and stays there (PAPER_NOTES)
    cfg_e = MpcConfig(variant="effort", mu_effort=0.01)
    effort = SwitchingGainMpc(cfg_e)
    effort.reset(tuple(KMAX))
    k_e, status = effort.update(s, s, d)
    assert status == "solved"
    assert all(ke < kf - 0.3 for ke, kf in zip(k_e, k_f))
    log.info("σ = 0.1, d̂ = 3 from k_max: faithful k = %s, effort k = %s",
             tuple(round(v, 3) for v in k_f), tuple(round(v, 3) for v in k_e))
    err, _ = compare_update(effort, cfg_e, s, s, d, KMAX, effort=True)
    assert err <= 1e-4
    # and the effort variant against the enumeration on random cases
    rng = np.random.default_rng(8)
    for _ in range(10):
        s_, sig_, d_, kp_ = random_case(rng)
        effort.reset(kp_)
        effort.update(s_, sig_, d_)
        assert compare_update(effort, cfg_e, s_, sig_, d_, kp_, effort=True)[0] <= 1e-4


def test_faithful_variant_ignores_mu_effort():
    a = SwitchingGainMpc(MpcConfig(mu_effort=5.0))
    b = SwitchingGainMpc(MpcConfig(mu_effort=0.0))
    s = (0.3, -0.2, 0.1, 0.5, -0.4, 0.05)
    args = (s, s, (1.0, 2.0, -1.0, 0.5, 0.2, -0.3))
    assert a.update(*args) == b.update(*args)
    assert a.plan == b.plan


# ---------------------------------------------------------------- helpers and API
def test_estimate_disturbance_recovers_constant_disturbance():
    d, dt_sub, n_sub = 1.7, 0.01, 10
    s, integral = 0.3, 0.0
    s_then = s
    ks = [(4.0, 0.3), (4.0, 0.25), (5.5, 0.2), (5.5, 0.18), (5.5, 0.1), (6.0, 0.05),
          (6.0, 0.0), (6.0, -0.05), (3.0, -0.1), (3.0, -0.12)]          # (k, σ) held per tick
    for k, sig in ks[:n_sub]:
        s += dt_sub * (d - k * sig)                    # exact: ṡ constant within a tick
        integral += k * sig * dt_sub
    span = n_sub * dt_sub
    assert estimate_disturbance(s, s_then, integral / span, span) == pytest.approx(d, abs=1e-12)
    with pytest.raises(ValueError):
        estimate_disturbance(0.0, 0.0, 0.0, 0.0)


def test_disturbance_smoothing():
    args_s = (0.2, -0.1, 0.3, 0.1, -0.2, 0.05)
    smooth = SwitchingGainMpc(MpcConfig(disturbance_smoothing=0.25))
    plain = SwitchingGainMpc(MpcConfig())
    d1 = (1.0, -1.0, 2.0, 0.5, 0.0, 1.0)
    d2 = (3.0, 1.0, -2.0, 0.5, 2.0, -1.0)
    assert smooth.update(args_s, args_s, d1) == plain.update(args_s, args_s, d1)  # first: as is
    d2_used = tuple(0.25 * b + 0.75 * a for a, b in zip(d1, d2))
    k_s, _ = smooth.update(args_s, args_s, d2)
    k_p, _ = plain.update(args_s, args_s, d2_used)
    assert np.max(np.abs(np.array(k_s) - k_p)) < 1e-9


def test_public_api_path_gives_the_same_gains():
    fast, slow = SwitchingGainMpc(CFG), SwitchingGainMpc(CFG, use_bindings=False)
    assert fast.uses_bindings and not slow.uses_bindings
    rng = np.random.default_rng(12)
    for _ in range(30):
        s, sigma, d, _ = random_case(rng)
        kf, sf = fast.update(s, sigma, d)
        ks, ss = slow.update(s, sigma, d)
        assert sf == ss == "solved" and kf == ks and fast.plan == slow.plan
        assert fast.last_iterations == slow.last_iterations


def test_reset_and_counters():
    mpc = SwitchingGainMpc(CFG)
    assert mpc.k == tuple(KMIN) and mpc.last_status == "reset" and mpc.failures == mpc.solves == 0
    mpc.update((0.5,) * 6, (0.5,) * 6, (2.0,) * 6)
    mpc.update((math.nan,) * 6, (0.5,) * 6, (2.0,) * 6)
    assert mpc.solves == 1 and mpc.failures == 1
    mpc.reset((0.0, 20.0, 5.0, 12.0, 3.0, 1.0))             # clipped to the bounds of eq. 35
    assert mpc.k == (1.0, 15.0, 5.0, 10.0, 3.0, 1.0)
    assert mpc.plan == tuple((v, v) for v in mpc.k)
    assert mpc.solves == mpc.failures == 0
    with pytest.raises(ValueError):
        mpc.reset((1.0, math.nan, 1.0, 1.0, 1.0, 1.0))
    with pytest.raises(ValueError):
        mpc.reset((1.0,) * 5)


def test_config_validation():
    with pytest.raises(ValueError, match="mu_effort"):
        MpcConfig(variant="effort", mu_effort=0.0)
    with pytest.raises(ValueError):
        MpcConfig(horizon=2, control_horizon=3)
    with pytest.raises(ConfigError, match="mpc.osqp.adaptive_rho_interval"):
        load_mapping(MpcConfig, {"osqp": {"adaptive_rho_interval": -1}}, "test.yaml", prefix="mpc")
    with pytest.raises(ConfigError, match="unknown key"):
        load_mapping(MpcConfig, {"osqp": {"polishing": True}}, "test.yaml")
    with pytest.raises(ConfigError, match="mu_k"):
        load_mapping(MpcConfig, {"mu_k": 0.0}, "test.yaml")
    cfg = load_mapping(MpcConfig, {"variant": "effort", "osqp": {"warm_start": False}}, "test.yaml")
    assert cfg.mu_effort > 0.0 and not cfg.osqp.warm_start
    assert SwitchingGainMpc(cfg).update((0.1,) * 6, (0.1,) * 6, (0.5,) * 6)[1] == "solved"


# ---------------------------------------------------------------- closed loop: accuracy + timing
def closed_loop_inputs(n, seed):
    """s drifting smoothly (as between two MPC updates in closed loop), σ = sat(s), d̂ slowly
    varying in [−3, 3]."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(-1.0, 1.0, 6)
    out = []
    for t in range(n):
        s = np.clip(s + 0.03 * rng.normal(size=6), -2.0, 2.0)
        d = 3.0 * np.sin(0.01 * t + np.arange(6))
        out.append((tuple(s.tolist()), tuple(np.clip(s, -1.0, 1.0).tolist()), tuple(d.tolist())))
    return out


@pytest.mark.slow                # long: not in make test-fast
def test_closed_loop_sequence_accuracy_and_benchmark():
    """Benchmark (logged, not asserted: target median ≤ 60 µs on the 2-core VM) and accuracy along
    a warm-started closed-loop-like sequence (asserted: 1e-4 against the KKT enumeration)."""
    mpc = SwitchingGainMpc(CFG)
    inputs = closed_loop_inputs(2500, seed=1)
    for x in inputs[:300]:                         # warm-up
        mpc.update(*x)
    times, iters, worst = [], [], 0.0
    pc = time.perf_counter_ns
    for n, x in enumerate(inputs[300:]):
        k_prev = mpc.k
        t0 = pc()
        k, status = mpc.update(*x)
        times.append(pc() - t0)
        assert status == "solved"
        iters.append(mpc.last_iterations)
        if n % 5 == 0:
            worst = max(worst, compare_update(mpc, CFG, *x, k_prev)[0])
    t_us = np.array(times) / 1e3
    log.info("MPC update (6 channels, N_p=%d, N_c=%d): median %.1f µs, p99 %.1f µs, max %.1f µs; "
             "iterations median %d, p99 %d, max %d; max error vs KKT %.2e",
             CFG.horizon, CFG.control_horizon, np.median(t_us), np.percentile(t_us, 99), t_us.max(),
             np.median(iters), np.percentile(iters, 99), max(iters), worst)
    assert worst <= 1e-4
    assert mpc.failures == 0


# ---------------------------------------------------------------- variant 'moving' (mpfismc_bl_plus)
BETA = (1.0, 0.5, 2.0, 1.0, 1.5, 0.8)


def _simulate_plan(s0, d, plan, beta, ts, n_p, nsub):
    """ṡ = d − k·sat(s/β) with the plan held per step (k[j] = plan[min(j, N_c − 1)]), Euler substeps:
    written out here independently of the module."""
    out = [s0]
    x = s0
    h = ts / nsub
    for j in range(n_p):
        k = plan[min(j, len(plan) - 1)]
        for _ in range(nsub):
            x += h * (d - k * max(-1.0, min(1.0, x / beta)))
        out.append(x)
    return out


def test_moving_prediction_and_its_sensitivities_against_finite_differences():
    cfg = MpcConfig(variant="moving", mu_effort=0.01)
    mpc = SwitchingGainMpc(cfg, beta=BETA)
    for s0, d, k, beta in ((0.3, 0.5, 4.0, 1.0), (2.5, -1.0, 12.0, 1.0), (-0.1, 1.3, 9.0, 0.5)):
        ss, gg = mpc.predict_moving(s0, d, k, beta)
        ref = _simulate_plan(s0, d, [k, k], beta, cfg.sample_time_s, cfg.horizon, cfg.substeps)
        assert ss == pytest.approx(ref, abs=1e-12)
        for m in range(cfg.control_horizon):
            plan = [k, k]
            plan[m] += 1e-6
            fd = [(a - b) / 1e-6 for a, b in zip(_simulate_plan(s0, d, plan, beta, cfg.sample_time_s, cfg.horizon,
                                                                cfg.substeps), ref)]
            assert [row[m] for row in gg] == pytest.approx(fd, abs=1e-4)


def test_moving_equals_the_frozen_model_when_sigma_stays_saturated():
    """|s| beyond β over the whole horizon: σ = ±1 throughout, the moving model is the frozen one
    (with the same effort weight, large enough that the gains are interior): the same plan."""
    frozen = SwitchingGainMpc(MpcConfig(variant="effort", mu_effort=1.0))
    moving = SwitchingGainMpc(MpcConfig(variant="moving", mu_effort=1.0, substeps=1), beta=(1.0,) * 6)
    s = (9.0, -8.0, 10.0, 9.5, -9.0, 8.5)
    sig = tuple(1.0 if v > 0 else -1.0 for v in s)
    d = (1.0, -0.5, 0.3, 0.0, 0.2, -0.1)
    kf, _ = frozen.update(s, sig, d)
    km, _ = moving.update(s, sig, d)
    flat = [v for p in frozen.plan for v in p]
    assert all(1.5 < v < 9.5 for v in flat)                      # interior: the bounds do not decide
    for ch in range(6):                                          # and σ did stay saturated
        ss, _ = moving.predict_moving(s[ch], d[ch], moving.plan[ch][0], 1.0)
        assert min(abs(v) for v in ss) > 1.0
    assert km == pytest.approx(kf, abs=1e-6)
    assert [v for p in moving.plan for v in p] == pytest.approx(flat, abs=1e-6)


@pytest.mark.slow                # long: not in make test-fast
def test_moving_plan_is_the_optimum_of_its_linearised_cost():
    """The QP's plan against a brute-force grid over (k[0], k[1]) of the linearised cost built here
    from the module's s̄ and G (the QP's assembly, the bounds and OSQP are what is checked)."""
    cfg = MpcConfig(variant="moving", mu_effort=0.01)
    mpc = SwitchingGainMpc(cfg, beta=BETA)
    s = (0.4, -0.2, 0.9, 0.05, -0.3, 0.2)
    d = (1.0, -0.5, 2.0, 0.3, 0.0, -0.4)
    k_prev = mpc.k
    mpc.update(s, tuple(max(-1, min(1, a / b)) for a, b in zip(s, BETA)), d)
    lo, hi = cfg.k_min(), cfg.k_max.as_tuple()
    for ch in range(6):
        ss, gg = mpc.predict_moving(s[ch], d[ch], k_prev[ch], BETA[ch])

        def cost(k0, k1):
            """The linearised cost; scalars or arrays (the grid as one array expression)."""
            plan = (k0, k1)
            sj = [ss[j] + sum(gg[j][m] * (plan[m] - k_prev[ch]) for m in range(2)) for j in range(1, len(ss))]
            w = [1.0, cfg.horizon - 1.0]
            return (cfg.mu_s * sum(v * v for v in sj) + cfg.mu_k * ((k0 - k_prev[ch]) ** 2 + (k1 - k0) ** 2)
                    + cfg.mu_effort * (w[0] * k0 * k0 + w[1] * k1 * k1))
        grid = np.linspace(lo[ch], hi[ch], 281)
        c = cost(grid[:, None], grid[None, :])
        i, j = np.unravel_index(np.argmin(c), c.shape)
        assert mpc.plan[ch] == pytest.approx((grid[i], grid[j]), abs=(hi[ch] - lo[ch]) / 280 + 1e-6)
        assert cost(*mpc.plan[ch]) <= c.min() + 1e-9


def test_moving_needs_beta():
    with pytest.raises(ValueError, match="beta"):
        SwitchingGainMpc(MpcConfig(variant="moving"))
