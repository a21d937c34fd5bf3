"""``fc-companion bench``: figures of the in-process controller and experiment (a benchmark, not a test).

Reports the paper scenario's real-time factor, the controller's ``update`` time on ticks without an
MPC solve, the 6-channel MPC update time (in the flight, and back to back on the flight's own inputs
with OSQP's share split out: its solve, its update of P and q, and the Python around them), the
fuzzy lookup time and the plant's chunk time. The VM is shared and noisy: medians and p99 over many
samples, best-of-N for whole runs. Every figure with a target is a :class:`benchreport.Figure`
(printed ✓/✗, JSON ``{"value", "target", "met"}``); a missed target is reported, never an error.
"""
from __future__ import annotations

import logging
import os
import platform
import random
import time

import numpy as np

from ..analysis import indices
from .report import Figure
from ..inprocess import ScenarioConfig, fly, plant_chunk_timing

log = logging.getLogger(__name__)


class TimedMpc:
    """Wraps the switching-gain MPC and times each ``update`` (the wrapper owns the clock, the pure
    MPC does not); keeps the inputs for a back-to-back replay."""

    def __init__(self, inner):
        self.inner = inner
        self.ns: list[int] = []
        self.inputs: list[tuple] = []

    def update(self, *args):
        self.inputs.append(tuple(tuple(a) for a in args))
        t0 = time.perf_counter_ns()
        out = self.inner.update(*args)
        self.ns.append(time.perf_counter_ns() - t0)
        return out

    def __getattr__(self, name):
        return getattr(self.inner, name)


class _Timed:
    """A callable timed on each call (ns appended to ``ns``)."""

    def __init__(self, fn, ns: list):
        self.fn, self.ns = fn, ns

    def __call__(self, *a, **kw):
        t0 = time.perf_counter_ns()
        out = self.fn(*a, **kw)
        self.ns.append(time.perf_counter_ns() - t0)
        return out


def replay_mpc(cfg, inputs: list[tuple]) -> dict:
    """The same MPC inputs back to back (caches warm): what the update costs without the 10 ms of
    other work between two updates of a flight, split per update into OSQP's own calls — its solve
    (with the read of status and solution) and its update of the data (P's values, rewritten only
    when σ² changed, and q) — and the Python of ``update`` around them (total minus those)."""
    from ..control.gains_mpc import SwitchingGainMpc
    mpc = SwitchingGainMpc(cfg)
    calls: dict[str, list[int]] = {"solve": [], "q": [], "P": []}
    # the MPC's three OSQP entry points (chosen once by its _bind) wrapped by the bench, which owns the clock
    mpc._solve = _Timed(mpc._solve, calls["solve"])
    mpc._update_q = _Timed(mpc._update_q, calls["q"])
    mpc._update_px = _Timed(mpc._update_px, calls["P"])
    total, solve, update, around, iters = [], [], [], [], []
    rewrote_p = 0
    for args in inputs:
        mark = {k: len(v) for k, v in calls.items()}
        t0 = time.perf_counter_ns()
        mpc.update(*args)
        t = time.perf_counter_ns() - t0
        part = {k: sum(v[mark[k]:]) for k, v in calls.items()}
        rewrote_p += len(calls["P"]) > mark["P"]
        total.append(t)
        solve.append(part["solve"])
        update.append(part["q"] + part["P"])
        around.append(t - part["solve"] - part["q"] - part["P"])
        iters.append(mpc.last_iterations)
    us = lambda v: indices.timing_stats(np.asarray(v) / 1e3)  # noqa: E731
    out = us(total)
    out["osqp_iterations_median"] = float(np.median(iters)) if iters else float("nan")
    out["osqp_solve_us"] = us(solve)
    out["osqp_update_us"] = us(update)
    out["python_around_osqp_us"] = us(around)
    out["updates_rewriting_P"] = rewrote_p
    return out


def bench_fuzzy(fuzzy, n_batches: int = 200, batch: int = 1000) -> dict:
    rng = random.Random(1)
    emax = fuzzy.cfg.error_max_rad if hasattr(fuzzy, "cfg") else 0.2
    es = [rng.uniform(-1.5 * emax, 1.5 * emax) for _ in range(batch)]
    per_call = []
    for _ in range(n_batches):
        t0 = time.perf_counter_ns()
        for e in es:
            fuzzy(e)
        per_call.append((time.perf_counter_ns() - t0) / batch / 1e3)
    return indices.timing_stats(per_call)


