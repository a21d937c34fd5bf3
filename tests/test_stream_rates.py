"""The state as fresh as the design assumes: each state message's delivered rate measured on the
autopilot's clock (runtime/stream_rates.py), and what the daemon does when one comes too slowly —
warn naming it, its rate and the likely cause, ask again (SET_MESSAGE_INTERVAL; ArduPilot's
stream group by REQUEST_DATA_STREAM), refuse to start before arming, hand back in flight — driven
with a fake autopilot and a fake clock."""
from __future__ import annotations

import logging
import re

import pytest

from fc_common.mav import mavlink2 as M
from fc_common.schema import ConfigError, load_mapping
from fc_companion.config import CompanionConfig
from fc_companion.daemon import Daemon, Phase
from fc_companion.link import MavLink
from fc_companion.runtime.stream_rates import StreamRates
from fc_testbed.fake_autopilot import FakeAutopilot, FakeClock, FakeTransport

from test_daemon import StubController


# ---------------------------------------------------------------- the measurement
def test_rate_of_each_message_on_its_own_stamps():
    r = StreamRates(window_s=1.0)
    for k in range(301):                       # 3 s: attitude at 50 Hz, position at 4 Hz
        t = k * 0.01
        if k % 2 == 0:
            r.observe("ATTITUDE_QUATERNION", t)
        if k % 25 == 0:
            r.observe("LOCAL_POSITION_NED", t)
    assert r.rate("ATTITUDE_QUATERNION") == pytest.approx(50.0, rel=0.03)
    assert r.rate("LOCAL_POSITION_NED") == pytest.approx(4.0, rel=0.03)
    assert r.rate("ODOMETRY") is None
    st = r.stats("LOCAL_POSITION_NED")
    assert st["windows"] >= 2 and st["mean_hz"] == pytest.approx(4.0, rel=0.03)


def test_a_message_that_stops_while_others_flow_is_bounded_by_the_gap():
    r = StreamRates(window_s=1.0)
    for k in range(200):
        r.observe("ATTITUDE_QUATERNION", k * 0.01)
        if k < 120:
            r.observe("LOCAL_POSITION_NED", k * 0.01)
    assert r.rate("LOCAL_POSITION_NED") == pytest.approx(100.0, rel=0.03)
    for k in range(200, 400):                  # 2 s more of attitude, no position
        r.observe("ATTITUDE_QUATERNION", k * 0.01)
    assert r.rate("LOCAL_POSITION_NED") < 10.0
    r.reset()
    assert r.rate("ATTITUDE_QUATERNION") is None


def test_the_design_rate_counts_from_the_second_window():
    """The outer loop's design takes the state's delivered rate once it is measured past the stream
    request: the first window still holds the autopilot's default rate (a delayed link: 32.9 Hz read
    where 62 came after, the torque layers designed 10x too wide and the flight 28x the ISE)."""
    from fc_companion.runtime.readiness import Readiness
    r = StreamRates(window_s=0.5)
    rd = Readiness(None, "odometry", 100.0, lambda *_: None, rates=r, min_rate_fraction=0.4)
    t = 0.0
    while t < 0.55:                            # the default rate, before the request takes effect
        r.observe("ODOMETRY", t)
        t += 1 / 30.0
    assert r.windows("ODOMETRY") == 1 and r.rate("ODOMETRY") == pytest.approx(30.0, rel=0.1)
    assert not rd.design_rate_known() and rd.design_rate_hz() == 100.0
    while t < 1.2:                             # then what was asked for, less the reordered samples
        r.observe("ODOMETRY", t)
        t += 1 / 62.0
    assert rd.design_rate_known() and rd.design_rate_hz() == pytest.approx(62.0, rel=0.05)
    assert Readiness(None, "odometry", 100.0, lambda *_: None, rates=StreamRates(),
                     min_rate_fraction=0.0).design_rate_known()


