"""The daemon's lifecycle and failsafes with a fake clock and a scripted autopilot (no sockets)."""
import dataclasses
import math
import os
import signal

import pytest

from fc_common.frames import quat_ned_to_paper, quat_to_euler
from fc_common.mav import mavlink2 as M
from fc_common.schema import load_mapping
from fc_companion.config import CompanionConfig
from fc_companion.daemon import Daemon, Phase
from fc_companion.link import MavLink
from fc_companion.datatypes import Command, ControlDiagnostics

from fc_common.modes import px4_custom_mode
from fc_testbed.fake_autopilot import HOLD, LAND, OFFBOARD, FakeAutopilot, FakeClock, FakeTransport

ZERO6 = (0.0,) * 6


class StubController:
    """Hover thrust, level attitude; counts resets; can be told to emit NaN or raise."""

    name = "stub"
    mpc_failures = 0

    def __init__(self, thrust_n=0.74 * 9.81):
        self.thrust_n = thrust_n
        self.resets = 0
        self.calls = 0
        self.nan = False
        self.raise_exc = False

    def reset(self):
        self.resets += 1

    def update(self, t, state, ref):
        self.calls += 1
        if self.raise_exc:
            raise RuntimeError("boom")
        thrust = math.nan if self.nan else self.thrust_n
        diag = ControlDiagnostics(ZERO6, ZERO6, ZERO6, ZERO6, ZERO6)
        return Command(t, thrust, (0.1, -0.05, 0.2), (0.3, -0.2, 0.1), (0.01, -0.02, 0.003), (0, 0, 0), diag)


def make(overrides=None, controller=None, autopilot=None, key_file=""):
    base = {"trajectory": {"kind": "hover", "duration_s": 1.0, "hover": {"pos_m": [0, 0, 1]}},
            "loop": {"rate_hz": 100, "calibrate_timer_s": 0.0}, "mission": {"ready_hold_s": 0.0},
            # the delivered rate measured over 0.2 s (a start-up waits for one window of it)
            "link": {"stream_rate_window_s": 0.2}}
    for k, v in (overrides or {}).items():
        base.setdefault(k, {}).update(v) if isinstance(v, dict) else base.__setitem__(k, v)
    cfg = load_mapping(CompanionConfig, base, "test.yaml")
    ap = autopilot or FakeAutopilot()
    clock = FakeClock()
    link = MavLink("udpin:fake", cfg.link.source_system, cfg.link.source_component, key_file, clock=clock,
                   transport=FakeTransport(ap))
    d = Daemon(cfg, link=link, clock=clock, controller=controller or StubController())
    return d, ap, clock


def fly(d, ap, clock, seconds, odometry=True, heartbeat=True, pos=(0.0, 0.0, 1.0), stop_on_exit=True):
    for _ in range(int(round(seconds * 100))):
        clock.advance(0.01)
        ap.t_ms += 10
        if heartbeat and (ap.t_ms % 500 == 0 or ap.t_ms == 10):    # at once, then at 2 Hz
            ap.heartbeat()
            ap.status()
        if odometry:
            ap.odometry(ap.t_ms, pos)
        d.tick(clock())
        if stop_on_exit and d.exit_code is not None:
            return


def setpoints(ap):
    return ap.of_type("SET_ATTITUDE_TARGET") + ap.of_type("SET_ACTUATOR_CONTROL_TARGET")


def test_airborne_lifecycle_engages_offboard_flies_and_lands():
    d, ap, clock = make()
    ap.heartbeat()
    fly(d, ap, clock, 0.3)
    assert d.phase in (Phase.PREPARE, Phase.STREAM)
    # streams asked for with SET_MESSAGE_INTERVAL at the control rate, hover thrust read
    intervals = {int(m.param1): m.param2 for m in ap.commands(M.MAV_CMD_SET_MESSAGE_INTERVAL)}
    assert intervals[M.MAVLINK_MSG_ID_ODOMETRY] == pytest.approx(10_000)
    assert ap.of_type("PARAM_REQUEST_READ")
    fly(d, ap, clock, 0.7)
    # setpoints streamed before the mode switch, as PX4 wants
    modes = ap.commands(M.MAV_CMD_DO_SET_MODE)
    assert modes and int(modes[0].param2) == 6
    first_mode_t = ap.received.index(modes[0])
    assert len([m for m in ap.received[:first_mode_t] if m.get_type() == "SET_ATTITUDE_TARGET"]) >= 40
    assert d.phase == Phase.FLY and d.controller.resets == 1
    fly(d, ap, clock, 1.2)
    # trajectory done → LAND requested; the fake lands and disarms
    assert ap.custom_mode == LAND and d.phase == Phase.LAND
    ap.armed = False
    fly(d, ap, clock, 1.0)
    assert d.exit_code == 0, d.exit_reason
    s = d.summary()
    assert s["flight"]["ticks"] >= 95 and s["counters"]["setpoints_sent"] > 100


def _engaged_without_a_heartbeat_since():
    """Fly to the engage; from the mode switch on no heartbeat: the flight started on the ACK."""
    d, ap, clock = make()
    ap.heartbeat()
    while d.phase != Phase.ENGAGE and d.exit_code is None:
        fly(d, ap, clock, 0.01)
    while d.phase != Phase.FLY and d.exit_code is None:
        fly(d, ap, clock, 0.01, heartbeat=False)
    assert d.phase == Phase.FLY and ap.custom_mode == OFFBOARD
    return d, ap, clock


def _old_mode_heartbeat(ap):
    ap.custom_mode = HOLD                      # sent before the switch, delivered after its ACK
    ap.heartbeat()
    ap.custom_mode = OFFBOARD


def test_a_heartbeat_older_than_the_engage_ack_does_not_end_the_flight():
    """A link that reorders brings a heartbeat sent before the mode switch after its ACK: the flight
    goes on, and once a heartbeat shows OFFBOARD, leaving it is leaving it."""
    d, ap, clock = _engaged_without_a_heartbeat_since()
    _old_mode_heartbeat(ap)
    fly(d, ap, clock, 0.2, heartbeat=False)
    assert d.phase == Phase.FLY and d.exit_code is None
    ap.heartbeat()                             # OFFBOARD shown
    fly(d, ap, clock, 0.2, heartbeat=False)
    assert d.phase == Phase.FLY and d.exit_code is None
    ap.custom_mode = HOLD                      # now a pilot's (or a ground station's) switch
    ap.heartbeat()
    fly(d, ap, clock, 0.3, heartbeat=False)
    assert d.exit_code is not None and "taken out of control mode" in d.exit_reason, d.exit_reason


def test_a_mode_switch_that_did_not_take_ends_the_flight_at_the_second_heartbeat():
    d, ap, clock = _engaged_without_a_heartbeat_since()
    _old_mode_heartbeat(ap)
    fly(d, ap, clock, 0.2, heartbeat=False)
    assert d.exit_code is None
    _old_mode_heartbeat(ap)
    fly(d, ap, clock, 0.3, heartbeat=False)
    assert d.exit_code is not None and "taken out of control mode" in d.exit_reason, d.exit_reason


def test_summary_reports_cpu_time_per_tick_of_the_flight():
    """The loop summary's CPU time per tick: the process's CPU (all threads) from the flight's first
    recorded tick to its last, over the ticks between; present, positive, user + system (+ children),
    and no more than the wall time per tick times the process's threads (no timing threshold)."""
    d, ap, clock = make()
    ap.heartbeat()
    fly(d, ap, clock, 3.0)
    s = d.summary()
    cpu = s["loop"]["cpu_per_tick_us"]
    assert cpu is not None, s["loop"]
    assert cpu["ticks"] == len(d.records.track) - 1 >= 90
    assert cpu["total"] > 0 and cpu["user"] >= 0 and cpu["system"] >= 0 and cpu["children"] >= 0
    assert cpu["total"] == pytest.approx(cpu["user"] + cpu["system"] + cpu["children"])
    assert cpu["cpu_s"] == pytest.approx(cpu["total"] * cpu["ticks"] / 1e6)
    assert cpu["wall_per_tick_us"] > 0 and cpu["threads"] >= 1
    assert cpu["total"] <= cpu["wall_per_tick_us"] * cpu["threads"], cpu
    assert 0 < cpu["cpu_fraction"] <= cpu["threads"]


