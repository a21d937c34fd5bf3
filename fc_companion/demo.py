"""``make demo``: the bundled sim and the daemon fly the paper scenario with its gusts over UDP.

For each output mode (torque: the paper's full law; attitude; rates) this starts ``fc-sim`` with
configs/sim_paper.yaml in lockstep on free 127.0.0.1 ports and ``fc-companion run`` against it,
waits for the mission to end, stops both processes, and prints the ISE / IADU table beside the
in-process result and the paper's Tables 3–4; figures go to OUT/<mode>/plots.

    python -m fc_companion.demo [--out DIR] [--modes torque,attitude,rates] [--real-time]
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

log = logging.getLogger("fc_companion.demo")

ROOT = Path(__file__).resolve().parent.parent


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc: subprocess.Popen, name: str, timeout_s: float = 10.0) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            log.warning("%s did not stop on SIGTERM: killing it", name)
            proc.kill()
            proc.wait(5)


def _rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def fly_mode(mode: str, out: Path, lockstep: bool, timeout_s: float, daemon_args: tuple[str, ...] = (),
             name: str | None = None, plots: bool = True) -> dict:
    """One flight over UDP; returns the daemon's summary (plus wall time, exit codes and the daemon's
    peak resident memory sampled every 0.2 s)."""
    d = out / (name or mode)
    d.mkdir(parents=True, exist_ok=True)
    api, gcs = free_udp_port(), free_udp_port()
    env = dict(os.environ, MAVLINK20="1")
    sim_cmd = [sys.executable, "-m", "sim.cli", "--config", str(ROOT / "configs" / "sim_paper.yaml"),
               "--link", f"api=127.0.0.1:{api}", "--link", f"gcs=127.0.0.1:{gcs}", "--log-dir", str(d / "sim"),
               "--log-level", "warning"] + (["--lockstep"] if lockstep else [])
    run_cmd = [sys.executable, "-m", "fc_companion.cli", "--log-level", "warning", "run",
               "--config", str(ROOT / "configs" / "companion.yaml"), "--connect", f"udpin:127.0.0.1:{api}",
               "--mode", mode, "--log-dir", str(d), "--json", str(d / "summary.json")] + (["--lockstep"] if lockstep else []) \
        + list(daemon_args)
    log.info("%s: fc-sim on 127.0.0.1:%d (%s), daemon listening there", mode, api, "lockstep" if lockstep else "real time")
    t0 = time.monotonic()
    with open(d / "daemon.log", "w") as dlog, open(d / "sim.log", "w") as slog:
        daemon = subprocess.Popen(run_cmd, stdout=subprocess.PIPE, stderr=dlog, env=env, cwd=ROOT, text=True)
        sim = subprocess.Popen(sim_cmd, stdout=slog, stderr=slog, env=env, cwd=ROOT)
        rss_peak = 0.0
        try:
            deadline = time.monotonic() + timeout_s
            while daemon.poll() is None and time.monotonic() < deadline:
                rss_peak = max(rss_peak, _rss_mb(daemon.pid) or 0.0)
                time.sleep(0.2)
            if daemon.poll() is None:
                log.error("%s: the daemon did not finish within %.0f s", mode, timeout_s)
            stdout = daemon.stdout.read() if daemon.poll() is not None else ""
        finally:
            _stop(sim, "fc-sim")
            _stop(daemon, "daemon")
    wall = time.monotonic() - t0
    (d / "daemon.out").write_text(stdout or "")
    summary = json.loads((d / "summary.json").read_text()) if (d / "summary.json").exists() else {}
    summary["wall_s"] = wall
    summary["daemon_exit"] = daemon.returncode
    summary["sim_exit"] = sim.returncode
    summary["daemon_rss_peak_mb"] = rss_peak
    sim_summary = d / "sim" / "summary.json"
    if sim_summary.exists():
        summary["sim_lockstep"] = json.loads(sim_summary.read_text()).get("lockstep_stats")
    if plots and summary.get("flight"):
        try:
            from .flightlog import read_flight_csv
            from .plots import plot_flights
            plot_flights({mode: read_flight_csv(d / "flight.csv")}, d / "plots", title=f"over UDP, {mode}")
        except Exception as exc:  # noqa: BLE001 - figures are a by-product; the table still prints
            log.warning("%s: figures not written: %s", mode, exc)
    return summary


def format_demo_table(flights: dict[str, dict], inproc: dict | None) -> str:
    from .metrics import PAPER_TABLES, SIGNALS, STATES
    cols = [f"udp:{m}" for m in flights] + (["in-process"] if inproc else []) + \
        [f"paper:{c}" for c in PAPER_TABLES["ise_paper"]]
    w = max(14, max(len(c) for c in cols) + 1)
    lines = ["", "The paper scenario with its gusts, flown over MAVLink/UDP by fc-companion run against fc-sim",
             "(lockstep), MPFISMC-BL; window 0-40 s (the paper-comparable window)", ""]

    def val(summary, key, row):
        f = summary.get("flight")
        return f["window_0_40"][key][row] if f else float("nan")

    for title, key, rows in (("ISE_paper = sum e^2 at 10 ms (Table 3)", "ise_paper", STATES),
                             ("IADU = sum |du|: U [N], tau [N m] (Table 4)", "iadu", SIGNALS)):
        lines.append(title)
        lines.append(f"{'':10s}" + "".join(f"{c:>{w}s}" for c in cols))
        for r in rows:
            vals = [val(s, key, r) for s in flights.values()]
            if inproc:
                vals.append(inproc[key][r])
            vals += [PAPER_TABLES[key][c][r] for c in PAPER_TABLES[key]]
            lines.append(f"{r:10s}" + "".join(f"{v:>{w}.4f}" for v in vals))
        lines.append("")
    for m, s in flights.items():
        lp = s.get("loop", {})
        lat = lp.get("state_to_setpoint_us", {})
        lines.append(f"{m:9s}: daemon exit {s.get('daemon_exit')} ({s.get('reason', 'no summary')}); "
                     f"{s.get('flight', {}).get('t_end_s', 0):.1f} s flown in {s['wall_s']:.1f} s wall; "
                     f"state->setpoint p50 {lat.get('median', float('nan')):.0f} us")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="fc-companion demo", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/demo")
    ap.add_argument("--modes", default="torque,attitude,rates")
    ap.add_argument("--real-time", action="store_true", help="real time instead of lockstep (50 s per mode)")
    ap.add_argument("--timeout", type=float, default=180.0, help="per-flight limit, s")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)-7s %(name)s: %(message)s")
    out = Path(args.out)
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    bad = [m for m in modes if m not in ("torque", "attitude", "rates")]
    if bad:
        log.error("unknown mode(s): %s", ", ".join(bad))
        return 2
    flights = {m: fly_mode(m, out, not args.real_time, args.timeout) for m in modes}
    inproc = None
    try:
        from .repro import load_scenario, run_flight, summarize
        sc = load_scenario()
        inproc = summarize(sc, run_flight(sc, "mpfismc_bl"))
    except Exception as exc:  # noqa: BLE001
        log.warning("in-process reference not computed: %s", exc)
    print(format_demo_table(flights, inproc))
    (out / "demo.json").write_text(json.dumps({"flights": flights, "in_process": inproc}, indent=2, default=float))
    log.info("records and figures in %s", out)
    return 0 if all(s.get("daemon_exit") == 0 for s in flights.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
