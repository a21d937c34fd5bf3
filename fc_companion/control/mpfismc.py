"""MPFISMC-BL: integral sliding-mode control with boundary layer on six channels, switching gains
from a small MPC (eq. 29–35), roll/pitch slopes from fuzzy logic (Table 1).

One ``update(t, state, ref)`` per control tick:
1. translational errors, integrals, sliding variables s_x, s_y, s_z (eq. 17–18, y added);
2. laws u_x, u_y, u_z (eq. 23–25) → thrust U and raw φ_d, θ_d (eq. 9–13, corrected; allocation.py);
3. a second-order command filter gives φ_d, θ_d, their rates, and the mean of their acceleration
   over the hold interval (PAPER_NOTES: instantaneous feed-forward overshoots at reference kinks);
4. rotational errors (φ̇, θ̇, ψ̇ from body rates by eq. 6), fuzzy slopes λ_φ, λ_θ, s_φ, s_θ, s_ψ
   (eq. 19–21) and laws u_φ, u_θ, u_ψ (eq. 26–28), τ = J·u (eq. 8 with B = I, eq. 15);
5. every T_s the MPC chooses the six switching gains from s, σ = sat(s/β) and the disturbance
   estimate d̂ = Δs/T + mean(k·σ) over the interval, σ as held by the zero-order hold (from ṡ = d − kσ).
The controller is pure: time arrives as ``t``; it raises ``ValueError`` on non-finite input or time
going backwards and then changes nothing. Steps 1–4 are numba kernels (``ismc_kernel.py``, the same
commands to the bit as this tick in plain Python gave); here: the checks, the samples' bookkeeping,
the MPC between the kernels, the diagnostics and the command.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from fc_common.frames import wrap_pi

from ..config import ControllerConfig
from ..datatypes import Command, Reference, VehicleState, make_command, make_diagnostics
from . import ismc_kernel as _K
from .allocation import SecondOrderFilter
from .gains_mpc import estimate_disturbance
from .sliding import integrate, sat  # noqa: F401 (inlined in the tick; kept for importers)

_isfinite = math.isfinite
_IDENTITY = (1.0, 0.0, 0.0, 1.0)      # a transition not used (no interval, or no filter feed-forward)


def check_inputs(t: float, state: VehicleState, ref: Reference) -> None:
    """Raise ValueError if any input is non-finite (one sum: a NaN or an infinity anywhere makes it
    non-finite, and inf − inf is NaN)."""
    total = (t + state.t_s + sum(state.pos_m) + sum(state.vel_m_s) + sum(state.euler_rad) + sum(state.body_rate_rad_s)
             + sum(ref.pos_m) + sum(ref.vel_m_s) + sum(ref.acc_m_s2) + ref.yaw_rad + ref.yaw_rate_rad_s
             + ref.yaw_acc_rad_s2)
    if not _isfinite(total):
        raise ValueError("non-finite state or reference: command refused, controller unchanged")


# the shortest interval between samples taken for a gap of the stream (paper fidelity: stream-gap-hold)
GAP_MIN_S = 0.1


class MPFISMC:
    """The paper's controller. With ``cfg.mpc.enabled`` and ``cfg.fuzzy.enabled`` false it is the
    fixed-gain ISMC-BL baseline (gains ``cfg.sliding.k_fixed``, slopes ``cfg.sliding.lam``)."""

    def __init__(self, cfg: ControllerConfig, control_period_s: float = 0.01, fuzzy=None, mpc=None,
                 name: str | None = None):
        """``fuzzy`` and ``mpc`` may be passed prebuilt (a shared fuzzy table, an instrumented MPC);
        by default they are built from ``cfg``."""
        if not control_period_s > 0.0:
            raise ValueError("control_period_s must be > 0")
        self.cfg = cfg
        self.name = name or ("mpfismc_bl" if cfg.mpc.enabled or cfg.fuzzy.enabled else "ismc_bl")
        self.dt_nominal = control_period_s
        # an interval longer than this between samples is a gap of the stream (a stalled link or
        # autopilot: PX4 SIH 0.26-0.36 s), not its jitter. The floor keeps a link's jitter out: at
        # 50 +/- 20 ms each way (fc-linkem) samples refused as out of order leave intervals of 20-60
        # ms, and with the first-order hold over those the paper's torque flight rang up in y
        # (3.3-3.65 m in 4 of 5 flights at half real time; 0.86 m with such intervals held)
        self._gap_s = max(2.5 * control_period_s, GAP_MIN_S)
        sl = cfg.sliding
        self._lam = sl.lam.as_tuple()
        self._ki = sl.k_i.as_tuple()
        self._beta = sl.beta.as_tuple()
        self._ilim = sl.integral_limit.as_tuple()
        self._k_fixed = sl.k_fixed.as_tuple()
        self._m = cfg.mass_kg
        self._g = cfg.gravity_m_s2
        self._J = tuple(cfg.inertia_kg_m2)
        lim = cfg.limits
        self._thrust_min, self._thrust_max, self._tilt_max = lim.thrust_min_n, lim.thrust_max_n, lim.tilt_max_rad
        self._umax = tuple(lim.ang_acc_max_rad_s2)
        self._rmax = tuple(lim.rate_max_rad_s)
        self._wr = tuple(cfg.rate_loop_bandwidth_rad_s)
        cf = cfg.command_filter
        self._ff = cf.feedforward
        self._slew = cf.slew_rad_s
        # the command filter's transition over an interval, cached per interval (its state is in the
        # kernels' memory: both filters share ω and ζ, and so the transition)
        self._trans = SecondOrderFilter(cf.omega_rad_s, cf.zeta)
        self._mpc = None
        if cfg.mpc.enabled:
            if mpc is None:
                from .gains_mpc import SwitchingGainMpc
                mpc = SwitchingGainMpc(cfg.mpc, beta=sl.beta.as_tuple())
            self._mpc = mpc
            self._ts = cfg.mpc.sample_time_s
        self._gain_ramp = cfg.mpc.enabled and cfg.mpc.gain_hold == "ramp"
        self._surface_start = sl.integral_start in ("surface", "surface_translational")
        self._surface_start_rot = sl.integral_start == "surface"
        ff = cfg.mpc.disturbance_feedforward.as_tuple()
        self._dhat_ff = ff if cfg.mpc.enabled and any(w != 0.0 for w in ff) else None
        self._kmax_ff = cfg.mpc.k_max.as_tuple()
        self._fuzzy = None
        # the design's scaling of the slopes (rates mode, control/inner_loop.py); Mamdani centroid
        # scales with its output sets, so this is the scaled rule's output exactly
        self._fuzzy_scale = cfg.fuzzy.output_scale
        if cfg.fuzzy.enabled:
            if fuzzy is None:
                from .fuzzy_slope import FuzzySlope
                fuzzy = FuzzySlope(cfg.fuzzy)
            self._fuzzy = fuzzy
        self._prm, self._tab, self._dif = _K.params(
            self._lam, self._ki, self._beta, self._ilim, self._m, self._g, self._thrust_min, self._thrust_max,
            self._tilt_max, self._umax, self._rmax, self._wr, self._J, self._slew, control_period_s, self._gap_s,
            self._fuzzy_scale, cf.omega_rad_s, cf.zeta, self._fuzzy, self._surface_start, self._surface_start_rot,
            self._ff, self._mpc is not None)
        self._mem = np.zeros(_K.MEM_SIZE)
        self._work = np.zeros(_K.WORK_SIZE)
        _K.load(self._prm, self._tab, self._dif)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget integrals, filters, gains history and time (e.g. after an autopilot reboot)."""
        self._mem[:] = 0.0                       # integrals, anti-windup flags, command filter, d̂ fed forward
        self._t_prev: float | None = None
        self._ts_prev: float | None = None       # state.t_s of the last sample used
        self._last_cmd: Command | None = None
        if self._mpc is not None:
            self._mpc.reset()
            self._k = tuple(self._mpc.k)
        else:
            self._k = self._k_fixed
        self._mpc_status = "off" if self._mpc is None else "held"
        self._t_mpc: float | None = None
        self._s_mpc = (0.0,) * 6
        self._ramp: tuple | None = None          # (t0, k_from, k_to): gain ramp after an MPC update
        self._dff = [0.0] * 6                    # d̂ fed forward (mpfismc_bl_plus), in force since the last MPC update
        self.last_d_hat: tuple = (0.0,) * 6      # d̂ given to the MPC at its last update

    def set_rate_loop_bandwidth(self, omega_rad_s: tuple[float, float, float]) -> bool:
        """The autopilot's rate-loop bandwidth per axis, for the rate-level command (rates mode), as
        read from its parameters (the bundled sim's SIM_RATE_BW_*). Returns False and keeps the
        configured one when the outer loop was designed for rates mode from a rate-loop model
        (``controller.inner_loop.rate_tau_s``, identified or derived: it takes precedence — PX4's
        MC_*RATE_P are normalised gains, 0.15, not rad/s, and read as a bandwidth they flip the
        vehicle)."""
        if len(omega_rad_s) != 3 or not all(math.isfinite(w) and w > 0.0 for w in omega_rad_s):
            raise ValueError(f"rate-loop bandwidth must be three positive values, got {omega_rad_s!r}")
        c = self.cfg
        if c.design.applied_for == "rates" and c.inner_loop.enabled and all(t > 0.0 for t in c.inner_loop.rate_tau_s):
            return False
        self._wr = tuple(float(w) for w in omega_rad_s)
        self._prm[_K.P_WR:_K.P_WR + 3] = self._wr
        return True

    @property
    def gains(self) -> tuple[float, ...]:
        return self._k

    @property
    def integrals(self) -> tuple[float, ...]:
        """∫e dt of the six channels (x, y, z, φ, θ, ψ), as the next tick starts from."""
        return tuple(self._mem[_K.M_I:_K.M_I + 6].tolist())

    @property
    def command_filter(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The command filter's state: (φ_d, φ̇_d), (θ_d, θ̇_d)."""
        m = self._mem.tolist()
        return (m[_K.M_FX], m[_K.M_FV]), (m[_K.M_TX], m[_K.M_TV])

    @property
    def mpc_failures(self) -> int:
        return self._mpc.failures if self._mpc is not None else 0

    # ------------------------------------------------------------------ tick
    def update(self, t: float, state: VehicleState, ref: Reference) -> Command:
        """``t`` is the trajectory time of the tick (it stamps the command); integrals, derivatives,
        the command filter and the MPC's intervals run on the samples' own timestamps
        ``state.t_s`` (the tick time carries the loop's jitter and latency, the
        sample time is when the state was true). A sample with the same ``t_s`` as the previous one
        is not new information: the previous command is held (no integration, no filter step, no
        MPC accumulation)."""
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
        t_prev = self._t_prev
        if t_prev is not None and t < t_prev:
            raise ValueError(f"time went backwards ({t} < {t_prev}): reset() the controller first")
        ts_prev = self._ts_prev
        if ts_prev is not None:
            if ts < ts_prev:
                raise ValueError(f"sample older than the previous one ({ts} < {ts_prev}): refused")
            if ts == ts_prev and self._last_cmd is not None:
                self._t_prev = t
                last = self._last_cmd
                diag = last.diag if last.diag is None else dataclasses.replace(last.diag, mpc_status="held")
                return dataclasses.replace(last, t_s=t, diag=diag)
        first = ts_prev is None
        dt = 0.0 if first else ts - ts_prev
        gap = not first and dt > self._gap_s
        # the command filter's transitions, in the order the filter asks for them (its cache keeps
        # the first interval of each 1 ns bin: the same coefficients, to the bit, as before)
        trans = self._trans._transition
        phi_dt = trans(dt) if not first and dt > 0.0 else _IDENTITY
        phi_nom = trans(self.dt_nominal) if self._ff == "average" else _IDENTITY
        epsi = wrap_pi(psi - yaw_ref)
        mem, work, prm, tab, dif = self._mem, self._work, self._prm, self._tab, self._dif
        mpc = self._mpc
        # the MPC runs between the kernels where it updates the gains (its first sample: after the
        # translational laws, as the gains it starts from were in force; then before every law)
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

    def _ramp_step(self, t: float) -> None:
        r = self._ramp
        if r is None:
            return
        t0, k0, k1 = r
        a = min(1.0, (t - t0 + self.dt_nominal) / self._ts)
        self._k = tuple(a0 + a * (a1 - a0) for a0, a1 in zip(k0, k1))
        if a >= 1.0:
            self._ramp = None

    def _mpc_due(self, t: float) -> bool:
        """True when the MPC updates the gains on this sample (then ``_mpc_tick`` does all of it);
        else what ``_mpc_tick`` does on a sample without an update but for the accumulation of kσ and
        the σ held, which the kernel's ``tick`` does: the status, the gain ramp's step."""
        t_mpc = self._t_mpc
        if t_mpc is None or t - t_mpc >= self._ts - 1e-9:
            return True
        self._mpc_status = "held"
        self._ramp_step(t)
        return False

    def _mpc_tick(self, t: float, dt: float, s: tuple, sig: tuple) -> None:
        """Accumulate ∫kσ dt over the interval that just ended; every T_s estimate d̂ with
        ``gains_mpc.estimate_disturbance`` (ṡ = d − kσ ⇒ d̂ = Δs/T + mean(kσ)) and let the MPC
        choose new gains.

        The σ integrated is the one *held* over the interval — the σ of the previous sample, which
        the zero-order-held law applied until now — not this sample's σ, which ends the interval
        and acts only from now on (paper fidelity: dhat-held-sigma). A bug fix of the estimator, not a design
        choice: estimate_disturbance's mean(kσ) is by definition the switching term actually
        applied, and using the end-of-interval σ biases d̂ by k·Δσ whenever s moves, i.e. in every
        transient. It applies to the faithful variant and to every other one."""
        mem, dff = self._mem, self._dff
        _K.accumulate(mem, self._k, dt)
        _K.hold(mem, sig)
        ksig = mem[_K.M_KSIG:_K.M_KSIG + 6].tolist()
        t_mpc = self._t_mpc
        if t_mpc is None:
            d_hat = (0.0,) * 6               # no history yet: assume no disturbance
        elif t - t_mpc >= self._ts - 1e-9:
            span = t - t_mpc
            s0 = self._s_mpc
            d_hat = tuple(estimate_disturbance(s[i], s0[i], ksig[i] / span, span) for i in range(6))
        else:
            self._mpc_status = "held"
            self._ramp_step(t)
            return
        k_new, status = self._mpc.update(s, sig, d_hat)
        if self._gain_ramp:
            # deviation (mpfismc_bl_plus, paper fidelity: improved-variant): the plan's k[0] is reached by a ramp over
            # T_s instead of a step, so that a gain change does not step u by Δk·σ (eq. 23–28)
            self._ramp = (t, self._k, tuple(k_new))
            self._ramp_step(t)
        else:
            self._k = tuple(k_new)
        self._mpc_status = status
        self._t_mpc = t
        self._s_mpc = s
        self.last_d_hat = d_hat
        if self._dhat_ff is not None and t_mpc is not None:
            # deviation (mpfismc_bl_plus, paper fidelity: improved-variant): the MPC's disturbance estimate fed
            # forward in the laws (eq. 23–28 − w·d̂), a disturbance observer; clipped to ±k_max
            for i in range(6):
                lim = self._kmax_ff[i]
                dff[i] = self._dhat_ff[i] * min(max(d_hat[i], -lim), lim)
            self._mem[_K.M_DFF:_K.M_DFF + 6] = dff
        mem[_K.M_KSIG:_K.M_KSIG + 6] = 0.0
