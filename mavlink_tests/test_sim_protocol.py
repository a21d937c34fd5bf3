"""fc-sim over real UDP with a plain pymavlink client: identity, modes, version, parameters, commands,
stream rates, offboard gating and loss failsafe, missions, timesync."""
from __future__ import annotations

import json
import struct
import time

import pytest

from fc_common.params import decode_param_value, encode_param_value
from fc_common.modes import px4_mode
from fc_testbed.harness import M, _pid, start_sim
from fc_testbed.faults import sim_tlog, statustexts
from fc_testbed.timing import message_stamp_us, stream_on_grid
from fc_sim.firmware import PARAM_SPECS

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(60)]
AIR = ("start.airborne=true", "start.pos_m=[0,0,2]")


def test_heartbeat_identity_and_mode_decoding(procs, tmp_path):
    sim = start_sim(procs, tmp_path / "log")
    hb = sim.heartbeat
    assert (hb.type, hb.autopilot, hb.get_srcSystem(), hb.get_srcComponent()) == (
        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 1, 1)
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert px4_mode(hb.custom_mode) == (4, 3)                        # AUTO / LOITER = HOLD
    assert hb.system_status == M.MAV_STATE_STANDBY
    beats = sim.gcs.collect(3.3, ("HEARTBEAT",))
    assert 3 <= len(beats) <= 4                                      # 1 Hz
    # PX4-like start-up: arming only once SYS_STATUS reports the pre-arm check healthy
    assert sim.api.recv_match("SYS_STATUS", 10, cond=lambda m: m.onboard_control_sensors_health
                              & M.MAV_SYS_STATUS_PREARM_CHECK) is not None
    assert sim.api.arm().result == M.MAV_RESULT_ACCEPTED
    hb = sim.api.recv_match("HEARTBEAT", 3, cond=lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb is not None and hb.system_status == M.MAV_STATE_ACTIVE
    es = sim.api.recv_match("EXTENDED_SYS_STATE", 3)
    assert es.landed_state == M.MAV_LANDED_STATE_ON_GROUND


def _param_set_int(c, name: str, value: int) -> float | None:
    """PARAM_SET of an INT32 parameter as PX4 wants it (bytewise); the value echoed, decoded."""
    c.send(M.MAVLink_param_set_message(1, 1, name.encode(), encode_param_value(value, M.MAV_PARAM_TYPE_INT32, True),
                                       M.MAV_PARAM_TYPE_INT32))
    m = c.recv_match("PARAM_VALUE", 5, cond=lambda m: _pid(m) == name)
    return None if m is None else decode_param_value(m.param_value, m.param_type, True)


def test_autopilot_version_via_512_and_520(procs, tmp_path):
    sim = start_sim(procs, tmp_path / "log")
    for cmd, args in ((M.MAV_CMD_REQUEST_MESSAGE, (148,)), (M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,))):
        ack = sim.api.command_long(cmd, *args)
        assert ack.result == M.MAV_RESULT_ACCEPTED and (ack.target_system, ack.target_component) == (255, 190)
        av = sim.api.recv_match("AUTOPILOT_VERSION", 3)
        for bit in (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
                    M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT):
            assert av.capabilities & bit
        for bit in (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT, M.MAV_PROTOCOL_CAPABILITY_FTP,
                    M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED):
            assert not av.capabilities & bit                          # honest: not implemented


