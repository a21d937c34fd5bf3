"""PX4 (OFFBOARD): its custom-mode encoding (main << 16 | sub << 24), its start-up (arm, its own
take-off to MIS_TAKEOFF_ALT or a climb flown by the controller, setpoints before OFFBOARD), its
parameters (INT32 bytewise), its fence (GF_*) and its pre-arm bit (in health only)."""
from __future__ import annotations

import math

from fc_common.mav import mavlink2 as M
from fc_common.modes import PX4_MAIN_AUTO as MAIN_AUTO, px4_custom_mode, px4_mode, px4_mode_name

from .base import DerivedInnerLoop, Dialect, Figure

SUB_TAKEOFF, SUB_LOITER, SUB_RTL, SUB_LAND = 2, 3, 5, 6

# The attitude cascade's parameters (mc_att_control, mc_rate_control, sensors), with PX4's defaults
# (the recorded dump of PX4 main 752ecd3d1b, ../shared/autopilot_records/px4_sih/params_defaults.json)
INNER_LOOP_DEFAULTS: dict[str, float] = {
    "MC_ROLL_P": 4.0, "MC_PITCH_P": 4.0, "MC_YAW_P": 2.8,
    **{f"MC_{a}RATE_{k}": v for a in ("ROLL", "PITCH") for k, v in
       (("P", 0.15), ("I", 0.2), ("D", 0.003), ("K", 1.0), ("FF", 0.0), ("MAX", 220.0))},
    "MC_YAWRATE_P": 0.2, "MC_YAWRATE_I": 0.1, "MC_YAWRATE_D": 0.0, "MC_YAWRATE_K": 1.0, "MC_YAWRATE_FF": 0.0,
    "MC_YAWRATE_MAX": 200.0, "MC_RR_INT_LIM": 0.3, "MC_PR_INT_LIM": 0.3, "MC_YR_INT_LIM": 0.3,
    "IMU_GYRO_CUTOFF": 40.0, "IMU_DGYRO_CUTOFF": 20.0, "MPC_TILTMAX_AIR": 45.0,
}
# What PX4's parameters do not hold, stated (value, unit, why). The rate PID's output is a normalised
# torque: its bandwidth is the gain times the airframe's torque authority (rad/s² per unit: the
# allocator's ±1/√2 of each rotor's full thrust times the arm, over the inertia). The control
# allocation's CA_ROTORn_PX/PY/CT give the arms and the thrust, but no PX4 parameter gives the inertia
# (outside the SIH simulator's SIH_IXX...): the authority is assumed, 100 rad/s² roll/pitch (PX4 SIH's
# quadrotor: 113; lower is the safe side: a slower model rate loop, a longer delay), 12 yaw.
INNER_LOOP_ASSUMPTIONS: dict[str, tuple[float, str, str]] = {
    "authority_rp_rad_s2": (100.0, "rad/s^2 per unit torque",
                            "roll/pitch torque authority: no PX4 parameter holds the inertia (SIH's quad: 113)"),
    "authority_yaw_rad_s2": (12.0, "rad/s^2 per unit torque", "yaw torque authority (SIH's quad: 13.3)"),
    "motor_tau_s": (0.05, "s", "motor/ESC lag (SIH 0.05; real 0.02-0.05)"),
    "pipeline_delay_s": (0.01, "s", "estimate and output path delay (EKF2 output predictor, scheduling, the link in)"),
}

# the step overshoot above which PX4's cascade is no first order + delay (stock and the re-tuned sets
# of the records: < 1 %; MC_ROLLRATE_P halved: 22 %)
MAX_OVERSHOOT = 0.10


