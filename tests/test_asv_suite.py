"""The asv suite of ``make bench-compare`` (benchmarks/bench_figures.py, asv.conf.json): the figures
read out of ``fc-companion bench --json`` of a commit as old as a95adad and of today's, NaN (shown
as missing by asv) where a commit does not report a figure, never zero; every figure lower-is-better;
the configuration installs each commit with this checkout's pins. No bench is run here."""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest

from benchmarks import bench_figures as bf

ROOT = Path(__file__).resolve().parents[1]


def _stats(median, p99=None):
    return {"count": 100, "median": median, "p90": median, "p99": p99 if p99 is not None else median,
            "max": median, "mean": median}


def _inprocess():
    return {"scenario_duration_s": 50.0, "scenario_wall_s": {"best": 0.2, "median": 0.25, "runs": [0.2, 0.25]},
            "scenario_realtime_factor": 250.0, "controller_update_us": _stats(22.5), "mpc_update_us": _stats(44.2),
            "mpc_update_back_to_back_us": _stats(30.0), "fuzzy_us": _stats(0.3), "plant_chunk_us": _stats(4.3)}


def _sim():
    return {"lockstep": {"period_ms": 10, "us_per_period": 90.0, "real_time_factor": 111.0},
            "lockstep_no_logs": {"period_ms": 10, "us_per_period": 80.0}}


def a95adad_result() -> dict:
    """The shape a95adad's ``fc-companion bench --json`` writes (fc_companion/bench.py, bench_udp.py):
    no ``figures``, the 100 Hz flight's ``compute_us`` (its whole tick) and ``state_to_setpoint_us``
    (from the drain), no processing, no state age from the kernel stamp, no CPU time."""
    return {**_inprocess(), "targets": {}, "udp": {
        "lockstep_paper_udp": {"flight_s": 50.0, "flight_wall_s": 0.975, "real_time_factor": 51.3,
                               "state_to_setpoint_us": _stats(200.0), "daemon_rss_peak_mb": 70.0},
        "real_time_100hz": {"ticks": 2000, "overruns": 0, "lateness_us": _stats(1.0, 3.0),
                            "bare_timer_lateness_us": _stats(1.0, 9.0), "compute_us": _stats(300.0),
                            "state_to_setpoint_us": _stats(250.0), "daemon_rss_peak_mb": 72.0},
        "real_time_250hz": {"control_ticks": 1250, "expected_ticks": 1250, "compute_us": _stats(200.0)},
        "real_time_500hz": {"control_ticks": 2494, "expected_ticks": 2500, "compute_us": _stats(200.0)},
        "first_heartbeat_s": 0.5, "sim": _sim()}}


def head_result() -> dict:
    cpu = {"total": 500.0, "user": 400.0, "system": 100.0, "children": 0.0, "wall_per_tick_us": 10000.0,
           "ticks": 1999, "threads": 3}
    res = {**_inprocess(), "figures": {"scenario_realtime_factor": {"value": 250.0}}, "errors": [], "udp": {
        "errors": [],
        "lockstep_paper_udp": {"flight_s": 50.0, "flight_wall_s": 1.3, "real_time_factor": 38.5,
                               "state_age_at_send_us": _stats(300.0), "processing_us": _stats(280.0),
                               "cpu_per_tick_us": dict(cpu, total=450.0), "daemon_rss_peak_mb": 80.0},
        "real_time_100hz": {"ticks": 2000, "overruns": 0, "lateness_us": _stats(50.0, 344.0),
                            "bare_timer_lateness_us": _stats(5.0, 14.0), "state_age_at_send_us": _stats(443.0),
                            "processing_us": _stats(364.0), "cpu_per_tick_us": cpu, "daemon_rss_peak_mb": 75.0},
        "real_time_250hz": {"control_ticks": 1251, "expected_ticks": 1250},
        "real_time_500hz": {"control_ticks": 2415, "expected_ticks": 2500, "cpu_per_tick_us": dict(cpu, total=300.0)},
        "first_heartbeat_s": 0.6, "sim": _sim()}}
    return res


def test_a95adad_figures_map_and_the_ones_it_lacks_are_nan_not_zero():
    f = bf.figures(a95adad_result())
    assert set(f) == set(bf.FIGURES)
    assert f["inprocess_ms_per_s_flown"] == pytest.approx(4.0)             # 0.2 s wall for 50 s = 250x
    assert f["controller_update_us"] == 22.5 and f["mpc_update_us"] == 44.2
    assert f["udp_lockstep_ms_per_s_flown"] == pytest.approx(19.5)         # 51.3x
    assert f["sim_lockstep_us_per_period"] == 90.0
    assert f["lateness_p99_vs_bare_timer"] == pytest.approx(3.0 / 9.0)
    assert f["ticks_500hz_missed_per_1000"] == pytest.approx(2.4)          # 2494 of 2500
    assert f["ticks_250hz_missed_per_1000"] == 0.0
    assert f["daemon_rss_peak_mb"] == 72.0 and f["first_heartbeat_s"] == 0.5
    # other definitions in a95adad (whole tick, stamped at the drain) and figures it did not have
    for name in ("processing_100hz_us", "state_age_100hz_us", "cpu_per_tick_100hz_us", "cpu_per_tick_100hz_user_us",
                 "cpu_per_tick_100hz_system_us", "cpu_per_tick_500hz_us", "cpu_per_tick_lockstep_us"):
        assert math.isnan(f[name]), name


