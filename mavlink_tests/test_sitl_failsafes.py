"""Failsafes against the real firmware (PX4 SIH, ArduPilot Copter SITL), each from a cold boot with the
daemon started together, faster than real time:

* the daemon SIGKILLed mid-flight → the autopilot's own action within its timeout: PX4's offboard
  loss (COM_OF_LOSS_T, read from the vehicle) takes it out of OFFBOARD; ArduPilot's GCS failsafe
  (FS_GCS_ENABLE 5 with MAV_GCS_SYSID = the daemon's sysid, both set and read back by the daemon's
  ardupilot profile at start) LANDs it FS_GCS_TIMEOUT after the last heartbeat, and it disarms;
* a ground station switches the mode → the daemon yields for good (exit 1) and never asks again;
* SIGTERM → the daemon asks HOLD (PX4) / LAND (ArduPilot), it is acknowledged, exit 0;
* a 3 s link outage (fc-linkem) mid-flight → a safe state (held or landing), the modes reported;
* the safety envelope: a 2 m distance limit that the 4 m square leaves → control handed back with
  the reason.
Times are compared on the autopilot's own clock (time_boot_ms as its ground station saw it).

Every ArduPilot row is flown on fc-sim's ArduPilot personality too (``ardupilot_personality``: its
FS_GCS_* failsafe, mode answers and COMMAND_ACKs as recorded; configs/ardupilot_sitl.yaml unchanged
but for the connection; no build, so in CI). After SIGTERM the parameters the daemon wrote at start
are read back from the autopilot: put back."""
from __future__ import annotations

import os
import signal
import struct
import time

import pytest

from mavlink_tests.markers import REFLOWN_ON_PX4_SENSOR_LOSS, sitl_targets
from fc_testbed.flight import commands_answered_after
from fc_testbed.sitl_flight import mode_sequence, params_put_back, start_mission

DO_SET_MODE = 176

# the rows on a build are marked sitl and pinned to the sitl xdist group (markers.sitl_targets)
pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300), REFLOWN_ON_PX4_SENSOR_LOSS]

# the speed-up of these flights: PX4 SIH at 3x lost its simulated baro and compass mid-flight in 2 of
# 2 runs ("No valid data from Baro 0", blind land), at 5x in none of the idle runs
SPEEDUP = {"px4": 5.0, "ardupilot": 5.0}
CONTROL = {"px4": "OFFBOARD", "ardupilot": "GUIDED_NOGPS"}
SAFE = {"px4": ("AUTO.LOITER", "AUTO.LAND", "AUTO.RTL", "POSCTL", "ALTCTL"), "ardupilot": ("LAND", "ALT_HOLD", "RTL")}
SHORT = ("trajectory.duration_s=30",)        # the hover and a part of the square: enough for a fault


def _wait_mode(m, mode: str, timeout_s: float, after: int = 0):
    return m.watcher.wait_event(lambda e: e.kind == "heartbeat" and e.data["mode"] == mode, timeout_s, start=after)


def _engaged(m, timeout_s: float = 120.0):
    ev = _wait_mode(m, CONTROL[m.autopilot], timeout_s)
    assert ev is not None, m.explain()
    assert m.wait_flying(60), m.explain()
    return ev


@sitl_targets("px4", "ardupilot")
def test_daemon_sigkill_autopilot_takes_over(sitl, autopilot, record_property):
    m = start_mission(sitl, autopilot, f"{autopilot}-kill", speedup=SPEEDUP[autopilot], adapt_to_load=True, sets=SHORT)
    _engaged(m)
    time.sleep(1.0)
    if autopilot == "px4":
        got = m.watcher.param_get("COM_OF_LOSS_T")
        assert got is not None
        timeout_s = float(got[0])
    else:
        # ArduPilot sends every value as the float itself (C cast), whatever its type
        got = {n: struct.unpack("<f", m.watcher.param_get(n)[2])[0]
               for n in ("FS_GCS_ENABLE", "MAV_GCS_SYSID", "FS_GCS_TIMEOUT")}
        assert got["FS_GCS_ENABLE"] == 5 and got["MAV_GCS_SYSID"] == 245, got    # set by the daemon at start
        timeout_s = got["FS_GCS_TIMEOUT"]
    n_events = len(m.watcher.events)
    kill_boot_ms = m.watcher.last_boot_ms
    m.daemon.signal(signal.SIGKILL)
    m.daemon.wait(10)
    ev = m.watcher.wait_event(lambda e: e.kind == "heartbeat" and e.data["mode"] != CONTROL[autopilot],
                              60, start=n_events)
    assert ev is not None, m.explain()
    reaction_s = (ev.boot_ms - kill_boot_ms) / 1000.0
    record_property("failsafe", {"mode": ev.data["mode"], "reaction_s": reaction_s, "timeout_s": timeout_s})
    print(f"\n{autopilot}: SIGKILL -> {ev.data['mode']} after {reaction_s:.2f} s of autopilot time "
          f"(timeout {timeout_s:g} s)")
    assert ev.data["mode"] in SAFE[autopilot], ev.data
    # within its timeout (+1 s: the heartbeat that shows it comes at 1 Hz of its clock, +1 for the stream)
    assert reaction_s <= timeout_s + 2.0, (reaction_s, timeout_s)
    if autopilot == "ardupilot":
        assert ev.data["mode"] == "LAND"
        landed = m.watcher.wait_event(lambda e: e.kind == "heartbeat" and not e.data["armed"], 120, start=n_events)
        assert landed is not None, m.modes()


