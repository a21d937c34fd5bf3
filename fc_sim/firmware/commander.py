"""The commander (PX4 ``commander``): the mode machine, arming, the land detector's verdict, the
failsafes; pure Python, every method takes the sim time ``now_us`` (µs since boot) as an argument,
so unit tests drive it with a fake clock.

Modes (PX4 numbers, ``fc_common.modes``: custom_mode = main << 16 | sub << 24): AUTO/LOITER (HOLD),
AUTO/TAKEOFF, AUTO/LAND, AUTO/RTL, OFFBOARD; POSCTL as the offboard-loss failsafe's (COM_OBL_RC_ACT 0,
PX4's default: without RC, PX4 SIH descends in it and lands). Manual-class modes (MANUAL, ALTCTL,
POSCTL, ACRO, STABILIZED) need RC, which the sim has not: asked for, refused. Arming checks, OFFBOARD
gating (last setpoint younger than COM_OF_LOSS_T), offboard-loss failsafe (COM_OBL_RC_ACT, PX4 enum),
the geofence failsafe (GF_ACTION on leaving the cylinder GF_MAX_HOR_DIST / GF_MAX_VER_DIST about
home), takeoff to MIS_TAKEOFF_ALT, land (descend, touchdown, auto-disarm after COM_DISARM_LAND), pre-flight
auto-disarm (COM_DISARM_PRFLT), crash handling (impact speed, tilt: motors stop, arming refused
until a reboot command). The land detector reads the plant's ground contact (truth) instead of
estimating it.

Outputs for the MAVLink edge: :class:`Result` (MAV_RESULT and the STATUSTEXT of a command), the
STATUSTEXT events (``pop_events``), ``system_status`` and ``landed_state`` (MAVLink enums)."""
from __future__ import annotations

import logging
from dataclasses import dataclass

from fc_common.modes import PX4_AUTO_SUB_NAMES, PX4_MAIN_NAMES, px4_custom_mode, px4_mode, px4_mode_name
from fc_sim.firmware.layout import KIND_OFF
from fc_sim.firmware.params import (GF_HOLD, GF_LAND, GF_NAMES, GF_NONE, GF_RETURN, GF_TERMINATE, GF_WARN, OBL_DISARM,
                                    OBL_LAND, OBL_MANUAL, OBL_NAMES, OBL_POSITION, OBL_RETURN, OBL_TERMINATE)

# the failsafes' actions: COM_OBL_RC_ACT's Position is POSCTL, in which PX4 SIH without RC descends and
# lands (the recorded SIGKILL flight); Altitude and Manual, not recorded without RC, Hold
_OBL_ACTIONS = {OBL_TERMINATE: "terminate", OBL_DISARM: "disarm", OBL_LAND: "land", OBL_RETURN: "rtl",
                OBL_POSITION: "posctl"}
_GF_ACTIONS = {GF_HOLD: "hold", GF_RETURN: "rtl", GF_TERMINATE: "terminate", GF_LAND: "land"}

__all__ = ["Commander", "Result", "Refusal", "MODE_NAMES", "mode_name", "encode_custom_mode", "decode_custom_mode",
           "MODE_HOLD", "MODE_TAKEOFF", "MODE_LAND", "MODE_RTL", "MODE_OFFBOARD", "MODE_POSCTL", "START_MODES"]

_log = logging.getLogger(__name__)

# ---------------------------------------------------------------- PX4 modes (fc_common.modes)
_MAIN = {name: n for n, name in PX4_MAIN_NAMES.items()}
_SUB = {name: n for n, name in PX4_AUTO_SUB_NAMES.items()}
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = (
    _MAIN[n] for n in ("MANUAL", "ALTCTL", "POSCTL", "AUTO", "ACRO", "OFFBOARD", "STABILIZED"))
SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = (_SUB[n] for n in ("TAKEOFF", "LOITER", "MISSION",
                                                                           "RTL", "LAND"))

MODE_HOLD = (MAIN_AUTO, SUB_LOITER)
MODE_TAKEOFF = (MAIN_AUTO, SUB_TAKEOFF)
MODE_LAND = (MAIN_AUTO, SUB_LAND)
MODE_RTL = (MAIN_AUTO, SUB_RTL)
MODE_OFFBOARD = (MAIN_OFFBOARD, 0)
MODE_POSCTL = (MAIN_POSCTL, 0)       # only a failsafe's (COM_OBL_RC_ACT 0): a request needs RC
# the names the sim logs and says (PX4's user-facing names: "Hold" is AUTO.LOITER)
MODE_NAMES = {MODE_HOLD: "HOLD", MODE_TAKEOFF: "TAKEOFF", MODE_LAND: "LAND", MODE_RTL: "RTL",
              MODE_OFFBOARD: "OFFBOARD", MODE_POSCTL: "POSCTL"}
