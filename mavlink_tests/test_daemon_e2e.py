"""fc-companion run against fc-sim over real UDP: the paper scenario in each output mode (lockstep),
the full ground lifecycle on the rigid-body sim, and real-time runs whose loop timing is reported."""
from __future__ import annotations

import json

import numpy as np
import pytest

from fc_common.paths import bundled_config
from fc_testbed.flight import csv_rows, fly, tlog_messages
from fc_testbed.harness import DAEMON_NICE
from fc_testbed.timing import BareLoop

pytestmark = pytest.mark.e2e

STATES = ("x", "y", "z", "phi", "theta", "psi")


@pytest.fixture(scope="module")
def in_process():
    """The same scenario flown in one process (no MAVLink): the independent reference."""
    from fc_companion import inprocess
    from fc_companion.repro import summarize
    sc = inprocess.load_scenario()
    rec = inprocess.fly(sc, "mpfismc_bl")
    out = summarize(sc, rec)
    out["max_abs_pos_error_after_5s"] = np.abs(rec.error[rec.t > 5.0][:, :3]).max(axis=0)
    return out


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
    # Bounds, with the reasoning (lockstep is deterministic: a flight repeats to ~1e-8, so a bound's
    # margin covers the modelling differences named here, not run-to-run noise):
    rows = [r for r in csv_rows(f.daemon_dir / "flight.csv") if r["thrust_n"] != ""]
    err = np.array([[float(r[f"e_{c}"]) for c in ("x", "y", "z")] for r in rows if float(r["t_s"]) > 5.0])
    max_err = np.abs(err).max(axis=0)
    ref_max = in_process["max_abs_pos_error_after_5s"]
    if mode == "torque":
        # the paper's own law over MAVLink on the paper plant, i.e. the in-process flight except the
        # first command one tick (10 ms) after the engage state instead of at t = 0, and float32 fields
        # on the wire: measured within 7.2 % (y, the channel the initial roll excites; x, z, angles
        # ≤ 3 %) -> 10 % per channel; the position error after the transient within 5 % (0.2 %)
        for c in STATES:
            assert ise[c] == pytest.approx(ref[c], rel=0.10), c
        assert max_err == pytest.approx(ref_max, rel=0.05), (max_err, ref_max)
    else:
        # attitude / rates: the autopilot's inner loops (attitude P 25/s → rate PID 100/s) fly the angles
        # the law asks for, with their lag; measured against the in-process ISE: x 0.81-0.99x, z 0.96-1.13x,
        # y 2.0-3.0x (two daemon versions, both modes) -> x, z within 1.25x, y within 3.3x; the position
        # error after the transient up to 2.55x the in-process one (attitude, x) -> 3x per axis
        for c in ("x", "z"):
            assert ise[c] < 1.25 * ref[c], (c, ise[c], ref[c])
        assert ise["y"] < 3.3 * ref["y"], (ise["y"], ref["y"])
        assert (max_err < 3.0 * ref_max).all(), (max_err, ref_max)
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
    f = fly(procs, tmp_path, mode="attitude", lockstep=True, sim_config=bundled_config("sim.yaml"),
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


@pytest.mark.timeout(180)
def test_position_mode_the_autopilots_position_controller_flies_the_mission(procs, tmp_path):
    """``output.mode: position`` (the autopilot's own position controller, the comparison the
    project's figures make): SET_POSITION_TARGET_LOCAL_NED with the reference's position, velocity
    and yaw, flown by fc-sim's PX4-like position controller in OFFBOARD, from the ground to the end."""
    traj = tmp_path / "square.yaml"
    traj.write_text("kind: waypoints\nduration_s: 14.0\nwaypoints:\n  timing: constant_speed\n  speed_m_s: 0.5\n"
                    "  points:\n    - {pos_m: [0.0, 0.0, 1.5], dwell_s: 2.0}\n    - {pos_m: [2.0, 0.0, 1.5]}\n"
                    "    - {pos_m: [2.0, 2.0, 1.5], dwell_s: 2.0}\n")
    f = fly(procs, tmp_path, mode="position", lockstep=True, sim_config=bundled_config("sim.yaml"),
            daemon_extra=["--trajectory", str(traj)], name="position")
    assert f.daemon_rc == 0, f.daemon_proc.stderr_text()[-3000:]
    s = f.daemon
    assert s["reason"] == "mission flown; landed" and s["output_mode"] == "position", s["reason"]
    assert s["counters"]["sent"].get("SET_POSITION_TARGET_LOCAL_NED", 0) > 1000, s["counters"]["sent"]
    refused = {k: v for k, v in f.sim["refusals"].items() if k.startswith("set_position_target") and v}
    assert not refused, refused
    rows = [r for r in csv_rows(f.daemon_dir / "flight.csv") if r["phase"] == "fly"]
    err = np.array([[float(r[f"{c}_m"]) - float(r[f"{c}_ref_m"]) for c in ("x", "y", "z")] for r in rows])
    # PX4-like P position loop on the reference's velocity feed-forward: a lag, bounded
    assert len(rows) > 1300 and np.abs(err).max() < 0.5 and np.sqrt((err ** 2).mean(axis=0)).max() < 0.2, \
        (np.abs(err).max(axis=0), np.sqrt((err ** 2).mean(axis=0)))
    truth = csv_rows(f.sim_dir / "truth.csv")
    assert "position" in {r["control"] for r in truth if r["mode"] == "OFFBOARD"}


HOLDS = 0.99         # a rate "holds" when at least this fraction of its control ticks ran (the bench's rule)
# judged where the machine left a loop of that rate with the daemon's work a tick alone during the
# flight: its deadlines all but met. Where a bare loop (no work) met 0.99-0.999 over the whole run
# (the suite's other workers busy beside it), the daemon, with 0.2-0.8 ms of work a tick, lost up to
# 2 % of its ticks to the scheduler (measured 0.979 beside a bare 0.9994 at the same priority before
# the vehicle priorities, 0.985 beside 0.995 after; on a CI machine with three workers 0.981 beside a
# bare 0.9992 over 15 s, start-up included): not the daemon's rate
MACHINE_HOLDS = 0.999
WORK_US = 400.0      # the reference loop's CPU a tick: the daemon's at 250 Hz (user+system 0.3-0.55 ms)


def _real_time_flight(procs, tmp_path, mode: str, rate_hz: float, seconds: float, name: str,
                      prioritised: bool = False):
    """A hover of ``seconds`` in real time at ``rate_hz``, with a bare timer loop at the same rate
    running beside it for the whole flight (fc_testbed/timing.py): what the machine allowed a
    loop of that rate meanwhile. ``prioritised``: the sim at the autopilot's priority, the daemon
    and the bare loop at the companion's (as each has a computer of its own on a vehicle)."""
    traj = tmp_path / "hover.yaml"
    traj.write_text(f"kind: hover\nduration_s: {seconds}\nhover: {{pos_m: [0.0, 0.5, 0.5]}}\n")
    with BareLoop(rate_hz, nice=DAEMON_NICE if prioritised else None) as bare, \
            BareLoop(rate_hz, nice=DAEMON_NICE if prioritised else None, work_us=WORK_US) as worked:
        f = fly(procs, tmp_path, mode=mode, lockstep=False, timeout_s=seconds + 60, name=name, prioritised=prioritised,
                daemon_extra=["--trajectory", str(traj), "--rate", f"{rate_hz:g}"])
    assert f.daemon_rc == 0, f.daemon_proc.stderr_text()[-3000:]
    assert f.daemon["reason"] == "mission flown; landed"
    fl = f.daemon["flight"]
    assert fl["t_end_s"] >= seconds - 0.1             # the trajectory flown to its end
    # Not asserted in absolute terms (timing is `fc-companion bench`'s): the fraction of control ticks
    # the loop ran, against the bare loop's fraction of deadlines met in the same run. Margin 0.75: the
    # daemon needs 0.3-0.4 ms of CPU per tick where the bare loop needs none, so on a starved machine
    # it can lose more ticks than the bare loop (measured: idle 0.99-1.0 against 0.999; two busy loops
    # on both cores 0.997-1.0 against 0.98-0.99; the loaded run, fixed-rate loop, 0.93); a loop
    # that cannot hold the rate fails.
    ticks_fraction = fl["ticks"] / (fl["t_end_s"] * rate_hz)
    t0, t1 = fl["monotonic_s"]
    figures = {"ticks": fl["ticks"], "ticks_fraction": round(ticks_fraction, 4),
               "bare_loop": {k: v for k, v in bare.result.items() if k != "missed"},
               "bare_fraction": round(bare.fraction, 4),
               # the bare loop and a loop with the daemon's work a tick, over the flight's own span
               "bare_fraction_in_flight": round(bare.fraction_between(t0, t1), 4),
               "worked_fraction_in_flight": round(worked.fraction_between(t0, t1), 4),
               "loop": f.daemon["loop"]}
    print(f"\nreal time {rate_hz:g} Hz, {seconds:g} s:", json.dumps(figures))
    assert ticks_fraction >= 0.75 * bare.fraction, figures
    assert fl["ticks"] <= seconds * rate_hz + 2        # never more ticks than the rate allows
    return f, figures


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_real_time_100hz_20s_lateness_reported(procs, tmp_path, record_property):
    f, figures = _real_time_flight(procs, tmp_path, "torque", 100.0, 20.0, "rt100")
    loop = f.daemon["loop"]
    record_property("loop_timing", json.dumps(loop))
    assert loop["bare_timer_lateness_us"]["count"] >= 90     # the daemon's own bare-timer calibration ran
    # CPU time per tick (the process, all threads, first flight tick to last): present, positive, its
    # parts adding up, and within what the wall time per tick allows the process's threads
    cpu = loop["cpu_per_tick_us"]
    assert cpu["ticks"] == loop["lateness_us"]["count"] - 1 and cpu["total"] > 0, cpu
    assert cpu["total"] == pytest.approx(cpu["user"] + cpu["system"] + cpu["children"])
    assert cpu["total"] <= cpu["wall_per_tick_us"] * cpu["threads"], cpu
    # every control tick is in the CSV, every setpoint sent is in the tlog and reached the sim
    rows = csv_rows(f.daemon_dir / "flight.csv")
    assert len([r for r in rows if r["phase"] in ("fly", "stale")]) == loop["lateness_us"]["count"]
    msgs = tlog_messages(f.daemon_dir / "flight.tlog")
    n_sp = sum(1 for m in msgs if m.get_type() == "SET_ACTUATOR_CONTROL_TARGET" and m.get_srcComponent() == 191)
    assert n_sp == f.daemon["counters"]["sent"]["SET_ACTUATOR_CONTROL_TARGET"] >= f.daemon["flight"]["ticks"]
    refused = {k: v for k, v in f.sim["refusals"].items() if k.startswith("set_actuator_control_target.") and v}
    assert not refused, refused


@pytest.mark.slow
@pytest.mark.timeout(90)
def test_real_time_250hz_holds(procs, tmp_path):
    """"Holds" as the bench means it: at least 0.99 of the expected control ticks — judged where a
    bare timer loop at the same rate and one holding the CPU for the daemon's work a tick, beside the
    flight, each met all but 0.1 % of its deadlines during the flight; on a machine that did not let
    them, the test skips naming their fractions. (Neither is woken as the daemon is, by a datagram of
    the sim, on whichever core the sim runs: a suite run on three workers lost 22 of 1250 ticks to
    wake-ups 4-8 ms late while the worked loop met all its deadlines and the bare one 0.9974 over the
    run.)
    The sim and the daemon at their vehicle priorities: beside the suite's other worker at the same
    priority, the daemon (0.23 ms of CPU a tick) lost 2 % of its ticks to the scheduler, every state
    received, while the bare loop (no work) met 0.999 of its deadlines."""
    f, figures = _real_time_flight(procs, tmp_path, "attitude", 250.0, 5.0, "rt250", prioritised=True)
    rows = csv_rows(f.daemon_dir / "flight.csv")
    assert len([r for r in rows if r["phase"] == "fly" and r["thrust_n"] != ""]) == f.daemon["flight"]["ticks"]
    worked, bare = figures["worked_fraction_in_flight"], figures["bare_fraction_in_flight"]
    if min(worked, bare) < MACHINE_HOLDS:
        pytest.skip(f"250 Hz timer loops beside the flight met {bare:.4f} (bare) and {worked:.4f} (with {WORK_US:g} us "
                    f"of work a tick) of their deadlines during it (< {MACHINE_HOLDS}): this machine cannot show "
                    f"whether the daemon holds 250 Hz")
    assert figures["ticks_fraction"] >= HOLDS, figures
