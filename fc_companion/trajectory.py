"""Reference trajectories: position, velocity, acceleration and yaw at time t (paper frame, SI).

* ``paper``: the public reconstruction of the §4 reference (PAPER_NOTES, "Scenario of §4").
* ``hover``: a fixed point and heading.
* ``waypoints``: straight segments joined by quintic (minimum-jerk) time scaling, so velocity and
  acceleration are continuous and zero at every waypoint; an optional dwell at each. With
  ``timing: constant_speed`` each segment is flown at ``speed_m_s`` with the velocity stepping at the
  corners (the square of the SITL benchmarks: what a position-target stream would ask for).
* ``helix``: a circle in x-y with a constant climb rate, heading fixed or along the path.

All generators are pure: ``__call__(t_s) -> Reference`` with no state.

:class:`Prelude` puts smooth legs in front of any of them: the climb of a take-off flown by the
controller and the transit from where the vehicle engaged to the trajectory's start, each a
minimum-jerk move whose duration keeps the peak speed and acceleration within limits (PX4's
MPC_TKO_SPEED / MPC_XY_VEL_MAX idea), so that no flight starts with a step in the reference.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from fc_common.schema import param

from .datatypes import Reference, make_reference

FOUR_PI = 4.0 * math.pi


@dataclass(frozen=True)
class HoverConfig:
    pos_m: tuple[float, ...] = param((0.0, 0.0, 1.0), lo=-1e4, hi=1e4, length=3, unit="m",
                                     doc="hover point x, y, z (paper frame, z up)")
    yaw_rad: float = param(0.0, lo=-math.pi, hi=math.pi, unit="rad")


@dataclass(frozen=True)
class Waypoint:
    pos_m: tuple[float, ...] = param(lo=-1e4, hi=1e4, length=3, unit="m", doc="x, y, z (z up)")
    yaw_rad: float = param(0.0, lo=-math.pi, hi=math.pi, unit="rad")
    dwell_s: float = param(0.0, lo=0.0, hi=3600.0, unit="s", doc="time held at this waypoint")


@dataclass(frozen=True)
class WaypointsConfig:
    points: tuple[Waypoint, ...] = param((), length=(1, 1000), doc="waypoints, flown in order")
    speed_m_s: float = param(1.0, lo=0.05, hi=20.0, unit="m/s",
                             doc="peak speed of a segment (min_jerk: duration = 1.875 · length / speed; "
                                 "constant_speed: the speed along the segment)")
    min_segment_s: float = param(1.0, lo=0.01, hi=600.0, unit="s", doc="shortest segment duration (min_jerk)")
    timing: str = param("min_jerk", choices=("min_jerk", "constant_speed"),
                        doc="min_jerk: rest to rest; constant_speed: velocity steps at the corners")


@dataclass(frozen=True)
class HelixConfig:
    center_m: tuple[float, ...] = param((0.0, 0.0, 1.0), lo=-1e4, hi=1e4, length=3, unit="m",
                                        doc="centre of the circle at t = 0 (z = start height)")
    radius_m: float = param(1.0, lo=0.0, hi=1e3, unit="m")
    angular_rate_rad_s: float = param(0.5, lo=-10.0, hi=10.0, unit="rad/s")
    climb_rate_m_s: float = param(0.1, lo=-10.0, hi=10.0, unit="m/s")
    yaw_mode: str = param("fixed", choices=("fixed", "tangent"), doc="heading fixed at 0 or along the path")


@dataclass(frozen=True)
class TrajectoryConfig:
    kind: str = param("paper", choices=("paper", "hover", "waypoints", "helix"))
    duration_s: float = param(50.0, lo=0.1, hi=86400.0, unit="s", doc="length of the flight")
    hover: HoverConfig = param(default_factory=HoverConfig)
    waypoints: WaypointsConfig = param(default_factory=WaypointsConfig)
    helix: HelixConfig = param(default_factory=HelixConfig)


class PaperTrajectory:
    """The §4 reference (PAPER_NOTES). Velocities and accelerations are the analytic derivatives of
    each stretch; they jump at the stretch ends (the paper's "abrupt changes")."""

    def __call__(self, t: float) -> Reference:
        # x
        if t <= FOUR_PI:
            x, vx, ax = 0.5 * math.cos(0.5 * t), -0.25 * math.sin(0.5 * t), -0.125 * math.cos(0.5 * t)
        elif t <= 20.0:
            x, vx, ax = 0.5, 0.0, 0.0
        elif t <= 30.0:
            x, vx, ax = 0.25 * t - 4.5, 0.25, 0.0
        else:
            x, vx, ax = 3.0, 0.0, 0.0
        # y
        if t <= FOUR_PI:
            y, vy, ay = 0.5 * math.sin(0.5 * t), 0.25 * math.cos(0.5 * t), -0.125 * math.sin(0.5 * t)
        elif t <= 20.0:
            y, vy, ay = 0.25 * t - 3.14, 0.25, 0.0
        elif t <= 30.0:
            y, vy, ay = 5.0 - math.pi, 0.0, 0.0
        elif t <= 40.0:
            y, vy, ay = -0.2358 * t + 8.94, -0.2358, 0.0
        else:
            y, vy, ay = -0.5, 0.0, 0.0
        # z
        if t < FOUR_PI:
            z, vz, az = 1.0 + 0.125 * t, 0.125, 0.0
        elif t <= 40.0:
            z, vz, az = 1.0 + math.pi / 2.0, 0.0, 0.0
        else:
            e = math.exp(-0.2 * t + 8.944)
            z, vz, az = e, -0.2 * e, 0.04 * e
        return make_reference(t, (x, y, z), (vx, vy, vz), (ax, ay, az), 0.0, 0.0, 0.0)


class HoverTrajectory:
    def __init__(self, cfg: HoverConfig):
        self._pos = tuple(float(v) for v in cfg.pos_m)
        self._yaw = cfg.yaw_rad

    def __call__(self, t: float) -> Reference:
        return make_reference(t, self._pos, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), self._yaw, 0.0, 0.0)