def test_cpu_per_tick_needs_two_ticks():
    from fc_companion.runtime.records import Records
    r = Records()
    assert r.cpu_per_tick() is None and r.loop_summary()["cpu_per_tick_us"] is None
    r._cpu_mark()
    assert r.cpu_per_tick() is None
    r._cpu_mark()
    assert r.cpu_per_tick()["ticks"] == 1


def test_setpoints_echo_state_stamp_and_encode_frames():
    d, ap, clock = make({"loop": {"lockstep": True}})
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    assert d.phase == Phase.FLY
    sp = ap.of_type("SET_ATTITUDE_TARGET")[-1]
    assert sp.time_boot_ms == ap.t_ms                      # lockstep echo
    assert sp.type_mask == 0b111 and sp.target_system == 1 and sp.target_component == 1
    roll, pitch, yaw = quat_to_euler(quat_ned_to_paper(tuple(sp.q)))
    assert (roll, pitch, yaw) == pytest.approx((0.1, -0.05, 0.2), abs=1e-6)   # paper frame out again
    assert sp.thrust == pytest.approx(0.5, abs=1e-6)       # m·g at MPC_THR_HOVER = 0.5


def test_lockstep_engage_reaches_the_sim_before_the_echo_it_steps_on():
    """Lockstep: the tick's housekeeping goes before its echo, so the mode switch reaches the sim while
    it holds the state the command was sent with (the trajectory's time 0), and the ACK, read with
    the next state, starts the flight on that tick: the controller's setpoint answers that state.
    (Setpoint first, the sim stepped before or after reading the command, and the first controlled
    tick came one or two states after the switch, as the datagrams happened to be scheduled.)"""
    d, ap, clock = make({"loop": {"lockstep": True}})
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    assert d.phase == Phase.FLY
    mode_cmd = ap.commands(M.MAV_CMD_DO_SET_MODE)[0]
    i = ap.received.index(mode_cmd)
    before = [m for m in ap.received[:i] if m.get_type() == "SET_ATTITUDE_TARGET"]
    after = [m for m in ap.received[i + 1:] if m.get_type() == "SET_ATTITUDE_TARGET"]
    k = d.mission.engage_stamp_ms
    assert before[-1].time_boot_ms == k - 10 and after[0].time_boot_ms == k
    level = quat_to_euler(quat_ned_to_paper(tuple(after[0].q)))
    first = quat_to_euler(quat_ned_to_paper(tuple(after[1].q)))
    assert level == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)        # the engage's state: level hover
    assert after[1].time_boot_ms == k + 10 and first == pytest.approx((0.1, -0.05, 0.2), abs=1e-6)


@pytest.mark.parametrize("hover,thrust_n,expected", [(0.4, 0.74 * 9.81, 0.4), (0.4, 0.74 * 9.81 * 2, 0.8),
                                                     (0.6, 0.74 * 9.81 * 2, 1.0), (0.5, 0.0, 0.0)])
def test_thrust_normalisation(hover, thrust_n, expected):
    d, ap, clock = make()
    d.hover_thrust = hover
    assert d.thrust_norm(thrust_n) == pytest.approx(expected)


def test_rates_and_torque_modes_encode_frd():
    ap = FakeAutopilot()
    ap.params.update({"SIM_RATE_BW_R": 100.0, "SIM_RATE_BW_P": 100.0, "SIM_RATE_BW_Y": 40.0})
    d, ap, clock = make({"output": {"mode": "rates"}}, autopilot=ap)
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    sp = ap.of_type("SET_ATTITUDE_TARGET")[-1]
    assert sp.type_mask == 128
    assert (sp.body_roll_rate, sp.body_pitch_rate, sp.body_yaw_rate) == pytest.approx((0.3, 0.2, -0.1))
    ap2 = FakeAutopilot()
    ap2.params.update({"SIM_TQ_MAX_R": 0.2, "SIM_TQ_MAX_P": 0.2, "SIM_TQ_MAX_Y": 0.03})
    d2, ap2, clock2 = make({"output": {"mode": "torque"}}, autopilot=ap2)
    ap2.heartbeat()
    fly(d2, ap2, clock2, 1.5)
    act = ap2.of_type("SET_ACTUATOR_CONTROL_TARGET")[-1]
    assert list(act.controls[:3]) == pytest.approx([0.01 / 0.2, 0.02 / 0.2, -0.003 / 0.03], abs=1e-6)
    assert act.controls[3] == pytest.approx(0.5, abs=1e-6)


def test_missing_parameters_fall_back_to_config():
    d, ap, clock = make({"output": {"mode": "rates"}})        # the fake has no MC_*RATE_P
    ap.heartbeat()
    fly(d, ap, clock, 4.0)
    assert d.phase in (Phase.FLY, Phase.LAND) and d.history


def test_optional_parameters_are_waited_for_on_our_clock():
    """The optional parameters' wait (mission.param_timeout_s) is on our clock: asked before the first
    stamped message, the mission's clock then jumping to the autopilot's uptime (60 s), the hover
    thrust answered to its second request is read, not given up for the configured value."""
    ap = FakeAutopilot()
    ap.custom_mode, ap.armed = HOLD, False
    ap.landed = M.MAV_LANDED_STATE_ON_GROUND
    value = ap.params.pop("MPC_THR_HOVER")
    d, ap, clock = make({"mission": {"param_timeout_s": 1.0}}, autopilot=ap)
    ap.t_ms = 60_000
    ap.heartbeat()
    fly(d, ap, clock, 0.03, odometry=False)             # connect, prepare: the parameters asked
    assert d.phase == Phase.PREPARE and [m for m in ap.of_type("PARAM_REQUEST_READ") if m.param_id == "MPC_THR_HOVER"]
    fly(d, ap, clock, 0.3)                              # the stamps in: the mission's clock jumps
    ap.params["MPC_THR_HOVER"] = value
    fly(d, ap, clock, 1.0)
    assert d.view.params.get("MPC_THR_HOVER") == pytest.approx(value) and not d.params.missing(), d.params.missing()
    assert "MPC_THR_HOVER" not in d.params._given_up


def test_startup_timeout_counts_from_the_first_heartbeat_across_the_clock_sync():
    """An autopilot up for 10 min whose first message is its heartbeat (ArduPilot streams nothing
    else until asked): the start-up's timeout (mission.startup_timeout_s, 180 s) counts from that
    heartbeat as an age, not across the mission clock's jump to the autopilot's uptime at the first
    stamp (which ended the start-up at once: "not ready within 180 s")."""
    ap = FakeAutopilot()
    ap.custom_mode, ap.armed = HOLD, False
    ap.landed = M.MAV_LANDED_STATE_ON_GROUND
    d, ap, clock = make(autopilot=ap)
    ap.t_ms = 600_000
    ap.heartbeat()
    fly(d, ap, clock, 0.03, odometry=False)
    assert d.phase == Phase.PREPARE
    fly(d, ap, clock, 1.5)
    assert d.exit_code is None and d.phase not in (Phase.CONNECT, Phase.PREPARE), (d.phase, d.exit_reason)


def test_offboard_refused_exits_1_with_reason():
    ap = FakeAutopilot()
    ap.ack_results[M.MAV_CMD_DO_SET_MODE] = M.MAV_RESULT_DENIED
    d, ap, clock = make(autopilot=ap)
    ap.heartbeat()
    fly(d, ap, clock, 2.0)
    assert d.exit_code == 1 and "refused" in d.exit_reason and "DENIED" in d.exit_reason


