"""What the ArduPilot Copter personality receives (GCS_Common.cpp, ArduCopter/GCS_Mavlink.cpp):
GCS contact for the GCS failsafe (HEARTBEAT, RC_CHANNELS_OVERRIDE, MANUAL_CONTROL from
MAV_GCS_SYSID), SET_ATTITUDE_TARGET in GUIDED_NOGPS (ArduPilot's checks: THROTTLE_IGNORE refused,
|q| within 1e-3 of 1, all three body rates or none), the commands ArduPilot answers (COMMAND_ACK
with its results; the texts through the commander's events), SET_MODE, REQUEST_DATA_STREAM,
PARAM_* (``copter_parameters``); TIMESYNC and PING as the base receiver.

Bad input changes nothing and is counted (``summary.json`` ``refusals``); where ArduPilot says
nothing, the sim says nothing either, except a refused setpoint, which gets a rate-limited
STATUSTEXT prefixed "SIM:" (the sim's, not ArduPilot's; docs/sim_ardupilot.md)."""
from __future__ import annotations

import logging
import math

from fc_common import frames
from fc_common.mav import mavlink2
from fc_sim.firmware import SEV_INFO, SEV_WARNING, Result
from fc_sim.mavlink.links import Link
from fc_sim.mavlink.receiver import Receiver

__all__ = ["CopterReceiver"]

_log = logging.getLogger(__name__)

M = mavlink2
_GCS_CONTACT = (0, 69, 70)          # HEARTBEAT, MANUAL_CONTROL, RC_CHANNELS_OVERRIDE