def _min_jerk(tau: float) -> tuple[float, float, float]:
    """Quintic time scaling s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and its first two τ-derivatives."""
    t2 = tau * tau
    t3 = t2 * tau
    return (t3 * (10.0 - 15.0 * tau + 6.0 * t2),
            30.0 * t2 * (1.0 - 2.0 * tau + t2),
            60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2))


class WaypointTrajectory:
    """Rest-to-rest straight segments with minimum-jerk timing; yaw blends the same way (shortest turn)."""

    def __init__(self, cfg: WaypointsConfig, start_pos_m: tuple[float, float, float] | None = None,
                 start_yaw_rad: float | None = None):
        pts = list(cfg.points)
        if not pts:
            raise ValueError("waypoints.points must hold at least one waypoint")
        self._constant = cfg.timing == "constant_speed"
        # (t_start, t_end, p0, p1, yaw0, dyaw) per moving segment; dwell segments have p0 == p1.
        self._segments: list[tuple[float, float, tuple, tuple, float, float]] = []
        prev = tuple(start_pos_m) if start_pos_m is not None else tuple(pts[0].pos_m)
        prev_yaw = start_yaw_rad if start_yaw_rad is not None else pts[0].yaw_rad
        t = 0.0
        for wp in pts:
            p1 = tuple(float(v) for v in wp.pos_m)
            length = math.dist(prev, p1)
            dyaw = math.atan2(math.sin(wp.yaw_rad - prev_yaw), math.cos(wp.yaw_rad - prev_yaw))
            if length > 0.0 or abs(dyaw) > 0.0:
                if self._constant:
                    dur = max(length / cfg.speed_m_s, 1e-3)
                else:
                    dur = max(cfg.min_segment_s, 1.875 * length / cfg.speed_m_s if length else 0.0)
                self._segments.append((t, t + dur, prev, p1, prev_yaw, dyaw))
                t += dur
            if wp.dwell_s > 0.0:
                self._segments.append((t, t + wp.dwell_s, p1, p1, wp.yaw_rad, 0.0))
                t += wp.dwell_s
            prev, prev_yaw = p1, wp.yaw_rad
        self._final = (prev, prev_yaw)
        self._starts = [s[0] for s in self._segments]
        self.duration_s = t

    def __call__(self, t: float) -> Reference:
        if t >= self.duration_s:
            p, yaw = self._final
            return make_reference(t, p, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), yaw, 0.0, 0.0)
        i = max(0, bisect.bisect_right(self._starts, t) - 1)
        t0, t1, p0, p1, yaw0, dyaw = self._segments[i]
        dur = t1 - t0
        tau = min(1.0, max(0.0, (t - t0) / dur))
        s, ds, dds = (tau, 1.0 if p0 != p1 else 0.0, 0.0) if self._constant else _min_jerk(tau)
        ds /= dur
        dds /= dur * dur
        d = (p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2])
        yaw = yaw0 + s * dyaw
        yaw = math.atan2(math.sin(yaw), math.cos(yaw))
        return make_reference(t, (p0[0] + s * d[0], p0[1] + s * d[1], p0[2] + s * d[2]),
                         (ds * d[0], ds * d[1], ds * d[2]), (dds * d[0], dds * d[1], dds * d[2]),
                         yaw, ds * dyaw, dds * dyaw)


