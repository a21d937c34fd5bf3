"""The sim under load, in real time: it serves the daemon (ODOMETRY at 100 Hz on the API link,
setpoints back) and two more clients on its gcs link that ask for every stream at the link's cap
(50 Hz, 12 streams: 600 messages/s to each). Reported: the daemon's tick lateness and state →
setpoint latency, and every stream rate as measured by the clients and by the daemon."""
from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from mavlink_tests.faults import check_records, start_mission, walk_tlog
from mavlink_tests.harness import M, MavClient, free_udp_ports
from sim.config import STREAM_MESSAGES

pytestmark = pytest.mark.e2e
GCS_HZ = 50.0
WINDOW_S = 4.0


@pytest.mark.timeout(90)
def test_sim_with_two_full_rate_ground_stations_daemon_on_time(procs, tmp_path, record_property):
    (gcs_bind,) = free_udp_ports(1)
    m = start_mission(procs, tmp_path, trajectory_s=10.0, sim_gcs_bind_port=gcs_bind)
    c1 = m.gcs
    c2 = MavClient(sysid=254, compid=190)
    try:
        assert c1.wait_heartbeat(20) is not None
        c2.peer = ("127.0.0.1", gcs_bind)           # a second ground station: it writes first
        c2.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3))
        assert c2.wait_heartbeat(5) is not None
        for c in (c1, c2):
            for name, msgid in STREAM_MESSAGES.items():
                ack = c.set_message_interval(msgid, 1e6 / GCS_HZ)
                assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, (name, ack)
        m.wait_flying(20)
        time.sleep(1.0)
        got: dict[str, list] = {}

        def collect(c, key):
            c.drain()                               # only what arrives in the window counts
            got[key] = c.collect(WINDOW_S)
        threads = [threading.Thread(target=collect, args=(c, k)) for c, k in ((c1, "gcs1"), (c2, "gcs2"))]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert m.daemon.alive(), "the flight ended inside the measuring window"
    finally:
        c1.close()
        c2.close()
    rc = m.wait_daemon(40)
    m.stop_sim()
    s = m.daemon_summary()
    assert rc == 0 and s["reason"] == "mission flown; landed", m.daemon_log()[-3000:]
    rates = {}
    for key, msgs in got.items():
        counts = {name: 0 for name in STREAM_MESSAGES}
        for msg in msgs:
            if msg.get_type() in counts and msg.get_srcComponent() == 1:
                counts[msg.get_type()] += 1
        rates[key] = {n: round(v / WINDOW_S, 1) for n, v in counts.items()}
    # the daemon's ODOMETRY (asked at its control rate, 100 Hz), from its tlog's arrival stamps
    check_records(m.daemon_dir, s)
    stamps = np.array([ts for ts, f in walk_tlog(m.daemon_dir / "flight.tlog")
                       if f[0] == 0xFD and f[5] == 1 and f[6] == 1 and int.from_bytes(f[7:10], "little") == 331]) * 1e-6
    mid = stamps[(stamps > stamps[0] + 1.0) & (stamps < stamps[-1] - 1.0)]
    odometry_hz = (len(mid) - 1) / (mid[-1] - mid[0])
    loop = s["loop"]
    figures = {"gcs_rates_hz": rates, "daemon_odometry_hz": round(odometry_hz, 1),
               "lateness_us": loop["lateness_us"], "state_to_setpoint_us": loop["state_to_setpoint_us"],
               "compute_us": loop["compute_us"], "bare_timer_lateness_us": loop["bare_timer_lateness_us"],
               "overruns": loop["overruns"], "ticks": loop["ticks"]}
    record_property("load", json.dumps(figures))
    print("\nload (daemon + 2 ground stations at 50 Hz x 12 streams):", json.dumps(figures))
    for key, r in rates.items():
        bad = {n: v for n, v in r.items() if abs(v - GCS_HZ) > 0.1 * GCS_HZ}
        assert not bad, (key, bad)
    assert abs(odometry_hz - 100.0) <= 10.0, odometry_hz
    assert s["flight"]["ticks"] >= 0.97 * 10.0 * 100
    assert loop["overruns"] <= 0.02 * loop["ticks"], loop
    assert loop["lateness_us"]["median"] < 1000.0 and loop["state_to_setpoint_us"]["median"] < 1000.0, loop
