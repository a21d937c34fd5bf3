"""The SITL harness against the real autopilots: PX4 SIH (twice at once: one namespace each, the same
ports and /tmp files inside) and ArduPilot Copter boot from cold, a ground-station watcher on each
GCS port sees the autopilot's heartbeat and clock, a GCS mode switch is acknowledged and shown, and
stopping leaves no process and no namespace behind while the autopilots' own records stay readable
outside. Speeds: PX4 PX4_SIM_SPEED_FACTOR 2, ArduPilot --speedup 5 (both hold with both cores busy).

fc-sim's ArduPilot personality through the same launcher interface (sitl.ArduPilotPersonality; no
build, no namespace: free ports of 127.0.0.1, so in CI), twice at once: boots cold, the watcher on its
GCS port sees its heartbeat and clock, a GCS mode switch is acknowledged and shown (ALT_HOLD: the
build's row asks GUIDED, which the personality refuses with ArduPilot's text, a documented difference
checked here), stopping leaves no process behind and its records readable."""
from __future__ import annotations

import os
import time

import pytest

from mavlink_tests.markers import PERSONALITY_ID
from fc_testbed.sitl import Px4Sitl

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(240)]


def _wait_clock(w, boot_ms: int, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if w.last_boot_ms is not None and w.last_boot_ms >= boot_ms:
            return True
        time.sleep(0.05)
    return False


@pytest.mark.sitl
@pytest.mark.xdist_group("sitl")
def test_px4_twice_and_ardupilot_boot_cold_in_parallel_and_stop_cleanly(sitl, record_property):
    a = sitl.px4("px4-a", speed_factor=2)
    b = sitl.px4("px4-b", speed_factor=2)
    ap = sitl.ardupilot("ardupilot", speedup=5)
    watchers = {"px4-a": a.watcher(), "px4-b": b.watcher(), "ardupilot": ap.watcher()}
    expect = {"px4-a": (12, "AUTO.LOITER"), "px4-b": (12, "AUTO.LOITER"), "ardupilot": (3, "STABILIZE")}
    runs = {"px4-a": a, "px4-b": b, "ardupilot": ap}
    for name, w in watchers.items():
        ev = w.wait_heartbeat(90)
        assert ev is not None, (name, runs[name].log_tail())
        autopilot, mode = expect[name]
        assert (ev.data["autopilot"], ev.data["type"], ev.data["mode"], ev.data["armed"]) == (autopilot, 2, mode, False)
        # the autopilot's own clock (time_boot_ms) reaches the watcher and advances
        assert _wait_clock(w, 3000, 60), (name, w.last_boot_ms)
    # every PX4 boots with the tone alarm's circuit breaker set (sitl.Px4Sitl.BOOT_PARAMS: the arming
    # tune's note scheduling cost PX4 SITL its simulated sensors in a quarter of the flights)
    assert all("CBRK_BUZZER: curr: 0 -> new: 782097" in r.stdout_text() for r in (a, b)), a.log_tail()
    # three namespaces, each holding its autopilot; PX4's fixed /tmp files are private to each
    inos = {r.ns.netns_ino for r in runs.values()}
    assert len(inos) == 3 and all(len(r.ns.members()) >= 2 for r in runs.values())
    inside = [os.listdir(f"/proc/{r.proc.pid}/root/tmp") for r in (a, b)]     # each PX4's own /tmp
    assert all({"px4-sock-0", "px4_lock-0"} <= set(names) for names in inside), inside
    assert not os.path.exists("/tmp/px4_lock-0")
    # a GCS mode switch, as the daemon tests need it: ArduPilot to GUIDED (4), acknowledged and shown
    wap = watchers["ardupilot"]
    ack = wap.set_mode(4)
    assert ack is not None and ack.data["result"] == 0, wap.events[-5:]
    assert wap.wait_event(lambda e: e.kind == "heartbeat" and e.data["mode"] == "GUIDED", 30) is not None
    record_property("first_heartbeat_boot_ms", {n: w.heartbeats()[0].boot_ms for n, w in watchers.items()})
    for r in runs.values():
        r.stop()
    # the namespace's last members (its holder, a reaped child) may take a moment to go on a busy machine
    t_end = time.monotonic() + 20.0
    while not all(r.ns.gone() for r in runs.values()) and time.monotonic() < t_end:
        time.sleep(0.2)
    assert all(r.ns.gone() for r in runs.values()), {n: r.ns.members() for n, r in runs.items()}
    assert not any(r.proc.alive() for r in runs.values())
    # the autopilots' own records, outside the namespaces
    for r in (a, b):
        assert "px4 starting" in r.stdout_text() and "Exiting" in r.stdout_text(), r.log_tail()
        ulogs = r.ulogs()
        assert ulogs and ulogs[0].stat().st_size > 1000, ulogs
        assert (r.work / "parameters.bson").exists()
    assert "Starting sketch 'ArduCopter'" in ap.stdout_text(), ap.log_tail()
    assert (ap.work / "eeprom.bin").exists()


@pytest.mark.parametrize("sitl", [pytest.param("personality", id=PERSONALITY_ID)], indirect=True)
def test_ardupilot_personality_boots_cold_twice_in_parallel_and_stops_cleanly(sitl, record_property):
    runs = {n: sitl.ardupilot(n, speedup=5) for n in ("ap-a", "ap-b")}
    # no namespace: each on free ports of its own
    ports = [p for r in runs.values() for p in (r.api_port, r.gcs_port, r.linkem_port)]
    assert len(set(ports)) == len(ports) and all(r.ns is None for r in runs.values()), ports
    watchers = {n: r.watcher() for n, r in runs.items()}
    for name, w in watchers.items():
        ev = w.wait_heartbeat(60)
        assert ev is not None, (name, runs[name].log_tail())
        assert (ev.data["autopilot"], ev.data["type"], ev.data["mode"], ev.data["armed"]) == (3, 2, "STABILIZE", False)
        assert _wait_clock(w, 3000, 60), (name, w.last_boot_ms)
    w = watchers["ap-a"]
    # GUIDED needs a position the personality does not fly (docs/sim_ardupilot.md: only STABILIZE,
    # ALT_HOLD, LAND and GUIDED_NOGPS): refused as ArduPilot refuses a mode, with its text
    n = len(w.events)
    ack = w.set_mode(4)
    assert ack is not None and ack.data["result"] == 4, w.events[-5:]
    assert w.wait_event(lambda e: e.kind == "statustext" and e.data["text"].startswith("Mode change to GUIDED failed"),
                        10, start=n) is not None, w.texts()[-5:]
    ack = w.set_mode(2)                                                  # ALT_HOLD: flown
    assert ack is not None and ack.data["result"] == 0, w.events[-5:]
    assert w.wait_event(lambda e: e.kind == "heartbeat" and e.data["mode"] == "ALT_HOLD", 30) is not None
    # (its first heartbeats come before any stamped message: their boot_ms is unknown to the watcher)
    record_property("first_heartbeat_wall_s", {n: round(w.heartbeats()[0].wall_s - runs[n].started_wall, 2)
                                               for n, w in watchers.items()})
    for r in runs.values():
        r.stop()
    assert not any(p.alive() for p in sitl.group.procs), [(p.name, p.alive()) for p in sitl.group.procs]
    for r in runs.values():
        s = r.summary()                                       # written at its exit
        assert s["sim_time_s"] >= 3.0, s
        assert (r.work / "sim.tlog").stat().st_size > 1000


@pytest.mark.sitl
@pytest.mark.xdist_group("sitl")
def test_px4_run_folder_must_be_fresh(tmp_path, px4_dir):
    from fc_testbed.harness import ProcessGroup
    (tmp_path / "px4").mkdir()
    with pytest.raises(FileExistsError):
        Px4Sitl(ProcessGroup(tmp_path / "p"), tmp_path, px4_dir)
