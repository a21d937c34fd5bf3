"""ArduPilot Copter (GUIDED_NOGPS, GUIDED for position targets): its mode numbers, its start-up
(the mode first, then arming; GUID_OPTIONS bit 3 so that SET_ATTITUDE_TARGET's thrust is thrust),
its take-off (NAV_TAKEOFF's altitude in param7), its parameters (C cast), its fence (FENCE_*)."""
from __future__ import annotations

import math

from fc_common.mav import mavlink2 as M
from fc_common.modes import COPTER_MODE_NUMBERS, copter_mode_name

from .base import DerivedInnerLoop, Dialect, Figure

RTL = COPTER_MODE_NUMBERS["RTL"]
# GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET's thrust is thrust, not a climb rate
GUID_OPTIONS_THRUST = 8

_AXES = ("RLL", "PIT", "YAW")
# The attitude cascade's parameters (AC_AttitudeControl_Multi, AC_PID, AP_InertialSensor), with Copter
# 4.7's defaults (the recorded dump, ../shared/autopilot_records/ardupilot_copter/params_defaults.json):
# a parameter the autopilot does not answer for takes its default, said as such.
INNER_LOOP_DEFAULTS: dict[str, float] = {
    "ATC_INPUT_TC": 0.15, "ATC_RATE_FF_ENAB": 1.0,
    "ATC_ACCEL_R_MAX": 110000.0, "ATC_ACCEL_P_MAX": 110000.0, "ATC_ACCEL_Y_MAX": 27000.0,
    "ATC_ANG_RLL_P": 4.5, "ATC_ANG_PIT_P": 4.5, "ATC_ANG_YAW_P": 4.5,
    "ATC_RATE_R_MAX": 0.0, "ATC_RATE_P_MAX": 0.0, "ATC_RATE_Y_MAX": 0.0,
    **{f"ATC_RAT_{a}_{k}": v for a in ("RLL", "PIT") for k, v in
       (("P", 0.135), ("I", 0.135), ("D", 0.0036), ("FF", 0.0), ("IMAX", 0.5), ("FLTT", 20.0), ("FLTE", 0.0),
        ("FLTD", 20.0))},
    "ATC_RAT_YAW_P": 0.3, "ATC_RAT_YAW_I": 0.02, "ATC_RAT_YAW_D": 0.0, "ATC_RAT_YAW_FF": 0.0,
    "ATC_RAT_YAW_IMAX": 0.5, "ATC_RAT_YAW_FLTT": 20.0, "ATC_RAT_YAW_FLTE": 2.5, "ATC_RAT_YAW_FLTD": 20.0,
    "INS_GYRO_FILTER": 20.0, "SCHED_LOOP_RATE": 400.0, "ANGLE_MAX": 3000.0,
}
# What ArduPilot's parameters do not hold, stated (value, unit, why). The rate gains are motor output
# (−1..1) per rad/s: the rate loop's bandwidth is the gain times the airframe's authority (rad/s² per
# unit of output = G·τ_u/J), which no parameter gives. Assumed: 200 rad/s² (roll, pitch), two thirds
# of ArduPilot SITL's default frame (304: the airframe its default gains are tuned for) — an
# authority too low makes the model's rate loop slower and its delay longer than the vehicle's, the
# safe side for the outer loop (a slower design, never a limit cycle); yaw 40 rad/s² (unused by the
# attitude-mode design). Motor/ESC lag 20 ms (SITL has none; real ESCs and props 10–40 ms). The
# estimate's and the output path's delay (EKF3's output predictor, scheduling, the link in), not in
# the cascade: 20 ms (ArduPilot SITL's recorded delays are 5–20 ms above the cascade's). Thrust path:
# 50 ms lag (spool and motor), the same 20 ms delay.
INNER_LOOP_ASSUMPTIONS: dict[str, tuple[float, str, str]] = {
    "authority_rp_rad_s2": (200.0, "rad/s^2 per unit output",
                            "roll/pitch authority: 2/3 of ArduPilot SITL's default frame (304), the safe side"),
    "authority_yaw_rad_s2": (40.0, "rad/s^2 per unit output", "yaw authority (yaw unused by the attitude-mode design)"),
    "motor_tau_s": (0.02, "s", "motor/ESC lag (real ESCs and props 10-40 ms; SITL none)"),
    "pipeline_delay_s": (0.02, "s", "estimate and output path delay (EKF3 output predictor, scheduling, the link in)"),
    "thrust_tau_s": (0.05, "s", "thrust path lag (spool and motor)"),
}