def run_bench(sc: ScenarioConfig, repeats: int = 5) -> dict:
    from ..control.fuzzy_slope import FuzzySlope
    from ..control.gains_mpc import SwitchingGainMpc
    t0 = time.perf_counter()
    fuzzy = FuzzySlope(sc.controller.fuzzy)
    fuzzy_build_s = time.perf_counter() - t0
    # warm-up (numba cache load, first allocations) on a short stretch
    fly(sc, "mpfismc_bl", fuzzy=fuzzy)
    walls, upd, mpc_ns, mpc_inputs = [], [], [], []
    for r in range(repeats):
        timed = TimedMpc(SwitchingGainMpc(sc.controller.mpc))
        rec = fly(sc, "mpfismc_bl", fuzzy=fuzzy, mpc=timed)
        if rec.status != "ok":
            raise RuntimeError(f"benchmark flight failed: {rec.reason}")
        walls.append(rec.wall_s)
        upd.append(rec.update_us[~rec.mpc_solved])
        mpc_ns.extend(timed.ns)
        mpc_inputs = timed.inputs
        log.info("bench run %d/%d: %.3f s wall for %.0f s flown", r + 1, repeats, rec.wall_s, sc.trajectory.duration_s)
    duration = sc.trajectory.duration_s
    best = min(walls)
    out = {
        "scenario": sc.name,
        "scenario_duration_s": duration,
        "scenario_wall_s": {"best": best, "median": float(np.median(walls)), "runs": walls},
        "scenario_realtime_factor": duration / best,
        "scenario_realtime_factor_median": duration / float(np.median(walls)),
        "controller_update_us": indices.timing_stats(np.concatenate(upd)),
        "mpc_update_us": indices.timing_stats(np.asarray(mpc_ns) / 1e3),
        "mpc_update_back_to_back_us": replay_mpc(sc.controller.mpc, mpc_inputs),
        "fuzzy_us": bench_fuzzy(fuzzy),
        "fuzzy_table_build_s": fuzzy_build_s,
        "plant_chunk_us": plant_chunk_timing(sc),
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "platform": platform.platform()},
    }
    return out


def machine_load() -> dict:
    """The machine's state when measuring (the figures depend on it): CPUs, load averages."""
    try:
        la = os.getloadavg()
    except OSError:
        la = (float("nan"),) * 3
    return {"cpus": os.cpu_count(), "loadavg_1_5_15": [round(x, 2) for x in la]}


def bench_figures(res: dict) -> list[Figure]:
    """The in-process figures with their targets (docs/benchmarks.md)."""
    cu, mu, fu, pu = res["controller_update_us"], res["mpc_update_us"], res["fuzzy_us"], res["plant_chunk_us"]
    b2b = res["mpc_update_back_to_back_us"]
    sv, up, ar = b2b["osqp_solve_us"], b2b["osqp_update_us"], b2b["python_around_osqp_us"]
    w = res["scenario_wall_s"]
    return [
        Figure("scenario_realtime_factor", f"paper scenario in-process ({res['scenario_duration_s']:.0f} s, 1 kHz plant, "
               "100 Hz control), best of runs", res["scenario_realtime_factor"], "x", ">=", 100,
               note=f"{w['best']:.3f} s wall; median {res['scenario_realtime_factor_median']:.0f}x"),
        Figure("controller_update_us.median", "controller update without an MPC solve, median", cu["median"], "us",
               "<=", 30, note=f"p99 {cu['p99']:.1f} us"),
        Figure("mpc_update_us.median", "6-channel MPC update in the flight, median", mu["median"], "us", "<=", 60,
               note=f"p99 {mu['p99']:.1f} us"),
        Figure("mpc_update_back_to_back_us.median", "6-channel MPC update back to back, same inputs, median",
               b2b["median"], "us",
               note=f"= OSQP solve {sv['median']:.1f} + OSQP update of P, q {up['median']:.1f} + Python "
                    f"{ar['median']:.1f} us (medians)"),
        Figure("osqp_solve_us.median", "  OSQP's own solve, median", sv["median"], "us",
               note=f"{b2b['osqp_iterations_median']:.0f} ADMM iterations"),
        Figure("osqp_update_us.median", "  OSQP's update of P and q, median", up["median"], "us",
               note=f"P rewritten in {b2b['updates_rewriting_P']} of {b2b['count']} updates"),
        Figure("mpc_python_us.median", "  Python around OSQP in update, median", ar["median"], "us"),
        Figure("fuzzy_us.median", "fuzzy slope lookup, median", fu["median"], "us", "<=", 2,
               note=f"p99 {fu['p99']:.2f} us"),
        Figure("plant_chunk_us.median", f"plant chunk ({pu['steps_per_chunk']} RK4 steps), median", pu["median"], "us",
               note=f"p99 {pu['p99']:.1f} us"),
        Figure("fuzzy_table_build_s", "fuzzy table build (scikit-fuzzy)", res["fuzzy_table_build_s"], "s"),
    ]


def format_bench(res: dict) -> str:
    from .report import format_figures
    return format_figures(bench_figures(res), title="in-process")
