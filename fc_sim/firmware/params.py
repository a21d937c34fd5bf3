"""The firmware's parameters, PX4 names: the table (unit, read-only, integer, doc), the ranges of the
writable ones, the values at boot (from the ``FirmwareConfig``), the check of a PARAM_SET, and the
controller constants (``C_*``) and steady wind the loop reads, computed from the values.

Integer parameters (PX4's enums and ids) travel as INT32 on the wire, the others as REAL32
(``fc_sim.mavlink.parameters``). Values live in ``Autopilot.params`` (a dict, floats); names starting
with ``_`` are internal (not in the table, never on the wire)."""
from __future__ import annotations

import math

from fc_sim.firmware.layout import (C_ATT_P, C_CRASH_TILT, C_CRASH_TILT_T, C_CRASH_V, C_DALPHA, C_RATE_D, C_RATE_I,
                                    C_RATE_ILIM, C_RATE_MAX, C_RATE_P, C_THR_HOVER_N, C_THR_MIN_N, C_TILT, C_TMAX,
                                    C_TQMAX, C_VEL_ILIM, C_VXY_MAX, C_VZ_DN, C_VZ_UP, C_XY_P, C_XY_VD, C_XY_VI,
                                    C_XY_VP, C_Z_P, C_Z_VD, C_Z_VI, C_Z_VP)

__all__ = ["PARAM_SPECS", "OBL_NAMES", "GF_NAMES", "initial_params", "refusal", "is_integer", "persistent", "load_constants",
           "authority_rad_s2"]

# COM_OBL_RC_ACT (PX4 enum): what to do on offboard loss
OBL_POSITION, OBL_ALTITUDE, OBL_MANUAL, OBL_RETURN, OBL_LAND, OBL_HOLD, OBL_TERMINATE, OBL_DISARM = range(8)
OBL_NAMES = ("Position", "Altitude", "Manual", "Return", "Land", "Hold", "Terminate", "Disarm")
# GF_ACTION (PX4 enum, geofence_result GF_ACTION_*): what to do when the geofence is breached
GF_NONE, GF_WARN, GF_HOLD, GF_RETURN, GF_TERMINATE, GF_LAND = range(6)
GF_NAMES = ("None", "Warning", "Hold", "Return", "Terminate", "Land")

