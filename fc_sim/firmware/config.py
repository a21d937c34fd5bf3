"""The firmware's configuration (the YAML ``firmware:`` section: the defaults of its PX4-named
parameters, ``fc_sim.firmware.params``) and the simulated vehicle's boot and scenario (``start:``,
``scenario:``). Frozen dataclasses validated by ``fc_common.schema``; paper frame (x north, y west,
z up; body FLU), SI units; the gains' units are those of the package docstring."""
from __future__ import annotations

from dataclasses import dataclass

from fc_common.schema import param
from fc_sim.firmware.commander import START_MODES
from fc_sim.firmware.params import GF_HOLD, OBL_HOLD

__all__ = ["FirmwareConfig", "AttitudeGains", "RateGains", "PositionGains", "OffboardConfig", "TakeoffConfig",
           "LandConfig", "CrashConfig", "StartConfig", "EngageStateConfig", "ScenarioConfig"]


@dataclass(frozen=True)
class AttitudeGains:
    p_1_s: tuple[float, ...] = param((6.5, 6.5, 2.8), length=3, lo=0.0, hi=100.0, unit="1/s",
                                     doc="MC_ROLL_P, MC_PITCH_P, MC_YAW_P (PX4 defaults)")
    rate_max_rad_s: tuple[float, ...] = param((3.84, 3.84, 3.49), length=3, lo=0.01, hi=50.0, unit="rad/s",
                                              doc="rate setpoint limits (PX4 MC_ROLLRATE_MAX 220°/s, yaw 200°/s)")


@dataclass(frozen=True)
class RateGains:
    """Body-rate PID in angular-acceleration units (``fc_sim.firmware`` docstring):
    α = P e + I ∫e − D ω̇_filt."""

    p_1_s: tuple[float, ...] = param((25.0, 25.0, 10.0), length=3, lo=0.0, hi=1000.0, unit="1/s",
                                     doc="MC_ROLLRATE_P, MC_PITCHRATE_P, MC_YAWRATE_P")
    i_1_s2: tuple[float, ...] = param((40.0, 40.0, 20.0), length=3, lo=0.0, hi=10000.0, unit="1/s²",
                                      doc="MC_ROLLRATE_I, MC_PITCHRATE_I, MC_YAWRATE_I")
    d: tuple[float, ...] = param((0.3, 0.3, 0.0), length=3, lo=0.0, hi=10.0, unit="1",
                                 doc="MC_ROLLRATE_D, MC_PITCHRATE_D, MC_YAWRATE_D (on the measured rate)")
    integrator_limit_rad_s2: tuple[float, ...] = param((30.0, 30.0, 15.0), length=3, lo=0.0, hi=1e4,
                                                      unit="rad/s²", doc="|I term| limit (anti-windup)")
    d_cutoff_hz: float = param(30.0, lo=1.0, hi=1000.0, unit="Hz", doc="low-pass of the D term (MC_DTERM_CUTOFF)")


@dataclass(frozen=True)
class PositionGains:
    """HOLD/TAKEOFF/LAND/RTL position controller (PX4 mc_pos_control names and defaults)."""

    xy_p_1_s: float = param(0.95, lo=0.0, hi=20.0, unit="1/s", doc="MPC_XY_P")
    z_p_1_s: float = param(1.0, lo=0.0, hi=20.0, unit="1/s", doc="MPC_Z_P")
    xy_vel_p_1_s: float = param(1.8, lo=0.0, hi=50.0, unit="1/s", doc="MPC_XY_VEL_P_ACC")
    xy_vel_i_1_s2: float = param(0.4, lo=0.0, hi=50.0, unit="1/s²", doc="MPC_XY_VEL_I_ACC")
    xy_vel_d: float = param(0.2, lo=0.0, hi=10.0, doc="MPC_XY_VEL_D_ACC")
    z_vel_p_1_s: float = param(4.0, lo=0.0, hi=50.0, unit="1/s", doc="MPC_Z_VEL_P_ACC")
    z_vel_i_1_s2: float = param(2.0, lo=0.0, hi=50.0, unit="1/s²", doc="MPC_Z_VEL_I_ACC")
    z_vel_d: float = param(0.0, lo=0.0, hi=10.0, doc="MPC_Z_VEL_D_ACC")
    vel_integrator_limit_m_s2: float = param(3.0, lo=0.0, hi=50.0, unit="m/s²", doc="|velocity I term| limit")
    xy_vel_max_m_s: float = param(5.0, lo=0.1, hi=50.0, unit="m/s", doc="MPC_XY_VEL_MAX")
    z_vel_max_up_m_s: float = param(3.0, lo=0.1, hi=20.0, unit="m/s", doc="MPC_Z_VEL_MAX_UP")
    z_vel_max_down_m_s: float = param(1.5, lo=0.1, hi=20.0, unit="m/s", doc="MPC_Z_VEL_MAX_DN")
    tilt_max_rad: float = param(0.785, lo=0.05, hi=1.5, unit="rad", doc="MPC_TILTMAX_AIR (45°)")
    thrust_min: float = param(0.12, lo=0.0, hi=1.0, doc="MPC_THR_MIN, normalised")


