"""Wind and disturbances for the plant: force/torque steps and pulses, steady wind, 1-cosine gusts
and Dryden turbulence (pure, seeded, deterministic; time comes in as arguments).

Output: rows of ``fc_sim.plant`` layout, one per plant step k (held over [t_k, t_k + dt), t_k = k·dt):
    [F_x, F_y, F_z]  world force, N                (steps, pulses)
    [τ_x, τ_y, τ_z]  body torque, N·m              (steps, pulses)
    [w_x, w_y, w_z]  world wind velocity, m/s      (steady wind + 1-cosine gusts + Dryden)
Wind acts on the vehicle through the plant's linear drag −c_lin (v − v_wind) only.

Everything is a function of the integer step index k, never of accumulated float time, and the
Dryden filters consume the numpy ``Generator`` stream strictly in step order: generating [0, N) in
one call equals generating it in any sequence of consecutive calls, bit for bit. A non-consecutive
request (rewind or jump ahead) replays the stream from the start, so the rows of step k are always
the same for a given config and seed.

Paper scenario (PAPER_NOTES "Scenario", §4): persistent steps A_x = 1 N at 5 s, A_p at 10 s,
A_y = 1 N at 15 s, A_q at 20 s, A_z = 1 N at 25 s, A_r at 30 s (:func:`paper_disturbances`). The
paper writes A_p, A_q, A_r = 1 N·m; with eq. 15's B = I its rotational disturbance is 1 rad/s² of
angular acceleration (1 N·m on J ≈ 0.004 kg·m² would be 250 rad/s², beyond any rotor's authority),
so the paper scenario gives them in rad/s², converted to N·m with the vehicle inertia here.

Dryden turbulence (MIL-F-8785C, low altitude h < 1000 ft):
    L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2            (h, L in feet)
    σ_w = 0.1 W20,  σ_u = σ_v = σ_w / (0.177 + 0.000823 h)^0.4
    W20 (wind at 20 ft) = 15 / 30 / 45 kt for light / moderate / severe.
    H_u(s) = σ_u sqrt(2 L_u/(π V)) / (1 + (L_u/V) s)
    H_v(s) = σ_v sqrt(L_v/(π V)) (1 + √3 (L_v/V) s) / (1 + (L_v/V) s)²     (H_w likewise with L_w)
The filters are discretised exactly at the plant rate (first order: AR(1) with a = e^(−V dt/L);
second order: matrix exponential plus the exact noise covariance by Van Loan's method), and start
from their stationary distribution, so the sampled process has exactly the configured σ and the
Dryden autocorrelation at any rate, with no warm-up transient. A hovering quadrotor has no airspeed:
V is a configured reference speed (frozen-turbulence assumption: the eddies are carried past the
vehicle by the mean wind), and h a configured reference altitude (the turbulence is precomputable,
independent of the flown trajectory). u is along the configured direction (yaw-like angle in the
NWU world frame, from +x towards +y), v horizontal and perpendicular to it, w vertical (up).

1-cosine gust (MIL-F-8785C discrete gust): v(τ) = (V_m/2)(1 − cos(π τ / r)) over the rise r =
duration/2, optionally held at V_m for ``hold_s``, then the mirror-image fall; with ``persist`` the
gust stays at V_m after the rise (the ramp-and-hold form). With hold_s = 0 it is the symmetric pulse
(V_m/2)(1 − cos(2π τ / duration)): zero at both ends, peak at mid-duration.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numba
import numpy as np

from fc_common.schema import param
from fc_sim.plant import D_FORCE, D_TORQUE, D_WIND, DIST_COLS

__all__ = ["StepConfig", "PulseConfig", "GustConfig", "DrydenConfig", "DisturbanceConfig",
           "DisturbanceGenerator", "paper_disturbances", "dryden_sigmas", "dryden_scale_lengths",
           "KNOT_M_S", "FOOT_M", "W20_KNOTS"]

_log = logging.getLogger(__name__)

KNOT_M_S = 1852.0 / 3600.0
FOOT_M = 0.3048
W20_KNOTS = {"light": 15.0, "moderate": 30.0, "severe": 45.0}   # MIL-F-8785C low-altitude W20

AXES = ("x", "y", "z", "p", "q", "r")
UNITS = ("si", "N", "Nm", "m/s2", "rad/s2")
_NEVER = 1e18          # step index "never" (exact in float64)
_NOISE_BLOCK = 4096    # rows of turbulence noise drawn at a time

from fc_sim.plant import _JIT  # noqa: E402  (one place for the kernels' numba options)

# Dryden filter array: on flag, u AR(1) (a, b), v: Φ (2×2 row-major), G (2×2), C (2); w likewise;
# cos/sin of the u-axis heading. Filter state (5): u, v₁, v₂, w₁, w₂.
DRY_ON = 0
DRY_AU = 1
DRY_BU = 2
DRY_PHIV = 3
DRY_GV = 7
DRY_CV = 11
DRY_PHIW = 13
DRY_GW = 17
DRY_CW = 21
DRY_COS = 23
DRY_SIN = 24
DRY_N = 25


# ---------------------------------------------------------------- configuration
def _check_axis_unit(axis: str, unit: str) -> None:
    if axis in ("x", "y", "z") and unit not in ("si", "N", "m/s2"):
        raise ValueError(f"axis {axis!r} is translational: unit must be 'si', 'N' or 'm/s2', got {unit!r}")
    if axis in ("p", "q", "r") and unit not in ("si", "Nm", "rad/s2"):
        raise ValueError(f"axis {axis!r} is rotational: unit must be 'si', 'Nm' or 'rad/s2', got {unit!r}")


@dataclass(frozen=True)
class StepConfig:
    """A persistent step: on at ``start_s``, left on (the paper's gusts, §4)."""

    axis: str = param(choices=AXES, doc="x, y, z: world force; p, q, r: body torque (paper's A_x..A_r)")
    value: float = param(lo=-1e4, hi=1e4, doc="amplitude in ``unit``")
    start_s: float = param(lo=0.0, hi=1e7, unit="s", doc="switch-on time")
    unit: str = param("si", choices=UNITS,
                      doc="si (N or N·m), N, Nm, or an acceleration (m/s2 × mass, rad/s2 × inertia)")

    def __post_init__(self) -> None:
        _check_axis_unit(self.axis, self.unit)


@dataclass(frozen=True)
class PulseConfig:
    """A rectangular pulse: on at ``start_s`` for ``duration_s``, then off."""

    axis: str = param(choices=AXES, doc="x, y, z: world force; p, q, r: body torque")
    value: float = param(lo=-1e4, hi=1e4, doc="amplitude in ``unit``")
    start_s: float = param(lo=0.0, hi=1e7, unit="s")
    duration_s: float = param(lo=0.0, hi=1e7, lo_open=True, unit="s")
    unit: str = param("si", choices=UNITS, doc="as for steps")

    def __post_init__(self) -> None:
        _check_axis_unit(self.axis, self.unit)


@dataclass(frozen=True)
class GustConfig:
    """A 1-cosine wind gust (MIL-F-8785C discrete gust), world frame."""

    peak_velocity_m_s: tuple[float, ...] = param(length=3, lo=-100.0, hi=100.0, unit="m/s",
                                                 doc="wind vector at the peak (direction and amplitude)")
    start_s: float = param(lo=0.0, hi=1e7, unit="s")
    duration_s: float = param(lo=0.0, hi=1e5, lo_open=True, unit="s",
                              doc="rise + fall time (peak at start + duration/2 without hold)")
    hold_s: float = param(0.0, lo=0.0, hi=1e7, unit="s", doc="time held at the peak between rise and fall")
    persist: bool = param(False, doc="stay at the peak after the rise (ramp-and-hold form)")


@dataclass(frozen=True)
class DrydenConfig:
    """Dryden turbulence, MIL-F-8785C low-altitude model (module docstring)."""

    enabled: bool = param(False)
    intensity: str = param("light", choices=("light", "moderate", "severe", "explicit"),
                           doc="W20 = 15/30/45 kt, or explicit σ from sigma_m_s")
    sigma_m_s: tuple[float, ...] = param((1.0, 1.0, 0.5), length=3, lo=0.0, hi=50.0, unit="m/s",
                                         doc="σ_u, σ_v, σ_w when intensity = explicit")
    altitude_m: float = param(10.0, lo=3.048, hi=304.8, unit="m",
                              doc="reference altitude for scale lengths and σ ratios (10–1000 ft)")
    airspeed_m_s: float = param(5.0, lo=0.1, hi=200.0, unit="m/s",
                                doc="reference speed V of the frozen-turbulence assumption (mean wind)")
    direction_rad: float = param(0.0, lo=-10.0, hi=10.0, unit="rad",
                                 doc="heading of the u axis in the world frame (from +x towards +y)")


@dataclass(frozen=True)
class DisturbanceConfig:
    seed: int = param(0, lo=0, hi=2**63 - 1, doc="seed of the turbulence generator")
    steps: tuple[StepConfig, ...] = param((), doc="persistent steps")
    pulses: tuple[PulseConfig, ...] = param((), doc="rectangular pulses")
    gusts: tuple[GustConfig, ...] = param((), doc="1-cosine gusts")
    steady_wind_m_s: tuple[float, ...] = param((0.0, 0.0, 0.0), length=3, lo=-100.0, hi=100.0, unit="m/s",
                                               doc="steady wind velocity, world frame")
    dryden: DrydenConfig = param(default_factory=DrydenConfig)


def paper_disturbances(rotational_unit: str = "rad/s2", value: float = 1.0) -> DisturbanceConfig:
    """The paper's §4 schedule of persistent steps (PAPER_NOTES "Scenario"). ``rotational_unit``
    "rad/s2" (default: eq. 15's B = I reading) or "Nm" (the paper's literal text)."""
    if rotational_unit not in ("rad/s2", "Nm"):
        raise ValueError("rotational_unit must be 'rad/s2' or 'Nm'")
    sched = (("x", 5.0), ("p", 10.0), ("y", 15.0), ("q", 20.0), ("z", 25.0), ("r", 30.0))
    return DisturbanceConfig(steps=tuple(
        StepConfig(axis=a, value=value, start_s=t, unit="N" if a in "xyz" else rotational_unit)
        for a, t in sched))


# ---------------------------------------------------------------- Dryden design
def dryden_scale_lengths(altitude_m: float) -> tuple[float, float, float]:
    """(L_u, L_v, L_w) in metres, MIL-F-8785C low altitude."""
    h_ft = altitude_m / FOOT_M
    l_uv = h_ft / (0.177 + 0.000823 * h_ft) ** 1.2
    return (l_uv * FOOT_M, l_uv * FOOT_M, h_ft * FOOT_M)


def dryden_sigmas(cfg: DrydenConfig) -> tuple[float, float, float]:
    """(σ_u, σ_v, σ_w) in m/s for the configured intensity and altitude."""
    if cfg.intensity == "explicit":
        return tuple(float(s) for s in cfg.sigma_m_s)
    h_ft = cfg.altitude_m / FOOT_M
    s_w = 0.1 * W20_KNOTS[cfg.intensity] * KNOT_M_S
    s_uv = s_w / (0.177 + 0.000823 * h_ft) ** 0.4
    return (s_uv, s_uv, s_w)


def _second_order(T: float, sigma: float, dt: float):
    """Exact discretisation of σ-scaled (1 + √3 T s)/(1 + T s)² driven by unit white noise:
    (Φ 2×2, noise square root G 2×2, output row C 2, stationary covariance square root S0 2×2)."""
    from scipy.linalg import expm, solve_continuous_lyapunov
    A = np.array([[0.0, 1.0], [-1.0 / T ** 2, -2.0 / T]])
    B = np.array([[0.0], [1.0]])
    C = np.array([1.0 / T ** 2, math.sqrt(3.0) / T])        # (1 + √3 T s)/(T² s² + 2 T s + 1)
    Pinf = solve_continuous_lyapunov(A, -B @ B.T)
    var = float(C @ Pinf @ C)
    C = C * (sigma / math.sqrt(var)) if var > 0.0 else C * 0.0
    M = np.zeros((4, 4))
    M[:2, :2] = -A
    M[:2, 2:] = B @ B.T
    M[2:, 2:] = A.T
    E = expm(M * dt)                                         # Van Loan
    Phi = E[2:, 2:].T
    Qd = Phi @ E[:2, 2:]
    Qd = 0.5 * (Qd + Qd.T)
    return Phi, _psd_sqrt(Qd), C, _psd_sqrt(Pinf)


def _psd_sqrt(Q: np.ndarray) -> np.ndarray:
    """G with G Gᵀ = Q for a symmetric positive semi-definite Q (robust to ill-conditioning)."""
    w, V = np.linalg.eigh(Q)
    return V * np.sqrt(np.clip(w, 0.0, None))


# ---------------------------------------------------------------- kernels
@numba.njit(**_JIT)
def _fill_rows(k0, n, rate_hz, events, gusts, steady, dry, dry_x, noise, out):
    """Rows k0 .. k0+n−1 into ``out``; advances the Dryden state ``dry_x`` with ``noise`` (n, 5)
    when ``dry[DRY_ON]`` ≠ 0. ``events`` (m, 4): column, value (SI), first step, end step (exclusive);
    ``gusts`` (g, 7): start s, rise s, hold s, persist flag, peak wind vector."""
    for j in range(n):
        k = k0 + j
        for c in range(DIST_COLS):
            out[j, c] = 0.0
        kf = float(k)
        for e in range(events.shape[0]):
            if events[e, 2] <= kf < events[e, 3]:
                col = int(events[e, 0])
                out[j, col] += events[e, 1]
        out[j, D_WIND] += steady[0]
        out[j, D_WIND + 1] += steady[1]
        out[j, D_WIND + 2] += steady[2]
        t = kf / rate_hz
        for g in range(gusts.shape[0]):
            tau = t - gusts[g, 0]
            rise = gusts[g, 1]
            hold = gusts[g, 2]
            if tau < 0.0:
                continue
            if tau < rise:
                f = 0.5 * (1.0 - math.cos(math.pi * tau / rise))
            elif tau < rise + hold or gusts[g, 3] != 0.0:
                f = 1.0
            elif tau < 2.0 * rise + hold:
                f = 0.5 * (1.0 - math.cos(math.pi * (tau - hold) / rise))
            else:
                continue
            out[j, D_WIND] += f * gusts[g, 4]
            out[j, D_WIND + 1] += f * gusts[g, 5]
            out[j, D_WIND + 2] += f * gusts[g, 6]
        if dry[DRY_ON] != 0.0:
            # outputs at step k from the state at step k
            u = dry_x[0]
            v = dry[DRY_CV] * dry_x[1] + dry[DRY_CV + 1] * dry_x[2]
            w = dry[DRY_CW] * dry_x[3] + dry[DRY_CW + 1] * dry_x[4]
            cd, sd = dry[DRY_COS], dry[DRY_SIN]
            out[j, D_WIND] += cd * u - sd * v
            out[j, D_WIND + 1] += sd * u + cd * v
            out[j, D_WIND + 2] += w
            # state k → k+1 (exact discretisation, module docstring)
            n0, n1, n2, n3, n4 = noise[j, 0], noise[j, 1], noise[j, 2], noise[j, 3], noise[j, 4]
            dry_x[0] = dry[DRY_AU] * u + dry[DRY_BU] * n0
            v1, v2 = dry_x[1], dry_x[2]
            dry_x[1] = dry[DRY_PHIV] * v1 + dry[DRY_PHIV + 1] * v2 + dry[DRY_GV] * n1 + dry[DRY_GV + 1] * n2
            dry_x[2] = dry[DRY_PHIV + 2] * v1 + dry[DRY_PHIV + 3] * v2 + dry[DRY_GV + 2] * n1 + dry[DRY_GV + 3] * n2
            w1, w2 = dry_x[3], dry_x[4]
            dry_x[3] = dry[DRY_PHIW] * w1 + dry[DRY_PHIW + 1] * w2 + dry[DRY_GW] * n3 + dry[DRY_GW + 1] * n4
            dry_x[4] = dry[DRY_PHIW + 2] * w1 + dry[DRY_PHIW + 3] * w2 + dry[DRY_GW + 2] * n3 + dry[DRY_GW + 3] * n4


# ---------------------------------------------------------------- generator
class DisturbanceGenerator:
    """Rows of disturbances for consecutive plant steps at ``rate_hz`` (module docstring).

    ``mass_kg`` and ``inertia_kg_m2`` convert acceleration-valued steps and pulses to N and N·m."""

    def __init__(self, cfg: DisturbanceConfig, rate_hz: float, mass_kg: float,
                 inertia_kg_m2: tuple[float, float, float]):
        self.config = cfg
        self.rate_hz = float(rate_hz)
        self.dt_s = 1.0 / self.rate_hz
        self.mass_kg = float(mass_kg)
        self.inertia_kg_m2 = tuple(float(j) for j in inertia_kg_m2)
        self._compile()
        self.reset()

    @classmethod
    def for_plant(cls, cfg: DisturbanceConfig, plant_cfg) -> "DisturbanceGenerator":
        """Built for a ``fc_sim.plant.PlantConfig`` (its rate, mass and inertia)."""
        v = plant_cfg.vehicle
        return cls(cfg, plant_cfg.rate_hz, v.mass_kg, v.inertia_kg_m2)

    # -- set-up
    def _to_si(self, axis: str, value: float, unit: str) -> tuple[int, float]:
        i = AXES.index(axis)
        if unit == "m/s2":
            value *= self.mass_kg
        elif unit == "rad/s2":
            value *= self.inertia_kg_m2[i - 3]
        col = D_FORCE + i if i < 3 else D_TORQUE + i - 3
        return col, value

    def _index(self, t_s: float) -> float:
        """First step index k with k·dt ≥ t (tolerant of float round-off in t·rate)."""
        return float(math.ceil(t_s * self.rate_hz - 1e-6))

    def _compile(self) -> None:
        cfg = self.config
        ev = []
        for s in cfg.steps:
            col, val = self._to_si(s.axis, s.value, s.unit)
            ev.append((col, val, self._index(s.start_s), _NEVER))
        for p in cfg.pulses:
            col, val = self._to_si(p.axis, p.value, p.unit)
            ev.append((col, val, self._index(p.start_s), self._index(p.start_s + p.duration_s)))
        self._events = np.array(ev, dtype=np.float64).reshape(-1, 4)
        self._gusts = np.array([(g.start_s, 0.5 * g.duration_s, g.hold_s, 1.0 if g.persist else 0.0,
                                 *g.peak_velocity_m_s) for g in cfg.gusts],
                               dtype=np.float64).reshape(-1, 7)
        self._steady = np.array(cfg.steady_wind_m_s, dtype=np.float64)
        dry = np.zeros(DRY_N)
        self._dry_s0 = np.zeros((5, 5))
        d = cfg.dryden
        if d.enabled:
            su, sv, sw = dryden_sigmas(d)
            lu, lv, lw = dryden_scale_lengths(d.altitude_m)
            V = d.airspeed_m_s
            a_u = math.exp(-V * self.dt_s / lu)
            Phi_v, G_v, C_v, S_v = _second_order(lv / V, sv, self.dt_s)
            Phi_w, G_w, C_w, S_w = _second_order(lw / V, sw, self.dt_s)
            dry[DRY_ON] = 1.0
            dry[DRY_AU] = a_u
            dry[DRY_BU] = su * math.sqrt(max(0.0, 1.0 - a_u * a_u))
            dry[DRY_PHIV:DRY_PHIV + 4] = Phi_v.ravel()
            dry[DRY_GV:DRY_GV + 4] = G_v.ravel()
            dry[DRY_CV:DRY_CV + 2] = C_v
            dry[DRY_PHIW:DRY_PHIW + 4] = Phi_w.ravel()
            dry[DRY_GW:DRY_GW + 4] = G_w.ravel()
            dry[DRY_CW:DRY_CW + 2] = C_w
            dry[DRY_COS] = math.cos(d.direction_rad)
            dry[DRY_SIN] = math.sin(d.direction_rad)
            s0 = self._dry_s0                   # x0 = S0 · n, stationary start
            s0[0, 0] = su
            s0[1:3, 1:3] = S_v
            s0[3:5, 3:5] = S_w
            self.sigmas_m_s = (su, sv, sw)
            self.scale_lengths_m = (lu, lv, lw)
        else:
            self.sigmas_m_s = (0.0, 0.0, 0.0)
            self.scale_lengths_m = dryden_scale_lengths(d.altitude_m)
        self._dry = dry
        self._dryden_on = d.enabled
        self._empty_noise = np.zeros((0, 5))

    def reset(self) -> None:
        """Back to step 0: the turbulence stream restarts from the seed."""
        self._rng = np.random.default_rng(self.config.seed)
        self._dry_x = np.zeros(5)
        if self._dryden_on:
            self._dry_x[:] = self._dry_s0 @ self._rng.standard_normal(5)
        self._buf = self._empty_noise
        self._pos = 0
        self._next_k = 0

    def load_kernels(self) -> None:
        """Dispatch the row kernel once on no rows, with the argument types of ``rows_at``: numba loads
        it from its disk cache (or compiles it) now, not at the first block of rows, which is at the
        scenario's start — mid-flight, where the load (9 ms idle, ~20 ms loaded) stalled the sim's state
        stream at the mode switch. Changes no state."""
        _fill_rows(0, 0, self.rate_hz, self._events, self._gusts, self._steady, self._dry,
                   self._dry_x.copy(), self._empty_noise, np.empty((0, DIST_COLS)))

    def _noise(self, n: int) -> np.ndarray:
        """The next n rows (5 normals each) of the stream. Drawn in fixed blocks: a Generator fills
        arrays element by element from one sequential stream, so normal number i is the same
        whatever the block sizes (tested), and a chunk costs a slice instead of a draw."""
        end = self._pos + n
        if end <= self._buf.shape[0]:
            out = self._buf[self._pos:end]
            self._pos = end
            return out
        parts = [self._buf[self._pos:]]
        have = parts[0].shape[0]
        while have < n:
            self._buf = self._rng.standard_normal((_NOISE_BLOCK, 5))
            take = min(_NOISE_BLOCK, n - have)
            parts.append(self._buf[:take])
            self._pos = take
            have += take
        return np.concatenate(parts)

    # -- generation
    def rows(self, t0_s: float, n: int) -> np.ndarray:
        """(n, 9) rows for the steps starting at ``t0_s`` (a multiple of dt)."""
        k0 = round(t0_s * self.rate_hz)
        if abs(k0 - t0_s * self.rate_hz) > 1e-6 * max(1.0, abs(k0)):
            raise ValueError(f"t0_s = {t0_s!r} is not a multiple of the step {self.dt_s!r} s")
        return self.rows_at(int(k0), n)

    def rows_at(self, k0: int, n: int) -> np.ndarray:
        """(n, 9) rows for steps k0 .. k0+n−1."""
        if k0 < 0 or n < 0:
            raise ValueError("k0 and n must be non-negative")
        out = np.empty((n, DIST_COLS))
        if self._dryden_on:
            if k0 != self._next_k:
                self._seek(k0)
            noise = self._noise(n)
            self._next_k = k0 + n
        else:
            noise = self._empty_noise
        _fill_rows(k0, n, self.rate_hz, self._events, self._gusts, self._steady, self._dry,
                   self._dry_x, noise, out)
        return out

    def _seek(self, k0: int) -> None:
        """Replay the turbulence stream to step ``k0`` (rows are a pure function of k)."""
        _log.debug("disturbance stream seek %d -> %d", self._next_k, k0)
        if k0 < self._next_k:
            self.reset()
        chunk = 100_000
        while self._next_k < k0:
            m = min(chunk, k0 - self._next_k)
            scratch = np.empty((m, DIST_COLS))
            _fill_rows(self._next_k, m, self.rate_hz, self._events, self._gusts, self._steady,
                       self._dry, self._dry_x, self._noise(m), scratch)
            self._next_k += m

    def rows_for(self, t0_s: float, duration_s: float) -> np.ndarray:
        """All rows of [t0_s, t0_s + duration_s) (duration rounded to whole steps)."""
        return self.rows(t0_s, int(round(duration_s * self.rate_hz)))