def test_on_ground_arms_and_takes_off():
    ap = FakeAutopilot()
    ap.armed, ap.landed = False, M.MAV_LANDED_STATE_ON_GROUND
    d, ap, clock = make(autopilot=ap)
    ap.heartbeat()
    fly(d, ap, clock, 0.5, pos=(0, 0, 0))
    assert ap.commands(M.MAV_CMD_COMPONENT_ARM_DISARM) and ap.armed
    fly(d, ap, clock, 0.2, pos=(0, 0, 0))
    assert d.phase == Phase.TAKEOFF and ap.commands(M.MAV_CMD_NAV_TAKEOFF)
    assert [m for m in ap.of_type("PARAM_SET") if m.param_id == "MIS_TAKEOFF_ALT"]
    ap.landed = M.MAV_LANDED_STATE_IN_AIR
    fly(d, ap, clock, 0.3, pos=(0, 0, 1.0))
    assert d.phase in (Phase.STREAM, Phase.ENGAGE, Phase.FLY)


def test_arming_refused_reports_statustext():
    ap = FakeAutopilot()
    ap.armed, ap.landed = False, M.MAV_LANDED_STATE_ON_GROUND
    ap.ack_results[M.MAV_CMD_COMPONENT_ARM_DISARM] = M.MAV_RESULT_DENIED
    d, ap, clock = make(autopilot=ap)
    ap.heartbeat()
    ap.send(ap.mav.statustext_encode(M.MAV_SEVERITY_CRITICAL, b"Arming denied: not level"))
    fly(d, ap, clock, 1.0, pos=(0, 0, 0))
    assert d.exit_code == 1 and "arming refused" in d.exit_reason


def test_phase_lock_ticks_on_each_state_its_arrival_a_period_after_the_last_trigger():
    """Phase lock judges a new state by its arrival against what triggered the last tick, not against
    when that tick ran: a wake-up 2.1 ms late at 250 Hz is followed at once by the next state's tick
    (arrived on time), where judging by the late run would skip it; a second state arriving just after
    the first (a burst) is still no tick of its own, and without any state the deadline ticks."""
    d, ap, clock = make({"loop": {"rate_hz": 250}})
    ap.heartbeat()
    fly(d, ap, clock, 0.05)
    assert d.view.sample is not None and d.clock_rate == pytest.approx(1.0)
    period = 0.004
    t0 = clock() + 1.0

    def due(rx_s, run_s, events=("state",)):
        d.view.sample = dataclasses.replace(d.view.sample, rx_s=rx_s)
        return d._control_due(d.now(run_s), run_s, list(events))

    assert due(t0, t0 + 0.0001) == t0                            # on time
    assert due(t0 + period, t0 + period + 0.0021) == t0 + period  # woken 2.1 ms late: the state's tick
    assert due(t0 + 2 * period, t0 + 2 * period) == t0 + 2 * period   # the next state on time: a tick
    assert due(t0 + 2 * period + 0.0005, t0 + 2 * period + 0.0006) is None   # a burst: no second tick
    assert due(t0 + 2 * period, t0 + 3.4 * period, ()) is None   # no state: not before 1.5 periods
    assert due(t0 + 2 * period, t0 + 3.6 * period, ()) == pytest.approx(t0 + 3.5 * period)  # the deadline's


def test_stale_state_level_hover_then_hold():
    d, ap, clock = make({"trajectory": {"duration_s": 30.0}})
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    assert d.phase == Phase.FLY
    ap.clear()
    fly(d, ap, clock, 0.4, odometry=False)                    # > stale_state_s 0.2, < grace
    assert d.phase == Phase.STALE
    sps = ap.of_type("SET_ATTITUDE_TARGET")
    assert sps and sps[-1].thrust == pytest.approx(0.5)       # level hover at the hover thrust
    assert quat_to_euler(quat_ned_to_paper(tuple(sps[-1].q)))[:2] == pytest.approx((0.0, 0.0), abs=1e-9)
    fly(d, ap, clock, 0.6, odometry=False)
    holds = [m for m in ap.commands(M.MAV_CMD_DO_SET_MODE) if (int(m.param2), int(m.param3)) == (4, 3)]
    assert holds, "HOLD requested after the grace period"
    fly(d, ap, clock, 1.0, odometry=False)
    assert d.exit_code == 1 and "failsafe" in d.exit_reason


def test_stale_state_recovers_within_grace():
    d, ap, clock = make({"trajectory": {"duration_s": 30.0}})
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    fly(d, ap, clock, 0.3, odometry=False)
    assert d.phase == Phase.STALE
    fly(d, ap, clock, 0.2)
    assert d.phase == Phase.FLY


def test_heartbeat_lost_stops_commanding():
    d, ap, clock = make({"trajectory": {"duration_s": 30.0}})
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    assert d.phase == Phase.FLY
    fly(d, ap, clock, 3.2, heartbeat=False, odometry=False)
    assert d.phase == Phase.LINK_LOST
    ap.clear()
    fly(d, ap, clock, 1.0, heartbeat=False, odometry=False)
    assert not setpoints(ap) and not ap.of_type("COMMAND_LONG")
    assert ap.of_type("HEARTBEAT")                            # still alive, still listening


def test_pilot_takeover_yields_for_good():
    d, ap, clock = make({"trajectory": {"duration_s": 30.0}})
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    assert d.phase == Phase.FLY
    ap.custom_mode = px4_custom_mode(3)                      # POSCTL from the RC/GCS
    ap.heartbeat()
    ap.clear()
    fly(d, ap, clock, 1.0, stop_on_exit=False)
    assert d.exit_code == 1 and "pilot" in d.exit_reason
    assert not setpoints(ap) and not ap.commands(M.MAV_CMD_DO_SET_MODE)   # never fights back


def test_ground_station_switch_after_a_brief_stall_is_not_a_link_failsafe():
    """Seen on ArduPilot SITL at 5x with both cores busy: a 0.55 s stale episode (a stall of the
    daemon, level hover sent throughout), the state fresh again, then a ground station switches to
    ALT_HOLD: that is the pilot or a ground station (yield for good), not the autopilot's failsafe
    after a link loss — the episode was shorter than any autopilot's offboard-loss timeout."""
    d, ap, clock = make({"trajectory": {"duration_s": 30.0}})
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    fly(d, ap, clock, 0.35, odometry=False)                  # stale for ~0.15 s, within the grace
    fly(d, ap, clock, 0.5)
    assert d.phase == Phase.FLY
    ap.custom_mode = HOLD
    ap.heartbeat()
    fly(d, ap, clock, 1.0, stop_on_exit=False)
    assert d.exit_code == 1 and "pilot or a ground station" in d.exit_reason, d.exit_reason


def test_a_mode_change_with_the_autopilot_in_failsafe_is_said_to_be_its_failsafe():
    """The autopilot's own failsafe (its geofence: PX4 GF_ACTION Hold) takes the vehicle out of
    OFFBOARD with the link healthy: HEARTBEAT's system_status says CRITICAL, and the reason says it
    was the autopilot's failsafe, not a pilot; the daemon yields for good either way."""
    d, ap, clock = make({"trajectory": {"duration_s": 30.0}})
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    assert d.phase == Phase.FLY
    ap.custom_mode = HOLD
    ap.system_status = M.MAV_STATE_CRITICAL
    ap.heartbeat()
    ap.clear()
    fly(d, ap, clock, 1.0, stop_on_exit=False)
    assert d.exit_code == 1 and "the autopilot's own failsafe (system status CRITICAL, mode " in d.exit_reason, \
        d.exit_reason
    assert "yielding" in d.exit_reason
    assert not setpoints(ap) and not ap.commands(M.MAV_CMD_DO_SET_MODE)   # never fights back


