"""The bundled sim against the real PX4 SITL where a client can tell them apart: the
same client code on PX4 SIH's API port (14540, in its namespace) and on fc-sim's API link (given as
``--link udpout:127.0.0.1:PORT``), both booted from cold at the same time, sees

* the same set of streamed message ids, at rates within ±20 % per second of each one's own clock
  (PX4's ids the sim does not model are listed here with the reason: a new one fails the test);
* the same start-up: arming refused TEMPORARILY_REJECTED at first, the SYS_STATUS pre-arm check in
  ``health`` only (never in present/enabled), healthy later, then arming accepted;
* parameters the same way: INT32 values bytewise in param_value (MAV_SYS_ID = 01 00 00 00), REAL32
  floats, a REAL32 write of an INT32 parameter ignored, a bytewise INT32 write echoed.

PX4 runs at PX4_SIM_SPEED_FACTOR 1 and fc-sim at --speedup 1; a stream's rate is 1 / the median interval
between its frames on each autopilot's own clock (time_boot_ms), so a loaded machine does not move it:
a starved PX4 skips slots of some streams (SYS_STATUS goes out only when vehicle_status, cpuload or
battery_status was updated since the last one: 4.1 Hz by count / span beside two busy loops, its
configured 5 Hz by the median). The count / span figures are recorded too."""
from __future__ import annotations

import struct
import sys
import time

import pytest

from fc_common.mav import mavlink2 as M
from fc_common.params import encode_param_value
from fc_common.net import free_udp_port
from mavlink_tests.markers import REFLOWN_ON_PX4_SENSOR_LOSS
from fc_testbed.sitl import PREARM_BIT, PX4_API_PORT, StreamProbe
from fc_testbed.sitl_flight import tagged_on_px4_sensor_loss

# the test arms and disarms PX4: its upstream sensor loss at arming can come (docs/limits.md)
pytestmark = [pytest.mark.sitl, pytest.mark.e2e, pytest.mark.xdist_group("sitl"), pytest.mark.timeout(240),
              REFLOWN_ON_PX4_SENSOR_LOSS]

# PX4's onboard-link messages the sim does not send, and why
NOT_MODELLED = {
    8: "LINK_NODE_STATUS (development dialect)", 42: "MISSION_CURRENT (no missions)",
    49: "GPS_GLOBAL_ORIGIN (sent on change)", 87: "POSITION_TARGET_GLOBAL_INT (auto modes)",
    147: "BATTERY_STATUS (no battery model)", 241: "VIBRATION (no vibration model)",
    380: "TIME_ESTIMATE_TO_TARGET (no missions)", 410: "EVENT (PX4's events protocol)",
    411: "CURRENT_EVENT_SEQUENCE (events protocol)", 435: "AVAILABLE_MODES", 436: "CURRENT_MODE",
    12901: "OPEN_DRONE_ID_LOCATION", 12904: "OPEN_DRONE_ID_SYSTEM",
}
# answers and forwarded traffic, not streams
NOT_STREAMS = {22, 76, 77, 148, 244, 253}
# what an onboard client relies on: in both, at PX4's rates
CORE = {"HEARTBEAT": 0, "SYS_STATUS": 1, "ATTITUDE": 30, "ATTITUDE_QUATERNION": 31, "LOCAL_POSITION_NED": 32,
        "ATTITUDE_TARGET": 83, "HIGHRES_IMU": 105, "EXTENDED_SYS_STATE": 245, "ODOMETRY": 331,
        "ESTIMATOR_STATUS": 230, "GLOBAL_POSITION_INT": 33}
WINDOW_S = 10.0


def _pump_both(probes, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for p in probes:
            p.pump(0.01)


def _start_up(p: StreamProbe, timeout_s: float) -> dict:
    """First arm attempt at once, SYS_STATUS pre-arm bits, then wait for health and arm again."""
    hb = p.wait("HEARTBEAT", 60)
    assert hb is not None
    first = p.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0)
    st = p.wait("SYS_STATUS", 10)
    healthy = p.wait("SYS_STATUS", timeout_s, cond=lambda m: m.onboard_control_sensors_health & PREARM_BIT)
    ok = p.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0) if healthy is not None else None
    off = p.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0) if ok is not None else None
    return {"hb": hb, "first_arm": None if first is None else first.result, "first_status": st,
            "healthy": healthy, "armed": None if ok is None else ok.result,
            "disarmed": None if off is None else off.result}


def _check_start_up(name: str, g: dict) -> None:
    assert g["first_arm"] == M.MAV_RESULT_TEMPORARILY_REJECTED, (name, g)
    st = g["first_status"]
    assert not st.onboard_control_sensors_present & PREARM_BIT, name
    assert not st.onboard_control_sensors_enabled & PREARM_BIT, name
    assert not st.onboard_control_sensors_health & PREARM_BIT, name
    assert g["healthy"] is not None and g["armed"] == M.MAV_RESULT_ACCEPTED, (name, g)
    assert g["disarmed"] == M.MAV_RESULT_ACCEPTED, (name, g)