def test_rate_settings_are_validated():
    for key, bad in (("stream_rate_min_fraction", 1.5), ("stream_rate_timeout_s", 0.0), ("stream_rate_window_s", -1)):
        with pytest.raises(ConfigError, match=key):
            load_mapping(CompanionConfig, {"link": {key: bad}}, "x.yaml")
    with pytest.raises(ConfigError, match="stream_rate_nonsense"):
        load_mapping(CompanionConfig, {"link": {"stream_rate_nonsense": 1}}, "x.yaml")


# ---------------------------------------------------------------- the daemon
def _make(overrides=None, autopilot=None):
    base = {"trajectory": {"kind": "hover", "duration_s": 30.0, "hover": {"pos_m": [0, 0, 1]}},
            "loop": {"rate_hz": 100, "calibrate_timer_s": 0.0}, "mission": {"ready_hold_s": 0.0},
            "link": {"stream_rate_window_s": 0.5, "stream_rate_timeout_s": 3.0}}
    for k, v in (overrides or {}).items():
        base.setdefault(k, {}).update(v)
    cfg = load_mapping(CompanionConfig, base, "test.yaml")
    ap = autopilot or FakeAutopilot()
    clock = FakeClock()
    link = MavLink("udpin:fake", cfg.link.source_system, cfg.link.source_component, "", clock=clock,
                   transport=FakeTransport(ap))
    return Daemon(cfg, link=link, clock=clock, controller=StubController()), ap, clock


def _run(d, ap, clock, seconds, every=lambda k: 1, state=None):
    """100 Hz of the autopilot's clock; ``every(k)``: send the state on every n-th step."""
    for _ in range(int(round(seconds * 100))):
        clock.advance(0.01)
        ap.t_ms += 10
        k = ap.t_ms // 10
        if ap.t_ms % 500 == 0 or ap.t_ms == 10:
            ap.heartbeat()
            ap.status()
        (state or (lambda: ap.odometry(ap.t_ms, (0.0, 0.0, 1.0))))() if k % every(k) == 0 else None
        d.tick(clock())
        if d.exit_code is not None:
            return


def _intervals(ap, msg_id):
    return [m for m in ap.commands(M.MAV_CMD_SET_MESSAGE_INTERVAL) if int(m.param1) == msg_id and m.param2 > 0]


def test_a_starved_state_stream_refuses_before_arming(caplog):
    caplog.set_level(logging.INFO)
    ap = FakeAutopilot()
    ap.armed, ap.landed = False, M.MAV_LANDED_STATE_ON_GROUND
    d, ap, clock = _make(autopilot=ap)
    ap.heartbeat()
    _run(d, ap, clock, 8.0, every=lambda k: 10)          # ODOMETRY at 10 Hz of the autopilot's clock
    text = caplog.text
    assert "ODOMETRY delivered at 10.0 Hz" in text and "below the 40 Hz the control design needs" in text
    assert "--streamrate" in text and "asking for it again" in text
    assert d.exit_code == 1 and d.exit_reason.startswith("not starting: ODOMETRY delivered at 10.0 Hz")
    assert "nothing armed" in d.exit_reason
    assert not ap.commands(M.MAV_CMD_COMPONENT_ARM_DISARM) and not ap.armed
    assert len(_intervals(ap, M.MAVLINK_MSG_ID_ODOMETRY)) >= 3          # asked at first, then again
    assert not ap.of_type("REQUEST_DATA_STREAM")                         # PX4 has no stream groups
    s = d.summary()["state_rates"]
    assert s["messages"]["ODOMETRY"]["delivered_hz"] == pytest.approx(10.0, rel=0.05)
    assert s["messages"]["ODOMETRY"]["re_requests"] >= 2 and s["needed_hz"] == 40.0


