"""fc_sim.firmware with a fake clock: the Commander's mode machine (time passed in as an argument) and
the Autopilot's flights (time = plant steps advanced by the test): offboard gating and timeout,
failsafe actions, arming rules, takeoff, landing, crash, scenario state and time origin, params."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fc_sim import firmware as A
from fc_sim.firmware import (MODE_HOLD, MODE_LAND, MODE_OFFBOARD, MODE_RTL, Autopilot, Commander,
                           EngageStateConfig, ScenarioConfig, StartConfig)
from fc_sim import plant as sp
from fc_sim.plant import PlantConfig
from fc_sim.wind import DisturbanceConfig, StepConfig

ACC, TEMP, DENIED = A.MAV_RESULT_ACCEPTED, A.MAV_RESULT_TEMPORARILY_REJECTED, A.MAV_RESULT_DENIED
S = 1_000_000  # µs


def params(**kw):
    p = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 5.0, "COM_DISARM_LAND": 2.0, "COM_DISARM_PRFLT": 10.0,
         "_LAND_DETECT_T": 0.3}
    p.update(kw)
    return p


def airborne_commander(**kw) -> Commander:
    return Commander(params(**kw), mode=MODE_HOLD, armed=True, airborne=True)


# ---------------------------------------------------------------- Commander (pure, fake clock)
def test_offboard_gating_needs_a_fresh_setpoint():
    c = airborne_commander()
    assert c.request_mode(0, 1, 6, 0).result == TEMP
    c2 = airborne_commander()
    c2.setpoint_accepted(2 * S, A.KIND_ATT)
    assert c2.request_mode(3 * S + 1, 1, 6, 0).result == TEMP                # 1 s + 1 µs old: stale
    assert c2.mode == MODE_HOLD
    c2.setpoint_accepted(4 * S, A.KIND_RATE)
    assert c2.request_mode(4 * S + 500_000, 1, 6, 0).result == ACC
    assert c2.mode == MODE_OFFBOARD and c2.engage_count == 1


@pytest.mark.parametrize("action, mode, armed, status", [
    (A.OBL_HOLD, MODE_HOLD, True, A.MAV_STATE_CRITICAL),
    (A.OBL_POSITION, A.MODE_POSCTL, True, A.MAV_STATE_CRITICAL),   # PX4 SIH, no RC: POSCTL (docs/sitl.md)
    (A.OBL_ALTITUDE, MODE_HOLD, True, A.MAV_STATE_CRITICAL),       # not measured without RC: Hold
    (A.OBL_LAND, MODE_LAND, True, A.MAV_STATE_CRITICAL),
    (A.OBL_RETURN, MODE_RTL, True, A.MAV_STATE_CRITICAL),
    (A.OBL_DISARM, MODE_HOLD, False, A.MAV_STATE_CRITICAL),
    (A.OBL_TERMINATE, MODE_HOLD, False, A.MAV_STATE_EMERGENCY),
])
def test_offboard_loss_failsafe_actions(action, mode, armed, status):
    c = airborne_commander(COM_OBL_RC_ACT=float(action), COM_OF_LOSS_T=0.5)
    c.setpoint_accepted(10 * S, A.KIND_ATT)
    assert c.request_mode(10 * S, 1, 6, 0).ok
    c.update(10 * S + 500_000, 0.0, 5.0)                 # exactly the timeout: still fresh
    assert c.mode == MODE_OFFBOARD and not c.failsafe
    c.update(10 * S + 500_001, 0.0, 5.0)
    assert (c.mode, c.armed, c.system_status) == (mode, armed, status)
    assert any("Failsafe" in t for _s, t in c.pop_events())
    if action == A.OBL_TERMINATE:
        assert c.request_arm(11 * S, True, False).result == DENIED


def _offboard_then_silence(ap: Autopilot, action: int) -> None:
    assert ap.set_param("COM_OBL_RC_ACT", action) == (True, "")
    q = np.array([1.0, 0.0, 0.0, 0.0])
    ap.setpoint_attitude(q, ap.hover_thrust, 7)
    assert ap.request_mode(1, 6, 0).ok
    run(ap, 1.0, each=lambda a: a.setpoint_attitude(q, a.hover_thrust, 7))
    run(ap, 1.05)                                                   # setpoints stop: COM_OF_LOSS_T 1 s


def test_the_offboard_loss_to_posctl_lands_and_shows_offboard_again_disarmed():
    """PX4's default COM_OBL_RC_ACT 0: POSCTL; PX4 SIH without RC descends there and lands, disarms,
    and then shows the mode selected before the failsafe, OFFBOARD, disarmed (the recorded SIGKILL
    flight: POSCTL, ~0.6 m/s down, disarmed 7.1 s after the switch, OFFBOARD after). POSCTL itself
    cannot be asked for (RC)."""
    ap = rigid(airborne=True, pos_m=(0.0, 0.0, 3.0))
    _offboard_then_silence(ap, A.OBL_POSITION)
    c = ap.commander
    assert c.mode == A.MODE_POSCTL and c.failsafe and c.system_status == A.MAV_STATE_CRITICAL
    assert A.mode_name(c.mode) == "POSCTL" and ap.request_mode(1, 3, 0).result == DENIED   # asked: needs RC
    x0, t0, zs = float(ap.obs[0]), ap.t_s, []
    while c.armed and ap.t_s < t0 + 20.0:
        run(ap, 0.1, each=lambda a: zs.append(float(a.obs[2])))
    assert not c.armed and c.landed and not c.crashed, (ap.t_s - t0, ap.obs[2])
    assert 5.5 <= ap.t_s - t0 <= 9.0                                 # 3 m at MPC_LAND_SPEED, COM_DISARM_LAND
    assert abs(ap.obs[0] - x0) < 0.1                                 # straight down
    assert c.mode == MODE_OFFBOARD and not c.failsafe and c.system_status == A.MAV_STATE_STANDBY
    assert c.request_arm(int(ap.t_s * S), True, False).result == DENIED   # OFFBOARD without setpoints


def test_a_request_after_the_failsafe_forgets_the_mode_it_took_the_vehicle_from():
    ap = rigid(airborne=True, pos_m=(0.0, 0.0, 1.5))
    _offboard_then_silence(ap, A.OBL_LAND)
    c = ap.commander
    assert c.mode == MODE_LAND
    assert ap.request_mode(1, 4, 3).ok and ap.request_land().ok      # the user's: HOLD, then LAND
    run(ap, 8.0)
    assert not c.armed and c.landed and c.mode == MODE_HOLD           # a commanded landing: HOLD after


def test_an_offboard_position_target_is_flown_by_the_position_controller():
    ap = rigid(airborne=True, pos_m=(0.0, 0.0, 2.0))
    ap.setpoint_position((1.0, -0.5, 2.5), (0.0, 0.0, 0.0), 0.3, 0)
    assert ap.request_mode(1, 6, 0).ok and ap.control_kind == A.KIND_POS
    run(ap, 8.0, each=lambda a: a.setpoint_position((1.0, -0.5, 2.5), (0.0, 0.0, 0.0), 0.3, 0))
    assert ap.obs[0:3] == pytest.approx((1.0, -0.5, 2.5), abs=0.05)
    assert ap.obs[12] == pytest.approx(0.3, abs=0.02)                # yaw (OB_EULER + 2)
    assert ap.commander.mode == MODE_OFFBOARD and not ap.commander.failsafe


def test_every_accepted_setpoint_keeps_offboard_alive():
    c = airborne_commander()
    c.setpoint_accepted(0, A.KIND_ATT)
    c.request_mode(0, 1, 6, 0)
    for k in range(1, 50):
        c.setpoint_accepted(k * 900_000, A.KIND_ATT)
        c.update(k * 900_000 + 899_999, 0.0, 5.0)
    assert c.mode == MODE_OFFBOARD and not c.failsafe


def test_arming_and_disarming_rules():
    c = airborne_commander()
    assert c.request_arm(0, False, False).result == DENIED            # in air without force
    assert c.request_arm(0, False, True).ok and not c.armed           # 21196
    assert c.request_arm(0, True, False).result == DENIED             # in air, disarmed: not armable
    g = Commander(params(), mode=MODE_HOLD, armed=False, airborne=False)
    assert g.request_mode(0, 1, 4, 6).ok                               # LAND on the ground
    assert g.request_arm(0, True, False).result == DENIED             # not an armable mode
    assert g.request_mode(0, 1, 4, 3).ok
    assert g.request_arm(0, True, False).ok and g.armed
    assert g.request_arm(0, True, False).ok                            # already armed: accepted
    assert g.request_arm(0, False, False).ok and not g.armed          # landed: disarm allowed
    g.setpoint_accepted(0, A.KIND_ATT)
    assert g.request_mode(0, 1, 6, 0).ok
    assert g.request_arm(2 * S, True, False).result == DENIED         # offboard with stale setpoints


def test_mode_requests_validated():
    c = airborne_commander()
    assert c.request_mode(0, 0, 4, 3).result == DENIED                 # no CUSTOM_MODE_ENABLED
    for main in (1, 2, 3, 5, 7):                                       # need RC
        assert c.request_mode(0, 1, main, 0).result == DENIED
    assert c.request_mode(0, 1, 4, 4).result == DENIED                 # mission: none
    assert c.request_mode(0, 1, 4, 9).result == DENIED
    assert c.request_mode(0, 1, 42, 0).result == DENIED
    assert c.mode == MODE_HOLD
    assert c.request_mode(0, 1, 4, 0).ok and c.mode == MODE_HOLD       # AUTO without sub: hold


def test_preflight_auto_disarm_and_landed_disarm():
    g = Commander(params(COM_DISARM_PRFLT=3.0), mode=MODE_HOLD, armed=False, airborne=False)
    g.request_arm(1 * S, True, False)
    g.update(3 * S, 2.0, 0.0)
    assert g.armed
    g.update(4 * S, 3.0, 0.0)
    assert not g.armed


# ---------------------------------------------------------------- Autopilot (firmware + plant)
def run(ap: Autopilot, seconds: float, chunk: int = 10, each=None):
    for _ in range(int(round(seconds / (chunk * ap.dt_s)))):
        if each is not None:
            each(ap)
        ap.advance(chunk)


def rigid(**start) -> Autopilot:
    return Autopilot(PlantConfig(model="rigid_body"), start=StartConfig(**start))


def test_hover_thrust_is_weight_over_max_thrust_and_holds():
    ap = rigid(airborne=True, pos_m=(0.0, 0.0, 2.0))
    assert ap.hover_thrust == pytest.approx(0.74 * 9.81 / (4 * 2.9842e-5 * 350.0 ** 2))
    q = np.array([1.0, 0.0, 0.0, 0.0])
    ap.setpoint_attitude(q, ap.hover_thrust, 7)
    assert ap.request_mode(1, 6, 0).ok
    zs = []
    run(ap, 10.0, each=lambda a: (a.setpoint_attitude(q, a.hover_thrust, 7), zs.append(a.obs[2])))
    assert max(abs(z - 2.0) for z in zs) < 0.01


def test_offboard_timeout_counts_sim_time():
    ap = rigid(airborne=True, pos_m=(0.0, 0.0, 2.0))
    q = np.array([1.0, 0.0, 0.0, 0.0])
    ap.setpoint_attitude(q, ap.hover_thrust, 7)
    assert ap.request_mode(1, 6, 0).ok
    run(ap, 0.5, each=lambda a: a.setpoint_attitude(q, a.hover_thrust, 7))
    t_last = ap.t_s - 0.01
    while ap.commander.mode == MODE_OFFBOARD:
        ap.advance(1)
    assert ap.t_s == pytest.approx(t_last + 1.0 + 0.001, abs=1.5e-3)
    assert ap.commander.mode == MODE_HOLD and ap.commander.failsafe


def test_land_touchdown_and_disarm_in_sim_time():
    ap = rigid(airborne=True, pos_m=(0.0, 0.0, 1.5))
    assert ap.request_land().ok
    states = set()
    run(ap, 6.0, each=lambda a: states.add(a.commander.landed_state))
    c = ap.commander
    assert A.LANDED_LANDING in states and c.landed and not c.armed and not c.crashed
    assert ap.obs[2] == pytest.approx(0.0, abs=1e-6)
    assert ap.last_impact_m_s < 1.0                                     # MPC_LAND_SPEED 0.7 m/s


def test_takeoff_to_mis_takeoff_alt_then_hold():
    ap = rigid()
    run(ap, ap.fw.arming_ready_s)                  # past the PX4-like start-up checks
    assert ap.set_param("MIS_TAKEOFF_ALT", 1.5) == (True, "")
    assert ap.request_takeoff().ok
    assert ap.request_arm(True).ok
    states = []
    run(ap, 5.0, each=lambda a: states.append(a.commander.landed_state))
    assert ap.commander.mode == MODE_HOLD
    assert ap.obs[2] == pytest.approx(1.5, abs=0.2)
    assert states[0] == A.LANDED_ON_GROUND and A.LANDED_TAKEOFF in states and states[-1] == A.LANDED_IN_AIR


def test_crash_on_impact_refuses_arming_until_reboot():
    ap = rigid(airborne=True, pos_m=(0.0, 0.0, 3.0), armed=False)     # falls from 3 m: 7.7 m/s
    run(ap, 1.5)
    c = ap.commander
    assert c.crashed and c.system_status == A.MAV_STATE_EMERGENCY
    assert ap.request_arm(True).result == DENIED
    ap.reboot()
    assert not ap.commander.crashed


def test_crash_on_tilt():
    ap = rigid(airborne=True, pos_m=(0.0, 0.0, 20.0))
    ap.setpoint_torque((0.5, 0.0, 0.0), ap.hover_thrust)
    assert ap.request_mode(1, 6, 0).ok
    run(ap, 2.0, each=lambda a: a.setpoint_torque((0.5, 0.0, 0.0), a.hover_thrust))
    assert ap.commander.crashed and not ap.commander.armed


def test_scenario_state_and_time_origin_at_engage():
    dist = DisturbanceConfig(steps=(StepConfig(axis="x", value=1.0, start_s=2.0, unit="N"),))
    ap = Autopilot(PlantConfig(model="paper"), dist=dist,
                   start=StartConfig(airborne=True, pos_m=(0.0, 0.5, 0.5)),
                   scenario=ScenarioConfig(time_origin="engage", engage_state=EngageStateConfig(enabled=True)))
    run(ap, 3.0)                                                        # no scenario time yet: no gust
    assert ap.scenario_time_s is None and abs(ap.obs[3]) < 1e-9
    ap.setpoint_torque((0.0, 0.0, 0.0), ap.hover_thrust)
    assert ap.request_mode(1, 6, 0).ok
    assert ap.obs[A.OB_EULER] == pytest.approx(0.5)                    # φ(0) = 0.5 at engage
    # hold level with zero torques is not the point: fly with the HOLD controller's idea of hover
    ap.x[6:12] = 0.0
    run(ap, 1.99, chunk=1, each=lambda a: a.setpoint_torque((0.0, 0.0, 0.0), a.hover_thrust))
    assert abs(ap.obs[3]) < 1e-9                                         # before 2 s: no force
    run(ap, 1.0, chunk=1, each=lambda a: a.setpoint_torque((0.0, 0.0, 0.0), a.hover_thrust))
    assert ap.obs[3] == pytest.approx(1.0 / 0.74 * (ap.scenario_time_s - 2.0), rel=0.02)   # a = F/m


def test_parameters_have_effect_and_are_validated():
    ap = rigid(airborne=True, pos_m=(0.0, 0.0, 2.0))
    assert ap.set_param("NOPE", 1.0)[0] is False
    assert ap.set_param("MPC_THR_HOVER", 0.3)[0] is False               # read-only
    assert ap.set_param("COM_OBL_RC_ACT", 9.0)[0] is False              # out of range
    assert ap.set_param("COM_OBL_RC_ACT", 4.5)[0] is False              # integer
    assert ap.set_param("COM_OF_LOSS_T", math.nan)[0] is False
    # PX4's normalised rate gain: the loop's angular-acceleration gain is it × SIM_TQ_MAX_R / Jx
    auth = ap.params["SIM_TQ_MAX_R"] / ap.P[sp.P_JX]
    assert ap.params["MC_ROLLRATE_P"] * auth == pytest.approx(ap.C[A.C_RATE_P])
    assert ap.params["SIM_RATE_BW_R"] == pytest.approx(ap.C[A.C_RATE_P])
    assert ap.set_param("MC_ROLLRATE_P", 0.12) == (True, "")
    assert ap.C[A.C_RATE_P] == pytest.approx(0.12 * auth) and ap.params["SIM_RATE_BW_R"] == pytest.approx(0.12 * auth)
    assert ap.set_param("SIM_RATE_BW_R", 5.0)[0] is False               # read-only, derived
    assert ap.set_param("SIM_WIND_E", 3.0) == (True, "")
    assert tuple(ap.wind) == (0.0, -3.0, -0.0)                          # NED east = paper −y
    assert ap.set_param("SIM_TQ_MAX_R", 0.5) == (True, "")
    ap.setpoint_torque((1.0, 0.0, 0.0), 0.5)
    assert ap.offboard_sp[A.SP_TORQUE] == 0.5


def test_flight_termination_stops_motors_in_the_air():
    ap = rigid(airborne=True, pos_m=(0.0, 0.0, 5.0))
    assert ap.request_termination().ok
    c = ap.commander
    assert not c.armed and c.terminated and c.system_status == A.MAV_STATE_EMERGENCY
    assert ap.control_kind == A.KIND_OFF
    run(ap, 0.5)
    assert ap.obs[5] < -4.0                                              # falling
    assert ap.request_arm(True).result == DENIED


# ---------------------------------------------------------------- the geofence (PX4's GF_*)
def _fenced(action: int, **kw) -> Commander:
    c = airborne_commander(**{"GF_ACTION": float(action), "GF_MAX_HOR_DIST": 2.0, "GF_MAX_VER_DIST": 0.0, **kw})
    c.setpoint_accepted(10 * S, A.KIND_ATT)
    assert c.request_mode(10 * S, 1, 6, 0).ok
    c.pop_events()
    return c


@pytest.mark.parametrize("action, mode, armed, status", [
    (A.GF_WARN, MODE_OFFBOARD, True, A.MAV_STATE_ACTIVE),
    (A.GF_HOLD, MODE_HOLD, True, A.MAV_STATE_CRITICAL),
    (A.GF_RETURN, MODE_RTL, True, A.MAV_STATE_CRITICAL),
    (A.GF_LAND, MODE_LAND, True, A.MAV_STATE_CRITICAL),
    (A.GF_TERMINATE, MODE_HOLD, False, A.MAV_STATE_EMERGENCY),
])
def test_the_geofence_acts_once_on_leaving_it(action, mode, armed, status):
    c = _fenced(action)
    c.check_geofence(10 * S, 1.99, 30.0)                 # inside (no vertical limit)
    assert (c.mode, c.pop_events(), c.geofence_breaches) == (MODE_OFFBOARD, [], 0)
    c.check_geofence(10 * S + 10_000, 2.01, 1.0)
    assert (c.mode, c.armed, c.system_status) == (mode, armed, status)
    texts = [t for _s, t in c.pop_events()]
    assert texts[0] == "Maximum distance from home reached (2.00000)", texts
    assert f"Failsafe: geofence breached, action {A.GF_NAMES[action]}" in texts, texts
    assert c.geofence_breached and c.geofence_breaches == 1
    if action == A.GF_TERMINATE:
        assert c.terminated and c.request_arm(11 * S, True, False).result == DENIED
        return
    # still outside: no second action (the pilot may take it back, as PX4 lets a user take over), and
    # the navigator's warning again only 5 s after the last
    c.setpoint_accepted(10 * S + 20_000, A.KIND_ATT)
    assert c.request_mode(10 * S + 20_000, 1, 6, 0).ok
    c.pop_events()
    c.check_geofence(14 * S, 2.5, 1.0)
    assert c.mode == MODE_OFFBOARD and c.pop_events() == [] and c.geofence_breaches == 1
    c.setpoint_accepted(15 * S, A.KIND_ATT)
    c.check_geofence(15 * S + 10_000, 2.5, 1.0)
    assert [t for _s, t in c.pop_events()] == ["Maximum distance from home reached (2.00000)"]
    # back inside, then out again: acted on again
    c.check_geofence(15 * S + 20_000, 1.5, 1.0)
    assert not c.geofence_breached
    c.check_geofence(15 * S + 30_000, 2.2, 1.0)
    assert c.geofence_breaches == 2 and c.mode == mode


def test_the_geofence_height_limit_none_when_off_landed_or_already_returning():
    c = _fenced(A.GF_HOLD, GF_MAX_VER_DIST=3.0)
    c.check_geofence(10 * S, 0.0, 3.2)
    assert c.mode == MODE_HOLD
    assert [t for _s, t in c.pop_events()][0] == "Maximum altitude above home reached (3.00000)"
    off = _fenced(A.GF_NONE)                             # GF_ACTION 0: no check at all
    off.check_geofence(10 * S, 50.0, 50.0)
    assert off.mode == MODE_OFFBOARD and off.pop_events() == [] and not off.geofence_breached
    ground = Commander(params(GF_ACTION=2.0, GF_MAX_HOR_DIST=2.0, GF_MAX_VER_DIST=0.0), mode=MODE_HOLD,
                       armed=False, airborne=False)
    ground.check_geofence(0, 5.0, 0.0)                   # disarmed on the ground: nothing to do
    assert ground.pop_events() == [] and ground.geofence_breaches == 0
    rtl = _fenced(A.GF_HOLD)
    assert rtl.request_rtl(10 * S).ok
    rtl.pop_events()
    rtl.check_geofence(11 * S, 2.5, 3.0)                 # already returning: RTL kept, said so
    assert rtl.mode == MODE_RTL
    assert "Failsafe: geofence breached, action Hold (already RTL)" in [t for _s, t in rtl.pop_events()]


def test_the_geofence_holds_the_vehicle_where_it_left_it():
    ap = rigid(airborne=True, pos_m=(0.0, 0.0, 2.0))
    assert ap.set_param("GF_MAX_HOR_DIST", 1.0) == (True, "")
    assert ap.params["GF_ACTION"] == A.GF_HOLD                      # PX4's default, as recorded
    q = np.array([math.cos(0.05), 0.0, math.sin(0.05), 0.0])        # pitched 0.1 rad: drifts along x
    ap.setpoint_attitude(q, ap.hover_thrust / math.cos(0.1), 7)
    assert ap.request_mode(1, 6, 0).ok
    c = ap.commander
    t_out = None
    while t_out is None or ap.t_s < t_out + 8.0:
        if c.mode == MODE_OFFBOARD:
            ap.setpoint_attitude(q, ap.hover_thrust / math.cos(0.1), 7)
        ap.advance(10)
        if t_out is None and math.hypot(ap.obs[0], ap.obs[1]) > 1.0:
            t_out = ap.t_s
        assert ap.t_s < 20.0, "never left the fence"
    assert c.mode == MODE_HOLD and c.geofence_breaches == 1
    assert math.hypot(ap.obs[0], ap.obs[1]) == pytest.approx(1.0, abs=0.1)  # held where it crossed
    assert abs(ap.obs[3]) < 0.02 and abs(ap.obs[2] - 2.0) < 0.1     # stopped, at its height
    assert not ap.set_param("GF_ACTION", 6)[0] and not ap.set_param("GF_MAX_HOR_DIST", -1.0)[0]


# ---------------------------------------------------------------- Shepperd's conversion, shared
def _shepperd_inline(r00, r01, r02, r10, r11, r12, r20, r21, r22):
    """Shepperd's method as the sim's position controller and the companion's allocation each wrote it
    inline (the reference for bit identity with fc_common.frames.quat_from_rotation)."""
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, qx, qy, qz = 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        w, qx, qy, qz = (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        w, qx, qy, qz = (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        w, qx, qy, qz = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s
    if w < 0.0:
        w, qx, qy, qz = -w, -qx, -qy, -qz
    return (w, qx, qy, qz)


def _bodyz_inline(zx, zy, zz, yaw):
    """The sim's bodyzToAttitude with Shepperd inline (unit z in)."""
    ycx, ycy = -math.sin(yaw), math.cos(yaw)
    xbx, xby, xbz = ycy * zz, -ycx * zz, ycx * zy - ycy * zx
    n = math.sqrt(xbx * xbx + xby * xby + xbz * xbz)
    if n < 1e-9:
        xbx, xby, xbz, n = 0.0, 0.0, 1.0, 1.0
    xbx, xby, xbz = xbx / n, xby / n, xbz / n
    ybx, yby, ybz = zy * xbz - zz * xby, zz * xbx - zx * xbz, zx * xby - zy * xbx
    return _shepperd_inline(xbx, ybx, zx, xby, yby, zy, xbz, ybz, zz)


