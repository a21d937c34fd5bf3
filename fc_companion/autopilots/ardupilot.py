"""ArduPilot Copter (GUIDED_NOGPS, GUIDED for position targets): its mode numbers, its start-up
(the mode first, then arming; GUID_OPTIONS bit 3 so that SET_ATTITUDE_TARGET's thrust is thrust),
its take-off (NAV_TAKEOFF's altitude in param7), its parameters (C cast), its fence (FENCE_*)."""
from __future__ import annotations

import math

from fc_common.mav import mavlink2 as M
from fc_common.modes import COPTER_MODE_NUMBERS, copter_mode_name

from .base import Dialect

RTL = COPTER_MODE_NUMBERS["RTL"]
# GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET's thrust is thrust, not a climb rate
GUID_OPTIONS_THRUST = 8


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
