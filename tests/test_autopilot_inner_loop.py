"""The inner loop from the autopilot's own parameters: ArduPilot Copter's model from its
ATC_* parameters (fc_companion/autopilots/ardupilot.py, control/inner_loop/copter.py) checked
against the recorded ArduPilot Copter 4.7 SITL flights with stock and re-tuned gains
(tests/data/ardupilot_copter_reference.json: the first order + delay fitted to each flight's
commands and attitudes) and against the identified profile; the start-up reading them, logging the
model and the design, and refusing to arm below the design's margins (fake autopilot, fake clock)."""
from __future__ import annotations

import json
import logging
from pathlib import Path

import pytest

from fc_common.mav import mavlink2 as M
from fc_common.paths import bundled_config
from fc_common.schema import load_file
from fc_companion.autopilots.ardupilot import INNER_LOOP_DEFAULTS, ArduPilot
from fc_companion.config import CompanionConfig

DATA = Path(__file__).parent / "data" / "ardupilot_copter_reference.json"
# the parameter sets of the records (../shared/autopilot_records/ardupilot_copter/retuned_*/changed.parm)
SETS = {"square_still": {}, "retuned_att_p_half": {"ATC_ANG_RLL_P": 2.25, "ATC_ANG_PIT_P": 2.25},
        "retuned_rate_p_half": {"ATC_RAT_RLL_P": 0.0675, "ATC_RAT_PIT_P": 0.0675},
        "retuned_rate_p_double": {"ATC_RAT_RLL_P": 0.27, "ATC_RAT_PIT_P": 0.27}}


@pytest.fixture(scope="module")
def models():
    return {k: ArduPilot(None).inner_loop_from_params({**INNER_LOOP_DEFAULTS, **v}) for k, v in SETS.items()}


@pytest.fixture(scope="module")
def records():
    return json.loads(DATA.read_text())["inner_loop"]["records"]


def test_model_against_the_recorded_ardupilot_responses(models, records):
    """Per set and axis: τ within 20 % of the record's (τ is ATC_INPUT_TC's shaping, 0.149 s; the
    records' fits trade τ against the delay on the square's gentle commands: 0.127–0.152), the delay
    within 12 ms (the airframe is assumed: 28–47 ms against the
    records' 21–58), the total lag τ + d within 15 %, and the delays ordered as recorded (rate P
    halved > stock > rate P doubled). Rows printed."""
    rows = []
    for name, m in models.items():
        il = m.config
        for i, axis in enumerate(("roll", "pitch")):
            f = records[name]["fit"][axis]["scan_1ms"]
            tau_r, d_r = f["tau_ms"] / 1e3, f["delay_ms"] / 1e3
            rows.append((name, axis, il.tau_s[i], tau_r, il.delay_s[i], d_r))
            assert il.tau_s[i] == pytest.approx(tau_r, rel=0.20), rows[-1]
            assert abs(il.delay_s[i] - d_r) <= 0.012, rows[-1]
            assert il.tau_s[i] + il.delay_s[i] == pytest.approx(tau_r + d_r, rel=0.15), rows[-1]
    for r in rows:
        print(f"{r[0]:22s} {r[1]:5s} model tau {r[2] * 1e3:6.1f} ms delay {r[4] * 1e3:5.1f} ms | record tau "
              f"{r[3] * 1e3:6.1f} ms delay {r[5] * 1e3:5.1f} ms")
    d = {k: m.config.delay_s[0] for k, m in models.items()}
    assert d["retuned_rate_p_half"] > d["square_still"] > d["retuned_rate_p_double"]
    assert d["retuned_att_p_half"] > d["square_still"]                    # the records: 31 vs 34 ms (roll)


def test_model_against_the_identified_profile(models):
    """configs/ardupilot_sitl.yaml's model (identified in flight on ArduPilot SITL with stock gains):
    τ within 10 %, the delay within 10 ms, the tilt limit ANGLE_MAX's."""
    ident = load_file(CompanionConfig, bundled_config("ardupilot_sitl.yaml")).controller.inner_loop
    il = models["square_still"].config
    for i in (0, 1):
        assert il.tau_s[i] == pytest.approx(ident.tau_s[i], rel=0.10)
        assert abs(il.delay_s[i] - ident.delay_s[i]) <= 0.010
    assert il.tilt_max_rad == pytest.approx(ident.tilt_max_rad, abs=1e-3)


