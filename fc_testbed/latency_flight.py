"""The latency-compensation flights, shared by the test (behaviour) and by
``fc-companion bench --latency`` (the figures): fc-sim → fc-linkem (50 ± 20 ms each way) →
fc-companion run, in REAL TIME (lockstep would hide the delay: the sim would wait for the late
setpoints), against the same real-time flight without fc-linkem.

* ``attitude_rigid_body``: configs/sim_px4.yaml (PX4's inner-loop gains on SIH's airframe), the
  daemon with that preset's inner-loop figures and the design rule (``controller.design``:
  separation, predict), a 3 s hover and the SITL profiles' 4 m square at 1 m/s (velocity stepping
  at the corners);
* ``torque_paper_plant``: configs/sim_paper.yaml with the paper's initial roll and gusts, the paper's
  controller as configured (configs/companion.yaml) with ``controller.design.predict`` (the torques
  in flight integrated through the rigid body: control/prediction.py), the first 30 s of the paper
  scenario.

The daemon's TIMESYNC gives the round trip; the predictor is told it, plus the sample's wait, every
tick (daemon ``_link_delay``). Real-time flights on a shared machine: the ratios move with the load
(the target, total and per-channel ISE within 2× of the undelayed flight, is a benchmark figure).

    from fc_testbed.latency_flight import CASES, fly, ratios
    base = fly(group, tmp, CASES["attitude_rigid_body"], "att-direct", delayed=False)
"""
from __future__ import annotations

import logging
import os
from pathlib import Path

from fc_common.paths import bundled_config
from fc_testbed.faults import FAST_LAND, SIM_PAPER, check_records, start_mission
from fc_testbed.harness import ProcessGroup
from fc_testbed.sitl import machine_busy

_log = logging.getLogger(__name__)

SIM_PX4 = bundled_config("sim_px4.yaml")
CHANNELS = ("x", "y", "z", "phi", "theta", "psi")
TARGET_RATIO = 2.0          # the target: total ISE and each channel's within 2x of the undelayed flight

SQUARE = """kind: waypoints
duration_s: 19.0
waypoints:
  timing: constant_speed
  speed_m_s: 1.0
  points:
    - {pos_m: [0.0, 0.0, 1.0], dwell_s: 3.0}
    - {pos_m: [4.0, 0.0, 1.0]}
    - {pos_m: [4.0, -4.0, 1.0]}
    - {pos_m: [0.0, -4.0, 1.0]}
    - {pos_m: [0.0, 0.0, 1.0]}
"""
PAPER = "kind: paper\nduration_s: 30.0\n"

# the bundled sim's PX4 preset as the daemon sees it: SIH's airframe, the inner loop from the preset's
# own parameters (tools/inner_loop_figures.py sim configs/sim_px4.yaml; identify recovers it). The
# model being the preset's own, the design counts 10 % of the predicted delay as the prediction's
# error (the default 0.25 is for a model identified on someone else's autopilot), and the reference a
# horizon ahead is read from the square itself, whose velocity steps at the corners (extrapolated,
# the vehicle turned a horizon late). Three pairs of flights each way (2026-12-24): prediction_error
# 0.25 and extrapolated, total ISE direct 1.55, delayed 2.39-2.74x; 0.25 and the trajectory, direct
# 1.08, 2.21-2.69x; 0.1 and the trajectory, direct 0.89, 1.69-1.81x.
RIGID = {"controller": {
    "mass_kg": 1.0, "inertia_kg_m2": [0.025, 0.025, 0.030], "limits": {"thrust_max_n": 20.0, "tilt_max_rad": 0.5},
    "inner_loop": {"enabled": True, "source": "configs/sim_px4.yaml parameters (linear cascade fit)",
                   "tau_s": [0.1546, 0.1546, 0.2152], "delay_s": [0.0951, 0.0951, 0.3017],
                   "rate_tau_s": [0.0589, 0.0589, 0.375], "thrust_tau_s": 0.05, "tilt_max_rad": 0.785},
    "design": {"rule": "separation", "predict": True, "prediction_error": 0.1, "reference_ahead": "trajectory"}}}
# the paper's controller as configured; flown on the predicted state, the layers widened for the
# link's stated jitter and 10 % of its delay (control/inner_loop.py design_torque_layers): the same
# configuration in both flights. (torque_prediction_error 0, the default: 3 of 4 flights bounded beside
# one busy loop, and it left its envelope in 2 of ~4 suite runs; 0.1: 4 of 4)
TORQUE = {"controller": {"design": {"rule": "separation", "predict": True, "link_jitter_s": 0.08, "torque_prediction_error": 0.1}}}

# ``bound_max_m``: the sanity bound the test asserts on the delayed flight's largest position error
# (the flight stayed bounded: without prediction both flights tip past 1 rad within 1-2 s and the
# envelope hands back, so the mission is not flown); the undelayed flights reach 0.7-0.9 m.
CASES = {
    "attitude_rigid_body": dict(mode="attitude", sim_config=SIM_PX4, sim_sets=FAST_LAND, traj=SQUARE,
                                overrides=RIGID, timeout=90, bound_max_m=2.0),
    "torque_paper_plant": dict(mode="torque", sim_config=SIM_PAPER, sim_sets=FAST_LAND, traj=PAPER,
                               overrides=TORQUE, timeout=120, bound_max_m=5.0),
}


class FlightFailed(RuntimeError):
    pass


