"""``fc-companion bench``'s figures as asv ``track_*`` benchmarks, taken in each commit's own environment.

asv builds a virtualenv (Python 3.11, the pins of this checkout's ``constraints.txt``), installs the
commit into it and imports this suite there. :func:`setup_cache` runs *that commit's*
``python -m fc_companion.cli bench --json`` in a subprocess (once per commit and round; each figure
the median of the session's runs of the commit, :func:`setup_cache`; ``FC_ASV_BENCH_ARGS`` appended
to its arguments, e.g. ``--no-udp --repeats 1`` for a quick check of the set-up) and the ``track_*``
functions read figures
out of its JSON: nothing here imports the project, whose modules move between commits, only the
bench's JSON is read, through :data:`FIGURES`.

The JSON's keys: every commit since a95adad (the first complete version) prints the in-process
figures at the top level and the UDP figures under ``udp`` with the same raw keys (``figures``, the
✓/✗ dict, came later and is not used). Where a commit does not report a figure as defined here
the value is NaN, which asv shows as missing ("n/a"), never as zero:

* ``processing_100hz_us`` (tick start → setpoint sent) and ``state_age_100hz_us`` (the state's
  kernel receive stamp → setpoint sent) exist since 759280f; a95adad's ``compute_us`` timed its
  whole tick and its ``state_to_setpoint_us`` started at the drain, not at the kernel's stamp:
  other figures, not mapped;
* ``cpu_per_tick_*`` exist since the daemon's summary reports ``cpu_per_tick_us``.

asv marks a figure that went *up* as worse, so every figure here is "lower is better": the
real-time factors are tracked as their inverse (wall time per second flown, per period) and the
ticks held at 500 Hz as ticks missed per 1000 expected.
"""
from __future__ import annotations

import json
import math
import os
import shlex
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

BENCH_TIMEOUT_S = 3600          # one `fc-companion bench` (about 5 minutes on an idle 2-core machine)


def _get(d, path: str):
    for k in path.split("."):
        if not isinstance(d, dict):
            return None
        d = d.get(k)
    return d


def _num(x) -> float:
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else math.nan


def _ratio(a, b, scale: float = 1.0) -> float:
    a, b = _num(a), _num(b)
    return scale * a / b if b and math.isfinite(a) and math.isfinite(b) else math.nan


def _missed_per_1000(part) -> float:
    got, want = _num(_get(part, "control_ticks")), _num(_get(part, "expected_ticks"))
    return 1000.0 * max(0.0, want - got) / want if want and math.isfinite(got) else math.nan


def _period_us(sim_part) -> float:
    """Wall µs per 10 ms period of the sim alone in lockstep (its bench's period, normalised)."""
    return _ratio(_get(sim_part, "us_per_period"), _get(sim_part, "period_ms"), 10.0)


def _rss(res) -> float:
    vals = [_num(_get(res, f"udp.{k}.daemon_rss_peak_mb")) for k in ("lockstep_paper_udp", "real_time_100hz")]
    vals = [v for v in vals if math.isfinite(v)]
    return max(vals) if vals else math.nan


