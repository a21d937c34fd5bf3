"""Compile (or load from numba's disk cache) every numba kernel ``fc-sim`` runs, before a flight.

    python -m fc_sim.warmup [--quiet] [--json]

A kernel compiled at first use inside a lockstep flight stalls the sim for seconds after the first
echo (the daemon's heartbeat timeout fires, the flight is lost); ``make demo``, the e2e tests and the
Docker image run this first. It exercises, with the argument types the sim passes at run time:
the plant kernels of both models (:func:`warm_plant`), the firmware loop in every setpoint kind
(:func:`warm_firmware`), the truth-row formatter (:func:`warm_logs`) and the wind generator with
steps, gusts and Dryden turbulence (:func:`warm_wind`).

When something really compiles (a fresh clone, a changed kernel, another numba or Python), the line
``compiling simulator kernels, once: ~N s`` goes to stderr at the first compilation; with a valid
cache nothing is printed. Exit 0; the last stdout line is JSON
``{"compiled": [sim kernels compiled], "seconds": S}`` with ``--json``.
Where the cache lives: beside the sources (``fc_sim/__pycache__``), or ``NUMBA_CACHE_DIR``.
"""
from __future__ import annotations

import logging
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")

# what a full compilation took on the 2-core development VM: 18 s idle, 80 s at a load average of 7.6
IDLE_ESTIMATE_S = 20.0

_log = logging.getLogger(__name__)


def warm_plant(models=None) -> float:
    """The plant kernels of both models, through ``Plant`` and the njit API; returns seconds taken."""
    import numpy as np

    from fc_sim import plant as sp
    t0 = time.perf_counter()
    for model in models or sp.MODELS:
        plant = sp.Plant(sp.PlantConfig(model=model))
        x = plant.initial_state(pos_m=(0.0, 0.0, 1.0))
        u = plant.hover_input()
        x = plant.step(x, u, np.zeros((2, sp.DIST_COLS)))
        plant.observe(x)
        plant.mix(7.0, (0.0, 0.0, 0.0))
        plant.wrench_from_thrusts(u if model == "rigid_body" else np.zeros(4))
        w = sp.new_work(plant.params)
        sp.rk4_step(x, u, np.zeros(sp.DIST_COLS), plant.dt_s, plant.params, w)
    return time.perf_counter() - t0


def warm_firmware() -> float:
    """The firmware loop for both plant models, in every setpoint kind; returns seconds taken."""
    import numpy as np

    from fc_sim import firmware as fw
    from fc_sim.plant import DIST_COLS, MODELS, PlantConfig
    t0 = time.perf_counter()
    for model in MODELS:
        ap = fw.Autopilot(PlantConfig(model=model), start=fw.StartConfig(airborne=True, pos_m=(0.0, 0.0, 2.0)))
        ap.advance(10)
        ap.offboard_sp[fw.SP_KIND] = fw.KIND_ATT
        for kind in (fw.KIND_ATT, fw.KIND_RATE, fw.KIND_TORQUE, fw.KIND_IDLE, fw.KIND_OFF):
            ap.spa[fw.SP_KIND] = kind
            fw.fw_run(ap.x, ap.P, ap.C, ap.spa, ap.cs, np.zeros((2, DIST_COLS)), ap.wind, ap.work, ap._drow,
                      ap._u, ap.obs, ap.dt_s)
    return time.perf_counter() - t0


def warm_logs() -> None:
    """The truth-row formatter, with the argument types ``TruthLog.write`` passes."""
    import math

    import numpy as np

    from fc_sim.mavlink.logs import _truth_row
    buf = np.zeros(4096, dtype=np.uint8)
    v3, v4, x = np.zeros(3), np.zeros(4), np.zeros(17)
    name = np.zeros(1, dtype=np.uint8)
    _truth_row(buf, 0, 0, 0.001, v3, v3, v4, v3, v3, x, 1, np.zeros(1), v4, v3, v3, np.ones(10), 0, name, 0, 0, 0,
               name, 1.0, math.nan)


def warm_wind() -> None:
    """The wind kernel with events, gusts, steady wind and Dryden turbulence on, at the plant rate,
    through the generator's own entry points (the types the firmware loop passes)."""
    from fc_sim.plant import PlantConfig
    from fc_sim.wind import DisturbanceConfig, DisturbanceGenerator, DrydenConfig, GustConfig, paper_disturbances
    cfg = DisturbanceConfig(steps=paper_disturbances().steps, dryden=DrydenConfig(enabled=True),
                            gusts=(GustConfig(peak_velocity_m_s=(2.0, 0.0, 0.0), start_s=1.0, duration_s=2.0),),
                            steady_wind_m_s=(1.0, 0.0, 0.0))
    for model in ("paper", "rigid_body"):
        gen = DisturbanceGenerator.for_plant(cfg, PlantConfig(model=model))
        gen.rows_at(0, 1000)
        gen.rows_at(5000, 10)              # a seek
        gen.rows_at(0, 1000)               # back: a reset


def warm(announce=None) -> dict:
    """Compile or load every kernel; ``announce()`` is called once, at the first real compilation."""
    from fc_common.numba_cache import compilations
    t0 = time.perf_counter()
    with compilations("fc_sim.", announce) as compiled:
        warm_plant()
        warm_firmware()
        warm_logs()
        warm_wind()
    return {"compiled": compiled, "seconds": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> int:
    from fc_common.numba_cache import warmup_main
    return warmup_main(argv, "python -m fc_sim.warmup", __doc__.splitlines()[0], "simulator", IDLE_ESTIMATE_S, warm)


if __name__ == "__main__":
    sys.exit(main())
