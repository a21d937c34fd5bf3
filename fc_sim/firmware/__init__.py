"""The simulated autopilot of the bundled SITL, split like PX4's modules (pure: no sockets, no
clocks, no files):

    params.py            parameters: the PX4-named table, ranges, types, boot values (``param`` in PX4)
    config.py            the YAML configuration: the parameters' defaults, the vehicle's boot and scenario
    commander.py         the mode machine, arming, failsafes (``commander``), PX4's mode numbers
    position_control.py  P position / PID velocity → attitude and thrust setpoint (``mc_pos_control``)
    attitude_control.py  quaternion-error P → body-rate setpoint (``mc_att_control``)
    rate_control.py      body-rate PID → torque (``mc_rate_control``)
    copter_attitude.py   ArduPilot Copter's attitude + rate law (``AC_AttitudeControl``, ``AC_PID``), the second
                         law of the loop (``C_ATT_LAW``), its parameters → constants, the SITL "+" frame preset
    mixer.py             thrust and torque → motor thrusts or [U, τ] (``control_allocator``)
    detectors.py         touchdown, contact, tilt (``land_detector``, ``failure_detector``)
    estimator.py         the plant's state as the estimate (in place of ``ekf2``)
    layout.py            the numba arrays by name (``SP_*``, ``C_*``, ``CS_*``, ``OB_*``) and named views
    loop.py              ``fw_run``: the controllers and the plant stepped together, one numba kernel
    autopilot.py         ``Autopilot``: commander + parameters + mode targets + loop + plant + wind

The controllers are numba functions inlined into the one fused kernel ``fw_run`` (a numba-to-numba
call costs more than a controller's arithmetic); the commander and the mode targets are Python, run
once per chunk of plant steps.

Frames: everything here lives in the paper frame (world NWU z up, body FLU, ``fc_sim.plant``); MAVLink's
NED/FRD conversion happens in ``fc_sim.mavlink`` only. Units SI; the PX4-named gains:
    MC_ROLL_P, MC_PITCH_P, MC_YAW_P        1/s     rate setpoint (rad/s) per attitude error (rad)
    MC_*RATE_P, _I, _D                     PX4's   normalised torque per rate error (rad/s), per its
                                                   integral (rad), per its derivative (rad/s²), as PX4
    The rate loop runs in angular acceleration, α = A·(P e + I ∫e − D ω̇_filt) with the authority
    A = SIM_TQ_MAX_* / J and τ = J·α; the configuration's ``firmware.rate`` gains are those of α
    (J-independent) and boot as P = p_1_s / A …; SIM_RATE_BW_* (read-only) is A·P, the rate loop's
    bandwidth in rad/s.
    MPC_XY_P, MPC_Z_P                      1/s     velocity setpoint per position error
    MPC_*_VEL_P_ACC / _I_ACC / _D_ACC      1/s, 1/s², 1  acceleration per velocity error (as PX4)
Simplifications against PX4 (documented, deliberate): the attitude error is the full quaternion
error with per-axis gains (PX4 prioritises roll/pitch over yaw with a reduced attitude and a yaw
weight); the rate D term acts on the measured rate through a first-order low-pass (as PX4); the
position controller is a P-position / PID-velocity cascade with PX4's tilt limit and thrust scaling
by the hover thrust, without PX4's jerk-limited trajectory generator; the land detector reads the
plant's ground contact (truth) instead of estimating it.

This package's namespace holds the public names of its modules (the classes, the configuration, the
modes and MAVLink enums of the commander, the parameter table, the array layouts)."""
from __future__ import annotations

from fc_sim.firmware.autopilot import Autopilot
from fc_sim.firmware.commander import (FORCE_MAGIC, LANDED_IN_AIR, LANDED_LANDING, LANDED_ON_GROUND, LANDED_TAKEOFF,
                                       LANDED_UNDEFINED, MAIN_ACRO, MAIN_ALTCTL, MAIN_AUTO, MAIN_MANUAL, MAIN_OFFBOARD,
                                       MAIN_POSCTL, MAIN_STABILIZED, MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED,
                                       MAV_RESULT_FAILED, MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_UNSUPPORTED,
                                       MAV_STATE_ACTIVE, MAV_STATE_CRITICAL, MAV_STATE_EMERGENCY, MAV_STATE_STANDBY,
                                       MODE_HOLD, MODE_LAND, MODE_NAMES, MODE_OFFBOARD, MODE_POSCTL, MODE_RTL,
                                       MODE_TAKEOFF, SEV_CRITICAL, SEV_ERROR, SEV_INFO, SEV_NOTICE, SEV_WARNING, START_MODES,
                                       SUB_LAND, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_TAKEOFF, Commander, Refusal,
                                       Result, decode_custom_mode, encode_custom_mode, mode_name)
