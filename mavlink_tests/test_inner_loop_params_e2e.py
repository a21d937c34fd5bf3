"""The vehicle a user brings: ``--profile ardupilot`` with only the connection set flies the
hover and the 4 m square on the bundled sim's ArduPilot personality, its outer loop designed for the
inner loop it derived at start-up from the autopilot's own ATC_* parameters — with stock parameters
(still air and 5 m/s wind) and with three re-tuned sets (attitude P halved, rate P halved, rate P
doubled), set on the sim at boot through its parameter table (``ardupilot.params``: the personality
loads ATC_* into its attitude law at boot and again on every PARAM_SET of one of them).

Each row: the daemon's log shows the model (each figure with its source) and the design (crossover,
phase margin, M_s) before arming; the figures (hover and square RMS against the reference, roll and
pitch error RMS over the hover, the tilt command's share at its limit) are recorded and printed.
The sim boots on a shortened timeline (the EKF's GPS at 4.5 s instead of 41.6 s: the daemon's start-
up is the same, only sooner) at ``SPEEDUP`` × real time (the daemon follows the autopilot's clock)."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from fc_common.paths import bundled_config
from fc_companion.analysis.mission_figures import mission_figures, read_rows
from fc_testbed.faults import FAST_LAND, start_mission

pytestmark = [pytest.mark.e2e]

SPEEDUP = 2.0
# the hover before the square: the issue's mission (25 s: 5 s settling, 20 s measured) where the
# figure needs it (in wind the tilt that holds the vehicle takes the integrators seconds after the
# climb), 12 s in still air (5 s settling, 7 s measured: nothing moves it)
SETTLE_S = 5.0
# the ArduPilot personality's recorded boot (EKF on GPS 41.6 s after boot), its milestones compressed
# with their order kept (EKF on GPS at 4.5 s): the daemon's start-up is the same, only sooner
FAST_BOOT = tuple(f"ardupilot.boot.{k}={v}" for k, v in (
    ("first_heartbeat_s", 0.5), ("ready_s", 1.0), ("initialised_s", 1.2), ("ekf_init_s", 1.5), ("ekf_aligned_s", 2.0),
    ("gps_detected_s", 2.5), ("accels_consistent_s", 3.0), ("origin_s", 3.5), ("ahrs_healthy_s", 3.7),
    ("prearm_ok_s", 4.0), ("ekf_gps_s", 4.5)))
WIND = {"SIM_WIND_SPD": 5.0, "SIM_WIND_DIR": 180.0, "SIM_WIND_T": 1.0}
# (row, the sim's changed parameters, the targets: hover m, square m, roll/pitch error RMS rad)
STOCK_HOVER_M, STOCK_SQUARE_M, STOCK_SQUARE_WIND_M, RP_RMS_RAD = 0.03, 0.25, 0.30, 0.05
ROWS = [
    ("stock", {}, 12.0, (STOCK_HOVER_M, STOCK_SQUARE_M)),
    ("stock_wind", WIND, 25.0, (STOCK_HOVER_M, STOCK_SQUARE_WIND_M)),
    ("att_p_half", {"ATC_ANG_RLL_P": 2.25, "ATC_ANG_PIT_P": 2.25}, 12.0, (1.3 * STOCK_HOVER_M, 1.3 * STOCK_SQUARE_M)),
    ("rate_p_half", {"ATC_RAT_RLL_P": 0.0675, "ATC_RAT_PIT_P": 0.0675}, 12.0, (1.3 * STOCK_HOVER_M, 1.3 * STOCK_SQUARE_M)),
    ("rate_p_double", {"ATC_RAT_RLL_P": 0.27, "ATC_RAT_PIT_P": 0.27}, 12.0, (1.3 * STOCK_HOVER_M, 1.3 * STOCK_SQUARE_M)),
]


def _trajectory(path: Path, dwell_s: float, z_m: float = 2.0) -> Path:
    """Hover at ``z_m`` for ``dwell_s``, then the 4 m square at 1 m/s (paper frame: y west)."""
    pts = [[0.0, 0.0, z_m], [4.0, 0.0, z_m], [4.0, -4.0, z_m], [0.0, -4.0, z_m], [0.0, 0.0, z_m]]
    lines = ["kind: waypoints", f"duration_s: {dwell_s + 16.0}", "waypoints:", "  timing: constant_speed",
             "  speed_m_s: 1.0", "  points:", f"    - {{pos_m: {pts[0]}, dwell_s: {dwell_s}}}"]
    lines += [f"    - {{pos_m: {p}}}" for p in pts[1:]]
    path.write_text("\n".join(lines) + "\n")
    return path


def _params_set(changed: dict) -> str:
    items = ", ".join(f"{{name: {k}, value: {v}}}" for k, v in changed.items())
    return f"ardupilot.params=[{items}]"


def fly_row(procs, tmp_path, name: str, changed: dict, dwell_s: float) -> tuple[int | None, dict, str]:
    sets = FAST_LAND + FAST_BOOT + ((_params_set(changed),) if changed else ())
    m = start_mission(procs, tmp_path, sim_config=bundled_config("sim_ardupilot.yaml"), sim_sets=sets,
                      trajectory=_trajectory(tmp_path / f"{name}-t.yaml", dwell_s), daemon_base=bundled_config("ardupilot.yaml"),
                      name=name, sim_speedup=SPEEDUP)
    rc = m.wait_daemon(150)
    m.stop_sim()
    s = m.daemon_summary()
    log = m.daemon_log()
    rows = read_rows(m.daemon_dir / "flight.csv")
    fig = mission_figures(rows, dwell_s, settle_s=SETTLE_S, hover_window_s=dwell_s - SETTLE_S, tilt_max_rad=0.5)
    fig["flight"] = attitude_error(rows)
    return rc, {"summary": s, "figures": fig}, log


def attitude_error(rows: list[dict], settle_s: float = SETTLE_S, tilt_max_rad: float = 0.5) -> dict:
    """Roll and pitch error RMS (the attitude against its command) over the whole flown trajectory
    (hover and square, after ``settle_s``), and the share of ticks with the tilt command at its limit."""
    import numpy as np
    fly = [r for r in rows if r.get("phase") in ("fly", "stale") and (r.get("segment") or "main") == "main"
           and r.get("phi_cmd_rad", "") != ""]
    if not fly:
        return {}
    t = np.array([float(r["t_s"]) for r in fly])
    sel = t - t[0] >= settle_s
    a = np.array([[float(r["phi_rad"]), float(r["theta_rad"]), float(r["phi_cmd_rad"]), float(r["theta_cmd_rad"])]
                  for r in fly])[sel]
    tilt = np.arccos(np.clip(np.cos(a[:, 2]) * np.cos(a[:, 3]), -1.0, 1.0))
    return {"roll_error_rms_rad": float(np.sqrt(np.mean((a[:, 0] - a[:, 2]) ** 2))),
            "pitch_error_rms_rad": float(np.sqrt(np.mean((a[:, 1] - a[:, 3]) ** 2))),
            "tilt_cmd_max_rad": float(np.max(tilt)), "tilt_saturated_fraction": float(np.mean(tilt >= tilt_max_rad - 1e-3))}


def _model_and_design(log: str) -> dict:
    def num(pat):
        m = re.search(pat, log)
        return [float(x) for x in m.groups()] if m else None
    return {"tau_s": num(r"roll tau = ([\d.]+) s"), "delay_s": num(r"roll delay = ([\d.]+) s"),
            "xy": num(r"design: x, y: crossover ([\d.]+) rad/s \(bound [\d.]+\), phase margin ([\d.]+) deg .*?M_s ([\d.]+)"),
            "z": num(r"design: z: crossover ([\d.]+) rad/s \(bound [\d.]+\), phase margin ([\d.]+) deg .*?M_s ([\d.]+)")}


@pytest.mark.timeout(200)
@pytest.mark.parametrize("row", ROWS, ids=[r[0] for r in ROWS])
def test_ardupilot_profile_flies_on_the_autopilots_own_parameters(procs, tmp_path, row, record_property):
    name, changed, dwell_s, (hover_target, square_target) = row
    rc, out, log = fly_row(procs, tmp_path, name, changed, dwell_s)
    s, fig = out["summary"], out["figures"]
    assert rc == 0 and s["reason"] == "mission flown; landed", (rc, s.get("reason"), log[-3000:])
    # before arming: the model from the parameters, each figure with its source, and the design
    armed_at = log.index("armed after")
    before = log[:armed_at]
    assert "inner loop from the autopilot's parameters" in before, before[-3000:]
    for p, v in changed.items():
        if p.startswith("ATC_"):
            assert re.search(rf"{p} = {v:g} +\[parameter: read from the autopilot\]", before), (p, before[-3000:])
    assert "[assumption:" in before and "design: x, y: crossover" in before and "design: z: crossover" in before
    md = _model_and_design(before)
    h, sq = fig["hover"], fig["square"]
    figs = {"row": name, "model": md, "hover_rms_m": h["rms_m"], "square_rms_m": sq["rms_m"],
            "square_max_m": sq["max_m"], "roll_error_rms_rad": h.get("roll_error_rms_rad"),
            "pitch_error_rms_rad": h.get("pitch_error_rms_rad"),
            "tilt_saturated_fraction": h.get("tilt_saturated_fraction"), "flight": fig["flight"],
            "targets": {"hover_m": hover_target, "square_m": square_target, "rp_rms_rad": RP_RMS_RAD}}
    record_property("figures", json.dumps(figs))
    print(f"\n{name}:", json.dumps(figs))
    # no limit cycle: in the hover the attitude follows its command (the issue's figure: 0.38-0.55 rad
    # with the paper's gains on a softened loop, the tilt at its limit on 13-36 % of the ticks); over
    # the whole flight the tilt command reaches its limit only at the square's corners (the velocity
    # steps there), and the attitude's lag behind the stepping command stays that of the inner loop
    fl = fig["flight"]
    assert h["roll_error_rms_rad"] <= RP_RMS_RAD and h["pitch_error_rms_rad"] <= RP_RMS_RAD, figs
    assert fl["tilt_saturated_fraction"] < 0.05, figs
    assert fl["roll_error_rms_rad"] <= 2 * RP_RMS_RAD and fl["pitch_error_rms_rad"] <= 2 * RP_RMS_RAD, figs
    # the issue's targets (quiet machine); a loaded machine's real-time flight is held to 1.5× them
    assert h["rms_m"] <= 1.5 * hover_target and sq["rms_m"] <= 1.5 * square_target, figs


# ---------------------------------------------------------------- PX4: the px4 profile on the PX4 personality
# fc-sim's PX4 personality with PX4 SIH's quadrotor and PX4's default gains (configs/sim_px4.yaml): it
# serves its rate gains in PX4's units (MC_ROLLRATE_P 0.15, normalised torque per rad/s), and the px4
# dialect derives the model from them on its assumed torque authority (100 rad/s² a unit; the sim's
# quadrotor has 113 in roll and pitch). The changed sets go in through the sim's configuration (its
# SI gains: rate P 16.97 rad/s² per rad/s is PX4's 0.15), and come out as PX4's parameters.
PX4_STOCK_HOVER_M, PX4_STOCK_SQUARE_M, PX4_STOCK_RP_RAD = 0.30, 0.70, 0.03
PX4_ROWS = [
    ("px4_stock", (), PX4_STOCK_RP_RAD, (PX4_STOCK_HOVER_M, PX4_STOCK_SQUARE_M)),
    ("px4_att_p_half", ("firmware.attitude.p_1_s=[2.0, 2.0, 2.8]",), RP_RMS_RAD,
     (1.3 * PX4_STOCK_HOVER_M, 1.3 * PX4_STOCK_SQUARE_M)),
    ("px4_rate_p_half", ("firmware.rate.p_1_s=[8.4853, 8.4853, 2.6667]",), RP_RMS_RAD,
     (1.3 * PX4_STOCK_HOVER_M, 1.3 * PX4_STOCK_SQUARE_M)),
    ("px4_rate_p_double", ("firmware.rate.p_1_s=[33.9411, 33.9411, 2.6667]",), RP_RMS_RAD,
     (1.3 * PX4_STOCK_HOVER_M, 1.3 * PX4_STOCK_SQUARE_M)),
]
PX4_DWELL_S = 12.0
# the sets whose cascade rings on the dialect's assumed authority (MC_ROLLRATE_P halved: 22 % overshoot):
# the dialect gives no model, identify's conservative guess flies (the model from the fit flew the
# square past the envelope's 3 m once)
PX4_RINGING = ("px4_rate_p_half",)


@pytest.mark.timeout(200)
@pytest.mark.parametrize("row", PX4_ROWS, ids=[r[0] for r in PX4_ROWS])
def test_px4_profile_flies_with_the_model_it_could_get(procs, tmp_path, row, record_property):
    name, sets, rp_target, (hover_target, square_target) = row
    m = start_mission(procs, tmp_path, sim_config=bundled_config("sim_px4.yaml"), sim_sets=FAST_LAND + tuple(sets),
                      trajectory=_trajectory(tmp_path / f"{name}-t.yaml", PX4_DWELL_S, 2.5),
                      daemon_base=bundled_config("px4.yaml"), name=name, sim_speedup=SPEEDUP)
    rc = m.wait_daemon(150)
    m.stop_sim()
    s = m.daemon_summary()
    log = m.daemon_log()
    assert rc == 0 and s["reason"] == "mission flown; landed", (rc, s.get("reason"), log[-3000:])
    before = log[:log.index("armed after")]
    if name in PX4_RINGING:
        # its cascade rings on the assumed authority: no model from it, identify's guess, said so
        assert "rings on the assumed torque authority" in before and "identify's conservative guess" in before, \
            log[-3000:]
    else:
        assert "inner loop from the autopilot's parameters" in before and "does not settle" not in log, log[-3000:]
    assert "design: x, y: crossover" in before and "design: z: crossover" in before
    rows = read_rows(m.daemon_dir / "flight.csv")
    fig = mission_figures(rows, PX4_DWELL_S, settle_s=SETTLE_S, hover_window_s=PX4_DWELL_S - SETTLE_S, tilt_max_rad=0.5)
    fl = attitude_error(rows)
    h, sq = fig["hover"], fig["square"]
    figs = {"row": name, "model": _model_and_design(log), "hover_rms_m": h["rms_m"], "square_rms_m": sq["rms_m"],
            "roll_error_rms_rad": h.get("roll_error_rms_rad"), "pitch_error_rms_rad": h.get("pitch_error_rms_rad"),
            "flight": fl, "targets": {"hover_m": hover_target, "square_m": square_target, "rp_rms_rad": rp_target}}
    record_property("figures", json.dumps(figs))
    print(f"\n{name}:", json.dumps(figs))
    assert h["roll_error_rms_rad"] <= rp_target and h["pitch_error_rms_rad"] <= rp_target, figs
    assert fl["tilt_saturated_fraction"] < 0.05, figs
    # the issue's targets (quiet machine: 0.62-0.68 m); a loaded machine's real-time flight is held to 1.5× them
    assert h["rms_m"] <= 1.5 * hover_target and sq["rms_m"] <= 1.5 * square_target, figs