class _AssumedAuthority:
    """The airframe ``px4_cascades`` reads: the assumed authority, motor lag, no damping."""

    rot_damping_nm_s = (0.0, 0.0, 0.0)
    inertia_kg_m2 = (1.0, 1.0, 1.0)

    def __init__(self, rp: float, yaw: float, motor_tau_s: float):
        self._a = (rp, rp, yaw)
        self.motor_tau_s = motor_tau_s

    def px4_authority_rad_s2(self):
        return self._a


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

    # ------------------------------------------------------------------ the inner loop
    def inner_loop_params(self) -> tuple[str, ...]:
        return tuple(INNER_LOOP_DEFAULTS)

    def inner_loop_from_params(self, params: dict) -> DerivedInnerLoop:
        """PX4's attitude loop as the outer loop sees it, from its own parameters: per axis the linear
        cascade (attitude P MC_ROLL_P …, the rate PID MC_*RATE_P/I/D × MC_*RATE_K on the gyro low-passed
        at IMU_GYRO_CUTOFF, its D at IMU_DGYRO_CUTOFF, MC_*_INT_LIM, MC_*RATE_MAX; control/inner_loop
        ``px4_cascades``) on the assumed torque authority and motor lag (``INNER_LOOP_ASSUMPTIONS``), its
        step response fitted as identify fits, plus the pipeline delay; tilt limit MPC_TILTMAX_AIR;
        thrust lag the motor lag. MC_*RATE_FF (0 by default) is not modelled."""
        from ..config import InnerLoopConfig
        from ..control.inner_loop import cascade_step_response, model_from_cascades, px4_cascades
        got = {n: float(params[n]) for n in INNER_LOOP_DEFAULTS if params.get(n) is not None}
        p = {**INNER_LOOP_DEFAULTS, **got}
        inputs = tuple(Figure(n, p[n], "", "parameter" if n in got else "default", "read from the autopilot"
                              if n in got else "not read: PX4's default") for n in INNER_LOOP_DEFAULTS)
        A = INNER_LOOP_ASSUMPTIONS
        assumed = tuple(Figure(k, v, u, "assumption", why) for k, (v, u, why) in A.items())
        af = _AssumedAuthority(A["authority_rp_rad_s2"][0], A["authority_yaw_rad_s2"][0], A["motor_tau_s"][0])
        cas = px4_cascades(p, af)
        for name, ax in zip(("roll", "pitch"), cas[:2]):
            # a loop that does not settle on the assumed airframe (gains out of any PX4 vehicle's range,
            # or in other units) gives no model: identify's conservative guess stands in
            _, _, y = cascade_step_response(ax, 0.05, 3.0, 0.01)
            if not (abs(y[-1] / 0.05 - 1.0) < 0.05 and max(abs(v) for v in y) < 0.1):
                raise ValueError(f"PX4's {name} cascade does not settle on the assumed torque authority "
                                 f"({A['authority_rp_rad_s2'][0]:g} rad/s^2 per unit): parameters outside a PX4 "
                                 f"vehicle's range (MC_ROLL_P {p['MC_ROLL_P']:g}, MC_ROLLRATE_P {p['MC_ROLLRATE_P']:g})")
            # a loop that rings is no first order + delay: the fit understates its resonance, and an
            # outer loop designed on it left the envelope (MC_ROLLRATE_P halved: 22 % overshoot, the
            # fit's r² 0.93, the square's error past 3 m on the sim's PX4 personality): no model
            overshoot = max(y) / 0.05 - 1.0
            if overshoot > MAX_OVERSHOOT:
                raise ValueError(f"PX4's {name} cascade rings on the assumed torque authority (step overshoot "
                                 f"{overshoot * 100:.0f} % > {MAX_OVERSHOOT * 100:.0f} %: MC_ROLL_P {p['MC_ROLL_P']:g}, "
                                 f"MC_ROLLRATE_P {p['MC_ROLLRATE_P']:g}): a first order + delay would understate it")
        m = model_from_cascades(*cas, control_period_s=0.01)
        pipe = A["pipeline_delay_s"][0]
        tilt = math.radians(min(max(p["MPC_TILTMAX_AIR"], 20.0), 89.0))
        src = ("PX4 parameters MC_* / IMU_* (" + ("all read" if len(got) == len(INNER_LOOP_DEFAULTS) else
                                              f"{len(got)} of {len(INNER_LOOP_DEFAULTS)} read, the rest defaults")
               + ") through its attitude cascade, torque authority and motor lag assumed")
        cfg = InnerLoopConfig(enabled=True, source=src, tau_s=m.tau_s,
                              delay_s=tuple(round(d + pipe, 4) for d in m.delay_s), rate_tau_s=m.rate_tau_s,
                              thrust_tau_s=A["motor_tau_s"][0], thrust_delay_s=pipe, tilt_max_rad=round(tilt, 4))
        cascade = "the cascade of the parameters above on the assumed authority, fitted as identify fits"
        figs = []
        for i, name in enumerate(("roll", "pitch", "yaw")):
            figs.append(Figure(f"{name} tau", cfg.tau_s[i], "s", "parameter", cascade))
            figs.append(Figure(f"{name} delay", cfg.delay_s[i], "s", "parameter",
                               f"{cascade}, + pipeline_delay_s (assumption)"))
        figs.append(Figure("rate-loop tau (roll, pitch)", max(cfg.rate_tau_s[:2]), "s", "parameter",
                           "1/(MC_*RATE_P x MC_*RATE_K x the assumed authority)"))
        figs.append(Figure("thrust tau", cfg.thrust_tau_s, "s", "assumption", A["motor_tau_s"][2]))
        figs.append(Figure("thrust delay", cfg.thrust_delay_s, "s", "assumption", A["pipeline_delay_s"][2]))
        figs.append(Figure("tilt max", cfg.tilt_max_rad, "rad", "parameter" if "MPC_TILTMAX_AIR" in got else "default",
                           "MPC_TILTMAX_AIR"))
        return DerivedInnerLoop(cfg, inputs + assumed, tuple(figs))