def test_every_figure_says_where_it_came_from(models):
    m = ArduPilot(None).inner_loop_from_params({"ATC_INPUT_TC": 0.2, "ANGLE_MAX": 2500.0})
    kinds = {f.name: f.kind for f in m.inputs}
    assert kinds["ATC_INPUT_TC"] == "parameter" and kinds["ATC_RAT_RLL_P"] == "default"
    assert kinds["authority_rp_rad_s2"] == "assumption" and kinds["pipeline_delay_s"] == "assumption"
    assert m.config.tau_s[0] == pytest.approx(0.2, rel=0.02)               # the shaping's time constant
    assert m.config.tilt_max_rad == pytest.approx(0.4363, abs=1e-3)
    lines = m.lines()
    assert any(line.startswith("ATC_INPUT_TC = 0.2 ") and "[parameter" in line for line in lines)
    assert any(line.startswith("roll tau") for line in lines)
    # without the feed-forward the angle P sets τ (no shaping)
    noff = ArduPilot(None).inner_loop_from_params({"ATC_RATE_FF_ENAB": 0.0})
    assert noff.config.tau_s[0] == pytest.approx(1.0 / 4.5, rel=0.25)


def test_design_on_every_set_meets_its_margins(models):
    """The ardupilot profile's design on each set's model: within M_s ≤ 2 and PM ≥ 30°, the crossover
    of x/y and z above the floor."""
    import dataclasses
    from fc_companion.control.inner_loop import apply_design, design_check
    cfg = load_file(CompanionConfig, bundled_config("ardupilot.yaml"))
    for name, m in models.items():
        c = dataclasses.replace(cfg.controller, inner_loop=m.config)
        d = apply_design(c, "attitude", 0.02, extra_delay_s=0.002)
        ok, lines, why = design_check(d, m.config, "attitude", 0.02, 0.002)
        assert ok, (name, why, lines)
        print(name, *lines, sep="\n  ")


# ---------------------------------------------------------------- the start-up (fake autopilot)
def _ardupilot(params):
    from fc_testbed.fake_autopilot import FakeAutopilot
    ap = FakeAutopilot(autopilot=M.MAV_AUTOPILOT_ARDUPILOTMEGA)
    ap.custom_mode = 2
    ap.armed, ap.landed = False, M.MAV_LANDED_STATE_ON_GROUND
    ap.params = {"MOT_THST_HOVER": 0.36, "GUID_OPTIONS": 8.0, "FENCE_ENABLE": 0.0, **params}
    return ap


def _daemon(ap, design=None):
    from test_daemon import fly, make
    over = {"profile": {"autopilot": "ardupilot", "allowed_outputs": ["attitude", "rates"]},
            "output": {"hover_thrust_param": "MOT_THST_HOVER"}, "profile_name": "ardupilot",
            "mission": {"ready_hold_s": 0.0, "param_timeout_s": 1.0},
            "controller": {"inner_loop": {"from_autopilot": True},
                           "design": {"rule": "separation", "predict": True, **(design or {})}}}
    from fc_companion.daemon import Daemon  # noqa: F401 (make builds it)
    d, ap, clock = make(over, autopilot=ap)
    d.controllers.instance = None           # the real controller, designed for the derived model
    d.controllers._model_given.clear()
    return d, ap, clock, fly


def test_startup_reads_the_parameters_logs_the_model_and_the_design(caplog):
    ap = _ardupilot({**INNER_LOOP_DEFAULTS, "ATC_INPUT_TC": 0.2})
    d, ap, clock, fly = _daemon(ap)
    ap.heartbeat()
    with caplog.at_level(logging.INFO):
        fly(d, ap, clock, 3.0, pos=(0, 0, 0))
    read = {m.param_id for m in ap.of_type("PARAM_REQUEST_READ")}
    assert set(INNER_LOOP_DEFAULTS) <= read
    assert d.exit_code is None and d.controllers.model is not None, d.exit_reason
    il = d.controllers.designed.inner_loop
    assert il.tau_s[0] == pytest.approx(0.2, rel=0.02) and il.enabled
    text = caplog.text
    assert "ATC_INPUT_TC = 0.2 " in text and "[parameter: read from the autopilot]" in text
    assert "authority_rp_rad_s2 = 200" in text and "[assumption" in text
    assert "design: x, y: crossover" in text and "phase margin" in text and "M_s" in text
    assert d.controllers.designed.design.applied_for == "attitude"


