"""``fc-companion bench``: figures of the in-process controller and experiment (a benchmark, not a test).

Reports the paper scenario's real-time factor, the controller's ``update`` time on ticks without an
MPC solve, the 6-channel MPC update time, the fuzzy lookup time and the plant's chunk time. The VM is
shared and noisy: medians and p99 over many samples, best-of-N for whole runs.
"""
from __future__ import annotations

import logging
import os
import platform
import random
import time

import numpy as np

from . import metrics
from .repro import ScenarioConfig, plant_chunk_timing, run_flight

log = logging.getLogger(__name__)

TARGETS = {"scenario_realtime_factor": ">= 100", "controller_update_us.median": "<= 30",
           "mpc_update_us.median": "<= 60", "fuzzy_us.median": "<= 2"}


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


def replay_mpc(cfg, inputs: list[tuple]) -> dict:
    """The same MPC inputs back to back (caches warm): what the update costs without the 10 ms of
    other work between two updates of a flight."""
    from .control.gains_mpc import SwitchingGainMpc
    mpc = SwitchingGainMpc(cfg)
    ns, iters = [], []
    for args in inputs:
        t0 = time.perf_counter_ns()
        mpc.update(*args)
        ns.append(time.perf_counter_ns() - t0)
        iters.append(mpc.last_iterations)
    out = metrics.timing_stats(np.asarray(ns) / 1e3)
    out["osqp_iterations_median"] = float(np.median(iters))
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
    return metrics.timing_stats(per_call)


def run_bench(sc: ScenarioConfig, repeats: int = 5) -> dict:
    from .control.fuzzy_slope import FuzzySlope
    from .control.gains_mpc import SwitchingGainMpc
    t0 = time.perf_counter()
    fuzzy = FuzzySlope(sc.controller.fuzzy)
    fuzzy_build_s = time.perf_counter() - t0
    # warm-up (numba cache load, first allocations) on a short stretch
    run_flight(sc, "mpfismc_bl", fuzzy=fuzzy)
    walls, upd, mpc_ns, mpc_inputs = [], [], [], []
    for r in range(repeats):
        timed = TimedMpc(SwitchingGainMpc(sc.controller.mpc))
        rec = run_flight(sc, "mpfismc_bl", fuzzy=fuzzy, mpc=timed)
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
        "controller_update_us": metrics.timing_stats(np.concatenate(upd)),
        "mpc_update_us": metrics.timing_stats(np.asarray(mpc_ns) / 1e3),
        "mpc_update_back_to_back_us": replay_mpc(sc.controller.mpc, mpc_inputs),
        "fuzzy_us": bench_fuzzy(fuzzy),
        "fuzzy_table_build_s": fuzzy_build_s,
        "plant_chunk_us": plant_chunk_timing(sc),
        "targets": TARGETS,
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "platform": platform.platform()},
    }
    return out


def format_bench(res: dict) -> str:
    cu, mu, fu, pu = res["controller_update_us"], res["mpc_update_us"], res["fuzzy_us"], res["plant_chunk_us"]
    return "\n".join([
        f"paper scenario ({res['scenario_duration_s']:.0f} s, 1 kHz plant, 100 Hz control): "
        f"best {res['scenario_wall_s']['best']:.3f} s wall = {res['scenario_realtime_factor']:.0f}x real time "
        f"(median {res['scenario_realtime_factor_median']:.0f}x)   target >= 100x",
        f"controller update without MPC solve: median {cu['median']:.1f} us, p99 {cu['p99']:.1f} us   target median <= 30 us",
        f"6-channel MPC update:                median {mu['median']:.1f} us, p99 {mu['p99']:.1f} us in the flight, "
        f"{res['mpc_update_back_to_back_us']['median']:.1f} us back to back   target median <= 60 us",
        f"fuzzy slope lookup:                  median {fu['median']:.2f} us, p99 {fu['p99']:.2f} us   target <= 2 us",
        f"plant chunk ({pu['steps_per_chunk']} RK4 steps):        median {pu['median']:.1f} us, p99 {pu['p99']:.1f} us",
        f"fuzzy table build (scikit-fuzzy):    {res['fuzzy_table_build_s']:.2f} s",
    ])
