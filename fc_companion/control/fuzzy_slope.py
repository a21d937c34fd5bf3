"""Fuzzy sliding slopes λ_φ, λ_θ (Table 1), defined and evaluated with scikit-fuzzy.

§3's text names λ_θ and λ_ψ, but Table 1 and §4 schedule λ_φ and λ_θ: one system, applied to the
φ error and to the θ error (PAPER_NOTES). The paper gives the rules (Table 1) but not the membership
functions (Fig. 4 has no numbers);
PAPER_NOTES fixes them, all from ``FuzzyConfig``:
  * input e (the φ or θ error, rad) on [−e_max, e_max] with triangles
    N = trimf(−e_max, −e_max, 0), Z = trimf(−e_max, 0, e_max), P = trimf(0, e_max, e_max);
  * output λ on [λ_S − w, λ_L + w] with S = trimf(λ_S − w, λ_S, λ_S + w),
    L = trimf(λ_L − w, λ_L, λ_L + w) (w = output_halfwidth);
  * rules P → L, N → L, Z → S; Mamdani inference (min implication, max aggregation) and centroid
    defuzzification, scikit-fuzzy's defaults.
Hence λ(0) = λ_S, λ(±e_max) = λ_L, and λ(e) = λ(−e). Inputs beyond the universe are clipped to it
(|e| > e_max gives λ_L), as scikit-fuzzy's ``clip_to_bounds`` does; NaN gives NaN.

With λ_L − λ_S ≥ 2w (the defaults: supports [0, 2] and [2, 4] touch at one point) the clipped sets
do not overlap and the centroid has a closed form, u = |e|/e_max:
    λ = (λ_S·a(1 − u) + λ_L·a(u)) / (a(1 − u) + a(u)),   a(h) = h·(2 − h)  (area of a clipped
triangle over w), which tests/test_fuzzy_slope.py uses as an answer independent of scikit-fuzzy.

A ``ControlSystemSimulation`` costs ~1–5 ms a call, too slow for the 100 Hz loop: :func:`compute_table`
evaluates it on ``table_points`` equally spaced errors over the universe (odd, so e = 0, where
λ(|e|) has its kink, is a node) and :class:`FuzzySlope` interpolates that table linearly with plain
floats (no numpy). scikit-fuzzy (import ~1 s) is imported only when a system is built.
"""
from __future__ import annotations

import math
from typing import Sequence

from ..config import FuzzyConfig

__all__ = ["FuzzySlope", "build_system", "compute_table", "table_key", "table_grid"]

_INPUT, _OUTPUT = "error", "lam"
TABLE_FORMAT = 1          # bump when the meaning of a table changes (cache key)