# name: (unit, read_only, integer, doc), in the order of the wire's param_index
PARAM_SPECS: dict[str, tuple[str, bool, bool, str]] = {
    "MAV_SYS_ID": ("1", True, True, "MAVLink system id (read-only here: system_id of the config)"),
    "COM_OF_LOSS_T": ("s", False, False, "offboard loss timeout"),
    "COM_OBL_RC_ACT": ("enum", False, True, "offboard loss action (PX4 enum, 0..7)"),
    "COM_DISARM_LAND": ("s", False, False, "auto-disarm after landing (<= 0: never)"),
    "COM_DISARM_PRFLT": ("s", False, False, "auto-disarm armed on the ground without takeoff (<= 0: never)"),
    "MPC_THR_HOVER": ("1", True, False, "hover thrust, normalised = m·g / SIM_THR_MAX (read-only, derived)"),
    "MIS_TAKEOFF_ALT": ("m", False, False, "takeoff altitude above home"),
    "MPC_TKO_SPEED": ("m/s", False, False, "takeoff climb speed"),
    "MPC_LAND_SPEED": ("m/s", False, False, "landing descent speed"),
    "RTL_RETURN_ALT": ("m", False, False, "return altitude above home"),
    "MC_ROLL_P": ("1/s", False, False, "attitude P, roll"),
    "MC_PITCH_P": ("1/s", False, False, "attitude P, pitch"),
    "MC_YAW_P": ("1/s", False, False, "attitude P, yaw"),
    "MC_ROLLRATE_P": ("s", False, False, "rate P, roll: PX4's normalised torque per rad/s (× SIM_TQ_MAX_R / Jx: "
                                         "the angular acceleration per rad/s the loop applies)"),
    "MC_ROLLRATE_I": ("1", False, False, "rate I, roll (normalised torque per rad of integrated rate error)"),
    "MC_ROLLRATE_D": ("s²", False, False, "rate D, roll (normalised torque per rad/s²)"),
    "MC_PITCHRATE_P": ("s", False, False, "rate P, pitch (normalised, × SIM_TQ_MAX_P / Jy)"),
    "MC_PITCHRATE_I": ("1", False, False, "rate I, pitch"),
    "MC_PITCHRATE_D": ("s²", False, False, "rate D, pitch"),
    "MC_YAWRATE_P": ("s", False, False, "rate P, yaw (normalised, × SIM_TQ_MAX_Y / Jz)"),
    "MC_YAWRATE_I": ("1", False, False, "rate I, yaw"),
    "MC_YAWRATE_D": ("s²", False, False, "rate D, yaw"),
    "MPC_XY_P": ("1/s", False, False, "position P, horizontal"),
    "MPC_Z_P": ("1/s", False, False, "position P, vertical"),
    "MPC_XY_VEL_P_ACC": ("1/s", False, False, "velocity P, horizontal"),
    "MPC_XY_VEL_I_ACC": ("1/s²", False, False, "velocity I, horizontal"),
    "MPC_XY_VEL_D_ACC": ("1", False, False, "velocity D, horizontal"),
    "MPC_Z_VEL_P_ACC": ("1/s", False, False, "velocity P, vertical"),
    "MPC_Z_VEL_I_ACC": ("1/s²", False, False, "velocity I, vertical"),
    "MPC_Z_VEL_D_ACC": ("1", False, False, "velocity D, vertical"),
    "SIM_TQ_MAX_R": ("N·m", False, False, "roll torque at actuator control ±1"),
    "SIM_TQ_MAX_P": ("N·m", False, False, "pitch torque at actuator control ±1"),
    "SIM_TQ_MAX_Y": ("N·m", False, False, "yaw torque at actuator control ±1"),
    "SIM_THR_MAX": ("N", True, False, "collective thrust at setpoint thrust 1.0 (read-only)"),
    "SIM_MASS": ("kg", True, False, "vehicle mass (read-only)"),
    "SIM_WIND_N": ("m/s", False, False, "steady wind north (added to the configured disturbances)"),
    "SIM_WIND_E": ("m/s", False, False, "steady wind east"),
    "SIM_WIND_D": ("m/s", False, False, "steady wind down"),
    "SIM_RATE_BW_R": ("rad/s", True, False, "roll rate loop's bandwidth: MC_ROLLRATE_P × SIM_TQ_MAX_R / Jx "
                                            "(read-only, derived; a rates-mode companion reads it)"),
    "SIM_RATE_BW_P": ("rad/s", True, False, "pitch rate loop's bandwidth (read-only, derived)"),
    "SIM_RATE_BW_Y": ("rad/s", True, False, "yaw rate loop's bandwidth (read-only, derived)"),
    "GF_ACTION": ("enum", False, True, "geofence breach action (PX4 enum: 0 none, 1 warning, 2 Hold, 3 Return, "
                                       "4 terminate, 5 Land)"),
    "GF_MAX_HOR_DIST": ("m", False, False, "geofence: horizontal distance from home (0: no limit)"),
    "GF_MAX_VER_DIST": ("m", False, False, "geofence: height above home (0: no limit)"),
}
RATE_AXES = ("ROLL", "PITCH", "YAW")
_TQ_NAMES = ("SIM_TQ_MAX_R", "SIM_TQ_MAX_P", "SIM_TQ_MAX_Y")
_BW_NAMES = ("SIM_RATE_BW_R", "SIM_RATE_BW_P", "SIM_RATE_BW_Y")
# allowed ranges of the writable parameters
_PARAM_RANGES = {
    "COM_OF_LOSS_T": (0.01, 60.0), "COM_OBL_RC_ACT": (0, 7), "COM_DISARM_LAND": (-1.0, 60.0),
    "COM_DISARM_PRFLT": (-1.0, 600.0), "MIS_TAKEOFF_ALT": (0.5, 500.0), "MPC_TKO_SPEED": (0.1, 10.0),
    "MPC_LAND_SPEED": (0.1, 5.0), "RTL_RETURN_ALT": (0.5, 500.0),
    "SIM_TQ_MAX_R": (1e-4, 1e3), "SIM_TQ_MAX_P": (1e-4, 1e3), "SIM_TQ_MAX_Y": (1e-4, 1e3),
    "SIM_WIND_N": (-50.0, 50.0), "SIM_WIND_E": (-50.0, 50.0), "SIM_WIND_D": (-50.0, 50.0),
    "GF_ACTION": (0, 5), "GF_MAX_HOR_DIST": (0.0, 10000.0), "GF_MAX_VER_DIST": (0.0, 10000.0),
}
_GAIN_RANGE = (0.0, 10000.0)


