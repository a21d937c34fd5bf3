"""The state from ATTITUDE_QUATERNION + LOCAL_POSITION_NED (ArduPilot's pair): the older stamp while
both come every period; a position that comes slower than the attitude (a router's 4 Hz) carried
forward to the attitude's stamp on its velocity and the commanded thrust's acceleration (scaled to
its own hover level), from each new position on, its staleness counted from the position's
arrival; none of that when off or too old."""
from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from fc_companion.config import ProfileConfig
from fc_companion.autopilots import dialect
from fc_companion.vehicle import GRAVITY_M_S2, MAX_CARRIED_G, VehicleView


def _view(extrapolation_s: float = 0.5) -> VehicleView:
    return VehicleView(dialect(ProfileConfig(autopilot="ardupilot")), 1, 1, state_source="attitude_position",
                       position_extrapolation_s=extrapolation_s)


def _att(v: VehicleView, t_ms: int, rx: float, pitch_rad: float = 0.0) -> list[str]:
    """An ATTITUDE_QUATERNION at autopilot time t_ms (NED; pitch about the body y axis)."""
    m = SimpleNamespace(time_boot_ms=t_ms, q1=math.cos(pitch_rad / 2), q2=0.0, q3=math.sin(pitch_rad / 2), q4=0.0,
                        rollspeed=0.0, pitchspeed=0.0, yawspeed=0.0)
    return v._on_ATTITUDE_QUATERNION(m, rx, None)


def _pos(v: VehicleView, t_ms: int, rx: float, x=0.0, z=-2.0, vx=0.0, vz=0.0) -> list[str]:
    m = SimpleNamespace(time_boot_ms=t_ms, x=x, y=0.0, z=z, vx=vx, vy=0.0, vz=vz)
    return v._on_LOCAL_POSITION_NED(m, rx, None)


def _both_every_period(v: VehicleView, rx=None, thrust_n=None) -> None:
    """Five periods of both messages at 50 Hz, stamps 1000-1080 ms (received at their stamps, or at
    ``rx``); with ``thrust_n`` commanded each period."""
    for k in range(5):
        t = 1000 + 20 * k
        _pos(v, t, t / 1000.0 if rx is None else rx)
        _att(v, t, t / 1000.0 if rx is None else rx)
        if thrust_n is not None:
            v.note_thrust(thrust_n, 0.02)


def test_both_every_period_carry_the_older_stamp_as_before():
    v = _view()
    stamps = []
    for k in range(10):
        t = 1000 + 20 * k
        _pos(v, t, t / 1000.0, x=0.02 * k, vx=1.0)
        if _att(v, t + 5, (t + 5) / 1000.0):
            stamps.append(v.sample.stamp_ms)
        assert v.sample.state.pos_m[0] == pytest.approx(0.02 * k)       # the position as sent
        assert v.sample.position_rx_s is None
    assert stamps == [1000 + 20 * k for k in range(10)]
    assert v.counters["position_carried"] == 0


def test_a_slow_position_is_carried_to_each_attitude_and_restarts_at_each_new_one():
    v = _view()
    # 50 Hz both, then the position at 4 Hz (every 250 ms) while the attitude keeps 50 Hz, its
    # stamps sometimes equal to the position's (ArduPilot sends both from one loop)
    _both_every_period(v, rx=0.0)
    t_pos = 1080
    seen = []
    for t in range(1100, 1600, 20):
        new = _att(v, t, t / 1000.0, pitch_rad=-0.1)
        if t - t_pos >= 250:
            # a new position, as sent, after the attitude of the same stamp (that attitude's state
            # was carried from the one before: the next restarts from this one)
            t_pos = t
            new += _pos(v, t_pos, t / 1000.0, x=1.0, vx=2.0, vz=-0.5)
        if new:
            seen.append(v.sample.stamp_ms)
            dt = (t - t_pos) / 1000.0
            st = v.sample.state
            if t_pos == 1340 and t > t_pos:
                # pitch −0.1 (nose down, NED): the thrust that holds the altitude leans forward,
                # g·tan(0.1) north; no vertical acceleration
                ax = GRAVITY_M_S2 * math.tan(0.1)
                assert st.pos_m[0] == pytest.approx(1.0 + 2.0 * dt + 0.5 * ax * dt * dt, rel=1e-6)
                assert st.vel_m_s[0] == pytest.approx(2.0 + ax * dt, rel=1e-6)
                assert st.pos_m[2] == pytest.approx(2.0 + 0.5 * dt, rel=1e-6)     # paper frame: z up
                assert st.vel_m_s[2] == pytest.approx(0.5, rel=1e-6)
    # a state at every attitude once the position is 50 ms behind (until then it might be the
    # streams' phase): none waits for the position after
    assert seen == list(range(1140, 1600, 20))
    assert v.counters["position_carried"] > 15
    # a tilt the other way, sideways too: the lean's direction (roll about x: east)
    v2 = _view()
    _both_every_period(v2, rx=0.0)
    m = SimpleNamespace(time_boot_ms=1200, q1=math.cos(0.05), q2=math.sin(0.05), q3=0.0, q4=0.0,
                        rollspeed=0.0, pitchspeed=0.0, yawspeed=0.0)
    v2._on_ATTITUDE_QUATERNION(m, 0.2, None)               # roll +0.1 rad (right wing down, NED)
    ay_east = GRAVITY_M_S2 * math.tan(0.1)
    assert v2.sample.state.vel_m_s[1] == pytest.approx(-ay_east * 0.12, rel=1e-6)     # paper y: west
    assert v2.sample.state.vel_m_s[0] == pytest.approx(0.0, abs=1e-12)