def test_parameters_not_answered_take_the_defaults_said_so(caplog):
    ap = _ardupilot({"ATC_INPUT_TC": 0.15})
    d, ap, clock, fly = _daemon(ap)
    ap.heartbeat()
    with caplog.at_level(logging.INFO):
        fly(d, ap, clock, 3.0, pos=(0, 0, 0))
    assert d.exit_code is None and d.controllers.model is not None, d.exit_reason
    assert "ATC_RAT_RLL_P = 0.135  [default: not read" in caplog.text


def test_a_design_below_its_margins_refuses_to_arm():
    """A loop too slow for the floor the configuration sets (ATC_INPUT_TC 0.6 s: the x/y crossover
    about 1 rad/s, the floor 2): exit 1 before anything is armed, saying why."""
    ap = _ardupilot({**INNER_LOOP_DEFAULTS, "ATC_INPUT_TC": 0.6})
    d, ap, clock, fly = _daemon(ap, {"min_crossover_rad_s": 2.0})
    ap.heartbeat()
    fly(d, ap, clock, 3.0, pos=(0, 0, 0))
    assert d.exit_code == 1, d.exit_reason
    assert "refusing to arm" in d.exit_reason and "min_crossover_rad_s" in d.exit_reason, d.exit_reason
    assert not ap.commands(M.MAV_CMD_COMPONENT_ARM_DISARM)


def test_an_identify_fragment_overrides_the_parameters():
    ap = _ardupilot({**INNER_LOOP_DEFAULTS})
    from test_daemon import fly, make
    over = {"profile": {"autopilot": "ardupilot", "allowed_outputs": ["attitude", "rates"]},
            "output": {"hover_thrust_param": "MOT_THST_HOVER"}, "profile_name": "ardupilot",
            "mission": {"ready_hold_s": 0.0, "param_timeout_s": 1.0},
            "controller": {"inner_loop": {"from_autopilot": True, "enabled": True, "source": "identify fragment",
                                          "tau_s": [0.2, 0.2, 0.3], "delay_s": [0.05, 0.05, 0.1]},
                           "design": {"rule": "separation", "predict": True}}}
    d, ap, clock = make(over, autopilot=ap)
    d.controllers.instance = None
    assert not d.controllers.needs_model()
    ap.heartbeat()
    fly(d, ap, clock, 2.0, pos=(0, 0, 0))
    assert not any(m.param_id == "ATC_INPUT_TC" for m in ap.of_type("PARAM_REQUEST_READ"))
    assert d.controllers.designed.inner_loop.tau_s[0] == 0.2 and d.controllers.model is None


# ---------------------------------------------------------------- against identify on the same vehicle
def _identify_on_the_ardupilot_law(params: dict) -> dict:
    """``fc-companion identify``'s procedure in-process on the bundled sim's ArduPilot personality's
    attitude law (fc_sim.firmware.copter_attitude on the SITL "+" frame, ``params`` loaded as the
    personality loads them): its doublets on identify's conservatively designed holding controller at
    50 Hz (the ardupilot profile's rate), the records fitted as identify fits them. Returns the fits."""
    from fc_sim import firmware as fw
    from fc_sim.firmware import copter_attitude as ca
    pc = ca.plus_frame_plant_config(ground=False)
    ap = fw.Autopilot(pc, start=fw.StartConfig(airborne=True, armed=True, mode="hold", pos_m=(0.0, 0.0, 2.0)))
    ap.use_attitude_law("ardupilot", params)
    hover = 0.368                                   # ArduPilot's hover thrust on the frame (the records: 0.3665)
    return _identify_in_process(ap, pc, hover, 0.02)


