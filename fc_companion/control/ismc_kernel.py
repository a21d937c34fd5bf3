"""The arithmetic of one MPFISMC-BL tick (``mpfismc.MPFISMC.update``), compiled by numba, for
``mpfismc_compiled.CompiledMPFISMC``.

Pure like the rest of ``control/``: floats and arrays in, floats and arrays out; the controller's
state lives in arrays its owner keeps (``mem``: integrals, anti-windup flags, the command filter,
the last raw attitude command, ∫kσ, the σ held, the fed-forward d̂; ``work``: what one kernel hands
the next within a tick). ``mpfismc_compiled.py`` keeps everything that is not arithmetic on floats:
the input checks, the sample bookkeeping, the MPC (OSQP, called between two kernels where its gains
are due), the command filter's transition (computed and cached per interval in Python, passed in),
the diagnostics and the command.

A tick is three kernels: ``pre`` (translational errors, integrals and sliding variables, Euler
rates, the command filter advanced and the rotational errors: eq. 6, 17–22), ``post_t`` (the laws
of x, y, z and the thrust inversion: eq. 23–25, 9–13; the filter seeded on the first tick, the
slew limit, the gap's first-order hold) and ``post_r`` (the rotational laws, τ = J·u, the rate
command and the attitude setpoint: eq. 26–28, 8). Where the MPC is not due they run as one call
(``tick``); where it is, the MPC runs between them. Each expression is the one the Python
controller evaluated, in the same order: no fastmath, and the Python error model (a division by
zero raises ``ZeroDivisionError`` as it does), so every command is the same to the bit as
``MPFISMC``'s (tests/test_mpfismc.py compares them command by command: gaps, repeated and jittered
samples, resets and every variant).

``allocation.invert_thrust``, ``thrust_direction``, ``bodyz_to_attitude`` and ``frames``'
conversions are compiled from their Python sources (:func:`_jit_from`): one definition, run by
the other controllers in Python and here in numba. numba's disk cache does not see those files
change: ``fc_companion/__init__.py`` runs ``fc_common.numba_cache.guard`` on them first.
"""
from __future__ import annotations

import math
import types

import numba
import numpy as np

from fc_common import frames

from . import allocation

__all__ = ["MEM_SIZE", "WORK_SIZE", "PARAM_SIZE", "params", "pre", "post_t", "post_r", "post", "tick", "accumulate", "load",
           "hold"]

_JIT = dict(cache=True, error_model="python")


def _jit_from(fn, **globals_):
    """``fn`` (a plain-Python function of scalars) compiled to be inlined in the kernels, with the
    globals it calls replaced by their compiled versions (numba resolves a function's globals when
    compiling it; a plain-Python callee would not compile)."""
    g = dict(fn.__globals__)
    g.update(globals_)
    f = types.FunctionType(fn.__code__, g, fn.__name__, fn.__defaults__, fn.__closure__)
    return numba.njit(inline="always", error_model="python")(f)


_quat_from_rotation = _jit_from(frames.quat_from_rotation)
_quat_to_euler = _jit_from(frames.quat_to_euler)
_bodyz_to_attitude = _jit_from(allocation.bodyz_to_attitude, quat_from_rotation=_quat_from_rotation)
_thrust_direction = _jit_from(allocation.thrust_direction)
_invert_thrust = _jit_from(allocation.invert_thrust)

# ---------------------------------------------------------------- layouts
# mem: the controller's state between ticks
M_I = 0            # 6 integrals ∫e (x, y, z, φ, θ, ψ)
M_FR = 6           # 6 anti-windup flags (1.0: frozen)
M_FX, M_FV = 12, 13    # φ_d filter: x, ẋ
M_TX, M_TV = 14, 15    # θ_d filter: x, ẋ
M_RAW = 16         # 2: the raw (φ_d, θ_d) held since the last sample
M_DFF = 18         # 6: d̂ fed forward (mpfismc_bl_plus)
M_KSIG = 24        # 6: ∫(kσ + d̂_ff) dt since the MPC's last update
M_HELD = 30        # 6: the σ held since the last sample (zero-order hold)
M_HELD_OK = 36     # 1.0 once a σ is held
MEM_SIZE = 37