# name: (unit, what it is, from the bench's JSON)
FIGURES = {
    "inprocess_ms_per_s_flown": ("ms/s", "the paper scenario in-process, wall ms per second flown (1000 / real-time "
                                 "factor), best of the bench's runs",
                                 lambda r: _ratio(_get(r, "scenario_wall_s.best"), _get(r, "scenario_duration_s"), 1e3)),
    "controller_update_us": ("us", "controller update without an MPC solve, median",
                             lambda r: _num(_get(r, "controller_update_us.median"))),
    "mpc_update_us": ("us", "6-channel MPC update in the flight, median", lambda r: _num(_get(r, "mpc_update_us.median"))),
    "mpc_back_to_back_us": ("us", "the same MPC updates back to back, median",
                            lambda r: _num(_get(r, "mpc_update_back_to_back_us.median"))),
    "fuzzy_us": ("us", "fuzzy slope lookup, median", lambda r: _num(_get(r, "fuzzy_us.median"))),
    "plant_chunk_us": ("us", "plant chunk (10 RK4 steps), median", lambda r: _num(_get(r, "plant_chunk_us.median"))),
    "udp_lockstep_ms_per_s_flown": ("ms/s", "the 50 s paper scenario over UDP in lockstep, wall ms per second flown",
                                    lambda r: _ratio(_get(r, "udp.lockstep_paper_udp.flight_wall_s"),
                                                     _get(r, "udp.lockstep_paper_udp.flight_s"), 1e3)),
    "sim_lockstep_us_per_period": ("us", "the sim alone in lockstep vs a minimal responder, wall us per 10 ms period",
                                   lambda r: _period_us(_get(r, "udp.sim.lockstep"))),
    "sim_lockstep_no_logs_us_per_period": ("us", "the same without truth CSV and tlog",
                                           lambda r: _period_us(_get(r, "udp.sim.lockstep_no_logs"))),
    "lateness_p99_vs_bare_timer": ("x", "tick lateness p99 / the bare timer loop's p99, same run, 100 Hz",
                                   lambda r: _ratio(_get(r, "udp.real_time_100hz.lateness_us.p99"),
                                                    _get(r, "udp.real_time_100hz.bare_timer_lateness_us.p99"))),
    "ticks_500hz_missed_per_1000": ("1/1000", "500 Hz real time, 5 s: control ticks missed per 1000 expected",
                                    lambda r: _missed_per_1000(_get(r, "udp.real_time_500hz"))),
    "ticks_250hz_missed_per_1000": ("1/1000", "250 Hz real time, 5 s: control ticks missed per 1000 expected",
                                    lambda r: _missed_per_1000(_get(r, "udp.real_time_250hz"))),
    "processing_100hz_us": ("us", "a tick's processing (tick start to setpoint sent), 100 Hz, median",
                            lambda r: _num(_get(r, "udp.real_time_100hz.processing_us.median"))),
    "state_age_100hz_us": ("us", "state age when its setpoint left (kernel receive stamp to sent), 100 Hz, median",
                           lambda r: _num(_get(r, "udp.real_time_100hz.state_age_at_send_us.median"))),
    "cpu_per_tick_100hz_us": ("us", "CPU time per tick, the daemon process (all threads), 100 Hz",
                              lambda r: _num(_get(r, "udp.real_time_100hz.cpu_per_tick_us.total"))),
    "cpu_per_tick_100hz_user_us": ("us", "  of which user", lambda r: _num(_get(r, "udp.real_time_100hz.cpu_per_tick_us.user"))),
    "cpu_per_tick_100hz_system_us": ("us", "  of which system",
                                     lambda r: _num(_get(r, "udp.real_time_100hz.cpu_per_tick_us.system"))),
    "cpu_per_tick_500hz_us": ("us", "CPU time per tick, 500 Hz", lambda r: _num(_get(r, "udp.real_time_500hz.cpu_per_tick_us.total"))),
    "cpu_per_tick_lockstep_us": ("us", "CPU time per tick, the paper scenario in lockstep",
                                 lambda r: _num(_get(r, "udp.lockstep_paper_udp.cpu_per_tick_us.total"))),
    "daemon_rss_peak_mb": ("MB", "daemon resident memory, peak", _rss),
    "first_heartbeat_s": ("s", "first heartbeat after start", lambda r: _num(_get(r, "udp.first_heartbeat_s"))),
}


def figures(res: dict) -> dict[str, float]:
    """Every figure of :data:`FIGURES` out of one ``fc-companion bench --json`` result (NaN where absent)."""
    out = {}
    for name, (_unit, _label, get) in FIGURES.items():
        try:
            out[name] = get(res)
        except (TypeError, ValueError, ZeroDivisionError):
            out[name] = math.nan
    return out


def median_figures(runs: list[dict]) -> dict[str, float]:
    """Each figure the median of the runs that have it (NaN when none has), to 4 significant digits
    (asv prints what it is given; the machine's noise is percents)."""
    per = [figures(r) for r in runs]
    out = {}
    for name in FIGURES:
        vals = [p[name] for p in per if math.isfinite(p[name])]
        out[name] = float(f"{statistics.median(vals):.4g}") if vals else math.nan
    return out


