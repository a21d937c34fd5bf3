"""Reference generators: the paper's reference, hover, waypoints, helix."""
import math

import pytest

from fc_common.schema import load_mapping
from fc_companion.trajectory import (HelixTrajectory, HelixConfig, PaperTrajectory, TrajectoryConfig,
                                     WaypointsConfig, WaypointTrajectory, make_trajectory)


def _num_diff(f, t, h=1e-6):
    a, b = f(t - h), f(t + h)
    return tuple((pb - pa) / (2 * h) for pa, pb in zip(a, b))


def test_paper_start_and_segment_values():
    ref = PaperTrajectory()
    r0 = ref(0.0)
    assert r0.pos_m == pytest.approx((0.5, 0.0, 1.0))
    assert r0.yaw_rad == 0.0
    assert ref(25.0).pos_m == pytest.approx((0.25 * 25 - 4.5, 5 - math.pi, 1 + math.pi / 2))
    assert ref(35.0).pos_m == pytest.approx((3.0, -0.2358 * 35 + 8.94, 1 + math.pi / 2))
    assert ref(45.0).pos_m == pytest.approx((3.0, -0.5, math.exp(-0.2 * 45 + 8.944)))


def test_paper_is_nearly_continuous_in_position():
    ref = PaperTrajectory()
    for tb in (4 * math.pi, 20.0, 30.0, 40.0):
        a, b = ref(tb - 1e-9).pos_m, ref(tb + 1e-9).pos_m
        assert max(abs(x - y) for x, y in zip(a, b)) < 0.01     # reconstruction's rounding (≤ 8 mm at 30 s)


@pytest.mark.parametrize("t", [1.0, 7.0, 15.0, 25.0, 35.0, 45.0])
def test_paper_derivatives_are_analytic(t):
    ref = PaperTrajectory()
    vel = _num_diff(lambda tt: ref(tt).pos_m, t)
    acc = _num_diff(lambda tt: ref(tt).vel_m_s, t)
    assert ref(t).vel_m_s == pytest.approx(vel, abs=1e-5)
    assert ref(t).acc_m_s2 == pytest.approx(acc, abs=1e-5)


def test_waypoints_rest_to_rest_and_continuous():
    cfg = load_mapping(WaypointsConfig, {"points": [{"pos_m": [0, 0, 1]}, {"pos_m": [2, 0, 1], "dwell_s": 1.0},
                                                    {"pos_m": [2, 2, 2], "yaw_rad": 1.0}], "speed_m_s": 1.0},
                       "test.yaml")
    traj = WaypointTrajectory(cfg)
    assert traj.duration_s > 0
    assert traj(0.0).pos_m == pytest.approx((0, 0, 1))
    end = traj(traj.duration_s + 1.0)
    assert end.pos_m == pytest.approx((2, 2, 2)) and end.yaw_rad == pytest.approx(1.0)
    # peak speed of the first segment as configured
    first_dur = 1.875 * 2.0 / 1.0
    mid = traj(first_dur / 2)
    assert math.hypot(*mid.vel_m_s) == pytest.approx(1.0, rel=1e-6)
    # velocity continuous everywhere (sampled), acceleration bounded
    prev = traj(0.0)
    t = 0.0
    while t < traj.duration_s:
        t += 0.01
        cur = traj(t)
        assert max(abs(a - b) for a, b in zip(cur.vel_m_s, prev.vel_m_s)) < 0.05
        prev = cur


def test_helix_closed_form():
    traj = HelixTrajectory(HelixConfig(center_m=(1.0, 2.0, 3.0), radius_m=2.0, angular_rate_rad_s=0.5,
                                       climb_rate_m_s=0.2, yaw_mode="tangent"))
    r = traj(2.0)
    assert r.pos_m == pytest.approx((1 + 2 * math.cos(1.0), 2 + 2 * math.sin(1.0), 3.4))
    assert r.vel_m_s == pytest.approx(_num_diff(lambda tt: traj(tt).pos_m, 2.0), abs=1e-6)
    assert r.acc_m_s2 == pytest.approx(_num_diff(lambda tt: traj(tt).vel_m_s, 2.0), abs=1e-6)
    assert r.yaw_rad == pytest.approx(math.atan2(r.vel_m_s[1], r.vel_m_s[0]))


def test_make_trajectory_by_kind():
    assert isinstance(make_trajectory(TrajectoryConfig()), PaperTrajectory)
    hover = make_trajectory(load_mapping(TrajectoryConfig, {"kind": "hover", "hover": {"pos_m": [1, 2, 3]}}, "t"))
    assert hover(5.0).pos_m == (1.0, 2.0, 3.0)
