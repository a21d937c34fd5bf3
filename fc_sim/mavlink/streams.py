"""The telemetry streams (PX4 ``mavlink_messages`` and ``streams/``): the builders of the ~20
messages the sim streams (PX4's onboard set), their rates per link (the configured defaults,
SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM groups) and the schedule that publishes what is due at
the current sim time; in lockstep, the state message and the period that follow it.

Everything NED/FRD on the wire: the firmware's estimate and setpoints (paper frame, NWU/FLU, read
through ``Autopilot.estimate()`` and ``Autopilot.views``) are converted here with
``fc_common.frames``. Hot path (lockstep ≥ 100× real time): ODOMETRY / ATTITUDE_QUATERNION /
LOCAL_POSITION_NED / ATTITUDE / HIGHRES_IMU / GLOBAL_POSITION_INT are encoded by
:class:`fc_common.fastmav.FastPacker` (one pre-compiled ``struct`` and fastcrc, the CRC pymavlink
itself uses) when the link is unsigned; the NED state is computed once per plant step."""
from __future__ import annotations

import math

from fc_common import frames
from fc_common.fastmav import FastPacker
from fc_common.fastmav import available as _fast_available
from fc_common.mav import mavlink2
from fc_common.modes import PX4_MAIN_AUTO, PX4_MAIN_OFFBOARD, px4_custom_mode
from fc_sim.config import STREAM_MESSAGES, SimConfig
from fc_sim.firmware import KIND_ATT, KIND_POS, KIND_RATE, MAIN_POSCTL, Autopilot
from fc_sim.mavlink.links import Link, Links, Stream

__all__ = ["Streams", "VERSION", "CAPABILITIES", "STATE_MSGS", "MSG_ID_BY_NAME", "NAME_BY_MSG_ID",
           "ONE_SHOT"]

M = mavlink2
VERSION = (0, 1, 0)
# Honest capability bits: only what the sim implements.
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION)
SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
           | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
           | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
           | M.MAV_SYS_STATUS_AHRS)
# PX4 puts MAV_SYS_STATUS_PREARM_CHECK in onboard_control_sensors_health only (set while the vehicle
# could arm in its current mode), never in present/enabled: src/modules/mavlink/streams/SYS_STATUS.hpp,
# and measured on PX4 SIH (docs/sitl.md)
PREARM = M.MAV_SYS_STATUS_PREARM_CHECK
MSG_ID_BY_NAME = dict(STREAM_MESSAGES)
NAME_BY_MSG_ID = {v: k for k, v in STREAM_MESSAGES.items()}
ONE_SHOT = {148: "AUTOPILOT_VERSION", 244: "MESSAGE_INTERVAL"}
STATE_MSGS = (331, 31, 32)
POSE_MSGS = (331, 31, 32, 30, 33, 105, 74, 141, 24, 29, 132)      # built from the NED state
_POSE = frozenset(POSE_MSGS)
EARTH_RADIUS_M = 6378137.0
MAG_NED_GAUSS = (0.21, 0.014, 0.43)       # Zurich-like field (PX4 SITL home)
FLOAT_NAN = float("nan")


# ---------------------------------------------------------------- fast encoders (fc_common.fastmav)
_FP = {name: FastPacker(getattr(M, f"MAVLink_{name.lower()}_message"))
       for name in ("ODOMETRY", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ATTITUDE", "HIGHRES_IMU",
                    "GLOBAL_POSITION_INT")}
_COV_NAN = (FLOAT_NAN,) + (0.0,) * 20      # "unknown": NaN in the first element (MAVLink ODOMETRY spec)
# ODOMETRY: time_usec, x, y, z, q[4], vx, vy, vz, rates[3] vary; covariances, frames, estimator constant
_ODOM_TAIL = (*_COV_NAN, *_COV_NAN, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, 0, M.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100)
_FP_ODOM = _FP["ODOMETRY"].prefix(14, _ODOM_TAIL) if _fast_available else None


_pack = Links.pack