from fc_sim.firmware.config import (AttitudeGains, CrashConfig, EngageStateConfig, FirmwareConfig, GeofenceConfig,
                                    LandConfig, OffboardConfig, PositionGains, RateGains, ScenarioConfig, StartConfig,
                                    TakeoffConfig)
from fc_sim.firmware.estimator import observe
from fc_sim.firmware.layout import (CS_ACC, CS_AIR_STEPS, CS_CONTACT, CS_CONTACT_STEPS, CS_DF, CS_IMPACT, CS_INIT,
                                    CS_MIXFLAGS, CS_N, CS_QSP, CS_RI, CS_RPREV, CS_RSP, CS_SF, CS_THRUST, CS_TILT_T,
                                    CS_TORQUE, CS_VI, CS_VPREV, C_ATT_P, C_CRASH_TILT, C_CRASH_TILT_T, C_CRASH_V,
                                    C_DALPHA, C_N, C_RATE_D, C_RATE_I, C_RATE_ILIM, C_RATE_MAX, C_RATE_P,
                                    C_THR_HOVER_N, C_THR_MIN_N, C_TILT, C_TMAX, C_TQMAX, C_VEL_ILIM, C_VXY_MAX,
                                    C_VZ_DN, C_VZ_UP, C_XY_P, C_XY_VD, C_XY_VI, C_XY_VP, C_Z_P, C_Z_VD, C_Z_VI,
                                    C_Z_VP, FLAG_CONTACT_END, FLAG_CRASH_IMPACT, FLAG_CRASH_TILT, FLAG_TOUCHDOWN,
                                    KIND_ATT, KIND_ATT_VZ, KIND_IDLE, KIND_NAMES, KIND_OFF, KIND_POS, KIND_RATE,
                                    KIND_TORQUE,
                                    LAYOUT_NAMES,
                                    OB_EULER, OB_N, OB_POS, OB_Q, OB_RATE, OB_VBODY, OB_VEL, SP_KIND, SP_N, SP_POS,
                                    SP_Q, SP_RATE, SP_THRUST, SP_TORQUE, SP_VEL, SP_VZ_UP, SP_YAW, SP_ZVEL, Estimate,
                                    Views)
from fc_sim.firmware.loop import fw_run
from fc_sim.firmware.params import (GF_HOLD, GF_LAND, GF_NAMES, GF_NONE, GF_RETURN, GF_TERMINATE, GF_WARN,
                                    OBL_ALTITUDE, OBL_DISARM, OBL_HOLD, OBL_LAND, OBL_MANUAL, OBL_NAMES, OBL_POSITION,
                                    OBL_RETURN, OBL_TERMINATE, PARAM_SPECS)

__all__ = [
    "Autopilot", "Commander", "Result", "Refusal", "fw_run", "observe", "Views", "Estimate", "PARAM_SPECS",
    "FirmwareConfig", "AttitudeGains", "RateGains", "PositionGains", "OffboardConfig", "TakeoffConfig",
    "LandConfig", "CrashConfig", "GeofenceConfig", "StartConfig", "EngageStateConfig", "ScenarioConfig",
    "MODE_HOLD", "MODE_TAKEOFF", "MODE_LAND", "MODE_RTL", "MODE_OFFBOARD", "MODE_POSCTL", "MODE_NAMES", "START_MODES",
    "mode_name", "encode_custom_mode", "decode_custom_mode",
    "MAIN_MANUAL", "MAIN_ALTCTL", "MAIN_POSCTL", "MAIN_AUTO", "MAIN_ACRO", "MAIN_OFFBOARD", "MAIN_STABILIZED",
    "SUB_TAKEOFF", "SUB_LOITER", "SUB_MISSION", "SUB_RTL", "SUB_LAND",
    "MAV_RESULT_ACCEPTED", "MAV_RESULT_TEMPORARILY_REJECTED", "MAV_RESULT_DENIED", "MAV_RESULT_UNSUPPORTED",
    "MAV_RESULT_FAILED", "MAV_STATE_STANDBY", "MAV_STATE_ACTIVE", "MAV_STATE_CRITICAL", "MAV_STATE_EMERGENCY",
    "LANDED_UNDEFINED", "LANDED_ON_GROUND", "LANDED_IN_AIR", "LANDED_TAKEOFF", "LANDED_LANDING",
    "SEV_CRITICAL", "SEV_ERROR", "SEV_WARNING", "SEV_NOTICE", "SEV_INFO", "FORCE_MAGIC",
    "OBL_POSITION", "OBL_ALTITUDE", "OBL_MANUAL", "OBL_RETURN", "OBL_LAND", "OBL_HOLD", "OBL_TERMINATE",
    "OBL_DISARM", "OBL_NAMES", "GF_NONE", "GF_WARN", "GF_HOLD", "GF_RETURN", "GF_TERMINATE", "GF_LAND", "GF_NAMES",
    *LAYOUT_NAMES,
]
