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
going backwards and then changes nothing. ``mpfismc_compiled.CompiledMPFISMC`` is this class with the
tick's arithmetic in numba (the same commands to the bit; the in-process flights fly it).
"""
from __future__ import annotations

import dataclasses
import math

from fc_common.frames import quat_to_euler, wrap_pi

from ..config import ControllerConfig
from ..datatypes import Command, Reference, VehicleState, make_command, make_diagnostics
from .allocation import SecondOrderFilter, bodyz_to_attitude, invert_thrust, thrust_direction
from .gains_mpc import estimate_disturbance
from .sliding import integrate, sat  # noqa: F401 (inlined in the tick; kept for importers)

_isfinite = math.isfinite
_sin, _cos = math.sin, math.cos


def _start_integral(de: float, e: float, lam: float, ki: float, limit: float) -> float:
    """The integral that makes s = ė + λe + k_I·I zero, clamped like the integral itself."""
    if ki <= 0.0:
        return 0.0
    v = -(de + lam * e) / ki
    return limit if v > limit else (-limit if v < -limit else v)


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
        self._filt = (SecondOrderFilter(cf.omega_rad_s, cf.zeta), SecondOrderFilter(cf.omega_rad_s, cf.zeta))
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
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget integrals, filters, gains history and time (e.g. after an autopilot reboot)."""
        self._I = [0.0] * 6
        self._t_prev: float | None = None
        self._ts_prev: float | None = None       # state.t_s of the last sample used
        self._last_cmd: Command | None = None
        self._raw_prev = (0.0, 0.0)
        self._freeze = [False] * 6
        if self._mpc is not None:
            self._mpc.reset()
            self._k = tuple(self._mpc.k)
        else:
            self._k = self._k_fixed
        self._mpc_status = "off" if self._mpc is None else "held"
        self._t_mpc: float | None = None
        self._s_mpc = (0.0,) * 6
        self._ksig = [0.0] * 6
        self._sig_held: tuple | None = None     # σ applied since the last sample (zero-order hold)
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
        return True

    @property
    def gains(self) -> tuple[float, ...]:
        return self._k

    @property
    def integrals(self) -> tuple[float, ...]:
        """∫e dt of the six channels (x, y, z, φ, θ, ψ), as the next tick starts from."""
        return tuple(self._I)

    @property
    def command_filter(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The command filter's state: (φ_d, φ̇_d), (θ_d, θ̇_d)."""
        fphi, fth = self._filt
        return (fphi.x, fphi.v), (fth.x, fth.v)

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
        px, py, pz = state.pos_m
        vx, vy, vz = state.vel_m_s
        phi, theta, psi = state.euler_rad
        p, q, r = state.body_rate_rad_s
        rx, ry, rz = ref.pos_m
        wx, wy, wz = ref.vel_m_s
        acc = ref.acc_m_s2
        ts = state.t_s
        if not _isfinite(t + ts + (px + py + pz) + (vx + vy + vz) + (phi + theta + psi) + (p + q + r)
                         + (rx + ry + rz) + (wx + wy + wz) + (acc[0] + acc[1] + acc[2]) + ref.yaw_rad
                         + ref.yaw_rate_rad_s + ref.yaw_acc_rad_s2):
            raise ValueError("non-finite state or reference: command refused, controller unchanged")
        dt = self._interval(t, ts)
        if dt is None:
            return self._held(t)
        first = self._ts_prev is None
        lam, ki, beta, I, fr, ilim = self._lam, self._ki, self._beta, self._I, self._freeze, self._ilim
        k = self._k

        # 1. translational channels (eq. 17–18, 22); integrals frozen while saturated (anti-windup)
        ex, ey, ez = px - rx, py - ry, pz - rz
        dex, dey, dez = vx - wx, vy - wy, vz - wz
        if dt > 0.0:
            # sliding.integrate, inlined (conditional integration, clamped)
            if not fr[0]:
                v, lim_ = I[0] + ex * dt, ilim[0]
                I[0] = lim_ if v > lim_ else (-lim_ if v < -lim_ else v)
            if not fr[1]:
                v, lim_ = I[1] + ey * dt, ilim[1]
                I[1] = lim_ if v > lim_ else (-lim_ if v < -lim_ else v)
            if not fr[2]:
                v, lim_ = I[2] + ez * dt, ilim[2]
                I[2] = lim_ if v > lim_ else (-lim_ if v < -lim_ else v)
        elif first and self._surface_start:
            # deviation (mpfismc_bl_plus, paper fidelity: improved-variant): the integral starts where it puts the
            # vehicle on its surface, s(0) = 0 (Utkin and Shi's integral sliding mode), instead of
            # eq. 17–21's ∫_0^t e = 0: no reaching phase, no switching burst at the start
            I[0] = _start_integral(dex, ex, lam[0], ki[0], ilim[0])
            I[1] = _start_integral(dey, ey, lam[1], ki[1], ilim[1])
            I[2] = _start_integral(dez, ez, lam[2], ki[2], ilim[2])
        sx = dex + lam[0] * ex + ki[0] * I[0]
        sy = dey + lam[1] * ey + ki[1] * I[1]
        sz = dez + lam[2] * ez + ki[2] * I[2]
        a, b, c = sx / beta[0], sy / beta[1], sz / beta[2]        # sliding.sat, inlined
        sig_t = (1.0 if a > 1.0 else (-1.0 if a < -1.0 else a), 1.0 if b > 1.0 else (-1.0 if b < -1.0 else b),
                 1.0 if c > 1.0 else (-1.0 if c < -1.0 else c))

        # Euler rates from body rates (eq. 6), trigonometry shared with the rate command below
        sr, cr = _sin(phi), _cos(phi)
        sp, cp = _sin(theta), _cos(theta)
        tp = sp / cp
        dphi = p + sr * tp * q + cr * tp * r
        dtheta = cr * q - sr * r
        dpsi = (sr * q + cr * r) / cp

        # rotational errors need the filtered desired attitude: advance the filter over the last
        # interval with the raw command that was held during it (seeded on the first tick below).
        fphi, fth = self._filt
        gap = not first and dt > self._gap_s
        if gap:
            before = (fphi.x, fphi.v, fth.x, fth.v, I[3], I[4], I[5])
        if not first:
            if dt > 0.0:
                fphi.advance(self._raw_prev[0], dt)
                fth.advance(self._raw_prev[1], dt)
            rot = self._rotational(dt, phi, theta, psi, dphi, dtheta, dpsi, ref)
            # 5. the MPC chooses the gains from s and σ before any law uses them
            if self._mpc is not None:
                self._mpc_tick(ts, dt, (sx, sy, sz) + rot[0], sig_t + rot[1])
                k = self._k

        # 2. laws for x, y, z (eq. 23–25), then thrust / attitude inversion (eq. 9–13, corrected)
        dff = self._dff
        ux = acc[0] - lam[0] * dex - ki[0] * ex - k[0] * sig_t[0] - dff[0]
        uy = acc[1] - lam[1] * dey - ki[1] * ey - k[1] * sig_t[1] - dff[1]
        uz = acc[2] - lam[2] * dez - ki[2] * ez - k[2] * sig_t[2] - dff[2]
        thrust_n, raw_phi, raw_theta, thrust_sat, tilt_sat = invert_thrust(
            ux, uy, uz, psi, self._m, self._g, self._thrust_min, self._thrust_max, self._tilt_max)
        if first:
            fphi.reset(raw_phi)
            fth.reset(raw_theta)
            rot = self._rotational(dt, phi, theta, psi, dphi, dtheta, dpsi, ref)
            if self._mpc is not None:
                self._mpc_tick(ts, dt, (sx, sy, sz) + rot[0], sig_t + rot[1])
                k = self._k
        elif self._slew > 0.0:
            # slew-limit the filter input: a step in φ_d of Δ asks the filter for ω²Δ of angular
            # acceleration, beyond the actuators for Δ ~ 0.5 rad; the limit keeps the filtered
            # reference feasible (the paper leaves the filter open: PAPER_NOTES, eq. 12–13)
            slew = self._slew * (dt if dt > 0.0 else self.dt_nominal)
            rp, rt = self._raw_prev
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
            fphi.x, fphi.v, fth.x, fth.v, I[3], I[4], I[5] = before
            rp, rt = self._raw_prev
            fphi.advance_ramp(rp, raw_phi, dt)
            fth.advance_ramp(rt, raw_theta, dt)
            rot = self._rotational(dt, phi, theta, psi, dphi, dtheta, dpsi, ref)
        (sphi, sth, spsi), (sgphi, sgth, sgpsi), (ephi, eth, epsi), (dephi, deth, depsi), (lphi, lth) = rot

        # 3. desired attitude, rate and (mean) acceleration from the command filter
        phid, thd = fphi.x, fth.x
        ff = self._ff
        if ff == "average":
            dtn = self.dt_nominal
            ddphid, ddthd = fphi.mean_accel(raw_phi, dtn), fth.mean_accel(raw_theta, dtn)
        elif ff == "instant":
            ddphid, ddthd = fphi.accel(raw_phi), fth.accel(raw_theta)
        else:
            ddphid = ddthd = 0.0

        # 4. rotational laws (eq. 26–28), τ = J·u (eq. 8, B = I)
        lpsi = lam[5]
        uphi = ddphid - lphi * dephi - ki[3] * ephi - k[3] * sgphi - dff[3]
        uth = ddthd - lth * deth - ki[4] * eth - k[4] * sgth - dff[4]
        upsi = ref.yaw_acc_rad_s2 - lpsi * depsi - ki[5] * epsi - k[5] * sgpsi - dff[5]
        u0, u1, u2 = self._umax
        sat_phi = uphi > u0 or uphi < -u0
        if sat_phi:
            uphi = u0 if uphi > 0.0 else -u0
        sat_th = uth > u1 or uth < -u1
        if sat_th:
            uth = u1 if uth > 0.0 else -u1
        sat_psi = upsi > u2 or upsi < -u2
        if sat_psi:
            upsi = u2 if upsi > 0.0 else -u2
        J0, J1, J2 = self._J
        torque = (J0 * uphi, J1 * uth, J2 * upsi)

        # rate-level form: an inner rate loop of bandwidth ω_r gives ω̇ ≈ ω_r (ω_c − ω), so the
        # command ω_c = ω + u/ω_r realises the sliding law's acceleration u (docs/controller.md#rates-mode);
        # Euler-rate command → body rates by the inverse of eq. 6.
        w0, w1, w2 = self._wr
        c_dphi, c_dth, c_dpsi = dphi + uphi / w0, dtheta + uth / w1, dpsi + upsi / w2
        r0, r1, r2 = self._rmax
        bp = c_dphi - sp * c_dpsi
        bq = cr * c_dth + sr * cp * c_dpsi
        br = -sr * c_dth + cr * cp * c_dpsi
        rates = (r0 if bp > r0 else (-r0 if bp < -r0 else bp), r1 if bq > r1 else (-r1 if bq < -r1 else bq),
                 r2 if br > r2 else (-r2 if br < -r2 else br))

        # anti-windup flags for the next tick
        fr[0] = fr[1] = tilt_sat or thrust_sat
        fr[2] = thrust_sat
        fr[3], fr[4], fr[5] = sat_phi, sat_th, sat_psi
        self._raw_prev = (raw_phi, raw_theta)
        self._t_prev = t
        self._ts_prev = ts

        # attitude setpoint for an autopilot (attitude mode): the filtered thrust direction (φ_d, θ_d
        # are solved at the measured ψ, the reduced attitude the torque law tracks) with the yaw
        # reference, built as PX4's bodyzToAttitude; its Euler angles are (φ_d', θ_d', ψ_ref).
        # Sending (φ_d, θ_d, ψ_ref) instead would rotate the horizontal thrust by ψ_ref − ψ (paper fidelity: attitude-setpoint).
        att_q = bodyz_to_attitude(*thrust_direction(phid, thd, psi), ref.yaw_rad)

        diag = make_diagnostics(
            (ex, ey, ez, ephi, eth, epsi), (sx, sy, sz, sphi, sth, spsi), k, (lam[0], lam[1], lam[2], lphi, lth, lpsi),
            (ux, uy, uz, uphi, uth, upsi), self._mpc_status, 0 if self._mpc is None else self._mpc.failures,
            thrust_sat, tilt_sat, sat_phi or sat_th or sat_psi)
        cmd = make_command(t, thrust_n, quat_to_euler(att_q), rates, torque, (uphi, uth, upsi), diag, att_q)
        self._last_cmd = cmd
        return cmd

    def _interval(self, t: float, ts: float) -> float | None:
        """The interval since the last sample used (0 on the first), or None for a sample that is not
        new (the same ``t_s``: the previous command is held); ValueError, changing nothing, for a
        tick time going backwards or a sample older than the last."""
        t_prev = self._t_prev
        if t_prev is not None and t < t_prev:
            raise ValueError(f"time went backwards ({t} < {t_prev}): reset() the controller first")
        ts_prev = self._ts_prev
        if ts_prev is None:
            return 0.0
        if ts < ts_prev:
            raise ValueError(f"sample older than the previous one ({ts} < {ts_prev}): refused")
        if ts == ts_prev and self._last_cmd is not None:
            return None
        return ts - ts_prev

    def _held(self, t: float) -> Command:
        """The previous command, stamped ``t`` (a sample that is not new: nothing integrated)."""
        self._t_prev = t
        last = self._last_cmd
        diag = last.diag if last.diag is None else dataclasses.replace(last.diag, mpc_status="held")
        return dataclasses.replace(last, t_s=t, diag=diag)

    def _rotational(self, dt, phi, theta, psi, dphi, dtheta, dpsi, ref):
        """Errors against the filtered φ_d, θ_d and ψ_ref (yaw wrapped to (−π, π]), fuzzy slopes,
        integrals and sliding variables of φ, θ, ψ (eq. 19–22)."""
        fphi, fth = self._filt
        lam, ki, beta, I, fr, ilim = self._lam, self._ki, self._beta, self._I, self._freeze, self._ilim
        ephi, eth, epsi = phi - fphi.x, theta - fth.x, wrap_pi(psi - ref.yaw_rad)
        dephi, deth, depsi = dphi - fphi.v, dtheta - fth.v, dpsi - ref.yaw_rate_rad_s
        fz = self._fuzzy
        if fz is not None:
            sc = self._fuzzy_scale
            lphi, lth = sc * fz(ephi), sc * fz(eth)
        else:
            lphi, lth = lam[3], lam[4]
        if dt > 0.0:
            # sliding.integrate, inlined (conditional integration, clamped)
            if not fr[3]:
                v, lim_ = I[3] + ephi * dt, ilim[3]
                I[3] = lim_ if v > lim_ else (-lim_ if v < -lim_ else v)
            if not fr[4]:
                v, lim_ = I[4] + eth * dt, ilim[4]
                I[4] = lim_ if v > lim_ else (-lim_ if v < -lim_ else v)
            if not fr[5]:
                v, lim_ = I[5] + epsi * dt, ilim[5]
                I[5] = lim_ if v > lim_ else (-lim_ if v < -lim_ else v)
        elif self._surface_start_rot and self._ts_prev is None:
            I[3] = _start_integral(dephi, ephi, lphi, ki[3], ilim[3])
            I[4] = _start_integral(deth, eth, lth, ki[4], ilim[4])
            I[5] = _start_integral(depsi, epsi, lam[5], ki[5], ilim[5])
        sphi = dephi + lphi * ephi + ki[3] * I[3]
        sth = deth + lth * eth + ki[4] * I[4]
        spsi = depsi + lam[5] * epsi + ki[5] * I[5]
        a, b, c = sphi / beta[3], sth / beta[4], spsi / beta[5]     # sliding.sat, inlined
        sig = (1.0 if a > 1.0 else (-1.0 if a < -1.0 else a), 1.0 if b > 1.0 else (-1.0 if b < -1.0 else b),
               1.0 if c > 1.0 else (-1.0 if c < -1.0 else c))
        return (sphi, sth, spsi), sig, (ephi, eth, epsi), (dephi, deth, depsi), (lphi, lth)

    def _ramp_step(self, t: float) -> None:
        r = self._ramp
        if r is None:
            return
        t0, k0, k1 = r
        a = min(1.0, (t - t0 + self.dt_nominal) / self._ts)
        self._k = tuple(a0 + a * (a1 - a0) for a0, a1 in zip(k0, k1))
        if a >= 1.0:
            self._ramp = None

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
        ksig, k, held, dff = self._ksig, self._k, self._sig_held, self._dff
        if dt > 0.0 and held is not None:
            # the compensation applied over the interval: kσ, and d̂ when it is fed forward (then
            # ṡ = d − kσ − d̂_ff, and Δs/T + mean(kσ + d̂_ff) still estimates the whole d)
            ksig[0] += (k[0] * held[0] + dff[0]) * dt
            ksig[1] += (k[1] * held[1] + dff[1]) * dt
            ksig[2] += (k[2] * held[2] + dff[2]) * dt
            ksig[3] += (k[3] * held[3] + dff[3]) * dt
            ksig[4] += (k[4] * held[4] + dff[4]) * dt
            ksig[5] += (k[5] * held[5] + dff[5]) * dt
        self._sig_held = sig
        self._mpc_decide(t, s, sig)

    def _mpc_decide(self, t: float, s: tuple, sig: tuple) -> bool:
        """``_mpc_tick`` after the accumulation: every T_s d̂ and the MPC's new gains (True), else
        the gains held (False). ``self._ksig`` holds ∫(kσ + d̂_ff) dt since the last update."""
        ksig, dff = self._ksig, self._dff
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
            return False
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
        for i in range(6):
            ksig[i] = 0.0
        return True
