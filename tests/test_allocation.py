"""Thrust/attitude inversion (eq. 9–13, corrected) and the command filter."""
import math
import random

import pytest

from fc_companion.control.allocation import SecondOrderFilter, forward_thrust, invert_thrust

M, G = 0.74, 9.81


def test_round_trip_through_eq9():
    rng = random.Random(3)
    for _ in range(500):
        ux, uy, uz = rng.uniform(-4, 4), rng.uniform(-4, 4), rng.uniform(-5, 5)
        psi = rng.uniform(-math.pi, math.pi)
        ta = invert_thrust(ux, uy, uz, psi, M, G, 0.0, 1e3, 1.4)
        assert not ta.tilt_saturated and not ta.thrust_saturated
        fx, fy, fz = forward_thrust(ta.thrust_n, ta.roll_rad, ta.pitch_rad, psi, M, G)
        assert (fx, fy, fz) == pytest.approx((ux, uy, uz), abs=1e-9)


def test_hover_is_level_mg():
    ta = invert_thrust(0.0, 0.0, 0.0, 0.3, M, G, 0.5, 14.5, 0.6)
    assert ta.thrust_n == pytest.approx(M * G)
    assert ta.roll_rad == pytest.approx(0.0) and ta.pitch_rad == pytest.approx(0.0)


def test_tilt_limit_keeps_vertical_and_direction():
    ta = invert_thrust(30.0, 0.0, 0.0, 0.0, M, G, 0.5, 100.0, 0.5)
    assert ta.tilt_saturated
    fx, fy, fz = forward_thrust(ta.thrust_n, ta.roll_rad, ta.pitch_rad, 0.0, M, G)
    assert fz == pytest.approx(0.0, abs=1e-9)                 # vertical kept
    assert math.atan2(math.hypot(fx, fy), fz + G) == pytest.approx(0.5)
    assert fy == pytest.approx(0.0, abs=1e-9) and fx > 0


def test_thrust_limits():
    lo = invert_thrust(0.0, 0.0, -20.0, 0.0, M, G, 0.5, 14.5, 0.6)
    assert lo.thrust_saturated and lo.thrust_n == pytest.approx(0.5)
    hi = invert_thrust(3.0, 0.0, 20.0, 0.0, M, G, 0.5, 14.5, 0.6)
    assert hi.thrust_saturated and hi.thrust_n == pytest.approx(14.5)
    # vertical priority: all of the available thrust goes up
    assert hi.pitch_rad == pytest.approx(0.0, abs=1e-12)


def test_filter_matches_closed_form_critically_damped():
    w = 40.0
    f = SecondOrderFilter(w, 1.0)
    f.reset(0.0)
    dt, r = 0.01, 0.2
    for n in range(1, 30):
        f.advance(r, dt)
        t = n * dt
        x = r * (1.0 - (1.0 + w * t) * math.exp(-w * t))       # unit-step response, ζ = 1
        v = r * w * w * t * math.exp(-w * t)
        assert f.x == pytest.approx(x, abs=1e-12) and f.v == pytest.approx(v, abs=1e-10)


@pytest.mark.parametrize("zeta", [0.5, 0.7, 1.0, 1.5])
def test_filter_matches_fine_euler(zeta):
    w, dt, r = 30.0, 0.01, -0.3
    f = SecondOrderFilter(w, zeta)
    f.reset(0.1, 0.5)
    x, v = 0.1, 0.5
    h = 1e-6
    for _ in range(5):
        f.advance(r, dt)
        for _ in range(int(dt / h)):
            a = w * w * (r - x) - 2 * zeta * w * v
            x += v * h
            v += a * h
        assert f.x == pytest.approx(x, abs=2e-5) and f.v == pytest.approx(v, abs=2e-3)


def test_mean_accel_is_velocity_change_over_hold():
    f = SecondOrderFilter(40.0, 1.0)
    f.reset(0.0)
    a = f.mean_accel(0.1, 0.01)
    x_next, v_next = f.predict(0.1, 0.01)
    assert a == pytest.approx(v_next / 0.01)
    # the instantaneous value at a step is much larger than the mean over the hold
    assert f.accel(0.1) > 1.4 * a
