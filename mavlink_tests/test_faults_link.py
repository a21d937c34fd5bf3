"""The full loop (real fc-sim, real fc-companion run, and fc-linkem between them where the link is
impaired) in bad weather and over a bad link: moderate Dryden turbulence, 10 % loss with
50 ± 20 ms delay, and a 2 s outage mid-flight ending in LAND or in a resumed mission.

Every figure a bound is stated from was measured on this machine (2 cores), the bound set with
margin; the injected faults are read back from linkem's stats file. After every flight the records
are checked complete (``faults.check_records``)."""
from __future__ import annotations

import json
import signal
import time
import logging

import numpy as np
import pytest

from fc_companion.daemon import CSV_COLUMNS
from fc_testbed.faults import (FAST_LAND, SIM_RIGID, check_records, daemon_frames, mode_changes,
                                  mode_requests, position_errors, sim_tlog, start_mission, statustexts,
                                  truth_rows)

pytestmark = pytest.mark.e2e
_log = logging.getLogger(__name__)

OFFBOARD_KINDS = ("attitude", "rates", "torque")


@pytest.mark.timeout(90)
def test_dryden_moderate_turbulence_tracking_bounded(procs, tmp_path, record_property):
    """Rigid-body sim from the ground (arm, take off, hover 10 s at 1 m, land) in lockstep with
    Dryden turbulence at the moderate level (W20 = 30 kt, seeded). Measured: max |e_pos| 0.35 m,
    RMS per axis <= 0.15 m (seed 0; seed 3: 0.31 m, 0.13 m); calm air: x and y errors exactly 0."""
    m = start_mission(procs, tmp_path, mode="attitude", lockstep=True, sim_config=SIM_RIGID,
                      sim_sets=("disturbances.dryden.enabled=true", "disturbances.dryden.intensity=moderate")
                      + FAST_LAND, trajectory_s=10.0, trajectory_pos=(0.0, 0.0, 1.0), gcs=False)
    rc = m.wait_daemon(60)
    m.stop_sim()
    s = m.daemon_summary()
    assert rc == 0 and s["reason"] == "mission flown; landed", m.daemon_log()[-3000:]
    rec = check_records(m.daemon_dir, s, columns=CSV_COLUMNS)
    e = position_errors(rec.rows, t_min=2.0)              # after the takeoff offset has settled
    norm = np.linalg.norm(e[:, 1:], axis=1)
    rms = np.sqrt((e[:, 1:] ** 2).mean(axis=0))
    figures = {"max_pos_error_m": float(norm.max()), "rms_xyz_m": rms.round(4).tolist()}
    record_property("dryden_moderate", json.dumps(figures))
    print("\nDryden moderate, lockstep hover:", json.dumps(figures))
    assert norm.max() < 0.6 and (rms < 0.25).all(), figures
    assert (rms[:2] > 0.02).all(), figures                # the turbulence really pushed the vehicle
    sim = m.sim_summary()
    assert not sim["final"]["crashed"] and not sim["final"]["armed"] and sim["final"]["landed_state"] == 1
    assert [c[1:] for c in mode_changes(truth_rows(m.sim_dir / "truth.csv"))][:4] == [
        ("HOLD", "TAKEOFF"), ("TAKEOFF", "HOLD"), ("HOLD", "OFFBOARD"), ("OFFBOARD", "LAND")]


WAYPOINTS = """kind: waypoints
duration_s: 9.0
waypoints:
  speed_m_s: 0.5
  points:
    - {pos_m: [0.0, 0.0, 1.0]}
    - {pos_m: [1.0, 0.0, 1.5]}
    - {pos_m: [1.0, 1.0, 1.5]}
    - {pos_m: [0.0, 0.0, 1.0], dwell_s: 2.0}
"""