def test_ground_station_switch_after_the_autopilot_was_starved_is_not_a_link_failsafe():
    """PX4 SIH at 2.5x beside two busy loops: 0.74 s of wall without a state while its own clock
    advanced 16 ms (the process starved: its clock stops with its messages). On the wall clock × its
    rate that was 1.5 s of stale state, "link trouble", and a ground station's mode switch right
    after it was taken for PX4's offboard-loss failsafe. The autopilot's own stamps measure the gap:
    no link trouble, the switch is the ground station's. (A gap that is long on its clock too still
    is: test_autopilot_failsafe_after_outage_then_land.)"""
    d, ap, clock = make({"trajectory": {"duration_s": 30.0}, "failsafe": {"stale_grace_s": 5.0}})
    ap.heartbeat()
    fly(d, ap, clock, 3.0)
    assert d.phase == Phase.FLY
    for _ in range(120):                                      # 1.2 s of wall: nothing, its clock stopped
        clock.advance(0.01)
        d.tick(clock())
    assert d.phase == Phase.STALE
    ap.t_ms += 16
    fly(d, ap, clock, 0.5)                                    # back, its clock moving on from where it was
    assert d.phase == Phase.FLY
    ap.custom_mode = HOLD
    ap.heartbeat()
    fly(d, ap, clock, 1.0, stop_on_exit=False)
    assert d.exit_code == 1 and "pilot or a ground station" in d.exit_reason, d.exit_reason


def test_autopilot_failsafe_after_outage_then_land():
    d, ap, clock = make({"trajectory": {"duration_s": 30.0},
                         "failsafe": {"after_link_loss": "land", "link_trouble_min_s": 0.3}})
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    fly(d, ap, clock, 0.4, odometry=False, heartbeat=False)  # outage: stale
    ap.custom_mode = HOLD                                    # the autopilot's offboard-loss failsafe
    fly(d, ap, clock, 0.5)
    assert d.phase == Phase.LAND
    assert [m for m in ap.commands(M.MAV_CMD_DO_SET_MODE) if (int(m.param2), int(m.param3)) == (4, 6)]


def test_autopilot_failsafe_after_outage_resume():
    d, ap, clock = make({"trajectory": {"duration_s": 30.0},
                         "failsafe": {"after_link_loss": "resume", "link_trouble_min_s": 0.3}})
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    t_before = d.flight_time(clock())
    fly(d, ap, clock, 0.4, odometry=False, heartbeat=False)
    ap.custom_mode = HOLD
    fly(d, ap, clock, 1.5)
    assert d.phase == Phase.FLY and ap.custom_mode == OFFBOARD
    assert d.flight_time(clock()) > t_before                 # trajectory time continues


def _outage_past_grace(after):
    """A 2 s outage: the state goes stale, the daemon's grace passes (its own HOLD request is lost),
    the autopilot's offboard-loss failsafe switches to HOLD; then the link comes back."""
    d, ap, clock = make({"trajectory": {"duration_s": 30.0}, "failsafe": {"after_link_loss": after}})
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    assert d.phase == Phase.FLY
    ap.auto_mode_switch = False                              # nothing the daemon asks gets through
    fly(d, ap, clock, 2.0, odometry=False, heartbeat=False)
    ap.outbox.clear()
    ap.received.clear()
    assert d.phase == Phase.FAILSAFE                         # stale beyond the grace: HOLD asked
    ap.auto_mode_switch = True
    ap.custom_mode = HOLD                                    # the autopilot's own failsafe
    return d, ap, clock


def test_failsafe_after_long_outage_then_land():
    d, ap, clock = _outage_past_grace("land")
    fly(d, ap, clock, 0.6)
    assert d.phase == Phase.LAND
    modes = [(int(m.param2), int(m.param3)) for m in ap.commands(M.MAV_CMD_DO_SET_MODE)]
    assert (4, 6) in modes and (6, 0) not in modes           # LAND asked, never OFFBOARD
    ap.armed = False                                         # touched down, disarmed
    fly(d, ap, clock, 1.0)
    assert d.exit_code == 1 and "after link loss; landed" in d.exit_reason


def test_failsafe_after_long_outage_resume():
    d, ap, clock = _outage_past_grace("resume")
    fly(d, ap, clock, 1.5)
    assert d.phase == Phase.FLY and ap.custom_mode == OFFBOARD


def test_failsafe_after_long_outage_hold_exits():
    d, ap, clock = _outage_past_grace("hold")
    fly(d, ap, clock, 0.6)
    assert d.exit_code == 1 and "failsafe" in d.exit_reason
    assert not ap.commands(M.MAV_CMD_DO_SET_MODE) or all(
        (int(m.param2), int(m.param3)) == (4, 3) for m in ap.commands(M.MAV_CMD_DO_SET_MODE))


def test_link_lost_then_back_in_hold_lands_when_configured():
    d, ap, clock = make({"trajectory": {"duration_s": 30.0}, "failsafe": {"after_link_loss": "land"}})
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    fly(d, ap, clock, 3.5, odometry=False, heartbeat=False)
    assert d.phase == Phase.LINK_LOST
    ap.custom_mode = HOLD
    ap.clear()
    fly(d, ap, clock, 0.6)
    assert d.phase == Phase.LAND
    assert [m for m in ap.commands(M.MAV_CMD_DO_SET_MODE) if (int(m.param2), int(m.param3)) == (4, 6)]
    ap.armed = False
    fly(d, ap, clock, 1.0)
    assert d.exit_code == 1 and "after link loss; landed" in d.exit_reason


def test_restart_heartbeat_before_state_is_a_reboot_not_a_pilot():
    """The restarted autopilot's first heartbeat (HOLD) arrives in a tick of its own, its first
    state (time back at 0) in the next: a reboot, not a pilot; the pending HOLD request of the
    failsafe is not sent to the new vehicle."""
    ctrl = StubController()
    d, ap, clock = make({"trajectory": {"duration_s": 30.0}}, controller=ctrl)
    ap.heartbeat()
    fly(d, ap, clock, 2.0)
    fly(d, ap, clock, 0.8, odometry=False, heartbeat=False)  # the sim is gone: stale, HOLD asked
    assert d.phase == Phase.FAILSAFE
    ap.clear()
    ap.custom_mode = HOLD
    ap.t_ms = 0
    ap.heartbeat()
    clock.advance(0.01)
    d.tick(clock())
    assert d.exit_code is None                               # waits for a state before deciding
    fly(d, ap, clock, 1.5, stop_on_exit=False)
    assert d.exit_code == 1 and "reboot" in d.exit_reason, d.exit_reason
    assert d.view.counters["reboots"] == 1
    assert not setpoints(ap) and not ap.of_type("COMMAND_LONG")


def test_pilot_takeover_decided_on_the_next_state():
    d, ap, clock = make({"trajectory": {"duration_s": 30.0}})
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    ap.custom_mode = px4_custom_mode(3)
    ap.heartbeat()
    clock.advance(0.01)
    d.tick(clock())                                          # heartbeat alone: not yet
    assert d.exit_code is None
    fly(d, ap, clock, 0.02, stop_on_exit=False)
    assert d.exit_code == 1 and "pilot" in d.exit_reason


def test_refused_odometry_does_not_move_the_time_mark():
    d, ap, clock = make({"trajectory": {"duration_s": 30.0}})
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    nan9 = [math.nan] * 21
    for t_ms, q, x in ((ap.t_ms + 60_000, [1.0, 0.0, 0.0, 0.0], math.nan),      # NaN, stamped a minute ahead
                       (max(0, ap.t_ms - 30_000), [1.0, 0.0, 0.0, 0.0], math.inf),  # inf, far back
                       (ap.t_ms + 60_000, [2.0, 0.0, 0.0, 0.0], 0.0),          # |q| = 2
                       (max(0, ap.t_ms - 30_000), [0.5, 0.0, 0.0, 0.0], 0.0)):
        ap.send(ap.mav.odometry_encode(t_ms * 1000, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_NED, x, 0.0, -5.0,
                                       q, 0, 0, 0, 0, 0, 0, nan9, nan9, 0, M.MAV_ESTIMATOR_TYPE_VIO, 100))
    fly(d, ap, clock, 0.5)
    c = d.view.counters
    assert c["nonfinite_state"] == 2 and c["bad_quaternion"] == 2
    assert c["reboots"] == 0 and c["stale_sample"] == 0
    assert d.phase == Phase.FLY and d.view.sample.stamp_ms == ap.t_ms    # the good samples still count
    assert d.view.sample.state.pos_m[2] == pytest.approx(1.0)


