"""The autopilot: the firmware flying its plant, one object per boot of the simulated vehicle.

``Autopilot`` wires the commander (``fc_sim.firmware.commander``: modes, arming, failsafes), the
parameters (``fc_sim.firmware.params``), the mode targets (what HOLD, TAKEOFF, LAND, RTL and
OFFBOARD fly: the navigator's part) and the firmware loop (``fc_sim.firmware.loop.fw_run``: the
controllers and the plant stepped together in numba), with the plant (``fc_sim.plant``) and the
wind (``fc_sim.wind``). Time is the integer plant-step counter ``k`` advanced by ``advance(n)``
(sim time t = k·dt), never a clock; one Python call per chunk of plant steps, nothing allocated per
step. The scenario hooks (an initial state applied when OFFBOARD engages, the scenario's time
origin) live here too.

What the MAVLink edge reads: ``views`` (named numpy views of the loop's arrays,
``fc_sim.firmware.layout.Views``), ``estimate()``, ``control_kind``, the commander's state and
``params``; what it calls: ``setpoint_*``, ``request_*``, ``set_param``, ``reboot``, ``advance``."""
from __future__ import annotations

import logging
import math

import numpy as np

from fc_sim import plant as sp
from fc_sim.firmware import copter_attitude, params
from fc_sim.firmware.commander import (MODE_HOLD, MODE_LAND, MODE_OFFBOARD, MODE_POSCTL, MODE_RTL, MODE_TAKEOFF,
                                       MAV_RESULT_DENIED, SEV_INFO, SEV_WARNING, START_MODES, Commander, Result,
                                       encode_custom_mode, mode_name)
from fc_sim.firmware.config import FirmwareConfig, ScenarioConfig, StartConfig
from fc_sim.firmware.estimator import observe_into
from fc_sim.firmware.layout import (C_N, CS_AIR_STEPS, CS_AP_INIT, CS_CONTACT, CS_CONTACT_STEPS, CS_IMPACT,
                                    CS_INIT, CS_N, CS_THRUST, FLAG_CRASH_IMPACT, FLAG_CRASH_TILT, FLAG_TOUCHDOWN,
                                    KIND_ATT, KIND_IDLE, KIND_OFF, KIND_POS, KIND_RATE, KIND_TORQUE, OB_EULER, OB_N,
                                    OB_POS, SP_KIND, SP_N, SP_POS, SP_Q, SP_THRUST, SP_TORQUE, SP_VEL, SP_VZ_UP, SP_YAW,
                                    SP_ZVEL, Estimate, Views, read_estimate)
from fc_sim.firmware.loop import fw_run
from fc_sim.firmware.params import PARAM_SPECS
from fc_sim.plant import DIST_COLS, Plant, PlantConfig
from fc_sim.wind import DisturbanceConfig, DisturbanceGenerator

__all__ = ["Autopilot"]

_log = logging.getLogger(__name__)