def test_parameter_list_set_and_read_back(procs, tmp_path):
    sim = start_sim(procs, tmp_path / "log")
    c = sim.api
    c.send(M.MAVLink_param_request_list_message(1, 1))
    got = {}
    deadline = time.monotonic() + 5
    while len(got) < len(PARAM_SPECS) and time.monotonic() < deadline:
        m = c.recv_match("PARAM_VALUE", 1)
        if m is not None:
            got[m.param_index] = m
    assert sorted(got) == list(range(len(PARAM_SPECS)))
    assert {m.param_count for m in got.values()} == {len(PARAM_SPECS)}
    names = {m.param_id for m in got.values()}
    for n in ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_THR_HOVER", "MIS_TAKEOFF_ALT", "MC_ROLL_P", "MC_ROLLRATE_P",
              "MC_PITCHRATE_I", "MC_YAWRATE_D", "SIM_TQ_MAX_R", "SIM_WIND_N"):
        assert n in names
    # as PX4 sends them: integers INT32 (bytewise in the float field), the rest REAL32
    ints = {n for n, spec in PARAM_SPECS.items() if spec[2]}
    assert {"COM_OBL_RC_ACT", "MAV_SYS_ID"} <= ints
    assert all(m.param_type == (M.MAV_PARAM_TYPE_INT32 if m.param_id in ints else M.MAV_PARAM_TYPE_REAL32)
               for m in got.values())
    sysid = next(m for m in got.values() if m.param_id == "MAV_SYS_ID")
    assert struct.pack("<f", sysid.param_value) == b"\x01\x00\x00\x00"
    hover = next(m for m in got.values() if m.param_id == "MPC_THR_HOVER").param_value
    assert hover == pytest.approx(0.74 * 9.81 / (4 * 2.9842e-5 * 350 ** 2), rel=1e-6)
    assert c.param_set("COM_OF_LOSS_T", 0.5).param_value == pytest.approx(0.5)
    assert c.param_get("COM_OF_LOSS_T").param_value == pytest.approx(0.5)
    assert c.param_set("MPC_THR_HOVER", 0.9).param_value == pytest.approx(hover)        # read-only
    # an INT32 parameter written as REAL32 is refused, as PX4 does ("param types mismatch")
    assert c.param_set("COM_OBL_RC_ACT", 2.0, timeout=2.0) is None
    assert any(m.get_type() == "STATUSTEXT" and "types mismatch param: COM_OBL_RC_ACT" in m.text for m in c.history)
    assert _param_set_int(c, "COM_OBL_RC_ACT", 2) == 2.0
    c.send(M.MAVLink_param_set_message(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32))
    st = c.recv_match("STATUSTEXT", 3, cond=lambda m: "NO_SUCH_PARAM" in m.text)
    assert st is not None


def test_every_command_acknowledged(procs, tmp_path):
    sim = start_sim(procs, tmp_path / "log", sets=AIR)
    c = sim.api
    cases = [
        (M.MAV_CMD_REQUEST_MESSAGE, (245,), M.MAV_RESULT_ACCEPTED),
        (M.MAV_CMD_REQUEST_MESSAGE, (9999,), M.MAV_RESULT_UNSUPPORTED),
        (M.MAV_CMD_SET_MESSAGE_INTERVAL, (30, 100000), M.MAV_RESULT_ACCEPTED),
        (M.MAV_CMD_SET_MESSAGE_INTERVAL, (30, 500), M.MAV_RESULT_ACCEPTED),           # 2 kHz: as PX4, sent at 1 kHz
        (M.MAV_CMD_SET_MESSAGE_INTERVAL, (0, 100000), M.MAV_RESULT_FAILED),            # HEARTBEAT: as PX4 SIH
        (M.MAV_CMD_SET_MESSAGE_INTERVAL, (147, 100000), M.MAV_RESULT_UNSUPPORTED),     # not streamed
        (M.MAV_CMD_GET_MESSAGE_INTERVAL, (30,), M.MAV_RESULT_ACCEPTED),
        (M.MAV_CMD_DO_SET_MODE, (1, 4, 3), M.MAV_RESULT_ACCEPTED),
        (M.MAV_CMD_DO_SET_MODE, (1, 3, 0), M.MAV_RESULT_DENIED),                       # POSCTL needs RC
        (M.MAV_CMD_DO_SET_MODE, (1, 99, 0), M.MAV_RESULT_DENIED),
        (M.MAV_CMD_DO_SET_MODE, (1, float("nan"), 0), M.MAV_RESULT_DENIED),
        (M.MAV_CMD_DO_SET_MODE, (1, 6, 0), M.MAV_RESULT_TEMPORARILY_REJECTED),         # no setpoints
        (M.MAV_CMD_COMPONENT_ARM_DISARM, (0,), M.MAV_RESULT_DENIED),                   # in air, no force
        (M.MAV_CMD_COMPONENT_ARM_DISARM, (7,), M.MAV_RESULT_DENIED),
        (M.MAV_CMD_NAV_RETURN_TO_LAUNCH, (), M.MAV_RESULT_ACCEPTED),
        (M.MAV_CMD_NAV_LAND, (), M.MAV_RESULT_ACCEPTED),
        (M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, float("nan")), M.MAV_RESULT_ACCEPTED),
        (M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,), M.MAV_RESULT_ACCEPTED),
        (M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (1,), M.MAV_RESULT_DENIED),              # armed
        (M.MAV_CMD_DO_SET_HOME, (1,), M.MAV_RESULT_UNSUPPORTED),
        (31000, (), M.MAV_RESULT_UNSUPPORTED),
    ]
    for cmd, params, want in cases:
        ack = c.command_long(cmd, *params)
        assert ack is not None, f"no ACK for {cmd}"
        assert (ack.result, ack.target_system, ack.target_component) == (want, 255, 190), (cmd, params, ack)
    ack = c.command_int(M.MAV_CMD_DO_SET_MODE, 1, 4, 3)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    ack = c.command_int(31001)
    assert ack.result == M.MAV_RESULT_UNSUPPORTED
    # commands for another system are not ours: no ACK
    assert c.command_long(M.MAV_CMD_DO_SET_MODE, 1, 4, 3, target=(42, 1), timeout=0.5) is None
    # SET_MODE (message 11) is answered like DO_SET_MODE
    c.send(M.MAVLink_set_mode_message(1, 1, (4 << 16) | (3 << 24)))
    assert c.recv_match("COMMAND_ACK", 3, cond=lambda m: m.command == M.MAV_CMD_DO_SET_MODE).result == 0
    # flight termination (last: motors stop, the vehicle falls, arming is refused until a reboot)
    assert c.command_long(M.MAV_CMD_DO_FLIGHTTERMINATION, 1).result == M.MAV_RESULT_ACCEPTED
    assert c.arm().result == M.MAV_RESULT_DENIED


