"""Controller configuration: YAML → validated frozen dataclasses (see ``fc_common.schema``).

``configs/paper.yaml`` holds the paper's values (§4, Table 2) under ``controller:``. Everything the
controller uses (gains, bounds, horizons, weights, membership functions) comes from here.
"""
from __future__ import annotations

from dataclasses import dataclass

from fc_common.schema import ConfigError, load_file, load_mapping, param  # noqa: F401  (re-exported)

from .autopilots import DEFAULT as DEFAULT_DIALECT, DIALECTS
from .runtime.envelope import EnvelopeConfig
from .trajectory import TrajectoryConfig
from .datatypes import CHANNELS


@dataclass(frozen=True)
class Channels:
    """One non-negative value per channel (x, y, z, φ, θ, ψ)."""

    x: float = param(1.0, lo=0.0, hi=1e4)
    y: float = param(1.0, lo=0.0, hi=1e4)
    z: float = param(1.0, lo=0.0, hi=1e4)
    phi: float = param(1.0, lo=0.0, hi=1e4)
    theta: float = param(1.0, lo=0.0, hi=1e4)
    psi: float = param(1.0, lo=0.0, hi=1e4)

    def as_tuple(self) -> tuple[float, ...]:
        return tuple(getattr(self, c) for c in CHANNELS)

    @staticmethod
    def of(x: float, y: float, z: float, phi: float, theta: float, psi: float) -> "Channels":
        return Channels(x=x, y=y, z=z, phi=phi, theta=theta, psi=psi)


@dataclass(frozen=True)
class SlidingConfig:
    """Integral sliding surfaces (eq. 17–21) and laws (eq. 23–28)."""

    lam: Channels = param(default_factory=lambda: Channels.of(1.0, 1.0, 1.6, 1.0, 1.0, 1.0),
                          doc="sliding slopes λ (φ, θ used only when the fuzzy slopes are off)")
    k_i: Channels = param(default_factory=lambda: Channels.of(1.0, 1.0, 2.0, 1.0, 1.0, 0.14),
                          doc="integral gains k_I (§4)")
    beta: Channels = param(default_factory=lambda: Channels.of(1.0, 1.0, 1.0, 1.0, 1.0, 1.0),
                           doc="boundary-layer widths β (§4: 1 on all channels)")
    k_fixed: Channels = param(default_factory=lambda: Channels.of(1.0, 1.0, 1.0, 1.0, 1.0, 1.0),
                              doc="switching gains when the MPC is off (fixed-gain ISMC-BL)")
    integral_limit: Channels = param(default_factory=lambda: Channels.of(2.0, 2.0, 2.0, 1.0, 1.0, 2.0),
                                     doc="clamp on |∫e dt| (m·s or rad·s), anti-windup backstop")
    integral_start: str = param("zero", choices=("zero", "surface", "surface_translational"),
                                doc="zero: ∫_0^t e (eq. 17–21); surface: the integral starts at the value that "
                                    "makes s(0) = 0 (integral sliding mode without reaching phase), "
                                    "surface_translational: so on x, y, z only")

    def __post_init__(self) -> None:
        for c in CHANNELS:
            if getattr(self.beta, c) <= 0.0:
                raise ValueError(f"beta.{c} must be > 0")


@dataclass(frozen=True)
class LimitsConfig:
    thrust_min_n: float = param(0.5, lo=0.0, hi=1e3, unit="N", doc="lowest collective thrust commanded")
    thrust_max_n: float = param(14.5, lo=0.0, hi=1e3, lo_open=True, unit="N",
                                doc="highest collective thrust commanded")
    tilt_max_rad: float = param(0.6, lo=0.05, hi=1.4, unit="rad", doc="max tilt of the thrust vector (bounds |φ_d| and |θ_d|)")
    ang_acc_max_rad_s2: tuple[float, ...] = param((200.0, 200.0, 50.0), lo=0.0, hi=1e4, lo_open=True,
                                                  length=3, unit="rad/s²",
                                                  doc="max |u_φ|, |u_θ|, |u_ψ| (torque = J·u)")
    rate_max_rad_s: tuple[float, ...] = param((3.5, 3.5, 2.0), lo=0.0, hi=50.0, lo_open=True, length=3,
                                              unit="rad/s", doc="max |p|, |q|, |r| of rate commands")

    def __post_init__(self) -> None:
        if self.thrust_min_n >= self.thrust_max_n:
            raise ValueError("thrust_min_n must be below thrust_max_n")


@dataclass(frozen=True)
class CommandFilterConfig:
    """Second-order filter giving φ_d, θ_d and their derivatives (PAPER_NOTES, eq. 12–13)."""

    omega_rad_s: float = param(40.0, lo=1.0, hi=500.0, unit="rad/s", doc="natural frequency")
    zeta: float = param(1.0, lo=0.3, hi=3.0, doc="damping ratio")
    feedforward: str = param("average", choices=("average", "instant", "none"),
                             doc="φ̈_d fed forward: mean over the hold interval, instantaneous, or none")
    slew_rad_s: float = param(10.0, lo=0.0, hi=1e4, unit="rad/s",
                              doc="slew-rate limit on the raw φ_d, θ_d entering the filter (0: none)")


@dataclass(frozen=True)
class OsqpConfig:
    """OSQP settings of the switching-gain MPC (control/gains_mpc.py).

    OSQP's own defaults (eps 1e-3, no polishing) miss the exact gains by up to ~0.2. Polishing does
    not rescue loose tolerances: OSQP skips it whenever no bound is active (all gains interior), and
    eps 1e-6 alone then leaves errors of ~3e-4; it also prints an unguarded line to stdout on each
    such solve (osqp/osqp#785). The dual residual test is eps_abs + eps_rel·max(‖Px‖, ‖q‖, ‖Aᵀy‖)
    with ‖q‖ ~ 10 here, and a gain error is up to that residual over λ_min(P) ≥ μ_k·λ_min(DᵀD)
    (0.38·μ_k for N_c = 2): hence the small eps_rel. With these defaults the gains are within ~3e-7
    of the exact optimum for the paper's weights, and within 1e-4 even for μ_k = 0.001 or N_p = 50
    (tests/test_gains_mpc.py)."""

    eps_abs: float = param(1e-8, lo=1e-12, hi=1e-2, lo_open=True)
    eps_rel: float = param(1e-9, lo=1e-12, hi=1e-2, lo_open=True)
    polish: bool = param(False, doc="OSQP 'polishing' (skipped by OSQP when no bound is active)")
    max_iter: int = param(4000, lo=10, hi=100000)
    check_termination: int = param(10, lo=1, hi=1000, doc="iterations between termination checks")
    scaling: int = param(10, lo=0, hi=100)
    adaptive_rho: bool = param(True)
    adaptive_rho_interval: int = param(10, lo=0, hi=100000,
                                       doc="iterations between ρ updates (0: OSQP chooses)")
    warm_start: bool = param(True, doc="start each solve from the previous solution")


