"""Shared pieces of the fault, load and hostile-input scenarios (``test_faults_*.py``).

    start_linkem(group, dir, b_port, args)      fc-linkem between the sim (A side) and the daemon (B)
    start_mavproxy(group, dir, out_ports, args) MAVProxy (the PyPI package) as a router in front of the sim
    start_mission(group, tmp, ...) -> Mission   sim (+ linkem) + daemon as real processes, not awaited
    Mission.wait_log(...)                        wait for a line in the daemon's (or sim's) log
    check_records(daemon_dir, summary)           "nothing lost": every control tick in flight.csv,
                                                 the tlog read to its last byte, counts matched
    sim_tlog(path) / truth_rows(path)            the sim's records with sim times

Topology with a link emulator: the sim's API link sends to linkem's A port (``udpin``), linkem
forwards to the daemon's ``udpin`` port from its B socket; the daemon answers the address its
autopilot heartbeats come from (linkem's B socket), linkem forwards that to the sim. Every process
is in the test's ``ProcessGroup`` (the ``procs`` fixture): killed and reaped even when a test fails.
"""
from __future__ import annotations

import copy
import csv
import json
import logging
import shutil
import struct
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from fc_common.paths import bundled_config
from fc_testbed.flight import COMPANION, read_summary
from fc_testbed.pair import daemon_command
from fc_common.net import free_udp_ports
from fc_testbed.harness import MavClient, ManagedProcess, ProcessGroup, niced, sim_command

_log = logging.getLogger(__name__)

SIM_RIGID = bundled_config("sim.yaml")
SIM_PAPER = bundled_config("sim_paper.yaml")
# quick landings: the tests do not need PX4's 2 s on the ground before the auto-disarm
FAST_LAND = ("firmware.land.disarm_after_s=0.3",)
# the paper plant hovering at its start point, without the paper's initial roll and gust schedule
CALM_PAPER = ("scenario.engage_state.enabled=false", "disturbances.steps=[]") + FAST_LAND

_BIN = Path(sys.executable).parent / "fc-linkem"
LINKEM = [str(_BIN)] if _BIN.exists() else ([shutil.which("fc-linkem")] if shutil.which("fc-linkem")
                                           else [sys.executable, "-m", "fc_linkem.linkem"])


# ---------------------------------------------------------------- fc-linkem
@dataclass
class Linkem:
    proc: ManagedProcess
    a_port: int                 # where the sim sends (linkem's udpin side)
    stats_path: Path
    t_start: float              # monotonic time just before the process was started

    def stats(self) -> dict:
        try:
            return json.loads(self.stats_path.read_text())
        except (OSError, ValueError):
            return {}

    def stop(self) -> dict:
        """SIGTERM (linkem writes its final stats), then the final counters."""
        rc = self.proc.stop(5.0)
        st = self.stats()
        assert rc == 0 and st.get("final"), (rc, st, self.proc.stderr_text()[-2000:])
        return st


def start_linkem(group: ProcessGroup, log_dir: Path, b_port: int, args: list[str] | tuple[str, ...] = (),
                 seed: int = 7, nice: int | None = None) -> Linkem:
    """fc-linkem with A ``udpin`` on a free port (the sim's API link points there) and B ``udpout``
    to the daemon's port; waits for its first stats file."""
    (a_port,) = free_udp_ports(1)
    stats = Path(log_dir) / "linkem.json"
    cmd = LINKEM + ["--a", f"udpin:127.0.0.1:{a_port}", "--b", f"udpout:127.0.0.1:{b_port}", "--seed", str(seed),
                    "--stats", str(stats), "--stats-interval", "0.5", *args]
    t0 = time.monotonic()
    proc = group.start(niced(cmd, nice), "fc-linkem")
    deadline = t0 + 15.0
    while not stats.exists():
        if not proc.alive():
            raise AssertionError(f"fc-linkem exited {proc.returncode}: {proc.stderr_text()[-2000:]}")
        if time.monotonic() > deadline:
            raise AssertionError("fc-linkem wrote no stats within 15 s")
        time.sleep(0.01)
    return Linkem(proc, a_port, stats, t0)


# ---------------------------------------------------------------- MAVProxy, a router
_MAVPROXY_BIN = Path(sys.executable).parent / "mavproxy.py"
MAVPROXY = [str(_MAVPROXY_BIN)] if _MAVPROXY_BIN.exists() else (
    [shutil.which("mavproxy.py")] if shutil.which("mavproxy.py") else None)


