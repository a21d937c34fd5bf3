"""Thrust and desired attitude from the translational laws (eq. 9–13, corrected), and the
second-order command filter that gives φ_d, θ_d and their derivatives.

Deviation from eq. 11–13 (PAPER_NOTES): the paper's eq. 12–13 drop the U/m normalisation and divide
by cos ψ. We invert eq. 9 exactly: rotate (u_x, u_y) by −ψ into
    a = u_x cos ψ + u_y sin ψ = sθ cφ U/m,   b = u_x sin ψ − u_y cos ψ = sφ U/m,   c = u_z + g = cθ cφ U/m,
so θ_d = atan2(a, c), φ_d = atan2(b cos θ_d, c), U = m √(a² + b² + c²). Limits as PX4's position
controller applies them: c ≥ U_min/m (never push down), the thrust vector's tilt ≤ tilt_max (the
horizontal part is scaled down, vertical has priority), then U ≤ U_max by shortening the horizontal
part first.
"""
from __future__ import annotations

import cmath
import math

_tan = math.tan
from typing import NamedTuple

from fc_common.frames import quat_from_rotation


class ThrustAttitude(NamedTuple):
    thrust_n: float
    roll_rad: float
    pitch_rad: float
    thrust_saturated: bool
    tilt_saturated: bool


def invert_thrust(u_x: float, u_y: float, u_z: float, yaw_rad: float, mass_kg: float, g: float,
                  thrust_min_n: float, thrust_max_n: float, tilt_max_rad: float) -> ThrustAttitude:
    """(u_x, u_y, u_z, ψ) → (U, φ_d, θ_d) with thrust and tilt limits (see module docstring).
    A NamedTuple: built every control tick, a tuple costs a fraction of a frozen dataclass."""
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    a = u_x * cy + u_y * sy
    b = u_x * sy - u_y * cy
    c = u_z + g
    thrust_sat = tilt_sat = False
    c_min = thrust_min_n / mass_kg
    c_max = thrust_max_n / mass_kg
    if c < c_min:
        c, thrust_sat = c_min, True
    elif c > c_max:
        c, thrust_sat = c_max, True
    h = math.sqrt(a * a + b * b)
    h_tilt = c * _tan(tilt_max_rad)
    if h > h_tilt:
        scale = h_tilt / h
        a, b, h, tilt_sat = a * scale, b * scale, h_tilt, True
    n2 = a * a + b * b + c * c
    if n2 > c_max * c_max:
        # Vertical priority: keep c, shorten the horizontal part to fit the thrust bound.
        h_room = math.sqrt(max(0.0, c_max * c_max - c * c))
        if h > 0.0:
            scale = h_room / h
            a, b = a * scale, b * scale
        thrust_sat = True
        n2 = a * a + b * b + c * c
    pitch = math.atan2(a, c)
    roll = math.atan2(b * math.cos(pitch), c)
    return ThrustAttitude(mass_kg * math.sqrt(n2), roll, pitch, thrust_sat, tilt_sat)


