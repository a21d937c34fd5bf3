"""PX4 (OFFBOARD): its custom-mode encoding (main << 16 | sub << 24), its start-up (arm, its own
take-off to MIS_TAKEOFF_ALT or a climb flown by the controller, setpoints before OFFBOARD), its
parameters (INT32 bytewise), its fence (GF_*) and its pre-arm bit (in health only)."""
from __future__ import annotations

import math

from fc_common.mav import mavlink2 as M
from fc_common.modes import PX4_MAIN_AUTO as MAIN_AUTO, px4_custom_mode, px4_mode, px4_mode_name

from .base import Dialect

SUB_TAKEOFF, SUB_LOITER, SUB_RTL, SUB_LAND = 2, 3, 5, 6


class Px4(Dialect):
    name = "px4"
    param_bytewise = True
    prearm_bit_in_health_only = True
    takeoff_alt_param = "MIS_TAKEOFF_ALT"
    fence_params = ("GF_ACTION", "GF_MAX_HOR_DIST", "GF_MAX_VER_DIST")
    companion_loss_params = ("COM_OBL_RC_ACT",)
    optional_streams = ((M.MAVLINK_MSG_ID_ESTIMATOR_STATUS, "ESTIMATOR_STATUS", 500_000),)
    # no stream groups: PX4's mavlink_receiver has no REQUEST_DATA_STREAM handler (a router's
    # request changes nothing; SET_MESSAGE_INTERVAL is the one way)
    data_streams: dict[int, tuple[int, ...]] = {}

    def mode_name(self, custom_mode: int) -> str:
        return px4_mode_name(custom_mode)

    def mode_request(self, role: str, output_mode: str) -> tuple[int, int]:
        return {"offboard": (self.profile.offboard_main_mode, 0), "hold": (MAIN_AUTO, SUB_LOITER),
                "land": (MAIN_AUTO, SUB_LAND)}[role]

    def custom_mode_of(self, main: int, sub: int) -> int:
        return px4_custom_mode(main, sub)

    def in_control_mode(self, custom_mode: int, output_mode: str) -> bool:
        return px4_mode(custom_mode)[0] == self.profile.offboard_main_mode

    def control_mode_label(self, output_mode: str) -> str:
        return "OFFBOARD"

    def in_safe_mode(self, custom_mode: int) -> bool:
        main, sub = px4_mode(custom_mode)
        return main == MAIN_AUTO and sub in (SUB_LOITER, SUB_RTL, SUB_LAND)

    # COM_OBL_RC_ACT: the mode PX4 switches to when OFFBOARD setpoints stop (offboard loss)
    OBL_MODES = {0: (3, 0), 1: (2, 0), 2: (1, 0), 3: (MAIN_AUTO, SUB_RTL), 4: (MAIN_AUTO, SUB_LAND),
                 5: (MAIN_AUTO, SUB_LOITER)}

    def companion_loss_modes(self, params: dict) -> set[int]:
        act = params.get("COM_OBL_RC_ACT")
        if act is None or int(act) not in self.OBL_MODES:
            return set()
        main, sub = self.OBL_MODES[int(act)]
        # POSCTL/ALTCTL fall back to LAND without a position or an altitude: both count
        return {px4_custom_mode(main, sub), px4_custom_mode(MAIN_AUTO, SUB_LAND)}

    def in_takeoff_mode(self, custom_mode: int) -> bool:
        return px4_mode(custom_mode) == (MAIN_AUTO, SUB_TAKEOFF)

    def landing_during_takeoff(self, custom_mode: int) -> bool:
        # PX4 SIH under load loses its GPS now and then: "invalid setpoints", "blind land"
        return px4_mode(custom_mode) == (MAIN_AUTO, SUB_LAND)

    def takeoff_params(self, alt_m: float) -> tuple[float, ...]:
        # a NaN altitude = MIS_TAKEOFF_ALT, written and read back before the command
        return (0, 0, 0, math.nan, math.nan, math.nan, math.nan)

    def fence_limits(self, params: dict) -> tuple[float, float]:
        horiz = vert = math.inf
        if params.get("GF_ACTION", 0) > 0:
            h, v = params.get("GF_MAX_HOR_DIST", 0.0), params.get("GF_MAX_VER_DIST", 0.0)
            horiz = h if h > 0 else math.inf
            vert = v if v > 0 else math.inf
        return horiz, vert