@dataclass
class Router:
    proc: ManagedProcess
    master_port: int            # where the autopilot sends (MAVProxy's --master udpin)
    out_ports: tuple[int, ...]  # its --out udpout ports (the daemon's, a ground station's)
    cmd: list[str]


def start_mavproxy(group: ProcessGroup, log_dir: Path, out_ports: tuple[int, ...] | list[int],
                   args: list[str] | tuple[str, ...] = (), nice: int | None = None) -> Router:
    """MAVProxy as companions run it in front of their autopilot: ``--master udpin`` on a free port
    (the autopilot's link points there), one ``--out udpout`` per port, ``--daemon --non-interactive``,
    its defaults otherwise (``args``, e.g. ``--streamrate -1``); its logs (mav.tlog, mav.parm) in
    ``log_dir``. Its default ``--streamrate 4`` sends REQUEST_DATA_STREAM ALL at 4 Hz to the
    autopilot on connecting and every 15 s."""
    if MAVPROXY is None:
        raise FileNotFoundError("mavproxy.py is not installed (make venv installs MAVProxy)")
    (master,) = free_udp_ports(1)
    log_dir = Path(log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    cmd = [*MAVPROXY, "--master", f"udpin:127.0.0.1:{master}"]
    for p in out_ports:
        cmd += ["--out", f"udpout:127.0.0.1:{p}"]
    cmd += ["--daemon", "--non-interactive", "--state-basedir", str(log_dir), *args]
    proc = group.start(niced(cmd, nice), "mavproxy", cwd=log_dir)
    return Router(proc, master, tuple(out_ports), cmd)


# ---------------------------------------------------------------- a mission in progress
def write_daemon_config(path: Path, overrides: dict | None = None, base: Path = COMPANION) -> Path:
    """configs/companion.yaml with ``overrides`` merged in (nested dicts), written to ``path``."""
    data = yaml.safe_load(Path(base).read_text())

    def merge(dst, src):
        for k, v in src.items():
            if isinstance(v, dict) and isinstance(dst.get(k), dict):
                merge(dst[k], v)
            else:
                dst[k] = copy.deepcopy(v)
    merge(data, overrides or {})
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def hover_trajectory(path: Path, duration_s: float, pos_m=(0.0, 0.5, 0.5)) -> Path:
    path.write_text(f"kind: hover\nduration_s: {duration_s}\nhover: {{pos_m: [{pos_m[0]}, {pos_m[1]}, {pos_m[2]}]}}\n")
    return path


@dataclass
class Mission:
    group: ProcessGroup
    daemon: ManagedProcess
    sim: ManagedProcess
    daemon_port: int
    sim_target_port: int         # where the sim's API link sends (the daemon's port, or linkem's A port)
    gcs: MavClient | None        # a ground station listening where the sim's gcs link sends
    daemon_dir: Path
    sim_dir: Path
    sim_cmd: list[str]
    linkem: Linkem | None = None
    router: Router | None = None
    t_start: float = 0.0
    extra: dict = field(default_factory=dict)

    def wait_log(self, needle: str, timeout: float, proc: ManagedProcess | None = None) -> float:
        """Wait until ``needle`` appears in the daemon's (or ``proc``'s) stderr; the monotonic time
        it was seen. Fails early if the process exits first."""
        proc = proc or self.daemon
        deadline = time.monotonic() + timeout
        while True:
            if needle in proc.stderr_text():
                return time.monotonic()
            if not proc.alive():
                raise AssertionError(f"{proc.name} exited {proc.returncode} before {needle!r}:\n"
                                     f"{proc.stderr_text()[-3000:]}")
            if time.monotonic() > deadline:
                raise AssertionError(f"{needle!r} not in {proc.name}'s log within {timeout} s:\n"
                                     f"{proc.stderr_text()[-3000:]}")
            time.sleep(0.02)

    def wait_flying(self, timeout: float = 30.0) -> float:
        return self.wait_log("-> fly (mode switch accepted)", timeout)

    def wait_daemon(self, timeout: float) -> int | None:
        try:
            return self.daemon.wait(timeout)
        except Exception:  # noqa: BLE001 - subprocess.TimeoutExpired: report what it did
            _log.error("daemon still running after %.0f s:\n%s", timeout, self.daemon.stderr_text()[-3000:])
            self.daemon.stop()
            return None

    def stop_sim(self) -> int:
        return self.sim.stop(10.0)

    def restart_daemon(self, name: str, extra: list[str] | tuple[str, ...] = ()) -> tuple[ManagedProcess, Path]:
        """A second ``fc-companion run`` on the same port, configuration and trajectory (a restart of
        the companion, e.g. after a SIGKILL), its records in a folder of its own; the group's state
        folder is the same (its predecessor's state file)."""
        ddir = self.daemon_dir.parent / f"{self.daemon_dir.name}-{name}"
        x = self.extra
        cmd = daemon_command(self.daemon_port, ddir, mode=x["mode"], lockstep=x["lockstep"], config=x["config"],
                             extra=["--trajectory", str(x["trajectory"]), *x["daemon_extra"], *extra],
                             json_path=ddir / "run.json")
        return self.group.start(niced(cmd, x.get("nice")), f"fc-companion-{name}"), ddir

    def daemon_summary(self) -> dict:
        return read_summary(self.daemon_dir / "summary.json")

    def sim_summary(self, sim_dir: Path | None = None) -> dict:
        return read_summary((sim_dir or self.sim_dir) / "summary.json")

    def daemon_log(self) -> str:
        return self.daemon.stderr_text()

    def close(self) -> None:
        if self.gcs is not None:
            self.gcs.close()


def start_mission(group: ProcessGroup, tmp: Path, *, mode: str = "attitude", lockstep: bool = False,
                  sim_config: Path = SIM_PAPER, sim_sets: tuple[str, ...] | list[str] = CALM_PAPER,
                  trajectory_s: float = 10.0, trajectory_pos=(0.0, 0.5, 0.5), trajectory: Path | None = None,
                  daemon_overrides: dict | None = None, daemon_extra: list[str] | tuple[str, ...] = (),
                  linkem_args: list[str] | tuple[str, ...] | None = None, linkem_seed: int = 7,
                  gcs: bool = True, sim_signing_key: Path | None = None, sim_bind_port: int | None = None,
                  sim_gcs_bind_port: int | None = None, name: str = "m", nice: dict | None = None,
                  sim_speedup: float | None = None, daemon_base: Path = COMPANION,
                  mavproxy_args: list[str] | tuple[str, ...] | None = None
                  ) -> Mission:
    """Start the daemon, (linkem,) and the sim; return at once (the caller drives the scenario).
    ``nice``: their niceness, {"sim": n, "linkem": n, "daemon": n} (a real-time flight whose vehicle,
    link and companion would each have hardware of their own, flown here beside the rest of the suite).
    ``mavproxy_args``: MAVProxy between the sim and the daemon (and the ground station: the sim's gcs
    link is then not used), with these arguments beside its defaults."""
    nice = nice or {}
    tmp = Path(tmp)
    (daemon_port,) = free_udp_ports(1)
    gcs_client = MavClient() if gcs else None
    ddir, sdir = tmp / f"{name}-daemon", tmp / f"{name}-sim"
    traj = trajectory or hover_trajectory(tmp / f"{name}-traj.yaml", trajectory_s, trajectory_pos)
    cfg = write_daemon_config(tmp / f"{name}-companion.yaml", daemon_overrides, base=daemon_base)
    t0 = time.monotonic()
    lk = router = None
    target = daemon_port
    if mavproxy_args is not None:
        assert linkem_args is None, "MAVProxy or fc-linkem, not both"
        outs = (daemon_port,) + ((gcs_client.port,) if gcs_client else ())
        router = start_mavproxy(group, tmp / f"{name}-mavproxy", outs, mavproxy_args, nice=nice.get("linkem"))
        target = router.master_port
    if linkem_args is not None:
        lk = start_linkem(group, tmp / f"{name}-linkem", daemon_port, linkem_args, seed=linkem_seed,
                          nice=nice.get("linkem"))
        target = lk.a_port
    daemon = group.start(niced(daemon_command(daemon_port, ddir, mode=mode, lockstep=lockstep, config=cfg,
                                              extra=["--trajectory", str(traj), *daemon_extra],
                                              json_path=ddir / "run.json"), nice.get("daemon")),
                         "fc-companion")
    sim_gcs = gcs_client.port if gcs_client and router is None else None
    scmd = sim_command(target, sim_gcs, config=sim_config, lockstep=lockstep,
                       log_dir=sdir, sets=tuple(sim_sets), signing_key=sim_signing_key, speedup=sim_speedup)
    if sim_bind_port is not None:                  # a fixed local port (a restarted sim binds it again)
        i = scmd.index(f"api=127.0.0.1:{target}")
        scmd[i] += f",bind=127.0.0.1:{sim_bind_port}"
    if sim_gcs_bind_port is not None and gcs_client is not None:
        i = scmd.index(f"gcs=127.0.0.1:{gcs_client.port}")
        scmd[i] += f",bind=127.0.0.1:{sim_gcs_bind_port}"
    sim = group.start(niced(scmd, nice.get("sim")), "fc-sim")
    return Mission(group, daemon, sim, daemon_port, target, gcs_client, ddir, sdir, scmd, lk, router, t0,
                   extra={"mode": mode, "lockstep": lockstep, "config": cfg, "trajectory": traj,
                          "daemon_extra": list(daemon_extra), "nice": nice.get("daemon")})


# ---------------------------------------------------------------- nothing lost
@dataclass
class Records:
    rows: list[dict]                 # flight.csv
    fly_rows: int                    # rows of the fly/stale phases (one per control tick)
    cmd_rows: int                    # rows with a controller command
    tlog_frames: int
    tlog_sent: int                   # frames of ours (compid 191) in the tlog
    tlog_types: dict


_TLOG_TS = struct.Struct(">Q")


def walk_tlog(path: Path) -> list[tuple[int, bytes]]:
    """(timestamp µs, frame) of every record of a tlog; asserts the records tile the file exactly
    (8-byte stamp + one whole MAVLink 1/2 frame each, the last ending on the last byte)."""
    data = Path(path).read_bytes()
    out, i, n = [], 0, len(data)
    while i < n:
        assert i + 8 + 3 <= n, f"{path}: truncated record at byte {i} of {n}"
        ts = _TLOG_TS.unpack_from(data, i)[0]
        j = i + 8
        stx, plen = data[j], data[j + 1]
        if stx == 0xFD:
            flen = 12 + plen + (13 if data[j + 2] & 1 else 0)
        elif stx == 0xFE:
            flen = 8 + plen
        else:
            raise AssertionError(f"{path}: record at byte {i} does not start a MAVLink frame ({stx:#x})")
        assert j + flen <= n, f"{path}: frame at byte {j} runs past the end ({j + flen} > {n})"
        out.append((ts, data[j:j + flen]))
        i = j + flen
    return out


def check_records(daemon_dir: Path, summary: dict, *, expect_flight: bool = True,
                  columns: tuple[str, ...] | None = None) -> Records:
    """Nothing lost: flight.csv has one complete row per control tick of the fly/stale phases (the
    summary's count), its header ``columns`` (when given: the daemon's CSV_COLUMNS), every row as wide
    as the header, times never going back; flight.tlog tiles
    to its last byte, pymavlink parses every record (CRC and all), and our frames in it are exactly
    the frames the summary says were sent, the others exactly those received."""
    from fc_testbed.flight import tlog_messages
    d = Path(daemon_dir)
    assert summary, f"no summary.json in {d}"
    text = (d / "flight.csv").read_text()
    assert text.endswith("\n"), "flight.csv does not end with a complete line"
    raw = list(csv.reader(text.splitlines()))
    if columns is not None:
        assert tuple(raw[0]) == tuple(columns), f"flight.csv header: {raw[0]}"
    bad = [i for i, r in enumerate(raw[1:], 2) if len(r) != len(raw[0])]
    assert not bad, f"flight.csv rows of the wrong width: {bad[:5]}"
    rows = [dict(zip(raw[0], r)) for r in raw[1:]]
    fly = [r for r in rows if r["phase"] in ("fly", "stale")]
    loop = summary["loop"]
    assert len(fly) == loop["lateness_us"]["count"], (len(fly), loop["lateness_us"]["count"])
    cmd_rows = sum(1 for r in fly if r["thrust_n"] != "")
    ticks = summary.get("flight", {}).get("ticks", 0)
    assert cmd_rows == ticks, (cmd_rows, ticks)
    if expect_flight:
        assert ticks > 0
    ts = [float(r["t_s"]) for r in fly]
    back = [i for i in range(1, len(ts)) if ts[i] < ts[i - 1] - 1e-9]
    assert not back, f"flight time going back at CSV rows {back[:5]}"      # a resume continues it
    recs = walk_tlog(d / "flight.tlog")
    msgs = tlog_messages(d / "flight.tlog")
    assert len(msgs) == len(recs), (len(msgs), len(recs))
    ours = sum(1 for m in msgs if m.get_srcSystem() == 1 and m.get_srcComponent() == 191)
    c = summary["counters"]
    assert ours == sum(c["sent"].values()), (ours, c["sent"])
    assert len(msgs) - ours == sum(c["received"].values()), (len(msgs) - ours, c["received"])
    types: dict[str, int] = {}
    for m in msgs:
        types[m.get_type()] = types.get(m.get_type(), 0) + 1
    return Records(rows, len(fly), cmd_rows, len(recs), ours, types)


# ---------------------------------------------------------------- the sim's records
@dataclass
class SimFrame:
    t_s: float                # sim time
    src: tuple[int, int]
    msg: object


def sim_tlog(path: Path) -> list[SimFrame]:
    """The sim's tlog (frames it sent and received) with sim times: its stamps are boot wall time
    plus sim time, the offset recovered from its own ODOMETRY (time_usec = sim time; the PX4
    personality) or ATTITUDE_QUATERNION / ATTITUDE (time_boot_ms; the ArduPilot personality)."""
    from fc_testbed.flight import tlog_messages
    recs = walk_tlog(path)
    msgs = tlog_messages(path)
    assert len(msgs) == len(recs)
    offset = None
    for (ts, _), m in zip(recs, msgs):
        if m.get_srcComponent() != 1:
            continue
        if m.get_type() == "ODOMETRY":
            offset = ts - m.time_usec
            break
        if m.get_type() in ("ATTITUDE_QUATERNION", "ATTITUDE"):
            offset = ts - m.time_boot_ms * 1000
            break
    assert offset is not None, "no ODOMETRY, ATTITUDE_QUATERNION or ATTITUDE in the sim's tlog"
    return [SimFrame((ts - offset) * 1e-6, (m.get_srcSystem(), m.get_srcComponent()), m)
            for (ts, _), m in zip(recs, msgs)]


def truth_rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def mode_changes(rows: list[dict]) -> list[tuple[float, str, str]]:
    """(t_s, old mode, new mode) of every change in truth.csv."""
    out, last = [], None
    for r in rows:
        if last is not None and r["mode"] != last:
            out.append((float(r["t_s"]), last, r["mode"]))
        last = r["mode"]
    return out


# ---------------------------------------------------------------- hostile input
def hostile_junk(rng, templates: list[bytes], n: int) -> list[tuple[str, bytes]]:
    """``n`` datagrams no parser may accept, in four kinds: random bytes (a third of them starting
    with a MAVLink 1 or 2 magic byte), valid frames truncated, oversized (281..3000 random bytes,
    longer than any frame, one in 25 of them 65000 bytes), and valid frames with 1..3 bits flipped
    (CRC-16/MCRF4XX detects every error of up to 3 bits in a frame of this size)."""
    out = []
    for i in range(n):
        kind = ("random", "truncated", "oversized", "bitflip")[i % 4]
        tpl = templates[rng.randrange(len(templates))]
        if kind == "random":
            d = bytearray(rng.randbytes(rng.randrange(1, 300)))
            if d and rng.random() < 0.33:
                d[0] = rng.choice((0xFD, 0xFE))
        elif kind == "truncated":
            d = bytearray(tpl[:rng.randrange(1, len(tpl))])
        elif kind == "oversized":              # longer than any frame (280 bytes); now and then 64 KB
            d = bytearray(rng.randbytes(65000 if i % 100 == 2 else rng.randrange(281, 3000)))
            d[0] = rng.choice((0xFD, 0xFE, d[0]))
        else:
            d = bytearray(tpl)
            for pos in rng.sample(range(len(d) * 8), rng.randrange(1, 4)):
                d[pos // 8] ^= 1 << (pos % 8)
        out.append((kind, bytes(d)))
    return out


def daemon_frames(frames: list[SimFrame], *types: str) -> list[SimFrame]:
    """The frames of the sim's tlog that came from the daemon (sysid 1, compid 191)."""
    return [f for f in frames if f.src == (1, 191) and (not types or f.msg.get_type() in types)]


def mode_requests(frames: list[SimFrame]) -> list[tuple[float, int, int]]:
    """(sim time, main, sub) of every DO_SET_MODE the sim received from the daemon."""
    return [(f.t_s, int(f.msg.param2), int(f.msg.param3)) for f in daemon_frames(frames, "COMMAND_LONG")
            if f.msg.command == 176]


def statustexts(frames: list[SimFrame]) -> list[tuple[float, str]]:
    return [(f.t_s, f.msg.text) for f in frames if f.src == (1, 1) and f.msg.get_type() == "STATUSTEXT"]


def position_errors(rows: list[dict], t_min: float = 0.0):
    """(t, e_x, e_y, e_z) of the rows with a controller command, as a numpy array."""
    import numpy as np
    return np.array([[float(r["t_s"]), float(r["e_x"]), float(r["e_y"]), float(r["e_z"])] for r in rows
                     if r["thrust_n"] != "" and r["phase"] == "fly" and float(r["t_s"]) >= t_min])
