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


def _rot_from_quat(q):
    w, x, y, z = q
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def test_bodyz_to_attitude_puts_body_z_on_the_thrust_and_x_on_the_heading():
    """The quaternion's rotation matrix (computed here from the quaternion itself) has its third
    column on the requested direction and its first column in the vertical plane of the heading."""
    from fc_companion.control.allocation import bodyz_to_attitude
    rng = random.Random(3)
    for _ in range(200):
        z = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0.3, 1.0))
        n = math.sqrt(sum(c * c for c in z))
        zn = tuple(c / n for c in z)
        yaw = rng.uniform(-math.pi, math.pi)
        q = bodyz_to_attitude(*z, yaw)
        assert math.isclose(sum(c * c for c in q), 1.0, abs_tol=1e-12)
        R = _rot_from_quat(q)
        assert [R[i][2] for i in range(3)] == pytest.approx(zn, abs=1e-12)
        xb = [R[i][0] for i in range(3)]
        # x_b lies in the vertical plane through the heading, pointing forward
        assert -math.sin(yaw) * xb[0] + math.cos(yaw) * xb[1] == pytest.approx(0.0, abs=1e-12)
        assert math.cos(yaw) * xb[0] + math.sin(yaw) * xb[1] > 0.0


def test_bodyz_to_attitude_euler_angles_are_the_inversion_at_the_yaw_reference():
    """Its ZYX angles are (φ_d, θ_d, ψ_ref) with φ_d, θ_d from eq. 9 inverted at ψ_ref."""
    from fc_common.frames import quat_to_euler
    from fc_companion.control.allocation import bodyz_to_attitude
    rng = random.Random(5)
    for _ in range(200):
        ux, uy, uz = rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-3, 3)
        yaw = rng.uniform(-3.0, 3.0)
        ta = invert_thrust(ux, uy, uz, yaw, 1.0, G, 0.0, 1e3, 1.4)
        q = bodyz_to_attitude(ux, uy, uz + G, yaw)
        assert quat_to_euler(q) == pytest.approx((ta.roll_rad, ta.pitch_rad, yaw), abs=1e-9)


@pytest.mark.parametrize("zeta", [0.7, 1.0, 1.5])
def test_filter_ramp_advance_matches_fine_euler(zeta):
    """advance_ramp (first-order hold of the input: the filter over a gap of the sample stream) is
    the exact solution for an input ramping from r0 to r1 over dt."""
    w, dt, r0, r1 = 50.0, 0.26, 0.04, 0.11
    f = SecondOrderFilter(w, zeta)
    f.reset(0.05, 0.2)
    f.advance_ramp(r0, r1, dt)
    x, v, h = 0.05, 0.2, 1e-6
    n = int(round(dt / h))
    for k in range(n):
        r = r0 + (r1 - r0) * (k * h) / dt
        a = w * w * (r - x) - 2 * zeta * w * v
        x += v * h
        v += a * h
    assert f.x == pytest.approx(x, abs=2e-5) and f.v == pytest.approx(v, abs=2e-3)
    # a constant input is the ordinary advance
    g, g2 = SecondOrderFilter(w, zeta), SecondOrderFilter(w, zeta)
    g.reset(0.1, -0.3)
    g2.reset(0.1, -0.3)
    g.advance_ramp(0.2, 0.2, 0.03)
    g2.advance(0.2, 0.03)
    assert (g.x, g.v) == pytest.approx((g2.x, g2.v), abs=1e-12)
