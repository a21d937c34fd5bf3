"""A restart in flight does what its operator said (``mission.on_airborne``), on the bundled sim in
real time: the daemon SIGKILLed mid-flight (the sim's offboard-loss failsafe holds the vehicle in
HOLD, armed, in the air), then a second ``fc-companion run`` on the same port:

* ``refuse`` (the px4 and ardupilot profiles): exit 3 with the reason, and nothing commanded — no
  COMMAND_LONG, no parameter written, no setpoint reaches the sim (its own tlog is the witness);
* ``engage`` (the bundled sim's profile): the mode the autopilot's failsafe left it in after the
  last daemon died (its state file says "flying"), so it takes the vehicle and flies the trajectory
  from t = 0;
* ``resume``: the same, the trajectory continued from where the last daemon was;
* a ground station changed the mode in between (to AUTO.RTL): a pilot's choice, never taken over
  whatever ``on_airborne`` says — exit 3, nothing commanded."""
from __future__ import annotations

import json
import signal
import time

import pytest

from fc_testbed.faults import CALM_PAPER, daemon_frames, sim_tlog, start_mission

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(150)]

DURATION_S = 16.0


def _killed_in_flight(procs, tmp_path, name):
    m = start_mission(procs, tmp_path, trajectory_s=DURATION_S, sim_sets=CALM_PAPER, name=name)
    m.wait_flying(30)
    time.sleep(4.0)
    m.daemon.signal(signal.SIGKILL)
    assert m.daemon.wait(5) == -signal.SIGKILL
    t_kill = time.monotonic()
    # the sim's offboard-loss failsafe (COM_OF_LOSS_T 1 s, HOLD): the vehicle held, armed, airborne
    # (heartbeats from before the kill, still queued on the ground station's socket, do not count)
    assert m.gcs is not None
    m.gcs.drain()
    hb = m.gcs.recv_match("HEARTBEAT", 10, cond=lambda h: h.get_srcComponent() == 1
                          and (h.custom_mode >> 16) & 0xFF == 4 and (h.custom_mode >> 24) & 0xFF == 3)
    assert hb is not None and hb.base_mode & 128, "the sim did not hold the vehicle after the daemon died"
    return m, t_kill


def _commands_from(frames, since_s: float):
    """What the daemon sent the sim after ``since_s`` (sim time) that acts on the vehicle: commands,
    parameter writes, setpoints."""
    kinds = ("COMMAND_LONG", "COMMAND_INT", "PARAM_SET", "SET_ATTITUDE_TARGET", "SET_ACTUATOR_CONTROL_TARGET",
             "SET_POSITION_TARGET_LOCAL_NED", "SET_MODE")
    return [f for f in daemon_frames(frames, *kinds) if f.t_s >= since_s]


@pytest.mark.parametrize("policy", ["refuse", "engage", "resume"])
def test_restart_in_flight_follows_on_airborne(procs, tmp_path, policy, record_property):
    m, _t_kill = _killed_in_flight(procs, tmp_path, f"r-{policy}")
    state = json.loads((procs.log_dir / "state" / "fc-companion" / "vehicle-1.json").read_text())
    assert state["status"] == "flying" and state["mode"] == "OFFBOARD", state      # what the dead daemon left
    t_flown = state["flight_time_s"]
    d2, ddir2 = m.restart_daemon(policy, extra=["--set", f"mission.on_airborne={policy}"])
    rc = d2.wait(90)
    m.stop_sim()
    frames = sim_tlog(m.sim_dir / "sim.tlog")
    log2 = d2.stderr_text()
    s2 = json.loads((ddir2 / "summary.json").read_text())
    record_property("restart", json.dumps({"policy": policy, "rc": rc, "reason": s2.get("reason"),
                                           "flown_before_kill_s": t_flown}))
    if policy == "refuse":
        # the messages as text: pytest shows a string whole, a tuple's repr cut short
        assert rc == 3 and "mission.on_airborne is refuse" in s2["reason"], f"exit {rc}\n{log2[-2000:]}"
        # nothing commanded: after the kill, no command, parameter write or setpoint from a daemon
        last_first = max(f.t_s for f in daemon_frames(frames, "SET_ATTITUDE_TARGET"))
        late = _commands_from(frames, last_first + 0.001)
        assert not late, [(f.t_s, f.msg.get_type()) for f in late[:5]]
        return
    assert rc == 0 and s2["reason"] == "mission flown; landed", f"exit {rc}: {s2.get('reason')}\n{log2[-3000:]}"
    assert "the autopilot's own failsafe after the last daemon stopped answering" in log2, log2[-3000:]
    fl = s2["flight"]
    main = [r for r in open(ddir2 / "flight.csv").read().splitlines()[1:] if r.endswith(",main")]
    assert main
    if policy == "engage":
        assert fl["t_end_s"] >= DURATION_S - 0.1, fl                     # the whole trajectory again
    else:
        assert f"the trajectory at t = {t_flown:.1f} s" in log2, log2[-3000:]
        assert 0.5 < t_flown < DURATION_S - 2.0
        # only what was left of it (after the transit back to where it was left)
        prelude = fl["t_end_s"] - (DURATION_S - t_flown)
        assert -0.05 <= prelude < 6.0, (fl["t_end_s"], t_flown)         # a tick of rounding at the end


def test_a_mode_a_ground_station_chose_is_never_taken_over(procs, tmp_path):
    m, _t_kill = _killed_in_flight(procs, tmp_path, "r-gcs")
    ack = m.gcs.set_mode(4, 5)                       # AUTO.RTL, from the ground station
    assert ack is not None and ack.result == 0
    m.gcs.drain()
    hb = m.gcs.recv_match("HEARTBEAT", 5, cond=lambda h: h.get_srcComponent() == 1 and (h.custom_mode >> 24) & 0xFF == 5)
    assert hb is not None
    t_switch = time.monotonic()
    d2, ddir2 = m.restart_daemon("engage", extra=["--set", "mission.on_airborne=engage"])
    rc = d2.wait(60)
    m.stop_sim()
    s2 = json.loads((ddir2 / "summary.json").read_text())
    assert rc == 3 and "a pilot's or a ground station's choice" in s2["reason"], (rc, d2.stderr_text()[-2000:])
    frames = sim_tlog(m.sim_dir / "sim.tlog")
    last_first = max(f.t_s for f in daemon_frames(frames, "SET_ATTITUDE_TARGET"))
    late = _commands_from(frames, last_first + 0.001)
    assert not late, [(f.t_s, f.msg.get_type()) for f in late[:5]]
    assert t_switch > 0
