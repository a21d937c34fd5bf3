"""The daemon's figures over real UDP (``fc-companion bench``; a benchmark, not a test).

Real processes only (``fc-sim`` and ``fc-companion run`` started as subprocesses, nothing imported
from ``fc_sim``):

* the 50 s paper scenario in lockstep over UDP (torque mode): flight wall time and real-time factor;
* a real-time run at 100 Hz: tick lateness beside a bare timer loop measured in the same run,
  state received → setpoint sent; short runs at 250 and 500 Hz (ticks, overruns);
* the daemon's peak resident memory during a flight;
* time from process start to the daemon's first HEARTBEAT on the wire;
* the bundled sim's own figures (``python -m fc_sim.bench``: lockstep throughput against a minimal
  responder, real-time telemetry jitter beside a bare timer).

The sim's kernels are compiled or loaded first (``python -m fc_sim.warmup``), so no flight measures a
compilation. A part that cannot be measured (a flight that fails, the sim bench exiting non-zero)
is an error in ``res["errors"]`` naming the part and why; its figures print "not measured".
"""
from __future__ import annotations

import json
import logging
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .report import Figure
from fc_common.net import free_udp_port
from fc_testbed.harness import WarmupError, last_error_line, warm_sim_kernels

from ..demo import fly_mode

log = logging.getLogger(__name__)


def first_heartbeat_s(timeout_s: float = 20.0) -> float:
    """Seconds from starting ``fc-companion run`` to its first HEARTBEAT arriving, with an autopilot
    (a raw socket sending PX4 heartbeats every 50 ms) already talking to its port."""
    os.environ.setdefault("MAVLINK20", "1")
    from fc_common.mav import DatagramParser, mavlink2 as M, new_mav
    port = free_udp_port()
    ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ap.bind(("127.0.0.1", 0))
    ap.settimeout(0.05)
    mav = new_mav(1, 1)
    parser = DatagramParser(new_mav(1, 1))
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "fc_companion.cli", "--log-level", "warning", "run", "--connect",
               f"udpin:127.0.0.1:{port}", "--mode", "attitude", "--log-dir", tmp]
        t0 = time.monotonic()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp,
                                env=dict(os.environ, MAVLINK20="1"))
        try:
            while time.monotonic() - t0 < timeout_s:
                ap.sendto(mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4,
                                               M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3 << 24 | 4 << 16,
                                               M.MAV_STATE_STANDBY).pack(mav), ("127.0.0.1", port))
                try:
                    data, _ = ap.recvfrom(4096)
                except socket.timeout:
                    continue
                for m in parser.parse(data):
                    if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191:
                        return time.monotonic() - t0
            return float("nan")
        finally:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
            ap.close()


def _hover(tmp: Path, seconds: float) -> str:
    p = tmp / f"hover_{seconds:g}.yaml"
    p.write_text(f"kind: hover\nduration_s: {seconds}\nhover: {{pos_m: [0.0, 0.5, 0.5]}}\n")
    return str(p)


def _loop_latency(lp: dict) -> tuple[dict | None, dict | None]:
    """(state age at send, processing) from the daemon's loop summary; older daemons reported one
    figure, state received → setpoint sent, and the compute time."""
    age = lp.get("state_age_at_send_us") or lp.get("state_to_setpoint_us")
    proc = lp.get("processing_us") or lp.get("compute_us")
    return age, proc


