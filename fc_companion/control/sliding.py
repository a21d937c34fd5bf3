"""Integral sliding surfaces and laws with boundary layer (eq. 17–28), one channel at a time.

For a channel with error e = actual − desired (eq. 22), its rate ė and integral I = ∫e dt:
    s = ė + λ e + k_I I                                   (eq. 17–21; y channel added, PAPER_NOTES)
    u = ẍ_d − λ ė − k_I e − k sat(s/β)                    (eq. 23–28)
With the plant ẍ = u + d this gives ṡ = d − k sat(s/β): outside the layer |s| falls at rate ≥ k − |d|,
so s reaches the layer within |s₀|/(k − |d|) (tests/test_sliding.py checks exactly that).

Anti-windup: the integral is frozen while the channel's output is saturated (conditional
integration) and clamped to ±limit in any case.
"""
from __future__ import annotations


def sat(x: float) -> float:
    """Boundary-layer saturation: x clipped to [−1, 1]."""
    if x > 1.0:
        return 1.0
    if x < -1.0:
        return -1.0
    return x


def surface(e: float, e_dot: float, integral: float, lam: float, k_i: float) -> float:
    """Sliding variable s = ė + λe + k_I ∫e (eq. 17–21)."""
    return e_dot + lam * e + k_i * integral


def law(acc_d: float, e: float, e_dot: float, s: float, lam: float, k_i: float, k: float,
        beta: float) -> float:
    """Control u = ẍ_d − λė − k_I e − k·sat(s/β) (eq. 23–28)."""
    return acc_d - lam * e_dot - k_i * e - k * sat(s / beta)


def integrate(integral: float, e: float, dt: float, frozen: bool, limit: float) -> float:
    """One step of I = ∫e dt with conditional integration and a clamp (anti-windup)."""
    if frozen:
        return integral
    integral += e * dt
    if integral > limit:
        return limit
    if integral < -limit:
        return -limit
    return integral