def test_a_carried_state_is_as_stale_as_its_position():
    v = _view()
    _both_every_period(v)
    _pos(v, 1150, 1.15)               # a 70 ms gap: the position now comes slower
    _att(v, 1200, 1.20)
    assert v.sample.stamp_ms == 1200 and v.sample.position_rx_s == 1.15
    assert v.state_age(1.25) == pytest.approx(0.10)      # from the position's arrival
    assert v.sample.rx_s == 1.20                          # the state's own (the link delay's)


def test_no_carrying_beyond_the_limit_off_or_for_an_attitude_that_lags():
    v = _view(0.2)
    _both_every_period(v, rx=0.0)
    assert _att(v, 1200, 0.2) == ["state"]                # 120 ms behind: carried
    assert _att(v, 1300, 0.3) == []                        # 220 ms: beyond 0.2 s, no new state
    assert v.sample.stamp_ms == 1200                       # ages on until stale
    off = _view(0.0)
    _both_every_period(off, rx=0.0)
    assert _att(off, 1200, 0.2) == [] and off.sample.stamp_ms == 1080
    # the attitude the older one: the state waits for it (nothing carried backwards)
    lag = _view()
    _att(lag, 1000, 0.0)
    _pos(lag, 1000, 0.0)
    _pos(lag, 1200, 0.2)
    assert lag.sample.stamp_ms == 1000 and lag.counters["position_carried"] == 0


def test_a_carried_position_follows_the_commanded_thrust_against_its_own_hover_level():
    v = _view()
    # the controller's hover thrust is 5 % below its model's weight (what its integral holds)
    _both_every_period(v, rx=0.0, thrust_n=0.95 * 3.0 * GRAVITY_M_S2)
    for t in (1100, 1120, 1140):
        _att(v, t, t / 1000.0)
    # steady at its own hover level: a carried hover does not sink
    assert v.sample.stamp_ms == 1140 and v.counters["position_carried"] == 1     # 60 ms behind
    assert v.sample.state.vel_m_s[2] == pytest.approx(0.0, abs=1e-9)
    assert v.sample.state.pos_m[2] == pytest.approx(2.0, abs=1e-9)
    # 20 % above it: climbing at 0.2 g from the last carried state on (paper frame: z up); the level
    # moves slowly (2 s), so it stays near the hover one
    v.note_thrust(1.2 * 0.95 * 3.0 * GRAVITY_M_S2, 0.02)
    _att(v, 1160, 1.16)
    assert v.sample.state.vel_m_s[2] == pytest.approx(0.2 * GRAVITY_M_S2 * 0.02, rel=0.02)
    # with the autopilot's thrust lag (first order, 50 ms): a step takes effect gradually, 20 ms
    # into it 0.4 of the way
    lag = _view()
    lag.thrust_tau_s = 0.05
    _both_every_period(lag, rx=0.0, thrust_n=3.0 * GRAVITY_M_S2)
    for t in (1100, 1120, 1140):
        _att(lag, t, t / 1000.0)
    lag.note_thrust(1.2 * 3.0 * GRAVITY_M_S2, 0.02)
    _att(lag, 1160, 1.16)
    assert lag.sample.state.vel_m_s[2] == pytest.approx(0.4 * 0.2 * GRAVITY_M_S2 * 0.02, rel=0.02)
    # none of it when carrying is off
    off = _view(0.0)
    off.note_thrust(30.0, 0.02)
    assert off._thrust is None
    # nor with ODOMETRY the state's source (PX4): nothing kept a tick
    odo = _view()
    _both_every_period(odo, rx=0.0)
    odo.saw_odometry = True
    odo.note_thrust(30.0, 0.02)
    assert odo._thrust is None


def test_a_thrust_far_above_its_level_is_bounded():
    """A command many times its recent level (a mean still settling): the carried acceleration is
    bounded at MAX_CARRIED_G, not followed to a position metres off in 250 ms."""
    v = _view()
    _both_every_period(v, rx=0.0)
    v.note_thrust(3.0, 0.02)
    v.note_thrust(30.0, 0.02)                   # ten times the level just learnt
    for t in (1100, 1120, 1140):
        _att(v, t, t / 1000.0)
    assert v.sample.state.vel_m_s[2] == pytest.approx((MAX_CARRIED_G - 1.0) * GRAVITY_M_S2 * 0.06, rel=1e-6)