class CopterReceiver(Receiver):
    """Datagrams → the Copter personality (module docstring)."""

    def handle_message(self, ln: Link, m, addr) -> None:
        mid = m.get_msgId()
        if mid in _GCS_CONTACT:
            kind = m.get_type().lower()
            if mid == 70 and not self._for_us(m.target_system, m.target_component):
                self.counters[f"{kind}.not_for_us"] += 1
                return None
            if mid == 69 and m.target not in (0, self.sysid):
                self.counters[f"{kind}.not_for_us"] += 1
                return None
            counted = self.ap.commander.gcs_contact(self.ap.now_us, m.get_srcSystem())
            if mid != 0:                        # the sticks stay the SITL's own (documented)
                self.counters[f"{kind}.not_applied" if counted else f"{kind}.not_from_gcs"] += 1
            return None
        if mid == 82:
            return self._set_attitude_target(ln, m)
        if mid == 139 or mid == 84:         # GUIDED's position targets: not modelled (docs/sim_ardupilot.md)
            self.counters[f"unhandled.{m.get_type()}"] += 1
            return None
        if mid == 76 or mid == 75:
            return self._command(ln, m, addr)
        if mid == 11:
            return self._set_mode_msg(ln, m, addr)
        if mid == 21:
            return self.parameters.request_list(ln, m)
        if mid == 20:
            return self.parameters.request_read(ln, m, addr)
        if mid == 23:
            return self.parameters.set(ln, m, addr)
        if mid == 66:
            return self._request_data_stream(ln, m)
        return super().handle_message(ln, m, addr)

    def _flush_texts(self) -> None:
        for sev, text in self.ap.pop_events():
            self.links.statustext(sev, text)

    # -- setpoints
    def _refuse_sp(self, kind: str, reason: str, text: str) -> None:
        self.counters[f"{kind}.{reason}"] += 1
        self.links.statustext(SEV_WARNING, "SIM: " + text, key=f"{kind}.{reason}")

    def _set_attitude_target(self, ln: Link, m) -> None:
        K = "set_attitude_target"
        if not self._for_us(m.target_system, m.target_component):
            return self._refuse_sp(K, "target_ids", f"setpoint refused: target {m.target_system}/"
                                                    f"{m.target_component} is not us")
        if not self.ap.in_guided():
            self.counters[f"{K}.not_guided"] += 1        # ArduPilot ignores it outside the guided modes
            return None
        mask = m.type_mask
        if mask & 64:
            return self._refuse_sp(K, "throttle_ignore", "setpoint refused: THROTTLE_IGNORE set")
        if not math.isfinite(m.thrust):
            return self._refuse_sp(K, "non_finite", "setpoint refused: non-finite thrust")
        q_paper = None
        if not mask & 128:
            q = m.q
            if not all(math.isfinite(v) for v in q):
                return self._refuse_sp(K, "non_finite", "setpoint refused: non-finite quaternion")
            n = frames.quat_norm(q)
            if abs(n - 1.0) > 1e-3:
                return self._refuse_sp(K, "non_unit_quaternion", f"setpoint refused: |q| = {n:.4g} not unit")
            q_paper = frames.quat_ned_to_paper((q[0] / n, q[1] / n, q[2] / n, q[3] / n))
        ignored = bin(mask & 7).count("1")
        rates = None
        if ignored not in (0, 3):
            return self._refuse_sp(K, "partial_rates", "setpoint refused: only some body rates given")
        if mask & 128:
            if ignored == 3:
                return self._refuse_sp(K, "no_attitude_or_rates", "setpoint refused: neither attitude nor rates")
            vals = (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate)
            if not all(math.isfinite(v) for v in vals):
                return self._refuse_sp(K, "non_finite", "setpoint refused: non-finite rate")
            if not int(self.ap.params["GUID_OPTIONS"]) & 8:
                return self._refuse_sp(K, "rates_climb_rate", "setpoint refused: body rates with a climb rate "
                                                               "(GUID_OPTIONS bit 3 clear) are not modelled")
            rates = frames.ned_to_paper(vals)
        self.ap.guided_set(q_paper, rates, float(m.thrust))
        return None

    # -- commands
    def _result(self, ln: Link, m, command: int, res: Result, addr, key: str) -> None:
        self._flush_texts()                     # the refusal texts first (recorded: TEXT, then the ACK)
        if res.text:
            self.links.statustext(res.severity, res.text)
        self._ack(ln, m, command, res.result, addr)
        if not res.ok:
            self.counters[f"refused.{key}"] += 1
        self._flush_texts()

    def _command(self, ln: Link, m, addr) -> None:
        if not self._for_us(m.target_system, m.target_component):
            self.counters["command.not_for_us"] += 1
            return
        cmd = m.command
        p = self._command_params(m)
        ap = self.ap
        R = M
        if cmd == R.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] not in (0.0, 1.0):
                return self._result(ln, m, cmd, Result(R.MAV_RESULT_UNSUPPORTED), addr, "arm")
            return self._result(ln, m, cmd, ap.request_arm(p[0] == 1.0, p[1] == 21196.0), addr, "arm")
        if cmd == R.MAV_CMD_DO_SET_MODE:
            if not all(math.isfinite(v) for v in p[:2]) or p[1] != int(p[1]) or not 0 <= p[1] < 1 << 32:
                return self._result(ln, m, cmd, Result(R.MAV_RESULT_DENIED), addr, "mode")
            return self._result(ln, m, cmd, ap.request_mode(int(p[0]) if math.isfinite(p[0]) else 0, int(p[1])),
                                addr, "mode")
        if cmd == R.MAV_CMD_NAV_LAND:
            return self._result(ln, m, cmd, ap.request_land(), addr, "land")
        if cmd == R.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._result(ln, m, cmd, ap.request_rtl(), addr, "rtl")
        if cmd == R.MAV_CMD_NAV_TAKEOFF:
            return self._result(ln, m, cmd, ap.request_takeoff(), addr, "takeoff")
        if cmd == R.MAV_CMD_SET_MESSAGE_INTERVAL:
            msgid = p[0]
            if not (math.isfinite(msgid) and math.isfinite(p[1]) and msgid == int(msgid) and 0 <= msgid < 1 << 24):
                return self._result(ln, m, cmd, Result(R.MAV_RESULT_DENIED), addr, "interval")
            result, text = self.streams.set_interval(ln, int(msgid), p[1])
            self._ack(ln, m, cmd, result, addr)
            if text:
                self.links.statustext(SEV_INFO, text)
            if result != R.MAV_RESULT_ACCEPTED:
                self.counters["refused.interval"] += 1
            return None
        if cmd == R.MAV_CMD_GET_MESSAGE_INTERVAL:
            msgid = int(p[0]) if math.isfinite(p[0]) else -1
            if not self.streams.can_request(msgid):
                return self._ack(ln, m, cmd, R.MAV_RESULT_FAILED, addr)
            self._ack(ln, m, cmd, R.MAV_RESULT_ACCEPTED, addr)
            return self.streams.message_interval(ln, msgid, addr)
        if cmd == R.MAV_CMD_REQUEST_MESSAGE:
            msgid = int(p[0]) if math.isfinite(p[0]) and p[0] == int(p[0]) else -1
            if not self.streams.can_request(msgid):
                return self._ack(ln, m, cmd, R.MAV_RESULT_FAILED, addr)
            self._ack(ln, m, cmd, R.MAV_RESULT_ACCEPTED, addr)
            buf = self.streams.build(ln, msgid)
            if buf is not None:
                self.links.send_to(ln, buf, addr)
            return None
        if cmd == R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(ln, m, cmd, R.MAV_RESULT_ACCEPTED, addr)
            return self.links.send_to(ln, self.streams.build(ln, 148), addr)
        if cmd == R.MAV_CMD_GET_HOME_POSITION:
            if not ap.commander.origin_set:
                return self._ack(ln, m, cmd, R.MAV_RESULT_FAILED, addr)
            self._ack(ln, m, cmd, R.MAV_RESULT_ACCEPTED, addr)
            return self.links.send_to(ln, self.streams.build(ln, 242), addr)
        self.counters[f"command_unsupported.{cmd}"] += 1
        return self._ack(ln, m, cmd, R.MAV_RESULT_UNSUPPORTED, addr)

    def _set_mode_msg(self, ln: Link, m, addr) -> None:
        if m.target_system not in (0, self.sysid):
            self.counters["set_mode.not_for_us"] += 1
            return
        res = self.ap.request_mode(m.base_mode, m.custom_mode)
        # ArduPilot answers SET_MODE with a COMMAND_ACK whose command is the message id (11)
        self._result(ln, m, 11, res, addr, "mode")

    def _request_data_stream(self, ln: Link, m) -> None:
        if not self._for_us(m.target_system, m.target_component):
            self.counters["request_data_stream.not_for_us"] += 1
            return
        if not self.streams.request_data_stream(ln, m.req_stream_id, m.req_message_rate, m.start_stop):
            self.counters["request_data_stream.ignored"] += 1
