"""fc_sim.wind: the paper's schedule, pulses, 1-cosine gusts, Dryden statistics against
MIL-F-8785C numbers computed by hand, chunking invariance (bit for bit), config validation."""
from __future__ import annotations

import json
import logging
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from fc_common.schema import ConfigError, load_mapping
from fc_sim.bench import bench_rows
from fc_sim.plant import Plant, PlantConfig
from fc_sim.wind import (DisturbanceConfig, DisturbanceGenerator, DrydenConfig, GustConfig, PulseConfig, StepConfig,
                         dryden_scale_lengths, dryden_sigmas, paper_disturbances)

_log = logging.getLogger(__name__)
M = 0.74
J = (0.004, 0.004, 0.0084)


def gen(cfg: DisturbanceConfig, rate_hz: float = 1000.0) -> DisturbanceGenerator:
    return DisturbanceGenerator(cfg, rate_hz, M, J)


# ---------------------------------------------------------------- schedules
def test_paper_schedule_values():
    g = gen(paper_disturbances())
    rows = g.rows(0.0, 50_000)
    expect = {   # t: (Fx, Fy, Fz, τx, τy, τz) — rotational 1 rad/s² × J
        4.999: (0, 0, 0, 0, 0, 0),
        5.0: (1, 0, 0, 0, 0, 0),
        9.999: (1, 0, 0, 0, 0, 0),
        10.0: (1, 0, 0, 0.004, 0, 0),
        15.0: (1, 1, 0, 0.004, 0, 0),
        20.0: (1, 1, 0, 0.004, 0.004, 0),
        25.0: (1, 1, 1, 0.004, 0.004, 0),
        29.999: (1, 1, 1, 0.004, 0.004, 0),
        30.0: (1, 1, 1, 0.004, 0.004, 0.0084),
        49.999: (1, 1, 1, 0.004, 0.004, 0.0084),
    }
    for t, v in expect.items():
        row = rows[int(round(t * 1000))]
        assert tuple(row[:6]) == pytest.approx(v, abs=1e-15), t
        assert tuple(row[6:]) == (0.0, 0.0, 0.0)
    literal = gen(paper_disturbances(rotational_unit="Nm")).rows(30.0, 1)[0]
    assert tuple(literal[:6]) == (1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    # the same values whatever t0 the chunk starts at
    assert np.array_equal(g.rows(9.995, 10), rows[9995:10005])


def test_acceleration_units_and_pulses():
    cfg = DisturbanceConfig(
        steps=(StepConfig(axis="z", value=2.0, start_s=0.5, unit="m/s2"),),
        pulses=(PulseConfig(axis="r", value=0.05, start_s=0.2, duration_s=0.3),
                PulseConfig(axis="y", value=-1.5, start_s=0.25, duration_s=0.1, unit="N")))
    rows = gen(cfg, 100.0).rows(0.0, 100)
    t = np.arange(100) / 100.0
    on_r = (t >= 0.2 - 1e-9) & (t < 0.5 - 1e-9)
    on_y = (t >= 0.25 - 1e-9) & (t < 0.35 - 1e-9)
    assert np.array_equal(rows[:, 5], np.where(on_r, 0.05, 0.0))
    assert np.array_equal(rows[:, 1], np.where(on_y, -1.5, 0.0))
    assert np.array_equal(rows[:, 2], np.where(t >= 0.5 - 1e-9, 2.0 * M, 0.0))
    assert on_r.sum() == 30 and on_y.sum() == 10


def test_steady_wind_and_gust_shape():
    A = np.array([3.0, -4.0, 0.5])
    cfg = DisturbanceConfig(steady_wind_m_s=(1.0, 0.0, 0.0),
                            gusts=(GustConfig(peak_velocity_m_s=tuple(A), start_s=1.0, duration_s=2.0),))
    rows = gen(cfg).rows(0.0, 4000)
    wind = rows[:, 6:] - np.array([1.0, 0.0, 0.0])
    k = lambda t: int(round(t * 1000))                              # noqa: E731
    assert np.all(wind[:k(1.0) + 1] == 0.0)                         # zero up to and at the start
    assert np.array_equal(wind[k(2.0)], A)                          # peak at mid-duration: 1 − cos π = 2
    assert wind[k(1.5)] == pytest.approx(A / 2, abs=1e-12)          # quarter: (1 − cos(π/2))/2
    assert wind[k(1.25)] == pytest.approx(A * (1 - math.cos(math.pi / 4)) / 2, abs=1e-12)
    assert np.all(wind[k(3.0):] == 0.0)                             # zero at the end and after
    assert wind[k(1.7)] == pytest.approx(wind[k(2.3)], abs=1e-12)   # symmetric
    speed = np.linalg.norm(wind, axis=1)
    assert int(np.argmax(speed)) == k(2.0)


def test_gust_hold_and_persist():
    cfg = DisturbanceConfig(gusts=(
        GustConfig(peak_velocity_m_s=(2.0, 0.0, 0.0), start_s=0.0, duration_s=1.0, hold_s=0.5),
        GustConfig(peak_velocity_m_s=(0.0, 1.0, 0.0), start_s=0.0, duration_s=1.0, persist=True)))
    rows = gen(cfg).rows(0.0, 3000)
    assert rows[250, 6] == pytest.approx(1.0, abs=1e-12)            # half way up the rise
    assert np.all(rows[500:1000, 6] == 2.0)                         # held
    assert rows[1250, 6] == pytest.approx(1.0, abs=1e-12)           # half way down
    assert np.all(rows[1500:, 6] == 0.0)
    assert rows[250, 7] == pytest.approx(0.5, abs=1e-12)
    assert np.all(rows[500:, 7] == 1.0)                             # ramp and hold


# ---------------------------------------------------------------- Dryden
def test_dryden_parameters_by_hand():
    # h = 10 m = 32.808 ft: 0.177 + 0.000823 h = 0.20400; L_u = h / 0.204^1.2; σ_w = 0.1 W20
    h_ft = 10.0 / 0.3048
    base = 0.177 + 0.000823 * h_ft
    assert base == pytest.approx(0.20400, abs=1e-5)
    lu, lv, lw = dryden_scale_lengths(10.0)
    assert lw == pytest.approx(10.0)
    assert lu == lv == pytest.approx(10.0 / 0.204001 ** 1.2, rel=1e-5)
    assert lu == pytest.approx(67.366, abs=1e-3)
    light = dryden_sigmas(DrydenConfig(intensity="light"))
    assert light[2] == pytest.approx(0.1 * 15 * 0.514444, rel=1e-5)   # 0.7717 m/s
    assert light[0] == pytest.approx(0.77167 / 0.204001 ** 0.4, rel=1e-4)  # 1.4574 m/s
    moderate = dryden_sigmas(DrydenConfig(intensity="moderate"))
    severe = dryden_sigmas(DrydenConfig(intensity="severe"))
    assert moderate == pytest.approx(tuple(2 * s for s in light))
    assert severe == pytest.approx(tuple(3 * s for s in light))
    assert dryden_sigmas(DrydenConfig(intensity="explicit", sigma_m_s=(1.0, 2.0, 3.0))) == (1.0, 2.0, 3.0)


def _autocorr(x: np.ndarray, lag: int) -> float:
    x = x - x.mean()
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))