# work: one tick's intermediate values, from one kernel to the next
W_E, W_DE, W_S, W_SIG = 0, 3, 6, 9          # translational e, ė, s, σ (3 each)
W_TRIG = 12                                  # sin φ, cos φ, sin θ, cos θ
W_EUL_RATE = 16                              # φ̇, θ̇, ψ̇ (eq. 6)
W_RS, W_RSIG, W_RE, W_RDE = 19, 22, 25, 28   # rotational s, σ, e, ė (3 each)
W_LAM = 31                                   # λ_φ, λ_θ
W_BEFORE = 33                                # 7: the filter and rotational integrals before a gap
W_THRUST, W_RAWPHI, W_RAWTH, W_TSAT, W_TILTSAT = 40, 41, 42, 43, 44
W_U = 45                                     # u_x, u_y, u_z
WORK_SIZE = 48

# params: the configuration, once
P_LAM, P_KI, P_BETA, P_ILIM = 0, 6, 12, 18
P_MASS, P_G, P_TMIN, P_TMAX, P_TILT = 24, 25, 26, 27, 28
P_UMAX, P_RMAX, P_WR, P_J = 29, 32, 35, 38
P_SLEW, P_DTN, P_FSCALE, P_OMEGA, P_ZETA = 41, 42, 43, 44, 45
P_EMAX, P_INVH, P_LAST, P_FIRSTV, P_LASTV = 46, 47, 48, 49, 50
P_SURF, P_SURF_ROT, P_FF, P_FUZZY, P_MPC = 51, 52, 53, 54, 55
PARAM_SIZE = 56
FF_NONE, FF_AVERAGE, FF_INSTANT = 0.0, 1.0, 2.0


