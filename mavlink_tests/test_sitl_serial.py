"""ArduPilot SITL over a serial link: ``--serial0 uart:/dev/pts/N:BAUD`` on one pty of a bridged pair,
a plain pymavlink serial client on the other (``/dev/pts/M`` at BAUD, as the daemon connects with
``/dev/pts/M,BAUD``), at 57600 and 921600 baud, both at once (one namespace each).

A pty ignores the baud rate set on it (measured, docs/sitl.md: ArduPilot pushed 43 kB/s through a
"57600 baud" pty), so the harness's bridge throttles each direction to baud/10 bytes/s (8N1, never
dropping: the writer waits, as on a UART). Checked: heartbeats arrive at both rates; asked for every
stream at 50 Hz, the 57600 link carries no more than its budget while the 921600 one carries more
than the 57600 budget could.

The ArduPilot personality's rows (``ardupilot_personality``) are skipped: fc-sim's links are UDP only
(docs/sim_ardupilot.md, differences)."""
from __future__ import annotations

import os
import time

import pytest

from mavlink_tests.markers import sitl_kinds

# the rows on a build are marked sitl and pinned to the sitl xdist group (markers.sitl_kinds)
pytestmark = [pytest.mark.e2e, pytest.mark.timeout(180)]
NO_SERIAL = ("fc-sim's links are UDP only (no serial transport: ArduPilot's --serial0 uart: on a pty, its "
             "baud-rate budget and full-transmit-buffer skipping are not modelled; docs/sim_ardupilot.md)")
os.environ.setdefault("MAVLINK20", "1")


def _client(device: str):
    from pymavlink import mavutil
    path, baud = device.rsplit(",", 1)
    return mavutil.mavlink_connection(path, baud=int(baud), source_system=245, source_component=191,
                                      dialect="common", autoreconnect=False)


@sitl_kinds(personality_skip=NO_SERIAL)
def test_heartbeats_over_pty_pairs_at_57600_and_921600_within_the_baud_budget(sitl, record_property):
    runs = {b: sitl.ardupilot_over_pty(b, name=f"ardupilot-{b}") for b in (57600, 921600)}
    conns = {}
    try:
        for b, run in runs.items():
            c = conns[b] = _client(run.client_device)
            beats = []
            deadline = time.monotonic() + 60
            while len(beats) < 3 and time.monotonic() < deadline:
                m = c.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
                if m is not None and m.get_srcSystem() == 1 and m.get_srcComponent() == 1:
                    beats.append(m)
            assert len(beats) == 3, (b, run.log_tail())
            assert beats[0].autopilot == 3 and beats[0].type == 2
            c.mav.request_data_stream_send(1, 1, 0, 50, 1)            # every stream at 50 Hz
        time.sleep(2.0)
        start = {b: (run.pty.bytes_ap_to_client, time.monotonic()) for b, run in runs.items()}
        end_at = time.monotonic() + 4.0
        while time.monotonic() < end_at:
            for c in conns.values():                                   # keep the client side drained
                while c.recv_msg() is not None:
                    pass
            time.sleep(0.02)
        rate = {b: (run.pty.bytes_ap_to_client - start[b][0]) / (time.monotonic() - start[b][1])
                for b, run in runs.items()}
        record_property("bytes_per_s", {b: round(r) for b, r in rate.items()})
        assert rate[57600] <= 1.05 * 57600 / 10, rate                    # never above the link's budget
        assert rate[921600] > 1.5 * 57600 / 10, rate                     # and 921600 is not held to it
    finally:
        for c in conns.values():
            c.close()


@sitl_kinds(personality_skip=NO_SERIAL)
@pytest.mark.timeout(300)
def test_daemon_flies_over_serial_at_57600_and_921600(sitl, record_property):
    """The daemon on the client end of the pty pairs (``--connect /dev/pts/M,BAUD``), ArduPilot in real
    time (a serial link's budget is per wall second): the daemon sizes its state stream and control
    rate from the baud rate it is given (57600: ~25 Hz of ATTITUDE_QUATERNION + LOCAL_POSITION_NED in
    half the link), the 57600 link stays within its byte budget, and the hover mission completes at
    both rates."""
    from fc_testbed.sitl_flight import start_mission
    sets = ("trajectory.duration_s=6", "trajectory.waypoints.points=[{pos_m: [0, 0, 2], dwell_s: 6}]")
    ms = {b: start_mission(sitl, "ardupilot", f"ap-serial-{b}", speedup=1.0, over_pty=b, sets=sets)
          for b in (57600, 921600)}
    for b, m in ms.items():
        m.wait(240)
        assert m.rc == 0 and m.summary.get("reason") == "mission flown; landed", (b, m.explain())
    rate = {b: m.summary["rate_hz"] for b, m in ms.items()}
    record_property("control_rate_hz", rate)
    assert rate[57600] < 50 and rate[921600] == 50, rate          # sized from the baud rate
    # what went over the 57600 link: within its byte budget (the bridge counts the bytes)
    run = ms[57600].run
    wall = max(1e-6, ms[57600].wall_s)
    assert run.pty.bytes_ap_to_client / wall <= 1.05 * 57600 / 10
    assert run.pty.bytes_client_to_ap / wall <= 0.5 * 57600 / 10       # our setpoints: well inside
