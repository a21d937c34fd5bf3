"""The autopilot's geofence and the daemon's envelope, over UDP against fc-sim's PX4 personality (its
failsafe geofence GF_ACTION / GF_MAX_HOR_DIST about home, PX4's defaults as recorded: Hold, no
limits): the daemon reads the fence at start and hands control back inside it (envelope.fence_margin
of it); told not to use it, the autopilot's own fence takes the vehicle (Hold), and the daemon yields.

Lockstep, the paper plant in attitude mode: from the paper's initial position (0, 0.5, 0.5) m, a
waypoint 3 m north at 0.5 m/s leaves a 2 m fence about home."""
from __future__ import annotations

import pytest

from fc_testbed.faults import CALM_PAPER, sim_tlog, start_mission, statustexts

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(150)]

FENCE_M = 2.0
TRAJECTORY = """kind: waypoints
duration_s: 14.0
waypoints:
  timing: constant_speed
  speed_m_s: 0.5
  points:
    - {pos_m: [0.0, 0.5, 0.5], dwell_s: 2.0}
    - {pos_m: [3.0, 0.5, 0.5], dwell_s: 2.0}
"""
SIM_SETS = CALM_PAPER + (f"firmware.geofence.max_horizontal_m={FENCE_M}",)


def _fly(procs, tmp_path, name, daemon_extra=()):
    traj = tmp_path / f"{name}.yaml"
    traj.write_text(TRAJECTORY)
    m = start_mission(procs, tmp_path, lockstep=True, sim_sets=SIM_SETS, trajectory=traj, name=name,
                      daemon_extra=daemon_extra)
    rc = m.wait_daemon(120)
    m.stop_sim()
    return m, rc, m.daemon_summary(), statustexts(sim_tlog(m.sim_dir / "sim.tlog"))


def test_the_daemon_reads_the_autopilots_fence_and_hands_back_inside_it(procs, tmp_path):
    m, rc, s, texts = _fly(procs, tmp_path, "inside")
    assert rc == 1, m.daemon_log()[-3000:]
    fence = s["envelope"]["autopilot_fence"]
    assert fence == {"horizontal_m": FENCE_M, "vertical_m": None}, s["envelope"]
    assert s["envelope"]["distance_m"] == pytest.approx(0.8 * FENCE_M)          # fence_margin 0.8
    assert "safety envelope" in s["reason"] and "distance from home" in s["reason"], s["reason"]
    # the daemon asked for HOLD before the autopilot's fence was reached: the sim never breached it
    assert not [t for _t, t in texts if "geofence" in t or "Maximum distance" in t], texts


def test_without_the_daemons_margin_the_autopilots_fence_takes_the_vehicle(procs, tmp_path):
    m, rc, s, texts = _fly(procs, tmp_path, "outside", daemon_extra=["--set", "envelope.use_autopilot_fence=false"])
    assert rc == 1, m.daemon_log()[-3000:]
    assert s["envelope"]["distance_m"] == 100.0                                  # its own limit only
    got = [t for _t, t in texts]
    assert f"Maximum distance from home reached ({FENCE_M:.5f})" in got, got
    assert "Failsafe: geofence breached, action Hold" in got, got
    # the daemon saw the autopilot's failsafe take the vehicle out of OFFBOARD and yielded
    assert "the autopilot's own failsafe (system status CRITICAL, mode AUTO.LOITER)" in s["reason"], s["reason"]
    assert s["flight"]["t_end_s"] < 14.0, s["flight"]