@pytest.mark.timeout(90)
def test_loss_and_delay_mission_completes_tracking_bounded(procs, tmp_path, record_property):
    """10 % random loss and 50 ± 20 ms delay in both directions, real time, the paper plant in the
    attitude output mode flying a 9 s waypoint box. Measured: max |e_pos| 0.035 m (as without
    impairment), the state 100-110 ms old when its setpoint reached the sim. (The rigid body does
    not tolerate this delay: see the report.)"""
    traj = tmp_path / "box.yaml"
    traj.write_text(WAYPOINTS)
    # with 10 % loss, a 3 s heartbeat timeout trips on two 1 Hz heartbeats lost in a row (~1 % a
    # second, ~14 % per flight): the lossy link gets 5 s (three in a row: 0.1 %)
    m = start_mission(procs, tmp_path, mode="attitude", trajectory=traj,
                      sim_sets=("scenario.engage_state.enabled=false", "disturbances.steps=[]",
                                "start.pos_m=[0,0,1]") + FAST_LAND,
                      daemon_overrides={"link": {"heartbeat_timeout_s": 5.0}},
                      linkem_args=["--drop", "0.1", "--delay-ms", "50", "--jitter-ms", "20"], gcs=False)
    rc = m.wait_daemon(60)
    st = m.linkem.stop()
    m.stop_sim()
    s = m.daemon_summary()
    assert rc == 0 and s["reason"] == "mission flown; landed", m.daemon_log()[-3000:]
    # the emulator really dropped ~10 % and delayed everything, both ways
    injected = {}
    for d in ("a_to_b", "b_to_a"):
        c = st[d]
        ratio = c["dropped_random"] / c["received"]
        injected[d] = {"received": c["received"], "dropped": c["dropped_random"], "ratio": round(ratio, 4),
                       "delayed": c["delayed"], "out_of_order": c["out_of_order"]}
        assert c["received"] > 600 and 0.07 <= ratio <= 0.13, (d, c)      # +-3 sigma at n ~ 900
        assert c["delayed"] == c["forwarded"] and c["out_of_order"] > 0, (d, c)
    # the sim saw each setpoint 2 x 50 ms (+ up to a tick) after the state it answers
    frames = sim_tlog(m.sim_dir / "sim.tlog")
    ages = np.array([f.t_s - f.msg.time_boot_ms / 1000.0 for f in daemon_frames(frames, "SET_ATTITUDE_TARGET")
                     if f.msg.time_boot_ms > 0])
    age_ms = {"median": float(np.median(ages) * 1e3), "p95": float(np.percentile(ages, 95) * 1e3)}
    # about the two injected delays (their sum's median is 100 ms): the emulator really delayed both
    # ways. No upper bound: what a loaded machine adds on top is timing, reported below, not behaviour
    assert age_ms["median"] >= 85.0, age_ms
    # jitter reorders: the daemon refused the late samples instead of going back in time
    assert s["counters"]["vehicle"].get("stale_sample", 0) > 0
    rec = check_records(m.daemon_dir, s, columns=CSV_COLUMNS)
    e = position_errors(rec.rows)
    norm = np.linalg.norm(e[:, 1:], axis=1)
    rms = np.sqrt((e[:, 1:] ** 2).mean(axis=0))
    figures = {"injected": injected, "state_age_at_sim_ms": age_ms, "max_pos_error_m": float(norm.max()),
               "rms_xyz_m": rms.round(4).tolist(), "stale_samples_refused": s["counters"]["vehicle"]["stale_sample"]}
    record_property("loss_delay", json.dumps(figures))
    print("\n10 % loss, 50 +- 20 ms:", json.dumps(figures))
    assert e[-1, 0] >= 8.9 and norm.max() < 0.15 and (rms < 0.05).all(), figures