def test_head_figures_include_processing_state_age_and_cpu_per_tick():
    f = bf.figures(head_result())
    assert f["processing_100hz_us"] == 364.0 and f["state_age_100hz_us"] == 443.0
    assert f["lateness_p99_vs_bare_timer"] == pytest.approx(344.0 / 14.0)
    assert (f["cpu_per_tick_100hz_us"], f["cpu_per_tick_100hz_user_us"], f["cpu_per_tick_100hz_system_us"]) == (500, 400, 100)
    assert f["cpu_per_tick_500hz_us"] == 300.0 and f["cpu_per_tick_lockstep_us"] == 450.0
    assert f["ticks_500hz_missed_per_1000"] == pytest.approx(34.0)
    assert f["ticks_250hz_missed_per_1000"] == 0.0                          # one tick more is not "negative missed"
    assert f["daemon_rss_peak_mb"] == 80.0


def test_a_failed_bench_part_gives_nan_everywhere_it_touches():
    f = bf.figures({**_inprocess(), "udp": {"errors": ["lockstep_paper_udp: daemon exit 1"]}})
    assert f["controller_update_us"] == 22.5
    assert all(math.isnan(v) for k, v in f.items() if k not in (
        "inprocess_ms_per_s_flown", "controller_update_us", "mpc_update_us", "mpc_back_to_back_us", "fuzzy_us",
        "plant_chunk_us"))
    assert all(math.isnan(v) for v in bf.figures({}).values())


def test_median_of_runs_skips_the_runs_without_the_figure():
    a, b, c = head_result(), head_result(), a95adad_result()
    b["controller_update_us"] = _stats(30.0)
    c["controller_update_us"] = _stats(26.0)
    m = bf.median_figures([a, b, c])
    assert m["controller_update_us"] == 26.0
    assert m["processing_100hz_us"] == 364.0                                # c has none: median of a, b
    assert math.isnan(bf.median_figures([c])["cpu_per_tick_100hz_us"])


def test_every_figure_is_an_asv_track_benchmark_with_its_unit_reading_the_cache():
    cache = bf.median_figures([head_result()])
    for name, (unit, label, _) in bf.FIGURES.items():
        fn = getattr(bf, f"track_{name}")
        assert fn.__name__ == f"track_{name}" and fn.unit == unit and label
        assert fn(cache) == cache[name]
    assert bf.setup_cache.timeout >= bf.BENCH_TIMEOUT_S


def _conf() -> dict:
    text = (ROOT / "asv.conf.json").read_text()
    return json.loads(re.sub(r"^\s*//.*$", "", text, flags=re.M))


def test_asv_conf_installs_each_commit_with_this_checkouts_pins_and_keeps_its_files_out_of_git():
    c = _conf()
    assert c["environment_type"] == "virtualenv" and c["pythons"] == ["3.11"] and c["benchmark_dir"] == "benchmarks"
    install = " ".join(c["install_command"])
    assert "-c {conf_dir}/constraints.txt" in install and "{build_dir}[test]" in install
    for key in ("env_dir", "results_dir", "html_dir"):
        assert c[key].startswith(".asv/")
    assert ".asv/" in (ROOT / ".gitignore").read_text().splitlines()
    make = (ROOT / "Makefile").read_text()
    assert re.search(r"^bench-compare:", make, re.M) and "asv continuous" in make


def test_setup_cache_keeps_each_run_of_a_session_and_returns_the_median_of_the_commits_runs(monkeypatch, tmp_path):
    """asv keeps a track benchmark's last round only: each round's setup_cache adds its run to the
    session's folder of the commit and returns the median over them (interleaved rounds → medians)."""
    values = iter([30.0, 20.0, 26.0])

    def run_bench(keep, tag):
        res = head_result()
        res["controller_update_us"] = _stats(next(values))
        keep.mkdir(parents=True, exist_ok=True)
        (keep / f"{tag}.json").write_text(json.dumps(res))
        return res

    monkeypatch.setattr(bf, "run_bench", run_bench)
    monkeypatch.setenv("ASV_CONF_DIR", str(tmp_path))
    monkeypatch.setenv("FC_ASV_SESSION", "s1")
    monkeypatch.setenv("ASV_COMMIT", "abcdef0123456789")
    assert bf.setup_cache()["controller_update_us"] == 30.0
    assert bf.setup_cache()["controller_update_us"] == 25.0
    monkeypatch.setenv("ASV_COMMIT", "0123456789abcdef")            # another commit: its own runs
    assert bf.setup_cache()["controller_update_us"] == 26.0
    assert sorted(p.name for p in (tmp_path / ".asv/bench/s1/abcdef01").iterdir()) == ["run1.json", "run2.json"]
