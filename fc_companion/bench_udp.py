"""The daemon's figures over real UDP (``fc-companion bench``; a benchmark, not a test).

Real processes only (``fc-sim`` and ``fc-companion run`` started as subprocesses, nothing imported
from ``sim``):

* the 50 s paper scenario in lockstep over UDP (torque mode): flight wall time and real-time factor;
* a real-time run at 100 Hz: tick lateness beside a bare timer loop measured in the same run,
  state received → setpoint sent; short runs at 250 and 500 Hz (ticks, overruns);
* the daemon's peak resident memory during a flight;
* time from process start to the daemon's first HEARTBEAT on the wire;
* the bundled sim's own figures (``python -m sim.bench``: lockstep throughput against a minimal
  responder, real-time telemetry jitter beside a bare timer).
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

from .demo import ROOT, fly_mode, free_udp_port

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
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT,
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


def run_udp_bench(out: Path | None = None, sim_bench: bool = True) -> dict:
    tmp = Path(out or tempfile.mkdtemp(prefix="fc-bench-"))
    tmp.mkdir(parents=True, exist_ok=True)
    res: dict = {}
    log.info("lockstep: the 50 s paper scenario over UDP (torque mode)")
    f = fly_mode("torque", tmp, True, 180.0, name="lockstep_paper", plots=False)
    fl = f.get("flight", {})
    res["lockstep_paper_udp"] = {
        "daemon_exit": f.get("daemon_exit"), "flight_s": fl.get("t_end_s"), "flight_wall_s": fl.get("wall_s"),
        "real_time_factor": (fl["t_end_s"] / fl["wall_s"]) if fl.get("wall_s") else None,
        "process_wall_s": f.get("wall_s"), "sim_lockstep": f.get("sim_lockstep"),
        "state_to_setpoint_us": f.get("loop", {}).get("state_to_setpoint_us"),
        "daemon_rss_peak_mb": f.get("daemon_rss_peak_mb")}
    log.info("real time: 20 s at 100 Hz")
    f = fly_mode("torque", tmp, False, 90.0, ("--trajectory", _hover(tmp, 20.0), "--rate", "100"),
                 name="realtime_100hz", plots=False)
    lp = f.get("loop", {})
    res["real_time_100hz"] = {"daemon_exit": f.get("daemon_exit"), "ticks": lp.get("ticks"),
                              "overruns": lp.get("overruns"), "lateness_us": lp.get("lateness_us"),
                              "bare_timer_lateness_us": lp.get("bare_timer_lateness_us"),
                              "compute_us": lp.get("compute_us"),
                              "state_to_setpoint_us": lp.get("state_to_setpoint_us"),
                              "daemon_rss_peak_mb": f.get("daemon_rss_peak_mb")}
    for rate in (250, 500):
        log.info("real time: 5 s at %d Hz", rate)
        f = fly_mode("attitude", tmp, False, 60.0, ("--trajectory", _hover(tmp, 5.0), "--rate", str(rate)),
                     name=f"realtime_{rate}hz", plots=False)
        lp = f.get("loop", {})
        res[f"real_time_{rate}hz"] = {"daemon_exit": f.get("daemon_exit"),
                                      "control_ticks": f.get("flight", {}).get("ticks"),
                                      "expected_ticks": int(5.0 * rate), "overruns": lp.get("overruns"),
                                      "lateness_us": lp.get("lateness_us"), "compute_us": lp.get("compute_us")}
    res["first_heartbeat_s"] = first_heartbeat_s()
    if sim_bench:
        log.info("the sim alone: python -m sim.bench")
        path = tmp / "sim_bench.json"
        subprocess.run([sys.executable, "-m", "sim.bench", "--duration", "30", "--seconds", "8", "--json", str(path)],
                       cwd=ROOT, env=dict(os.environ, MAVLINK20="1"), check=False, capture_output=True, timeout=600)
        res["sim"] = json.loads(path.read_text()) if path.exists() else None
    return res


def format_udp_bench(res: dict) -> str:
    def st(d, key="median"):
        return f"{d[key]:.0f}" if d and d.get(key) == d.get(key) else "n/a"
    ls = res["lockstep_paper_udp"]
    rt = res["real_time_100hz"]
    lines = [
        f"paper scenario over UDP, lockstep: {ls['flight_s']:.1f} s flown in {ls['flight_wall_s']:.2f} s wall = "
        f"{ls['real_time_factor']:.1f}x real time   target >= 20x (<= 2.5 s)",
        f"real time 100 Hz: {rt['ticks']} ticks, {rt['overruns']} overruns; lateness p50 {st(rt['lateness_us'])} us "
        f"p99 {st(rt['lateness_us'], 'p99')} us beside a bare timer p50 {st(rt['bare_timer_lateness_us'])} us "
        f"p99 {st(rt['bare_timer_lateness_us'], 'p99')} us   target within 1.2x of the bare timer",
        f"state received -> setpoint sent (100 Hz, real time): median {st(rt['state_to_setpoint_us'])} us, "
        f"p99 {st(rt['state_to_setpoint_us'], 'p99')} us   target median <= 300 us",
    ]
    for rate in (250, 500):
        r = res[f"real_time_{rate}hz"]
        lines.append(f"real time {rate} Hz: {r['control_ticks']} of {r['expected_ticks']} control ticks, "
                     f"{r['overruns']} overruns, compute p50 {st(r['compute_us'])} us")
    rss = max(x for x in (ls.get("daemon_rss_peak_mb"), rt.get("daemon_rss_peak_mb")) if x is not None)
    lines.append(f"daemon resident memory, peak: {rss:.0f} MB   target <= 150 MB")
    lines.append(f"first heartbeat after start: {res['first_heartbeat_s']:.2f} s   target <= 1.5 s")
    sim = res.get("sim")
    if sim:
        for key in ("lockstep", "lockstep_no_logs"):
            s = sim.get(key)
            if s:
                lines.append(f"sim alone, {key}: {s['real_time_factor']:.0f}x real time ({s['us_per_period']:.0f} us per "
                             f"{s['period_ms']} ms period)   target >= 100x")
        j = sim.get("jitter")
        if j:
            a, b = j["sim_odometry"], j["bare_timer"]
            lines.append(f"sim telemetry at {j['rate_hz']:.0f} Hz: period |dev| p50 {a['abs_dev_p50_us']:.0f} us p99 "
                         f"{a['abs_dev_p99_us']:.0f} us; bare timer p50 {b['abs_dev_p50_us']:.0f} us p99 "
                         f"{b['abs_dev_p99_us']:.0f} us")
    return "\n".join(lines)
