"""What the sim receives (PX4 ``mavlink_receiver``): every datagram parsed on its own
(``fc_common.mav.DatagramParser``, so a hostile datagram cannot swallow the next ones; the two
setpoint messages through a fast decoder when unsigned), the offboard setpoints (SET_ATTITUDE_TARGET,
SET_ACTUATOR_CONTROL_TARGET: validated, NED/FRD → paper frame, handed to the firmware; in lockstep
the setpoint stamped with the published state's time is the echo that releases the next period),
the commands (COMMAND_LONG / COMMAND_INT, SET_MODE: answered with COMMAND_ACK and the firmware's
STATUSTEXT), the stream requests, the mission protocol's "no mission" answers, PING and TIMESYNC;
PARAM_* goes to ``fc_sim.mavlink.parameters``."""
from __future__ import annotations

import logging
import math
from collections import Counter

from fc_common import frames
from fc_common.fastmav import FastDecoder, single_frame_msgid
from fc_common.fastmav import available as _fast_available
from fc_common.mav import mavlink2
from fc_common.modes import px4_mode
from fc_sim.config import SimConfig
from fc_sim.firmware import FORCE_MAGIC, SEV_INFO, SEV_WARNING, Autopilot, Result
from fc_sim.mavlink.links import Link, Links
from fc_sim.mavlink.parameters import Parameters
from fc_sim.mavlink.streams import NAME_BY_MSG_ID, ONE_SHOT, Streams

__all__ = ["Receiver"]

_log = logging.getLogger(__name__)

M = mavlink2

_FAST_RX = {82: FastDecoder(M.MAVLink_set_attitude_target_message),
            139: FastDecoder(M.MAVLink_set_actuator_control_target_message)} if _fast_available else {}



