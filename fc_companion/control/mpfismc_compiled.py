"""MPFISMC-BL with its tick's arithmetic in numba kernels (``ismc_kernel.py``): the same commands, to
the bit, as ``mpfismc.MPFISMC`` (tests/test_mpfismc.py compares them command by command), at about
0.4 of its cost. The in-process flights (``inprocess.fly``: ``repro``, the campaigns, the bench)
fly it; the daemon flies the plain-Python class, because numba costs a process about 110 MB of
memory (its import and code generator) and saves a real-time tick nothing measurable: the tick's cost
is its I/O and the caches it finds cold after 10 ms asleep, not the laws (docs/benchmarks.md).

What stays in Python is what is not arithmetic on floats: the input checks, the samples'
bookkeeping, the MPC (between two kernels where it is due), the command filter's transition per
interval (cached), the diagnostics and the command. A law changed in ``mpfismc.py`` is changed in
``ismc_kernel.py`` too; the comparison test fails until both agree.
"""
from __future__ import annotations

import numpy as np

from fc_common.frames import wrap_pi

from ..datatypes import Command, Reference, VehicleState, make_command, make_diagnostics
from . import ismc_kernel as _K
from .mpfismc import MPFISMC, _isfinite

_IDENTITY = (1.0, 0.0, 0.0, 1.0)      # a transition not used (no interval, or no filter feed-forward)