def test_dryden_statistics():
    """σ, mean and correlation of a long run against MIL-F-8785C: R_u(ξ) = σ² e^(−ξ/L),
    R_w(ξ) = σ² (1 − ξ/(2L)) e^(−ξ/L), ξ = V τ."""
    V = 50.0
    cfg = DisturbanceConfig(seed=7, dryden=DrydenConfig(enabled=True, intensity="explicit",
                                                         sigma_m_s=(1.5, 1.2, 0.8), altitude_m=10.0,
                                                         airspeed_m_s=V, direction_rad=0.0))
    rate = 100.0
    g = gen(cfg, rate)
    n = 200_000                                                      # 2000 s
    rows = g.rows(0.0, n)
    u, v, w = rows[:, 6], rows[:, 7], rows[:, 8]
    for series, sigma in ((u, 1.5), (v, 1.2), (w, 0.8)):
        assert series.std() == pytest.approx(sigma, rel=0.15)
        assert abs(series.mean()) < 0.15 * sigma
    lu, _, lw = dryden_scale_lengths(10.0)
    lag_u = int(round(lu / V * rate))                                # ξ = L_u
    assert _autocorr(u, lag_u) == pytest.approx(math.exp(-lag_u / rate * V / lu), abs=0.1)
    lag_w = int(round(lw / V * rate))                                # ξ = L_w: 0.5 e^-1 = 0.184
    xi = lag_w / rate * V
    assert _autocorr(w, lag_w) == pytest.approx((1 - xi / (2 * lw)) * math.exp(-xi / lw), abs=0.05)
    lag_v = lag_u                                                    # ξ = L_v = L_u: 0.5 e^-1
    xi = lag_v / rate * V
    assert _autocorr(v, lag_v) == pytest.approx((1 - xi / (2 * lu)) * math.exp(-xi / lu), abs=0.1)
    # w is uncorrelated with u (independent filters)
    assert abs(np.corrcoef(u, w)[0, 1]) < 0.1
    _log.info("Dryden sample sigma %.3f %.3f %.3f", u.std(), v.std(), w.std())