def forward_thrust(thrust_n: float, roll_rad: float, pitch_rad: float, yaw_rad: float, mass_kg: float,
                   g: float) -> tuple[float, float, float]:
    """Eq. 9: (u_x, u_y, u_z) produced by thrust U at attitude (φ, θ, ψ)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    k = thrust_n / mass_kg
    return ((cy * sp * cr + sy * sr) * k, (sy * sp * cr - cy * sr) * k, cp * cr * k - g)


def thrust_direction(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, float, float]:
    """Body z axis in the world, R(φ, θ, ψ)·e_z (eq. 9's direction of U)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return (cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr)


def bodyz_to_attitude(zx: float, zy: float, zz: float, yaw_rad: float) -> tuple[float, float, float, float]:
    """The attitude whose body z axis is the thrust direction (zx, zy, zz) and whose heading is
    ``yaw_rad``, as a unit quaternion (w, x, y, z), body FLU → world NWU (PX4
    ``ControlMath::bodyzToAttitude``): y_c = (−sin ψ, cos ψ, 0), x_b = y_c × z_b, y_b = z_b × x_b.

    This is the setpoint an autopilot flies in attitude mode: its body z (the thrust) is the
    desired one whatever the vehicle's yaw is now. Its ZYX Euler angles are (φ_d, θ_d, ψ_ref) with
    φ_d, θ_d the inversion of eq. 9 at ψ_ref (not at the measured ψ: solving at the measured ψ and
    sending ψ_ref rotates the horizontal thrust by ψ_ref − ψ; paper fidelity: attitude-setpoint)."""
    n = math.sqrt(zx * zx + zy * zy + zz * zz)
    if not n > 0.0:
        raise ValueError("thrust direction must be non-zero")
    zx, zy, zz = zx / n, zy / n, zz / n
    ycx, ycy = -math.sin(yaw_rad), math.cos(yaw_rad)
    xbx, xby, xbz = ycy * zz, -ycx * zz, ycx * zy - ycy * zx
    n = math.sqrt(xbx * xbx + xby * xby + xbz * xbz)
    if n < 1e-9:                               # body z horizontal along the heading: degenerate
        xbx, xby, xbz, n = 0.0, 0.0, 1.0, 1.0
    xbx, xby, xbz = xbx / n, xby / n, xbz / n
    ybx, yby, ybz = zy * xbz - zz * xby, zz * xbx - zx * xbz, zx * xby - zy * xbx
    r00, r01, r02 = xbx, ybx, zx
    r10, r11, r12 = xby, yby, zy
    r20, r21, r22 = xbz, ybz, zz
    return quat_from_rotation(r00, r01, r02, r10, r11, r12, r20, r21, r22)


class SecondOrderFilter:
    """ẍ = ω²(r − x) − 2ζω ẋ, propagated exactly for a piecewise-constant input r.

    ``advance(r, dt)`` moves the state over dt with r held; ``mean_accel(r, dt)`` is the average of ẍ
    over the next dt if r is held — the feed-forward that does not overshoot at reference kinks when
    the control is held for a whole period (PAPER_NOTES).
    """

    __slots__ = ("omega", "zeta", "x", "v", "_cache", "_dt_last", "_phi_last")

    def __init__(self, omega_rad_s: float, zeta: float):
        self.omega = omega_rad_s
        self.zeta = zeta
        self.x = 0.0
        self.v = 0.0
        self._cache: dict[float, tuple[float, float, float, float]] = {}
        self._dt_last = -1.0
        self._phi_last = (1.0, 0.0, 0.0, 1.0)

    def reset(self, x: float, v: float = 0.0) -> None:
        self.x, self.v = x, v

    def _transition(self, dt: float) -> tuple[float, float, float, float]:
        """e^{A dt} for A = [[0, 1], [−ω², −2ζω]] by Cayley–Hamilton, cached per dt (rounded to 1 ns)."""
        if abs(dt - self._dt_last) <= 1e-12:
            return self._phi_last
        key = round(dt, 9)
        phi = self._cache.get(key)
        if phi is not None:
            self._dt_last, self._phi_last = dt, phi
            return phi
        w, z = self.omega, self.zeta
        disc = z * z - 1.0
        if abs(disc) < 1e-12:                      # repeated root −ω
            lam = -w
            e = math.exp(lam * dt)
            a1 = dt * e
            a0 = (1.0 - lam * dt) * e
        else:
            root = cmath.sqrt(disc)
            l1, l2 = w * (-z + root), w * (-z - root)
            e1, e2 = cmath.exp(l1 * dt), cmath.exp(l2 * dt)
            a1 = ((e1 - e2) / (l1 - l2)).real
            a0 = ((l1 * e2 - l2 * e1) / (l1 - l2)).real
        # e^{A dt} = a0·I + a1·A
        phi = (a0, a1, -a1 * w * w, a0 - 2.0 * z * w * a1)
        if len(self._cache) >= 64:
            self._cache.clear()
        self._cache[key] = phi
        self._dt_last, self._phi_last = dt, phi
        return phi

    def predict(self, r: float, dt: float) -> tuple[float, float]:
        """State after dt with r held, without changing the filter."""
        # _transition's check of the last dt inlined (the tick calls this four times)
        p00, p01, p10, p11 = self._phi_last if abs(dt - self._dt_last) <= 1e-12 else self._transition(dt)
        ex = self.x - r
        return r + p00 * ex + p01 * self.v, p10 * ex + p11 * self.v

    def advance(self, r: float, dt: float) -> None:
        p00, p01, p10, p11 = self._phi_last if abs(dt - self._dt_last) <= 1e-12 else self._transition(dt)
        x, v = self.x, self.v
        ex = x - r
        self.x, self.v = r + p00 * ex + p01 * v, p10 * ex + p11 * v

    def advance_ramp(self, r0: float, r1: float, dt: float) -> None:
        """Advance over dt with the input ramping linearly from r0 to r1 (first-order hold), exactly:
        the ramp r0 + ρt (ρ = (r1 − r0)/dt) is tracked at x_p = r − 2ζρ/ω, v_p = ρ, and the error
        about it decays by the homogeneous transition."""
        if not dt > 0.0:
            return
        rho = (r1 - r0) / dt
        lag = 2.0 * self.zeta * rho / self.omega
        p00, p01, p10, p11 = self._transition(dt)
        ex, ev = self.x - (r0 - lag), self.v - rho
        self.x, self.v = r1 - lag + p00 * ex + p01 * ev, rho + p10 * ex + p11 * ev

    def accel(self, r: float) -> float:
        """Instantaneous ẍ with input r."""
        w = self.omega
        return w * w * (r - self.x) - 2.0 * self.zeta * w * self.v

    def mean_accel(self, r: float, dt: float) -> float:
        """(ẋ(t+dt) − ẋ(t))/dt with r held."""
        p00, p01, p10, p11 = self._phi_last if abs(dt - self._dt_last) <= 1e-12 else self._transition(dt)
        v = self.v
        return (p10 * (self.x - r) + p11 * v - v) / dt
