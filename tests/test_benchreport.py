"""fc_companion.bench.report: targets evaluated, ✓/✗ printed, JSON shape."""
import json
import math

import pytest

from fc_companion.bench.report import Figure, figures_json, format_figures, missed


def test_met_per_operator():
    assert Figure("a", "a", 59.9, "us", "<=", 60).met is True
    assert Figure("a", "a", 60.1, "us", "<=", 60).met is False
    assert Figure("b", "b", 100.0, "x", ">=", 100).met is True
    assert Figure("b", "b", 99.0, "x", ">=", 100).met is False
    assert Figure("c", "c", 5.0, "us").met is None                    # reported only
    assert Figure("d", "d", None, "us", "<=", 1).met is None          # not measured is never met
    assert Figure("d", "d", math.nan, "us", "<=", 1).met is None


def test_bad_targets_refused():
    with pytest.raises(ValueError):
        Figure("a", "a", 1.0, "us", "<=", None)
    with pytest.raises(ValueError):
        Figure("a", "a", 1.0, "us", "=<", 1.0)


def test_table_marks_and_json():
    figs = [Figure("mpc.median", "MPC update", 68.2, "us", "<=", 60, note="p99 90 us"),
            Figure("rtf", "scenario", 180.0, "x", ">=", 100),
            Figure("rss", "memory", 67.0, "MB"),
            Figure("hb", "first heartbeat", None, "s", "<=", 1.5)]
    text = format_figures(figs, title="T")
    lines = text.splitlines()
    assert lines[0] == "T"
    assert lines[1].startswith("✗ MPC update") and "68.2 us" in lines[1] and "target <= 60 us" in lines[1]
    assert lines[2].startswith("✓ scenario") and "target >= 100 x" in lines[2]
    assert lines[3].startswith("  memory") and "(reported)" in lines[3]
    assert "not measured" in lines[4] and not lines[4].startswith(("✓", "✗"))
    js = json.loads(json.dumps(figures_json(figs)))
    assert js["mpc.median"] == {"value": 68.2, "unit": "us", "target": "<= 60 us", "met": False, "note": "p99 90 us"}
    assert js["rtf"]["met"] is True and js["rss"]["target"] is None and js["rss"]["met"] is None
    assert js["hb"] == {"value": None, "unit": "s", "target": "<= 1.5 s", "met": None}
    assert [f.key for f in missed(figs)] == ["mpc.median"]


def test_latency_bench_figures_mark_the_2x_target_per_channel_and_keep_failed_runs():
    """bench --latency: the total and the target channels against 2x, the paper plant's angles
    reported without a target, a flight that failed a row with its reason (never a dead bench)."""
    from fc_companion.bench.latency import latency_figures
    ch = ("x", "y", "z", "phi", "theta", "psi")
    direct = {"ise": {c: 1.0 for c in ch}, "max_m": 0.7, "rtt_ms": 2.0}
    late = {"ise": {"x": 1.5, "y": 2.5, "z": 1.0, "phi": 9.0, "theta": 1.0, "psi": 1.0}, "max_m": 1.1, "rtt_ms": 104.0}
    ratio = {c: late["ise"][c] / direct["ise"][c] for c in ch}
    ratio["total"] = 16.0 / 6.0
    res = {"runs": {"torque_paper_plant": [{"direct": direct, "delayed": late, "ratio": ratio},
                                           {"error": "delayed: daemon exit 1, 'envelope'"}]}}
    figs = {f.key: f for f in latency_figures(res)}
    assert figs["torque_paper_plant.0.ise_ratio.total"].met is False
    assert figs["torque_paper_plant.0.ise_ratio.x"].met is True
    assert figs["torque_paper_plant.0.ise_ratio.y"].met is False
    assert figs["torque_paper_plant.0.ise_ratio.phi"].met is None          # reported, no target
    assert figs["torque_paper_plant.1.error"].value is None and "envelope" in figs["torque_paper_plant.1.error"].label
    assert "✗" in format_figures(list(figs.values()))


def test_udp_figures_report_cpu_per_tick_beside_the_wall_figures_and_tolerate_its_absence():
    """bench over UDP: the daemon's CPU time per tick (its summary's cpu_per_tick_us) is a reported
    figure at 100, 250 and 500 Hz and in lockstep, with user/system and the wall processing in its
    note; a result without it (an older daemon) prints "not measured", never a dead bench."""
    from fc_companion.bench.udp import udp_figures
    cpu = {"total": 80.0, "user": 60.0, "system": 20.0, "children": 0.0, "wall_per_tick_us": 10000.0,
           "ticks": 1999, "threads": 3}
    res = {"real_time_100hz": {"cpu_per_tick_us": cpu, "processing_us": {"median": 120.0, "p99": 300.0}},
           "real_time_500hz": {"control_ticks": 2490, "expected_ticks": 2500, "cpu_per_tick_us": dict(cpu, total=70.0)},
           "lockstep_paper_udp": {"cpu_per_tick_us": dict(cpu, total=90.0)}}
    figs = {f.key: f for f in udp_figures(res)}
    f = figs["cpu_per_tick_us"]
    assert f.value == 80.0 and f.unit == "us" and f.target is None
    assert "user 60 + system 20 us" in f.note and "processing median 120 us" in f.note and "3 threads" in f.note
    assert figs["real_time_500hz.cpu_per_tick_us"].value == 70.0
    assert figs["lockstep_paper_udp.cpu_per_tick_us"].value == 90.0
    assert not figs["real_time_250hz.cpu_per_tick_us"].measured
    old = {f.key: f for f in udp_figures({"real_time_100hz": {"processing_us": {"median": 1.0}}})}
    assert not old["cpu_per_tick_us"].measured and "not measured" in format_figures([old["cpu_per_tick_us"]])
    assert json.loads(json.dumps(figures_json(list(figs.values()))))["cpu_per_tick_us"]["value"] == 80.0