class ArduPilot(Dialect):
    name = "ardupilot"
    arms_in_control_mode = True
    takeoff_ends_in_control_mode = True
    position_targets_take_off = False
    fence_params = ("FENCE_ENABLE", "FENCE_TYPE", "FENCE_RADIUS", "FENCE_ALT_MAX")
    companion_loss_params = ("FS_GCS_ENABLE",)
    # FS_GCS_ENABLE: what the GCS failsafe (the companion's heartbeats counted) does
    GCS_FS_MODES = {1: ("RTL",), 3: ("SMART_RTL", "RTL"), 4: ("SMART_RTL", "LAND"), 5: ("LAND",)}
    # Copter 4.7's stream groups (GCS_Mavlink.cpp STREAM_*_msgs) that carry what the daemon reads:
    # a REQUEST_DATA_STREAM (MAVProxy's, every 15 s) resets each member's interval to its rate.
    # ATTITUDE_QUATERNION is in none (a router leaves it alone); ODOMETRY is refused altogether.
    data_streams = {M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                                 M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
                    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,)}

    def mode_name(self, custom_mode: int) -> str:
        return copter_mode_name(custom_mode)

    def _control_mode(self, output_mode: str) -> int:
        pr = self.profile
        return pr.position_mode if output_mode == "position" else pr.guided_mode

    def mode_request(self, role: str, output_mode: str) -> tuple[int, int]:
        pr = self.profile
        return {"offboard": self._control_mode(output_mode), "hold": pr.hold_mode, "land": pr.land_mode}[role], 0

    def custom_mode_of(self, main: int, sub: int) -> int:
        return main

    def in_control_mode(self, custom_mode: int, output_mode: str) -> bool:
        return custom_mode == self._control_mode(output_mode)

    def control_mode_label(self, output_mode: str) -> str:
        return self.mode_name(self._control_mode(output_mode))

    def in_safe_mode(self, custom_mode: int) -> bool:
        return custom_mode in (self.profile.hold_mode, self.profile.land_mode, RTL)

    def companion_loss_modes(self, params: dict) -> set[int]:
        act = params.get("FS_GCS_ENABLE")
        names = self.GCS_FS_MODES.get(int(act), ()) if act is not None else ()
        # GUID_TIMEOUT levels the vehicle in GUIDED_NOGPS without leaving it: the control mode itself
        return {COPTER_MODE_NUMBERS[n] for n in names} | {self.profile.guided_mode}

    def required_params(self, output_mode: str) -> list[str]:
        return ["GUID_OPTIONS"] if output_mode != "position" else []

    def params_to_set(self, params: dict, output_mode: str) -> tuple[list[tuple[str, float, str]], str | None]:
        if output_mode == "position":
            return [], None
        opts = int(params.get("GUID_OPTIONS", 0))
        if opts & GUID_OPTIONS_THRUST:
            return [], None
        if not self.profile.allow_thrust_option:
            return [], ("ArduPilot GUID_OPTIONS bit 3 is not set: SET_ATTITUDE_TARGET thrust would be a climb "
                        "rate; set it or allow_thrust_option")
        return [("GUID_OPTIONS", float(opts | GUID_OPTIONS_THRUST),
                 f"GUID_OPTIONS {opts} -> {opts | GUID_OPTIONS_THRUST} (thrust as thrust)")], None

    def fence_limits(self, params: dict) -> tuple[float, float]:
        horiz = vert = math.inf
        if params.get("FENCE_ENABLE", 0) >= 1:
            ftype = int(params.get("FENCE_TYPE", 0))
            if ftype & 1 and params.get("FENCE_ALT_MAX", 0) > 0:
                vert = params["FENCE_ALT_MAX"]
            if ftype & 2 and params.get("FENCE_RADIUS", 0) > 0:
                horiz = params["FENCE_RADIUS"]
        return horiz, vert

    # ------------------------------------------------------------------ the inner loop
    def inner_loop_params(self) -> tuple[str, ...]:
        return tuple(INNER_LOOP_DEFAULTS)

    def inner_loop_from_params(self, params: dict) -> DerivedInnerLoop:
        """ArduPilot Copter's attitude loop as the outer loop sees it, from its ATC_* parameters: per
        axis the cascade of AC_AttitudeControl (input shaping with ATC_INPUT_TC and ATC_ACCEL_x_MAX when
        ATC_RATE_FF_ENAB, the angle P ATC_ANG_x_P, the rate PID ATC_RAT_x_P/I/D/FF/IMAX with its
        FLTT/FLTE/FLTD filters, the gyro filter INS_GYRO_FILTER, at SCHED_LOOP_RATE) on the stated
        airframe assumptions (``INNER_LOOP_ASSUMPTIONS``), its step response fitted by identify's first
        order + delay (control/inner_loop/copter.py), plus the pipeline delay; tilt limit ANGLE_MAX.
        Each figure says where it came from."""
        from ..config import InnerLoopConfig
        from ..control.inner_loop.copter import CopterAxis, copter_axis_fit
        got = {n: float(params[n]) for n in INNER_LOOP_DEFAULTS if params.get(n) is not None}
        p = {**INNER_LOOP_DEFAULTS, **got}
        inputs = tuple(Figure(n, p[n], "", "parameter" if n in got else "default", "read from the autopilot"
                              if n in got else "not read: ArduPilot Copter 4.7's default") for n in INNER_LOOP_DEFAULTS)
        A = INNER_LOOP_ASSUMPTIONS
        assumed = tuple(Figure(k, v, u, "assumption", why) for k, (v, u, why) in A.items())
        ff = p["ATC_RATE_FF_ENAB"] >= 0.5
        taus, delays, rate_taus = [], [], []
        for i, ax in enumerate(_AXES):
            accel = ("ATC_ACCEL_R_MAX", "ATC_ACCEL_P_MAX", "ATC_ACCEL_Y_MAX")[i]
            rmax = ("ATC_RATE_R_MAX", "ATC_RATE_P_MAX", "ATC_RATE_Y_MAX")[i]
            auth = A["authority_yaw_rad_s2"][0] if i == 2 else A["authority_rp_rad_s2"][0]
            cas = CopterAxis(input_tc_s=p["ATC_INPUT_TC"], rate_ff_enabled=ff,
                             accel_max_rad_s2=math.radians(p[accel] * 0.01), ang_p_1_s=p[f"ATC_ANG_{ax}_P"],
                             rate_max_rad_s=math.radians(p[rmax]), rate_p=p[f"ATC_RAT_{ax}_P"],
                             rate_i=p[f"ATC_RAT_{ax}_I"], rate_d=p[f"ATC_RAT_{ax}_D"], rate_ff=p[f"ATC_RAT_{ax}_FF"],
                             rate_imax=p[f"ATC_RAT_{ax}_IMAX"], fltt_hz=p[f"ATC_RAT_{ax}_FLTT"],
                             flte_hz=p[f"ATC_RAT_{ax}_FLTE"], fltd_hz=p[f"ATC_RAT_{ax}_FLTD"],
                             gyro_cutoff_hz=p["INS_GYRO_FILTER"], loop_rate_hz=max(50.0, p["SCHED_LOOP_RATE"]),
                             yaw=i == 2, authority_rad_s2=auth, motor_tau_s=A["motor_tau_s"][0],
                             sample_rate_hz=3.0 * max(50.0, p["SCHED_LOOP_RATE"]))
            tau, delay, rtau = copter_axis_fit(cas, A["pipeline_delay_s"][0])
            taus.append(round(tau, 4))
            delays.append(round(delay, 4))
            rate_taus.append(round(rtau, 4))
        tilt = math.radians(min(max(p["ANGLE_MAX"], 1000.0), 8000.0) / 100.0)
        src = ("ArduPilot parameters ATC_* (" + ("all read" if len(got) == len(INNER_LOOP_DEFAULTS) else
                                              f"{len(got)} of {len(INNER_LOOP_DEFAULTS)} read, the rest defaults")
               + ") through Copter's attitude cascade, airframe assumed (authority, motor lag, pipeline delay)")
        cfg = InnerLoopConfig(enabled=True, source=src, tau_s=tuple(taus), delay_s=tuple(delays),
                              rate_tau_s=tuple(rate_taus), thrust_tau_s=A["thrust_tau_s"][0],
                              thrust_delay_s=A["pipeline_delay_s"][0], tilt_max_rad=round(tilt, 4))
        cascade = "the cascade of the parameters above on the assumed airframe, fitted as identify fits"
        figs = []
        for i, name in enumerate(("roll", "pitch", "yaw")):
            figs.append(Figure(f"{name} tau", taus[i], "s", "parameter", cascade))
            figs.append(Figure(f"{name} delay", delays[i], "s", "parameter",
                               f"{cascade}, + pipeline_delay_s (assumption)"))
        figs.append(Figure("rate-loop tau (roll, pitch)", max(rate_taus[:2]), "s", "parameter", cascade))
        figs.append(Figure("thrust tau", cfg.thrust_tau_s, "s", "assumption", A["thrust_tau_s"][2]))
        figs.append(Figure("thrust delay", cfg.thrust_delay_s, "s", "assumption", A["pipeline_delay_s"][2]))
        figs.append(Figure("tilt max", cfg.tilt_max_rad, "rad", "parameter" if "ANGLE_MAX" in got else "default",
                           "ANGLE_MAX / 100 deg"))
        return DerivedInnerLoop(cfg, inputs + assumed, tuple(figs))