class Autopilot:
    """The simulated firmware flying a plant (module docstring). Sim time = ``k`` plant steps."""

    _takeoff_alt: float | None = None

    def __init__(self, plant_cfg: PlantConfig, fw: FirmwareConfig | None = None,
                 dist: DisturbanceConfig | None = None, start: StartConfig | None = None,
                 scenario: ScenarioConfig | None = None, system_id: int = 1):
        self.system_id = int(system_id)
        self.fw = fw if fw is not None else FirmwareConfig()
        self.start = start if start is not None else StartConfig()
        self.scenario = scenario if scenario is not None else ScenarioConfig()
        self.plant = Plant(plant_cfg)
        self.plant_cfg = plant_cfg
        self.dt_s = self.plant.dt_s
        self.step_us = 1e6 / plant_cfg.rate_hz
        self.P = self.plant.params
        self.work = sp.new_work(self.P)
        self.dist_cfg = dist if dist is not None else DisturbanceConfig()
        self.gen = DisturbanceGenerator.for_plant(self.dist_cfg, plant_cfg)
        self.gen.load_kernels()         # before the flight: its first rows are at the scenario's start
        v = plant_cfg.vehicle
        self.mass_kg = v.mass_kg
        t_max = self.fw.max_thrust_n or 4.0 * v.thrust_coeff_n_s2 * plant_cfg.rigid_body.motor_speed_max_rad_s ** 2
        if t_max <= v.hover_thrust_n:
            raise ValueError(f"firmware.max_thrust_n = {t_max:.3f} N does not exceed the weight "
                             f"{v.hover_thrust_n:.3f} N")
        self.max_thrust_n = t_max
        self.hover_thrust = v.hover_thrust_n / t_max
        self.params = self._initial_params(t_max)
        self.C = np.zeros(C_N)
        self.wind = np.zeros(3)
        self._apply_params()
        self.spa = np.zeros(SP_N)
        self.cs = np.zeros(CS_N)
        self.obs = np.zeros(OB_N)
        self.views = Views(self.spa, self.cs, self.obs)
        self._drow = np.zeros(DIST_COLS)
        self._u = np.zeros(4)
        self.k = 0
        self.state_gen = getattr(self, "state_gen", 0) + 1
        self.scenario_k0: int | None = 0 if self.scenario.time_origin == "boot" else None
        self._block = np.zeros((0, DIST_COLS))
        self._block_k0 = 0
        self._pre_rows = np.zeros((0, DIST_COLS))
        self.steady_rows_wind = tuple(self.dist_cfg.steady_wind_m_s)
        # setpoint in use in OFFBOARD (from the last accepted message), paper frame
        self.offboard_sp = np.zeros(SP_N)
        self.offboard_type_mask = 0
        self.flags_seen = 0
        self.last_impact_m_s = 0.0
        self.events_log: list[tuple[int, int, str]] = []
        self.x = self._start_state()
        self.home_pos = (0.0, 0.0, plant_cfg.ground.height_m if plant_cfg.ground.enabled else 0.0)
        airborne = self.start.airborne
        mode = START_MODES[self.start.mode] if airborne else MODE_HOLD
        self.commander = self._make_commander(mode, airborne)
        if airborne:
            self.cs[CS_AIR_STEPS] = 1e6
        else:
            self.cs[CS_CONTACT] = 1.0 if plant_cfg.ground.enabled else 0.0
            self.cs[CS_CONTACT_STEPS] = 1e6
        self._hold_target_here()
        self._on_mode_change(self.commander.mode, self.commander.mode, 0)
        self._tick(0)
        _log.debug("autopilot: plant %s, max thrust %.3f N, hover %.4f", plant_cfg.model, t_max, self.hover_thrust)

    # -- set-up (the personalities' hooks: fc_sim.firmware.copter_autopilot)
    def _initial_params(self, t_max: float) -> dict:
        return params.initial_params(self.fw, self.system_id, self.hover_thrust, t_max, self.mass_kg,
                                     self.plant_cfg.vehicle.inertia_kg_m2)

    def _make_commander(self, mode, airborne: bool):
        c = Commander(self.params, mode=mode, armed=airborne and self.start.armed, airborne=airborne)
        c.on_mode_change = self._on_mode_change
        c.on_arm_change = self._on_arm_change
        c.ready_at_us = 0 if airborne else int(round(self.fw.arming_ready_s * 1e6))
        return c

    @property
    def mode_label(self) -> str:
        """The flight mode's name (logs, summary.json)."""
        return mode_name(self.commander.mode)

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT's custom_mode of the flight mode."""
        return encode_custom_mode(*self.commander.mode)

    def _start_state(self) -> np.ndarray:
        s = self.start
        pos = list(s.pos_m)
        g = self.plant_cfg.ground
        if not s.airborne and g.enabled:
            pos[2] = g.height_m
        euler = s.euler_rad if s.airborne else (0.0, 0.0, s.euler_rad[2])
        motor = None
        if not s.airborne or not s.armed:
            motor = 0.0
        return self.plant.initial_state(pos_m=pos, euler_rad=euler, motor_speed_rad_s=motor)

    def _apply_params(self) -> None:
        """Parameters → the loop's constant array ``C`` and the steady wind."""
        params.load_constants(self.params, self.fw, self.dt_s, self.max_thrust_n, self.C, self.wind,
                              self.plant_cfg.vehicle.inertia_kg_m2)
        if self._att_law == "ardupilot":
            copter_attitude.load_copter_constants(self._ap_params, self.P, self.plant_cfg.rate_hz, self.C)
            p = self._ap_params
            if "SIM_WIND_SPD" in p or "SIM_WIND_DIR" in p:
                self.wind[:] = copter_attitude.steady_wind_paper(p.get("SIM_WIND_SPD", 0.0),
                                                                 p.get("SIM_WIND_DIR", 180.0),
                                                                 p.get("SIM_WIND_DIR_Z", 0.0))

    _att_law = "px4"
    _ap_params: dict = {}

    def use_attitude_law(self, law: str, ap_params: dict | None = None) -> None:
        """The attitude/rate law the loop flies: "px4" (the default) or "ardupilot" (ArduPilot Copter's,
        ``fc_sim.firmware.copter_attitude``) with ``ap_params``, ArduPilot names and units (ATC_*,
        ANGLE_MAX, INS_GYRO_FILTER, MOT_THST_EXPO/SPIN_MIN/SPIN_MAX, SCHED_LOOP_RATE; SIM_WIND_SPD/DIR[/DIR_Z]
        set the steady wind; missing ones take ArduPilot's defaults). Call again with the values
        whenever one of ``copter_attitude.ATTITUDE_PARAMS`` (or the wind) changes; kept over reboots."""
        if law not in ("px4", "ardupilot"):
            raise ValueError(f"unknown attitude law {law!r}")
        self._att_law = law
        self._ap_params = {k: float(v) for k, v in (ap_params or {}).items()}
        self._apply_params()
        self.cs[CS_AP_INIT] = 0.0

    # -- parameters
    def param_names(self) -> list[str]:
        return list(PARAM_SPECS)

    def set_param(self, name: str, value: float) -> tuple[bool, str]:
        """Returns (changed, text for a STATUSTEXT when refused)."""
        text = params.refusal(name, value)
        if text:
            return False, text
        self.params[name] = float(value)
        self._apply_params()
        self._on_mode_change(self.commander.mode, self.commander.mode, self.now_us, retarget=False)
        return True, ""

    # -- time
    @property
    def now_us(self) -> int:
        return int(round(self.k * self.step_us))

    @property
    def t_s(self) -> float:
        return self.k * self.dt_s

    @property
    def scenario_time_s(self) -> float | None:
        return None if self.scenario_k0 is None else (self.k - self.scenario_k0) * self.dt_s

    # -- setpoints (already validated and converted to the paper frame by the MAVLink edge)
    def setpoint_attitude(self, q_paper, thrust_norm: float, type_mask: int) -> None:
        s = self.offboard_sp
        s[SP_KIND] = KIND_ATT
        s[1], s[2], s[3], s[4] = q_paper           # SP_Q
        s[SP_THRUST] = thrust_norm * self.max_thrust_n
        self.offboard_type_mask = type_mask
        self._accepted(KIND_ATT)

    def setpoint_rates(self, rates_flu, thrust_norm: float, type_mask: int) -> None:
        s = self.offboard_sp
        s[SP_KIND] = KIND_RATE
        s[5], s[6], s[7] = rates_flu               # SP_RATE
        s[SP_THRUST] = thrust_norm * self.max_thrust_n
        self.offboard_type_mask = type_mask
        self._accepted(KIND_RATE)

    def setpoint_position(self, pos_paper, vel_paper, yaw_paper: float | None, type_mask: int) -> None:
        """OFFBOARD position target (paper frame), its velocity as feed-forward, its yaw (None: the
        heading now): flown by the position controller, as PX4's offboard trajectory setpoint."""
        s = self.offboard_sp
        s[SP_KIND] = KIND_POS
        s[SP_POS:SP_POS + 3] = pos_paper
        s[SP_VEL:SP_VEL + 3] = vel_paper
        s[SP_YAW] = self.obs[OB_EULER + 2] if yaw_paper is None else yaw_paper
        s[SP_ZVEL] = 0.0
        s[SP_VZ_UP] = 0.0
        self.offboard_type_mask = type_mask
        self._accepted(KIND_POS)

    def setpoint_torque(self, controls_flu, thrust_norm: float) -> None:
        """``controls_flu``: normalised torques −1..1 already in body FLU."""
        s = self.offboard_sp
        s[SP_KIND] = KIND_TORQUE
        p = self.params
        s[SP_TORQUE] = controls_flu[0] * p["SIM_TQ_MAX_R"]
        s[SP_TORQUE + 1] = controls_flu[1] * p["SIM_TQ_MAX_P"]
        s[SP_TORQUE + 2] = controls_flu[2] * p["SIM_TQ_MAX_Y"]
        s[SP_THRUST] = thrust_norm * self.max_thrust_n
        self.offboard_type_mask = 0
        self._accepted(KIND_TORQUE)

    def _accepted(self, kind: int) -> None:
        self.commander.setpoint_accepted(self.now_us, kind)
        if self.commander.mode == MODE_OFFBOARD:
            self._select_control()

    # -- commands
    def request_mode(self, base_mode: int, main: int, sub: int) -> Result:
        return self.commander.request_mode(self.now_us, base_mode, main, sub)

    def request_arm(self, arm: bool, force: bool = False) -> Result:
        return self.commander.request_arm(self.now_us, arm, force)

    def request_takeoff(self, altitude_above_home_m: float | None = None) -> Result:
        if altitude_above_home_m is not None:
            if not (math.isfinite(altitude_above_home_m) and 0.5 <= altitude_above_home_m <= 500.0):
                return Result(MAV_RESULT_DENIED, "Takeoff denied: altitude out of range", SEV_WARNING)
            self._takeoff_alt = altitude_above_home_m
        else:
            self._takeoff_alt = self.params["MIS_TAKEOFF_ALT"]
        return self.commander.request_takeoff(self.now_us)

    def request_land(self) -> Result:
        return self.commander.request_land(self.now_us)

    def request_termination(self) -> Result:
        return self.commander.request_termination(self.now_us)

    def request_rtl(self) -> Result:
        return self.commander.request_rtl(self.now_us)

    # -- mode targets
    def _hold_target_here(self) -> None:
        o = self.obs
        observe_into(self.x, self.P, o)
        s = self.spa
        s[SP_POS:SP_POS + 3] = o[OB_POS:OB_POS + 3]
        s[SP_VEL:SP_VEL + 3] = 0.0
        s[SP_YAW] = o[OB_EULER + 2]
        s[SP_ZVEL] = 0.0
        s[SP_VZ_UP] = 0.0

    def _on_mode_change(self, old, new, now_us, retarget: bool = True) -> None:
        s = self.spa
        if retarget:
            if new == MODE_OFFBOARD and old != MODE_OFFBOARD:
                self._on_engage()
            if new == MODE_HOLD or (new != old and new in (MODE_LAND, MODE_TAKEOFF, MODE_RTL, MODE_POSCTL)):
                if new != old or now_us == 0:
                    self._hold_target_here()
            if new == MODE_TAKEOFF:
                alt = self._takeoff_alt if self._takeoff_alt is not None else self.params["MIS_TAKEOFF_ALT"]
                s[SP_POS + 2] = self.home_pos[2] + alt
                self._takeoff_alt = None
            if new == MODE_RTL:
                landing = self.commander._rtl_landing if hasattr(self, "commander") else False
                if landing:
                    s[SP_POS], s[SP_POS + 1] = self.home_pos[0], self.home_pos[1]
        self._select_control()

    def _on_arm_change(self, armed: bool, now_us: int) -> None:
        if armed:
            self._hold_target_here()
            if self.commander.mode == MODE_TAKEOFF:
                alt = self.params["MIS_TAKEOFF_ALT"] if self._takeoff_alt is None else self._takeoff_alt
                self.spa[SP_POS + 2] = self.home_pos[2] + alt
        self._select_control()

    def _on_engage(self) -> None:
        es = self.scenario.engage_state
        first = self.commander.engage_count == 1
        if self.scenario.time_origin == "engage" and self.scenario_k0 is None:
            self.scenario_k0 = self.k
            self._block = np.zeros((0, DIST_COLS))
            self.commander._say(SEV_INFO, "Scenario time starts (OFFBOARD engaged)")
        if es.enabled and (first or es.apply == "every"):
            motor = None if self.plant.model == "rigid_body" else None
            self.x = self.plant.initial_state(pos_m=es.pos_m, vel_m_s=es.vel_m_s, euler_rad=es.euler_rad,
                                              body_rate_rad_s=es.body_rate_rad_s, motor_speed_rad_s=motor)
            self.cs[CS_INIT] = 0.0
            self.cs[CS_CONTACT] = 0.0
            self.cs[CS_AIR_STEPS] = 1e6
            self.cs[CS_CONTACT_STEPS] = 0.0
            observe_into(self.x, self.P, self.obs)
            self.state_gen += 1
            self.commander._say(SEV_INFO, "Scenario initial state applied")

    def _select_control(self) -> None:
        """The setpoint the inner loops fly, from mode, arming and the targets."""
        c = self.commander if hasattr(self, "commander") else None
        s = self.spa
        if c is None or not c.armed:
            s[SP_KIND] = KIND_OFF
            return
        mode = c.mode
        if mode == MODE_OFFBOARD:
            kind = int(self.offboard_sp[SP_KIND])
            if kind == KIND_OFF:
                s[SP_KIND] = KIND_IDLE
            else:
                s[SP_KIND] = kind
                s[SP_Q:SP_TORQUE + 3] = self.offboard_sp[SP_Q:SP_TORQUE + 3]   # q, rates, thrust, torque
                if kind == KIND_POS:                                          # position, velocity, yaw
                    s[SP_POS:SP_VZ_UP + 1] = self.offboard_sp[SP_POS:SP_VZ_UP + 1]
            return
        p = self.params
        if mode == MODE_HOLD:
            s[SP_KIND] = KIND_IDLE if c.landed else KIND_POS
            s[SP_ZVEL] = 0.0
            s[SP_VZ_UP] = 0.0
        elif mode == MODE_TAKEOFF:
            s[SP_KIND] = KIND_POS
            s[SP_ZVEL] = 0.0
            s[SP_VZ_UP] = p["MPC_TKO_SPEED"]
        elif mode == MODE_LAND or mode == MODE_POSCTL:
            # POSCTL as the offboard-loss failsafe's, without RC: PX4 SIH descends where it is and lands
            # (~0.6 m/s, disarmed 7.1 s after the switch: autopilot_records/px4_sih/sigkill_gcs_watch.json)
            s[SP_KIND] = KIND_IDLE if c.landed else KIND_POS
            s[SP_ZVEL] = 1.0
            s[SP_VEL + 2] = -p["MPC_LAND_SPEED"]
        elif mode == MODE_RTL:
            s[SP_KIND] = KIND_IDLE if c.landed else KIND_POS
            if c._rtl_landing:
                s[SP_POS], s[SP_POS + 1] = self.home_pos[0], self.home_pos[1]
                s[SP_ZVEL] = 1.0
                s[SP_VEL + 2] = -p["MPC_LAND_SPEED"]
            else:
                s[SP_POS], s[SP_POS + 1] = self.home_pos[0], self.home_pos[1]
                s[SP_POS + 2] = max(s[SP_POS + 2], self.home_pos[2] + p["RTL_RETURN_ALT"])
                s[SP_ZVEL] = 0.0
        else:
            s[SP_KIND] = KIND_POS

    # -- stepping
    def _rows(self, n: int) -> np.ndarray:
        if self.scenario_k0 is None:
            if self._pre_rows.shape[0] != n:
                self._pre_rows = np.zeros((n, DIST_COLS))
                self._pre_rows[:, sp.D_WIND:sp.D_WIND + 3] = self.steady_rows_wind
            return self._pre_rows
        ks = self.k - self.scenario_k0
        off = ks - self._block_k0
        if 0 <= off and off + n <= self._block.shape[0]:
            return self._block[off:off + n]
        if n > 1000:
            return self.gen.rows_at(ks, n)
        self._block_k0 = ks
        self._block = self.gen.rows_at(ks, 1000)
        return self._block[0:n]

    def advance(self, n: int) -> int:
        """Fly ``n`` plant steps, then run the mode machine once. Returns the ``FLAG_*`` bits."""
        if n <= 0:
            return 0
        flags = fw_run(self.x, self.P, self.C, self.spa, self.cs, self._rows(n), self.wind, self.work,
                       self._drow, self._u, self.obs, self.dt_s)
        self.k += n
        if flags:
            self.flags_seen |= flags
            if flags & FLAG_TOUCHDOWN:
                self.last_impact_m_s = float(self.cs[CS_IMPACT])
        self._tick(flags)
        return flags

    def _tick(self, flags: int) -> None:
        c = self.commander
        crash = ""
        if flags & FLAG_CRASH_IMPACT:
            crash = f"impact {self.cs[CS_IMPACT]:.1f} m/s"
        elif flags & FLAG_CRASH_TILT:
            crash = "tilt"
        landed0, mode0, armed0, rtl0 = c.landed, c.mode, c.armed, c._rtl_landing
        s = self.spa
        o = self.obs
        takeoff_done = (c.mode == MODE_TAKEOFF and c.armed and not c.landed
                        and abs(o[OB_POS + 2] - s[SP_POS + 2]) < self.fw.takeoff.acceptance_m)
        rtl_home = False
        if c.mode == MODE_RTL and c.armed and not c.landed:
            dx, dy = o[OB_POS] - self.home_pos[0], o[OB_POS + 1] - self.home_pos[1]
            rtl_home = (math.hypot(dx, dy) < self.fw.land.rtl_acceptance_m
                        and o[OB_POS + 2] >= s[SP_POS + 2] - 0.3)
        dt = self.dt_s
        c.update(self.now_us, self.cs[CS_CONTACT_STEPS] * dt, self.cs[CS_AIR_STEPS] * dt, crash,
                 takeoff_done, rtl_home)
        h = self.home_pos                   # the estimate against home (PX4's geofence reads its estimate)
        c.check_geofence(self.now_us, math.hypot(o[OB_POS] - h[0], o[OB_POS + 1] - h[1]), o[OB_POS + 2] - h[2])
        if c.landed != landed0 or c.mode != mode0 or c.armed != armed0 or c._rtl_landing != rtl0:
            if c.mode == MODE_HOLD and c.landed != landed0 and not c.landed:
                self._hold_target_here()
            self._select_control()

    def reboot(self) -> None:
        """MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: back to the boot state (keeps parameters and time)."""
        values = self.params
        k = self.k
        self.__init__(self.plant_cfg, self.fw, self.dist_cfg, self.start, self.scenario, self.system_id)
        self.params.update(params.persistent(values))
        self._apply_params()
        self.k = k
        if not self.start.airborne:             # the start-up checks run again after a reboot
            self.commander.ready_at_us = self.now_us + int(round(self.fw.arming_ready_s * 1e6))
        if self.scenario.time_origin == "boot":
            self.scenario_k0 = k

    # -- outputs
    @property
    def prearm_ok(self) -> bool:
        return self.commander.ready(self.now_us)

    @property
    def estimator_flags(self) -> int:
        """ESTIMATOR_STATUS flags as PX4 SIH reports them (measured): 229 (attitude, vertical velocity
        and position, constant-position mode) during the start-up checks, 1023 (every "good" flag)
        when ready and disarmed, 895 (the same without constant-position mode) when armed."""
        c = self.commander
        if self.now_us < c.ready_at_us:
            return 229
        return 895 if c.armed else 1023

    def pop_events(self) -> list[tuple[int, str]]:
        return self.commander.pop_events()

    @property
    def control_kind(self) -> int:
        """The setpoint kind the loop flies (``KIND_*``)."""
        return int(self.spa[SP_KIND])

    def estimate(self) -> Estimate:
        """The estimate as Python floats (paper frame)."""
        return read_estimate(self.obs)

    @property
    def thrust_n(self) -> float:
        """The collective thrust of the last step, N."""
        return float(self.cs[CS_THRUST])

    def motor_speeds(self) -> tuple[float, ...]:
        return self.plant.motor_speeds(self.x)
