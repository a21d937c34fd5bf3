"""Hostile and malformed input never crashes the sim or changes its state; every refusal is counted;
SIGTERM closes the records (truth CSV, pymavlink-readable tlog, summary JSON) and exits 0; signing."""
from __future__ import annotations

import math
import os
import signal
import struct

import pytest

from fc_common.modes import px4_mode
from fc_testbed.harness import M, MavClient, start_sim

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(60)]
AIR = ("start.airborne=true", "start.pos_m=[0,0,2]")


def test_hostile_input_refused_counted_and_records_complete(procs, tmp_path):
    sim = start_sim(procs, tmp_path / "log", sets=AIR)
    c = sim.api
    q1 = [1.0, 0.0, 0.0, 0.0]
    bad = [
        M.MAVLink_set_attitude_target_message(0, 1, 1, 7 | 64, q1, 0, 0, 0, 0.5),             # throttle ignore
        M.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1.0, 0.1, 0.0, 0.0], 0, 0, 0, 0.5),  # |q| = 1.005
        M.MAVLink_set_attitude_target_message(0, 1, 1, 7, [math.nan, 0, 0, 0], 0, 0, 0, 0.5),
        M.MAVLink_set_attitude_target_message(0, 1, 1, 7, q1, 0, 0, 0, 1.5),                    # thrust > 1
        M.MAVLink_set_attitude_target_message(0, 1, 1, 7, q1, 0, 0, 0, -0.1),
        M.MAVLink_set_attitude_target_message(0, 1, 1, 7, q1, 0, 0, 0, math.inf),
        M.MAVLink_set_attitude_target_message(0, 1, 1, 128 | 4, q1, 0.1, 0.1, 0, 0.5),         # partial rates
        M.MAVLink_set_attitude_target_message(0, 1, 1, 128, q1, math.nan, 0, 0, 0.5),
        M.MAVLink_set_attitude_target_message(0, 7, 1, 7, q1, 0, 0, 0, 0.5),                    # not us
        M.MAVLink_set_actuator_control_target_message(0, 1, 1, 1, [0.0] * 8),                  # group 1
        M.MAVLink_set_actuator_control_target_message(0, 0, 1, 1, [2.0, 0, 0, 0.5, 0, 0, 0, 0]),
        M.MAVLink_set_actuator_control_target_message(0, 0, 1, 1, [0.0, 0, 0, math.nan, 0, 0, 0, 0]),
        # position targets: body frame; position ignored; some velocity; acceleration; a yaw rate; NaN
        M.MAVLink_set_position_target_local_ned_message(0, 1, 1, M.MAV_FRAME_BODY_NED, 448 | 3584, 1, 0, -2, 0, 0, 0,
                                                        0, 0, 0, 0, 0),
        M.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 7 | 448 | 3072, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0),
        M.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 8 | 448 | 3072, 1, 0, -2, 0, 1, 0, 0, 0, 0, 0, 0),
        M.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 56 | 3072, 1, 0, -2, 0, 0, 0, 1, 0, 0, 0, 0),
        M.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 56 | 448 | 1024, 1, 0, -2, 0, 0, 0, 0, 0, 0, 0, 0.5),
        M.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 56 | 448 | 2048, math.nan, 0, -2, 0, 0, 0, 0, 0, 0,
                                                        0, 0),
        M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 1e9, 0, 0, 0, 0, 0),
        M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, -3, 0, 0, 0, 0, 0),
        M.MAVLink_set_mode_message(1, 1, 0xFFFFFFFF),
    ]
    for msg in bad:
        c.send(msg)
    good = c.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 245, 0, 0, 0, 0, 0, 0))
    junk = [b"", b"\x00" * 5, os.urandom(300), b"\xfd\xc8" + b"\x00" * 15,           # announces a 200-byte frame
            good[:-1], good[:-2] + b"\x00\x00",                                         # truncated, bad CRC
            b"\xfd\x01\x00\x00\x00\xff\xbe\x39\x30\x00\x00\x00\x00",                     # unknown msgid 12345
            bytes([0xFE, 5]) + os.urandom(20)]
    for j in junk:
        c.send_raw(j)
        c.send_raw(good)                          # each valid frame after a hostile datagram still counts
    acks = c.collect(1.5, ("COMMAND_ACK",))
    assert sum(1 for a in acks if a.command == M.MAV_CMD_REQUEST_MESSAGE) == len(junk) + 1
    assert [a.result for a in acks if a.command == M.MAV_CMD_DO_SET_MODE] == [M.MAV_RESULT_DENIED] * 3
    # nothing was accepted: no setpoint, so OFFBOARD is still refused; still HOLD, still armed
    assert c.set_mode(6).result == M.MAV_RESULT_TEMPORARILY_REJECTED
    hb = c.recv_match("HEARTBEAT", 2)
    assert px4_mode(hb.custom_mode) == (4, 3) and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    sim.proc.signal(signal.SIGTERM)
    assert sim.proc.wait(10) == 0
    s = sim.summary()["refusals"]
    for key in ("set_attitude_target.throttle_ignore", "set_attitude_target.non_unit_quaternion",
                "set_attitude_target.non_finite", "set_attitude_target.thrust_range",
                "set_attitude_target.partial_rates", "set_attitude_target.target_ids",
                "set_actuator_control_target.control_group", "set_actuator_control_target.controls_range",
                "set_actuator_control_target.non_finite", "set_position_target_local_ned.frame",
                "set_position_target_local_ned.no_position", "set_position_target_local_ned.partial_velocity",
                "set_position_target_local_ned.acceleration", "set_position_target_local_ned.yaw_rate",
                "set_position_target_local_ned.non_finite", "datagram.bad_crc", "datagram.unknown_msgid"):
        assert s.get(key, 0) >= 1, (key, s)
    assert s["set_attitude_target.thrust_range"] == 2 and s["set_attitude_target.non_finite"] == 3
    # records complete after SIGTERM
    rows = (sim.log_dir / "truth.csv").read_text().splitlines()
    assert len(rows) > 50 and rows[-1].count(",") == rows[0].count(",")
    from pymavlink import mavutil
    mlog = mavutil.mavlink_connection(str(sim.log_dir / "sim.tlog"), dialect="common")
    types = set()
    while True:
        m = mlog.recv_match()
        if m is None:
            break
        types.add(m.get_type())
    assert {"HEARTBEAT", "COMMAND_ACK", "STATUSTEXT", "SET_ATTITUDE_TARGET", "ODOMETRY"} <= types
    assert sim.proc.returncode == 0


