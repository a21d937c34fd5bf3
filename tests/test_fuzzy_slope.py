"""Fuzzy slopes λ_φ, λ_θ (Table 1): the lookup table against scikit-fuzzy, and both against values
computed by hand from the centroid of the clipped output triangles."""
import logging
import math
import random
import time

import numpy as np
import pytest

from fc_companion.config import ConfigError, FuzzyConfig, load_mapping
from fc_companion.control.fuzzy_slope import FuzzySlope, compute_table, table_grid, table_key

log = logging.getLogger(__name__)

CFG = FuzzyConfig()
EMAX = CFG.error_max_rad


@pytest.fixture(scope="module")
def slope():
    return FuzzySlope(CFG)


def clipped_area(h):
    """Area of a unit-height triangle of half-width 1 clipped at height h: 1 − (1 − h)²."""
    return h * (2.0 - h)


def by_hand(e, emax=EMAX, lam_s=1.0, lam_l=3.0):
    """Centroid of max(min(Z, S), min(P or N, L)) when S and L do not overlap (λ_L − λ_S ≥ 2w):
    the union is two disjoint symmetric trapezoids centred on λ_S and λ_L, so its centroid is the
    area-weighted mean of λ_S and λ_L (the half-width w scales both areas alike and cancels)."""
    u = min(abs(e), emax) / emax        # membership of P (or N); Z = 1 − u
    a_s, a_l = clipped_area(1.0 - u), clipped_area(u)
    return (lam_s * a_s + lam_l * a_l) / (a_s + a_l)


def interpolation_bound(cfg, lam_s, lam_l):
    """max|λ''|·h²/8: the error of linear interpolation between table nodes h apart."""
    e = np.linspace(-cfg.error_max_rad, cfg.error_max_rad, 400001)
    u = np.abs(e) / cfg.error_max_rad                  # by_hand(), vectorised
    a_s, a_l = clipped_area(1.0 - u), clipped_area(u)
    lam = (lam_s * a_s + lam_l * a_l) / (a_s + a_l)
    de = e[1] - e[0]
    d2 = np.abs(np.diff(lam, 2)) / de**2
    d2[len(d2) // 2 - 2:len(d2) // 2 + 2] = 0.0     # the kink at e = 0 is a table node
    h = 2 * cfg.error_max_rad / (cfg.table_points - 1)
    return float(d2.max()) * h * h / 8.0


def textbook_system(emax, lam_s, lam_l, w, n=2001):
    """The Table 1 system written out here with scikit-fuzzy, independently of the module."""
    import skfuzzy as fuzz
    from skfuzzy import control as ctrl
    e = ctrl.Antecedent(np.linspace(-emax, emax, n), "e")
    lam = ctrl.Consequent(np.linspace(lam_s - w, lam_l + w, n), "lam", defuzzify_method="centroid")
    e["N"] = fuzz.trimf(e.universe, [-emax, -emax, 0])
    e["Z"] = fuzz.trimf(e.universe, [-emax, 0, emax])
    e["P"] = fuzz.trimf(e.universe, [0, emax, emax])
    lam["S"] = fuzz.trimf(lam.universe, [lam_s - w, lam_s, lam_s + w])
    lam["L"] = fuzz.trimf(lam.universe, [lam_l - w, lam_l, lam_l + w])
    rules = [ctrl.Rule(e["P"], lam["L"]), ctrl.Rule(e["N"], lam["L"]), ctrl.Rule(e["Z"], lam["S"])]
    return ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules))


def test_table_matches_scikit_fuzzy_at_random_points(slope):
    rng = random.Random(7)
    xs = [rng.uniform(-EMAX, EMAX) for _ in range(250)]
    sim = textbook_system(EMAX, 1.0, 3.0, 1.0)
    sim.input["e"] = np.array(xs)
    sim.compute()
    ref = np.asarray(sim.output["lam"])
    got = np.array([slope(x) for x in xs])
    # Table spacing h = 0.4/800 = 5e-4 rad and max|λ''| = 20/e_max² = 500 rad⁻² (at |e| → 0 and
    # e_max) give an interpolation error ≤ 500·h²/8 ≈ 1.6e-5; scikit-fuzzy itself is exact here
    # to ~1e-13 (the triangles' breakpoints lie on its universe grid).
    tol = interpolation_bound(CFG, 1.0, 3.0) + 1e-9
    assert tol < 2e-5
    err = np.abs(got - ref)
    log.info("table vs scikit-fuzzy: max error %.2e at %d points (bound %.2e)", err.max(), len(xs), tol)
    assert err.max() <= tol
    # the module's own scikit-fuzzy path agrees with the textbook system
    for x, r in list(zip(xs, ref))[:20]:
        assert slope.reference(x) == pytest.approx(r, abs=1e-10)


def test_hand_computed_values(slope):
    # e = 0: Z = 1, N = P = 0 → only S, unclipped → centroid λ_S
    assert slope(0.0) == pytest.approx(1.0, abs=1e-12)
    # e = ±e_max: P (N) = 1, Z = 0 → only L → λ_L
    assert slope(EMAX) == pytest.approx(3.0, abs=1e-12)
    assert slope(-EMAX) == pytest.approx(3.0, abs=1e-12)
    # e = e_max/2: Z = P = 0.5 → S and L both clipped at 0.5, mirror images about 2 → λ = 2
    assert slope(EMAX / 2) == pytest.approx(2.0, abs=1e-12)
    # e = e_max/4: Z = 0.75, P = 0.25. Areas (w = 1): S clipped at 0.75 → 0.75·1.25 = 0.9375,
    # L clipped at 0.25 → 0.25·1.75 = 0.4375; centroids 1 and 3 → (0.9375 + 3·0.4375)/1.375 = 18/11
    assert slope(EMAX / 4) == pytest.approx(18.0 / 11.0, abs=1e-12)
    assert slope.reference(EMAX / 4) == pytest.approx(18.0 / 11.0, abs=1e-10)
    # e = −3e_max/4: Z = 0.25, N = 0.75 → (0.4375 + 3·0.9375)/1.375 = 26/11
    assert slope(-0.75 * EMAX) == pytest.approx(26.0 / 11.0, abs=1e-12)
    # between nodes, within the interpolation bound
    tol = interpolation_bound(CFG, 1.0, 3.0) + 1e-12
    for e in (0.0123, -0.0771, 0.19991, 0.00013):
        assert slope(e) == pytest.approx(by_hand(e), abs=tol)
        assert slope.reference(e) == pytest.approx(by_hand(e), abs=1e-10)