START_MODES = {"hold": MODE_HOLD, "takeoff": MODE_TAKEOFF, "land": MODE_LAND}
# the mode a failsafe's action flies in (the others: Hold, motors off for terminate / disarm)
_ACTION_MODES = {"land": MODE_LAND, "rtl": MODE_RTL, "posctl": MODE_POSCTL}

encode_custom_mode = px4_custom_mode
decode_custom_mode = px4_mode


def mode_name(mode: tuple[int, int]) -> str:
    name = MODE_NAMES.get(tuple(mode))
    return name if name is not None else px4_mode_name(px4_custom_mode(*mode))


# MAVLink enums of the commander's outputs (common dialect values)
MAV_RESULT_ACCEPTED, MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_DENIED = 0, 1, 2
MAV_RESULT_UNSUPPORTED, MAV_RESULT_FAILED = 3, 4
MAV_STATE_STANDBY, MAV_STATE_ACTIVE, MAV_STATE_CRITICAL, MAV_STATE_EMERGENCY = 3, 4, 5, 6
LANDED_UNDEFINED, LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 0, 1, 2, 3, 4
SEV_CRITICAL, SEV_ERROR, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 3, 4, 5, 6
FORCE_MAGIC = 21196.0


@dataclass(frozen=True)
class Result:
    """Outcome of a command for the MAVLink edge: MAV_RESULT code and the STATUSTEXT to send (may be '')."""

    result: int
    text: str = ""
    severity: int = SEV_INFO

    @property
    def ok(self) -> bool:
        return self.result == MAV_RESULT_ACCEPTED


@dataclass(frozen=True)
class Refusal:
    """A refused setpoint: the counter key and the STATUSTEXT."""

    reason: str
    text: str


