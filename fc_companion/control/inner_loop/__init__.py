"""The autopilot's inner loop as the outer loop sees it, and the outer-loop design that respects it.

In the ``attitude`` and ``rates`` output modes the autopilot's own attitude/rate controller replaces
the paper's rotational laws (eq. 26–28): the translational ISMC (eq. 17–18, 23–25) then commands a
tilt that arrives late and slowly. This module models that loop and turns the model into the
outer-loop settings. Pure: numbers in, numbers out; no I/O, no clock.

    fit.py       first order + delay: simulated, and fitted to records
    cascades.py  linear models of an autopilot's cascade from its parameters, fitted
    margins.py   the loop each channel closes over the inner loop, and its margins
    design.py    the design rule

**Model** (``InnerLoopConfig``, config ``controller.inner_loop``): per axis (roll, pitch, yaw) the
response of the attitude to the attitude *command* is a first order with a pure delay,

    θ(s)/θ_cmd(s) = e^{−s·d} / (τ s + 1),

the command held between control ticks (zero-order hold): d is the delay after the hold (a fit on
records takes the command as held; the design adds the hold's T/2 itself). Figures come from

* ``fit_first_order_delay``: least squares on records (t, command, response) — what
  ``fc-companion identify`` runs on a flight's CSV;
* ``model_from_cascades``: the same fit on the step response of a linear model of the autopilot's
  cascade (attitude P → body-rate PID with filtered D → motor lag → rigid body), built from its
  parameters: the bundled sim's SI gains (``sim_cascades``), PX4's normalised gains with the
  airframe's torque authority (``px4_cascades``: MC_ROLL_P … MC_YAWRATE_K, the control allocator's
  normalisation, SIH_* figures); ArduPilot by its input time constant (``ardupilot_model``,
  approximate until identified).

**Design rule** (``design_outer_loop``, config ``controller.design``, rule ``separation``). Inside its
boundary layer the law of channel x (eq. 23 with sat(s/β) = s/β) is a PID on the error,
u = ẍ_d − (λ + K)ė − (k_I + λK)e − K·k_I∫e with K = k/β, and the plant is ẍ = u delivered
through the inner loop. The rule chooses λ, k_I, β (and k_max, the limits, the filter, T_s) from
the model, the same way for every autopilot:

1. The loop the outer loop sees, per path (x, y: the tilt path, the larger of roll's and pitch's
   τ and d; z: the thrust path τ_T, d_T): e^{−sD}/(τs + 1), D = d + the link's delay + T/2 (the
   hold of our own command), times the command filter (x, y). When the controller flies on the
   predicted state (``design.predict``: control/prediction.py predicts it over d + the link's
   delay with the commands in flight) only ``prediction_error`` (0.25) of d + link is left in D:
   what the predictor cannot know (its model's error, the link's jitter).
   T_eff = τ + D + 2ζ/ω_f.
2. Surfaces λ = a·λ₀, k_I = a²·k_I₀ (the paper's shape s² + λ₀s + k_I₀ scaled: its damping kept),
   and for each the largest layer gain K with the loop on the model (``loop_margins``: exact
   frequency response of the law, the inner loop, the filter, the hold) within three bounds —
   maximum sensitivity M_s ≤ ``max_sensitivity`` (2.0: gain margin ≥ 2 and phase margin ≥ 29°),
   phase margin ≥ ``phase_margin_deg`` (30°), and crossover ≤ 1/(N·T_eff) (bandwidth separation
   from the inner loop, N = ``separation``, 1.5) and ≤ a tenth of the sampling frequency 2π/T
   (the hold's T/2 of delay stands for the zero-order hold only well below it); λ, √k_I ≤ that
   bound / ``slope_separation``.
   Of those, the (a, K) with the largest integral gain K·k_I wins: Åström and Hägglund's MIGO
   design (maximum integral gain under a robustness bound), i.e. the best rejection of a slowly
   varying load — wind, drag along a path, a thrust-vector bias — the surface exists to reject.
3. Switching gains: k_max ≤ what the vehicle can deliver (g·tan(tilt_max) horizontally,
   U_max/m − g vertically: beyond it the command only saturates and winds the surface up).
4. Boundary layer β = k_max/K (never below the configured β: the design only widens the layer),
   so that the largest gain the MPC may choose is the designed loop; at smaller k the loop is
   slower with more margin (every K below the designed one is within the bounds). The integral's
   clamp (``sliding.integral_limit``) widened so that the integral term K·k_I·∫e alone can command
   1.25 × the channel's cap of step 3 (a slow design's small K·k_I held a steady wind off otherwise).
5. Tilt limit = min(configured, ``design.tilt_max_rad`` (0.5), the autopilot's own); the command
   filter (eq. 26–27's φ_d, θ_d; paper fidelity: command-filter) no slower than needed: its delay 2ζ/ω_f ≤
   (τ + d)/10 where the control rate allows (ω_f ≤ 1/T), never below the configured ω_f; the slew
   limit stays the configured one (slew-limiting the command only adds lag; the autopilot limits
   its own rates).
6. MPC sample time T_s ≥ T_eff (rounded up to whole control periods): the prediction ṡ = d − kσ
   assumes a gain change acts within one sample; the horizon keeps its length in seconds.

The first version of this rule fixed the crossover at 1/(2·T_eff) and slowed the paper's surface
to a 45° phase margin: on PX4 SIH it flew without the limit cycle but held position to 0.78 m RMS
(hover) and 0.82 m (square), a position stiffness k_I + λK of 0.8 s⁻² where the PID has 2.1.

The geometric controller's outer loop (control/se3_geometric.py, ``design_se3``) goes through the same
rule: its PD position law on the same loop model (no command filter: its attitude setpoint goes to the
autopilot as it is), its gains' shape kept (k_vel × a, k_pos × a²) and a the largest within the same
bounds (M_s, PM, crossover); the design's tilt limit applies to it as to every controller.

In ``rates`` mode the attitude loop is ours: the roll and pitch laws (eq. 26–27) through the
rate-level form over the autopilot's rate loop. Their surfaces are scaled by the same rule
(``_design_rates_rotation``: λ = a·λ₀, k_I = a²·k_I₀, the fuzzy slopes' output by a; the largest
a ≥ 1 within the bounds on the rate-level model, ``Path.rate_omega_rad_s``); yaw stays as configured.

In ``torque`` mode there is no inner loop (the paper's own rotational laws fly the torques): the
design changes nothing unless the controller flies on the predicted state over a link
(``design.predict``: the torques in flight integrated through the rigid body); then, with a rule,
only the boundary layers are widened for what the predictor cannot know (``design_torque_layers``:
the same bounds, on the residual delay prediction_error·L + ``link_jitter_s`` + T/2). The paper
scenario (in-process, or over UDP in lockstep) uses neither.
"""
from __future__ import annotations

from .cascades import (AxisCascade, QuadAirframe, ardupilot_model, cascade_step_response, model_from_cascades,
                       px4_cascades, px4_sih_airframe, sim_cascades)
from .design import Se3Design, apply_design, design_check, design_outer_loop, design_se3, design_torque_layers, rate_path_delay_s
from .fit import FitResult, fit_first_order_delay, simulate_first_order_delay
from .margins import Margins, Path, channel_path, effective_lag, loop_margins, pd_margins_vec

__all__ = ["FitResult", "fit_first_order_delay", "simulate_first_order_delay", "AxisCascade",
           "QuadAirframe", "cascade_step_response", "model_from_cascades", "sim_cascades", "px4_cascades",
           "px4_sih_airframe", "ardupilot_model", "design_outer_loop", "apply_design", "loop_margins",
           "effective_lag", "channel_path", "design_torque_layers", "rate_path_delay_s", "Margins", "Path",
           "design_se3", "Se3Design", "pd_margins_vec", "design_check"]