def test_hand_computed_values_other_configuration():
    cfg = FuzzyConfig(error_max_rad=0.5, lambda_small=2.0, lambda_large=6.0, output_halfwidth=1.5,
                      table_points=401)
    f = FuzzySlope(cfg)
    tol = interpolation_bound(cfg, 2.0, 6.0) + 1e-9
    for e in np.linspace(-0.6, 0.6, 61):
        want = by_hand(e, 0.5, 2.0, 6.0)
        assert f(e) == pytest.approx(want, abs=tol)
        assert f.reference(e) == pytest.approx(want, abs=1e-9)


def test_symmetric_and_monotone_in_abs_error(slope):
    rng = random.Random(3)
    for _ in range(500):
        e = rng.uniform(-0.3, 0.3)
        assert slope(e) == pytest.approx(slope(-e), abs=1e-12)
    t = slope.table
    mid = len(t) // 2
    assert all(b >= a for a, b in zip(t[mid:], t[mid + 1:]))
    assert all(b <= a for a, b in zip(t[:mid], t[1:mid + 1]))
    es = np.linspace(0.0, 0.25, 2001)
    lam = [slope(e) for e in es]
    assert all(b >= a - 1e-15 for a, b in zip(lam, lam[1:]))
    assert min(t) == pytest.approx(1.0) and max(t) == pytest.approx(3.0)


def test_inputs_beyond_the_universe_are_clipped(slope):
    for e in (0.2000001, 0.3, 1.0, 50.0, math.inf):
        assert slope(e) == slope(EMAX)
        assert slope(-e) == slope(-EMAX)
    assert slope.reference(0.7) == pytest.approx(3.0, abs=1e-12)
    assert slope.reference(-0.7) == pytest.approx(3.0, abs=1e-12)
    assert math.isnan(slope(math.nan))
    assert math.isnan(slope.reference(math.nan))


def test_from_table_is_the_same_function_without_building(slope):
    table = slope.table
    g = FuzzySlope.from_table(CFG, table)
    assert g._system is None                     # nothing built until reference() is called
    rng = random.Random(11)
    for _ in range(200):
        e = rng.uniform(-0.25, 0.25)
        assert g(e) == slope(e)
    assert g.reference(0.05) == pytest.approx(18.0 / 11.0, abs=1e-10)
    with pytest.raises(ValueError, match="points"):
        FuzzySlope.from_table(CFG, table[:-1])
    with pytest.raises(ValueError, match="finite"):
        FuzzySlope.from_table(CFG, (math.nan,) + table[1:])
    with pytest.raises(ValueError, match="universe"):
        FuzzySlope.from_table(CFG, (7.0,) + table[1:])


def test_compute_table_is_the_grid_of_the_simulation():
    cfg = FuzzyConfig(table_points=21)
    grid = table_grid(cfg)
    assert len(grid) == 21 and grid[0] == -EMAX and grid[10] == 0.0 and grid[-1] == EMAX
    table = compute_table(cfg)
    for e, lam in zip(grid, table):
        assert lam == pytest.approx(by_hand(e), abs=1e-10)
    # The triangles' breakpoints are always on the universes, so a coarse universe is exact too
    # (this is why universe_points defaults to 201 rather than thousands).
    coarse = compute_table(FuzzyConfig(table_points=21, universe_points=11))
    assert np.max(np.abs(np.array(coarse) - np.array(table))) < 1e-12
    assert table_key(cfg) != table_key(FuzzyConfig(table_points=23))


def test_config_validation():
    with pytest.raises(ValueError):
        FuzzyConfig(lambda_small=3.0, lambda_large=3.0)
    with pytest.raises(ValueError):
        FuzzyConfig(lambda_small=0.5, output_halfwidth=1.0)
    with pytest.raises(ValueError, match="odd"):
        FuzzyConfig(table_points=800)
    with pytest.raises(ConfigError, match="table_points"):
        load_mapping(FuzzyConfig, {"table_points": 5}, "test.yaml")
    with pytest.raises(ConfigError, match="error_max_rad"):
        load_mapping(FuzzyConfig, {"error_max_rad": -0.1}, "test.yaml")
    with pytest.raises(ConfigError, match="odd"):
        load_mapping(FuzzyConfig, {"table_points": 100}, "test.yaml")


def test_lookup_benchmark(slope):
    """Benchmark, not an assertion on time: the hot-path lookup (target ≤ 2 µs)."""
    rng = random.Random(5)
    xs = [rng.uniform(-0.25, 0.25) for _ in range(1000)]
    f = slope
    best = math.inf
    for _ in range(20):
        t0 = time.perf_counter_ns()
        for x in xs:
            f(x)
        best = min(best, (time.perf_counter_ns() - t0) / len(xs))
    log.info("fuzzy slope lookup: %.3f µs per call (best of 20 × 1000)", best / 1e3)
    assert best > 0.0