def authority_rad_s2(params: dict, inertia_kg_m2) -> tuple[float, float, float]:
    """Angular acceleration per unit of normalised torque, per axis: SIM_TQ_MAX_* / J."""
    return tuple(params[n] / j for n, j in zip(_TQ_NAMES, inertia_kg_m2))


def initial_params(fw, system_id: int, hover_thrust: float, max_thrust_n: float, mass_kg: float,
                   inertia_kg_m2) -> dict:
    """The values at boot, from a ``FirmwareConfig`` and the vehicle's derived figures. The rate
    gains go on the wire in PX4's units (normalised torque per rad/s, as a PX4 reports them): the
    configuration's angular-acceleration gains × J / SIM_TQ_MAX_*."""
    a, r, p = fw.attitude, fw.rate, fw.position
    params = {
        "MAV_SYS_ID": float(system_id),
        "COM_OF_LOSS_T": fw.offboard.loss_timeout_s, "COM_OBL_RC_ACT": float(fw.offboard.loss_action),
        "COM_DISARM_LAND": fw.land.disarm_after_s, "COM_DISARM_PRFLT": fw.land.preflight_disarm_s,
        "MPC_THR_HOVER": hover_thrust, "MIS_TAKEOFF_ALT": fw.takeoff.altitude_m,
        "MPC_TKO_SPEED": fw.takeoff.speed_m_s, "MPC_LAND_SPEED": fw.land.speed_m_s,
        "RTL_RETURN_ALT": fw.land.rtl_altitude_m,
        "MC_ROLL_P": a.p_1_s[0], "MC_PITCH_P": a.p_1_s[1], "MC_YAW_P": a.p_1_s[2],
        "MPC_XY_P": p.xy_p_1_s, "MPC_Z_P": p.z_p_1_s, "MPC_XY_VEL_P_ACC": p.xy_vel_p_1_s,
        "MPC_XY_VEL_I_ACC": p.xy_vel_i_1_s2, "MPC_XY_VEL_D_ACC": p.xy_vel_d, "MPC_Z_VEL_P_ACC": p.z_vel_p_1_s,
        "MPC_Z_VEL_I_ACC": p.z_vel_i_1_s2, "MPC_Z_VEL_D_ACC": p.z_vel_d,
        "SIM_TQ_MAX_R": fw.torque_max_nm[0], "SIM_TQ_MAX_P": fw.torque_max_nm[1],
        "SIM_TQ_MAX_Y": fw.torque_max_nm[2], "SIM_THR_MAX": max_thrust_n, "SIM_MASS": mass_kg,
        "SIM_WIND_N": 0.0, "SIM_WIND_E": 0.0, "SIM_WIND_D": 0.0,
        "GF_ACTION": float(fw.geofence.action), "GF_MAX_HOR_DIST": fw.geofence.max_horizontal_m,
        "GF_MAX_VER_DIST": fw.geofence.max_vertical_m,
        "_LAND_DETECT_T": fw.land.detect_time_s,
    }
    auth = authority_rad_s2(params, inertia_kg_m2)
    for i, ax in enumerate(RATE_AXES):
        params[f"MC_{ax}RATE_P"] = r.p_1_s[i] / auth[i]
        params[f"MC_{ax}RATE_I"] = r.i_1_s2[i] / auth[i]
        params[f"MC_{ax}RATE_D"] = r.d[i] / auth[i]
    return params                               # SIM_RATE_BW_*: derived by load_constants