def _identify_in_process(ap, pc, hover: float, period: float) -> dict:
    """identify's doublets at ``period`` on its conservatively designed holding controller, flown on
    the in-process autopilot ``ap`` in OFFBOARD attitude, fitted as identify fits them."""
    import dataclasses

    import numpy as np

    from fc_companion.config import ControllerConfig, ExcitationConfig
    from fc_companion.control.baselines import make_controller
    from fc_companion.control.excitation import axis_windows
    from fc_companion.control.inner_loop import apply_design
    from fc_companion.datatypes import Reference, VehicleState
    from fc_companion.identify import CONSERVATIVE, fit_axes
    from fc_sim import firmware as fw
    exc = ExcitationConfig(amplitude_rad=0.06, step_s=0.8, pause_s=1.5, repeats=2, settle_s=3.0)
    ap.setpoint_attitude((1.0, 0.0, 0.0, 0.0), hover, 7)
    ap.request_mode(1, fw.MAIN_OFFBOARD, 0)         # OFFBOARD (for ArduPilot's law: GUIDED_NOGPS's stand-in)
    m, g = pc.vehicle.mass_kg, pc.vehicle.gravity_m_s2
    ccfg = dataclasses.replace(ControllerConfig(), mass_kg=m, gravity_m_s2=g, inner_loop=CONSERVATIVE,
                               design=dataclasses.replace(ControllerConfig().design, rule="separation"),
                               excitation=exc)
    ctrl = make_controller(apply_design(ccfg, "attitude", period), "excitation", period)
    ref = Reference(0.0, (0.0, 0.0, 2.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    n_sub = int(round(period * pc.rate_hz))
    rec = {k: [] for k in ("t", "t_flight", "phi_cmd_rad", "phi_rad", "theta_cmd_rad", "theta_rad", "psi_cmd_rad",
                           "psi_rad")}
    for i in range(int(exc.duration_s() / period)):
        t = i * period
        o = ap.obs
        st = VehicleState(t, tuple(o[0:3]), tuple(o[3:6]), tuple(o[fw.OB_EULER:fw.OB_EULER + 3]),
                          tuple(o[fw.OB_RATE:fw.OB_RATE + 3]))
        cmd = ctrl.update(t, st, ref)
        for k, v in (("t", t), ("t_flight", t), ("phi_cmd_rad", cmd.attitude_rad[0]), ("phi_rad", st.euler_rad[0]),
                     ("theta_cmd_rad", cmd.attitude_rad[1]), ("theta_rad", st.euler_rad[1]),
                     ("psi_cmd_rad", cmd.attitude_rad[2]), ("psi_rad", st.euler_rad[2])):
            rec[k].append(v)
        ap.setpoint_attitude(cmd.attitude_q, min(max(cmd.thrust_n / (m * g) * hover, 0.0), 1.0), 7)
        ap.advance(n_sub)
    return fit_axes({k: np.asarray(v) for k, v in rec.items()}, axis_windows(exc), grid_s=period)


def _fit_rows(name: str, model, fits) -> list[tuple]:
    """(set, axis, model τ, model delay, fit τ, fit delay, fit r²) for roll and pitch."""
    return [(name, axis, model.tau_s[i], model.delay_s[i], fits[axis].tau_s, fits[axis].delay_s, fits[axis].r2)
            for i, axis in enumerate(("roll", "pitch"))]


def _print_rows(rows: list[tuple], against: str) -> None:
    for r in rows:
        print(f"{r[0]:22s} {r[1]:5s} model tau {r[2] * 1e3:6.1f} delay {r[3] * 1e3:5.1f} ms | {against} tau "
              f"{r[4] * 1e3:6.1f} delay {r[5] * 1e3:5.1f} ms (r2 {r[6]:.4f})")


@pytest.mark.slow
def test_model_against_identify_on_the_sims_ardupilot_personality(models):
    """Each set on the bundled sim's ArduPilot law, identified as ``fc-companion identify`` does: the
    model's delay not more than 5 ms short of identify's nor more than 30 ms long, its total lag
    τ + d not shorter than identify's (the safe side: the assumed airframe is slower than the sim's
    SITL frame) and at most 25 % longer; τ within 25 % (the model's τ is ATC_INPUT_TC's shaping,
    identify's fit trades some of it for delay: measured 123-139 ms against the model's 149, the
    delays 26-49 ms against 28-47, the total lag 7-14 % longer). Rows printed."""
    from fc_sim.firmware.copter_attitude import AP_DEFAULTS
    rows = []
    for name, changed in SETS.items():
        rows += _fit_rows(name, models[name].config, _identify_on_the_ardupilot_law({**AP_DEFAULTS, **changed}))
    _print_rows(rows, "identify")
    for name, axis, tau, delay, tau_i, d_i, r2 in rows:
        assert r2 > 0.98, (name, axis, r2)
        assert tau == pytest.approx(tau_i, rel=0.25), (name, axis, tau, tau_i)
        assert d_i - 0.005 <= delay <= d_i + 0.030, (name, axis, delay, d_i)
        assert tau_i + d_i <= tau + delay <= 1.25 * (tau_i + d_i), (name, axis)


# ---------------------------------------------------------------- PX4
def test_px4_model_against_the_identified_sih_profile():
    """PX4's model from its parameters (the SIH dump's values are PX4's defaults) on the assumed
    authority (100 rad/s² per unit, SIH's quad 113): against configs/px4_sih.yaml's model
    (identified in flight on PX4 SIH) τ within 15 %, the delay within 25 ms (longer: the safe side),
    the tilt limit MPC_TILTMAX_AIR's; each re-tuned set moves it the way the cascade does (attitude P
    halved: slower; rate P halved: a longer delay; doubled: shorter)."""
    from fc_companion.autopilots.px4 import INNER_LOOP_DEFAULTS as PX4_DEFAULTS, Px4
    ident = load_file(CompanionConfig, bundled_config("px4_sih.yaml")).controller.inner_loop
    m = Px4(None).inner_loop_from_params(dict(PX4_DEFAULTS)).config
    for i in (0, 1):
        assert m.tau_s[i] == pytest.approx(ident.tau_s[i], rel=0.15)
        assert 0.0 <= m.delay_s[i] - ident.delay_s[i] <= 0.025
    assert m.tilt_max_rad == pytest.approx(ident.tilt_max_rad, abs=1e-3)
    att = Px4(None).inner_loop_from_params({**PX4_DEFAULTS, "MC_ROLL_P": 2.0, "MC_PITCH_P": 2.0}).config
    dbl = Px4(None).inner_loop_from_params({**PX4_DEFAULTS, "MC_ROLLRATE_P": 0.3, "MC_PITCHRATE_P": 0.3}).config
    assert att.tau_s[0] + att.delay_s[0] > m.tau_s[0] + m.delay_s[0]
    assert m.delay_s[0] > dbl.delay_s[0]
    # rate P halved rings on the assumed authority (22 % overshoot): no first order + delay of it
    with pytest.raises(ValueError, match="rings"):
        Px4(None).inner_loop_from_params({**PX4_DEFAULTS, "MC_ROLLRATE_P": 0.075, "MC_PITCHRATE_P": 0.075})


def test_px4_gains_outside_any_vehicle_give_no_model():
    """Rate gains in other units (SI ones, MC_ROLLRATE_P 16.97 rad/s² per rad/s, not PX4's normalised
    0.15: what the bundled sim's PX4 personality once served): the cascade does not settle on the
    assumed authority, and the dialect says so (the start-up falls back to identify's conservative
    guess)."""
    from fc_companion.autopilots.px4 import Px4
    with pytest.raises(ValueError, match="does not settle"):
        Px4(None).inner_loop_from_params({"MC_ROLLRATE_P": 16.97, "MC_PITCHRATE_P": 16.97, "MC_ROLLRATE_I": 22.6,
                                          "MC_PITCHRATE_I": 22.6, "MC_ROLLRATE_D": 0.34, "MC_PITCHRATE_D": 0.34})


# the PX4 personality's re-tuned sets (its configuration's SI gains: rate P 16.97 rad/s² per rad/s is
# PX4's 0.15 on its quadrotor's authority), as mavlink_tests/test_inner_loop_params_e2e.py flies them
PX4_SIM_SETS = {"stock": {}, "att_p_half": {"attitude": {"p_1_s": (2.0, 2.0, 2.8)}},
                "rate_p_half": {"rate": {"p_1_s": (8.4853, 8.4853, 2.6667)}},
                "rate_p_double": {"rate": {"p_1_s": (33.9411, 33.9411, 2.6667)}}}


def _px4_personality(changed: dict):
    """The bundled sim's PX4 personality (configs/sim_px4.yaml) in-process, airborne, with a set."""
    import dataclasses

    from fc_sim import firmware as fw
    from fc_sim.config import load_config
    sc = load_config(bundled_config("sim_px4.yaml"))
    f = sc.firmware
    for block, values in changed.items():
        f = dataclasses.replace(f, **{block: dataclasses.replace(getattr(f, block), **values)})
    pc = dataclasses.replace(sc.plant, ground=dataclasses.replace(sc.plant.ground, enabled=False))
    ap = fw.Autopilot(pc, fw=f, start=fw.StartConfig(airborne=True, armed=True, mode="hold", pos_m=(0.0, 0.0, 2.0)))
    return ap, pc


@pytest.mark.slow
def test_px4_model_against_identify_on_the_sims_px4_personality():
    """Each set on the bundled sim's PX4 personality: the px4 dialect's model from the parameters the
    sim serves (PX4's units) against identify's fit on the same vehicle at 50 Hz: the total lag τ + d
    within 10 %, τ within 20 %, the delay not more than 5 ms short of identify's nor more than 30 ms
    long (measured: totals within 2 %, the model's τ 3-13 % shorter and its delay 7-19 ms longer —
    the assumed authority, 100 rad/s² a unit against the quadrotor's 113, and 50 ms motor lag trade
    lag for delay). The rate-P-halved loop rings (identify's first order fits it to r² 0.95, the
    dialect's cascade overshoots 22 %): the dialect gives no model of it. Rows printed."""
    from fc_companion.autopilots.px4 import INNER_LOOP_DEFAULTS as PX4_DEFAULTS, Px4
    rows = []
    for name, changed in PX4_SIM_SETS.items():
        ap, pc = _px4_personality(changed)
        served = {k: v for k, v in ap.params.items() if k.startswith(("MC_", "MPC_"))}
        if name == "rate_p_half":                 # rings on the assumed authority: no model (identify's guess)
            with pytest.raises(ValueError, match="rings"):
                Px4(None).inner_loop_from_params({**PX4_DEFAULTS, **served})
            continue
        model = Px4(None).inner_loop_from_params({**PX4_DEFAULTS, **served}).config
        rows += _fit_rows(name, model, _identify_in_process(ap, pc, ap.hover_thrust, 0.02))
    _print_rows(rows, "identify")
    for name, axis, tau, delay, tau_i, d_i, r2 in rows:
        assert r2 > 0.99, (name, axis, r2)
        assert tau + delay == pytest.approx(tau_i + d_i, rel=0.10), (name, axis, tau, delay, tau_i, d_i)
        assert tau == pytest.approx(tau_i, rel=0.20), (name, axis, tau, tau_i)
        assert d_i - 0.005 <= delay <= d_i + 0.030, (name, axis, delay, d_i)


def test_px4_model_against_the_recorded_px4_responses():
    """PX4's model from its parameters (the dump's defaults, each record's changed set) against the
    first order + delay fitted to each recorded PX4 SIH flight (tests/data/px4_sih_reference.json,
    tools/px4_records.py): the total lag τ + d not shorter than the record's and at most 15 % longer
    (measured 3-11 % longer: the assumed authority and motor lag are the safe side); where a first
    order fits the record (r² > 0.99) the delay not shorter than the record's and at most 45 ms longer
    (measured 23-38 ms) and τ within 15 %; the model's delays ordered as recorded (stock > rate P
    doubled). The rate-P-halved loop rings (the record's first order fits it to r² 0.96, trading τ
    for delay: 49-57 / 200-202 ms): the dialect gives no model of it (its cascade overshoots 22 %).
    Rows printed."""
    from fc_companion.autopilots.px4 import INNER_LOOP_DEFAULTS as PX4_DEFAULTS, Px4
    ref = json.loads((DATA.parent / "px4_sih_reference.json").read_text())["inner_loop"]["records"]
    rows, delays = [], {}
    for name, rec in ref.items():
        if name == "rate_p_half":                 # rings on the assumed authority: no model (identify's guess)
            with pytest.raises(ValueError, match="rings"):
                Px4(None).inner_loop_from_params({**PX4_DEFAULTS, **rec["changed_params"]})
            continue
        m = Px4(None).inner_loop_from_params({**PX4_DEFAULTS, **rec["changed_params"]}).config
        delays[name] = m.delay_s[0]
        for i, axis in enumerate(("roll", "pitch")):
            f = rec["fit"][axis]["scan_1ms"]
            rows.append((name, axis, m.tau_s[i], m.delay_s[i], f["tau_ms"] / 1e3, f["delay_ms"] / 1e3, f["r2"]))
    _print_rows(rows, "record")
    for name, axis, tau, delay, tau_r, d_r, r2 in rows:
        assert tau_r + d_r <= tau + delay <= 1.15 * (tau_r + d_r), (name, axis, tau, delay, tau_r, d_r)
        if r2 > 0.99:
            assert d_r <= delay <= d_r + 0.045, (name, axis, delay, d_r)
            assert tau == pytest.approx(tau_r, rel=0.15), (name, axis, tau, tau_r)
    assert delays["stock"] > delays["rate_p_double"]