@dataclass(frozen=True)
class MpcConfig:
    """Switching-gain MPC (eq. 29–35, Table 2)."""

    enabled: bool = param(True, doc="off: fixed gains sliding.k_fixed (ISMC-BL baseline)")
    variant: str = param("faithful", choices=("faithful", "effort", "moving"),
                         doc="faithful: eq. 29 as written, σ frozen over the horizon; effort: adds mu_effort·k² "
                             "(a named variant); moving: σ = sat(s/β) moves along the prediction, linearised "
                             "about the gain in force, with mu_effort·k² (mpfismc_bl_plus)")
    sample_time_s: float = param(0.1, lo=0.001, hi=10.0, unit="s", doc="T_s")
    horizon: int = param(10, lo=1, hi=200, doc="prediction horizon N_p")
    control_horizon: int = param(2, lo=1, hi=50, doc="control horizon N_c (k held after it)")
    gamma: Channels = param(default_factory=lambda: Channels.of(1.0, 1.0, 1.0, 1.0, 1.0, 1.0),
                            doc="disturbance bound γ (eq. 35)")
    eta: Channels = param(default_factory=lambda: Channels.of(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                          doc="margin η (eq. 35): k_min = γ + η")
    k_max: Channels = param(default_factory=lambda: Channels.of(15.0, 15.0, 15.0, 10.0, 10.0, 15.0),
                            doc="upper gain bounds (Table 2; 10 for φ and θ)")
    mu_s: float = param(1.0, lo=0.0, hi=1e6, doc="weight on s² (eq. 29)")
    mu_k: float = param(0.1, lo=0.0, hi=1e6, lo_open=True, doc="weight on Δk² (eq. 29)")
    mu_effort: float = param(0.01, lo=0.0, hi=1e6,
                             doc="weight on Σ_{j<N_p} k[j]² (variant 'effort' only; > 0 there)")
    substeps: int = param(10, lo=1, hi=1000, doc="variant 'moving': integration steps per T_s of the prediction")
    gain_hold: str = param("step", choices=("step", "ramp"),
                           doc="step: each update's k[0] applied at once (faithful); ramp: reached linearly over T_s")
    disturbance_feedforward: Channels = param(default_factory=lambda: Channels.of(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                                              doc="per channel, the fraction of the estimate d̂ subtracted in the laws "
                                                  "(0: the paper's laws)")
    disturbance_smoothing: float = param(1.0, lo=0.0, hi=1.0, lo_open=True,
                                         doc="weight of the newest d̂ sample (1 = no smoothing)")
    osqp: OsqpConfig = param(default_factory=OsqpConfig)

    def __post_init__(self) -> None:
        if self.control_horizon > self.horizon:
            raise ValueError("control_horizon must not exceed horizon")
        if self.variant == "effort" and self.mu_effort <= 0.0:
            raise ValueError("variant 'effort' needs mu_effort > 0 (with 0 it is the faithful cost)")
        for c in CHANNELS:
            lo = getattr(self.gamma, c) + getattr(self.eta, c)
            if lo > getattr(self.k_max, c):
                raise ValueError(f"k_min = gamma + eta of channel {c} ({lo}) exceeds k_max ({getattr(self.k_max, c)})")

    def k_min(self) -> tuple[float, ...]:
        return tuple(getattr(self.gamma, c) + getattr(self.eta, c) for c in CHANNELS)


@dataclass(frozen=True)
class FuzzyConfig:
    """Fuzzy slopes λ_φ, λ_θ (Table 1). Input e ∈ [−e_max, e_max] with triangular N, Z, P;
    output sets S and L are triangles centred on lambda_small and lambda_large."""

    enabled: bool = param(True, doc="off: λ_φ, λ_θ fixed at sliding.lam")
    error_max_rad: float = param(0.2, lo=1e-3, hi=3.0, unit="rad", doc="input universe half-width")
    lambda_small: float = param(1.0, lo=0.01, hi=100.0, doc="peak of output set S")
    lambda_large: float = param(3.0, lo=0.01, hi=100.0, doc="peak of output set L")
    output_halfwidth: float = param(1.0, lo=1e-3, hi=100.0, doc="half-width of the S and L triangles")
    output_scale: float = param(1.0, lo=0.01, hi=100.0,
                                doc="λ_φ, λ_θ are the rule's output times this (the outer-loop design's scaling of "
                                    "the paper's slopes in rates mode; the table is of the unscaled system)")
    table_points: int = param(801, lo=11, hi=100001, doc="points of the precomputed lookup table")
    universe_points: int = param(201, lo=11, hi=100001,
                                 doc="resolution of the scikit-fuzzy universes (the triangles' "
                                     "breakpoints are always added: exact at any resolution)")

    def __post_init__(self) -> None:
        if self.lambda_small >= self.lambda_large:
            raise ValueError("lambda_small must be below lambda_large")
        if self.lambda_small - self.output_halfwidth < 0.0:
            raise ValueError("lambda_small - output_halfwidth must be >= 0 (slopes stay positive)")
        if self.table_points % 2 == 0:
            raise ValueError("table_points must be odd, so that e = 0 (the kink of λ(|e|)) is a node")


@dataclass(frozen=True)
class InnerLoopConfig:
    """The autopilot's own attitude loop as the outer loop sees it (attitude and rates modes):
    per axis a first order with time constant τ and a pure delay (control/inner_loop.py), from the
    autopilot's parameters (tools/inner_loop_figures.py) or from ``fc-companion identify``."""

    enabled: bool = param(False, doc="false: no model given here (from_autopilot may derive one); controller.design "
                                     "does nothing without one")
    from_autopilot: bool = param(False, doc="when no model is given (enabled false): derive it at start-up from the "
                                            "autopilot's own parameters (its dialect: autopilots/*.py), or where the "
                                            "dialect cannot, take identify's conservative guess; an identify fragment "
                                            "(enabled true) overrides it")
    source: str = param("", doc="where the figures come from (free text, logged): e.g. "
                                "'identified 2025-07-30 fc-sim sim_px4.yaml', 'PX4 parameters MC_ROLL_P ...'")
    tau_s: tuple[float, ...] = param((0.15, 0.15, 0.3), lo=0.001, hi=5.0, length=3, unit="s",
                                     doc="attitude-loop time constant, roll, pitch, yaw")
    delay_s: tuple[float, ...] = param((0.03, 0.03, 0.03), lo=0.0, hi=2.0, length=3, unit="s",
                                       doc="attitude-loop delay, roll, pitch, yaw, after our command's zero-order "
                                           "hold (the design adds the hold's T/2)")
    rate_tau_s: tuple[float, ...] = param((0.0, 0.0, 0.0), lo=0.0, hi=5.0, length=3, unit="s",
                                          doc="body-rate loop time constant (rates mode; 0 = unknown)")
    thrust_tau_s: float = param(0.03, lo=0.0, hi=2.0, unit="s", doc="thrust path lag (motor time constant)")
    thrust_delay_s: float = param(0.0, lo=0.0, hi=2.0, unit="s", doc="thrust path delay")
    tilt_max_rad: float = param(0.0, lo=0.0, hi=1.5, unit="rad",
                                doc="the autopilot's own tilt limit (PX4 MPC_TILTMAX_AIR, ArduPilot ANGLE_MAX); 0 = unknown")


@dataclass(frozen=True)
class DesignConfig:
    """How the outer loop is chosen from ``inner_loop`` (control/inner_loop.py ``design_outer_loop``)."""

    rule: str = param("none", choices=("none", "separation"),
                      doc="none: the configured gains as they are; separation: bandwidth separation from the "
                          "inner-loop model (docs/controller.md#the-outer-loop-on-an-autopilot)")
    separation: float = param(1.5, lo=1.0, hi=20.0,
                              doc="N: outer-loop crossover at most 1/(N·T_eff), T_eff the lag + delay the loop sees")
    slope_separation: float = param(1.5, lo=1.0, hi=50.0,
                                    doc="N_s: sliding-surface corners (λ, √k_I) never above crossover bound/N_s")
    max_sensitivity: float = param(2.0, lo=1.1, hi=5.0,
                                   doc="M_s bound of the loop on the model (2: gain margin ≥ 2, phase margin ≥ 29°)")
    phase_margin_deg: float = param(30.0, lo=10.0, hi=85.0, unit="deg", doc="phase margin bound on the model")
    min_crossover_rad_s: float = param(0.3, lo=0.0, hi=20.0, unit="rad/s",
                                       doc="the slowest position loop (x, y and z crossover) a design may fly: "
                                           "below it the start-up refuses (exit 1, nothing armed), as below the "
                                           "margins")
    tilt_max_rad: float = param(0.5, lo=0.05, hi=1.0, unit="rad",
                                doc="upper bound of the tilt limit (≤ 0.5 rad and ≤ the autopilot's own)")
    extra_delay_s: float = param(0.0, lo=0.0, hi=2.0, unit="s",
                                 doc="delay added to the model's (e.g. a known link delay)")
    applied_for: str = param("", choices=("", "attitude", "rates", "torque"),
                             doc="set by the design itself, not by hand: the output mode the outer loop was "
                                 "designed for ('' = not designed; torque: nothing designed, predict asked)")
    predict: bool = param(False, doc="attitude mode: every designed controller flies on the state predicted over the "
                                     "inner loop's delay and the link's (control/prediction.py), and the design "
                                     "counts only prediction_error of that delay in the loop; torque mode: on the "
                                     "state predicted over the link's delay with the torques in flight (any rule)")
    prediction_error: float = param(0.25, lo=0.0, hi=1.0,
                                    doc="with predict: the fraction of the predicted delay the design still "
                                        "counts in the loop (the predictor's model error)")
    torque_prediction_error: float = param(
        0.0, lo=0.0, hi=1.0,
        doc="torque mode with predict and a rule: the fraction of the link delay the layers still count (the "
            "predictor integrates the commanded torques through the controller's own rigid body: 0; measured "
            "over fc-linkem 50 +- 20 ms on the paper plant, 0.25 widened the layers so far that the gusts "
            "pushed x 2.6 m off, total ISE 37x the undelayed flight, against 0.9x at 0)")
    link_jitter_s: float = param(0.0, lo=0.0, hi=1.0, unit="s",
                                 doc="torque mode with predict and a rule: the spread of the link's one-way delay "
                                     "(what the predictor cannot know; e.g. 0.04 for 50 +- 20 ms): the boundary "
                                     "layers are widened for it")
    predict_bias_feedforward: bool = param(False, doc="with predict: feed the predictor's learnt acceleration bias "
                                                      "forward (a disturbance observer; the improved variant's own "
                                                      "predictor always does)")
    predict_bias_tau_s: float = param(1.0, lo=0.005, hi=10.0, unit="s", doc="low-pass of the predictor's residual")
    reference_ahead: str = param("extrapolated", choices=("extrapolated", "trajectory"),
                                 doc="on the predicted state, the reference the prediction's horizon ahead: "
                                     "extrapolated from the reference's velocity and acceleration, or read from "
                                     "the trajectory itself (where the velocity steps, at a waypoint path's "
                                     "corners, the vehicle then turns when the turn is due, not a horizon late)")


@dataclass(frozen=True)
class ExcitationConfig:
    """Attitude steps superimposed on a controller's command for ``fc-companion identify``
    (control/excitation.py): per axis, ``repeats`` doublets +A for ``step_s``, −A for ``step_s``, then
    ``pause_s`` at the controller's own command; roll first, then pitch (one axis at a time)."""

    inner: str = param("mpfismc_bl", doc="the controller that holds position meanwhile (a make_controller name)")
    axes: tuple[str, ...] = param(("roll", "pitch"), choices=("roll", "pitch", "yaw"), length=(1, 3))
    amplitude_rad: float = param(0.06, lo=0.005, hi=0.2, unit="rad", doc="step size (bounded: ≤ 0.2 rad)")
    step_s: float = param(0.8, lo=0.05, hi=10.0, unit="s", doc="duration of each half of a doublet")
    pause_s: float = param(1.5, lo=0.0, hi=30.0, unit="s", doc="between doublets")
    repeats: int = param(2, lo=1, hi=20, doc="doublets per axis")
    settle_s: float = param(3.0, lo=0.0, hi=60.0, unit="s", doc="before the first step (the vehicle settles)")

    def duration_s(self) -> float:
        """From the flight's start to the end of the last pause."""
        return self.settle_s + len(self.axes) * self.repeats * (2.0 * self.step_s + self.pause_s)


@dataclass(frozen=True)
class PlusConfig:
    """The improved variant ``mpfismc_bl_plus`` (control/baselines.py; docs/paper_fidelity.md#improved-variant): the
    faithful laws (eq. 17-28) with their slopes, integral gains and boundary layers scaled from the
    faithful ones, the MPC's gains ramped over T_s, and the state predicted over an assumed round trip
    in torque mode, as chosen by tools/tune_variant.py on the tuning campaign
    configs/campaigns/tuning_variant.yaml only (never the evaluation campaigns nor the paper scenario).
    Scales: translational λ × pos_scale, k_I × pos_scale²; rotational λ (the fuzzy outputs λ_S, λ_L
    and λ_ψ) × att_scale, k_I × att_scale²; every β × beta_scale."""

    # tools/tune_variant.py's choice (tools/data/tune_variant.txt: 40 draws of the tuning campaign; paired
    # position-ISE_paper wins 98 % / 95 % / 98 % / 82 % against mpfismc_bl / ismc_bl_kmax / pid_cascade /
    # se3_geometric, median IADU(U) 691 N below each's (981-1385), no run diverged, and on both tuning
    # scenarios flown without perturbation IADU(U) below every comparator's (5.24 N vs the lowest, 5.35;
    # 10.98 vs 12.90): x and y's surfaces × 3.25, z's kept softer (× 3.25 × 0.625) with its integral
    # × 0.35 more, which takes the overshoot out of the thrust's answer to a vertical force step; the
    # defaults before it
    # (moving MPC, d-hat fed forward on the rotational channels, s(0) = 0, no prediction) won 95 / 88 / 93 / 75 %
    # with 4 runs diverged: the rotational d-hat feed-forward feeds a delayed or noisy estimate back)
    pos_scale: float = param(3.25, lo=0.1, hi=20.0)
    att_scale: float = param(4.0, lo=0.1, hi=20.0)
    beta_scale: float = param(4.0, lo=0.05, hi=20.0)
    mpc_variant: str = param("faithful", choices=("faithful", "effort", "moving"))
    mu_effort: float = param(0.0, lo=0.0, hi=1e6, doc="weight on Σk² of the MPC (effort and moving variants)")
    gain_hold: str = param("ramp", choices=("step", "ramp"), doc="how the MPC's new gains are applied")
    mu_k: float = param(0.1, lo=0.0, hi=1e6, lo_open=True, doc="the MPC's weight on Δk² (eq. 29)")
    z_slope_scale: float = param(0.625, lo=0.05, hi=10.0, doc="the z channel's λ × this and k_I × its square on top "
                                 "of pos_scale (eq. 17–18): z's surface apart from x and y's")
    z_integral_scale: float = param(0.35, lo=0.0, hi=10.0, doc="the z channel's k_I × this on top of pos_scale² (eq. 17–18): "
                                    "how hard the thrust's integral answers a vertical force step")
    integral_start: str = param("zero", choices=("zero", "surface", "surface_translational"),
                                doc="sliding.integral_start of the variant")
    dhat_feedforward: Channels = param(default_factory=lambda: Channels.of(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                                       doc="per channel, the fraction of the MPC's disturbance estimate fed forward "
                                           "(0: eq. 26-28 as the paper has them; the search found the rotational "
                                           "feed-forward diverging under a 20 ms link delay)")
    torque_link_delay_s: float = param(0.01, lo=0.0, hi=0.5, unit="s",
                                       doc="torque mode without a design (in-process flights, repro, campaigns): > 0 flies "
                                           "the variant on the state predicted over this assumed round trip with the "
                                           "torques in flight (control/prediction.py, eq. 8 integrated); 0: the state as "
                                           "measured (eq. 17-28 on the sample)")
    predict: bool = param(True, doc="attitude mode with an inner-loop model (design applied): fly on the predicted "
                                    "state with the model residual fed forward (control/prediction.py)")
    bias_tau_s: float = param(1.0, lo=0.005, hi=10.0, unit="s", doc="low-pass of the predictor's residual "
                                "(0.1 s doubled PX4 SIH's hover roll error to 0.055 rad: its velocity noise fed forward)")


# ====================================================================== the comparators (docs/comparators.md)
# Each section is one comparator's own gains; the vehicle (mass, inertia), the limits and the command
# filter are the controller's shared ones. Defaults are tools/tune_comparators.py's choice on
# configs/tuning.yaml (the PID's procedure: docs/controller.md#baselines), written in configs/paper.yaml too.
# Names of the original gains where they differ are in the docs.

# Lee, Leok, McClamroch 2010 (arXiv:1003.2005), numerical example: m = 4.34 kg,
# J = diag(0.0820, 0.0845, 0.1377) kg m², k_x = 16 m, k_v = 5.6 m, k_R = 8.81, k_Ω = 2.54 — per unit
# mass and inertia (as RotorS normalises them): these, the variant se3_geometric_lee_gains.
LEE_2010_GAINS = {"k_pos_1_s2": (16.0, 16.0, 16.0), "k_vel_1_s": (5.6, 5.6, 5.6),
                  "k_att_1_s2": (8.81 / 0.0820, 8.81 / 0.0845, 8.81 / 0.1377),
                  "k_rate_1_s": (2.54 / 0.0820, 2.54 / 0.0845, 2.54 / 0.1377)}


@dataclass(frozen=True)
class Se3Config:
    """Geometric tracking control on SE(3) (Lee, Leok, McClamroch 2010; control/se3_geometric.py).
    Gains per unit mass and inertia: k_x = m·k_pos, k_v = m·k_vel (world axes), k_R = J_i·k_att,
    k_Ω = J_i·k_rate (body axes)."""

    # tools/tune_comparators.py's choice (configs/tuning.yaml): Lee's gains with the position loop × 1.5
    # and the attitude loop × 0.75 (position ISE_paper 6.26 there, IADU(U) 14.25, IADU(τφ + τθ) 5.63)
    k_pos_1_s2: tuple[float, ...] = param((36.0, 36.0, 36.0), lo=0.0, hi=1e4, length=3, unit="1/s²",
                                          doc="k_x/m: acceleration per position error, x, y, z")
    k_vel_1_s: tuple[float, ...] = param((8.4, 8.4, 8.4), lo=0.0, hi=1e3, length=3, unit="1/s",
                                         doc="k_v/m: acceleration per velocity error, x, y, z")
    k_att_1_s2: tuple[float, ...] = param((60.4345, 58.6464, 35.9886), lo=0.0, hi=1e5, length=3, unit="1/s²",
                                          doc="k_R/J: angular acceleration per attitude error e_R, body axes")
    k_rate_1_s: tuple[float, ...] = param((23.2317, 22.5444, 13.8344), lo=0.0, hi=1e4, length=3, unit="1/s",
                                          doc="k_Ω/J: angular acceleration per rate error e_Ω, body axes")
    desired_rate_filter_rad_s: float = param(
        30.0, lo=0.0, hi=1e3, unit="rad/s",
        doc="Ω_d and Ω̇_d from R_d: its finite difference over each sample interval through a second-order filter "
            "of this frequency (ζ 1); 0: Ω_d = the yaw-rate reference only and Ω̇_d = 0 (RotorS' practice)")
    gyroscopic: bool = param(True, doc="the Ω × JΩ term of Lee's moment (eq. 16)")


@dataclass(frozen=True)
class IndiConfig:
    """Incremental nonlinear dynamic inversion (Smeur, Chu, de Croon 2016, attitude; the cascaded
    position loop of Smeur, de Croon, Chu 2018; control/indi.py)."""

    outer: str = param("indi", choices=("indi", "pd"),
                       doc="indi: the thrust vector incremented from the filtered measured acceleration (cascaded "
                           "INDI, 2018); pd: thrust vector = m·(acceleration reference + g) (no increment)")
    # tools/tune_comparators.py's choice (configs/tuning.yaml): the Crazyflie's INDI position gains × 2,
    # the attitude loop × 1.5, the filter at 3.5 rad/s (position ISE_paper 0.43 there, IADU(U) 14.41,
    # IADU(τφ + τθ) 5.70)
    k_pos_1_s: tuple[float, ...] = param((2.0, 2.0, 2.0), lo=0.0, hi=1e3, length=3, unit="1/s",
                                         doc="velocity reference per position error, x, y, z")
    k_vel_1_s: tuple[float, ...] = param((10.0, 10.0, 10.0), lo=0.0, hi=1e3, length=3, unit="1/s",
                                         doc="acceleration reference per velocity error, x, y, z")
    k_att_1_s: tuple[float, ...] = param((12.0, 12.0, 6.0), lo=0.0, hi=1e3, length=3, unit="1/s",
                                         doc="rate reference per attitude error (roll, pitch, yaw)")
    k_rate_1_s: tuple[float, ...] = param((37.5, 37.5, 15.0), lo=0.0, hi=1e4, length=3, unit="1/s",
                                          doc="angular-acceleration reference ν per rate error (roll, pitch, yaw)")
    filter_omega_rad_s: float = param(3.5, lo=0.5, hi=1e4, unit="rad/s",
                                      doc="second-order low-pass of the measured accelerations and, identically (the "
                                          "synchronisation of Smeur et al.), of the actuators' modelled effect")
    filter_zeta: float = param(0.7071, lo=0.3, hi=3.0, doc="its damping (0.7071: Butterworth)")
    actuator_tau_s: float = param(0.0, lo=0.0, hi=1.0, unit="s",
                                  doc="first-order model of the actuators (torque and thrust follow the command with "
                                      "this lag): 0 on the paper plant (eq. 8 takes τ as is), the motor time constant "
                                      "on the rigid body (0.03 s)")
    axes: str = param("body", choices=("body", "euler"),
                      doc="body: angular accelerations of the body rates, effectiveness J⁻¹ (the rigid body, "
                          "Smeur et al.); euler: of the Euler rates (eq. 8: φ̈ = τ_φ/J_x, the paper plant)")
    adaptive: bool = param(False, doc="adapt the control effectiveness online by LMS (Smeur et al.'s adaptive INDI)")
    adapt_rate: float = param(0.01, lo=0.0, hi=1.0, doc="normalised LMS step μ on the effectiveness (with adaptive)")


@dataclass(frozen=True)
class BacksteppingConfig:
    """Integral backstepping (Bouabdallah and Siegwart 2007) on the paper's model (eq. 8, 10),
    per channel: e₁ = q_d − q, χ = ∫e₁, e₂ = ė₁ + c₁e₁ + λχ,
    u = q̈_d + (1 − c₁² + λ)e₁ + (c₁ + c₂)e₂ − c₁λχ (control/backstepping.py)."""

    # tools/tune_comparators.py's choice (configs/tuning.yaml): the starting point's translational loop
    # × 1.5, its rotational as it was (position ISE_paper 4.28 there, IADU(U) 12.81, IADU(τφ + τθ) 4.42)
    c1: Channels = param(default_factory=lambda: Channels.of(2.25, 2.25, 3.0, 8.0, 8.0, 4.0),
                         doc="c₁ per channel (1/s)")
    c2: Channels = param(default_factory=lambda: Channels.of(4.5, 4.5, 6.0, 16.0, 16.0, 8.0),
                         doc="c₂ per channel (1/s)")
    lam: Channels = param(default_factory=lambda: Channels.of(1.125, 1.125, 2.25, 4.0, 4.0, 1.0),
                          doc="λ, the integral gain per channel (1/s²)")
    integral_limit: Channels = param(default_factory=lambda: Channels.of(2.0, 2.0, 2.0, 1.0, 1.0, 2.0),
                                     doc="clamp on |χ| (m·s or rad·s), anti-windup backstop")


@dataclass(frozen=True)
class MpcHinfConfig:
    """The integral predictive / nonlinear H∞ structure (Raffo, Ortega, Rubio 2010, reconstructed:
    docs/comparators.md): a linear MPC with integral action on the translational error model, the
    paper's thrust inversion, and a state-feedback H∞ law with integral action on eq. 8
    (control/mpc_hinf.py)."""

    sample_time_s: float = param(0.01, lo=0.001, hi=1.0, unit="s",
                                 doc="MPC sample time (its move held over it; never shorter than the control period): "
                                     "at 0.05 s the staircase of held moves cost 6x the torque effort (its steps in "
                                     "φ_d through the command filter's feed-forward)")
    horizon: int = param(20, lo=1, hi=500, doc="prediction horizon N (every move free; the terminal cost of the DARE "
                                               "makes the unconstrained first move the infinite-horizon LQR's)")
    # tools/tune_comparators.py's choice (configs/tuning.yaml): the starting point's translational loop
    # × 1.5, its rotational × 0.75 (position ISE_paper 1.32 there, IADU(U) 13.03, IADU(τφ + τθ) 4.93)
    q_int: tuple[float, ...] = param((11.390625, 11.390625, 11.390625), lo=0.0, hi=1e9, length=3,
                                     doc="weight on (∫e)², x, y, z")
    q_pos: tuple[float, ...] = param((50.625, 50.625, 50.625), lo=0.0, hi=1e9, length=3, doc="weight on e², x, y, z")
    q_vel: tuple[float, ...] = param((2.25, 2.25, 2.25), lo=0.0, hi=1e9, length=3, doc="weight on ė², x, y, z")
    r_acc: tuple[float, ...] = param((0.1, 0.1, 0.1), lo=1e-9, hi=1e9, length=3,
                                     doc="weight on the error-model input v² (m/s²)², x, y, z")
    w_int: tuple[float, ...] = param((4.21875, 4.21875, 4.21875), lo=0.0, hi=1e9, length=3,
                                     doc="H∞: weight ω₃ of ∫e in z, roll, pitch, yaw")
    w_pos: tuple[float, ...] = param((5.625, 5.625, 5.625), lo=0.0, hi=1e9, length=3, doc="H∞: weight ω₂ of e in z")
    w_vel: tuple[float, ...] = param((0.75, 0.75, 0.75), lo=0.0, hi=1e9, length=3, doc="H∞: weight ω₁ of ė in z")
    w_u: tuple[float, ...] = param((0.1, 0.1, 0.1), lo=1e-9, hi=1e9, length=3,
                                   doc="H∞: weight ω_u of the input u (rad/s²) in z")
    gamma: tuple[float, ...] = param((1.0, 1.0, 1.0), lo=1e-9, hi=1e9, length=3,
                                     doc="H∞: the attenuation γ, the L2 gain bound from the input disturbance to z "
                                         "(> ω_u: the game's Riccati equation has its stabilising solution then)")
    integral_limit: Channels = param(default_factory=lambda: Channels.of(2.0, 2.0, 2.0, 1.0, 1.0, 2.0),
                                     doc="clamp on |∫e| (m·s or rad·s), anti-windup backstop")

    def __post_init__(self) -> None:
        for i, axis in enumerate(("roll", "pitch", "yaw")):
            if not self.gamma[i] > self.w_u[i]:
                raise ValueError(f"gamma of {axis} ({self.gamma[i]:g}) must exceed w_u ({self.w_u[i]:g}): "
                                 "otherwise no H∞ state feedback reaches that attenuation")


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the MPFISMC-BL controller needs; the vehicle model is the controller's own."""

    kind: str = param("mpfismc_bl", choices=("mpfismc_bl", "ismc_bl", "pid", "mpfismc_bl_plus", "excitation",
                                             "se3_geometric", "indi", "backstepping", "mpc_hinf"),
                      doc="controller law (mpfismc_bl_plus: the improved variant; excitation: identify's steps on "
                          "excitation.inner; se3_geometric, indi, backstepping, mpc_hinf: the comparators, "
                          "docs/comparators.md — indi flies torque mode only)")
    mass_kg: float = param(0.74, lo=0.01, hi=100.0, unit="kg")
    gravity_m_s2: float = param(9.81, lo=1.0, hi=30.0, unit="m/s²")
    inertia_kg_m2: tuple[float, ...] = param((0.004, 0.004, 0.0084), lo=1e-6, hi=100.0, length=3,
                                             unit="kg·m²", doc="Jx, Jy, Jz")
    rate_loop_bandwidth_rad_s: tuple[float, ...] = param(
        (25.0, 25.0, 10.0), lo=1.0, hi=1000.0, length=3, unit="rad/s",
        doc="bandwidth ω_r of the autopilot's roll, pitch, yaw rate loops, for the rate-level command "
            "ω + u/ω_r (the daemon reads it from the bundled sim's SIM_RATE_BW_*)")
    sliding: SlidingConfig = param(default_factory=SlidingConfig)
    limits: LimitsConfig = param(default_factory=LimitsConfig)
    command_filter: CommandFilterConfig = param(default_factory=CommandFilterConfig)
    mpc: MpcConfig = param(default_factory=MpcConfig)
    fuzzy: FuzzyConfig = param(default_factory=FuzzyConfig)
    pid: "PidConfig" = param(default_factory=lambda: PidConfig())
    inner_loop: InnerLoopConfig = param(default_factory=InnerLoopConfig)
    design: DesignConfig = param(default_factory=DesignConfig)
    excitation: ExcitationConfig = param(default_factory=ExcitationConfig)
    plus: PlusConfig = param(default_factory=PlusConfig)
    se3: Se3Config = param(default_factory=Se3Config)
    indi: IndiConfig = param(default_factory=IndiConfig)
    backstepping: BacksteppingConfig = param(default_factory=BacksteppingConfig)
    mpc_hinf: MpcHinfConfig = param(default_factory=MpcHinfConfig)


@dataclass(frozen=True)
class PidConfig:
    """PX4-style cascade (mc_pos_control + mc_att_control + mc_rate_control structure).

    Defaults: PX4's position and velocity gains (MPC_XY_P 0.95, MPC_XY_VEL_P/I/D_ACC 1.8/0.4/0.2,
    MPC_Z_P 1, MPC_Z_VEL_P/I_ACC 4/2; SI, m/s² per m/s) and attitude P (MC_ROLL_P, MC_PITCH_P 6.5,
    MC_YAW_P 2.8). PX4's rate gains are normalised to its actuator range, so the rate loop is set in
    SI (rad/s² per rad/s) for this airframe: P 20 (≈ 20 rad/s, well inside the 100 Hz hold and the
    30 ms motor lag), I = P (PX4's roll I/P ratio is 1.3). tools/tune_pid.py scales these for the
    ``pid_cascade`` baseline (docs/controller.md#baselines)."""

    pos_p: tuple[float, ...] = param((0.95, 0.95, 1.0), lo=0.0, hi=100.0, length=3, unit="1/s")
    vel_p: tuple[float, ...] = param((1.8, 1.8, 4.0), lo=0.0, hi=100.0, length=3, unit="1/s")
    vel_i: tuple[float, ...] = param((0.4, 0.4, 2.0), lo=0.0, hi=100.0, length=3, unit="1/s²")
    vel_d: tuple[float, ...] = param((0.2, 0.2, 0.0), lo=0.0, hi=100.0, length=3, unit="-")
    vel_i_limit: float = param(2.0, lo=0.0, hi=100.0, unit="m/s²")
    vel_max_m_s: tuple[float, ...] = param((12.0, 12.0, 3.0), lo=0.1, hi=100.0, length=3, unit="m/s")
    att_p: tuple[float, ...] = param((6.5, 6.5, 2.8), lo=0.0, hi=100.0, length=3, unit="1/s")
    rate_p: tuple[float, ...] = param((20.0, 20.0, 10.0), lo=0.0, hi=1000.0, length=3, unit="1/s")
    rate_i: tuple[float, ...] = param((20.0, 20.0, 5.0), lo=0.0, hi=1000.0, length=3, unit="1/s²")
    rate_d: tuple[float, ...] = param((0.0, 0.0, 0.0), lo=0.0, hi=10.0, length=3, unit="-")
    rate_i_limit: float = param(50.0, lo=0.0, hi=1e4, unit="rad/s²")


# ====================================================================== the daemon (fc-companion run)
@dataclass(frozen=True)
class LinkConfig:
    """MAVLink link to the autopilot."""

    connect: str = param("udpin:127.0.0.1:14540",
                         doc="pymavlink-style URL: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
                             "tcpin:HOST:PORT, or a serial device DEVICE[,BAUD]")
    source_system: int = param(1, lo=1, hi=255, doc="our sysid (PX4/MAVSDK companions share the vehicle's)")
    source_component: int = param(191, lo=1, hi=255, doc="our compid: 191 = MAV_COMP_ID_ONBOARD_COMPUTER")
    target_system: int = param(0, lo=0, hi=255, doc="autopilot sysid; 0 = learn it from its heartbeat")
    target_component: int = param(1, lo=0, hi=255, doc="autopilot compid (1 = MAV_COMP_ID_AUTOPILOT1)")
    signing_key_file: str = param("", doc="file holding the 32-byte MAVLink 2 signing key; empty = no signing")
    heartbeat_timeout_s: float = param(3.0, lo=0.5, hi=60.0, unit="s", doc="autopilot heartbeat lost after")
    connect_timeout_s: float = param(30.0, lo=0.5, hi=3600.0, unit="s", doc="give up waiting for the autopilot")
    command_timeout_s: float = param(0.5, lo=0.05, hi=10.0, unit="s", doc="COMMAND_LONG retry period (MAVSDK: 0.5)")
    command_retries: int = param(3, lo=0, hi=20, doc="retries of an unacknowledged command")
    state_source: str = param("auto", choices=("auto", "odometry", "attitude_position"),
                              doc="ODOMETRY, or ATTITUDE_QUATERNION + LOCAL_POSITION_NED; auto: ODOMETRY if seen")
    position_extrapolation_s: float = param(
        0.5, lo=0.0, hi=2.0, unit="s",
        doc="attitude_position: a LOCAL_POSITION_NED more than 50 ms after the one before, or behind the "
            "attitude by more (a router's 4 Hz), is carried forward to each attitude's stamp (its "
            "velocity, the commanded thrust's acceleration) up to this lag, so the state keeps the attitude's rate; "
            "its staleness still counts from the position's arrival (0: off, the state waits for both; "
            "never in lockstep)")
    reboot_backstep_s: float = param(1.0, lo=0.01, hi=3600.0, unit="s",
                                     doc="autopilot time going back by more than this is a reboot")
    timesync_interval_s: float = param(1.0, lo=0.0, hi=60.0, unit="s",
                                       doc="TIMESYNC requests (link round trip) every this much autopilot time (0: off)")
    disable_unused_streams: bool = param(True, doc="ask the autopilot to stop streams the daemon does not read "
                                                  "(SET_MESSAGE_INTERVAL -1; PX4's onboard link sends ~30 kinds)")
    stream_budget_fraction: float = param(0.5, lo=0.05, hi=1.0,
                                          doc="serial links: fraction of the baud rate the state stream may use "
                                              "(the control rate is capped to fit)")
    stream_rate_min_fraction: float = param(
        0.4, lo=0.0, hi=1.0,
        doc="each state message (ODOMETRY, or ATTITUDE_QUATERNION and LOCAL_POSITION_NED apart) must bring new samples "
            "at this fraction of the control rate or more, on the autopilot's clock; below it the daemon warns and "
            "asks again. The controller ticks on each new state: the outer-loop design is made for the delivered "
            "rate when it is below the control rate (its hold's T/2, its crossover bound 2 pi / 10 T), and below "
            "0.4 of 50-100 Hz that bound (3-5 rad/s) reaches the crossover the design chose; a router's 4 Hz is "
            "far below, a lossy reordering link (fc-linkem 10 % loss, 50 +- 20 ms: 55-74 % of the samples new) "
            "stays above. 0: not checked")
    stream_rate_window_s: float = param(0.5, lo=0.1, hi=30.0, unit="s",
                                        doc="the delivered rate is measured over this much of the autopilot's clock")
    stream_rate_timeout_s: float = param(
        5.0, lo=0.5, hi=600.0, unit="s",
        doc="a state message still below the rate after being asked again for this long: refuse to start "
            "before arming (exit 1, nothing armed), hand control back in flight (failsafe.action)")


@dataclass(frozen=True)
class LoopConfig:
    rate_hz: float = param(100.0, lo=1.0, hi=1000.0, unit="Hz", doc="control rate (of the autopilot's clock)")
    lockstep: bool = param(False, doc="tick on each new state and echo its stamp (bundled sim --lockstep)")
    phase_lock: bool = param(True, doc="real time: tick when a new state arrives (its age at send is then our "
                                       "processing time), at the fixed rate only when none comes")
    fallback_periods: float = param(1.5, lo=1.0, hi=10.0,
                                    doc="phase lock: a tick without a new state after this many periods")
    compensate_latency: bool = param(False, doc="predict the state forward to when the setpoint takes effect "
                                                "(link delay from TIMESYNC + the state's age + the inner "
                                                "loop's delay; needs controller.inner_loop)")
    clock: str = param("autopilot", choices=("autopilot", "wall"),
                       doc="real time: periods, timeouts and trajectory time on the autopilot's clock (its "
                           "time_boot_ms; SITL speed-ups) or on the wall clock")
    overrun_log_every: int = param(100, lo=1, hi=1_000_000, doc="log one overrun line per this many overruns")
    calibrate_timer_s: float = param(1.0, lo=0.0, hi=60.0, unit="s",
                                     doc="bare timer loop run before the flight, for the lateness comparison")


@dataclass(frozen=True)
class OutputConfig:
    mode: str = param("attitude", choices=("attitude", "rates", "torque", "position"),
                      doc="attitude: quaternion + thrust; rates: body rates + thrust; torque: actuator controls; "
                          "position: the reference as position + velocity targets (the autopilot's own "
                          "position controller flies it)")
    hover_thrust: float = param(0.5, lo=0.05, hi=0.95, doc="normalised thrust that holds m·g (used unless read)")
    hover_thrust_param: str = param("MPC_THR_HOVER", doc="parameter to read the hover thrust from; empty: config")
    torque_max_nm: tuple[float, ...] = param((0.5, 0.5, 0.08), lo=1e-4, hi=100.0, length=3, unit="N·m",
                                             doc="torque at ±1 of the actuator-control group (torque mode)")
    torque_max_params: tuple[str, ...] = param(("SIM_TQ_MAX_R", "SIM_TQ_MAX_P", "SIM_TQ_MAX_Y"), length=3,
                                               doc="parameters holding torque_max_nm on the bundled sim")
    rate_bandwidth_params: tuple[str, ...] = param(
        ("SIM_RATE_BW_R", "SIM_RATE_BW_P", "SIM_RATE_BW_Y"), length=(0, 3),
        doc="rates mode: parameters giving the rate-loop bandwidth in rad/s (the bundled sim's; a PX4 "
            "has none: its MC_*RATE_P are normalised gains, not bandwidths)")


@dataclass(frozen=True)
class MissionConfig:
    on_ground: str = param("takeoff", choices=("takeoff", "abort"),
                           doc="landed at start: arm and take off, or refuse")
    on_airborne: str = param("engage", choices=("engage", "resume", "refuse"),
                             doc="armed and airborne at start (a restart in flight): engage (fly the trajectory "
                                 "from t = 0), resume (continue it from where the last daemon was), or refuse "
                                 "(command nothing, exit 3); engage/resume only in a mode the last daemon left the "
                                 "vehicle in, or the autopilot's own failsafe: any other is a pilot's choice")
    state_file: str = param("", doc="where the daemon keeps what it last did to the vehicle (exit reason, the mode "
                                    "it left it in, the trajectory time): empty = <XDG_STATE_HOME or "
                                    "~/.local/state>/fc-companion/vehicle-<sysid>.json; 'none' = no state file")
    takeoff_by: str = param("autopilot", choices=("autopilot", "controller"),
                            doc="autopilot takeoff (PX4/ArduPilot NAV_TAKEOFF), or climb flown by our controller")
    takeoff_alt_m: float = param(1.0, lo=0.2, hi=500.0, unit="m", doc="takeoff height above home")
    takeoff_timeout_s: float = param(30.0, lo=1.0, hi=600.0, unit="s")
    takeoff_speed_m_s: float = param(1.5, lo=0.1, hi=10.0, unit="m/s",
                                     doc="peak climb speed of a take-off flown by the controller (PX4 MPC_TKO_SPEED)")
    takeoff_accel_m_s2: float = param(1.0, lo=0.1, hi=20.0, unit="m/s²", doc="peak climb acceleration")
    climb_delay_s: float = param(0.0, lo=0.0, hi=30.0, unit="s",
                                 doc="after arming, idle thrust this long before the climb (ArduPilot spool-up)")
    idle_thrust: float = param(0.05, lo=0.0, hi=0.5, doc="normalised thrust while waiting on the ground")
    start_from: str = param("auto", choices=("auto", "engaged", "reference"),
                            doc="engaged: a smooth transit from where the vehicle engaged to the trajectory's "
                                "start; reference: the trajectory from t = 0 as it is (the paper's experiment, "
                                "whose initial offset is the point); auto: reference for 'paper', else engaged")
    transit_speed_m_s: float = param(1.0, lo=0.1, hi=20.0, unit="m/s", doc="peak speed of the transit")
    transit_accel_m_s2: float = param(1.0, lo=0.1, hi=20.0, unit="m/s²", doc="peak acceleration of the transit")
    pre_stream_s: float = param(0.5, lo=0.05, hi=10.0, unit="s", doc="setpoints streamed before asking for offboard")
    engage_timeout_s: float = param(3.0, lo=0.5, hi=60.0, unit="s", doc="wait for the mode to show (MAVSDK: 3 s)")
    startup_timeout_s: float = param(180.0, lo=0.0, hi=86400.0, unit="s",
                                     doc="give up waiting for a ready autopilot (state, parameters, health, "
                                         "pre-arm) after this much autopilot time; 0 = wait for ever")
    param_timeout_s: float = param(3.0, lo=0.1, hi=600.0, unit="s",
                                   doc="optional parameters not received by then (our clock: a wait for the link): "
                                       "configured values stand")
    arm_retry_s: float = param(2.0, lo=0.1, hi=60.0, unit="s", doc="retry an arming refused for a pre-arm reason")
    ready_hold_s: float = param(1.0, lo=0.0, hi=60.0, unit="s",
                                doc="the autopilot must look ready this long without a break before the daemon acts")
    takeoff_attempts: int = param(3, lo=1, hi=20,
                                  doc="start-up again when the autopilot disarms during its take-off (e.g. a "
                                      "failsafe of its own), at most this many times")
    report_every_s: float = param(5.0, lo=0.5, hi=600.0, unit="s", doc="say what start-up still waits for")
    on_complete: str = param("land", choices=("land", "hold"), doc="after the trajectory")
    land_timeout_s: float = param(60.0, lo=1.0, hi=3600.0, unit="s", doc="wait for touchdown and disarm")


@dataclass(frozen=True)
class FailsafeConfig:
    stale_state_s: float = param(0.2, lo=0.01, hi=10.0, unit="s", doc="state older than this is stale")
    stale_grace_s: float = param(0.5, lo=0.0, hi=10.0, unit="s", doc="level-hover command before asking the autopilot")
    action: str = param("hold", choices=("hold", "land"), doc="what the daemon asks for on its own failsafes")
    after_link_loss: str = param("hold", choices=("hold", "land", "resume"),
                                 doc="when the autopilot left offboard after a link loss: leave it, ask LAND, "
                                     "or re-engage through the lifecycle")
    link_loss_memory_s: float = param(5.0, lo=0.1, hi=600.0, unit="s",
                                      doc="a mode change this soon after link trouble is the autopilot's failsafe")
    link_trouble_min_s: float = param(1.0, lo=0.0, hi=60.0, unit="s",
                                      doc="a stale-state episode shorter than this (that recovered within the grace) "
                                          "is not link trouble: shorter than the autopilots' offboard-loss timeouts "
                                          "(PX4 COM_OF_LOSS_T 1 s by default, ArduPilot GUID_TIMEOUT 3 s, FS_GCS_TIMEOUT 5 s)")
    on_signal: str = param("hold", choices=("hold", "land"), doc="SIGINT/SIGTERM: ask for HOLD or LAND")
    max_consecutive_errors: int = param(20, lo=1, hi=100000, doc="controller errors in a row before a failsafe")
    estimator_grace_s: float = param(0.5, lo=0.0, hi=60.0, unit="s",
                                     doc="in flight, an estimate reported bad this long hands control back")
    position_jump_m: float = param(1.0, lo=0.05, hi=1e4, unit="m",
                                   doc="a position step this much beyond what the velocity explains is an "
                                       "estimator reset: integrators and the reference are re-anchored")


@dataclass(frozen=True)
class VehicleParam:
    """An autopilot parameter the daemon sets at start and puts back when it ends."""

    name: str = param(doc="parameter name, e.g. FS_GCS_ENABLE")
    value: float = param(lo=-1e9, hi=1e9, doc="value to set")
    alt_names: tuple[str, ...] = param((), doc="older names of the same parameter (the first the autopilot has "
                                              "is set), e.g. SYSID_MYGCS for MAV_GCS_SYSID")


@dataclass(frozen=True)
class ProfileConfig:
    """Autopilot dialect: mode numbers and handshake."""

    autopilot: str = param(DEFAULT_DIALECT, choices=tuple(DIALECTS), doc="the autopilot's dialect (fc_companion/autopilots/): "
                           "mode encoding and handshake")
    offboard_main_mode: int = param(6, lo=0, hi=255, doc="PX4 main mode OFFBOARD")
    guided_mode: int = param(20, lo=0, hi=255, doc="ArduPilot Copter GUIDED_NOGPS")
    hold_mode: int = param(2, lo=0, hi=255, doc="ArduPilot mode asked for HOLD (ALT_HOLD = 2)")
    land_mode: int = param(9, lo=0, hi=255, doc="ArduPilot LAND")
    allow_thrust_option: bool = param(True, doc="ArduPilot: set GUID_OPTIONS bit 3 (thrust as thrust) if unset")
    allowed_outputs: tuple[str, ...] = param(("attitude", "rates", "torque", "position"),
                                             choices=("attitude", "rates", "torque", "position"),
                                             doc="output modes this autopilot accepts")
    position_mode: int = param(4, lo=0, hi=255, doc="ArduPilot mode for position targets (GUIDED = 4)")
    set_params: tuple[VehicleParam, ...] = param((), doc="parameters set at start (read back, put back at the end)")


def output_refusal(cfg: "CompanionConfig") -> str | None:
    """Why the configured controller cannot fly the configured output mode (None: it can). Checked on
    the final configuration (after --mode and --set: fc_companion/cli.py), not on each step there."""
    if cfg.controller.kind == "indi" and cfg.output.mode != "torque":
        return (f"controller.kind indi flies torque mode only (output.mode {cfg.output.mode!r}): its increment needs "
                "the actuators' torque, which an autopilot's attitude or rate loop hides")
    return None


@dataclass(frozen=True)
class CompanionConfig:
    """``fc-companion run`` (configs/companion.yaml, px4.yaml, ardupilot.yaml)."""

    profile_name: str = param("sim", choices=("sim", *DIALECTS), doc="label of the profile")
    link: LinkConfig = param(default_factory=LinkConfig)
    loop: LoopConfig = param(default_factory=LoopConfig)
    output: OutputConfig = param(default_factory=OutputConfig)
    profile: ProfileConfig = param(default_factory=ProfileConfig)
    mission: MissionConfig = param(default_factory=MissionConfig)
    failsafe: FailsafeConfig = param(default_factory=FailsafeConfig)
    trajectory: TrajectoryConfig = param(default_factory=TrajectoryConfig)
    controller: ControllerConfig = param(default_factory=ControllerConfig)
    envelope: EnvelopeConfig = param(default_factory=EnvelopeConfig)
    log_dir: str = param("", doc="flight CSV and tlog go here; empty = no records")

    def __post_init__(self) -> None:
        for p in self.profile.set_params:
            if {p.name, *p.alt_names} & {"MAV_GCS_SYSID", "SYSID_MYGCS"} and int(p.value) != self.link.source_system:
                raise ValueError(f"profile.set_params {p.name} = {p.value:g} must equal link.source_system "
                                 f"({self.link.source_system}): the GCS failsafe must count our heartbeats")
        if self.output.mode not in self.profile.allowed_outputs:
            raise ValueError(f"output.mode {self.output.mode!r} is not accepted by this autopilot profile "
                             f"(allowed: {', '.join(self.profile.allowed_outputs)})")