def test_dryden_direction_and_rate_independence():
    base = dict(enabled=True, intensity="explicit", sigma_m_s=(2.0, 0.0, 0.0), airspeed_m_s=50.0)
    rows = gen(DisturbanceConfig(dryden=DrydenConfig(direction_rad=math.pi / 2, **base))).rows(0.0, 5000)
    assert np.max(np.abs(rows[:, 6])) < 1e-12 and np.max(np.abs(rows[:, 7])) > 0.1   # u along +y
    # exact discretisation: the same σ at 50 Hz and at 1 kHz (short eddies: 400 s ≈ 1700 L_u/V)
    cfg = DisturbanceConfig(seed=3, dryden=DrydenConfig(**dict(base, airspeed_m_s=200.0, altitude_m=3.048)))
    s_slow = gen(cfg, 50.0).rows(0.0, 20_000)[:, 6].std()
    s_fast = gen(cfg, 1000.0).rows(0.0, 400_000)[:, 6].std()
    assert s_slow == pytest.approx(2.0, rel=0.15) and s_fast == pytest.approx(2.0, rel=0.15)


def test_seeded_reproducibility():
    cfg = DisturbanceConfig(seed=11, dryden=DrydenConfig(enabled=True, intensity="moderate"))
    a = gen(cfg).rows(0.0, 5000)
    b = gen(cfg).rows(0.0, 5000)
    c = gen(DisturbanceConfig(seed=12, dryden=cfg.dryden)).rows(0.0, 5000)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    g = gen(cfg)
    g.rows(0.0, 1234)
    g.reset()
    assert np.array_equal(g.rows(0.0, 5000), a)