def test_reboot_resets_controller_and_stops():
    ctrl = StubController()
    d, ap, clock = make({"trajectory": {"duration_s": 30.0}}, controller=ctrl)
    ap.heartbeat()
    fly(d, ap, clock, 2.0)
    assert d.phase == Phase.FLY
    resets = ctrl.resets
    ap.t_ms = 0                                              # the autopilot restarted: time backwards
    ap.clear()
    fly(d, ap, clock, 0.5, stop_on_exit=False)
    assert ctrl.resets == resets + 1
    assert d.exit_code == 1 and "reboot" in d.exit_reason
    assert not setpoints(ap)


def test_out_of_order_samples_refused():
    d, ap, clock = make()
    ap.heartbeat()
    fly(d, ap, clock, 0.2)
    ap.odometry(ap.t_ms - 50, (5.0, 5.0, 5.0))               # older than the held sample
    d.tick(clock())
    assert d.view.sample.state.pos_m != (5.0, 5.0, 5.0)
    assert d.view.counters["stale_sample"] >= 1


def test_nonfinite_output_level_hover_and_error_counted():
    ctrl = StubController()
    d, ap, clock = make({"trajectory": {"duration_s": 30.0}}, controller=ctrl)
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    ctrl.nan = True
    ap.clear()
    fly(d, ap, clock, 0.05)
    assert d.stats.nonfinite_outputs == 5
    sp = ap.of_type("SET_ATTITUDE_TARGET")[-1]
    assert math.isfinite(sp.thrust) and sp.thrust == pytest.approx(0.5)
    ctrl.nan, ctrl.raise_exc = False, True
    fly(d, ap, clock, 0.05)
    assert d.stats.controller_errors == 5 and d.phase == Phase.FLY
    fly(d, ap, clock, 0.2)                                    # 20 errors in a row → failsafe HOLD
    assert d.phase in (Phase.FAILSAFE, Phase.DONE)


def test_sigterm_requests_hold_and_exits_0():
    d, ap, clock = make({"trajectory": {"duration_s": 30.0}})
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    d.request_stop(signal.SIGTERM)
    fly(d, ap, clock, 0.05)
    assert d.exit_code == 0
    assert [m for m in ap.commands(M.MAV_CMD_DO_SET_MODE) if (int(m.param2), int(m.param3)) == (4, 3)]


def test_oversized_datagram_refused_unparsed_and_counted():
    d, ap, clock = make()
    ap.heartbeat()
    fly(d, ap, clock, 0.2)
    ap.odometry(ap.t_ms + 5, (9.0, 9.0, 9.0))
    frame = ap.outbox.pop()
    ap.outbox.append(frame + os.urandom(5000))               # a valid frame inside 5 KB: not looked at
    ap.outbox.append(os.urandom(64000))
    before = d.link.parser.frames
    d.tick(clock())
    assert d.link.refused["oversized"] == 2 and d.link.parser.frames == before
    assert d.view.sample.state.pos_m[0] != pytest.approx(9.0)


def test_signing_refuses_unsigned_frames(tmp_path):
    key = os.urandom(32)
    kf = tmp_path / "key"
    kf.write_bytes(key)
    signed_ap = FakeAutopilot(signing_key=key)
    d, ap, clock = make(autopilot=signed_ap, key_file=str(kf))
    ap.heartbeat()
    fly(d, ap, clock, 0.2)
    assert d.view.known
    # an unsigned injector on the same link: refused and counted, state unchanged
    from fc_common.mav import new_mav
    rogue = new_mav(1, 1)
    ap.outbox.append(rogue.odometry_encode(10_000_000, 1, 1, 9, 9, 9, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0,
                                           [math.nan] * 21, [math.nan] * 21, 0, 0, 0).pack(rogue))
    d.tick(clock())
    assert d.link.refused["bad_signature"] >= 1
    assert d.view.sample.state.pos_m[0] != pytest.approx(9.0)
    # and what the daemon sends is signed: the keyed fake parsed it
    assert ap.of_type("HEARTBEAT") and all(m._signed for m in ap.of_type("HEARTBEAT"))


def test_wrong_sysid_ignored():
    d, ap, clock = make()
    ap.heartbeat()
    fly(d, ap, clock, 0.2)
    other = FakeAutopilot(sysid=7)
    other.odometry(99_000, (7.0, 7.0, 7.0))
    ap.outbox.extend(other.outbox)
    d.tick(clock())
    assert d.view.counters["foreign"] >= 1 and d.view.sample.state.pos_m[0] != pytest.approx(7.0)


def left_in(custom_mode: int, mode: str, target_system: int = 1) -> None:
    """The state file of a daemon that handed the vehicle back in ``custom_mode`` (e.g. its HOLD
    request: ArduPilot ALT_HOLD): a restart over it airborne takes it (mission.on_airborne engage)."""
    from fc_companion.runtime import state_file as sf
    sf.write(sf.default_path(target_system), sf.VehicleRecord(target_system, "exited", custom_mode, mode, True, 0.0,
                                                            12.0, "", 1, "a hand-back"))


def flying_in_offboard(target_system: int = 1) -> None:
    """The state file of a daemon that was flying the vehicle in OFFBOARD when it stopped answering."""
    from fc_companion.runtime import state_file as sf
    sf.write(sf.default_path(target_system), sf.VehicleRecord(target_system, "flying", OFFBOARD, "OFFBOARD", True,
                                                            30.0, 12.0, "", None, "flying"))


@pytest.mark.parametrize("answered", [True, False], ids=["failsafe-read", "failsafe-unread"])
def test_airborne_restart_in_the_failsafe_mode_needs_the_failsafe_parameter(answered):
    """A restart over a vehicle the last daemon flew in OFFBOARD, now in HOLD (PX4's offboard-loss
    action COM_OBL_RC_ACT = 5): taken with the parameter read; refused without it, and the reason says
    it is the parameter, not a pilot's choice, that decided."""
    flying_in_offboard()
    ap = FakeAutopilot()
    assert ap.custom_mode == HOLD and ap.armed and ap.landed == M.MAV_LANDED_STATE_IN_AIR
    if not answered:
        del ap.params["COM_OBL_RC_ACT"]
    d, ap, clock = make({"mission": {"on_airborne": "engage", "param_timeout_s": 1.0}}, autopilot=ap)
    ap.heartbeat()
    fly(d, ap, clock, 3.0)
    asked = [m for m in ap.of_type("PARAM_REQUEST_READ") if m.param_id == "COM_OBL_RC_ACT"]
    assert asked
    if answered:
        assert d.exit_code is None and d.phase != Phase.PREPARE, (d.phase, d.exit_reason)
    else:
        assert d.exit_code == 3 and "COM_OBL_RC_ACT not read within 1 s" in d.exit_reason, d.exit_reason
        assert "a pilot's" not in d.exit_reason
        assert not setpoints(ap) and not ap.commands(M.MAV_CMD_DO_SET_MODE)