def _bench_env() -> dict:
    """The commit's own environment: its Python first on PATH, nothing of the caller's checkout
    (PYTHONPATH) or numba cache folder leaking in."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR", "PYTHONHOME")}
    env["PATH"] = os.path.dirname(sys.executable) + os.pathsep + env.get("PATH", "")
    env["MAVLINK20"] = "1"
    return env


def run_bench(keep_dir: Path | None = None, tag: str = "bench") -> dict:
    """One ``fc-companion bench --json`` of the installed commit, in a subprocess; its JSON (also
    when it exited 1: what it could measure is there, the rest is NaN). A run that wrote no JSON
    at all (a crash) is tried once more; then it raises with the bench's last lines."""
    last = ""
    for attempt in range(2):
        with tempfile.TemporaryDirectory(prefix="fc-asv-") as tmp:
            out = Path(tmp) / "bench.json"
            cmd = [sys.executable, "-m", "fc_companion.cli", "--log-level", "warning", "bench", "--json", str(out),
                   *shlex.split(os.environ.get("FC_ASV_BENCH_ARGS", ""))]
            p = subprocess.run(cmd, cwd=tmp, env=_bench_env(), capture_output=True, text=True, timeout=BENCH_TIMEOUT_S)
            if keep_dir is not None:
                keep_dir.mkdir(parents=True, exist_ok=True)
                (keep_dir / f"{tag}-{attempt}.log").write_text(
                    f"$ {' '.join(cmd)}\nexit {p.returncode}\n--- stdout\n{p.stdout}\n--- stderr\n{p.stderr}")
                if out.exists():
                    shutil.copy(out, keep_dir / f"{tag}.json")
            if out.exists():
                return json.loads(out.read_text())
            last = "\n".join((p.stdout + p.stderr).strip().splitlines()[-15:])
    raise RuntimeError(f"fc-companion bench wrote no JSON (twice); last lines:\n{last}")


def setup_cache():
    """The commit's bench: its figures, the median over this session's runs of the commit.

    asv runs ``setup_cache`` once per commit and round, and keeps a track benchmark's value of the
    last round only: so each run's JSON is kept in ``.asv/bench/<FC_ASV_SESSION>/<commit>/`` and the
    figures returned are the median over every run of the commit kept there. ``make bench-compare
    RUNS=3`` (``asv continuous -a rounds=3 --interleave-rounds``) thus gives the median of 3 bench
    runs per commit, interleaved A B B A A B. Without a session (a bare ``asv run``) each call
    stands alone, ``FC_ASV_RUNS`` runs (default 1) in a row."""
    commit = os.environ.get("ASV_COMMIT", "unknown")[:8]
    conf = Path(os.environ.get("ASV_CONF_DIR") or Path(__file__).resolve().parents[1])
    session = os.environ.get("FC_ASV_SESSION")
    if session:
        keep = conf / ".asv" / "bench" / session / commit
        n = len(list(keep.glob("run*.json"))) if keep.is_dir() else 0
        run_bench(keep, f"run{n + 1}")
        return median_figures([json.loads(p.read_text()) for p in sorted(keep.glob("run*.json"))])
    keep = conf / ".asv" / "bench" / "unsessioned" / commit
    runs = max(1, int(os.environ.get("FC_ASV_RUNS", "1")))
    return median_figures([run_bench(keep, f"run{i + 1}") for i in range(runs)])


setup_cache.timeout = BENCH_TIMEOUT_S * 2   # a crashed bench is run once more


def _track(name: str):
    def track(cache):
        return cache[name]
    track.__name__ = track.__qualname__ = f"track_{name}"
    track.unit = FIGURES[name][0]
    track.pretty_name = f"{name}: {FIGURES[name][1]}"
    track.__doc__ = FIGURES[name][1]
    return track


for _name in FIGURES:
    globals()[f"track_{_name}"] = _track(_name)
del _name