class Streams:
    """The builders and the schedule of every link's streams (module docstring)."""

    def __init__(self, cfg: SimConfig, ap: Autopilot, links: Links, *, lockstep: bool, boot_unix_us: int):
        self.cfg = cfg
        self.ap = ap
        self.links = links
        self.api = links.api
        self.lockstep = lockstep
        self.boot_unix_us = boot_unix_us
        self.step_us = ap.step_us
        self._send = links.send
        self._links = links.all
        self._st_k = -1
        self._st_gen = -1
        self._st = None
        self._state_req: int | None = None      # the state message the API client asked for (lockstep)
        self._ping_seq = 0
        for ln in links.all:
            self._init_link(ln)

    def _init_link(self, ln: Link) -> None:
        lc = ln.cfg
        rates = self.cfg.streams_api if lc.role == "api" else self.cfg.streams_gcs
        for name, msgid in STREAM_MESSAGES.items():
            hz = getattr(rates, name)
            iv = int(round(1e6 / hz)) if hz > 0 else 0
            if self.lockstep and lc.role == "api" and msgid == 331:
                # lockstep: ODOMETRY is the lockstep state, every lockstep.default_period_s until the
                # client asks for a state stream (streams_api.ODOMETRY is the real-time default)
                iv = int(round(self.cfg.lockstep.default_period_s * 1e6))
            if self.lockstep and msgid in STATE_MSGS and iv:
                iv = self._round_interval(iv)
            ln.defaults[msgid] = iv
            ln.streams[msgid] = Stream(msgid, iv, 0)
        self._update_due(ln)

    def _round_interval(self, iv_us: int) -> int:
        step = self.step_us
        return int(max(1, round(iv_us / step)) * step)

    # ------------------------------------------------------------ state → NED
    def state(self):
        k = self.ap.k
        if self._st_k == k and self._st_gen == self.ap.state_gen:
            return self._st
        self._st_k = k
        self._st_gen = self.ap.state_gen
        self._st = st = self._compute_state()
        return st

    def _compute_state(self):
        pos, vel, q, euler, rates, vbody = self.ap.estimate()          # an Estimate, unpacked
        return (frames.paper_to_ned(pos), frames.paper_to_ned(vel), frames.quat_paper_to_ned(q),
                frames.euler_paper_to_ned(*euler), frames.paper_to_ned(rates), frames.paper_to_ned(vbody))

    def _heartbeat(self):
        c = self.ap.commander
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if c.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if c.mode[0] == PX4_MAIN_AUTO:
            base |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        elif c.mode[0] == PX4_MAIN_OFFBOARD:
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        elif c.mode[0] == MAIN_POSCTL:        # (PX4's get_mavlink_navigation_mode for POSCTL)
            base |= (M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
                     | M.MAV_MODE_FLAG_GUIDED_ENABLED)
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base,
                                           px4_custom_mode(*c.mode), c.system_status, 3)

    def build(self, ln: Link, msgid: int, st=None) -> bytes | None:
        """Packed frame of one telemetry message at the current sim time."""
        ap = self.ap
        now_us = ap.now_us
        ms = (now_us // 1000) & 0xFFFFFFFF
        fast = not ln.signed and _fast_available
        if msgid in _POSE:
            if st is None:
                st = self.state()
            pos, vel, q, eul, rates, vbody = st
        if msgid == 331:
            if fast:
                return _FP_ODOM.pack(ln.mav, now_us, pos[0], pos[1], pos[2], q[0], q[1], q[2], q[3],
                                     vbody[0], vbody[1], vbody[2], rates[0], rates[1], rates[2])
            return _pack(ln, M.MAVLink_odometry_message(
                now_us, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, pos[0], pos[1], pos[2], list(q),
                vbody[0], vbody[1], vbody[2], rates[0], rates[1], rates[2], list(_COV_NAN), list(_COV_NAN),
                0, M.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100))
        if msgid == 31:
            if fast:
                return _FP["ATTITUDE_QUATERNION"].pack(ln.mav, ms, q[0], q[1], q[2], q[3], rates[0], rates[1],
                                                       rates[2], 0.0, 0.0, 0.0, 0.0)
            return _pack(ln, M.MAVLink_attitude_quaternion_message(ms, q[0], q[1], q[2], q[3], rates[0],
                                                                        rates[1], rates[2], [0.0] * 4))
        if msgid == 32:
            if fast:
                return _FP["LOCAL_POSITION_NED"].pack(ln.mav, ms, pos[0], pos[1], pos[2], vel[0], vel[1], vel[2])
            return _pack(ln, M.MAVLink_local_position_ned_message(ms, pos[0], pos[1], pos[2],
                                                                       vel[0], vel[1], vel[2]))
        if msgid == 30:
            if fast:
                return _FP["ATTITUDE"].pack(ln.mav, ms, eul[0], eul[1], eul[2], rates[0], rates[1], rates[2])
            return _pack(ln, M.MAVLink_attitude_message(ms, eul[0], eul[1], eul[2], rates[0], rates[1],
                                                             rates[2]))
        if msgid == 33:
            lat, lon, alt = self._global(pos)
            hdg = int(round(math.degrees(eul[2]) * 100.0)) % 36000
            vals = (ms, lat, lon, int(round(alt * 1000)), int(round(-pos[2] * 1000)), _cm(vel[0]), _cm(vel[1]),
                    _cm(vel[2]), hdg)
            if fast:
                return _FP["GLOBAL_POSITION_INT"].pack(ln.mav, *vals)
            return _pack(ln, M.MAVLink_global_position_int_message(*vals))
        if msgid == 105:
            sf = frames.paper_to_ned(tuple(ap.views.specific_force.tolist()))
            mag = _rotate_to_body(q, MAG_NED_GAUSS)
            alt = self.cfg.home.alt_m - pos[2]
            p_hpa = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588
            vals = (now_us, sf[0], sf[1], sf[2], rates[0], rates[1], rates[2], mag[0], mag[1], mag[2],
                    p_hpa, 0.0, alt, 25.0, 0x1BFF, 0)
            if fast:
                return _FP["HIGHRES_IMU"].pack(ln.mav, *vals)
            return _pack(ln, M.MAVLink_highres_imu_message(*vals))
        if msgid == 0:
            return _pack(ln, self._heartbeat())
        if msgid == 1:
            return _pack(ln, self._sys_status())
        if msgid == 245:
            return _pack(ln, M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED,
                                                                        ap.commander.landed_state))
        if msgid == 242:
            return _pack(ln, self._home_position())
        if msgid == 2:
            return _pack(ln, M.MAVLink_system_time_message(self.boot_unix_us + now_us, ms))
        if msgid == 83:
            return _pack(ln, self._attitude_target(ms))
        if msgid == 148:
            return _pack(ln, self._autopilot_version())
        if msgid in _EXTRA_BUILDERS:
            return _pack(ln, _EXTRA_BUILDERS[msgid](self, now_us, ms, st))
        return None

    # -- the rest of PX4's onboard set (low rates: pymavlink packing is cheap enough)
    def _msg_estimator_status(self, now_us, ms, st):
        # the sim's estimate is the truth: innovation test ratios and accuracies 0
        return M.MAVLink_estimator_status_message(now_us, self.ap.estimator_flags, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                  0.0, 0.0)

    def _msg_vfr_hud(self, now_us, ms, st):
        pos, vel, q, eul, rates, vbody = st
        gs = math.hypot(vel[0], vel[1])
        hdg = int(round(math.degrees(eul[2]))) % 360
        thr = int(round(100.0 * self.ap.thrust_n / self.ap.max_thrust_n))
        return M.MAVLink_vfr_hud_message(gs, gs, hdg, max(0, min(100, thr)), self.cfg.home.alt_m - pos[2], -vel[2])

    def _msg_altitude(self, now_us, ms, st):
        pos = st[0]
        agl = self._height_agl(pos)
        amsl = self.cfg.home.alt_m - pos[2]
        return M.MAVLink_altitude_message(now_us, amsl, amsl, -pos[2], -pos[2], agl, agl)

    def _msg_timesync(self, now_us, ms, st):
        # a request (tc1 = 0) stamped with our clock in ns, as PX4 sends on its onboard link
        return M.MAVLink_timesync_message(0, max(1, now_us * 1000))

    def _msg_ping(self, now_us, ms, st):
        self._ping_seq = (self._ping_seq + 1) & 0xFFFFFFFF
        return M.MAVLink_ping_message(self.boot_unix_us + now_us, self._ping_seq, 0, 0)

    def _msg_scaled_pressure(self, now_us, ms, st):
        alt = self.cfg.home.alt_m - st[0][2]
        p_hpa = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588
        return M.MAVLink_scaled_pressure_message(ms, p_hpa, 0.0, 2500, 0)

    def _msg_gps_raw_int(self, now_us, ms, st):
        pos, vel = st[0], st[1]
        lat, lon, alt = self._global(pos)
        gs = math.hypot(vel[0], vel[1])
        cog = int(round(math.degrees(math.atan2(vel[1], vel[0])) * 100.0)) % 36000 if gs > 0.05 else 0xFFFF
        # an ideal receiver: 3D fix, eph/epv 0.5 m, accuracies from the same
        return M.MAVLink_gps_raw_int_message(self.boot_unix_us + now_us, 3, lat, lon, int(round(alt * 1000)), 50, 50,
                                             min(0xFFFE, _cm_abs(gs)), cog, 12, int(round(alt * 1000)), 500, 500, 100,
                                             0, 0)

    def _msg_servo_output_raw(self, now_us, ms, st):
        # PWM 1000..2000 from each rotor's share of its maximum thrust (ω² / ω_max²); the paper plant
        # has no rotors: its collective thrust share on all four
        ap = self.ap
        if ap.plant.model == "rigid_body":
            w_max = ap.plant_cfg.rigid_body.motor_speed_max_rad_s
            shares = [(w / w_max) ** 2 for w in ap.motor_speeds()]
        else:
            shares = [ap.thrust_n / ap.max_thrust_n] * 4
        armed = ap.commander.armed
        pwm = [int(round(1000 + 1000 * min(1.0, max(0.0, x)))) if armed else 900 for x in shares[:4]]
        return M.MAVLink_servo_output_raw_message(now_us & 0xFFFFFFFF, 0, *pwm, 0, 0, 0, 0)

    def _msg_position_target_local_ned(self, now_us, ms, st):
        ap = self.ap
        nan = FLOAT_NAN
        if ap.control_kind == KIND_POS:
            views = ap.views
            p = frames.paper_to_ned(tuple(views.target_pos.tolist()))
            v = frames.paper_to_ned(tuple(views.target_vel.tolist()))
            yaw = frames.euler_paper_to_ned(0.0, 0.0, float(views.target_yaw[0]))[2]
            mask = M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE \
                | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
            return M.MAVLink_position_target_local_ned_message(ms, M.MAV_FRAME_LOCAL_NED, mask, p[0], p[1], p[2],
                                                               v[0], v[1], v[2], nan, nan, nan, yaw, nan)
        # no position setpoint (attitude, rates, torque, idle): every field ignored, NaN
        return M.MAVLink_position_target_local_ned_message(ms, M.MAV_FRAME_LOCAL_NED, 0x0DFF, nan, nan, nan, nan,
                                                           nan, nan, nan, nan, nan, nan, nan)

    def _msg_distance_sensor(self, now_us, ms, st):
        # a downward range finder over flat ground (SIH has one): slant range through the tilt
        pos, q = st[0], st[2]
        w, x, y, z = q
        cos_tilt = max(0.1, 1.0 - 2.0 * (x * x + y * y))
        d_cm = int(round(100.0 * self._height_agl(pos) / cos_tilt))
        return M.MAVLink_distance_sensor_message(ms, 10, 4000, max(10, min(4000, d_cm)),
                                                 M.MAV_DISTANCE_SENSOR_LASER, 0, M.MAV_SENSOR_ROTATION_PITCH_270, 0)

    def _height_agl(self, pos_ned) -> float:
        g = self.cfg.plant.ground
        ground = g.height_m if g.enabled else 0.0
        return max(0.0, -pos_ned[2] - ground)

    def _global(self, pos_ned):
        h = self.cfg.home
        lat = h.lat_deg + math.degrees(pos_ned[0] / EARTH_RADIUS_M)
        lon = h.lon_deg + math.degrees(pos_ned[1] / (EARTH_RADIUS_M * math.cos(math.radians(h.lat_deg))))
        return int(round(lat * 1e7)), int(round(lon * 1e7)), h.alt_m - pos_ned[2]

    def _sys_status(self):
        c = self.ap.commander
        health = SENSORS | (PREARM if self.ap.prearm_ok else 0)
        if c.crashed or c.terminated:
            health &= ~M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        # no battery model: voltage/current/remaining unknown (UINT16_MAX, -1, -1)
        return M.MAVLink_sys_status_message(SENSORS, SENSORS, health, 0, 0xFFFF, -1, -1, 0, 0, 0, 0, 0, 0)

    def _home_position(self):
        h = self.cfg.home
        return M.MAVLink_home_position_message(int(round(h.lat_deg * 1e7)), int(round(h.lon_deg * 1e7)),
                                               int(round(h.alt_m * 1000)), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                               0.0, 0.0, 0.0, self.ap.now_us)

    def _attitude_target(self, ms: int):
        ap = self.ap
        kind = ap.control_kind
        views = ap.views
        thr = ap.thrust_n / ap.max_thrust_n
        q = (1.0, 0.0, 0.0, 0.0)
        rates = (0.0, 0.0, 0.0)
        mask = 0
        if kind == KIND_ATT:
            q = frames.quat_paper_to_ned(tuple(views.offboard_q.tolist()))
            mask = 7
        elif kind == KIND_RATE:
            rates = frames.paper_to_ned(tuple(views.offboard_rates.tolist()))
            mask = 128
        elif kind == KIND_POS:
            q = frames.quat_paper_to_ned(tuple(views.q_sp.tolist()))
            rates = frames.paper_to_ned(tuple(views.rate_sp.tolist()))
        else:                                   # torque, idle, off: no attitude or rate setpoint
            mask = 128 | 7
        return M.MAVLink_attitude_target_message(ms, mask, list(q), rates[0], rates[1], rates[2], thr)

    def _autopilot_version(self):
        major, minor, patch = VERSION
        sw = (major << 24) | (minor << 16) | (patch << 8) | M.FIRMWARE_VERSION_TYPE_DEV
        return M.MAVLink_autopilot_version_message(CAPABILITIES, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                   0, 0, 1, [0] * 18)

    # ------------------------------------------------------------ streams
    def _update_due(self, ln: Link) -> None:
        ln.active = [s for s in ln.streams.values() if s.interval_us > 0]
        ln.next_due_us = min((s.next_us for s in ln.active), default=1 << 62)

    def next_due_us(self) -> int:
        links = self._links
        return min(ln.next_due_us for ln in links) if links else 1 << 62

    def publish_due(self) -> None:
        now = self.ap.now_us
        st = None
        for ln in self._links:
            if now < ln.next_due_us:
                continue
            nxt_min = 1 << 62
            for s in ln.active:
                iv = s.interval_us
                if now < s.next_us:
                    if s.next_us < nxt_min:
                        nxt_min = s.next_us
                    continue
                if st is None and s.msgid in _POSE:
                    st = self.state()
                buf = self.build(ln, s.msgid, st)
                if buf is not None:
                    self._send(ln, buf)
                nxt = s.next_us + iv
                s.next_us = nxt = nxt if nxt > now else now + iv
                if nxt < nxt_min:
                    nxt_min = nxt
            ln.next_due_us = nxt_min

    def publish_lockstep_state(self) -> None:
        """Lockstep: the state the API client answers, first of the period's frames when it is due
        (ODOMETRY; or LOCAL_POSITION_NED then ATTITUDE_QUATERNION, the pair the client combines), so
        that the client computes while the rest is built and sent; ``publish_due`` sends the rest.
        The same frames with the same stamps as before, only the state moved to the front."""
        api = self.api
        now = self.ap.now_us
        if api is None or now < api.next_due_us:
            return
        sid = self.state_msgid()
        st = None
        for msgid in ((32, 31) if sid == 31 else (sid,)):
            s = api.streams[msgid]
            iv = s.interval_us
            if iv <= 0 or now < s.next_us:
                continue
            if st is None:
                st = self.state()
            buf = self.build(api, msgid, st)
            if buf is not None:
                self._send(api, buf)
            nxt = s.next_us + iv
            s.next_us = nxt if nxt > now else now + iv

    def set_interval(self, ln: Link, msgid: int, interval_us: float) -> tuple[int, str]:
        """MAV_CMD_SET_MESSAGE_INTERVAL as PX4's MavlinkReceiver::set_message_interval: a negative
        interval stops the stream, 0 restores its default, a positive one is accepted whatever it is
        and the stream then sends at most as often as the link's loop allows (``max_rate_hz``, the
        plant step): MESSAGE_INTERVAL reports the interval asked, as PX4 reports its stream's. HEARTBEAT
        is refused (FAILED), as on PX4 SIH (docs/sitl.md). In lockstep the API link's state stream
        needs a whole number of ms and of plant steps (the lockstep's period)."""
        if msgid == 0:
            return M.MAV_RESULT_FAILED, ""
        if msgid not in ln.streams:
            return M.MAV_RESULT_UNSUPPORTED, f"Message {msgid} is not streamed by the sim"
        asked = 0
        if interval_us < -1e-5:
            iv = 0
        elif interval_us <= 1e-5:
            iv = ln.defaults[msgid]
        else:
            iv = asked = max(1, int(round(interval_us)))
            if self.lockstep and ln is self.api and msgid in STATE_MSGS:
                steps = iv / self.step_us
                if abs(steps - round(steps)) > 1e-9 or iv % 1000 != 0:
                    return (M.MAV_RESULT_DENIED,
                            f"Lockstep: interval {iv} us must be a whole number of ms and of plant steps")
            iv = max(iv, int(math.ceil(self.step_us - 1e-9)), int(math.ceil(1e6 / ln.max_rate_hz - 1e-6)))
        s = ln.streams[msgid]
        s.interval_us = iv
        s.asked_us = asked
        s.next_us = self.ap.now_us
        self._update_due(ln)
        if ln is self.api and msgid in (331, 31):
            # lockstep follows the state stream the client asked for (ODOMETRY or ATTITUDE_QUATERNION)
            if interval_us > 1e-5:
                self._state_req = msgid
            elif self._state_req == msgid:
                self._state_req = None
        return M.MAV_RESULT_ACCEPTED, ""

    def lockstep_period_steps(self) -> int:
        if self.api is not None:
            iv = self.api.streams[self.state_msgid()].interval_us
            if iv > 0:
                return max(1, int(round(iv / self.step_us)))
        return max(1, int(round(self.cfg.lockstep.default_period_s * 1e6 / self.step_us)))

    def state_msgid(self) -> int:
        """The lockstep state message: the one the API client asked for by SET_MESSAGE_INTERVAL, else
        ODOMETRY, else ATTITUDE_QUATERNION (whichever streams), else ODOMETRY."""
        if self.api is not None:
            req = self._state_req
            if req is not None and self.api.streams[req].interval_us > 0:
                return req
            for msgid in (331, 31):
                if self.api.streams[msgid].interval_us > 0:
                    return msgid
        return 331

    def message_interval(self, ln: Link, msgid: int, addr) -> None:
        """MESSAGE_INTERVAL of ``msgid`` on ``ln`` (−1: off; the interval asked, where the link sends
        it less often), to ``addr``."""
        st = ln.streams[msgid]
        iv = st.asked_us or st.interval_us
        self.links.emit(ln, M.MAVLink_message_interval_message(msgid, iv if iv > 0 else -1), addr)


def _cm(v_m_s: float) -> int:
    return max(-32768, min(32767, int(round(v_m_s * 100.0))))


def _rotate_to_body(q_ned, v_ned):
    """World NED vector into body FRD for the attitude q (w, x, y, z): Rᵀ v."""
    w, x, y, z = q_ned
    r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    r10, r11, r12 = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    a, b, c = v_ned
    return (r00 * a + r10 * b + r20 * c, r01 * a + r11 * b + r21 * c, r02 * a + r12 * b + r22 * c)


def _cm_abs(v_m_s: float) -> int:
    return max(0, int(round(abs(v_m_s) * 100.0)))


# message id → Streams builder (streams, now_us, time_boot_ms, NED state or None) for the streams
# packed by pymavlink (their rates are low: 10 Hz or less in PX4's onboard set)
_EXTRA_BUILDERS = {
    230: Streams._msg_estimator_status, 74: Streams._msg_vfr_hud, 141: Streams._msg_altitude,
    111: Streams._msg_timesync, 4: Streams._msg_ping, 29: Streams._msg_scaled_pressure,
    24: Streams._msg_gps_raw_int, 36: Streams._msg_servo_output_raw,
    85: Streams._msg_position_target_local_ned, 132: Streams._msg_distance_sensor,
}
