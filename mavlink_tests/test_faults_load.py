"""The sim under load, in real time: it serves the daemon (ODOMETRY at 100 Hz on the API link,
setpoints back) and two more clients on its gcs link that ask for every stream at the link's cap
(50 Hz each; HEARTBEAT's interval is refused, as PX4 refuses it). Asserted: the mission is flown;
every stream reaches both clients at the interval asked for, checked on the sim's own stamps (whole
multiples of the interval apart: nothing off the rate, whatever the load) or, for unstamped
messages, by count beside the stamped ones of the same window; little lost on the loopback. Reported (not asserted: `fc-companion bench` reports timing):
the rates as the clients' clocks saw them, the daemon's tick lateness and state age."""
from __future__ import annotations

import json
import threading
import time

import pytest

from fc_companion.daemon import CSV_COLUMNS
from fc_testbed.faults import check_records, start_mission, walk_tlog
from fc_common.net import free_udp_ports
from fc_testbed.harness import M, MavClient
from fc_testbed.timing import message_stamp_us, stream_on_grid
from fc_sim.config import STREAM_MESSAGES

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
                # HEARTBEAT's interval is refused, as PX4 refuses it: it stays at 1 Hz
                want = M.MAV_RESULT_FAILED if name == "HEARTBEAT" else M.MAV_RESULT_ACCEPTED
                assert ack is not None and ack.result == want, (name, ack)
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
    rates, grids = {}, {}
    for key, msgs in got.items():
        counts = {name: 0 for name in STREAM_MESSAGES}
        stamps: dict[str, list[int]] = {name: [] for name in STREAM_MESSAGES}
        for msg in msgs:
            n = msg.get_type()
            if n in counts and msg.get_srcComponent() == 1:
                counts[n] += 1
                t = message_stamp_us(msg)
                if t is not None:
                    stamps[n].append(t)
        rates[key] = {n: round(v / WINDOW_S, 1) for n, v in counts.items()}
        grids[key] = {n: stream_on_grid(st, int(1e6 / GCS_HZ)) for n, st in stamps.items() if len(st) >= 10}
    # the daemon's ODOMETRY (asked at its control rate, 100 Hz), from its tlog
    check_records(m.daemon_dir, s, columns=CSV_COLUMNS)
    odo = [int.from_bytes(f[10:18], "little") for ts, f in walk_tlog(m.daemon_dir / "flight.tlog")
           if f[0] == 0xFD and f[5] == 1 and f[6] == 1 and int.from_bytes(f[7:10], "little") == 331]
    odo = odo[len(odo) // 10:-len(odo) // 10]          # the flight, not its start or end
    odo_grid = stream_on_grid(odo, 10_000)
    loop = s["loop"]
    figures = {"gcs_rates_hz_receiver_clock": rates, "daemon_odometry": {k: v for k, v in odo_grid.items()},
               "lateness_us": loop.get("lateness_us"), "state_age_at_send_us": loop.get("state_age_at_send_us"),
               "overruns": loop.get("overruns"), "ticks": loop.get("ticks")}
    record_property("load", json.dumps(figures, default=str))
    print("\nload (daemon + 2 ground stations at 50 Hz, every stream):", json.dumps(figures, default=str))
    for key in got:
        g = grids[key]
        # stamped streams: on the 20 ms grid of the sim's clock (to a plant step), at most 5 % lost by a loaded receiver
        # (a stall of ~0.3 s fills the socket buffer; measured: 0 lost idle and with two busy loops)
        assert len(g) >= 8, (key, sorted(g))
        bad = {n: v for n, v in g.items() if v["off_grid"] or v["loss"] > 0.05}
        assert not bad, (key, bad)
        # unstamped streams (SYS_STATUS, EXTENDED_SYS_STATE, ...): the same interval, so the same count in the
        # window as the stamped ones (each stream has its own phase: +-1, plus what a receiver lost)
        ref = max(v["n"] + v["missing"] for v in g.values())
        unstamped = (n for n in rates[key] if n not in g and n != "HEARTBEAT")
        for n, c in ((n, int(rates[key][n] * WINDOW_S)) for n in unstamped):
            assert 0.95 * ref - 1 <= c <= ref + 1, (key, n, c, ref)
    assert not odo_grid["off_grid"] and odo_grid["loss"] <= 0.05, odo_grid
