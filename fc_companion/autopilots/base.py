"""What the daemon needs to know of an autopilot's dialect, in one place per autopilot.

The mission, the vehicle view, the start-up and the envelope ask the dialect; none of them checks
which autopilot it is. A new autopilot is one module here (a subclass of :class:`Dialect`) and
its entry in ``autopilots.DIALECTS``.

A dialect is built from the profile's configuration (``ProfileConfig``: the mode numbers a
profile may override) and is pure: numbers and names in, numbers and names out."""
from __future__ import annotations

import math
from dataclasses import dataclass


class Dialect:
    """The shared interface, with the answers both autopilots give where they agree."""

    name = ""
    # parameters: INT32 values carried bytewise in PARAM_VALUE's float (PX4), or C-cast (ArduPilot)
    param_bytewise = False
    # SYS_STATUS's pre-arm check bit: set in health only (PX4: a clear bit means "not yet"), or in
    # present / enabled / health when the autopilot reports it at all (ArduPilot)
    prearm_bit_in_health_only = False
    # start-up order: the control mode asked for before arming (ArduPilot arms in GUIDED_NOGPS) or
    # armed first, then taken off and engaged (PX4)
    arms_in_control_mode = False
    # the autopilot's own take-off ends in the control mode (ArduPilot GUIDED) or in a hold mode
    # from which the daemon engages (PX4 AUTO.LOITER)
    takeoff_ends_in_control_mode = False
    # position targets lift the vehicle off the ground by themselves (PX4 OFFBOARD) or only after
    # the autopilot's own take-off (ArduPilot GUIDED)
    position_targets_take_off = True
    # the parameter holding the take-off altitude the autopilot's own take-off climbs to (written
    # before it), or None: the altitude goes in NAV_TAKEOFF's param7
    takeoff_alt_param: str | None = None
    # the autopilot's fence, read at start: the names, the enabling one first
    fence_params: tuple[str, ...] = ()
    # the parameters that say which mode the autopilot's own failsafe puts the vehicle in when its
    # companion falls silent (read before a restart decides whether an airborne vehicle is ours)
    companion_loss_params: tuple[str, ...] = ()
    # streams asked for once (an autopilot without them refuses; the daemon does without)
    optional_streams: tuple[tuple[int, str, int], ...] = ()
    # REQUEST_DATA_STREAM's stream groups the autopilot honours: stream id -> the message ids it
    # sets (a router's request resets them; the daemon asks for its group again when one starves)
    data_streams: dict[int, tuple[int, ...]] = {}

    def __init__(self, profile):
        self.profile = profile

    # ------------------------------------------------------------------ modes
    def mode_name(self, custom_mode: int) -> str:
        raise NotImplementedError

    def mode_request(self, role: str, output_mode: str) -> tuple[int, int]:
        """DO_SET_MODE's (param2, param3) for a mode by role: offboard, hold, land."""
        raise NotImplementedError

    def custom_mode_of(self, main: int, sub: int) -> int:
        """The HEARTBEAT custom_mode of the mode a DO_SET_MODE (param2 ``main``, param3 ``sub``) asks for."""
        raise NotImplementedError

    def in_control_mode(self, custom_mode: int, output_mode: str) -> bool:
        """The mode in which the vehicle flies the daemon's setpoints of ``output_mode``."""
        raise NotImplementedError

    def control_mode_label(self, output_mode: str) -> str:
        raise NotImplementedError

    def in_safe_mode(self, custom_mode: int) -> bool:
        """Hold, land or return: a mode the vehicle can be left in without a companion."""
        raise NotImplementedError

    def in_takeoff_mode(self, custom_mode: int) -> bool:
        """In the autopilot's own take-off mode (PX4 AUTO.TAKEOFF); False where it has none."""
        return False

    def landing_during_takeoff(self, custom_mode: int) -> bool:
        """The autopilot switched to landing while it flew its own take-off (its own failsafe)."""
        return False

    def companion_loss_modes(self, params: dict) -> set[int]:
        """The custom modes the autopilot's own failsafe leaves the vehicle in when its companion
        falls silent (from ``companion_loss_params``; empty where unknown)."""
        return set()

    def data_stream_of(self, msg_id: int) -> int | None:
        """The REQUEST_DATA_STREAM group that carries ``msg_id``, or None (none does, or the
        autopilot ignores REQUEST_DATA_STREAM)."""
        for sid, members in self.data_streams.items():
            if msg_id in members:
                return sid
        return None

    # ------------------------------------------------------------------ commands and parameters
    def takeoff_params(self, alt_m: float) -> tuple[float, ...]:
        """NAV_TAKEOFF's seven parameters for a take-off to ``alt_m`` above home."""
        return (0, 0, 0, math.nan, math.nan, math.nan, alt_m)

    def required_params(self, output_mode: str) -> list[str]:
        """Parameters the daemon cannot fly right without (read before anything is armed)."""
        return []

    def params_to_set(self, params: dict, output_mode: str) -> tuple[list[tuple[str, float, str]], str | None]:
        """What the dialect itself writes at start for ``output_mode``, from the parameters read:
        ([(name, value, why)], None), or ([], the reason it cannot fly)."""
        return [], None

    def fence_limits(self, params: dict) -> tuple[float, float]:
        """(horizontal distance, altitude) limits of the autopilot's own fence, inf where none."""
        return math.inf, math.inf

    # ------------------------------------------------------------------ the inner loop
    def inner_loop_params(self) -> tuple[str, ...]:
        """The parameters ``inner_loop_from_params`` reads (asked for at start-up)."""
        return ()

    def inner_loop_from_params(self, params: dict) -> "DerivedInnerLoop | None":
        """The attitude loop's model (a ``controller.inner_loop`` config) derived from the
        autopilot's own parameters, each figure with its source, or None where the dialect cannot
        derive one."""
        return None


@dataclass(frozen=True)
class Figure:
    """One number of a derived model and where it came from: ``kind`` parameter (read from the
    autopilot), default (the autopilot's default: the parameter was not read), assumption (stated
    here, not derivable), identify (an identify fragment / the configuration)."""

    name: str
    value: float
    unit: str
    kind: str
    source: str

    def line(self) -> str:
        return f"{self.name} = {self.value:.4g} {self.unit} [{self.kind}: {self.source}]"


@dataclass(frozen=True)
class DerivedInnerLoop:
    """An inner-loop model derived from an autopilot's parameters: the ``controller.inner_loop``
    configuration (an ``InnerLoopConfig``), the inputs it was derived from and the figures it holds,
    each with its source."""

    config: object
    inputs: tuple[Figure, ...]
    figures: tuple[Figure, ...]

    def lines(self) -> list[str]:
        return [f.line() for f in self.inputs + self.figures]
