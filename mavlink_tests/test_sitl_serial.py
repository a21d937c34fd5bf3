"""ArduPilot SITL over a serial link: ``--serial0 uart:/dev/pts/N:BAUD`` on one pty of a bridged pair,
a plain pymavlink serial client on the other (``/dev/pts/M`` at BAUD, as the daemon connects with
``/dev/pts/M,BAUD``), at 57600 and 921600 baud, both at once (one namespace each).

A pty ignores the baud rate set on it (measured, docs/sitl.md: ArduPilot pushed 43 kB/s through a
"57600 baud" pty), so the harness's bridge throttles each direction to baud/10 bytes/s (8N1, never
dropping: the writer waits, as on a UART). Checked: heartbeats arrive at both rates; asked for every
stream at 50 Hz, the 57600 link carries no more than its budget while the 921600 one carries more
than the 57600 budget could."""
from __future__ import annotations

import os
import time

import pytest

pytestmark = [pytest.mark.sitl, pytest.mark.e2e, pytest.mark.timeout(180)]
os.environ.setdefault("MAVLINK20", "1")


def _client(device: str):
    from pymavlink import mavutil
    path, baud = device.rsplit(",", 1)
    return mavutil.mavlink_connection(path, baud=int(baud), source_system=245, source_component=191,
                                      dialect="common", autoreconnect=False)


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