def test_airborne_restart_waits_for_the_failsafe_parameter_on_our_clock():
    """The wait for the companion-loss parameter is on our clock, not the mission's: that one is ours
    until the first stamped message and the autopilot's (its time since boot) from then on, a jump of
    its uptime. A heartbeat first, the autopilot up for 60 s, its stamps a tick later, the parameter
    answered only to its second request: the restart waits for it and takes the vehicle (it was decided on the
    jump, as "not read within 1 s", 10 ms after asking)."""
    flying_in_offboard()
    ap = FakeAutopilot()
    value = ap.params.pop("COM_OBL_RC_ACT")
    d, ap, clock = make({"mission": {"on_airborne": "engage", "param_timeout_s": 1.0}}, autopilot=ap)
    ap.t_ms = 60_000
    ap.heartbeat()
    ap.status()
    fly(d, ap, clock, 0.01, odometry=False)             # the heartbeat alone: the parameter asked
    assert [m for m in ap.of_type("PARAM_REQUEST_READ") if m.param_id == "COM_OBL_RC_ACT"]
    fly(d, ap, clock, 0.3)                              # the stamps in: the mission's clock jumps by 60 s
    assert d.exit_code is None, d.exit_reason
    ap.params["COM_OBL_RC_ACT"] = value                 # answered at the next request (0.5 s after the first)
    fly(d, ap, clock, 2.0)
    assert d.exit_code is None and d.phase != Phase.CONNECT, (d.phase, d.exit_reason)


def test_ardupilot_sets_guid_options_or_refuses():
    left_in(2, "ALT_HOLD")
    ap = FakeAutopilot(autopilot=M.MAV_AUTOPILOT_ARDUPILOTMEGA)
    ap.custom_mode = 2
    ap.params = {"MOT_THST_HOVER": 0.36, "GUID_OPTIONS": 0.0, "FENCE_ENABLE": 0.0, "FENCE_TYPE": 7.0,
                 "FENCE_RADIUS": 150.0, "FENCE_ALT_MAX": 100.0}
    over = {"profile": {"autopilot": "ardupilot", "allowed_outputs": ["attitude", "rates"]},
            "output": {"hover_thrust_param": "MOT_THST_HOVER"}, "profile_name": "ardupilot"}
    d, ap, clock = make(over, autopilot=ap)
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    assert [m for m in ap.of_type("PARAM_SET") if m.param_id == "GUID_OPTIONS" and int(m.param_value) & 8]
    modes = ap.commands(M.MAV_CMD_DO_SET_MODE)
    assert modes and int(modes[0].param2) == 20               # GUIDED_NOGPS
    assert d.hover_thrust == pytest.approx(0.36)
    ap2 = FakeAutopilot(autopilot=M.MAV_AUTOPILOT_ARDUPILOTMEGA)
    ap2.custom_mode = 2
    ap2.params = {"MOT_THST_HOVER": 0.36, "GUID_OPTIONS": 0.0, "FENCE_ENABLE": 0.0, "FENCE_TYPE": 7.0,
                  "FENCE_RADIUS": 150.0, "FENCE_ALT_MAX": 100.0}
    over2 = dict(over, profile=dict(over["profile"], allow_thrust_option=False))
    d2, ap2, clock2 = make(over2, autopilot=ap2)
    ap2.heartbeat()
    fly(d2, ap2, clock2, 1.0)
    assert d2.exit_code == 1 and "GUID_OPTIONS" in d2.exit_reason
    assert not ap2.of_type("PARAM_SET") and not setpoints(ap2)


def test_torque_mode_refused_for_px4_profile():
    from fc_common.schema import ConfigError
    with pytest.raises(ConfigError, match="not accepted"):
        load_mapping(CompanionConfig, {"profile": {"allowed_outputs": ["attitude", "rates"]},
                                       "output": {"mode": "torque"}}, "px4.yaml")


@pytest.mark.slow                # long: not in make test-fast
def test_records_complete_and_plot_command(tmp_path):
    from fc_companion import cli
    from fc_companion.analysis.flight_csv import read_flight_csv
    d, ap, clock = make({"trajectory": {"duration_s": 2.0}})
    d.open_records(tmp_path)
    ap.heartbeat()
    fly(d, ap, clock, 3.0)
    ap.armed = False
    fly(d, ap, clock, 1.0)
    d.close()
    rec = read_flight_csv(tmp_path / "flight.csv")
    assert rec.rows == len(d.lateness_us) and rec.t.size == len(d.history)   # every control tick
    assert cli.main(["plot", str(tmp_path)]) == 0
    assert len(list((tmp_path / "plots").glob("fig*.png"))) == 8
    from pymavlink import mavutil
    mlog = mavutil.mavlink_connection(str(tmp_path / "flight.tlog"), dialect="common")
    n = 0
    while mlog.recv_match() is not None:
        n += 1
    assert n >= d.stats.setpoints_sent


def test_thrust_clipped_counted_once_per_tick_with_records(tmp_path):
    """With --log-dir the CSV row once called thrust_norm a second time and counted every
    clipped tick twice. Every commanded tick normalises its thrust once, records or not."""
    import csv
    d, ap, clock = make({"trajectory": {"duration_s": 2.0}})
    d.open_records(tmp_path)
    calls = []

    def clip_all(thrust_n):
        calls.append(thrust_n)
        return 1.0, True
    d.output.thrust_norm = clip_all
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    d.close()
    with open(tmp_path / "flight.csv", newline="") as f:
        commanded = sum(1 for r in csv.DictReader(f) if r["thrust_n"] != "")
    assert commanded > 50
    assert len(calls) == commanded and d.stats.thrust_clipped == commanded


def test_the_flight_csv_reads_back_as_csv_writer_wrote_it(tmp_path, monkeypatch):
    """flight.csv's rows are formatted in one operation where no field needs quoting (a commanded
    tick's numbers as %.17g): read back, every field is what csv.writer's file of the same flight
    holds, the texts equal and the numbers the same floats; a text that needs quoting (a mode label
    with a comma) goes through csv.writer and reads back as it was."""
    import csv
    from fc_companion.runtime import records

    def flight(log_dir, mode_label=None):
        d, ap, clock = make({"trajectory": {"duration_s": 2.0}})
        d.open_records(log_dir)
        ap.heartbeat()
        if mode_label is not None:
            d.view.__class__ = type("View", (d.view.__class__,), {"mode": property(lambda self: mode_label)})
        fly(d, ap, clock, 3.0)
        d.close()
        with open(log_dir / "flight.csv", newline="") as f:
            return (log_dir / "flight.csv").read_bytes(), list(csv.reader(f))

    fast, fast_rows = flight(tmp_path / "fast")
    with monkeypatch.context() as m:
        m.setattr(records, "_needs_quoting", lambda text: True)
        m.setattr(records, "_CSV_LINE", None)         # any use of the one-operation rows fails
        m.setattr(records, "_CMD_LINE", None)
        slow, slow_rows = flight(tmp_path / "writer")
    assert fast.endswith(b"\r\n") and b"None" not in fast
    assert fast_rows[0] == slow_rows[0] == list(records.CSV_COLUMNS)
    assert len(fast_rows) == len(slow_rows) > 100
    commanded = 0
    for a, b in zip(fast_rows[1:], slow_rows[1:]):
        assert len(a) == len(b) == len(records.CSV_COLUMNS)
        for col, x, y in zip(records.CSV_COLUMNS, a, b):
            if col in records._TEXT_COLUMNS or y == "":
                assert x == y, (col, x, y)
            else:
                assert float(x) == float(y) or (math.isnan(float(x)) and math.isnan(float(y))), (col, x, y)
        commanded += b[records.CSV_COLUMNS.index("thrust_n")] != ""
    assert commanded > 100
    _, quoted = flight(tmp_path / "quoted", "OFFBOARD, sub")
    assert len(quoted) > 100 and {r[records.CSV_COLUMNS.index("mode")] for r in quoted[1:]} == {"OFFBOARD, sub"}


