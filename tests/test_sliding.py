"""Integral sliding surfaces and laws (eq. 17–28): reaching-time bound and the boundary layer."""
import math

import pytest

from fc_companion.control.sliding import integrate, law, sat, surface


def test_sat_is_the_boundary_layer_clip():
    assert sat(0.3) == 0.3
    assert sat(5.0) == 1.0
    assert sat(-5.0) == -1.0


def _reach_time(s0_target, d, k, beta=1.0, lam=1.0, ki=1.0, dt=1e-4):
    """Simulate ẍ = u + d under eq. 23 from rest with an error chosen so s(0) = s0_target."""
    e, de, integral = s0_target / lam, 0.0, 0.0      # s0 = λ e0
    t = 0.0
    s = surface(e, de, integral, lam, ki)
    assert s == pytest.approx(s0_target)
    while abs(s) > beta:
        u = law(0.0, e, de, s, lam, ki, k, beta)
        acc = u + d                                  # reference at rest, ẍ_d = 0
        integral += e * dt
        e += de * dt
        de += acc * dt
        t += dt
        s = surface(e, de, integral, lam, ki)
        assert t < 100.0
    return t


@pytest.mark.parametrize("s0,d,k", [(5.0, 0.5, 2.0), (-8.0, 1.2, 3.0), (3.0, -0.9, 1.0), (12.0, 9.0, 10.0)])
def test_reaching_within_bound(s0, d, k):
    # ṡ = d − k·sign(s) outside the layer → |s| shrinks at least at k − |d|.
    bound = (abs(s0) - 1.0) / (k - abs(d))       # time to reach |s| = β = 1
    t = _reach_time(s0, d, k)
    assert t <= bound + 1e-3
    # and the bound is tight when d opposes the sliding motion
    if math.copysign(1.0, d) == math.copysign(1.0, s0):
        assert t == pytest.approx(bound, rel=1e-2)


def test_inside_layer_s_decays_exponentially_and_stays():
    lam, ki, k, beta, d, dt = 1.0, 1.0, 4.0, 1.0, 0.0, 1e-4
    e, de, integral = 0.5, 0.0, 0.0
    s_hist = []
    for _ in range(int(3.0 / dt)):
        s = surface(e, de, integral, lam, ki)
        u = law(0.0, e, de, s, lam, ki, k, beta)
        integral += e * dt
        e += de * dt
        de += (u + d) * dt
        s_hist.append(s)
    # inside |s| < β the law is linear: ṡ = −(k/β) s  → s(t) = s0 e^{−kt/β}
    assert s_hist[int(1.0 / dt)] == pytest.approx(0.5 * math.exp(-4.0), rel=2e-3)
    assert max(abs(v) for v in s_hist) <= 0.5 + 1e-12


def test_integrate_freezes_and_clamps():
    assert integrate(0.1, 1.0, 0.5, True, 1.0) == 0.1
    assert integrate(0.1, 1.0, 0.5, False, 1.0) == pytest.approx(0.6)
    assert integrate(0.9, 1.0, 0.5, False, 1.0) == 1.0
    assert integrate(-0.9, -1.0, 0.5, False, 1.0) == -1.0