def is_integer(name: str) -> bool:
    """An integer parameter (INT32 on the wire)."""
    return PARAM_SPECS[name][2]


def refusal(name: str, value: float) -> str:
    """Why ``name = value`` is refused (the STATUSTEXT), or "" when it may be set."""
    spec = PARAM_SPECS.get(name)
    if spec is None:
        return f"Param {name!r} unknown: not set"
    _unit, read_only, integer, _doc = spec
    if read_only:
        return f"Param {name} is read-only"
    if not math.isfinite(value):
        return f"Param {name}: non-finite value refused"
    if integer and value != int(value):
        return f"Param {name}: integer expected"
    lo, hi = _PARAM_RANGES.get(name, _GAIN_RANGE)
    if not lo <= value <= hi:
        return f"Param {name}: {value:g} outside [{lo:g}, {hi:g}]"
    return ""


def persistent(params: dict) -> dict:
    """The values a reboot keeps: the writable parameters of the table."""
    return {n: v for n, v in params.items() if not PARAM_SPECS.get(n, ("", True))[1]}


def load_constants(params: dict, fw, dt_s: float, max_thrust_n: float, C, wind, inertia_kg_m2) -> None:
    """The parameter values → the loop's constant array ``C`` (``C_*``) and the steady wind (paper
    frame); the derived read-only SIM_RATE_BW_* updated in ``params``. The rate gains: PX4's
    normalised ones × SIM_TQ_MAX_* / J, the loop's angular-acceleration gains (a changed torque
    authority changes the loop's gain, as on a PX4)."""
    p = params
    C[C_TMAX] = max_thrust_n
    C[C_TQMAX:C_TQMAX + 3] = (p["SIM_TQ_MAX_R"], p["SIM_TQ_MAX_P"], p["SIM_TQ_MAX_Y"])
    C[C_ATT_P:C_ATT_P + 3] = (p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"])
    C[C_RATE_MAX:C_RATE_MAX + 3] = fw.attitude.rate_max_rad_s
    auth = authority_rad_s2(p, inertia_kg_m2)
    for i, ax in enumerate(RATE_AXES):
        C[C_RATE_P + i] = p[f"MC_{ax}RATE_P"] * auth[i]
        C[C_RATE_I + i] = p[f"MC_{ax}RATE_I"] * auth[i]
        C[C_RATE_D + i] = p[f"MC_{ax}RATE_D"] * auth[i]
        p[_BW_NAMES[i]] = float(C[C_RATE_P + i])
    C[C_RATE_ILIM:C_RATE_ILIM + 3] = fw.rate.integrator_limit_rad_s2
    wc = 2.0 * math.pi * fw.rate.d_cutoff_hz * dt_s
    C[C_DALPHA] = wc / (1.0 + wc)
    C[C_XY_P], C[C_Z_P] = p["MPC_XY_P"], p["MPC_Z_P"]
    C[C_XY_VP], C[C_XY_VI], C[C_XY_VD] = p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_D_ACC"]
    C[C_Z_VP], C[C_Z_VI], C[C_Z_VD] = p["MPC_Z_VEL_P_ACC"], p["MPC_Z_VEL_I_ACC"], p["MPC_Z_VEL_D_ACC"]
    pos = fw.position
    C[C_VXY_MAX], C[C_VZ_UP], C[C_VZ_DN] = pos.xy_vel_max_m_s, pos.z_vel_max_up_m_s, pos.z_vel_max_down_m_s
    C[C_TILT] = pos.tilt_max_rad
    C[C_THR_HOVER_N] = p["MPC_THR_HOVER"] * max_thrust_n
    C[C_THR_MIN_N] = pos.thrust_min * max_thrust_n
    C[C_VEL_ILIM] = pos.vel_integrator_limit_m_s2
    C[C_CRASH_V] = fw.crash.impact_speed_m_s
    C[C_CRASH_TILT] = fw.crash.tilt_max_rad
    C[C_CRASH_TILT_T] = fw.crash.tilt_time_s
    # SIM_WIND_* are NED: the plant's wind is NWU (x, −y, −z)
    wind[:] = (p["SIM_WIND_N"], -p["SIM_WIND_E"], -p["SIM_WIND_D"])