def test_stream_rates_on_the_sims_clock(procs, tmp_path):
    sim = start_sim(procs, tmp_path / "log", sets=("streams_api.ODOMETRY=0",))
    c = sim.api
    want = {331: 200.0, 30: 50.0, 105: 100.0, 32: 25.0, 31: 250.0}
    for msgid, hz in want.items():
        assert c.set_message_interval(msgid, 1e6 / hz).result == M.MAV_RESULT_ACCEPTED
    time.sleep(0.5)
    c.drain()
    seconds = 3.0
    msgs = c.collect(seconds)
    names = {331: "ODOMETRY", 30: "ATTITUDE", 105: "HIGHRES_IMU", 32: "LOCAL_POSITION_NED", 31: "ATTITUDE_QUATERNION"}
    # each stream at the interval asked for on the sim's own clock (its stamps on the interval's grid,
    # to a plant step; fc_testbed/timing.py), whatever the load: a loaded receiver can lose
    # datagrams (at most 5 %: a stall of a few hundred ms), not move them; the wall-clock rate is printed
    for msgid, hz in want.items():
        got = [m for m in msgs if m.get_type() == names[msgid]]
        g = stream_on_grid([message_stamp_us(m) for m in got], int(round(1e6 / hz)))
        print(f"{names[msgid]}: {len(got) / seconds:.1f} Hz on the receiver's clock, asked {hz:g}", g)
        assert g["n"] >= 0.5 * hz * seconds and not g["off_grid"] and g["loss"] <= 0.05, (names[msgid], g)
    # faster than the API link's loop (1000 Hz): accepted as PX4 accepts it, reported as asked, sent
    # at the loop's rate (every plant step)
    assert c.set_message_interval(331, 1e6 / 2000).result == M.MAV_RESULT_ACCEPTED
    iv = c.recv_match("MESSAGE_INTERVAL", 3, cond=lambda m: m.message_id == 331)
    assert iv is not None and iv.interval_us == 500, iv
    time.sleep(0.3)
    c.drain()
    fast = [message_stamp_us(m) for m in c.collect(1.0) if m.get_type() == "ODOMETRY"]
    g = stream_on_grid(fast, 1000)
    print("ODOMETRY asked at 2000 Hz:", g)
    assert g["n"] >= 0.5 * 1000 and not g["off_grid"] and g["loss"] <= 0.05, g
    assert c.set_message_interval(331, -1).result == M.MAV_RESULT_ACCEPTED
    time.sleep(0.2)
    c.drain()
    assert not [m for m in c.collect(0.5) if m.get_type() == "ODOMETRY"]


def _stream_setpoints(c, seconds: float, thrust: float, hz: float = 20.0, until=None):
    """Send setpoints at ``hz`` for ``seconds``; with ``until`` (a predicate on messages) return the
    first matching message (or None after ``seconds``)."""
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        c.attitude_target(thrust=thrust)
        for m in c.collect(1.0 / hz):
            if until is not None and until(m):
                return m
    return None