class HelixTrajectory:
    """x = cx + r cos(ωt), y = cy + r sin(ωt), z = cz + v_z t. Starts on the circle at angle 0."""

    def __init__(self, cfg: HelixConfig):
        self._c = tuple(float(v) for v in cfg.center_m)
        self._r = cfg.radius_m
        self._w = cfg.angular_rate_rad_s
        self._vz = cfg.climb_rate_m_s
        self._tangent = cfg.yaw_mode == "tangent"

    def __call__(self, t: float) -> Reference:
        r, w = self._r, self._w
        c, s = math.cos(w * t), math.sin(w * t)
        pos = (self._c[0] + r * c, self._c[1] + r * s, self._c[2] + self._vz * t)
        vel = (-r * w * s, r * w * c, self._vz)
        acc = (-r * w * w * c, -r * w * w * s, 0.0)
        if self._tangent and r > 0.0 and w != 0.0:
            yaw = math.atan2(vel[1], vel[0])
            return make_reference(t, pos, vel, acc, yaw, w, 0.0)
        return make_reference(t, pos, vel, acc, 0.0, 0.0, 0.0)


def make_trajectory(cfg: TrajectoryConfig, start_pos_m: tuple[float, float, float] | None = None,
                    start_yaw_rad: float | None = None):
    """The generator named by ``cfg.kind``. ``start_pos_m`` lets a waypoint plan begin where the
    vehicle is (the daemon passes the position at engagement)."""
    if cfg.kind == "paper":
        return PaperTrajectory()
    if cfg.kind == "hover":
        return HoverTrajectory(cfg.hover)
    if cfg.kind == "waypoints":
        return WaypointTrajectory(cfg.waypoints, start_pos_m, start_yaw_rad)
    if cfg.kind == "helix":
        return HelixTrajectory(cfg.helix)
    raise ValueError(f"unknown trajectory kind {cfg.kind!r}")


def min_jerk_duration(distance_m: float, v_max_m_s: float, a_max_m_s2: float, min_s: float = 0.0) -> float:
    """Shortest minimum-jerk move over ``distance_m`` within a peak speed and acceleration: the
    quintic's peak speed is 1.875·d/T and its peak acceleration 5.7735·d/T²."""
    if distance_m <= 0.0:
        return min_s
    return max(min_s, 1.875 * distance_m / v_max_m_s, math.sqrt(5.7735 * distance_m / a_max_m_s2))