def run_udp_bench(out: Path | None = None, sim_bench: bool = True) -> dict:
    tmp = Path(out or tempfile.mkdtemp(prefix="fc-bench-"))
    tmp.mkdir(parents=True, exist_ok=True)
    res: dict = {"errors": []}
    err = res["errors"]
    try:
        res["sim_warmup_s"] = warm_sim_kernels()
    except WarmupError as exc:
        err.append(str(exc))
        return res

    def flight(key: str, *a, **kw) -> dict | None:
        f = fly_mode(*a, **kw)
        if f.get("failure"):
            err.append(f"{key}: {f['failure']}")
            return None
        return f

    log.info("lockstep: the 50 s paper scenario over UDP (torque mode)")
    f = flight("lockstep_paper_udp", "torque", tmp, True, 180.0, name="lockstep_paper", plots=False)
    if f:
        fl = f.get("flight", {})
        age, proc = _loop_latency(f.get("loop", {}))
        res["lockstep_paper_udp"] = {
            "daemon_exit": f.get("daemon_exit"), "flight_s": fl.get("t_end_s"), "flight_wall_s": fl.get("wall_s"),
            "real_time_factor": (fl["t_end_s"] / fl["wall_s"]) if fl.get("wall_s") else None,
            "process_wall_s": f.get("wall_s"), "sim_lockstep": f.get("sim_lockstep"),
            "state_age_at_send_us": age, "processing_us": proc, "cpu_per_tick_us": f.get("loop", {}).get("cpu_per_tick_us"),
            "daemon_rss_peak_mb": f.get("daemon_rss_peak_mb")}
    log.info("real time: 20 s at 100 Hz")
    f = flight("real_time_100hz", "torque", tmp, False, 90.0, ("--trajectory", _hover(tmp, 20.0), "--rate", "100"),
               name="realtime_100hz", plots=False)
    if f:
        lp = f.get("loop", {})
        age, proc = _loop_latency(lp)
        res["real_time_100hz"] = {"daemon_exit": f.get("daemon_exit"), "ticks": lp.get("ticks"),
                                  "overruns": lp.get("overruns"), "lateness_us": lp.get("lateness_us"),
                                  "bare_timer_lateness_us": lp.get("bare_timer_lateness_us"),
                                  "state_age_at_send_us": age, "processing_us": proc,
                                  "cpu_per_tick_us": lp.get("cpu_per_tick_us"),
                                  "daemon_rss_peak_mb": f.get("daemon_rss_peak_mb")}
    for rate in (250, 500):
        log.info("real time: 5 s at %d Hz", rate)
        f = flight(f"real_time_{rate}hz", "attitude", tmp, False, 60.0,
                   ("--trajectory", _hover(tmp, 5.0), "--rate", str(rate)), name=f"realtime_{rate}hz", plots=False)
        if f:
            lp = f.get("loop", {})
            res[f"real_time_{rate}hz"] = {"daemon_exit": f.get("daemon_exit"),
                                          "control_ticks": f.get("flight", {}).get("ticks"),
                                          "expected_ticks": int(5.0 * rate), "overruns": lp.get("overruns"),
                                          "lateness_us": lp.get("lateness_us"), "processing_us": _loop_latency(lp)[1],
                                          "cpu_per_tick_us": lp.get("cpu_per_tick_us")}
    hb = first_heartbeat_s()
    res["first_heartbeat_s"] = hb
    if hb != hb:
        err.append("first heartbeat: none within 20 s")
    if sim_bench:
        log.info("the sim alone: python -m fc_sim.bench")
        path = tmp / "sim_bench.json"
        path.unlink(missing_ok=True)
        r = subprocess.run([sys.executable, "-m", "fc_sim.bench", "--duration", "30", "--seconds", "8", "--json", str(path)],
                           cwd=tmp, env=dict(os.environ, MAVLINK20="1"), check=False, capture_output=True,
                           text=True, timeout=600)
        res["sim"] = json.loads(path.read_text()) if path.exists() else None
        part_errors = (res["sim"] or {}).get("errors", [])
        err += [f"python -m fc_sim.bench: {e}" for e in part_errors]
        if r.returncode != 0 and not part_errors:
            err.append(f"python -m fc_sim.bench exited {r.returncode}: {last_error_line(r.stderr)}")
    return res


def _ratio(a, b):
    try:
        return a / b if b else None
    except TypeError:
        return None


