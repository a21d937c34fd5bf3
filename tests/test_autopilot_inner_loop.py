"""The inner loop from the autopilot's own parameters (issue 20): ArduPilot Copter's model from its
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
    halved > stock > rate P doubled). Rows printed: the closing note quotes them."""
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
