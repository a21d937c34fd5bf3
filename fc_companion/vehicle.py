"""What the daemon knows of the autopilot, built from its messages (pure: arrival times come in).

* identity learnt from the first autopilot heartbeat (or configured), messages of other systems
  ignored and counted;
* mode, armed state (and the timeline of their changes), landed state, sensor health and the
  pre-arm check bit of SYS_STATUS, estimator flags (ESTIMATOR_STATUS), parameters (decoded as the
  autopilot encodes them: PX4 bytewise, ArduPilot C cast), command ACKs, STATUSTEXT;
* the autopilot's clock: every time-stamped message feeds ``clock`` (an AutopilotClock) with its
  stamp and arrival time;
* the vehicle state, converted once from NED/FRD into the paper frame (``fc_common.frames``), from
  ODOMETRY or from ATTITUDE_QUATERNION + LOCAL_POSITION_NED; only the newest sample of each message
  is kept; a sample older than the one held is refused as out of order; time going back by more
  than ``reboot_backstep_s`` is an autopilot reboot.
"""
from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass

from fc_common.frames import ned_to_paper, quat_ned_to_paper, quat_to_euler
from fc_common.params import decode_param_value, param_id_text

from .link import M
from .datatypes import VehicleState, make_state

MAV_AUTOPILOT_INVALID = 8
MAV_TYPE_GCS = 6
NON_VEHICLE_TYPES = {6, 18, 26, 27}     # GCS, onboard controller, gimbal, ADSB... not autopilots
MAV_SYS_STATUS_PREARM_CHECK = 0x10000000
MAV_SYS_STATUS_AHRS = 0x200000
# SYS_STATUS sensor bits → names, for "waiting for ..." and refusal reports
SENSOR_NAMES = {0x1: "gyro", 0x2: "accelerometer", 0x4: "magnetometer", 0x8: "absolute pressure",
                0x10: "differential pressure", 0x20: "GPS", 0x40: "optical flow", 0x80: "vision position",
                0x100: "laser position", 0x200: "external ground truth", 0x400: "angular rate control",
                0x800: "attitude stabilization", 0x1000: "yaw position", 0x2000: "altitude control",
                0x4000: "x/y position control", 0x8000: "motor outputs", 0x10000: "RC receiver",
                0x20000: "gyro 2", 0x40000: "accelerometer 2", 0x80000: "magnetometer 2", 0x100000: "geofence",
                0x200000: "AHRS/estimator", 0x400000: "terrain", 0x800000: "reverse motor", 0x1000000: "logging",
                0x2000000: "battery", 0x4000000: "proximity", 0x8000000: "satellite communication",
                0x10000000: "pre-arm check", 0x20000000: "obstacle avoidance", 0x40000000: "propulsion"}
# ESTIMATOR_STATUS flags a position controller needs (attitude, horizontal/vertical velocity and
# position); ESTIMATOR_ACCEL_ERROR (1024) and the GPS glitch flag (2048) report trouble
EST_ATTITUDE, EST_VEL_HORIZ, EST_VEL_VERT, EST_POS_HORIZ_REL, EST_POS_VERT_ABS = 1, 2, 4, 8, 32
EST_NEEDED = EST_ATTITUDE | EST_VEL_HORIZ | EST_VEL_VERT | EST_POS_HORIZ_REL | EST_POS_VERT_ABS
EST_ACCEL_ERROR = 1024

@dataclass(frozen=True, slots=True)
class StateSample:
    state: VehicleState        # paper frame; t_s = autopilot time (s since its boot)
    stamp_ms: int              # autopilot time of the sample, ms (lockstep echo)
    rx_s: float                # our arrival time (monotonic) of its newest part
    # the position's own arrival when it was carried forward to the attitude's stamp (None: rx_s);
    # the state's staleness counts from it
    position_rx_s: float | None = None

    @property
    def fresh_rx_s(self) -> float:
        """The arrival its staleness counts from: the position's when it was carried forward."""
        return self.rx_s if self.position_rx_s is None else self.position_rx_s