def _companion_bodyz_inline(zx, zy, zz, yaw_rad):
    """The companion's bodyz_to_attitude (fc_companion.control.allocation) with Shepperd inline."""
    n = math.sqrt(zx * zx + zy * zy + zz * zz)
    zx, zy, zz = zx / n, zy / n, zz / n
    ycx, ycy = -math.sin(yaw_rad), math.cos(yaw_rad)
    xbx, xby, xbz = ycy * zz, -ycx * zz, ycx * zy - ycy * zx
    n = math.sqrt(xbx * xbx + xby * xby + xbz * xbz)
    if n < 1e-9:
        xbx, xby, xbz, n = 0.0, 0.0, 1.0, 1.0
    xbx, xby, xbz = xbx / n, xby / n, xbz / n
    ybx, yby, ybz = zy * xbz - zz * xby, zz * xbx - zx * xbz, zx * xby - zy * xbx
    return _shepperd_inline(xbx, ybx, zx, xby, yby, zy, xbz, ybz, zz)


def _rotations(rng, n):
    """Rotation matrices of random unit quaternions, of rotations by angles near π (every branch of
    Shepperd's method), and the exact half turns about the axes."""
    qs = list(rng.standard_normal((n, 4)))
    axes = rng.standard_normal((n, 3))
    angles = math.pi - np.abs(rng.standard_normal(n)) * 10.0 ** rng.integers(-12, 0, n)
    qs += [np.array([math.cos(a / 2), *(math.sin(a / 2) * ax / np.linalg.norm(ax))]) for a, ax in zip(angles, axes)]
    qs += [np.array(q, dtype=float) for q in ((1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1))]
    for q in qs:
        w, x, y, z = (float(c) for c in q / np.linalg.norm(q))
        yield (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
               2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
               2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


def _bits(q) -> bytes:
    import struct
    return struct.pack("<4d", *q)


def test_shepperd_in_frames_is_bit_identical_to_the_inline_formula_in_python_and_numba():
    import numba

    from fc_common import frames
    compiled = numba.njit(error_model="numpy")(frames.quat_from_rotation)
    inline = numba.njit(error_model="numpy")(_shepperd_inline)
    rng = np.random.default_rng(11)
    branches = set()
    for r in _rotations(rng, 20000):
        ref = _shepperd_inline(*r)
        assert _bits(frames.quat_from_rotation(*r)) == _bits(ref), r
        assert _bits(compiled(*r)) == _bits(inline(*r)) == _bits(ref), r
        tr = r[0] + r[4] + r[8]
        branches.add(0 if tr > 0.0 else 1 if r[0] > r[4] and r[0] > r[8] else 2 if r[4] > r[8] else 3)
    assert branches == {0, 1, 2, 3}


def test_bodyz_to_attitude_of_the_sim_and_the_companion_bit_identical_to_shepperd_inline():
    from fc_companion.control.allocation import bodyz_to_attitude as companion
    from fc_sim.firmware.position_control import bodyz_to_attitude as sim
    rng = np.random.default_rng(5)
    z = rng.standard_normal((20000, 3))
    z[:, 2] = np.abs(z[:, 2]) * rng.choice([1.0, 1e-3, 1e-9], 20000)       # up, near horizontal, horizontal
    for (zx, zy, zz), yaw in zip(z / np.linalg.norm(z, axis=1)[:, None], rng.uniform(-4.0, 4.0, 20000)):
        zx, zy, zz, yaw = float(zx), float(zy), float(zz), float(yaw)
        ref = _bodyz_inline(zx, zy, zz, yaw)
        assert _bits(sim(zx, zy, zz, yaw)) == _bits(ref)
        assert _bits(companion(zx, zy, zz, yaw)) == _bits(_companion_bodyz_inline(zx, zy, zz, yaw))
        assert _bits(companion(3.0 * zx, 3.0 * zy, 3.0 * zz, yaw)) == _bits(_companion_bodyz_inline(3.0 * zx, 3.0 * zy,
                                                                                                   3.0 * zz, yaw))


# ---------------------------------------------------------------- boundaries of the firmware
def test_numba_cache_guard_drops_the_firmware_kernels_when_a_file_compiled_into_them_changes(tmp_path, monkeypatch):
    from fc_sim import numba_cache
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    root = tmp_path / "fc_sim"
    (root / "firmware" / "__pycache__").mkdir(parents=True)
    (tmp_path / "fc_common").mkdir()
    (tmp_path / "fc_common" / "frames.py").write_text("# frames\n")
    (root / "plant.py").write_text("# plant v1\n")
    (root / "firmware" / "loop.py").write_text("# loop\n")
    entry = root / "firmware" / "__pycache__" / "loop.fw_run-30.py311.nbi"

    def cached():
        entry.write_bytes(b"index")
        return entry

    cached()
    assert numba_cache.guard(root, numba_cache.GUARDED[:1]) == [entry]          # no digest kept yet
    cached()
    assert numba_cache.guard(root, numba_cache.GUARDED[:1]) == [] and entry.exists()
    for changed in (root / "plant.py", root / "firmware" / "loop.py", tmp_path / "fc_common" / "frames.py"):
        changed.write_text(changed.read_text() + "# edited\n")
        assert numba_cache.guard(root, numba_cache.GUARDED[:1]) == [entry] and not entry.exists(), changed
        cached()
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))              # numba's own folder then
    user = numba_cache.cache_dir(root / "firmware")
    assert user.parent == tmp_path / "numba" and user.name.startswith("firmware_")
    user.mkdir(parents=True)
    (user / "loop.fw_run-30.py311.nbc").write_bytes(b"code")
    assert numba_cache.guard(root, numba_cache.GUARDED[:1]) == [user / "loop.fw_run-30.py311.nbc"]