@dataclass(frozen=True)
class OffboardConfig:
    loss_timeout_s: float = param(1.0, lo=0.01, hi=60.0, unit="s", doc="COM_OF_LOSS_T")
    loss_action: int = param(OBL_HOLD, lo=0, hi=7,
                             doc="COM_OBL_RC_ACT (PX4 enum): 0 Position, 1 Altitude, 2 Manual (no RC here: "
                                 "these three fall back to Hold), 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm")


@dataclass(frozen=True)
class TakeoffConfig:
    altitude_m: float = param(2.5, lo=0.5, hi=500.0, unit="m", doc="MIS_TAKEOFF_ALT, above home")
    speed_m_s: float = param(1.5, lo=0.1, hi=10.0, unit="m/s", doc="MPC_TKO_SPEED")
    acceptance_m: float = param(0.15, lo=0.01, hi=5.0, unit="m", doc="takeoff complete within this of the target")


@dataclass(frozen=True)
class LandConfig:
    speed_m_s: float = param(0.7, lo=0.1, hi=5.0, unit="m/s", doc="MPC_LAND_SPEED")
    detect_time_s: float = param(0.3, lo=0.0, hi=10.0, unit="s", doc="ground contact this long → landed")
    disarm_after_s: float = param(2.0, lo=-1.0, hi=60.0, unit="s",
                                  doc="COM_DISARM_LAND: auto-disarm this long after landing (≤ 0: never)")
    preflight_disarm_s: float = param(10.0, lo=-1.0, hi=600.0, unit="s",
                                      doc="COM_DISARM_PRFLT: disarm if armed this long on the ground "
                                          "without taking off (≤ 0: never)")
    rtl_altitude_m: float = param(5.0, lo=0.5, hi=500.0, unit="m", doc="RTL_RETURN_ALT above home")
    rtl_acceptance_m: float = param(0.3, lo=0.05, hi=10.0, unit="m", doc="RTL: over home within this")


@dataclass(frozen=True)
class CrashConfig:
    impact_speed_m_s: float = param(3.0, lo=0.1, hi=100.0, unit="m/s",
                                    doc="a touchdown faster than this is a crash (motors stop)")
    tilt_max_rad: float = param(1.22, lo=0.1, hi=3.2, unit="rad",
                                doc="tilt beyond this for tilt_time_s is a crash (PX4 failure detector: FD_FAIL_R/P)")
    tilt_time_s: float = param(0.3, lo=0.0, hi=10.0, unit="s", doc="FD_FAIL_R_TTRI")


@dataclass(frozen=True)
class GeofenceConfig:
    """PX4's failsafe geofence: a cylinder about home (navigator's Geofence, GF_*)."""
    action: int = param(GF_HOLD, lo=0, hi=5,
                        doc="GF_ACTION (PX4 enum): 0 none, 1 warning, 2 Hold, 3 Return, 4 terminate, 5 Land "
                            "(PX4's default 2, as its parameter dump records)")
    max_horizontal_m: float = param(0.0, lo=0.0, hi=10000.0, unit="m",
                                    doc="GF_MAX_HOR_DIST: horizontal distance from home (0: no limit, PX4's default)")
    max_vertical_m: float = param(0.0, lo=0.0, hi=10000.0, unit="m",
                                  doc="GF_MAX_VER_DIST: height above home (0: no limit, PX4's default)")