@pytest.mark.timeout(90)
@pytest.mark.parametrize("after", ["land", "resume"])
def test_outage_autopilot_failsafe_then_land_or_resume(procs, tmp_path, after, record_property):
    """A 2 s outage of both directions (fc-linkem, started by SIGUSR1 2 s into the flight: the start-up
    takes as long as the sim's PX4-like boot). The sim's offboard-loss failsafe (COM_OF_LOSS_T 1 s,
    Hold) engages; the daemon, whose
    own stale-state failsafe ran during the outage, sees HOLD when the link is back and does not
    fight it: ``after_link_loss: land`` asks LAND and the vehicle lands (exit 1), ``resume``
    re-engages through the lifecycle and flies the rest of the mission (exit 0)."""
    m = start_mission(procs, tmp_path, mode="attitude", trajectory_s=12.0 if after == "land" else 10.0,
                      daemon_overrides={"failsafe": {"after_link_loss": after}},
                      linkem_args=["--outage-on-signal", "2"], gcs=False)
    m.wait_flying(30)
    time.sleep(2.0)
    m.linkem.proc.signal(signal.SIGUSR1)
    rc = m.wait_daemon(60)
    st = m.linkem.stop()
    m.stop_sim()
    s = m.daemon_summary()
    log_text = m.daemon_log()
    out = {d: st[d]["dropped_outage"] for d in ("a_to_b", "b_to_a")}
    # 2 s of 100 Hz states, and the daemon's setpoints until its own stale failsafe, cut: how many of
    # those it sent in the outage is its tick rate meanwhile (75-78 idle, 38 beside two busy loops),
    # not the property; that none got through is (the sim's failsafe ~1 s after its last one, below)
    assert out["a_to_b"] >= 150 and out["b_to_a"] > 0, st
    frames = sim_tlog(m.sim_dir / "sim.tlog")
    truth = truth_rows(m.sim_dir / "truth.csv")
    changes = mode_changes(truth)
    t_fs = next(t for t, a, b in changes if (a, b) == ("OFFBOARD", "HOLD"))
    sps = [f.t_s for f in daemon_frames(frames, "SET_ATTITUDE_TARGET")]
    t_last = max(t for t in sps if t < t_fs)
    assert 0.95 <= t_fs - t_last <= 1.1, (t_fs, t_last)          # the sim's COM_OF_LOSS_T
    assert any("Failsafe: offboard lost, action Hold" in x for t, x in statustexts(frames) if abs(t - t_fs) < 0.05)
    # the daemon saw it: the outage (2 s) spans two of the 1 Hz heartbeats, so the heartbeat gap is
    # ~3.0 s, right at link.heartbeat_timeout_s: either its stale-state failsafe or its heartbeat-
    # lost path is the one that meets the HOLD when the link is back
    assert ("autopilot failsafe after link trouble: mode AUTO.LOITER" in log_text
            or "autopilot heartbeat back (mode AUTO.LOITER)" in log_text), log_text[-3000:]
    reqs = [r for r in mode_requests(frames) if r[0] > t_fs]
    after_fs = [r for r in truth if float(r["t_s"]) > t_fs]
    figures = {"dropped_outage": out, "t_failsafe_s": t_fs, "failsafe_after_last_setpoint_s": round(t_fs - t_last, 3),
               "mode_changes": [(round(t, 2), a, b) for t, a, b in changes], "requests_after": reqs}
    if after == "land":
        assert rc == 1 and "after link loss; landed" in s["reason"] and "AUTO.LOITER" in s["reason"], s.get("reason")
        # not fought: no OFFBOARD asked, no setpoint reached the sim after the failsafe, never flown again
        assert [(mn, sb) for _, mn, sb in reqs] and all((mn, sb) in ((4, 6), (4, 3)) for _, mn, sb in reqs), reqs
        assert (4, 6) in [(mn, sb) for _, mn, sb in reqs]
        assert not [t for t in sps if t > t_fs]
        assert not [r for r in after_fs if r["mode"] == "OFFBOARD" or r["control"] in OFFBOARD_KINDS]
        t_land = next(t for t, a, b in changes if b == "LAND" and t > t_fs)
        assert truth[-1]["armed"] == "0" and truth[-1]["landed_state"] == "1"
        figures["t_land_s"] = t_land
    else:
        assert rc == 0 and s["reason"] == "mission flown; landed", s.get("reason")
        offb = [t for t, mn, sb in reqs if (mn, sb) == (6, 0)]
        assert len(offb) == 1, reqs                       # re-engaged once, through the lifecycle:
        t_off = offb[0]
        # setpoints streamed before asking (PX4 wants a stream, > 2 Hz, before OFFBOARD): 55 in the
        # 0.55 s idle; the count is the daemon's tick rate, so the bound is PX4's rule with a margin
        assert sum(1 for t in sps if t_off - 0.55 <= t < t_off) >= 5
        assert [c[1:] for c in changes] == [("HOLD", "OFFBOARD"), ("OFFBOARD", "HOLD"), ("HOLD", "OFFBOARD"),
                                            ("OFFBOARD", "LAND"), ("LAND", "HOLD")], changes
        assert s["flight"]["t_end_s"] >= 9.9                # the trajectory time went on to its end
        figures["t_reengaged_s"] = t_off
    check_records(m.daemon_dir, s, columns=CSV_COLUMNS)
    record_property(f"outage_{after}", json.dumps(figures))
    print(f"\n2 s outage, after_link_loss={after}:", json.dumps(figures))


