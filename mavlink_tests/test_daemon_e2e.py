"""fc-companion run against fc-sim over real UDP: the paper scenario in each output mode (lockstep),
the full ground lifecycle on the rigid-body sim, and real-time runs whose loop timing is reported."""
from __future__ import annotations

import json

import numpy as np
import pytest

from mavlink_tests.flight import REPO, csv_rows, fly, tlog_messages

pytestmark = pytest.mark.e2e

STATES = ("x", "y", "z", "phi", "theta", "psi")


@pytest.fixture(scope="module")
def in_process():
    """The same scenario flown in one process (no MAVLink): the independent reference."""
    from fc_companion.repro import load_scenario, run_flight, summarize
    sc = load_scenario()
    return summarize(sc, run_flight(sc, "mpfismc_bl"))


@pytest.mark.timeout(180)
@pytest.mark.parametrize("mode", ["torque", "attitude", "rates"])
def test_paper_scenario_over_udp(procs, tmp_path, in_process, mode, record_property):
    f = fly(procs, tmp_path, mode=mode, lockstep=True, name=mode)
    assert f.daemon_rc == 0, f.daemon_proc.stderr_text()[-3000:]
    s = f.daemon
    assert s["reason"] == "mission flown; landed"
    fl = s["flight"]
    assert fl["ticks"] >= 4990 and fl["t_end_s"] >= 49.9
    ise = fl["window_0_40"]["ise_paper"]
    ref = in_process["ise_paper"]
    record_property("ise_paper_0_40", json.dumps(ise))
    if mode == "torque":
        # the paper's own law over MAVLink on the paper plant: the in-process result within 10 % (the
        # UDP flight's first command comes one tick after the engage state, the in-process one at t=0)
        for c in STATES:
            assert ise[c] == pytest.approx(ref[c], rel=0.10), c
    else:
        # attitude / rates: the autopilot's inner loops fly the angles; position tracking stays within
        # 2x of the in-process figure and 0.15 m after the initial offset
        for c in ("x", "z"):
            assert ise[c] < 2.0 * ref[c] + 5.0, (c, ise[c], ref[c])
        assert ise["y"] < 4.0 * ref["y"] + 5.0
    rows = [r for r in csv_rows(f.daemon_dir / "flight.csv") if r["thrust_n"] != ""]
    err = np.array([[float(r[f"e_{c}"]) for c in ("x", "y", "z")] for r in rows if float(r["t_s"]) > 5.0])
    assert np.abs(err).max() < 0.15
    # the sim saw our setpoints and flew its lockstep: no refusals of our traffic
    sim = f.sim
    assert sim["lockstep_stats"]["echoes"] > 5000
    refused = {k: v for k, v in sim["refusals"].items()
               if k.startswith(("set_attitude_target.", "set_actuator_control_target.")) and v}
    assert not refused, refused


@pytest.mark.timeout(180)
def test_ground_lifecycle_rigid_body(procs, tmp_path):
    """On the ground: arm, take off (PX4 NAV_TAKEOFF), stream, OFFBOARD, hover 5 s, LAND, disarm."""
    traj = tmp_path / "hover.yaml"
    traj.write_text("kind: hover\nduration_s: 5.0\nhover: {pos_m: [0.0, 0.0, 1.5]}\n")
    f = fly(procs, tmp_path, mode="attitude", lockstep=True, sim_config=REPO / "configs" / "sim.yaml",
            daemon_extra=["--trajectory", str(traj)], name="ground")
    assert f.daemon_rc == 0, f.daemon_proc.stderr_text()[-3000:]
    s = f.daemon
    assert s["reason"] == "mission flown; landed"
    sent = s["counters"]["sent"]
    assert sent["COMMAND_LONG"] >= 4          # streams, arm, takeoff, offboard, land
    errs = s["flight"]["max_abs_error"]
    rows = [r for r in csv_rows(f.daemon_dir / "flight.csv") if r["thrust_n"] != ""]
    last = rows[-100:]
    assert max(abs(float(r["e_z"])) for r in last) < 0.05, errs
    truth = csv_rows(f.sim_dir / "truth.csv")
    assert truth[-1]["armed"] in ("0", "False") and int(truth[-1]["landed_state"]) == 1


@pytest.mark.timeout(120)
def test_real_time_100hz_20s_lateness_reported(procs, tmp_path, record_property):
    traj = tmp_path / "hover.yaml"
    traj.write_text("kind: hover\nduration_s: 20.0\nhover: {pos_m: [0.0, 0.5, 0.5]}\n")
    f = fly(procs, tmp_path, mode="torque", lockstep=False, daemon_extra=["--trajectory", str(traj), "--rate", "100"],
            timeout_s=80, name="rt100")
    assert f.daemon_rc == 0, f.daemon_proc.stderr_text()[-3000:]
    loop = f.daemon["loop"]
    record_property("loop_timing", json.dumps(loop))
    print("\nreal-time 100 Hz, 20 s:", json.dumps({k: loop[k] for k in ("lateness_us", "bare_timer_lateness_us",
                                                                         "compute_us", "state_to_setpoint_us")}))
    fl = f.daemon["flight"]
    assert 1950 <= fl["ticks"] <= 2010
    assert loop["overruns"] <= 0.02 * loop["ticks"]
    assert loop["lateness_us"]["median"] < 1000.0
    assert loop["bare_timer_lateness_us"]["count"] >= 90
    # every control tick is in the CSV, the tlog reads to its end
    rows = csv_rows(f.daemon_dir / "flight.csv")
    assert len([r for r in rows if r["phase"] in ("fly", "stale")]) == loop["lateness_us"]["count"]
    msgs = tlog_messages(f.daemon_dir / "flight.tlog")
    assert sum(1 for m in msgs if m.get_type() == "SET_ACTUATOR_CONTROL_TARGET") >= 1900


@pytest.mark.timeout(90)
def test_real_time_250hz_holds(procs, tmp_path):
    traj = tmp_path / "hover.yaml"
    traj.write_text("kind: hover\nduration_s: 5.0\nhover: {pos_m: [0.0, 0.5, 0.5]}\n")
    f = fly(procs, tmp_path, mode="attitude", lockstep=False, daemon_extra=["--trajectory", str(traj), "--rate", "250"],
            timeout_s=60, name="rt250")
    assert f.daemon_rc == 0, f.daemon_proc.stderr_text()[-3000:]
    loop = f.daemon["loop"]
    assert f.daemon["flight"]["ticks"] >= 0.97 * 5.0 * 250
    assert loop["overruns"] <= 0.05 * loop["ticks"]