class VehicleView:
    def __init__(self, dialect, target_system: int = 0, target_component: int = 1,
                 reboot_backstep_s: float = 1.0, state_source: str = "auto", our_system: int = 1,
                 our_component: int = 191, clock=None, position_extrapolation_s: float = 0.0):
        self.dialect = dialect             # the autopilot's dialect (autopilots/): its modes, encodings
        self.clock = clock                 # AutopilotClock fed with every stamp (or None)
        self.param_bytewise = dialect.param_bytewise
        self.our_system = our_system
        self.our_component = our_component
        self.target_system = target_system
        self.target_component = target_component
        self.reboot_backstep_ms = int(reboot_backstep_s * 1000)
        self.state_source = state_source
        # ATTITUDE_QUATERNION + LOCAL_POSITION_NED: the longest lag of the position behind the
        # attitude carried forward to the attitude's stamp (0: never; _combine)
        self.extrapolate_ms = int(round(position_extrapolation_s * 1000))
        self.hb_rx_s: float | None = None
        self.hb_autopilot: tuple[int, float | None] | None = None   # (clock generation, its newest stamp) at it
        self.hb_count = 0
        self.base_mode = 0
        self.custom_mode = 0
        self.system_status = 0
        self.landed_state = 0          # MAV_LANDED_STATE
        self.sensors_ok: bool | None = None
        self.unhealthy_sensors: list[str] = []
        self.prearm_ok: bool | None = None      # None: the autopilot does not report the bit
        self.ahrs_ok: bool | None = None
        self.estimator_flags: int | None = None
        self.odometry_resets: int | None = None  # ODOMETRY reset_counter
        self.params: dict[str, float] = {}
        self.param_types: dict[str, int] = {}
        self.mode_timeline: list[tuple[float, str, bool]] = []   # (arrival, mode, armed) changes
        self.acks: dict[int, tuple[int, float]] = {}
        self.statustext: deque[tuple[float, int, str]] = deque(maxlen=50)
        self.sample: StateSample | None = None
        self._att = None               # (stamp_ms, q, rates, rx)
        self._pos = None               # (stamp_ms, pos, vel, rx)
        self._pos_gap_ms = 0           # LOCAL_POSITION_NED's last interval (its own stamps)
        self._carry = None             # (stamp_ms, pos, vel): the position carried forward (_combine)
        self._thrust = None            # (the commanded thrust in effect, its low-passed vertical part), N
        self.thrust_tau_s = 0.0        # the autopilot's thrust lag (controller.inner_loop.thrust_tau_s)
        self._last_ms: dict[str, int] = {}   # newest autopilot time per stamped message type
        self.saw_odometry = False
        self.rates = None              # runtime.stream_rates.StreamRates fed with every new state stamp (or None)
        self.counters = Counter()
        self.peer = None               # address of the autopilot's last heartbeat

    @classmethod
    def handled_ids(cls) -> set[int]:
        """Message ids this view reads (a handler ``_on_<NAME>`` each)."""
        out = set()
        for name in dir(cls):
            if name.startswith("_on_"):
                mid = getattr(M, "MAVLINK_MSG_ID_" + name[4:], None)
                if mid is not None:
                    out.add(mid)
        return out

    # ------------------------------------------------------------------ derived
    @property
    def known(self) -> bool:
        return self.hb_rx_s is not None

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        return self.dialect.mode_name(self.custom_mode)

    def heartbeat_age_autopilot(self, mono_s: float) -> float | None:
        """How far the autopilot's own clock (its stamps, extrapolated only since the newest one
        arrived) has advanced since its last heartbeat; None without stamps on both sides (or across
        a reboot of the clock)."""
        c, hb = self.clock, self.hb_autopilot
        if c is None or hb is None or hb[1] is None or hb[0] != c.generation:
            return None
        now = c.stamped_now(mono_s)
        return None if now is None else max(0.0, now - hb[1])

    def state_age(self, now: float) -> float:
        return math.inf if self.sample is None else now - self.sample.fresh_rx_s

    # ------------------------------------------------------------------ input
    def handle(self, msg, rx_s: float, addr=None) -> list[str]:
        """Take one message; returns events: 'heartbeat', 'state', 'reboot', 'ack', 'param'."""
        src_sys = msg.get_srcSystem()
        src_comp = msg.get_srcComponent()
        tp = msg.get_type()
        if self.target_system == 0:
            if tp == "HEARTBEAT" and msg.autopilot != MAV_AUTOPILOT_INVALID and msg.type not in NON_VEHICLE_TYPES \
                    and src_comp == self.target_component:
                self.target_system = src_sys
            else:
                self.counters["before_identity"] += 1
                return []
        if src_sys != self.target_system or (src_comp != self.target_component and tp != "STATUSTEXT"):
            self.counters["foreign"] += 1
            return []
        h = _HANDLERS.get(tp)
        if h is None:
            return []
        return h(self, msg, rx_s, addr)

    def _on_HEARTBEAT(self, m, rx, addr):
        self.hb_rx_s = rx
        c = self.clock
        # the autopilot's own time at this heartbeat: its newest stamp then (not extrapolated: a
        # heartbeat that arrives while the autopilot's clock is stalled is not ahead of its stamps)
        self.hb_autopilot = None if c is None or not c.synced else (c.generation, c.newest_stamp)
        self.hb_count += 1
        changed = (m.base_mode, m.custom_mode) != (self.base_mode, self.custom_mode) or self.hb_count == 1
        self.base_mode, self.custom_mode, self.system_status = m.base_mode, m.custom_mode, m.system_status
        self.peer = addr
        if changed:
            self.mode_timeline.append((rx, self.mode, self.armed))
        return ["heartbeat", "mode_change"] if changed else ["heartbeat"]

    def _on_EXTENDED_SYS_STATE(self, m, rx, addr):
        self.landed_state = m.landed_state
        return []

    def _on_SYS_STATUS(self, m, rx, addr):
        present, enabled, health = (m.onboard_control_sensors_present, m.onboard_control_sensors_enabled,
                                    m.onboard_control_sensors_health)
        need = present & enabled & ~MAV_SYS_STATUS_PREARM_CHECK
        bad = need & ~health
        self.sensors_ok = bad == 0
        self.unhealthy_sensors = [n for b, n in SENSOR_NAMES.items() if bad & b]
        # pre-arm check bit: ArduPilot sets it in present/enabled/health; PX4 only in health, once
        # it would arm (docs/sitl.md; PX4's SYS_STATUS.hpp), so on PX4 a clear bit means "not yet"
        if present & MAV_SYS_STATUS_PREARM_CHECK or self.dialect.prearm_bit_in_health_only:
            self.prearm_ok = bool(health & MAV_SYS_STATUS_PREARM_CHECK)
        else:
            self.prearm_ok = None
        self.ahrs_ok = bool(health & MAV_SYS_STATUS_AHRS) if present & enabled & MAV_SYS_STATUS_AHRS else None
        return []

    def _on_ESTIMATOR_STATUS(self, m, rx, addr):
        self.estimator_flags = int(m.flags)
        return []

    def _on_PARAM_VALUE(self, m, rx, addr):
        pid = param_id_text(m.param_id)
        ptype = int(m.param_type)
        self.params[pid] = decode_param_value(float(m.param_value), ptype, self.param_bytewise)
        self.param_types[pid] = ptype
        return ["param"]

    def _on_SYSTEM_TIME(self, m, rx, addr):
        if self.clock is not None and m.time_boot_ms > 0:
            self.clock.observe(m.time_boot_ms / 1000.0, rx)
        return []

    def _on_TIMESYNC(self, m, rx, addr):
        return ["timesync"]

    @property
    def estimator_ok(self) -> bool | None:
        """The estimate is usable for position control (ESTIMATOR_STATUS flags, else the AHRS bit of
        SYS_STATUS); None while neither was reported."""
        f = self.estimator_flags
        if f is not None:
            return (f & EST_NEEDED) == EST_NEEDED and not f & EST_ACCEL_ERROR
        return self.ahrs_ok

    def _on_COMMAND_ACK(self, m, rx, addr):
        ts, tc = getattr(m, "target_system", 0), getattr(m, "target_component", 0)
        if ts not in (0, self.our_system) or tc not in (0, self.our_component):
            self.counters["ack_not_ours"] += 1
            return []
        self.acks[m.command] = (m.result, rx)
        return ["ack"]

    def _on_STATUSTEXT(self, m, rx, addr):
        text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
        self.statustext.append((rx, m.severity, text.rstrip("\x00")))
        return ["statustext"]

    def _stamp(self, tp: str, stamp_ms: int) -> str:
        """'new'; 'same' (the held sample again: a lockstep sim re-announcing a frozen time, or a
        duplicated datagram); 'old' (older than the sample held: refused, counted); or 'reboot'
        (time went back by more than reboot_backstep_s)."""
        last = self._last_ms.get(tp)
        if last is None or stamp_ms > last:
            self._last_ms[tp] = stamp_ms
            if self.rates is not None:
                self.rates.observe(tp, stamp_ms * 1e-3)
            return "new"
        if stamp_ms == last:
            return "same"
        if last - stamp_ms > self.reboot_backstep_ms:
            return "reboot"
        self.counters["stale_sample"] += 1
        return "old"

    def _repeat(self, rx: float) -> list[str]:
        """The held sample arrived again: it is still the autopilot's current state (fresh)."""
        self.counters["repeated_sample"] += 1
        if self.sample is not None:
            s = self.sample
            self.sample = StateSample(s.state, s.stamp_ms, rx, s.position_rx_s)
            return ["state_repeat"]
        return []

    def _verdict(self, verdict: str, rx: float) -> list[str]:
        if verdict == "reboot":
            return self._reboot()
        if verdict == "same":
            return self._repeat(rx)
        return []

    def _reboot(self) -> list[str]:
        self.counters["reboots"] += 1
        self._last_ms.clear()
        if self.rates is not None:
            self.rates.reset()
        self.sample = None
        self._att = self._pos = None
        self.landed_state = 0
        self.sensors_ok = None
        self.prearm_ok = self.ahrs_ok = self.estimator_flags = self.odometry_resets = None
        if self.clock is not None:
            self.clock.reset()
        return ["reboot"]

    def _on_ODOMETRY(self, m, rx, addr):
        if self.state_source == "attitude_position":
            return []
        # a refused sample is checked before its stamp is looked at: it must not move the time
        # high-water mark (a NaN sample stamped in the future would make every good one "old", one
        # stamped far back would be taken for a reboot)
        q0, q1, q2, q3 = m.q
        # one sum catches any NaN/inf (inf − inf is NaN)
        if not math.isfinite(m.x + m.y + m.z + m.vx + m.vy + m.vz + m.rollspeed + m.pitchspeed + m.yawspeed
                             + q0 + q1 + q2 + q3):
            self.counters["nonfinite_state"] += 1
            return []
        n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        if abs(n - 1.0) > 1e-2:
            self.counters["bad_quaternion"] += 1
            return []
        stamp_ms = m.time_usec // 1000
        verdict = self._stamp("ODOMETRY", stamp_ms)
        if verdict != "new":
            return self._verdict(verdict, rx)
        self.saw_odometry = True
        events = ["state"]
        rc = int(getattr(m, "reset_counter", 0))
        if self.odometry_resets is not None and rc != self.odometry_resets:
            events.append("estimator_reset")
        self.odometry_resets = rc
        # NED/FRD → paper (fc_common.frames.quat_ned_to_paper, ned_to_paper), inlined: (w, x, −y, −z)
        q = (q0, q1, -q2, -q3)
        if n != 1.0:
            q = (q0 / n, q1 / n, -q2 / n, -q3 / n)
        # velocity is in the child frame (body FRD) as PX4 sends it: rotate into the world (paper)
        vb = (m.vx, -m.vy, -m.vz)
        vel = vb if m.child_frame_id in _WORLD_FRAMES else _rotate(q, vb)
        st = make_state(stamp_ms / 1000.0, (m.x, -m.y, -m.z), vel, quat_to_euler(q),
                          (m.rollspeed, -m.pitchspeed, -m.yawspeed))
        self.sample = StateSample(st, stamp_ms, rx)
        if self.clock is not None:
            self.clock.observe(stamp_ms / 1000.0, rx)
        return events

    def _on_ATTITUDE_QUATERNION(self, m, rx, addr):
        if self.state_source == "odometry" or (self.state_source == "auto" and self.saw_odometry):
            return []
        values = (m.q1, m.q2, m.q3, m.q4, m.rollspeed, m.pitchspeed, m.yawspeed)
        if not all(math.isfinite(v) for v in values):
            self.counters["nonfinite_state"] += 1
            return []
        if abs(math.sqrt(m.q1 * m.q1 + m.q2 * m.q2 + m.q3 * m.q3 + m.q4 * m.q4) - 1.0) > 1e-2:
            self.counters["bad_quaternion"] += 1
            return []
        verdict = self._stamp("ATTITUDE_QUATERNION", m.time_boot_ms)
        if verdict != "new":
            return self._verdict(verdict, rx) if verdict != "same" or self._pos is None else []
        self._att = (m.time_boot_ms, (m.q1, m.q2, m.q3, m.q4), (m.rollspeed, m.pitchspeed, m.yawspeed), rx)
        if self.clock is not None:
            self.clock.observe(m.time_boot_ms / 1000.0, rx)
        return self._combine()

    def _on_LOCAL_POSITION_NED(self, m, rx, addr):
        if self.state_source == "odometry" or (self.state_source == "auto" and self.saw_odometry):
            return []
        values = (m.x, m.y, m.z, m.vx, m.vy, m.vz)
        if not all(math.isfinite(v) for v in values):
            self.counters["nonfinite_state"] += 1
            return []
        verdict = self._stamp("LOCAL_POSITION_NED", m.time_boot_ms)
        if verdict != "new":
            return self._verdict(verdict, rx)
        if self._pos is not None:
            self._pos_gap_ms = m.time_boot_ms - self._pos[0]
        self._pos = (m.time_boot_ms, (m.x, m.y, m.z), (m.vx, m.vy, m.vz), rx)
        if self.clock is not None:
            self.clock.observe(m.time_boot_ms / 1000.0, rx)
        return self._combine()

    def _combine(self) -> list[str]:
        """A state from the newest attitude and position samples; its stamp is the older of the two
        (in lockstep both carry the same stamp and the state appears once both have arrived). A
        position that comes more than EXTRAPOLATE_AFTER_MS apart, or lags the attitude by more (a
        router's 4 Hz stream, a slow radio), is carried forward to the attitude's stamp, by at most
        ``extrapolate_ms``: the state keeps the attitude's rate and the controller is not left
        holding one command a whole position period (``_carried``)."""
        if self._att is None or self._pos is None:
            return []
        a, p = self._att, self._pos
        held = self.sample
        lag_ms = a[0] - p[0]
        carried = 0 < lag_ms <= self.extrapolate_ms and (lag_ms > EXTRAPOLATE_AFTER_MS
                                                         or self._pos_gap_ms > EXTRAPOLATE_AFTER_MS)
        stamp = a[0] if carried else min(a[0], p[0])
        if held is not None and stamp <= held.stamp_ms:
            return []
        q = quat_ned_to_paper(a[1])
        n = math.sqrt(sum(c * c for c in q))
        if abs(n - 1.0) > 1e-2:
            self.counters["bad_quaternion"] += 1
            return []
        q = tuple(c / n for c in q)
        pos, vel = self._carried(a) if carried else (p[1], p[2])
        st = make_state(stamp / 1000.0, ned_to_paper(pos), ned_to_paper(vel), quat_to_euler(q),
                          ned_to_paper(a[2]))
        if carried:
            self.counters["position_carried"] += 1
            self.sample = StateSample(st, stamp, max(a[3], p[3]), p[3])
        else:
            self._carry = None
            self.sample = StateSample(st, stamp, max(a[3], p[3]))
        return ["state"]

    def note_thrust(self, thrust_n: float | None, dt_s: float) -> None:
        """The thrust commanded this tick (the controller's newtons; None: none) for ``_carried``:
        in effect after the autopilot's lag ``thrust_tau_s`` (first order), and its vertical part
        low-passed over THRUST_MEAN_TAU_S, the level that holds the altitude in the controller's
        own units; ``dt_s`` the tick's autopilot time."""
        if thrust_n is None or self._att is None or self.saw_odometry or not self.extrapolate_ms:
            return                      # nothing to carry (lockstep, ODOMETRY: PX4's every tick)
        w, x, y, z = self._att[1]
        old = self._thrust
        dt = max(0.0, dt_s)
        if old is not None and self.thrust_tau_s > 0.0:
            thrust_n = old[0] + (thrust_n - old[0]) * min(1.0, dt / self.thrust_tau_s)
        vertical = thrust_n * (1.0 - 2.0 * (x * x + y * y))
        mean = vertical if old is None else old[1] + (vertical - old[1]) * min(1.0, dt / THRUST_MEAN_TAU_S)
        self._thrust = (thrust_n, mean)

    def _carried(self, a) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """The position and velocity (NED) carried from the newest LOCAL_POSITION_NED (or the last
        carried ones since it) to the attitude sample ``a``'s stamp with the acceleration of the
        thrust in effect (note_thrust) along the attitude's thrust axis, scaled so that its recent
        vertical mean holds the altitude (the controller's model of the thrust is off by what its
        integral holds: 5 % in hover on the ArduPilot personality, and a carried hover sank on it
        unscaled), at most MAX_CARRIED_G times gravity; before any command, a thrust that holds the
        altitude: g·tan(tilt) along its lean."""
        p, c = self._pos, self._carry
        t0, pos, vel = (p[0], p[1], p[2]) if c is None or c[0] <= p[0] else c
        dt = (a[0] - t0) * 1e-3
        w, x, y, z = a[1]
        up = 1.0 - 2.0 * (x * x + y * y)        # the body z axis's vertical part (NED: down)
        th = self._thrust
        if th is not None and th[1] > 0.0:
            f = GRAVITY_M_S2 * min(MAX_CARRIED_G, th[0] / th[1])      # specific force, m/s²
        else:
            f = GRAVITY_M_S2 / up if up > 0.1 else 0.0       # holding the altitude (tilt below ~84°)
        # the thrust along the body's −z axis: −f · R·e_z, gravity down (NED)
        ax = -f * 2.0 * (x * z + w * y)
        ay = -f * 2.0 * (y * z - w * x)
        az = GRAVITY_M_S2 - f * up
        hh = 0.5 * dt * dt
        pos = (pos[0] + vel[0] * dt + ax * hh, pos[1] + vel[1] * dt + ay * hh, pos[2] + vel[2] * dt + az * hh)
        vel = (vel[0] + ax * dt, vel[1] + ay * dt, vel[2] + az * dt)
        self._carry = (a[0], pos, vel)
        return pos, vel


# a position this much apart, or behind the attitude, is carried forward (VehicleView._combine);
# below it (both streams every period, in some phase) the state carries the older stamp
EXTRAPOLATE_AFTER_MS = 50
GRAVITY_M_S2 = 9.81
THRUST_MEAN_TAU_S = 2.0      # the commanded thrust's vertical level that holds the altitude (note_thrust)
MAX_CARRIED_G = 2.0          # the largest specific force a carried position follows, in g (_carried)

_WORLD_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_FRD)
# message type -> its handler (VehicleView._on_<TYPE>), looked up once per message
_HANDLERS = {name[4:]: getattr(VehicleView, name) for name in dir(VehicleView) if name.startswith("_on_")}


def _rotate(q, v):
    """v rotated by unit quaternion q = (w, x, y, z) (body → world)."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 q_vec × v ; v' = v + w t + q_vec × t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty),
            vy + w * ty + (z * tx - x * tz),
            vz + w * tz + (x * ty - y * tx))