@pytest.mark.timeout(90)
def test_outage_into_px4s_default_posctl_failsafe_is_made_safe_before_yielding(procs, tmp_path):
    """PX4's default offboard-loss action (COM_OBL_RC_ACT 0) is POSCTL, a mode that needs a pilot (PX4
    SIH without RC descends there and lands: the recorded SIGKILL flight). The same 2 s outage as
    above with ``after_link_loss: hold``, at 2 m: the sim takes POSCTL ~1 s after the last setpoint
    and starts down; the daemon's own stale-state failsafe asks HOLD, re-sent while the link is
    down, and when the link is back HOLD is taken from POSCTL, in the air: the vehicle is left in a
    mode that needs no pilot, and OFFBOARD is never asked again (exit 1). (From the ground: airborne
    in HOLD at the start, a vehicle whose own failsafe mode is POSCTL is a pilot's: never taken over.)"""
    m = start_mission(procs, tmp_path, mode="attitude", trajectory_s=12.0, sim_config=SIM_RIGID,
                      sim_sets=FAST_LAND + ("firmware.offboard.loss_action=0",), trajectory_pos=(0.0, 0.0, 2.0),
                      daemon_overrides={"failsafe": {"after_link_loss": "hold"}},
                      linkem_args=["--outage-on-signal", "2"], gcs=False)
    m.wait_flying(30)
    time.sleep(2.0)
    m.linkem.proc.signal(signal.SIGUSR1)
    rc = m.wait_daemon(60)
    m.linkem.stop()
    m.stop_sim()
    s = m.daemon_summary()
    log_text = m.daemon_log()
    frames = sim_tlog(m.sim_dir / "sim.tlog")
    truth = truth_rows(m.sim_dir / "truth.csv")
    changes = mode_changes(truth)
    t_fs = next(t for t, a, b in changes if (a, b) == ("OFFBOARD", "POSCTL"))
    assert any("Failsafe: offboard lost, action Position" in x for t, x in statustexts(frames) if abs(t - t_fs) < 0.05)
    assert rc == 1 and "vehicle in AUTO.LOITER" in s["reason"], (s.get("reason"), log_text[-3000:])
    reqs = [(mn, sb) for t, mn, sb in mode_requests(frames) if t > t_fs]
    assert reqs and set(reqs) == {(4, 3)}, reqs                     # HOLD (AUTO.LOITER) only, never OFFBOARD
    assert [c[1:] for c in changes if c[0] >= t_fs] == [("OFFBOARD", "POSCTL"), ("POSCTL", "HOLD")], changes
    t_hold = changes[-1][0]
    held = [r for r in truth if float(r["t_s"]) >= t_hold]
    assert held[0]["landed_state"] != "1" and held[-1]["armed"] == "1", held[0]     # held in the air
    assert not [f for f in daemon_frames(frames, "SET_ATTITUDE_TARGET") if f.t_s > t_fs + 3.0]