def test_offboard_refused_without_setpoints_then_failsafe_on_loss(procs, tmp_path):
    sim = start_sim(procs, tmp_path / "log", sets=AIR)
    c = sim.api
    ack = c.set_mode(6)
    assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert c.recv_match("STATUSTEXT", 2, cond=lambda m: "Offboard" in m.text) is not None
    assert px4_mode(c.recv_match("HEARTBEAT", 2).custom_mode) == (4, 3)
    assert c.param_set("COM_OF_LOSS_T", 0.5).param_value == pytest.approx(0.5)
    hover = c.param_get("MPC_THR_HOVER").param_value
    _stream_setpoints(c, 0.5, hover)
    c.attitude_target(thrust=hover)
    assert c.set_mode(6).result == M.MAV_RESULT_ACCEPTED
    hb = _stream_setpoints(c, 2.5, hover, until=lambda m: m.get_type() == "HEARTBEAT")
    assert px4_mode(hb.custom_mode) == (6, 0) and hb.system_status == M.MAV_STATE_ACTIVE
    st = c.recv_match("STATUSTEXT", 3, cond=lambda m: "Failsafe" in m.text)
    assert st is not None
    hb = c.recv_match("HEARTBEAT", 2.5)
    assert px4_mode(hb.custom_mode) == (4, 3) and hb.system_status == M.MAV_STATE_CRITICAL
    # LAND as the loss action (COM_OBL_RC_ACT = 4, PX4 enum)
    assert _param_set_int(c, "COM_OBL_RC_ACT", 4) == 4.0
    _stream_setpoints(c, 0.3, hover)
    c.attitude_target(thrust=hover)
    assert c.set_mode(6).result == M.MAV_RESULT_ACCEPTED
    _stream_setpoints(c, 0.3, hover)
    hb = c.recv_match("HEARTBEAT", 4, cond=lambda m: px4_mode(m.custom_mode) == (4, 6))
    assert hb is not None
    # when the failsafe fired, on the sim's clock (its tlog in sim time), not on ours: COM_OF_LOSS_T
    # (0.5 s) after the last setpoint it received, to the firmware's 10 ms check (a wall-clock bound
    # would measure the machine's load instead)
    assert sim.stop() == 0
    frames = sim_tlog(sim.log_dir / "sim.tlog")
    t_fs = next(t for t, text in statustexts(frames) if "Failsafe" in text)
    t_last = max(f.t_s for f in frames if f.src == (255, 190) and f.msg.get_type() == "SET_ATTITUDE_TARGET"
                 and f.t_s < t_fs)
    print(f"failsafe {t_fs - t_last:.4f} s of sim time after the last setpoint")
    assert 0.5 <= t_fs - t_last <= 0.5 + 0.02, (t_fs, t_last)


def test_missions_timesync_system_time(procs, tmp_path):
    sim = start_sim(procs, tmp_path / "log")
    c = sim.api
    for mtype in (0, 1, 2):
        c.send(M.MAVLink_mission_request_list_message(1, 1, mtype))
        mc = c.recv_match("MISSION_COUNT", 5)
        assert (mc.count, mc.mission_type, mc.target_system) == (0, mtype, 255)
    c.send(M.MAVLink_timesync_message(0, 123456789))
    ts = c.recv_match("TIMESYNC", 5)
    assert ts.ts1 == 123456789 and ts.tc1 > 0
    assert c.command_long(M.MAV_CMD_REQUEST_MESSAGE, 2).result == M.MAV_RESULT_ACCEPTED
    st = c.recv_match("SYSTEM_TIME", 5)
    assert abs(st.time_unix_usec / 1e6 - time.time()) < 30
    assert c.command_long(M.MAV_CMD_REQUEST_MESSAGE, 242).result == M.MAV_RESULT_ACCEPTED
    hp = c.recv_match("HOME_POSITION", 5)
    assert hp.latitude == round(47.397742e7) and hp.altitude == 488000


def _rate(client, name: str, seconds: float = 1.0) -> float:
    client.drain()
    return sum(1 for m in client.collect(seconds) if m.get_type() == name) / seconds


def test_request_data_stream_ignored_like_px4_and_several_ground_stations(procs, tmp_path):
    """PX4 has no REQUEST_DATA_STREAM handler (src/modules/mavlink/mavlink_receiver.cpp): a
    router's request (MAVProxy's ALL at 4 Hz) changes nothing; SET_MESSAGE_INTERVAL does."""
    from fc_testbed.harness import MavClient
    sim = start_sim(procs, tmp_path / "log")
    api, g1 = sim.api, sim.gcs
    before = _rate(api, "ODOMETRY")
    api.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_ALL, 4, 1))      # MAVProxy style
    g1.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_RAW_SENSORS, 20, 1))
    time.sleep(0.3)
    assert _rate(api, "ODOMETRY") >= 0.8 * before > 0
    assert not [m for m in g1.collect(1.0) if m.get_type() == "HIGHRES_IMU"]        # not turned on either
    g2 = MavClient()                                    # a second ground station writes to the GCS link
    g2.peer = g1.peer
    g2.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    assert g2.wait_heartbeat(3.0) is not None          # telemetry now goes to both peers
    assert g1.wait_heartbeat(3.0) is not None
    g2.close()
    sim.proc.stop()
    summary = json.loads((tmp_path / "log" / "summary.json").read_text())
    assert summary["refusals"].get("request_data_stream.ignored") == 2, summary["refusals"]