def udp_figures(res: dict) -> list[Figure]:
    """The figures over UDP and of the sim alone, with their targets (docs/benchmarks.md)."""
    ls = res.get("lockstep_paper_udp") or {}
    rt = res.get("real_time_100hz") or {}
    g = lambda d, *ks: _get(d, ks)  # noqa: E731
    late, bare = rt.get("lateness_us") or {}, rt.get("bare_timer_lateness_us") or {}
    age, proc = rt.get("state_age_at_send_us") or {}, rt.get("processing_us") or {}
    figs = [
        Figure("udp_lockstep_realtime_factor", "paper scenario over UDP in lockstep (50 s, torque)",
               ls.get("real_time_factor"), "x", ">=", 20,
               note=f"{_f(ls.get('flight_wall_s'), '.2f')} s wall for {_f(ls.get('flight_s'), '.1f')} s flown"),
        Figure("state_age_at_send_us.median", "state age when its setpoint left, 100 Hz real time, median",
               age.get("median"), "us", "<=", 300,
               note=f"p99 {_f(age.get('p99'), '.0f')} us; lockstep median "
                    f"{_f(g(ls, 'state_age_at_send_us', 'median'), '.0f')} us"),
        Figure("processing_us.median", "processing (tick start to setpoint sent), 100 Hz, median",
               proc.get("median"), "us", note=f"p99 {_f(proc.get('p99'), '.0f')} us"),
        Figure("lateness_vs_bare_timer.p99", "tick lateness p99 / a bare timer loop's p99 (same run)",
               _ratio(late.get("p99"), bare.get("p99")), "x", "<=", 1.2,
               note=f"p50 {_f(late.get('median'), '.0f')} us vs {_f(bare.get('median'), '.0f')} us, p99 "
                    f"{_f(late.get('p99'), '.0f')} us vs {_f(bare.get('p99'), '.0f')} us; {rt.get('ticks')} ticks, "
                    f"{rt.get('overruns')} overruns"),
    ]
    figs.append(cpu_figure("cpu_per_tick_us", "CPU time per tick (the daemon process, all threads), 100 Hz", rt))
    for rate, target in ((250, 0.99), (500, 0.99)):
        r = res.get(f"real_time_{rate}hz") or {}
        frac = _ratio(r.get("control_ticks"), r.get("expected_ticks"))
        figs.append(Figure(f"real_time_{rate}hz.ticks_fraction", f"real time {rate} Hz, 5 s: control ticks / expected",
                           frac, "", ">=" if target else None, target,
                           note=f"{r.get('control_ticks')} of {r.get('expected_ticks')}, {r.get('overruns')} overruns"))
        figs.append(cpu_figure(f"real_time_{rate}hz.cpu_per_tick_us", f"  CPU time per tick, {rate} Hz", r))
    figs.append(cpu_figure("lockstep_paper_udp.cpu_per_tick_us", "CPU time per tick, the paper scenario in lockstep", ls))
    rss = [x for x in (ls.get("daemon_rss_peak_mb"), rt.get("daemon_rss_peak_mb")) if x]
    figs.append(Figure("daemon_rss_peak_mb", "daemon resident memory, peak", max(rss) if rss else None, "MB", "<=", 150))
    figs.append(Figure("first_heartbeat_s", "first heartbeat after start", res.get("first_heartbeat_s"), "s", "<=", 1.5))
    sim = res.get("sim") or {}
    for key, label in (("lockstep", "sim alone in lockstep vs a minimal responder (1 kHz plant, 100 Hz)"),
                       ("lockstep_no_logs", "  the same without truth CSV and tlog")):
        s = sim.get(key) or {}
        figs.append(Figure(f"sim_{key}_realtime_factor", label, s.get("real_time_factor"), "x", ">=", 100,
                           note=f"{_f(s.get('us_per_period'), '.0f')} us per {s.get('period_ms')} ms period"
                           if s else ""))
    j = sim.get("jitter") or {}
    a, b = j.get("sim_odometry") or {}, j.get("bare_timer") or {}
    figs.append(Figure("sim_telemetry_period_dev_p99_us", f"sim telemetry at {_f(j.get('rate_hz'), '.0f')} Hz, "
                       "period |deviation| p99", a.get("abs_dev_p99_us"), "us",
                       note=f"p50 {_f(a.get('abs_dev_p50_us'), '.0f')} us; bare timer p50 "
                            f"{_f(b.get('abs_dev_p50_us'), '.0f')} us p99 {_f(b.get('abs_dev_p99_us'), '.0f')} us"))
    return figs


def cpu_figure(key: str, label: str, part: dict) -> Figure:
    """The daemon's CPU time per tick (its loop summary's ``cpu_per_tick_us``: the process's CPU, all
    threads, over the flight's ticks / ticks), split into user and system, beside the wall figures of
    the same flight: a tick's processing (median) and the wall time per tick (the period held)."""
    c = part.get("cpu_per_tick_us") or {}
    proc = part.get("processing_us") or {}
    note = (f"user {_f(c.get('user'), '.0f')} + system {_f(c.get('system'), '.0f')} us; wall: processing median "
            f"{_f(proc.get('median'), '.0f')} us, {_f(c.get('wall_per_tick_us'), '.0f')} us per tick; "
            f"{c.get('ticks')} ticks, {c.get('threads')} threads") if c else ""
    return Figure(key, label, c.get("total"), "us", note=note)


def _get(d, keys):
    for k in keys:
        if not isinstance(d, dict):
            return None
        d = d.get(k)
    return d


def _f(x, fmt: str) -> str:
    return format(x, fmt) if isinstance(x, (int, float)) and x == x else "n/a"


def format_udp_bench(res: dict) -> str:
    from .report import format_figures
    return format_figures(udp_figures(res), title="over UDP, real processes")