def test_a_flight_csv_row_with_an_odd_field_is_csv_writers(tmp_path):
    """A commanded row with something not a number where a number goes (None here) is written by
    csv.writer (None as an empty field), not formatted into the file as "None"."""
    import csv
    from types import SimpleNamespace as NS
    from fc_companion.runtime.records import CSV_COLUMNS, Records
    r = Records()
    r.open(tmp_path)
    six = (0.1,) * 6
    sample = NS(stamp_ms=10, state=NS(pos_m=(1.0, 2.0, 3.0), vel_m_s=(0.0,) * 3, euler_rad=(0.0,) * 3,
                                      body_rate_rad_s=(0.0,) * 3))
    ref = NS(pos_m=(1.0, 2.0, 3.0), vel_m_s=(0.0,) * 3, yaw_rad=0.0)
    cmd = NS(thrust_n=7.0, attitude_rad=(0.0,) * 3, body_rate_rad_s=(0.0,) * 3, torque_nm=(0.0,) * 3,
             ang_acc_rad_s2=(0.0,) * 3, diag=NS(error=six, s=six, k=six, lam=six, mpc_status="solved"))
    for autopilot_s in (1.5, None):
        r.tick(0.01, sample, "fly", "OFFBOARD", ref, cmd, 0.5, 1e-4, 2e-4, 3e-4, autopilot_s, "main", True)
    r.close()
    with open(tmp_path / "flight.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [row["autopilot_s"] for row in rows] == ["1.5", ""]
    assert [float(row["x_m"]) for row in rows] == [1.0, 1.0] and len(rows[1]) == len(CSV_COLUMNS)


# ====================================================================== start-up like a companion
def _on_ground(**kw):
    ap = FakeAutopilot()
    ap.armed, ap.landed = False, M.MAV_LANDED_STATE_ON_GROUND
    for k, v in kw.items():
        setattr(ap, k, v)
    return ap


def test_arms_only_once_the_prearm_checks_pass():
    ap = _on_ground(prearm_ok=False)
    d, ap, clock = make(autopilot=ap)
    ap.heartbeat()
    fly(d, ap, clock, 2.0, pos=(0, 0, 0))
    assert d.phase == Phase.ARM and not ap.commands(M.MAV_CMD_COMPONENT_ARM_DISARM)
    ap.prearm_ok = True
    fly(d, ap, clock, 1.0, pos=(0, 0, 0))
    assert ap.commands(M.MAV_CMD_COMPONENT_ARM_DISARM) and ap.armed


def test_arming_temporarily_rejected_is_retried_then_flies():
    ap = _on_ground(arm_refusals=[M.MAV_RESULT_TEMPORARILY_REJECTED, M.MAV_RESULT_TEMPORARILY_REJECTED])
    d, ap, clock = make({"mission": {"arm_retry_s": 0.5}}, autopilot=ap)
    ap.heartbeat()
    fly(d, ap, clock, 3.0, pos=(0, 0, 0))
    arms = ap.commands(M.MAV_CMD_COMPONENT_ARM_DISARM)
    assert len({m.confirmation for m in arms} | {id(m) for m in arms}) >= 3      # asked three times
    assert ap.armed and d.exit_code is None and d.mission.arm_refusals == 2
    assert d.phase == Phase.TAKEOFF


def test_startup_timeout_names_what_is_missing():
    d, ap, clock = make({"mission": {"startup_timeout_s": 1.0}})
    ap.heartbeat()
    fly(d, ap, clock, 2.0, odometry=False)
    assert d.exit_code == 1 and "not ready within 1 s" in d.exit_reason and "ODOMETRY" in d.exit_reason


def test_startup_zero_timeout_waits_for_ever():
    d, ap, clock = make({"mission": {"startup_timeout_s": 0.0}})
    ap.heartbeat()
    fly(d, ap, clock, 5.0, odometry=False)
    assert d.exit_code is None and d.phase == Phase.PREPARE
    fly(d, ap, clock, 1.0)
    assert d.phase in (Phase.STREAM, Phase.ENGAGE, Phase.FLY)


def test_heartbeat_lost_while_preparing_waits_for_it_again():
    # a companion booting with its autopilot: the heartbeat drops before anything was commanded
    # (the autopilot restarting its MAVLink, our own process stalled long enough for the socket to
    # overflow): wait for it again within the start-up timeout, do not exit "link lost"
    d, ap, clock = make({"mission": {"startup_timeout_s": 30.0}})
    ap.heartbeat()
    fly(d, ap, clock, 0.5, odometry=False)
    assert d.phase == Phase.PREPARE
    fly(d, ap, clock, 3.5, odometry=False, heartbeat=False)
    assert d.exit_code is None and d.phase == Phase.CONNECT
    assert not ap.commands(M.MAV_CMD_COMPONENT_ARM_DISARM) and not setpoints(ap)
    fly(d, ap, clock, 2.0)
    assert d.exit_code in (None, 0) and d.phase in (Phase.STREAM, Phase.ENGAGE, Phase.FLY, Phase.LAND, Phase.DONE)
    assert setpoints(ap)


def test_heartbeat_lost_while_preparing_and_not_back_ends_after_the_connect_timeout():
    d, ap, clock = make({"mission": {"startup_timeout_s": 0.0}, "link": {"connect_timeout_s": 2.0}})
    ap.heartbeat()
    fly(d, ap, clock, 0.5, odometry=False)
    fly(d, ap, clock, 6.0, odometry=False, heartbeat=False)
    assert d.exit_code == 1 and "no autopilot heartbeat within 2 s" in d.exit_reason


def test_streams_re_requested_until_they_come():
    d, ap, clock = make()
    ap.heartbeat()
    fly(d, ap, clock, 5.0, odometry=False)
    def asked(msg_id):
        return [m for m in ap.commands(M.MAV_CMD_SET_MESSAGE_INTERVAL) if int(m.param1) == msg_id]
    # no ODOMETRY after 1 s: ATTITUDE_QUATERNION + LOCAL_POSITION_NED instead, re-asked every 2 s
    assert len(asked(M.MAVLINK_MSG_ID_ODOMETRY)) == 1
    n = len(asked(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED))
    assert n >= 2
    for _ in range(300):                                     # 3 s with the position streaming
        clock.advance(0.01)
        ap.t_ms += 10
        if ap.t_ms % 500 == 0:
            ap.heartbeat()
            ap.status()
        ap.send(ap.mav.local_position_ned_encode(ap.t_ms, 0, 0, -1, 0, 0, 0))
        d.tick(clock())
    assert len(asked(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)) == n     # flowing now: not asked again


def test_ardupilot_parameters_put_back_after_the_flight():
    left_in(2, "ALT_HOLD")
    ap = FakeAutopilot(autopilot=M.MAV_AUTOPILOT_ARDUPILOTMEGA)
    ap.custom_mode = 2
    ap.params = {"MOT_THST_HOVER": 0.36, "GUID_OPTIONS": 0.0, "FS_GCS_ENABLE": 0.0, "FENCE_ENABLE": 0.0}
    over = {"profile": {"autopilot": "ardupilot", "allowed_outputs": ["attitude", "rates"],
                        "set_params": [{"name": "FS_GCS_ENABLE", "value": 5}]},
            "output": {"hover_thrust_param": "MOT_THST_HOVER"}, "profile_name": "ardupilot"}
    d, ap, clock = make(over, autopilot=ap)
    ap.heartbeat()
    fly(d, ap, clock, 2.0)
    assert ap.params["GUID_OPTIONS"] == 8.0 and ap.params["FS_GCS_ENABLE"] == 5.0     # written, read back
    assert d.phase in (Phase.FLY, Phase.LAND)
    fly(d, ap, clock, 1.5)
    assert d.phase == Phase.LAND
    ap.armed = False
    fly(d, ap, clock, 1.0)
    assert d.exit_code == 0
    from fc_companion.runtime.loop import linger
    linger(d, max_s=0.0)
    for _ in range(5):                                         # the put-back writes go out and are echoed
        clock.advance(0.5)
        d.mono = clock()
        d.drain(d.mono)
        d.params.poll(d.mono)
    assert ap.params["GUID_OPTIONS"] == 0.0 and ap.params["FS_GCS_ENABLE"] == 0.0
    assert not d.params.pending()


def test_envelope_hands_control_back_with_the_reason():
    d, ap, clock = make({"trajectory": {"duration_s": 30.0}, "envelope": {"max_position_error_m": 1.0}})
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    assert d.phase == Phase.FLY
    for i in range(200):                                     # drifting off at 1 m/s (no jump)
        clock.advance(0.01)
        ap.t_ms += 10
        if ap.t_ms % 500 == 0:
            ap.heartbeat()
            ap.status()
        ap.odometry(ap.t_ms, (0.01 * i, 0.0, 1.0), vel_paper=(1.0, 0.0, 0.0))
        d.tick(clock())
    holds = [m for m in ap.commands(M.MAV_CMD_DO_SET_MODE) if (int(m.param2), int(m.param3)) == (4, 3)]
    assert holds and d.phase in (Phase.FAILSAFE, Phase.DONE) and d.mission.estimator_resets == 0
    fly(d, ap, clock, 0.5, pos=(2.0, 0.0, 1.0))
    assert d.exit_code == 1 and "safety envelope" in d.exit_reason and "position error" in d.exit_reason


def test_estimator_reset_re_anchors_the_reference():
    ctrl = StubController()
    d, ap, clock = make({"trajectory": {"duration_s": 30.0}}, controller=ctrl)
    ap.heartbeat()
    fly(d, ap, clock, 1.5)
    resets = ctrl.resets
    ap.reset_counter = 1
    fly(d, ap, clock, 0.3, pos=(2.0, 0.0, 1.0))               # the estimate jumped 2 m with a reset
    assert d.mission.estimator_resets == 1 and ctrl.resets == resets + 1
    assert d.last_ref.pos_m == pytest.approx((2.0, 0.0, 1.0), abs=1e-6)   # the hover point moved with it
    assert d.phase == Phase.FLY                               # no envelope hand-back for a reset


def test_timeouts_follow_the_autopilot_clock_at_a_speedup():
    """A SITL at 5x: 50 ms of autopilot time per 10 ms of wall. The 0.2 s stale-state limit is
    autopilot time: 40 ms of wall without states, not 200."""
    # (one ODOMETRY per 50 ms of its clock: 20 Hz of it, which the rate check would refuse: off here)
    d, ap, clock = make({"trajectory": {"duration_s": 60.0}, "link": {"stream_rate_min_fraction": 0.0}})
    ap.heartbeat()
    for _ in range(300):                                     # 3 s wall = 15 s autopilot
        clock.advance(0.01)
        ap.t_ms += 50
        if ap.t_ms % 1000 == 0:
            ap.heartbeat()
            ap.status()
        ap.odometry(ap.t_ms, (0.0, 0.0, 1.0))
        d.tick(clock())
    assert d.phase == Phase.FLY and d.clock_rate == pytest.approx(5.0, rel=0.01)
    for _ in range(6):                                       # 60 ms of wall = 0.3 s of autopilot time
        clock.advance(0.01)
        d.tick(clock())
    assert d.phase == Phase.STALE


def test_a_starved_autopilot_has_not_lost_its_link():
    """A SITL starved for a moment on a loaded machine: nothing arrives for 1.5 s of wall while its
    own clock (its stamps) barely moves, then its odometry flows again before its next heartbeat. On
    the wall clock × its measured rate that is a 3 s heartbeat loss; on its own clock it is not
    (PX4 SIH at 2.5x beside two busy loops: 56 ms of its time in 1.45 s of wall). A link that is
    down delivers no stamps either: 3 s of silence is still a lost link."""
    d, ap, clock = make({"trajectory": {"duration_s": 30.0}, "failsafe": {"stale_state_s": 0.5, "stale_grace_s": 5.0}})
    ap.heartbeat()
    fly(d, ap, clock, 3.0)
    assert d.phase == Phase.FLY
    # starved: 1.5 s of wall with no message and the autopilot's clock stopped
    for _ in range(150):
        clock.advance(0.01)
        d.tick(clock())
    # back: odometry again (its clock moves on from where it stopped), the heartbeat 0.4 s later
    for i in range(40):
        clock.advance(0.01)
        ap.t_ms += 10
        ap.odometry(ap.t_ms, (0.0, 0.0, 1.0))
        d.tick(clock())
    assert d.phase in (Phase.FLY, Phase.STALE) and d.exit_code is None, (d.phase, d.exit_reason)
    fly(d, ap, clock, 1.0)
    assert d.phase == Phase.FLY and d.exit_code is None
    # a link down: nothing arrives while the autopilot's time runs on (its clock's measured rate is
    # still below 1 after the starvation: 6 s of wall)
    for _ in range(600):
        clock.advance(0.01)
        ap.t_ms += 10
        d.tick(clock())
    assert d.phase == Phase.LINK_LOST or d.exit_code is not None


def test_a_predicting_controller_reads_the_reference_ahead_from_the_mission_trajectory():
    """A controller flown on the predicted state is given the mission's trajectory (anchored), and the
    reference it flies is the trajectory's a horizon ahead, not an extrapolation."""
    from fc_companion.config import InnerLoopConfig
    from fc_companion.control.prediction import PredictedController

    class Recording(StubController):
        def update(self, t, state, ref):
            self.last = (t, ref)
            return super().update(t, state, ref)

    model = InnerLoopConfig(enabled=True, tau_s=(0.15, 0.15, 0.3), delay_s=(0.09, 0.09, 0.1), thrust_tau_s=0.05)
    inner = Recording()
    traj = {"kind": "waypoints", "duration_s": 3.0,
            "waypoints": {"timing": "constant_speed", "speed_m_s": 1.0,
                          "points": [{"pos_m": [0, 0, 1]}, {"pos_m": [0.4, 0, 1]}, {"pos_m": [0.4, -2, 1]}]}}
    d, ap, clock = make({"trajectory": traj, "controller": {"design": {"reference_ahead": "trajectory"}}},
                        controller=PredictedController(inner, model, 0.74, 9.81))
    ap.heartbeat()
    while d.phase != Phase.FLY and d.exit_code is None:
        fly(d, ap, clock, 0.01)
    fly(d, ap, clock, 0.3)
    assert d.phase == Phase.FLY
    assert d.controller.reference_at == d._reference
    t, ref = inner.last
    h = d.controller.horizon_s()
    assert h >= 0.09 and ref.t_s == pytest.approx(t + h)
    want = d._reference(t + h)
    assert ref.pos_m == pytest.approx(want.pos_m) and ref.vel_m_s == pytest.approx(want.vel_m_s)


def test_the_first_heartbeat_waits_for_no_numpy(tmp_path):
    """What ``fc-companion run`` does before its first heartbeat (the imports, the configuration, the
    daemon built, its records opened) loads neither numpy nor the analysis: they cost ~45 ms of a
    ~0.2 s start here, and an autopilot already talking to us waits for that heartbeat."""
    import subprocess
    import sys
    from fc_common.net import free_udp_port
    code = (
        "import sys\n"
        "import fc_companion.cli as cli\n"
        "from fc_companion.daemon import Daemon\n"
        f"args = cli.build_parser().parse_args(['run', '--connect', 'udpin:127.0.0.1:{free_udp_port()}',"
        f" '--mode', 'attitude', '--log-dir', {str(tmp_path)!r}])\n"
        "cfg = cli.load_companion_config(args)\n"
        "d = Daemon(cfg)\n"
        "d.open_records(cfg.log_dir)\n"
        "d.close()\n"
        "print(sorted(m for m in sys.modules if m == 'numpy' or m.startswith('fc_companion.analysis')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         env=dict(os.environ, MAVLINK20="1"), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout
