"""A scripted autopilot and an in-memory transport for the daemon's unit tests (no sockets).

``FakeAutopilot`` packs real MAVLink 2 frames (PX4 mode encoding by default) into the transport's
inbox and parses every frame the daemon sends, so tests check the daemon's real bytes.
"""
from __future__ import annotations

import math

from fc_common.modes import px4_custom_mode
from fc_common.frames import euler_to_quat, paper_to_ned, quat_paper_to_ned
from fc_common.mav import DatagramParser, mavlink2 as M, new_mav, setup_signing


class FakeClock:
    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += dt


class FakeTransport:
    is_datagram = True
    local_address = ("fake", 0)

    def __init__(self, autopilot: "FakeAutopilot"):
        self.ap = autopilot
        self.peer = None

    def fileno(self) -> int:
        return -1

    def recv_all(self):
        out = [(d, ("127.0.0.1", 5760), None) for d in self.ap.outbox]
        self.ap.outbox.clear()
        return out

    def set_peer(self, addr) -> None:
        self.peer = addr

    def send(self, data: bytes) -> bool:
        self.ap.receive(data)
        return True

    def close(self) -> None:
        pass


HOLD = px4_custom_mode(4, 3)
OFFBOARD = px4_custom_mode(6)
LAND = px4_custom_mode(4, 6)


class FakeAutopilot:
    """Enough of a PX4 to walk the daemon through its lifecycle."""

    def __init__(self, sysid: int = 1, compid: int = 1, autopilot: int = M.MAV_AUTOPILOT_PX4,
                 signing_key: bytes | None = None):
        self.mav = new_mav(sysid, compid)
        self.parser = DatagramParser(new_mav(sysid, compid))
        if signing_key is not None:
            setup_signing(self.mav, signing_key)
            setup_signing(self.parser.mav, signing_key)
        self.autopilot = autopilot
        self.outbox: list[bytes] = []
        self.received: list = []
        self.custom_mode = HOLD
        self.armed = True
        self.system_status: int | None = None   # HEARTBEAT's; None: ACTIVE armed, STANDBY disarmed
        self.landed = M.MAV_LANDED_STATE_IN_AIR
        # what PX4 answers for the parameters the daemon reads (fence off: GF_ACTION 1 = warning)
        self.params = {"COM_OBL_RC_ACT": 5.0, "MPC_THR_HOVER": 0.5, "MIS_TAKEOFF_ALT": 2.5, "GF_ACTION": 1.0, "GF_MAX_HOR_DIST": 0.0,
                       "GF_MAX_VER_DIST": 0.0}
        self.ack_results: dict[int, int] = {}        # command → result to answer (default accepted)
        self.auto_mode_switch = True                 # DO_SET_MODE accepted → mode changes
        self.t_ms = 0
        self.prearm_ok: bool | None = None           # SYS_STATUS pre-arm bit: None = not reported
        self.reset_counter = 0                       # ODOMETRY reset_counter
        self.arm_refusals: list[int] = []            # results for the next arm commands, then accepted

    # ---------------------------------------------------------------- what the daemon sent
    def receive(self, data: bytes) -> None:
        for m in self.parser.parse(data):
            self.received.append(m)
            tp = m.get_type()
            if tp == "COMMAND_LONG":
                self._command(m)
            elif tp == "PARAM_REQUEST_READ":
                name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
                if name in self.params:
                    self.send(self.mav.param_value_encode(name.encode(), self.params[name], M.MAV_PARAM_TYPE_REAL32,
                                                          len(self.params), 0))
            elif tp == "PARAM_SET":
                name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
                self.params[name] = m.param_value
                self.send(self.mav.param_value_encode(name.encode(), m.param_value, M.MAV_PARAM_TYPE_REAL32,
                                                      len(self.params), 0))

    def _command(self, m) -> None:
        result = self.ack_results.get(m.command, M.MAV_RESULT_ACCEPTED)
        if m.command == M.MAV_CMD_COMPONENT_ARM_DISARM and m.param1 > 0.5 and self.arm_refusals:
            result = self.arm_refusals.pop(0)
        if m.command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = M.MAV_RESULT_ACCEPTED
        self.send(self.mav.command_ack_encode(m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))
        if result != M.MAV_RESULT_ACCEPTED:
            return
        if m.command == M.MAV_CMD_DO_SET_MODE and self.auto_mode_switch:
            self.custom_mode = px4_custom_mode(int(m.param2), int(m.param3)) if self.autopilot == M.MAV_AUTOPILOT_PX4 \
                else int(m.param2)
        elif m.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = m.param1 > 0.5

    def of_type(self, tp: str) -> list:
        return [m for m in self.received if m.get_type() == tp]

    def commands(self, cmd: int) -> list:
        return [m for m in self.of_type("COMMAND_LONG") if m.command == cmd]

    def clear(self) -> None:
        self.received.clear()

    # ---------------------------------------------------------------- what the daemon receives
    def send(self, msg) -> None:
        self.outbox.append(msg.pack(self.mav))

    def heartbeat(self) -> None:
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        status = self.system_status
        if status is None:
            status = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        self.send(self.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, self.autopilot, base, self.custom_mode, status))

    def status(self) -> None:
        bits = 0b111
        # PX4 sets the pre-arm bit in health only (docs/sitl.md); None: a PX4 that says it is ready
        present = bits
        health = bits | (0x10000000 if self.prearm_ok in (True, None) else 0)
        self.send(self.mav.sys_status_encode(present, present, health, 0, 12000, -1, -1, 0, 0, 0, 0, 0, 0))
        self.send(self.mav.extended_sys_state_encode(0, self.landed))

    def odometry(self, t_ms: int, pos_paper=(0.0, 0.0, 1.0), euler_paper=(0.0, 0.0, 0.0),
                 vel_paper=(0.0, 0.0, 0.0), rates_paper=(0.0, 0.0, 0.0)) -> None:
        q = quat_paper_to_ned(euler_to_quat(*euler_paper))
        pos = paper_to_ned(pos_paper)
        vel = paper_to_ned(vel_paper)      # world frame, sent with child frame LOCAL_NED
        rates = paper_to_ned(rates_paper)
        nan9 = [math.nan] * 21
        self.send(self.mav.odometry_encode(t_ms * 1000, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_NED,
                                           pos[0], pos[1], pos[2], list(q), vel[0], vel[1], vel[2],
                                           rates[0], rates[1], rates[2], nan9, nan9, self.reset_counter,
                                           M.MAV_ESTIMATOR_TYPE_VIO, 100))