PARAMS = ("MAV_SYS_ID", "COM_OBL_RC_ACT", "COM_OF_LOSS_T", "MPC_THR_HOVER", "MIS_TAKEOFF_ALT")


def _check_param_encoding(name: str, params: dict) -> None:
    for n, (tp, raw, val) in params.items():
        if tp == M.MAV_PARAM_TYPE_INT32:
            assert raw == struct.pack("<i", int(val)), (name, n)
        else:
            assert tp == M.MAV_PARAM_TYPE_REAL32 and raw == struct.pack("<f", val), (name, n)
    assert params["MAV_SYS_ID"][1] == b"\x01\x00\x00\x00", name


def _check_param_writes(name: str, p: StreamProbe) -> None:
    p.send(M.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", 4.0, M.MAV_PARAM_TYPE_REAL32))
    echo = p.wait("PARAM_VALUE", 2.0, cond=lambda m: "COM_OBL_RC_ACT" in str(m.param_id))
    assert echo is None, (name, "a REAL32 write of an INT32 parameter must be ignored")
    p.send(M.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", encode_param_value(4, 6, True), 6))
    echo = p.wait("PARAM_VALUE", 3.0, cond=lambda m: "COM_OBL_RC_ACT" in str(m.param_id))
    assert echo is not None and struct.pack("<f", echo.param_value) == struct.pack("<i", 4), name


def test_api_streams_start_up_and_parameters_match_px4(sitl, procs, tmp_path, record_property):
    """What PX4 does and how the sim compares with it is checked under the sensor-loss tag (PX4's loss
    at arming explains a failure there); what fc-sim does alone never is."""
    px4_run = sitl.px4("px4", speed_factor=1)
    px4 = StreamProbe(PX4_API_PORT, px4_run.ns)
    port = free_udp_port()
    simp = StreamProbe(port)
    try:
        # each one's start-up probed from its own boot (the sim started only when PX4's is done: on a
        # loaded machine PX4's can take longer than the sim's 4 s refusal window)
        with tagged_on_px4_sensor_loss(px4_run):
            _check_start_up("px4", _start_up(px4, 60))
        procs.start([sys.executable, "-m", "fc_sim.cli", "--link", f"udpout:127.0.0.1:{port}", "--log-dir",
                     str(tmp_path / "sim"), "--log-level", "warning"], "fc-sim")
        _check_start_up("sim", _start_up(simp, 60))
        # parameters: types and bytes, each on its own, then the same for both
        params = {name: {n: p.param_get(n) for n in PARAMS} for name, p in (("px4", px4), ("sim", simp))}
        with tagged_on_px4_sensor_loss(px4_run):
            _check_param_encoding("px4", params["px4"])
        _check_param_encoding("sim", params["sim"])
        with tagged_on_px4_sensor_loss(px4_run):
            for n in PARAMS:
                assert params["px4"][n][0] == params["sim"][n][0], (n, params["px4"][n][0], params["sim"][n][0])
            _check_param_writes("px4", px4)
        _check_param_writes("sim", simp)
        # streams: ids and rates over the same window, each on its own clock
        for p in (px4, simp):
            p.reset_rates()
        _pump_both((px4, simp), WINDOW_S)
        rp, rs = px4.raw_stream_rates(), simp.raw_stream_rates()
        seen_px4 = {i for i in px4.raw_counts if i not in NOT_STREAMS}
        seen_sim = {i for i in simp.raw_counts if i not in NOT_STREAMS}
        record_property("rates_px4", {k: round(v, 2) for k, v in sorted(rp.items())})
        record_property("rates_sim", {k: round(v, 2) for k, v in sorted(rs.items())})
        for name, p in (("px4", px4), ("sim", simp)):
            record_property(f"count_rates_{name}",
                            {k: round(v, 2) for k, v in sorted(p.raw_rates_per_boot_s().items())})
        assert set(CORE.values()) <= seen_sim
        with tagged_on_px4_sensor_loss(px4_run):
            assert seen_sim <= seen_px4, ("the sim streams what PX4 does not", seen_sim - seen_px4)
            assert seen_px4 - seen_sim <= set(NOT_MODELLED), ("PX4 streams what the sim neither models nor lists",
                                                              seen_px4 - seen_sim - set(NOT_MODELLED))
            bad = {}
            for mid in seen_sim:
                if mid not in rp or mid not in rs:
                    bad[mid] = (rp.get(mid), rs.get(mid))
                elif abs(rs[mid] - rp[mid]) > 0.2 * rp[mid]:
                    bad[mid] = (round(rp[mid], 2), round(rs[mid], 2))
            assert not bad, ("rates differ by more than 20 % (px4, sim)", bad)
    finally:
        px4.close()
        simp.close()
