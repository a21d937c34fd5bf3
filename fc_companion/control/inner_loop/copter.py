"""A linear(ised) model of ArduPilot Copter's attitude cascade, one axis at a time, and the first
order + delay the outer loop sees, fitted to its step response — built from the autopilot's own
parameters by its dialect (fc_companion/autopilots/ardupilot.py). Pure: numbers in, numbers out.

The structure is Copter 4.x's ``AC_AttitudeControl_Multi`` as GUIDED_NOGPS flies an attitude target
(``input_quaternion``), run at SCHED_LOOP_RATE in Copter's fast-loop order (the rate controller flies
the rate target the attitude controller made in the previous loop):

1. input shaping (ATC_RATE_FF_ENAB 1): the target angle θ_t follows the command through
   ω_t ← slew(ω_t → sqrt_controller(θ_cmd − θ_t, 1/ATC_INPUT_TC, ATC_ACCEL_x_MAX), ATC_ACCEL_x_MAX·h),
   θ_t += ω_t·h; without feed-forward θ_t = θ_cmd, ω_t = 0;
2. the angle loop: rate target = sqrt_controller(θ_t − θ, ATC_ANG_x_P, clamp(ATC_ACCEL_x_MAX/2,
   40°/s², 720°/s²)) + ω_t, within ATC_RATE_x_MAX;
3. the rate PID (``AC_PID``): target low-pass FLTT, error low-pass FLTE, derivative of the error
   low-pass FLTD; output P·e + I + D·ė + FF·target (motor output, −1..1, per rad/s), I within IMAX;
4. the airframe: output × authority (rad/s² per unit of output: the one figure ArduPilot's
   parameters do not hold), a first-order motor lag, the body ω̇ = α − damping·ω, θ̇ = ω;
5. the gyro through INS_GYRO_FILTER (ArduPilot's ``LowPassFilter2p``, a 2nd-order Butterworth) at
   ``sample_rate_hz``.

The EKF's own lag and the scheduling/output path are not in the structure: a pipeline delay added to
the fitted delay (a pure delay in a linear loop adds to the fit's delay)."""
from __future__ import annotations

import math
from dataclasses import dataclass

from .fit import fit_first_order_delay

__all__ = ["CopterAxis", "copter_step_response", "copter_rate_step_response", "copter_axis_fit"]

_ACCEL_RP_CTRL = (math.radians(40.0), math.radians(720.0))
_ACCEL_Y_CTRL = (math.radians(10.0), math.radians(120.0))


@dataclass(frozen=True)
class CopterAxis:
    """One axis of ArduPilot Copter's attitude cascade: the parameters in ArduPilot's units where
    they are ArduPilot's (rate gains in motor output per rad/s), SI otherwise."""

    input_tc_s: float = 0.15                 # ATC_INPUT_TC
    rate_ff_enabled: bool = True             # ATC_RATE_FF_ENAB
    accel_max_rad_s2: float = math.radians(1100.0)   # ATC_ACCEL_x_MAX (cdeg/s² → rad/s²); 0: none
    ang_p_1_s: float = 4.5                   # ATC_ANG_x_P
    rate_max_rad_s: float = 0.0              # ATC_RATE_x_MAX (0: none)
    rate_p: float = 0.135                    # ATC_RAT_x_P, output per rad/s
    rate_i: float = 0.135                    # ATC_RAT_x_I, output per rad
    rate_d: float = 0.0036                   # ATC_RAT_x_D, output per rad/s²
    rate_ff: float = 0.0                     # ATC_RAT_x_FF
    rate_imax: float = 0.5                   # ATC_RAT_x_IMAX, output
    fltt_hz: float = 20.0                    # ATC_RAT_x_FLTT
    flte_hz: float = 0.0                     # ATC_RAT_x_FLTE
    fltd_hz: float = 20.0                    # ATC_RAT_x_FLTD
    gyro_cutoff_hz: float = 20.0             # INS_GYRO_FILTER
    loop_rate_hz: float = 400.0              # SCHED_LOOP_RATE
    yaw: bool = False                        # the yaw axis (its angle loop's acceleration bounds)
    authority_rad_s2: float = 300.0          # angular acceleration per unit of output (airframe)
    motor_tau_s: float = 0.02                # motor/ESC lag (airframe)
    damping_1_s: float = 0.0
    sample_rate_hz: float = 1200.0           # the gyro filter's and the body's integration rate