def test_dynamics_touch_no_clock_file_socket_and_the_mavlink_edge_reads_no_offsets():
    """plant.py, wind.py and firmware/ import nothing that reads a clock, a file or a socket; no module
    of fc_sim/mavlink/ indexes the firmware's arrays by their offsets (SP_*, C_*, CS_*, OB_*)."""
    import ast
    import re
    from pathlib import Path
    root = Path(A.__file__).resolve().parents[1]
    dynamics = [root / "plant.py", root / "wind.py", *sorted((root / "firmware").glob("*.py"))]
    banned = {"time", "os", "socket", "select", "pathlib", "subprocess", "shutil", "tempfile", "io", "signal"}
    for path in dynamics:
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                names = {(node.module or "").split(".")[0]}
            else:
                names = set()
            assert not names & banned, (path.name, names & banned)
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
                assert node.func.id != "open", path.name
    offsets = re.compile(r"\b(SP|C|CS|OB)_[A-Z]")
    for path in sorted((root / "mavlink").glob("*.py")):
        hits = [ln for ln in path.read_text().splitlines() if offsets.search(ln)]
        assert not hits, (path.name, hits[:3])


def test_every_file_the_numba_cache_guards_exists():
    """A misspelt dependency would be hashed as nothing and never drop a stale kernel."""
    from pathlib import Path

    import fc_companion
    from fc_sim import numba_cache
    for root, groups in ((numba_cache.ROOT, numba_cache.GUARDED),
                         (Path(fc_companion.__file__).resolve().parent, fc_companion.NUMBA_GUARDED)):
        for folder, _entries, deps in groups:
            assert (root / folder).is_dir(), (root, folder)
            for pattern in deps:
                assert list(root.glob(pattern)), (root, pattern)