def test_a_stream_starved_for_a_moment_is_asked_again_and_flies_on(caplog):
    caplog.set_level(logging.INFO)
    d, ap, clock = _make()
    ap.heartbeat()
    _run(d, ap, clock, 3.0)
    assert d.phase == Phase.FLY
    n0 = len(_intervals(ap, M.MAVLINK_MSG_ID_ODOMETRY))
    _run(d, ap, clock, 1.5, every=lambda k: 25)          # a router's 4 Hz for 1.5 s
    # (said once, at the first window below: one that began at 100 Hz)
    assert re.search(r"ODOMETRY delivered at [\d.]+ Hz of the autopilot's clock, below the 40 Hz", caplog.text)
    assert len(_intervals(ap, M.MAVLINK_MSG_ID_ODOMETRY)) > n0          # asked again
    _run(d, ap, clock, 2.0)                              # back at 100 Hz
    assert re.search(r"ODOMETRY delivered at [\d.]+ Hz again", caplog.text)
    assert d.exit_code is None and d.phase in (Phase.FLY, Phase.STALE)
    st = d.summary()["state_rates"]["messages"]["ODOMETRY"]
    assert st["below_episodes"] == 1 and st["min_hz"] == pytest.approx(4.0, rel=0.05), st


def test_a_stream_starved_for_good_in_flight_hands_back():
    d, ap, clock = _make({"failsafe": {"stale_state_s": 0.5}})
    ap.heartbeat()
    _run(d, ap, clock, 3.0)
    assert d.phase == Phase.FLY
    _run(d, ap, clock, 6.0, every=lambda k: 5)           # 20 Hz for good
    assert d.phase in (Phase.FAILSAFE, Phase.DONE), d.phase
    assert "ODOMETRY delivered at 20.0 Hz" in d.mission.handback_reason
    holds = [m for m in ap.commands(M.MAV_CMD_DO_SET_MODE) if int(m.param2) == 4]
    assert holds                                          # HOLD (AUTO.LOITER) asked for


def test_ardupilot_position_starved_by_a_router_asked_again_both_ways(caplog):
    """ArduPilot behind MAVProxy: LOCAL_POSITION_NED (group POSITION) at 4 Hz, ATTITUDE_QUATERNION
    (no group) at 100 Hz: asked again by SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM POSITION, the
    cause named as a router's stream-rate request."""
    caplog.set_level(logging.INFO)
    ap = FakeAutopilot(autopilot=M.MAV_AUTOPILOT_ARDUPILOTMEGA)
    ap.custom_mode = 2
    ap.armed, ap.landed = False, M.MAV_LANDED_STATE_ON_GROUND
    ap.params = {"MOT_THST_HOVER": 0.36, "GUID_OPTIONS": 8.0, "FENCE_ENABLE": 0.0}
    over = {"profile": {"autopilot": "ardupilot", "allowed_outputs": ["attitude", "rates"]},
            "output": {"hover_thrust_param": "MOT_THST_HOVER"}, "link": {"state_source": "attitude_position"},
            "mission": {"on_airborne": "engage"}}
    d, ap, clock = _make(over, autopilot=ap)

    def state():
        ap.send(ap.mav.attitude_quaternion_encode(ap.t_ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        if ap.t_ms % 250 == 0:
            ap.send(ap.mav.local_position_ned_encode(ap.t_ms, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0))
    ap.heartbeat()
    _run(d, ap, clock, 2.0, state=state)
    text = caplog.text
    assert d.phase == Phase.PREPARE and not ap.commands(M.MAV_CMD_COMPONENT_ARM_DISARM)
    assert "LOCAL_POSITION_NED delivered at 4.0 Hz" in text
    assert "ATTITUDE_QUATERNION still comes at 100 Hz" in text and "--streamrate" in text
    groups = ap.of_type("REQUEST_DATA_STREAM")
    assert groups and all(g.req_stream_id == M.MAV_DATA_STREAM_POSITION and g.req_message_rate == 100
                          and g.start_stop == 1 for g in groups)
    assert _intervals(ap, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
    assert "ATTITUDE_QUATERNION delivered" not in text