class Receiver:
    """Datagrams → the firmware, the streams and the parameters (module docstring). ``stamp_us``
    and ``released``: the lockstep echo (set by the server before each wait)."""

    def __init__(self, cfg: SimConfig, ap: Autopilot, links: Links, streams: Streams, parameters: Parameters,
                 counters: Counter, *, lockstep: bool):
        self.cfg = cfg
        self.ap = ap
        self.links = links
        self.api = links.api
        self.streams = streams
        self.parameters = parameters
        self.counters = counters
        self.lockstep = lockstep
        self.sysid, self.compid = cfg.system_id, cfg.component_id
        self.received = 0
        self.stamp_us = -1
        self.released = False
        self._emit = links.emit

    # ------------------------------------------------------------ receiving
    def poll(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for datagrams and handle them all. Returns True if any came."""
        got = False
        for ln in self.links.wait_readable(timeout_s):
            got |= self.drain(ln)
        return got

    def drain(self, ln: Link) -> bool:
        got = False
        for _ in range(256):
            try:
                data, addr = ln.sock.recvfrom(8192)
            except BlockingIOError:
                break
            except OSError as exc:                 # e.g. ICMP port unreachable from an earlier sendto
                self.counters["recv_error." + type(exc).__name__] += 1
                continue
            got = True
            self.handle_datagram(ln, data, addr)
        return got

    def handle_datagram(self, ln: Link, data: bytes, addr) -> None:
        p = ln.parser
        msgid = None if ln.signed else single_frame_msgid(data)
        if msgid is not None:
            dec = _FAST_RX.get(msgid)
            if dec is not None:
                m = dec.decode(data)
                if m is not None:
                    p.datagrams += 1
                    p.frames += 1
                    if addr not in ln.peers:
                        self.links.add_peer(ln, addr)
                    self.received += 1
                    tlog = self.links.tlog
                    if tlog is not None:
                        tlog.write(self.links.boot_unix_us + self.ap.now_us, data)
                    try:
                        self.handle_message(ln, m, addr)
                    except Exception:  # noqa: BLE001 - a message must never take the sim down
                        self.counters["handler_exception"] += 1
                        _log.exception("handling %s", m.get_type())
                    return
        before = p.refused
        msgs = p.parse(data)
        if p.refused != before:
            self.counters["datagram_refused"] += p.refused - before
        if not msgs:
            return
        if addr not in ln.peers:
            self.links.add_peer(ln, addr)
        for m in msgs:
            self.received += 1
            tlog = self.links.tlog
            if tlog is not None:
                tlog.write(self.links.boot_unix_us + self.ap.now_us, bytes(m.get_msgbuf()))
            try:
                self.handle_message(ln, m, addr)
            except Exception:  # noqa: BLE001 - a message must never take the sim down
                self.counters["handler_exception"] += 1
                _log.exception("handling %s", m.get_type())

    # ------------------------------------------------------------ messages
    def _for_us(self, tsys: int, tcomp: int | None) -> bool:
        return tsys in (0, self.sysid) and (tcomp is None or tcomp in (0, self.compid))

    def handle_message(self, ln: Link, m, addr) -> None:
        mid = m.get_msgId()
        if mid == 82:
            self._set_attitude_target(ln, m)
        elif mid == 139:
            self._set_actuator_control_target(ln, m)
        elif mid == 84:
            self._set_position_target_local_ned(ln, m)
        elif mid == 76 or mid == 75:
            self._command(ln, m, addr)
        elif mid == 0:
            pass                                    # peers' heartbeats: the peer is registered
        elif mid == 11:
            self._set_mode_msg(ln, m, addr)
        elif mid == 21:
            self.parameters.request_list(ln, m)
        elif mid == 20:
            self.parameters.request_read(ln, m)
        elif mid == 23:
            self.parameters.set(ln, m)
        elif mid == 66:
            self._request_data_stream(ln, m)
        elif mid == 111:
            if m.tc1 == 0:
                self._emit(ln, M.MAVLink_timesync_message(max(1, self.ap.now_us * 1000), m.ts1), addr)
        elif mid == 43:
            if self._for_us(m.target_system, m.target_component):
                self._emit(ln, M.MAVLink_mission_count_message(m.get_srcSystem(), m.get_srcComponent(), 0,
                                                               m.mission_type), addr)
        elif mid == 44:
            if self._for_us(m.target_system, m.target_component):
                self.counters["mission_upload_refused"] += 1
                self._emit(ln, M.MAVLink_mission_ack_message(m.get_srcSystem(), m.get_srcComponent(),
                                                             M.MAV_MISSION_UNSUPPORTED, m.mission_type), addr)
        elif mid == 45:
            if self._for_us(m.target_system, m.target_component):
                self._emit(ln, M.MAVLink_mission_ack_message(m.get_srcSystem(), m.get_srcComponent(),
                                                             M.MAV_MISSION_ACCEPTED, m.mission_type), addr)
        elif mid in (40, 51):                       # MISSION_REQUEST(_INT) for an item we do not have
            if self._for_us(m.target_system, m.target_component):
                self._emit(ln, M.MAVLink_mission_ack_message(m.get_srcSystem(), m.get_srcComponent(),
                                                             M.MAV_MISSION_INVALID_SEQUENCE, m.mission_type), addr)
        elif mid == 2:
            pass                                    # peers' SYSTEM_TIME: ignored (sim time is ours)
        elif mid == 4:                              # PING request (target 0) → reply to the sender
            if m.target_system == 0 and m.target_component == 0:
                self._emit(ln, M.MAVLink_ping_message(m.time_usec, m.seq, m.get_srcSystem(), m.get_srcComponent()),
                           addr)
        else:
            self.counters["unhandled." + m.get_type()] += 1

    # -- setpoints
    def _refuse_sp(self, kind: str, reason: str, text: str) -> None:
        self.counters[f"{kind}.{reason}"] += 1
        self.links.statustext(SEV_WARNING, text, key=f"{kind}.{reason}")

    def _echo(self, ln: Link, stamp_ok: bool) -> None:
        if self.lockstep and ln is self.api and stamp_ok:
            self.released = True

    def _set_attitude_target(self, ln: Link, m) -> None:
        K = "set_attitude_target"
        if not self._for_us(m.target_system, m.target_component):
            return self._refuse_sp(K, "target_ids", f"Setpoint refused: target {m.target_system}/{m.target_component} is not us")
        self._echo(ln, m.time_boot_ms == (self.stamp_us // 1000) & 0xFFFFFFFF)
        mask = m.type_mask
        thrust = m.thrust
        if mask & 64:
            return self._refuse_sp(K, "throttle_ignore", "Setpoint refused: THROTTLE_IGNORE set (thrust required)")
        if mask & 128:                             # rate mode
            given = 3 - bin(mask & 7).count("1")
            if given == 0:
                return self._refuse_sp(K, "no_attitude_or_rates", "Setpoint refused: neither attitude nor rates")
            if given != 3:
                return self._refuse_sp(K, "partial_rates", "Setpoint refused: only some body rates given")
            vals = (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, thrust)
            if not all(math.isfinite(v) for v in vals):
                return self._refuse_sp(K, "non_finite", "Setpoint refused: non-finite field")
            if not 0.0 <= thrust <= 1.0:
                return self._refuse_sp(K, "thrust_range", f"Setpoint refused: thrust {thrust:g} outside [0, 1]")
            rates = frames.ned_to_paper((m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate))
            self.ap.setpoint_rates(rates, thrust, mask)
            return None
        q = m.q
        isf = math.isfinite
        if not (isf(q[0]) and isf(q[1]) and isf(q[2]) and isf(q[3]) and isf(thrust)):
            return self._refuse_sp(K, "non_finite", "Setpoint refused: non-finite field")
        n = frames.quat_norm(q)
        if abs(n - 1.0) > 1e-3:
            return self._refuse_sp(K, "non_unit_quaternion", f"Setpoint refused: |q| = {n:.4g} not unit")
        if not 0.0 <= thrust <= 1.0:
            return self._refuse_sp(K, "thrust_range", f"Setpoint refused: thrust {thrust:g} outside [0, 1]")
        qp = frames.quat_ned_to_paper((q[0] / n, q[1] / n, q[2] / n, q[3] / n))
        self.ap.setpoint_attitude(qp, thrust, mask)
        return None

    def _set_actuator_control_target(self, ln: Link, m) -> None:
        K = "set_actuator_control_target"
        if not self._for_us(m.target_system, m.target_component):
            return self._refuse_sp(K, "target_ids", f"Actuator setpoint refused: target {m.target_system}/{m.target_component} is not us")
        self._echo(ln, m.time_usec == self.stamp_us)
        if m.group_mlx != 0:
            return self._refuse_sp(K, "control_group", f"Actuator setpoint refused: group {m.group_mlx} (only 0)")
        c = m.controls
        if not all(math.isfinite(v) for v in c[:4]):
            return self._refuse_sp(K, "non_finite", "Actuator setpoint refused: non-finite control")
        if not all(-1.0 <= v <= 1.0 for v in c[:3]):
            return self._refuse_sp(K, "controls_range", "Actuator setpoint refused: torque control outside [-1, 1]")
        if not 0.0 <= c[3] <= 1.0:
            return self._refuse_sp(K, "thrust_range", f"Actuator setpoint refused: thrust {c[3]:g} outside [0, 1]")
        self.ap.setpoint_torque(frames.ned_to_paper((c[0], c[1], c[2])), c[3])
        return None

    def _set_position_target_local_ned(self, ln: Link, m) -> None:
        """OFFBOARD position (+ velocity feed-forward, + yaw) in MAV_FRAME_LOCAL_NED, as PX4's offboard
        trajectory setpoint. What the sim's position controller cannot fly is refused, said so:
        other frames, no position, some of the velocity, acceleration or force, a yaw rate."""
        K = "set_position_target_local_ned"
        if not self._for_us(m.target_system, m.target_component):
            return self._refuse_sp(K, "target_ids", f"Position setpoint refused: target {m.target_system}/"
                                                    f"{m.target_component} is not us")
        self._echo(ln, m.time_boot_ms == (self.stamp_us // 1000) & 0xFFFFFFFF)
        mask = m.type_mask
        if m.coordinate_frame != M.MAV_FRAME_LOCAL_NED:
            return self._refuse_sp(K, "frame", f"Position setpoint refused: frame {m.coordinate_frame} "
                                               "(the sim flies MAV_FRAME_LOCAL_NED only)")
        if mask & 7:
            return self._refuse_sp(K, "no_position", "Position setpoint refused: position ignored "
                                                     "(the sim flies position targets only)")
        if (mask & 0o70) not in (0, 0o70):
            return self._refuse_sp(K, "partial_velocity", "Position setpoint refused: only some velocity given")
        if (mask & 0o700) != 0o700 or mask & 512:
            return self._refuse_sp(K, "acceleration", "Position setpoint refused: acceleration or force "
                                                      "given (not modelled in the sim)")
        if mask & 1024 and not mask & 2048:
            return self._refuse_sp(K, "yaw_rate", "Position setpoint refused: yaw rate given (not modelled)")
        vel = (m.vx, m.vy, m.vz) if not mask & 0o70 else (0.0, 0.0, 0.0)
        yaw = None if mask & 1024 else m.yaw
        vals = (m.x, m.y, m.z, *vel) + (() if yaw is None else (yaw,))
        if not all(math.isfinite(v) for v in vals):
            return self._refuse_sp(K, "non_finite", "Position setpoint refused: non-finite field")
        self.ap.setpoint_position(frames.ned_to_paper((m.x, m.y, m.z)), frames.ned_to_paper(vel),
                                  None if yaw is None else -yaw, mask)
        return None

    # -- commands
    def _ack(self, ln: Link, m, command: int, result: int, addr) -> None:
        self.counters[f"command_result.{result}"] += 1
        self._emit(ln, M.MAVLink_command_ack_message(command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()),
                   addr)

    def _result(self, ln: Link, m, command: int, res: Result, addr, key: str) -> None:
        self._ack(ln, m, command, res.result, addr)
        if res.text:
            self.links.statustext(res.severity, res.text, key=None if res.ok else key)
        if not res.ok:
            self.counters[f"refused.{key}"] += 1

    @staticmethod
    def _command_params(m) -> list[float]:
        """COMMAND_LONG's seven parameters, or COMMAND_INT's with x, y as floats."""
        if m.get_msgId() == 76:
            return [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]
        return [m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z]

    def _command(self, ln: Link, m, addr) -> None:
        if not self._for_us(m.target_system, m.target_component):
            self.counters["command.not_for_us"] += 1
            return
        cmd = m.command
        p = self._command_params(m)
        ap = self.ap
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] not in (0.0, 1.0):
                return self._result(ln, m, cmd, Result(M.MAV_RESULT_DENIED, "Arm/disarm: param1 must be 0 or 1",
                                                       SEV_WARNING), addr, "arm")
            return self._result(ln, m, cmd, ap.request_arm(p[0] == 1.0, p[1] == FORCE_MAGIC), addr, "arm")
        if cmd == M.MAV_CMD_DO_SET_MODE:
            res = self._mode_request(p[0], p[1], p[2])
            return self._result(ln, m, cmd, res, addr, "mode")
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            alt = p[6]
            rel = None if not math.isfinite(alt) else alt - self.cfg.home.alt_m
            return self._result(ln, m, cmd, ap.request_takeoff(rel), addr, "takeoff")
        if cmd == M.MAV_CMD_NAV_LAND:
            return self._result(ln, m, cmd, ap.request_land(), addr, "land")
        if cmd == M.MAV_CMD_DO_FLIGHTTERMINATION:
            if not (math.isfinite(p[0]) and p[0] > 0.5):
                return self._ack(ln, m, cmd, M.MAV_RESULT_ACCEPTED, addr)       # "no termination": nothing to do
            return self._result(ln, m, cmd, ap.request_termination(), addr, "terminate")
        if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._result(ln, m, cmd, ap.request_rtl(), addr, "rtl")
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            msgid = p[0]
            if not (math.isfinite(msgid) and msgid == int(msgid) and 0 <= msgid < 1 << 24) or not math.isfinite(p[1]):
                return self._result(ln, m, cmd, Result(M.MAV_RESULT_DENIED, "SET_MESSAGE_INTERVAL: bad parameters",
                                                       SEV_WARNING), addr, "interval")
            result, text = self.streams.set_interval(ln, int(msgid), p[1])
            self._result(ln, m, cmd, Result(result, text, SEV_WARNING), addr, "interval")
            if result == M.MAV_RESULT_ACCEPTED:
                self.streams.message_interval(ln, int(msgid), addr)
            return None
        if cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            msgid = int(p[0]) if math.isfinite(p[0]) else -1
            if msgid not in ln.streams:
                return self._ack(ln, m, cmd, M.MAV_RESULT_UNSUPPORTED, addr)
            self._ack(ln, m, cmd, M.MAV_RESULT_ACCEPTED, addr)
            return self.streams.message_interval(ln, msgid, addr)
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            msgid = int(p[0]) if math.isfinite(p[0]) and p[0] == int(p[0]) else -1
            if msgid == 244:
                target = int(p[1]) if math.isfinite(p[1]) else -1
                if target not in ln.streams:
                    return self._ack(ln, m, cmd, M.MAV_RESULT_DENIED, addr)
                self._ack(ln, m, cmd, M.MAV_RESULT_ACCEPTED, addr)
                return self.streams.message_interval(ln, target, addr)
            if msgid not in NAME_BY_MSG_ID and msgid not in ONE_SHOT:
                return self._ack(ln, m, cmd, M.MAV_RESULT_UNSUPPORTED, addr)
            self._ack(ln, m, cmd, M.MAV_RESULT_ACCEPTED, addr)
            buf = self.streams.build(ln, msgid)
            if buf is not None:
                self.links.send_to(ln, buf, addr)
            return None
        if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(ln, m, cmd, M.MAV_RESULT_ACCEPTED, addr)
            return self.links.send_to(ln, self.streams.build(ln, 148), addr)
        if cmd == M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            if p[0] != 1.0:
                return self._ack(ln, m, cmd, M.MAV_RESULT_UNSUPPORTED, addr)
            if ap.commander.armed:
                return self._result(ln, m, cmd, Result(M.MAV_RESULT_DENIED, "Reboot denied: armed",
                                                       SEV_WARNING), addr, "reboot")
            self._ack(ln, m, cmd, M.MAV_RESULT_ACCEPTED, addr)
            ap.reboot()
            return self.links.statustext(SEV_INFO, "Rebooted: vehicle reset to its boot state")
        self.counters[f"command_unsupported.{cmd}"] += 1
        return self._ack(ln, m, cmd, M.MAV_RESULT_UNSUPPORTED, addr)

    def _mode_request(self, base: float, main: float, sub: float) -> Result:
        for v in (base, main, sub):
            if not (math.isfinite(v) and v == int(v) and 0 <= v <= 255):
                return Result(M.MAV_RESULT_DENIED, "Mode change denied: mode numbers must be integers 0..255",
                              SEV_WARNING)
        return self.ap.request_mode(int(base), int(main), int(sub))

    def _set_mode_msg(self, ln: Link, m, addr) -> None:
        if m.target_system not in (0, self.sysid):
            self.counters["set_mode.not_for_us"] += 1
            return
        main, sub = px4_mode(m.custom_mode)
        res = self.ap.request_mode(m.base_mode, main, sub)
        self._result(ln, m, M.MAV_CMD_DO_SET_MODE, res, addr, "mode")

    def _request_data_stream(self, ln: Link, m) -> None:
        """PX4 has no REQUEST_DATA_STREAM handler (src/modules/mavlink/mavlink_receiver.cpp): a router's
        request (MAVProxy sends every group at --streamrate every 15 s) changes nothing. ArduPilot's
        stream groups are the ardupilot personality's (fc_sim.mavlink.copter_streams)."""
        if not self._for_us(m.target_system, m.target_component):
            return
        self.counters["request_data_stream.ignored"] += 1