def _alpha(h: float, hz: float) -> float:
    """AC_PID's filter coefficient: h/(h + 1/(2πf)); 1 (no filter) when f ≤ 0."""
    return 1.0 if hz <= 0.0 else h / (h + 1.0 / (2.0 * math.pi * hz))


def _sqrt_controller(error: float, p: float, second_ord_lim: float, dt: float) -> float:
    """AP_Math ``sqrt_controller`` (linear near zero, square-root beyond ``second_ord_lim``/p²)."""
    if second_ord_lim <= 0.0:
        rate = error * p
    elif p == 0.0:
        rate = math.copysign(math.sqrt(2.0 * second_ord_lim * abs(error)), error) if error else 0.0
    else:
        lin = second_ord_lim / (p * p)
        if abs(error) > lin:
            rate = math.copysign(math.sqrt(2.0 * second_ord_lim * (abs(error) - 0.5 * lin)), error)
        else:
            rate = error * p
    if dt > 0.0:
        m = abs(error) / dt
        rate = min(max(rate, -m), m)
    return rate


def _lpf2p(sample_hz: float, cutoff_hz: float):
    fr = sample_hz / cutoff_hz
    ohm = math.tan(math.pi / fr)
    c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
    b0 = ohm * ohm / c
    return b0, 2.0 * b0, b0, 2.0 * (ohm * ohm - 1.0) / c, (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c


def _simulate(ax: CopterAxis, command, duration_s: float, control_period_s: float, rate_step: float | None = None):
    """Samples (t, command, angle, rate) at the control period; ``command(t)`` the attitude command
    held between control ticks, or (``rate_step``) a rate target stepped at ``lead`` with the angle
    loop open."""
    import numpy as np
    loop_h = 1.0 / ax.loop_rate_hz
    sub = max(1, int(round(ax.sample_rate_hz / ax.loop_rate_hz)))
    h = loop_h / sub
    n = int(round(duration_s / control_period_s))
    per_tick = control_period_s / loop_h
    use_gyro = 0.0 < ax.gyro_cutoff_hz < 0.5 * ax.sample_rate_hz
    if use_gyro:
        b0, b1, b2, a1, a2 = _lpf2p(ax.sample_rate_hz, ax.gyro_cutoff_hz)
    at, ae, ad = _alpha(loop_h, ax.fltt_hz), _alpha(loop_h, ax.flte_hz), _alpha(loop_h, ax.fltd_hz)
    lo, hi = _ACCEL_Y_CTRL if ax.yaw else _ACCEL_RP_CTRL
    acc_ctrl = min(max(0.5 * ax.accel_max_rad_s2, lo), hi) if ax.accel_max_rad_s2 > 0.0 else 0.0
    th = w = acc = 0.0
    x1 = x2 = y1 = y2 = 0.0
    wm = 0.0
    th_t = w_t = 0.0
    rate_target = 0.0
    tgt_f = err_f = derr_f = integ = 0.0
    err_prev = None
    ts, us, ys, ws, tgs = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    loop_t = 0.0
    k = 0
    for i in range(n):
        t = i * control_period_s
        cmd = command(t)
        ts[i], us[i], ys[i], ws[i], tgs[i] = t, cmd, th, w, th_t
        # the loops that run before the next control tick
        loops_end = (i + 1) * per_tick
        while k < loops_end - 1e-9:
            k += 1
            loop_t += loop_h
            # 1. the rate controller on the previous loop's rate target
            tgt_f += at * (rate_target - tgt_f)
            err = tgt_f - wm
            err_f += ae * (err - err_f)
            derr = 0.0 if err_prev is None else (err_f - err_prev) / loop_h
            err_prev = err_f
            derr_f += ad * (derr - derr_f)
            integ = min(max(integ + ax.rate_i * err_f * loop_h, -ax.rate_imax), ax.rate_imax)
            out = ax.rate_p * err_f + integ + ax.rate_d * derr_f + ax.rate_ff * tgt_f
            demand = ax.authority_rad_s2 * out
            # 2. the attitude controller: the next rate target
            if rate_step is not None:
                rate_target = rate_step if loop_t > 0.2 else 0.0
            else:
                if ax.rate_ff_enabled:
                    v = _sqrt_controller(cmd - th_t, 1.0 / max(ax.input_tc_s, 0.01), ax.accel_max_rad_s2, loop_h)
                    if ax.accel_max_rad_s2 > 0.0:
                        d = ax.accel_max_rad_s2 * loop_h
                        v = min(max(v, w_t - d), w_t + d)
                    w_t = v
                    th_t += w_t * loop_h
                else:
                    th_t, w_t = cmd, 0.0
                rate_target = _sqrt_controller(th_t - th, ax.ang_p_1_s, acc_ctrl, loop_h) + w_t
                if ax.rate_max_rad_s > 0.0:
                    rate_target = min(max(rate_target, -ax.rate_max_rad_s), ax.rate_max_rad_s)
            # 3. the airframe until the next loop (motor lag exact for the held demand)
            for _ in range(sub):
                acc = demand + (acc - demand) * (math.exp(-h / ax.motor_tau_s) if ax.motor_tau_s > 0.0 else 0.0)
                w += (acc - ax.damping_1_s * w) * h
                th += w * h
                if use_gyro:
                    wm = b0 * w + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2
                    x2, x1, y2, y1 = x1, w, y1, wm
                else:
                    wm = w
    return ts, us, ys, ws, tgs


def copter_step_response(ax: CopterAxis, amplitude_rad: float = 0.02, duration_s: float = 2.5,
                         control_period_s: float = 0.01, lead_s: float = 0.2, target: bool = False):
    """(t, command, angle) of the cascade's response to an attitude step of ``amplitude_rad`` held
    from ``lead_s`` (the command held between control ticks, as the daemon's setpoints are);
    ``target``: (t, command, shaped target, angle)."""
    t, u, y, _, tg = _simulate(ax, lambda tt: amplitude_rad if tt >= lead_s - 1e-12 else 0.0, duration_s,
                               control_period_s)
    return (t, u, tg, y) if target else (t, u, y)


def copter_rate_step_response(ax: CopterAxis, amplitude_rad_s: float = 0.2, duration_s: float = 1.0,
                              control_period_s: float = 0.005):
    """(t, rate target, body rate) of the rate loop alone (the angle loop open) to a rate step at 0.2 s."""
    t, _, _, w, _ = _simulate(ax, lambda tt: 0.0, duration_s, control_period_s, rate_step=amplitude_rad_s)
    u = (t > 0.2).astype(float) * amplitude_rad_s
    return t, u, w


def copter_axis_fit(ax: CopterAxis, pipeline_delay_s: float = 0.0, *, control_period_s: float = 0.005,
                    amplitude_rad: float = 0.02) -> tuple[float, float, float]:
    """(τ, delay, rate-loop τ) of one axis, in two stages of the step response: the input shaping
    (command → shaped target: a first order of ATC_INPUT_TC in its linear range, the acceleration
    limit a little delay) fitted as a first order + delay (τ₁, d₁), and the attitude's tracking of
    its target (angle P, rate PID, filters, airframe) fitted as another (τ₂, d₂); the model is τ = τ₁,
    delay = d₁ + τ₂ + d₂ + the pipeline delay (the tracking lag counted as delay: the outer loop sees
    the shaping's first order and everything after it late — conservative, as a lag costs less phase
    than the same delay). Without feed-forward (no shaping) τ = τ₂, delay = d₂ + the pipeline. The
    rate loop's first order (rates mode) is fitted to its rate step response, its delay folded in."""
    t, u, tg, y = copter_step_response(ax, amplitude_rad, control_period_s=control_period_s, target=True)
    f2 = fit_first_order_delay(t, tg, y, fit_offset=False)
    if ax.rate_ff_enabled:
        f1 = fit_first_order_delay(t, u, tg, fit_offset=False)
        tau, delay = f1.tau_s, f1.delay_s + f2.tau_s + f2.delay_s
    else:
        tau, delay = f2.tau_s, f2.delay_s
    tr, ur, wr = copter_rate_step_response(ax)
    fr = fit_first_order_delay(tr, ur, wr, fit_offset=False, delay_bounds=(0.0, 0.2))
    return tau, delay + pipeline_delay_s, fr.tau_s + fr.delay_s