class CompiledMPFISMC(MPFISMC):
    """``MPFISMC`` whose ``update`` runs the kernels. Its state between ticks (integrals,
    anti-windup flags, the command filter, the raw command held, ∫kσ, the σ held, d̂ fed forward)
    lives in the kernels' memory array; the MPC, the gains and their ramp as in ``MPFISMC``."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        cf = self.cfg.command_filter
        self._trans = self._filt[0]        # its transition cache: both filters share ω, ζ and the intervals
        self._prm, self._tab, self._dif = _K.params(
            self._lam, self._ki, self._beta, self._ilim, self._m, self._g, self._thrust_min, self._thrust_max,
            self._tilt_max, self._umax, self._rmax, self._wr, self._J, self._slew, self.dt_nominal,
            self._fuzzy_scale, cf.omega_rad_s, cf.zeta, self._fuzzy, self._surface_start, self._surface_start_rot,
            self._ff, self._mpc is not None)
        self._mem = np.zeros(_K.MEM_SIZE)
        self._work = np.zeros(_K.WORK_SIZE)
        _K.load(self._prm, self._tab, self._dif)     # loaded (or compiled) now, not at the first tick

    def reset(self) -> None:
        super().reset()
        if hasattr(self, "_mem"):
            self._mem[:] = 0.0

    def set_rate_loop_bandwidth(self, omega_rad_s: tuple[float, float, float]) -> bool:
        changed = super().set_rate_loop_bandwidth(omega_rad_s)
        if changed:
            self._prm[_K.P_WR:_K.P_WR + 3] = self._wr
        return changed

    @property
    def integrals(self) -> tuple[float, ...]:
        return tuple(self._mem[_K.M_I:_K.M_I + 6].tolist())

    @property
    def command_filter(self) -> tuple[tuple[float, float], tuple[float, float]]:
        m = self._mem.tolist()
        return (m[_K.M_FX], m[_K.M_FV]), (m[_K.M_TX], m[_K.M_TV])

    def update(self, t: float, state: VehicleState, ref: Reference) -> Command:
        """``MPFISMC.update``, the arithmetic in the kernels."""
        # the inputs unpacked once; check_inputs' one sum on them (the same additions in the same order)
        pos, vel, eul, rates = state.pos_m, state.vel_m_s, state.euler_rad, state.body_rate_rad_s
        px, py, pz = pos
        vx, vy, vz = vel
        phi, theta, psi = eul
        p, q, r = rates
        rx, ry, rz = ref.pos_m
        wx, wy, wz = ref.vel_m_s
        acc = ref.acc_m_s2
        ts = state.t_s
        yaw_ref, yaw_rate_ref, yaw_acc_ref = ref.yaw_rad, ref.yaw_rate_rad_s, ref.yaw_acc_rad_s2
        if not _isfinite(t + ts + (px + py + pz) + (vx + vy + vz) + (phi + theta + psi) + (p + q + r)
                         + (rx + ry + rz) + (wx + wy + wz) + (acc[0] + acc[1] + acc[2]) + yaw_ref
                         + yaw_rate_ref + yaw_acc_ref):
            raise ValueError("non-finite state or reference: command refused, controller unchanged")
        dt = self._interval(t, ts)
        if dt is None:
            return self._held(t)
        first = self._ts_prev is None
        gap = not first and dt > self._gap_s
        # the command filter's transitions, asked for in the order the filters of MPFISMC ask (its
        # cache keeps the first interval of each 1 ns bin: the same coefficients, to the bit)
        trans = self._trans._transition
        phi_dt = trans(dt) if not first and dt > 0.0 else _IDENTITY
        phi_nom = trans(self.dt_nominal) if self._ff == "average" else _IDENTITY
        epsi = wrap_pi(psi - yaw_ref)
        mem, work, prm, tab, dif = self._mem, self._work, self._prm, self._tab, self._dif
        mpc = self._mpc
        # where the MPC updates the gains it runs between the kernels: on the first sample after the
        # translational laws (they used the gains it starts from), later before every law
        k_held = self._k
        if mpc is None or (not first and not gap and not self._mpc_due(ts)):
            out = _K.tick(mem, work, prm, tab, dif, k_held, self._k, pos, vel, eul, rates, ref.pos_m, ref.vel_m_s,
                          acc, yaw_ref, yaw_rate_ref, yaw_acc_ref, epsi, dt, first, gap, phi_dt, phi_nom)
        elif first:
            _K.pre(mem, work, prm, tab, dif, pos, vel, eul, rates, ref.pos_m, ref.vel_m_s, yaw_rate_ref, epsi,
                   dt, True, False, phi_dt)
            s, sig = _K.post_t(mem, work, prm, tab, dif, self._k, acc, eul, yaw_rate_ref, epsi, dt, True, False,
                               phi_dt)
            self._mpc_tick(ts, dt, s, sig)
            out = _K.post_r(mem, work, prm, self._k, eul, yaw_ref, yaw_acc_ref, phi_nom)
        else:
            s, sig = _K.pre(mem, work, prm, tab, dif, pos, vel, eul, rates, ref.pos_m, ref.vel_m_s, yaw_rate_ref,
                            epsi, dt, False, gap, phi_dt)
            self._mpc_tick(ts, dt, s, sig)
            out = _K.post(mem, work, prm, tab, dif, self._k, acc, eul, yaw_ref, yaw_rate_ref, yaw_acc_ref, epsi,
                          dt, False, gap, phi_dt, phi_nom)
        thrust_n, att_euler, body_rates, torque, u_rot, att_q, err, s6, lam6, u6, thrust_sat, tilt_sat, tq_sat, _ = out
        self._t_prev = t
        self._ts_prev = ts
        diag = make_diagnostics(err, s6, self._k, lam6, u6, self._mpc_status, 0 if mpc is None else mpc.failures,
                                thrust_sat, tilt_sat, tq_sat)
        cmd = make_command(t, thrust_n, att_euler, body_rates, torque, u_rot, diag, att_q)
        self._last_cmd = cmd
        return cmd

    def _mpc_due(self, t: float) -> bool:
        """True when the MPC updates the gains on this sample (then ``_mpc_tick`` does all of it);
        else what ``_mpc_tick`` does on a sample without an update but for ∫kσ and the σ held, which
        the kernels' ``tick`` does: the status, the gain ramp's step."""
        t_mpc = self._t_mpc
        if t_mpc is None or t - t_mpc >= self._ts - 1e-9:
            return True
        self._mpc_status = "held"
        self._ramp_step(t)
        return False

    def _mpc_tick(self, t: float, dt: float, s: tuple, sig: tuple) -> None:
        """``MPFISMC._mpc_tick`` with ∫kσ and the σ held in the kernels' memory."""
        mem = self._mem
        _K.accumulate(mem, self._k, dt)
        _K.hold(mem, sig)
        self._ksig = mem[_K.M_KSIG:_K.M_KSIG + 6].tolist()
        if self._mpc_decide(t, s, sig):
            mem[_K.M_KSIG:_K.M_KSIG + 6] = 0.0
            mem[_K.M_DFF:_K.M_DFF + 6] = self._dff