@dataclass(frozen=True)
class FirmwareConfig:
    max_thrust_n: float = param(0.0, lo=0.0, hi=1e4, unit="N",
                                doc="collective thrust at setpoint thrust 1.0 (linear); 0 = derived: "
                                    "4·k_f·ω_max² (rigid_body's real maximum, used for both models)")
    torque_max_nm: tuple[float, ...] = param((1.0, 1.0, 0.075), length=3, lo=1e-4, hi=1e3, unit="N·m",
                                             doc="SIM_TQ_MAX_R/P/Y: torque at ±1 of SET_ACTUATOR_CONTROL_TARGET; "
                                                 "also the paper plant's inner-loop torque saturation")
    attitude: AttitudeGains = param(default_factory=AttitudeGains)
    rate: RateGains = param(default_factory=RateGains)
    position: PositionGains = param(default_factory=PositionGains)
    offboard: OffboardConfig = param(default_factory=OffboardConfig)
    takeoff: TakeoffConfig = param(default_factory=TakeoffConfig)
    land: LandConfig = param(default_factory=LandConfig)
    crash: CrashConfig = param(default_factory=CrashConfig)
    geofence: GeofenceConfig = param(default_factory=GeofenceConfig)
    arming_ready_s: float = param(4.0, lo=0.0, hi=600.0, unit="s",
                                  doc="PX4-like start-up: for this long after a ground boot (or a reboot) arming "
                                      "is refused (TEMPORARILY_REJECTED, 'Arming denied: Resolve system health "
                                      "failures first') and SYS_STATUS's pre-arm check is unhealthy; PX4 SIH "
                                      "measured 3.9-4.3 s (docs/sitl.md). 0: ready at once; airborne starts are ready")


@dataclass(frozen=True)
class StartConfig:
    """Where and how the vehicle boots. Paper frame (x north, y west, z up), home at the origin."""

    airborne: bool = param(False, doc="boot in the air (armed, mode below) instead of on the ground")
    pos_m: tuple[float, ...] = param((0.0, 0.0, 0.0), length=3, lo=-1e5, hi=1e5, unit="m",
                                     doc="initial position, paper frame (z up); ground starts clamp z to the ground")
    euler_rad: tuple[float, ...] = param((0.0, 0.0, 0.0), length=3, lo=-7.0, hi=7.0, unit="rad",
                                         doc="initial roll, pitch, yaw, paper frame")
    armed: bool = param(True, doc="airborne start: armed (a disarmed airborne start falls)")
    mode: str = param("hold", choices=tuple(START_MODES), doc="boot mode (ground starts: hold)")


@dataclass(frozen=True)
class EngageStateConfig:
    """A scenario initial state applied (teleported) when OFFBOARD engages. Paper frame."""

    enabled: bool = param(False)
    apply: str = param("first", choices=("first", "every"), doc="on the first engage only, or on every engage")
    pos_m: tuple[float, ...] = param((0.0, 0.5, 0.5), length=3, lo=-1e5, hi=1e5, unit="m",
                                     doc="position, paper frame (z up); default the paper's §4 (0, 0.5, 0.5)")
    vel_m_s: tuple[float, ...] = param((0.0, 0.0, 0.0), length=3, lo=-100.0, hi=100.0, unit="m/s")
    euler_rad: tuple[float, ...] = param((0.5, 0.0, 0.0), length=3, lo=-7.0, hi=7.0, unit="rad",
                                         doc="roll, pitch, yaw (paper frame); default §4's φ(0) = 0.5 (PAPER_NOTES)")
    body_rate_rad_s: tuple[float, ...] = param((0.0, 0.0, 0.0), length=3, lo=-50.0, hi=50.0, unit="rad/s",
                                               doc="body rates FLU")


@dataclass(frozen=True)
class ScenarioConfig:
    time_origin: str = param("engage", choices=("engage", "boot"),
                             doc="scenario time (disturbance schedule) starts at the first OFFBOARD engage, or at boot")
    engage_state: EngageStateConfig = param(default_factory=EngageStateConfig)