@sitl_targets("px4", "ardupilot")
def test_gcs_mode_switch_daemon_yields(sitl, autopilot):
    m = start_mission(sitl, autopilot, f"{autopilot}-gcs", speedup=SPEEDUP[autopilot], adapt_to_load=True, sets=SHORT)
    _engaged(m)
    time.sleep(1.0)
    target = {"px4": (4 << 16) | (3 << 24), "ardupilot": 2}[autopilot]      # AUTO.LOITER / ALT_HOLD
    n = len(m.watcher.events)
    ack = m.watcher.set_mode(target)
    assert ack is not None and ack.data["result"] == 0, m.explain()
    m.wait(60)
    assert m.rc == 1 and "pilot or a ground station" in m.summary.get("reason", ""), m.explain()
    # the modes the ground station saw from the switch on (the watcher's heartbeat events after it:
    # slicing m.modes() by the count of all events since took in modes from before the switch)
    after = mode_sequence([(e.boot_ms, e.data["mode"], e.data["armed"]) for e in m.watcher.events[n:]
                           if e.kind == "heartbeat"])
    left = next((i for i, mode in enumerate(after) if mode != CONTROL[autopilot]), None)
    assert left is not None, (after, m.explain())                          # the switch was seen
    assert CONTROL[autopilot] not in after[left:], (after, m.explain())    # never taken back
    sent = m.summary["counters"]["sent"]
    assert sent.get("COMMAND_LONG", 0) >= 1


@sitl_targets("px4", "ardupilot")
def test_sigterm_requests_hold_or_land(sitl, autopilot):
    m = start_mission(sitl, autopilot, f"{autopilot}-term", speedup=SPEEDUP[autopilot], adapt_to_load=True, sets=SHORT)
    _engaged(m)
    time.sleep(1.0)
    n = len(m.watcher.events)
    t_signal = time.time()                       # the daemon's tlog stamps its records on the wall clock
    m.daemon.signal(signal.SIGTERM)
    m.wait(60)
    want = {"px4": ("HOLD", "AUTO.LOITER"), "ardupilot": ("LAND", "LAND")}[autopilot]
    assert m.rc == 0 and f"{want[0]} requested" in m.summary.get("reason", ""), m.explain()
    ev = _wait_mode(m, want[1], 30, after=n)
    assert ev is not None, m.explain()
    # the mode request the daemon sent after the signal, and the autopilot's answer to that request
    # (not any COMMAND_ACK of the flight: arming and the engagement are acknowledged too)
    asked = {"px4": (4, 3), "ardupilot": (9, 0)}[autopilot]      # AUTO.LOITER (main 4, sub 3) / LAND (9)
    answered = commands_answered_after(m.log_dir / "flight.tlog", t_signal, DO_SET_MODE)
    mode_of = lambda c: (int(c.param2), int(c.param3))  # noqa: E731 - DO_SET_MODE's custom main/sub mode
    ours = [(c, a) for c, a in answered if mode_of(c) == asked]
    assert ours, ([(mode_of(c), a) for c, a in answered], m.explain())
    assert any(a is not None and a.result == 0 for _c, a in ours), ([(mode_of(c), a) for c, a in ours], m.explain())
    # what the daemon changed at start (ArduPilot: MAV_GCS_SYSID, FS_GCS_ENABLE, GUID_OPTIONS), put back
    back = params_put_back(m)
    print(f"\n{autopilot}: SIGTERM -> {want[0]} acknowledged; parameters put back {back}")
    if autopilot == "ardupilot":
        assert {"MAV_GCS_SYSID", "FS_GCS_ENABLE"} <= set(back), (back, m.explain())
    assert all(v["put_back"] and v["now"] == v["original"] for v in back.values()), (back, m.explain())


@sitl_targets("px4", "ardupilot")
def test_link_outage_ends_in_a_safe_state(sitl, autopilot, record_property):
    # fc-linkem between the autopilot and the daemon: the whole link is gone for 3 s of wall time
    # (15 s of the autopilot's at 5x) from a moment well into the hover
    m = start_mission(sitl, autopilot, f"{autopilot}-outage", speedup=SPEEDUP[autopilot], adapt_to_load=True, sets=("trajectory.duration_s=41",),
                      link_via=["--outage-on-signal", "3"])
    _engaged(m)
    # the emulated link runs at the daemon's priority (a busy machine must not starve the "radio");
    # read once both are flying (right after the spawn, `nice` may not have run yet)
    assert os.getpriority(os.PRIO_PROCESS, m.linkem.pid) == os.getpriority(os.PRIO_PROCESS, m.daemon.pid)
    time.sleep(1.0)
    m.linkem.signal(signal.SIGUSR1)
    m.wait(180)
    seq = mode_sequence(m.modes())
    record_property("modes", seq)
    print(f"\n{autopilot} outage: exit {m.rc} ({m.summary.get('reason')}); modes {seq}")
    assert m.rc is not None and CONTROL[autopilot] in seq, m.explain()
    # whatever the daemon concluded, the vehicle ends held or landed, never left in offboard/guided
    tail = seq[seq.index(CONTROL[autopilot]) + 1:]
    assert tail and tail[-1] in SAFE[autopilot], (seq, m.explain())


@sitl_targets("px4", "ardupilot")
def test_envelope_hands_control_back(sitl, autopilot):
    m = start_mission(sitl, autopilot, f"{autopilot}-envelope", speedup=SPEEDUP[autopilot], adapt_to_load=True,
                      sets=("envelope.max_distance_m=2.0",))
    m.wait(180)
    reason = m.summary.get("reason", "")
    assert m.rc == 1 and "safety envelope" in reason and "distance from home" in reason, m.explain()
    seq = mode_sequence(m.modes())
    assert seq[-1] in SAFE[autopilot], seq
    # it left the envelope during the square, not before: the hover at (0, 0) is inside it
    assert m.summary["flight"]["t_end_s"] > 25.0, m.summary["flight"]["t_end_s"]