def test_signing_refuses_unsigned_and_signs_outgoing(procs, tmp_path):
    key = bytes(range(32))
    kf = tmp_path / "key.hex"
    kf.write_text(key.hex())
    sim = start_sim(procs, tmp_path / "log", gcs=False, signing_key=str(kf), signing_key_bytes=key)
    c = sim.api
    assert sim.heartbeat is not None                          # signed telemetry verifies with the key
    ack = c.command_long(M.MAV_CMD_REQUEST_MESSAGE, 148)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    raw = c.sock                                              # outgoing frames carry the signed flag
    c.drain()
    data, _ = raw.recvfrom(4096)
    assert data[0] == 0xFD and data[2] & 0x01
    plain = MavClient()                                       # unsigned client on the same sim link
    plain.peer = c.peer
    plain.sock.sendto(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
                      .pack(plain.mav), c.peer)
    assert plain.recv_match("COMMAND_ACK", 1.5) is None
    wrong = MavClient(signing_key=bytes(32))
    wrong.sock.sendto(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
                      .pack(wrong.mav), c.peer)
    assert wrong.recv_match("COMMAND_ACK", 1.0) is None
    plain.close()
    wrong.close()
    assert sim.stop() == 0
    s = sim.summary()["refusals"]
    assert s.get("datagram.bad_signature", 0) >= 2, s


_ = struct