def test_chunking_invariance_bit_for_bit():
    cfg = DisturbanceConfig(
        seed=5,
        steps=paper_disturbances().steps,
        pulses=(PulseConfig(axis="q", value=0.01, start_s=1.0, duration_s=0.5),),
        gusts=(GustConfig(peak_velocity_m_s=(2.0, 1.0, -0.5), start_s=2.0, duration_s=3.0, hold_s=1.0),),
        steady_wind_m_s=(0.5, 0.5, 0.0),
        dryden=DrydenConfig(enabled=True, intensity="light"))
    n = 40_000
    whole = gen(cfg).rows(0.0, n)
    rng = np.random.default_rng(0)
    for sizes in ([10] * (n // 10), None):
        g = gen(cfg)
        parts, k = [], 0
        while k < n:
            m = 10 if sizes else int(rng.integers(1, 9000))          # includes chunks > noise block
            m = min(m, n - k)
            parts.append(g.rows(k / 1000.0, m))
            k += m
        assert np.array_equal(np.concatenate(parts), whole)
    # seeking (rewind or jump) gives the same rows of step k
    g = gen(cfg)
    assert np.array_equal(g.rows_at(30_000, 100), whole[30_000:30_100])
    assert np.array_equal(g.rows_at(5_000, 100), whole[5_000:5_100])
    assert np.array_equal(g.rows_at(5_100, 50), whole[5_100:5_150])


def test_rows_reject_misaligned_time():
    g = gen(paper_disturbances())
    with pytest.raises(ValueError, match="multiple"):
        g.rows(0.0005, 10)
    assert g.rows(0.0, 0).shape == (0, 9)


def test_for_plant_uses_vehicle():
    pc = PlantConfig(rate_hz=500.0)
    g = DisturbanceGenerator.for_plant(paper_disturbances(), pc)
    assert g.dt_s == 0.002
    assert g.rows(30.0, 1)[0, 5] == pytest.approx(pc.vehicle.inertia_kg_m2[2])
    # the rows drive the plant: A_x = 1 N from 5 s on gives vx = (t − 5)/m (paper plant, no drag)
    plant = Plant(pc)
    x = plant.initial_state(pos_m=(0.0, 0.0, 1.0))
    x = plant.step(x, plant.hover_input(), g.rows(0.0, 3500))      # 7 s
    assert x[3] == pytest.approx(2.0 / M, rel=1e-9)


# ---------------------------------------------------------------- configuration
def test_config_validation():
    data = {"seed": 3, "steps": [{"axis": "p", "value": 1.0, "start_s": 10.0, "unit": "rad/s2"}],
            "gusts": [{"peak_velocity_m_s": [1, 2, 0], "start_s": 1, "duration_s": 2}],
            "dryden": {"enabled": True, "intensity": "severe"}}
    cfg = load_mapping(DisturbanceConfig, data, "d.yaml")
    assert cfg.steps[0].unit == "rad/s2" and cfg.gusts[0].peak_velocity_m_s == (1.0, 2.0, 0.0)
    with pytest.raises(ConfigError, match="dryden.intensty"):
        load_mapping(DisturbanceConfig, {"dryden": {"intensty": "light"}}, "d.yaml")
    with pytest.raises(ConfigError, match="out of range"):
        load_mapping(DisturbanceConfig, {"dryden": {"altitude_m": 2000.0}}, "d.yaml")
    with pytest.raises(ConfigError, match="steps\\[0\\].start_s"):
        load_mapping(DisturbanceConfig, {"steps": [{"axis": "x", "value": 1.0}]}, "d.yaml")
    with pytest.raises(ConfigError, match="rotational"):
        load_mapping(DisturbanceConfig, {"steps": [{"axis": "r", "value": 1.0, "start_s": 0, "unit": "N"}]}, "d.yaml")
    with pytest.raises(ConfigError, match="allowed"):
        load_mapping(DisturbanceConfig, {"pulses": [{"axis": "w", "value": 1, "start_s": 0, "duration_s": 1}]},
                     "d.yaml")
    with pytest.raises(ConfigError, match="out of range"):
        load_mapping(DisturbanceConfig, {"gusts": [{"peak_velocity_m_s": [1, 0, 0], "start_s": 0,
                                                    "duration_s": 0.0}]}, "d.yaml")


def test_bench_rows_reports():
    """Not a timed assertion: logs µs per 10-row chunk with and without turbulence."""
    with_dryden = bench_rows(chunks=500)
    without = bench_rows(DisturbanceConfig(), chunks=500)
    _log.info("disturbance rows: %.2f us per chunk (Dryden), %.2f us (steps only)",
              with_dryden["us_per_chunk"], without["us_per_chunk"])
    assert with_dryden["us_per_chunk"] > 0.0


# ---------------------------------------------------------------- kernels loaded before the flight
_KERNEL_PROBE = """
import json
from fc_sim import wind
from fc_sim.firmware.autopilot import Autopilot
from fc_sim.plant import PlantConfig
cfg = wind.DisturbanceConfig(gusts=(wind.GustConfig(start_s=0.5, duration_s=1.0, peak_velocity_m_s=(2.0, 0.0, 0.0)),),
                             dryden=wind.DrydenConfig(enabled=True))
ap = Autopilot(PlantConfig(model="rigid_body"), dist=cfg)
loaded = [str(s) for s in wind._fill_rows.signatures]
ap.gen.rows_at(0, 1000)
ap.gen.rows_at(5000, 1000)              # a seek through the turbulence stream, then its rows
print(json.dumps({"loaded": loaded, "after": [str(s) for s in wind._fill_rows.signatures]}))
"""


def test_the_sim_loads_its_disturbance_kernel_before_the_flight():
    """The firmware dispatches the row kernel when it is built (numba loads it from the disk cache, or
    compiles it, then), with the argument types the flight's rows use: the first block of rows, at the
    scenario's start in the air, needs no new specialisation (in a process of its own: nothing else
    has run the kernel)."""
    out = subprocess.run([sys.executable, "-c", _KERNEL_PROBE], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "MAVLINK20": "1"})
    assert out.returncode == 0, out.stderr[-2000:]
    sig = json.loads(out.stdout.strip().splitlines()[-1])
    assert len(sig["loaded"]) == 1 and sig["after"] == sig["loaded"], sig
