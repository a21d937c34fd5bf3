"""The bundled sim and the daemon flown as a pair: ``fc-sim`` and ``fc-companion run`` as two
processes on free 127.0.0.1 ports, the daemon waited for (bounded), both stopped and reaped —
what ``make demo``, a campaign's ``over: udp`` runs, the benches and the tests' flights share.

    p = fly_pair(out, mode="torque", lockstep=True, sim_config=..., sim_sets=[...],
                 daemon_config=..., daemon_extra=[...], timeout_s=180)
    p.daemon_rc, p.sim_rc, p.wall_s, p.timed_out, p.daemon_rss_peak_mb

Records: the daemon's in ``out`` (flight.csv, flight.tlog, summary.json when asked with --json),
the sim's in ``out/sim`` (truth.csv, sim.tlog, summary.json); their output in ``out/daemon.log``
(stderr; stdout in ``out/daemon.out``) and ``out/sim.log``."""
from __future__ import annotations

import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from fc_common.net import free_udp_ports
from fc_testbed.harness import AUTOPILOT_NICE, DAEMON_NICE, ManagedProcess, ProcessGroup, niced, sim_command

__all__ = ["PairResult", "fly_pair", "daemon_command"]


def daemon_command(api_port: int, log_dir: Path, *, mode: str = "torque", lockstep: bool = True,
                   config: Path | None = None, extra: list[str] | tuple[str, ...] = (), log_level: str = "info",
                   connect: str | None = None, json_path: Path | None = None) -> list[str]:
    """``fc-companion run`` against the sim's API port (or ``connect``), records into ``log_dir``."""
    cmd = [sys.executable, "-m", "fc_companion.cli", "--log-level", log_level, "run"]
    if config is not None:
        cmd += ["--config", str(config)]
    cmd += ["--connect", connect or f"udpin:127.0.0.1:{api_port}", "--mode", mode, "--log-dir", str(log_dir)]
    if json_path is not None:
        cmd += ["--json", str(json_path)]
    if lockstep:
        cmd.append("--lockstep")
    return cmd + list(extra)


@dataclass
class PairResult:
    daemon_rc: int | None
    sim_rc: int | None
    wall_s: float
    timed_out: bool              # the daemon did not exit within the limit (stopped)
    sim_died: bool               # the sim exited while the daemon still ran
    daemon_rss_peak_mb: float    # sampled every 0.2 s (0 unless asked)
    out: Path
    daemon: ManagedProcess
    sim: ManagedProcess

    @property
    def daemon_log(self) -> Path:
        return self.daemon.stderr_path

    @property
    def sim_log(self) -> Path:
        return self.sim.stdout_path


def fly_pair(out: Path, *, mode: str = "torque", lockstep: bool = True, sim_config: Path | None = None,
             sim_sets: tuple[str, ...] | list[str] = (), sim_kw: dict | None = None,
             daemon_config: Path | None = None, daemon_extra: tuple[str, ...] | list[str] = (),
             daemon_json: Path | None = None, timeout_s: float = 180.0, log_level: str = "warning",
             sim_log_level: str = "warning", group: ProcessGroup | None = None, prioritised: bool = False,
             sample_rss: bool = False) -> PairResult:
    """Start the daemon, then the sim; wait for the daemon to exit (at most ``timeout_s``), then stop
    both. ``group``: the processes also belong to it (a test's, stopped at its teardown whatever
    happens). ``prioritised``: the sim at the autopilot's, the daemon at the companion's priority."""
    # absolute: the processes run with ``out`` as their working folder, so a relative path given to
    # them (``make demo``'s out/demo) would land inside itself
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    daemon_json = None if daemon_json is None else Path(daemon_json).resolve()
    api, gcs = free_udp_ports(2)
    dcmd = daemon_command(api, out, mode=mode, lockstep=lockstep, config=daemon_config, extra=daemon_extra,
                          log_level=log_level, json_path=daemon_json)
    scmd = sim_command(api, gcs, config=sim_config, lockstep=lockstep, log_dir=out / "sim", sets=tuple(sim_sets),
                       log_level=sim_log_level, **(sim_kw or {}))
    if prioritised:
        dcmd, scmd = niced(dcmd, DAEMON_NICE), niced(scmd, AUTOPILOT_NICE)
    g = group or ProcessGroup(out)
    t0 = time.monotonic()
    daemon = g.start(dcmd, "fc-companion", stdout_path=out / "daemon.out", stderr_path=out / "daemon.log")
    sim = g.start(scmd, "fc-sim", stdout_path=out / "sim.log", stderr_path=out / "sim.log")
    rss_peak = 0.0
    timed_out = sim_died = False
    try:
        deadline = time.monotonic() + timeout_s
        while daemon.alive():
            if time.monotonic() >= deadline:
                timed_out = True
                break
            if sample_rss:
                rss_peak = max(rss_peak, daemon.rss_mb() or 0.0)
            if not sim.alive():
                sim_died = True
            try:
                daemon.wait(0.2)
            except subprocess.TimeoutExpired:
                pass
    finally:
        sim_rc = sim.stop(10.0)
        daemon_rc = daemon.stop(10.0) if daemon.alive() else daemon.returncode
    return PairResult(daemon_rc, sim_rc, time.monotonic() - t0, timed_out, sim_died, rss_peak, out, daemon, sim)