# ---------------------------------------------------------------- the mode machine
class Commander:
    """PX4-like mode machine (pure; ``now_us`` comes in as an argument).

    Inputs come from the MAVLink edge (setpoints accepted, commands) and from the vehicle (``update`` with
    the contact/altitude/crash facts). Outputs: ``mode``, ``armed``, ``landed_state``,
    ``system_status``, ``failsafe``, ``crashed`` and a queue of STATUSTEXT events (``pop_events``).
    ``on_mode_change`` is called with (old, new, now_us) so the Autopilot can set targets."""

    def __init__(self, params: dict, mode: tuple[int, int] = MODE_HOLD, armed: bool = False,
                 airborne: bool = False):
        self.params = params
        self.mode = tuple(mode)
        self.armed = bool(armed)
        self.airborne_start = airborne
        self.failsafe = False
        self.crashed = False
        self._user_mode = None     # the mode selected when a failsafe took the vehicle (PX4's user intention)
        self.terminated = False
        self.landed = not airborne
        self.last_setpoint_us: int | None = None
        self.last_setpoint_kind = KIND_OFF
        self.armed_at_us = 0
        self.landed_since_us: int | None = 0 if not airborne else None
        self.took_off = airborne
        self.engage_count = 0
        self.ready_at_us = 0            # arming refused before this (PX4's start-up health checks)
        self._events: list[tuple[int, str]] = []
        self.geofence_breached = False  # outside the geofence now (navigator's geofence_result)
        self.geofence_breaches = 0      # breaches acted on (each entry into "outside" while armed)
        self._gf_warned_us = [None, None]   # the last horizontal / vertical range warning
        self.on_mode_change = None      # callable(old, new, now_us)
        self.on_arm_change = None       # callable(armed, now_us)

    # -- events
    def _say(self, severity: int, text: str) -> None:
        self._events.append((severity, text))

    def pop_events(self) -> list[tuple[int, str]]:
        ev, self._events = self._events, []
        return ev

    # -- queries
    def setpoint_fresh(self, now_us: int) -> bool:
        if self.last_setpoint_us is None:
            return False
        return now_us - self.last_setpoint_us <= self.params["COM_OF_LOSS_T"] * 1e6

    def ready(self, now_us: int) -> bool:
        """PX4's pre-arm health: the start-up checks have passed and nothing crashed or terminated."""
        return now_us >= self.ready_at_us and not (self.crashed or self.terminated)

    @property
    def system_status(self) -> int:
        if self.crashed or self.terminated:
            return MAV_STATE_EMERGENCY
        if self.failsafe:
            return MAV_STATE_CRITICAL
        return MAV_STATE_ACTIVE if self.armed else MAV_STATE_STANDBY

    @property
    def landed_state(self) -> int:
        if self.landed:
            return LANDED_ON_GROUND
        if not self.armed:
            return LANDED_IN_AIR
        if self.mode == MODE_TAKEOFF:
            return LANDED_TAKEOFF
        if self.mode == MODE_LAND or (self.mode == MODE_RTL and self._rtl_landing):
            return LANDED_LANDING
        return LANDED_IN_AIR

    _rtl_landing = False

    # -- inputs
    def setpoint_accepted(self, now_us: int, kind: int) -> None:
        """Every accepted setpoint keeps OFFBOARD alive (PX4)."""
        self.last_setpoint_us = now_us
        self.last_setpoint_kind = kind

    def _set_mode(self, new: tuple[int, int], now_us: int) -> None:
        old = self.mode
        self.mode = new
        if new == MODE_OFFBOARD and old != MODE_OFFBOARD:
            self.engage_count += 1
        if self.on_mode_change is not None:
            self.on_mode_change(old, new, now_us)
        if old != new:
            _log.info("mode %s -> %s at t=%.3f s", mode_name(old), mode_name(new), now_us * 1e-6)

    def request_mode(self, now_us: int, base_mode: int, main: int, sub: int) -> Result:
        """DO_SET_MODE / SET_MODE. ``base_mode`` must have CUSTOM_MODE_ENABLED (1)."""
        if not (base_mode & 1):
            return Result(MAV_RESULT_DENIED, "Mode change denied: only custom (PX4) modes", SEV_WARNING)
        if main == MAIN_AUTO and sub == 0:
            sub = SUB_LOITER        # PX4: AUTO without sub mode is the current/hold mode
        mode = (main, sub if main == MAIN_AUTO else 0)
        if main in (MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_ACRO, MAIN_STABILIZED):
            return Result(MAV_RESULT_DENIED, f"Mode change denied: main mode {main} needs RC (none in the sim)",
                          SEV_WARNING)
        if mode == (MAIN_AUTO, SUB_MISSION):
            return Result(MAV_RESULT_DENIED, "Mode change denied: no mission", SEV_WARNING)
        if mode not in MODE_NAMES:
            return Result(MAV_RESULT_DENIED, f"Mode change denied: unsupported mode {main}/{sub}", SEV_WARNING)
        if self.crashed or self.terminated:
            return Result(MAV_RESULT_DENIED, "Mode change denied: vehicle crashed/terminated, reboot", SEV_ERROR)
        if mode == MODE_OFFBOARD and not self.setpoint_fresh(now_us):
            return Result(MAV_RESULT_TEMPORARILY_REJECTED,
                          "Switching to Offboard is currently not available: no setpoints", SEV_WARNING)
        if mode == self.mode:
            return Result(MAV_RESULT_ACCEPTED)
        if mode in (MODE_LAND, MODE_RTL) and self.landed and not self.armed:
            # harmless on the ground (PX4 accepts); nothing to do
            pass
        self.failsafe = False
        self._user_mode = None
        self._set_mode(mode, now_us)
        return Result(MAV_RESULT_ACCEPTED, f"Mode: {mode_name(mode)}", SEV_INFO)

    def request_arm(self, now_us: int, arm: bool, force: bool) -> Result:
        if arm:
            if self.armed:
                return Result(MAV_RESULT_ACCEPTED)
            if self.crashed or self.terminated:
                return Result(MAV_RESULT_DENIED, "Arming denied: crash/termination, reboot required", SEV_ERROR)
            if not force:
                if now_us < self.ready_at_us:
                    # PX4 SIH during its first seconds (estimator not yet converged): measured answer
                    return Result(MAV_RESULT_TEMPORARILY_REJECTED, "Arming denied: Resolve system health failures first",
                                  SEV_CRITICAL)
                if not self.landed:
                    return Result(MAV_RESULT_DENIED, "Arming denied: not landed (in air, disarmed)", SEV_WARNING)
                if self.mode in (MODE_LAND, MODE_RTL):
                    return Result(MAV_RESULT_DENIED, f"Arming denied: not in an armable mode ({mode_name(self.mode)})",
                                  SEV_WARNING)
                if self.mode == MODE_OFFBOARD and not self.setpoint_fresh(now_us):
                    return Result(MAV_RESULT_DENIED, "Arming denied: offboard without setpoints", SEV_WARNING)
            self.armed = True
            self.armed_at_us = now_us
            self.took_off = not self.landed
            self.failsafe = False
            self._user_mode = None
            if self.on_arm_change is not None:
                self.on_arm_change(True, now_us)
            return Result(MAV_RESULT_ACCEPTED, "Armed by external command", SEV_INFO)
        if not self.armed:
            return Result(MAV_RESULT_ACCEPTED)
        if not self.landed and not force:
            return Result(MAV_RESULT_DENIED, "Disarming denied: not landed (use force 21196)", SEV_WARNING)
        self._disarm(now_us, "Disarmed by external command")
        return Result(MAV_RESULT_ACCEPTED)

    def _disarm(self, now_us: int, text: str, severity: int = SEV_INFO) -> None:
        self.armed = False
        self._say(severity, text)
        if self.on_arm_change is not None:
            self.on_arm_change(False, now_us)

    def request_termination(self, now_us: int) -> Result:
        """MAV_CMD_DO_FLIGHTTERMINATION: motors off now, in the air too; arming refused until reboot."""
        self.terminated = True
        if self.armed:
            self._disarm(now_us, "Flight termination: motors stopped", SEV_CRITICAL)
        return Result(MAV_RESULT_ACCEPTED, "Flight termination active", SEV_CRITICAL)

    def request_takeoff(self, now_us: int) -> Result:
        if self.crashed or self.terminated:
            return Result(MAV_RESULT_DENIED, "Takeoff denied: crashed, reboot", SEV_ERROR)
        self.failsafe = False
        self._user_mode = None
        self._set_mode(MODE_TAKEOFF, now_us)
        return Result(MAV_RESULT_ACCEPTED, "Takeoff" + ("" if self.armed else ": arm to start"), SEV_INFO)

    def request_land(self, now_us: int) -> Result:
        if self.crashed or self.terminated:
            return Result(MAV_RESULT_DENIED, "Land denied: crashed, reboot", SEV_ERROR)
        self.failsafe = False
        self._user_mode = None
        self._set_mode(MODE_LAND, now_us)
        return Result(MAV_RESULT_ACCEPTED, "Landing", SEV_INFO)

    def request_rtl(self, now_us: int) -> Result:
        if self.crashed or self.terminated:
            return Result(MAV_RESULT_DENIED, "RTL denied: crashed, reboot", SEV_ERROR)
        self.failsafe = False
        self._user_mode = None
        self._set_mode(MODE_RTL, now_us)
        return Result(MAV_RESULT_ACCEPTED, "Returning to launch", SEV_INFO)

    # -- periodic
    def check_geofence(self, now_us: int, horizontal_m: float, height_m: float) -> None:
        """PX4's failsafe geofence (navigator Geofence::isCloserThanMaxDistToHome / isBelowMaxAltitude,
        then the commander's failsafe): ``horizontal_m`` / ``height_m`` = the estimate's horizontal
        distance from home and height above it. Outside a limit (GF_MAX_HOR_DIST / GF_MAX_VER_DIST,
        0 = none) while armed and in the air: the navigator's critical warning, at most every 5 s per
        limit ("Maximum distance from home reached (…)", "Maximum altitude above home reached (…)"),
        and on entering "outside" the action GF_ACTION once (1 warning only, 2 Hold, 3 Return,
        4 flight termination, 5 Land; a vehicle already landing or returning keeps its mode), again
        only after it has come back inside. GF_ACTION 0: no check."""
        p = self.params
        act = int(p["GF_ACTION"])
        h_max, v_max = p["GF_MAX_HOR_DIST"], p["GF_MAX_VER_DIST"]
        if act == GF_NONE or (h_max <= 0.0 and v_max <= 0.0) or not self.armed or self.landed:
            self.geofence_breached = False
            return
        out = False
        for i, (val, lim, text) in enumerate(((horizontal_m, h_max, "Maximum distance from home reached"),
                                             (height_m, v_max, "Maximum altitude above home reached"))):
            if lim > 0.0 and val > lim:
                out = True
                last = self._gf_warned_us[i]
                if last is None or now_us - last >= 5_000_000:
                    self._gf_warned_us[i] = now_us
                    self._say(SEV_CRITICAL, f"{text} ({lim:.5f})")
        if out and not self.geofence_breached:
            self.geofence_breaches += 1
            self._geofence_action(now_us, act)
        self.geofence_breached = out

    def _geofence_action(self, now_us: int, act: int) -> None:
        if act == GF_WARN or self.mode in (MODE_LAND, MODE_RTL):
            self._say(SEV_CRITICAL, f"Failsafe: geofence breached, action {GF_NAMES[act]}"
                      + ("" if act == GF_WARN else f" (already {mode_name(self.mode)})"))
            return
        self.failsafe = True
        self._say(SEV_CRITICAL, f"Failsafe: geofence breached, action {GF_NAMES[act]}")
        self._failsafe_action(now_us, _GF_ACTIONS[act])

    def _failsafe_action(self, now_us: int, action: str) -> None:
        """A failsafe's action: "hold", "posctl", "land", "rtl", or "terminate" / "disarm" (motors off,
        in Hold).
        The mode selected before it (OFFBOARD) is kept: a failsafe that ends in a landing and the
        disarm shows it again, disarmed, as PX4 does (its user intention; docs/sitl.md, the recorded
        SIGKILL flight); a request of the user's in between forgets it."""
        if self._user_mode is None:
            self._user_mode = self.mode
        if action in ("terminate", "disarm"):
            if action == "terminate":
                self.terminated = True
            if self.armed:
                self._disarm(now_us, "Failsafe: " + ("flight termination" if action == "terminate" else "disarm"),
                             SEV_CRITICAL)
            self._set_mode(MODE_HOLD, now_us)
        else:
            self._set_mode(_ACTION_MODES.get(action, MODE_HOLD), now_us)

    def update(self, now_us: int, contact_s: float, air_s: float, crash: str = "",
               takeoff_done: bool = False, rtl_over_home: bool = False) -> None:
        """Once per chunk: ``contact_s`` / ``air_s`` = how long the vehicle has been continuously in /
        out of ground contact (s); ``crash`` = "" or the crash reason; ``takeoff_done`` = the takeoff
        target reached; ``rtl_over_home`` = RTL reached home at its altitude."""
        p = self.params
        if crash and not self.crashed:
            self.crashed = True
            self.failsafe = False
            self._user_mode = None
            if self.armed:
                self._disarm(now_us, f"Crash detected ({crash}): motors stopped", SEV_CRITICAL)
            else:
                self._say(SEV_CRITICAL, f"Crash detected ({crash})")
        # land detector on the plant's ground contact
        was_landed = self.landed
        if self.landed:
            if air_s > 0.05:
                self.landed = False
                self.landed_since_us = None
                if self.armed:
                    self.took_off = True
        elif contact_s >= p.get("_LAND_DETECT_T", 0.3):
            self.landed = True
            self.landed_since_us = now_us
        if self.landed and not was_landed and self.armed:
            self._say(SEV_INFO, "Landing detected")
        # offboard loss (armed: disarmed in OFFBOARD, after a failsafe's landing, PX4 stays there)
        if self.mode == MODE_OFFBOARD and self.armed and not self.setpoint_fresh(now_us):
            act = int(p["COM_OBL_RC_ACT"])
            self.failsafe = True
            self._say(SEV_CRITICAL, f"Failsafe: offboard lost, action {OBL_NAMES[act]}"
                      + (" (no RC: Hold)" if OBL_POSITION < act <= OBL_MANUAL else ""))
            self._failsafe_action(now_us, _OBL_ACTIONS.get(act, "hold"))
        # auto modes
        if self.armed and self.mode == MODE_TAKEOFF and takeoff_done:
            self._say(SEV_INFO, "Takeoff complete: Hold")
            self._set_mode(MODE_HOLD, now_us)
        if self.armed and self.mode == MODE_RTL and rtl_over_home and not self._rtl_landing:
            self._rtl_landing = True
            self.on_mode_change and self.on_mode_change(MODE_RTL, MODE_RTL, now_us)
        if self.mode != MODE_RTL:
            self._rtl_landing = False
        # auto-disarm
        if self.armed and self.landed and self.landed_since_us is not None:
            on_ground_s = (now_us - max(self.landed_since_us, self.armed_at_us)) * 1e-6
            if self.took_off:
                t_dis = p["COM_DISARM_LAND"]
                if t_dis > 0.0 and on_ground_s >= t_dis:
                    self._disarm(now_us, "Disarmed after landing")
                    self.took_off = False
                    if self._user_mode is not None:          # a failsafe's landing: the user's mode again
                        mode, self._user_mode = self._user_mode, None
                        self.failsafe = False
                        self._set_mode(mode, now_us)
                    elif self.mode in (MODE_LAND, MODE_RTL, MODE_TAKEOFF):
                        self._set_mode(MODE_HOLD, now_us)
            else:
                t_pre = p["COM_DISARM_PRFLT"]
                if t_pre > 0.0 and self.mode != MODE_TAKEOFF and on_ground_s >= t_pre:
                    self._disarm(now_us, "Disarmed: no takeoff within COM_DISARM_PRFLT")