class Shifted:
    """``inner`` from its own time ``t0_s`` on (a trajectory resumed where it was left):
    ``ref(t) = inner(t0_s + t)``, stamped ``t``."""

    def __init__(self, inner, t0_s: float):
        self.inner = inner
        self.t0_s = float(t0_s)

    def __call__(self, t: float) -> Reference:
        r = self.inner(self.t0_s + t)
        return make_reference(t, r.pos_m, r.vel_m_s, r.acc_m_s2, r.yaw_rad, r.yaw_rate_rad_s, r.yaw_acc_rad_s2)


class Prelude:
    """Legs flown before a trajectory: from ``start_pos_m`` through each leg's target (minimum-jerk,
    within the leg's speed and acceleration limits, yaw held), then ``inner`` with its time shifted.

    ``legs``: (target_pos_m or None for "the inner trajectory's start", v_max, a_max, label).
    ``segment(t)`` names the part flown at t (the leg's label, or "main")."""

    def __init__(self, inner, start_pos_m, start_yaw_rad: float, legs, min_leg_s: float = 0.5,
                 hold_yaw: bool = True):
        self.inner = inner
        ref0 = inner(0.0)
        self._legs = []
        t = 0.0
        prev = tuple(float(v) for v in start_pos_m)
        yaw0 = start_yaw_rad
        for target, v_max, a_max, label in legs:
            p1 = tuple(float(v) for v in (ref0.pos_m if target is None else target))
            d = math.dist(prev, p1)
            if d < 0.01:
                prev = p1
                continue
            dur = min_jerk_duration(d, v_max, a_max, min_leg_s)
            self._legs.append((t, t + dur, prev, p1, label))
            t += dur
            prev = p1
        self._yaw0 = yaw0 if hold_yaw else ref0.yaw_rad
        self._yaw1 = ref0.yaw_rad
        dyaw = abs(math.atan2(math.sin(self._yaw1 - self._yaw0), math.cos(self._yaw1 - self._yaw0)))
        if not self._legs and dyaw > 0.01:            # turn on the spot (at most ~1 rad/s)
            dur = max(min_leg_s, 1.875 * dyaw)
            self._legs.append((0.0, dur, prev, prev, "turn"))
            t = dur
        self.prelude_s = t

    def segment(self, t: float) -> str:
        for t0, t1, _p0, _p1, label in self._legs:
            if t < t1:
                return label
        return "main"

    def __call__(self, t: float) -> Reference:
        if t >= self.prelude_s:
            r = self.inner(t - self.prelude_s)
            return make_reference(t, r.pos_m, r.vel_m_s, r.acc_m_s2, r.yaw_rad, r.yaw_rate_rad_s, r.yaw_acc_rad_s2)
        for i, (t0, t1, p0, p1, _label) in enumerate(self._legs):
            if t < t1:
                break
        dur = t1 - t0
        s, ds, dds = _min_jerk(min(1.0, max(0.0, (t - t0) / dur)))
        ds /= dur
        dds /= dur * dur
        d = (p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2])
        # yaw: the engaged heading through the legs, turned to the trajectory's over the last leg
        last = i == len(self._legs) - 1
        dyaw = math.atan2(math.sin(self._yaw1 - self._yaw0), math.cos(self._yaw1 - self._yaw0)) if last else 0.0
        yaw = self._yaw0 + (s * dyaw if last else 0.0)
        return make_reference(t, (p0[0] + s * d[0], p0[1] + s * d[1], p0[2] + s * d[2]),
                         (ds * d[0], ds * d[1], ds * d[2]), (dds * d[0], dds * d[1], dds * d[2]),
                         math.atan2(math.sin(yaw), math.cos(yaw)), ds * dyaw, dds * dyaw)