def table_grid(cfg: FuzzyConfig) -> list[float]:
    """The errors (rad) at which the table holds λ: ``table_points`` from −e_max to e_max."""
    n, e = cfg.table_points, cfg.error_max_rad
    h = 2.0 * e / (n - 1)
    grid = [-e + i * h for i in range(n)]
    grid[n // 2] = 0.0        # exact node at the kink (n is odd)
    grid[-1] = e
    return grid


def table_key(cfg: FuzzyConfig) -> tuple:
    """Everything a table depends on, for a cache of tables computed by :func:`compute_table`."""
    return (TABLE_FORMAT, cfg.error_max_rad, cfg.lambda_small, cfg.lambda_large,
            cfg.output_halfwidth, cfg.table_points, cfg.universe_points)


def build_system(cfg: FuzzyConfig):
    """The scikit-fuzzy ``ControlSystem`` of Table 1 (imports scikit-fuzzy: ~1 s the first time)."""
    import numpy as np
    import skfuzzy as fuzz
    from skfuzzy import control as ctrl

    e, lam_s, lam_l, w = cfg.error_max_rad, cfg.lambda_small, cfg.lambda_large, cfg.output_halfwidth
    # Universes: equally spaced, plus the breakpoints of every triangle, so that the sampled
    # (piecewise-linear) membership functions are the triangles exactly whatever universe_points is.
    u_in = np.union1d(np.linspace(-e, e, cfg.universe_points), [-e, 0.0, e])
    lo, hi = lam_s - w, lam_l + w
    u_out = np.union1d(np.linspace(lo, hi, cfg.universe_points),
                       [lo, lam_s, lam_s + w, lam_l - w, lam_l, hi])
    err = ctrl.Antecedent(u_in, _INPUT)
    lam = ctrl.Consequent(u_out, _OUTPUT, defuzzify_method="centroid")
    err["N"] = fuzz.trimf(u_in, [-e, -e, 0.0])
    err["Z"] = fuzz.trimf(u_in, [-e, 0.0, e])
    err["P"] = fuzz.trimf(u_in, [0.0, e, e])
    lam["S"] = fuzz.trimf(u_out, [lo, lam_s, lam_s + w])
    lam["L"] = fuzz.trimf(u_out, [lam_l - w, lam_l, hi])
    rules = [ctrl.Rule(err["P"], lam["L"]), ctrl.Rule(err["N"], lam["L"]), ctrl.Rule(err["Z"], lam["S"])]
    return ctrl.ControlSystem(rules)


def _simulation(system):
    from skfuzzy import control as ctrl
    # cache=False: every input is new here; clip_to_bounds: inputs beyond the universe are clipped.
    return ctrl.ControlSystemSimulation(system, clip_to_bounds=True, cache=False)


def compute_table(cfg: FuzzyConfig, system=None) -> tuple[float, ...]:
    """λ at every point of :func:`table_grid`, from scikit-fuzzy's ``ControlSystemSimulation``
    (one array evaluation; ~1–3 s for the default 801 points). Pure: no files."""
    import numpy as np
    sim = _simulation(system if system is not None else build_system(cfg))
    sim.input[_INPUT] = np.array(table_grid(cfg))
    sim.compute()
    return tuple(float(v) for v in np.asarray(sim.output[_OUTPUT]).ravel())


class FuzzySlope:
    """λ(e) of Table 1. ``slope(e_rad)`` interpolates the precomputed table (hot path, pure Python);
    :meth:`reference` runs scikit-fuzzy itself (slow, for tests and checks)."""

    def __init__(self, cfg: FuzzyConfig, table: Sequence[float] | None = None):
        """Build the scikit-fuzzy system and its table, or take ``table`` (from
        :func:`compute_table` with the same configuration, e.g. cached by a daemon)."""
        self.cfg = cfg
        self._system = None
        if table is None:
            self._system = build_system(cfg)
            table = compute_table(cfg, self._system)
        n = cfg.table_points
        if len(table) != n:
            raise ValueError(f"table has {len(table)} points, the configuration asks for {n}")
        lo, hi = cfg.lambda_small - cfg.output_halfwidth, cfg.lambda_large + cfg.output_halfwidth
        t = [float(v) for v in table]
        if not all(math.isfinite(v) and lo <= v <= hi for v in t):
            raise ValueError(f"table values must be finite and within the output universe [{lo}, {hi}]")
        self._sim = None
        self._table = t
        self._diff = [b - a for a, b in zip(t, t[1:])] + [0.0]
        self._emax = cfg.error_max_rad
        self._inv_h = (n - 1) / (2.0 * cfg.error_max_rad)
        self._last = float(n - 1)
        self._first_value, self._last_value = t[0], t[-1]

    @classmethod
    def from_table(cls, cfg: FuzzyConfig, table: Sequence[float]) -> "FuzzySlope":
        """A slope function from a table computed earlier by :func:`compute_table` (no scikit-fuzzy
        import until :meth:`reference` is called)."""
        return cls(cfg, table)

    @property
    def table(self) -> tuple[float, ...]:
        return tuple(self._table)

    def __call__(self, e_rad: float) -> float:
        """λ for the angle error ``e_rad``: linear interpolation in the table; clipped to the
        universe beyond ±e_max; NaN in, NaN out."""
        x = (e_rad + self._emax) * self._inv_h
        if x <= 0.0:
            return self._first_value
        if x >= self._last:
            return self._last_value
        try:
            i = int(x)
        except ValueError:            # NaN
            return math.nan
        return self._table[i] + (x - i) * self._diff[i]

    def reference(self, e_rad: float) -> float:
        """λ from scikit-fuzzy's ``ControlSystemSimulation`` (~ms; builds the system on first use).
        Clipped to the universe like :meth:`__call__`."""
        if math.isnan(e_rad):
            return math.nan
        if self._sim is None:
            if self._system is None:
                self._system = build_system(self.cfg)
            self._sim = _simulation(self._system)
        e = min(max(float(e_rad), -self._emax), self._emax)
        self._sim.input[_INPUT] = e
        self._sim.compute()
        return float(self._sim.output[_OUTPUT])