def params(lam, ki, beta, ilim, mass_kg, g, thrust_min_n, thrust_max_n, tilt_max_rad, umax, rmax, wr, inertia,
           slew_rad_s, dt_nominal, fuzzy_scale, omega, zeta, fuzzy, surface_start, surface_start_rot,
           feedforward: str, mpc: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The parameter array and the fuzzy table (values, differences; one point each when there is
    no fuzzy slope) for the kernels."""
    p = np.zeros(PARAM_SIZE)
    p[P_LAM:P_LAM + 6], p[P_KI:P_KI + 6], p[P_BETA:P_BETA + 6], p[P_ILIM:P_ILIM + 6] = lam, ki, beta, ilim
    p[P_MASS], p[P_G], p[P_TMIN], p[P_TMAX], p[P_TILT] = mass_kg, g, thrust_min_n, thrust_max_n, tilt_max_rad
    p[P_UMAX:P_UMAX + 3], p[P_RMAX:P_RMAX + 3], p[P_WR:P_WR + 3], p[P_J:P_J + 3] = umax, rmax, wr, inertia
    p[P_SLEW], p[P_DTN], p[P_FSCALE] = slew_rad_s, dt_nominal, fuzzy_scale
    p[P_OMEGA], p[P_ZETA] = omega, zeta
    p[P_SURF], p[P_SURF_ROT] = float(surface_start), float(surface_start_rot)
    p[P_FF] = {"average": FF_AVERAGE, "instant": FF_INSTANT}.get(feedforward, FF_NONE)
    p[P_MPC] = float(mpc)
    if fuzzy is None:
        return p, np.zeros(1), np.zeros(1)
    p[P_FUZZY] = 1.0
    p[P_EMAX], p[P_INVH], p[P_LAST] = fuzzy._emax, fuzzy._inv_h, fuzzy._last
    p[P_FIRSTV], p[P_LASTV] = fuzzy._first_value, fuzzy._last_value
    return p, np.asarray(fuzzy._table, dtype=np.float64), np.asarray(fuzzy._diff, dtype=np.float64)


# ---------------------------------------------------------------- pieces
@numba.njit(inline="always", error_model="python")
def _fuzzy(p, table, diff, e_rad):
    """fuzzy_slope.FuzzySlope.__call__ (inputs are finite here: checked before the kernels)."""
    x = (e_rad + p[P_EMAX]) * p[P_INVH]
    if x <= 0.0:
        return p[P_FIRSTV]
    if x >= p[P_LAST]:
        return p[P_LASTV]
    i = int(x)
    return table[i] + (x - i) * diff[i]


@numba.njit(inline="always", error_model="python")
def _clamp(v, lim_):
    return lim_ if v > lim_ else (-lim_ if v < -lim_ else v)


@numba.njit(inline="always", error_model="python")
def _start_integral(de, e, lam, ki, limit):
    """mpfismc._start_integral: the integral that makes s = ė + λe + k_I·I zero, clamped."""
    if ki <= 0.0:
        return 0.0
    v = -(de + lam * e) / ki
    return limit if v > limit else (-limit if v < -limit else v)


@numba.njit(inline="always", error_model="python")
def _advance(mem, ix, iv, r, phi):
    """SecondOrderFilter.advance with the transition ``phi`` of the interval."""
    p00, p01, p10, p11 = phi
    x, v = mem[ix], mem[iv]
    ex = x - r
    mem[ix], mem[iv] = r + p00 * ex + p01 * v, p10 * ex + p11 * v


@numba.njit(inline="always", error_model="python")
def _advance_ramp(mem, ix, iv, r0, r1, dt, omega, zeta, phi):
    """SecondOrderFilter.advance_ramp: the input ramping from r0 to r1 over dt (first-order hold)."""
    if not dt > 0.0:
        return
    rho = (r1 - r0) / dt
    lag = 2.0 * zeta * rho / omega
    p00, p01, p10, p11 = phi
    ex, ev = mem[ix] - (r0 - lag), mem[iv] - rho
    mem[ix], mem[iv] = r1 - lag + p00 * ex + p01 * ev, rho + p10 * ex + p11 * ev


@numba.njit(**_JIT)
def _rotational(mem, work, p, table, diff, dt, first, phi, theta, epsi, yaw_rate_ref):
    """MPFISMC._rotational: errors against the filtered φ_d, θ_d and ψ_ref, fuzzy slopes, integrals
    and sliding variables of φ, θ, ψ (eq. 19–22), into ``work``."""
    ephi, eth = phi - mem[M_FX], theta - mem[M_TX]
    dephi = work[W_EUL_RATE] - mem[M_FV]
    deth = work[W_EUL_RATE + 1] - mem[M_TV]
    depsi = work[W_EUL_RATE + 2] - yaw_rate_ref
    if p[P_FUZZY] != 0.0:
        sc = p[P_FSCALE]
        lphi, lth = sc * _fuzzy(p, table, diff, ephi), sc * _fuzzy(p, table, diff, eth)
    else:
        lphi, lth = p[P_LAM + 3], p[P_LAM + 4]
    if dt > 0.0:
        for i, e in ((3, ephi), (4, eth), (5, epsi)):
            if mem[M_FR + i] == 0.0:
                mem[M_I + i] = _clamp(mem[M_I + i] + e * dt, p[P_ILIM + i])
    elif p[P_SURF_ROT] != 0.0 and first:
        mem[M_I + 3] = _start_integral(dephi, ephi, lphi, p[P_KI + 3], p[P_ILIM + 3])
        mem[M_I + 4] = _start_integral(deth, eth, lth, p[P_KI + 4], p[P_ILIM + 4])
        mem[M_I + 5] = _start_integral(depsi, epsi, p[P_LAM + 5], p[P_KI + 5], p[P_ILIM + 5])
    sphi = dephi + lphi * ephi + p[P_KI + 3] * mem[M_I + 3]
    sth = deth + lth * eth + p[P_KI + 4] * mem[M_I + 4]
    spsi = depsi + p[P_LAM + 5] * epsi + p[P_KI + 5] * mem[M_I + 5]
    work[W_RS], work[W_RS + 1], work[W_RS + 2] = sphi, sth, spsi
    work[W_RSIG] = _clamp(sphi / p[P_BETA + 3], 1.0)
    work[W_RSIG + 1] = _clamp(sth / p[P_BETA + 4], 1.0)
    work[W_RSIG + 2] = _clamp(spsi / p[P_BETA + 5], 1.0)
    work[W_RE], work[W_RE + 1], work[W_RE + 2] = ephi, eth, epsi
    work[W_RDE], work[W_RDE + 1], work[W_RDE + 2] = dephi, deth, depsi
    work[W_LAM], work[W_LAM + 1] = lphi, lth


@numba.njit(**_JIT)
def accumulate(mem, k, dt):
    """``MPFISMC._mpc_tick``'s ∫kσ dt over the interval that just ended, with the σ held over it
    (paper fidelity: dhat-held-sigma), and d̂ where it is fed forward (ṡ = d − kσ − d̂_ff)."""
    if dt > 0.0 and mem[M_HELD_OK] != 0.0:
        for i in range(6):
            mem[M_KSIG + i] += (k[i] * mem[M_HELD + i] + mem[M_DFF + i]) * dt


@numba.njit(inline="always", error_model="python")
def _s_sig(work):
    return ((work[W_S], work[W_S + 1], work[W_S + 2], work[W_RS], work[W_RS + 1], work[W_RS + 2]),
            (work[W_SIG], work[W_SIG + 1], work[W_SIG + 2], work[W_RSIG], work[W_RSIG + 1], work[W_RSIG + 2]))


# ---------------------------------------------------------------- the three kernels
@numba.njit(**_JIT)
def pre(mem, work, p, table, diff, pos, vel, eul, rates, rpos, rvel, yaw_rate_ref, epsi, dt, first, gap, phi_dt):
    """Steps 1 and 4 of the tick up to the MPC: translational errors, integrals (frozen while
    saturated), sliding variables and σ (eq. 17–18, 22); Euler rates from body rates (eq. 6); the
    command filter advanced over the interval with the raw command held during it, and the
    rotational errors (not on the first sample: the filter is seeded after the inversion). Returns
    (s, σ) of the six channels (the rotational ones zero on the first sample)."""
    px, py, pz = pos
    vx, vy, vz = vel
    phi, theta, psi = eul
    pr, qr, rr = rates
    rx, ry, rz = rpos
    wx, wy, wz = rvel
    ex, ey, ez = px - rx, py - ry, pz - rz
    dex, dey, dez = vx - wx, vy - wy, vz - wz
    if dt > 0.0:
        for i, e in ((0, ex), (1, ey), (2, ez)):
            if mem[M_FR + i] == 0.0:
                mem[M_I + i] = _clamp(mem[M_I + i] + e * dt, p[P_ILIM + i])
    elif first and p[P_SURF] != 0.0:
        # deviation (mpfismc_bl_plus, paper fidelity: improved-variant): the integral starts where it puts the
        # vehicle on its surface, s(0) = 0 (Utkin and Shi's integral sliding mode), instead of
        # eq. 17–21's ∫_0^t e = 0: no reaching phase, no switching burst at the start
        mem[M_I] = _start_integral(dex, ex, p[P_LAM], p[P_KI], p[P_ILIM])
        mem[M_I + 1] = _start_integral(dey, ey, p[P_LAM + 1], p[P_KI + 1], p[P_ILIM + 1])
        mem[M_I + 2] = _start_integral(dez, ez, p[P_LAM + 2], p[P_KI + 2], p[P_ILIM + 2])
    sx = dex + p[P_LAM] * ex + p[P_KI] * mem[M_I]
    sy = dey + p[P_LAM + 1] * ey + p[P_KI + 1] * mem[M_I + 1]
    sz = dez + p[P_LAM + 2] * ez + p[P_KI + 2] * mem[M_I + 2]
    work[W_E], work[W_E + 1], work[W_E + 2] = ex, ey, ez
    work[W_DE], work[W_DE + 1], work[W_DE + 2] = dex, dey, dez
    work[W_S], work[W_S + 1], work[W_S + 2] = sx, sy, sz
    work[W_SIG] = _clamp(sx / p[P_BETA], 1.0)
    work[W_SIG + 1] = _clamp(sy / p[P_BETA + 1], 1.0)
    work[W_SIG + 2] = _clamp(sz / p[P_BETA + 2], 1.0)
    sr, cr = math.sin(phi), math.cos(phi)
    sp, cp = math.sin(theta), math.cos(theta)
    tp = sp / cp
    work[W_TRIG], work[W_TRIG + 1], work[W_TRIG + 2], work[W_TRIG + 3] = sr, cr, sp, cp
    work[W_EUL_RATE] = pr + sr * tp * qr + cr * tp * rr
    work[W_EUL_RATE + 1] = cr * qr - sr * rr
    work[W_EUL_RATE + 2] = (sr * qr + cr * rr) / cp
    for i in range(W_RS, W_LAM + 2):
        work[i] = 0.0
    if gap:
        work[W_BEFORE], work[W_BEFORE + 1] = mem[M_FX], mem[M_FV]
        work[W_BEFORE + 2], work[W_BEFORE + 3] = mem[M_TX], mem[M_TV]
        for i in range(3):
            work[W_BEFORE + 4 + i] = mem[M_I + 3 + i]
    if not first:
        if dt > 0.0:
            _advance(mem, M_FX, M_FV, mem[M_RAW], phi_dt)
            _advance(mem, M_TX, M_TV, mem[M_RAW + 1], phi_dt)
        _rotational(mem, work, p, table, diff, dt, False, phi, theta, epsi, yaw_rate_ref)
    return _s_sig(work)


@numba.njit(**_JIT)
def post_t(mem, work, p, table, diff, k, acc, eul, yaw_rate_ref, epsi, dt, first, gap, phi_dt):
    """Step 2: the laws of x, y, z (eq. 23–25) with the gains ``k`` and the thrust inversion (eq.
    9–13, corrected); on the first sample the filter seeded at the raw command and the rotational
    errors, else the raw command's slew limit; after a gap the filter advanced again with the command
    interpolated over it (paper fidelity: stream-gap-hold). Returns (s, σ) as ``pre`` does."""
    phi, theta, psi = eul
    ux = acc[0] - p[P_LAM] * work[W_DE] - p[P_KI] * work[W_E] - k[0] * work[W_SIG] - mem[M_DFF]
    uy = acc[1] - p[P_LAM + 1] * work[W_DE + 1] - p[P_KI + 1] * work[W_E + 1] - k[1] * work[W_SIG + 1] \
        - mem[M_DFF + 1]
    uz = acc[2] - p[P_LAM + 2] * work[W_DE + 2] - p[P_KI + 2] * work[W_E + 2] - k[2] * work[W_SIG + 2] \
        - mem[M_DFF + 2]
    thrust_n, raw_phi, raw_theta, thrust_sat, tilt_sat = _invert_thrust(
        ux, uy, uz, psi, p[P_MASS], p[P_G], p[P_TMIN], p[P_TMAX], p[P_TILT])
    if first:
        mem[M_FX], mem[M_FV] = raw_phi, 0.0
        mem[M_TX], mem[M_TV] = raw_theta, 0.0
        _rotational(mem, work, p, table, diff, dt, True, phi, theta, epsi, yaw_rate_ref)
    elif p[P_SLEW] > 0.0:
        # slew-limit the filter input: a step in φ_d of Δ asks the filter for ω²Δ of angular
        # acceleration, beyond the actuators for Δ ~ 0.5 rad; the limit keeps the filtered
        # reference feasible (the paper leaves the filter open: PAPER_NOTES, eq. 12–13)
        slew = p[P_SLEW] * (dt if dt > 0.0 else p[P_DTN])
        rp, rt = mem[M_RAW], mem[M_RAW + 1]
        d = raw_phi - rp
        raw_phi = rp + (slew if d > slew else (-slew if d < -slew else d))
        d = raw_theta - rt
        raw_theta = rt + (slew if d > slew else (-slew if d < -slew else d))
    if gap:
        # samples stopped for longer than the gap threshold (a stalled link or autopilot): the
        # desired attitude moved on meanwhile, and the filter held at the last command converged to
        # it and lost its rate, so the new command would reach it as a step (ω_f²Δ of feedforward
        # acceleration: 3.5 rad/s of rate command on PX4 SIH for Δ = 0.07 rad after 0.26 s). The
        # filter is advanced again over the gap with the command interpolated from the last to this
        # one (first-order hold), and the rotational errors recomputed (paper fidelity: stream-gap-hold).
        mem[M_FX], mem[M_FV] = work[W_BEFORE], work[W_BEFORE + 1]
        mem[M_TX], mem[M_TV] = work[W_BEFORE + 2], work[W_BEFORE + 3]
        for i in range(3):
            mem[M_I + 3 + i] = work[W_BEFORE + 4 + i]
        _advance_ramp(mem, M_FX, M_FV, mem[M_RAW], raw_phi, dt, p[P_OMEGA], p[P_ZETA], phi_dt)
        _advance_ramp(mem, M_TX, M_TV, mem[M_RAW + 1], raw_theta, dt, p[P_OMEGA], p[P_ZETA], phi_dt)
        _rotational(mem, work, p, table, diff, dt, False, phi, theta, epsi, yaw_rate_ref)
    work[W_THRUST], work[W_RAWPHI], work[W_RAWTH] = thrust_n, raw_phi, raw_theta
    work[W_TSAT] = 1.0 if thrust_sat else 0.0
    work[W_TILTSAT] = 1.0 if tilt_sat else 0.0
    work[W_U], work[W_U + 1], work[W_U + 2] = ux, uy, uz
    return _s_sig(work)


@numba.njit(**_JIT)
def post_r(mem, work, p, k, eul, yaw_ref, yaw_acc_ref, phi_nom):
    """Steps 3–4: the desired attitude, rate and (mean) acceleration from the command filter; the
    rotational laws (eq. 26–28) with the gains ``k``, saturated; τ = J·u (eq. 8, B = I); the rate
    command (docs/controller.md#rates-mode); the anti-windup flags of the next tick; the attitude
    setpoint (the filtered thrust direction with the yaw reference, PX4's bodyzToAttitude; paper
    fidelity: attitude-setpoint). Returns (thrust, attitude Euler, rates, torque, u_φθψ, attitude q,
    error, s, λ, u, thrust saturated, tilt saturated, torque saturated, σ)."""
    psi = eul[2]
    raw_phi, raw_theta = work[W_RAWPHI], work[W_RAWTH]
    phid, thd = mem[M_FX], mem[M_TX]
    ff = p[P_FF]
    om, ze = p[P_OMEGA], p[P_ZETA]
    if ff == FF_AVERAGE:
        dtn = p[P_DTN]
        p00, p01, p10, p11 = phi_nom
        v = mem[M_FV]
        ddphid = (p10 * (mem[M_FX] - raw_phi) + p11 * v - v) / dtn
        v = mem[M_TV]
        ddthd = (p10 * (mem[M_TX] - raw_theta) + p11 * v - v) / dtn
    elif ff == FF_INSTANT:
        ddphid = om * om * (raw_phi - mem[M_FX]) - 2.0 * ze * om * mem[M_FV]
        ddthd = om * om * (raw_theta - mem[M_TX]) - 2.0 * ze * om * mem[M_TV]
    else:
        ddphid = ddthd = 0.0
    lphi, lth, lpsi = work[W_LAM], work[W_LAM + 1], p[P_LAM + 5]
    ephi, eth, epsi = work[W_RE], work[W_RE + 1], work[W_RE + 2]
    dephi, deth, depsi = work[W_RDE], work[W_RDE + 1], work[W_RDE + 2]
    uphi = ddphid - lphi * dephi - p[P_KI + 3] * ephi - k[3] * work[W_RSIG] - mem[M_DFF + 3]
    uth = ddthd - lth * deth - p[P_KI + 4] * eth - k[4] * work[W_RSIG + 1] - mem[M_DFF + 4]
    upsi = yaw_acc_ref - lpsi * depsi - p[P_KI + 5] * epsi - k[5] * work[W_RSIG + 2] - mem[M_DFF + 5]
    u0, u1, u2 = p[P_UMAX], p[P_UMAX + 1], p[P_UMAX + 2]
    sat_phi = uphi > u0 or uphi < -u0
    if sat_phi:
        uphi = u0 if uphi > 0.0 else -u0
    sat_th = uth > u1 or uth < -u1
    if sat_th:
        uth = u1 if uth > 0.0 else -u1
    sat_psi = upsi > u2 or upsi < -u2
    if sat_psi:
        upsi = u2 if upsi > 0.0 else -u2
    torque = (p[P_J] * uphi, p[P_J + 1] * uth, p[P_J + 2] * upsi)
    # rate-level form: an inner rate loop of bandwidth ω_r gives ω̇ ≈ ω_r (ω_c − ω), so the
    # command ω_c = ω + u/ω_r realises the sliding law's acceleration u (docs/controller.md#rates-mode);
    # Euler-rate command → body rates by the inverse of eq. 6.
    sr, cr, sp, cp = work[W_TRIG], work[W_TRIG + 1], work[W_TRIG + 2], work[W_TRIG + 3]
    c_dphi = work[W_EUL_RATE] + uphi / p[P_WR]
    c_dth = work[W_EUL_RATE + 1] + uth / p[P_WR + 1]
    c_dpsi = work[W_EUL_RATE + 2] + upsi / p[P_WR + 2]
    bp = c_dphi - sp * c_dpsi
    bq = cr * c_dth + sr * cp * c_dpsi
    br = -sr * c_dth + cr * cp * c_dpsi
    rates = (_clamp(bp, p[P_RMAX]), _clamp(bq, p[P_RMAX + 1]), _clamp(br, p[P_RMAX + 2]))
    thrust_sat, tilt_sat = work[W_TSAT] != 0.0, work[W_TILTSAT] != 0.0
    f01 = 1.0 if (tilt_sat or thrust_sat) else 0.0
    mem[M_FR], mem[M_FR + 1], mem[M_FR + 2] = f01, f01, 1.0 if thrust_sat else 0.0
    mem[M_FR + 3] = 1.0 if sat_phi else 0.0
    mem[M_FR + 4] = 1.0 if sat_th else 0.0
    mem[M_FR + 5] = 1.0 if sat_psi else 0.0
    mem[M_RAW], mem[M_RAW + 1] = raw_phi, raw_theta
    # attitude setpoint for an autopilot (attitude mode): the filtered thrust direction (φ_d, θ_d
    # are solved at the measured ψ, the reduced attitude the torque law tracks) with the yaw
    # reference, built as PX4's bodyzToAttitude; its Euler angles are (φ_d', θ_d', ψ_ref).
    # Sending (φ_d, θ_d, ψ_ref) instead would rotate the horizontal thrust by ψ_ref − ψ (paper fidelity: attitude-setpoint).
    zx, zy, zz = _thrust_direction(phid, thd, psi)
    att_q = _bodyz_to_attitude(zx, zy, zz, yaw_ref)
    s, sig = _s_sig(work)
    return (work[W_THRUST], _quat_to_euler(att_q), rates, torque, (uphi, uth, upsi), att_q,
            (work[W_E], work[W_E + 1], work[W_E + 2], ephi, eth, epsi), s,
            (p[P_LAM], p[P_LAM + 1], p[P_LAM + 2], lphi, lth, lpsi),
            (work[W_U], work[W_U + 1], work[W_U + 2], uphi, uth, upsi),
            thrust_sat, tilt_sat, sat_phi or sat_th or sat_psi, sig)


@numba.njit(**_JIT)
def post(mem, work, p, table, diff, k, acc, eul, yaw_ref, yaw_rate_ref, yaw_acc_ref, epsi, dt, first, gap,
         phi_dt, phi_nom):
    """``post_t`` then ``post_r`` with the same gains (the MPC ran before both, or there is none)."""
    post_t(mem, work, p, table, diff, k, acc, eul, yaw_rate_ref, epsi, dt, first, gap, phi_dt)
    return post_r(mem, work, p, k, eul, yaw_ref, yaw_acc_ref, phi_nom)


@numba.njit(**_JIT)
def tick(mem, work, p, table, diff, k_held, k, pos, vel, eul, rates, rpos, rvel, acc, yaw_ref, yaw_rate_ref,
         yaw_acc_ref, epsi, dt, first, gap, phi_dt, phi_nom):
    """The whole tick with the gains ``k`` (no MPC update due on it): with an MPC, ∫kσ dt with the
    gains ``k_held`` in force over the interval (they differ from ``k`` while a gain ramps), then
    ``pre``, ``post_t``, ``post_r``, and this sample's σ held."""
    if p[P_MPC] != 0.0:
        accumulate(mem, k_held, dt)
    pre(mem, work, p, table, diff, pos, vel, eul, rates, rpos, rvel, yaw_rate_ref, epsi, dt, first, gap, phi_dt)
    post_t(mem, work, p, table, diff, k, acc, eul, yaw_rate_ref, epsi, dt, first, gap, phi_dt)
    out = post_r(mem, work, p, k, eul, yaw_ref, yaw_acc_ref, phi_nom)
    if p[P_MPC] != 0.0:
        hold(mem, out[13])
    return out


@numba.njit(**_JIT)
def hold(mem, sig):
    """This sample's σ, applied from now on (zero-order hold) and integrated over the next interval."""
    for i in range(6):
        mem[M_HELD + i] = sig[i]
    mem[M_HELD_OK] = 1.0


def load(p: np.ndarray, table: np.ndarray, diff: np.ndarray) -> None:
    """Every kernel run once on scratch memory with the argument types of a flight, so that none is
    compiled or loaded from numba's disk cache at the first tick (a load takes ~0.3 s, a compilation
    ~10 s on a fresh install: ``MPFISMC.__init__`` calls this, off the daemon's control loop). Changes
    nothing: the controller's own memory is not touched."""
    mem, work = np.zeros(MEM_SIZE), np.zeros(WORK_SIZE)
    k, v3, phi = (0.0,) * 6, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 1.0)
    tick(mem, work, p, table, diff, k, k, v3, v3, v3, v3, v3, v3, v3, 0.0, 0.0, 0.0, 0.0, 0.0, True, False, phi, phi)
    pre(mem, work, p, table, diff, v3, v3, v3, v3, v3, v3, 0.0, 0.0, 0.01, False, False, phi)
    post_t(mem, work, p, table, diff, k, v3, v3, 0.0, 0.0, 0.0, True, False, phi)
    post_r(mem, work, p, k, v3, 0.0, 0.0, phi)
    post(mem, work, p, table, diff, k, v3, v3, 0.0, 0.0, 0.0, 0.0, 0.01, False, False, phi, phi)
    accumulate(mem, k, 0.01)
    hold(mem, k)