# niceness in these real-time flights: the vehicle (the sim), the link (fc-linkem) and the companion
# (the daemon) each would have hardware of their own: -5 beside the rest of the suite. (Beside two busy
# loops the torque flight still left its envelope in 2 of 4 flights, at -5 as at -10 for the sim and
# the link: docs/limits.md.)
FLIGHT_NICE = {"sim": -5, "linkem": -5, "daemon": -5}


# CPU pressure (60 s, 10 s) from which the latency flights run at half real time: lower than the SITL
# flights' (45 %, 75 %), the torque flight at real time being the suite's most timing-sensitive one.
# Idle suite runs read 14-23 % at these tests, busy ones 40-82 %: in busy run c2 the torque flight
# found the pressure under 45 % / 75 % (the attitude flight just before it: 47 % / 66 %), flew at
# real time beside the busy loops and tipped past 1 rad.
LATENCY_BUSY_PRESSURE = (0.30, 0.50)
# the factor then: a quarter. At half real time the torque flight still tipped past 1 rad in a busy
# suite run (2026-12-17, after the gap rule's fix; 4 of 4 within 0.87 m beside two busy loops alone);
# at a quarter, 2 of 2 within 1.44 m at 82 % CPU pressure
BUSY_TIME_FACTOR = 0.25


def load_time_factor() -> tuple[float, str]:
    """The real-time factor the test's flights run at, and why: 1 (real time) on a machine with cores to
    spare, BUSY_TIME_FACTOR when the CPU is contended (fc_testbed/sitl/load.py machine_busy, at
    LATENCY_BUSY_PRESSURE). Beside two busy loops the scheduler's latency — tens of ms at a time, which
    no niceness removed — is a stall of the torque law on the vehicle's clock, and the flight left its
    envelope in about half the runs; slowed down, the same stall is that much shorter on the vehicle's
    clock, and the link's delay is scaled in wall time (``delay_args``) so that on the vehicle's clock —
    where the daemon runs (loop.clock autopilot) — the flight is the same one, and so is the wait for it
    (``fly``). ``FC_LATENCY_TIME_FACTOR`` forces a value."""
    forced = os.environ.get("FC_LATENCY_TIME_FACTOR")
    if forced:
        return float(forced), "FC_LATENCY_TIME_FACTOR"
    busy, why = machine_busy(*LATENCY_BUSY_PRESSURE)
    return (BUSY_TIME_FACTOR, f"{why}: busy, {BUSY_TIME_FACTOR:g}x real time") if busy else (1.0, why)


def delay_args(time_factor: float) -> list[str]:
    """fc-linkem's delay (wall time) for 50 ± 20 ms each way on the vehicle's clock."""
    return ["--delay-ms", f"{50.0 / time_factor:g}", "--jitter-ms", f"{20.0 / time_factor:g}"]


def fly(group: ProcessGroup, tmp_path: Path, case: dict, name: str, delayed: bool, time_factor: float = 1.0,
        record_columns: tuple[str, ...] | None = None) -> dict:
    """One real-time flight (through fc-linkem when ``delayed``) at ``time_factor`` × real time (the
    sim's --speedup; the link's delay scaled to stay 50 ± 20 ms of the sim's clock); its ISE per
    channel, errors, TIMESYNC's round trip (on the sim's clock: the wall figure × time_factor). Raises FlightFailed (with the daemon's last log lines)
    when the mission was not flown and landed."""
    tmp_path = Path(tmp_path)
    traj = tmp_path / f"{name}-traj.yaml"
    traj.write_text(case["traj"])
    m = start_mission(group, tmp_path, mode=case["mode"], sim_config=case["sim_config"], sim_sets=case["sim_sets"],
                      trajectory=traj, daemon_overrides=case["overrides"],
                      linkem_args=delay_args(time_factor) if delayed else None,
                      gcs=False, name=name, nice=FLIGHT_NICE, sim_speedup=None if time_factor == 1.0 else time_factor)
    rc = m.wait_daemon(case["timeout"] / time_factor)      # the case's wait is on the vehicle's clock
    st = m.linkem.stop() if m.linkem is not None else None
    m.stop_sim()
    s = m.daemon_summary()
    if rc != 0 or s.get("reason") != "mission flown; landed":
        raise FlightFailed(f"{name}: daemon exit {rc}, {s.get('reason')!r}\n{m.daemon_log()[-3000:]}")
    check_records(m.daemon_dir, s, columns=record_columns)
    ise = s["flight"]["whole_run"]["ise"]
    out = {"ise": {c: ise[c] for c in CHANNELS}, "total": sum(ise[c] for c in CHANNELS),
           "rms_m": s["flight"].get("position_error_rms_m"), "max_m": s["flight"].get("position_error_max_m"),
           "rtt_ms": None if s["loop"].get("link_rtt_ms") is None else s["loop"]["link_rtt_ms"] * time_factor,
           "time_factor": time_factor}
    if st is not None:
        out["delayed"] = {d: st[d]["delayed"] for d in ("a_to_b", "b_to_a")}
        out["forwarded"] = {d: st[d]["forwarded"] for d in ("a_to_b", "b_to_a")}
    return out


def ratios(base: dict, late: dict) -> dict:
    r = {c: late["ise"][c] / base["ise"][c] if base["ise"][c] > 0 else float("inf") for c in CHANNELS}
    r["total"] = late["total"] / base["total"]
    return r
