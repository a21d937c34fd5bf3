"""The daemon flying a real autopilot SITL (fc_testbed/sitl/): started together from a cold boot,
both in the autopilot's namespace, a ground-station watcher on the GCS port, the records kept.

    mission = start_mission(sitl, "px4", name, mode="attitude", speedup=5, sets=(...))
    ... (inject faults: mission.daemon.signal(...), mission.watcher.set_mode(...))
    done = mission.wait(timeout_s)          # the daemon's exit code, summary, CSV rows, mode timeline

The SITL profiles (configs/px4_sih.yaml, configs/ardupilot_sitl.yaml) fly ground start → take-off →
hover → the 4 m square → land → disarm. ``link_via`` puts fc-linkem between the autopilot and the
daemon (its own arguments, e.g. an outage), inside the namespace too.

``sitl`` may also be a factory whose ``ardupilot()`` starts fc-sim's ArduPilot personality
(sitl.ArduPilotPersonality: the same interface, free ports, no namespace; the tests' ``sitl``
fixture on a personality row): the daemon then flies configs/ardupilot_sitl.yaml unchanged but for
the connection (``--connect udpin:127.0.0.1:<its api port>``).

    params_put_back(mission)      the parameters the daemon changed at start, read from the
                                  autopilot after its exit: (name, original, now) each
"""
from __future__ import annotations

import contextlib
import json
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from fc_common.paths import bundled_config
from fc_testbed.harness import DAEMON_NICE
from fc_testbed.sitl import load_speedup

CONFIGS = {"px4": bundled_config("px4_sih.yaml"), "ardupilot": bundled_config("ardupilot_sitl.yaml")}
LINKEM_PORT = 14600            # inside the namespace: the daemon's side of fc-linkem


# PX4 SITL's loss of its simulated sensors at arming (docs/limits.md, an upstream defect of
# this build): the tag that a failing SITL test's message carries when the autopilot's own log shows
# it, on which — and on nothing else — the test is re-flown, each time from a fresh boot, at most
# PX4_SENSOR_LOSS_REFLIGHTS times (mavlink_tests/markers.py; pytest-rerunfailures ``only_rerun``;
# reruns are counted in pytest's summary). Two: it came on a flight and on its one re-flight in a
# row (idle, 2026-12-17).
PX4_SENSOR_LOSS = "PX4-SITL-SENSOR-LOSS"
PX4_SENSOR_LOSS_REFLIGHTS = 2
PX4_SENSOR_LOSS_SIGNS = ("Preflight Fail: No valid data from Baro", "Preflight Fail: No valid data from Compass")


def log_mark(run) -> int | None:
    """How much of the autopilot's stdout there is now (characters): a mark for ``px4_sensor_loss``."""
    return len(run.stdout_text()) if getattr(run, "kind", None) == "px4" else None


def px4_sensor_loss(run, before: int | None = None) -> bool:
    """Did this PX4 run lose its simulated baro or compass after it was up, in its log up to the mark
    ``before`` (``log_mark``; None: up to now)?"""
    if getattr(run, "kind", None) != "px4":
        return False
    text = run.stdout_text()
    if before is not None:
        text = text[:before]
    return any(sign in text for sign in PX4_SENSOR_LOSS_SIGNS)


def px4_sensor_loss_tag(run, before: int | None = None) -> str:
    """The tag's line for a failure message, or "" when the run's log (up to ``before``) does not
    show the loss."""
    return (f"{PX4_SENSOR_LOSS}: PX4 lost its simulated baro/compass (upstream; docs/limits.md#px4-sitl-loses-its-simulated-sensors-at-arming)\n"
            if px4_sensor_loss(run, before) else "")


@contextlib.contextmanager
def tagged_on_px4_sensor_loss(run):
    """For checks of PX4's own behaviour outside a Mission (whose explain() tags it): an assertion
    failing inside, while PX4's log up to that moment shows the sensor loss, fails again with the tag
    in front (so it is re-flown under REFLOWN_ON_PX4_SENSOR_LOSS); any other failure passes through
    unchanged. Wrap only what PX4's loss can explain: assertions about fc-sim alone stay outside.
    After an arm and disarm the loss shows in the streams: SYS_STATUS at vehicle_status's 2 Hz,
    GPS_RAW_INT at 1 Hz, no SCALED_PRESSURE."""
    try:
        yield
    except AssertionError as e:
        tag = px4_sensor_loss_tag(run, log_mark(run))
        if not tag:
            raise
        raise AssertionError(tag + str(e)) from e


@dataclass
class Mission:
    autopilot: str
    run: object                  # Px4Sitl / ArduPilotSitl
    daemon: object               # ManagedProcess
    watcher: object              # GcsWatcher
    log_dir: Path
    t0: float
    linkem: object | None = None
    rc: int | None = None
    summary: dict = field(default_factory=dict)
    rows: list = field(default_factory=list)
    wall_s: float = 0.0
    speedup: float | None = None     # the autopilot's speed-up, and why (sitl.load_speedup)
    speedup_why: str = ""
    # the autopilot's log as far as it went when the daemon's exit was seen (sitl_flight.log_mark):
    # what PX4 logged after the flight ended cannot explain how it went
    log_mark_at_exit: int | None = None

    def wait(self, timeout_s: float) -> "Mission":
        """Wait for the daemon to exit (killed after ``timeout_s``), then read its records."""
        try:
            self.rc = self.daemon.wait(timeout_s)
        except Exception:  # noqa: BLE001 - subprocess.TimeoutExpired: stop it and report
            self.daemon.stop()
            self.rc = self.daemon.returncode
        self.log_mark_at_exit = log_mark(self.run)
        self.wall_s = time.monotonic() - self.t0
        self.read_records()
        return self

    def read_records(self) -> None:
        from fc_testbed.flight import csv_rows, read_summary
        self.summary = read_summary(self.log_dir / "summary.json")
        p = self.log_dir / "flight.csv"
        self.rows = csv_rows(p) if p.exists() else []

    def flying(self) -> bool:
        p = self.log_dir / "flight.csv"
        return p.exists() and p.stat().st_size > 2000

    def wait_flying(self, timeout_s: float, main: bool = True) -> bool:
        """Until the daemon's CSV shows the trajectory itself (``main``) flown for a moment."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and self.daemon.alive():
            if self.flying():
                if not main:
                    return True
                text = (self.log_dir / "flight.csv").read_text(errors="replace")
                if text.count(",main\n") > 20:
                    return True
            time.sleep(0.2)
        return False

    def modes(self) -> list[tuple[int | None, str, bool]]:
        """The autopilot's mode/armed changes seen by the ground station, on its own clock (ms)."""
        return self.watcher.modes()

    def explain(self) -> str:
        """What a failing assertion shows: the daemon's stderr tail, the modes, the autopilot's log."""
        err = self.daemon.stderr_text()
        lines = [ln for ln in err.splitlines() if " DEBUG " not in ln][-40:]
        body = "daemon rc %s: %s\n--- speed-up %sx (%s)\n--- daemon\n%s\n--- modes %s\n--- %s\n%s" % (
            self.rc, self.summary.get("reason"), self.speedup, self.speedup_why, "\n".join(lines), self.modes(),
            self.autopilot, self.run.log_tail(30))
        # tagged only on a loss logged before the failure: by the daemon's exit once it exited,
        # else (an assertion mid-flight) by now
        return px4_sensor_loss_tag(self.run, self.log_mark_at_exit) + body


def daemon_command(autopilot: str, log_dir: Path, *, mode: str, port: int | None = None, sets=(),
                   config: Path | None = None, extra=(), connect: str | None = None) -> list[str]:
    """``fc-companion run`` on the SITL's profile (or ``config``), real time, quiet."""
    from fc_testbed import pair
    sets_args = [a for s in sets for a in ("--set", s)]
    return pair.daemon_command(port or 0, log_dir, mode=mode, lockstep=False, config=config or CONFIGS[autopilot],
                               extra=["--quiet", *sets_args, *extra], connect=connect, json_path=log_dir / "run.json")


def start_mission(sitl, autopilot: str, name: str, *, mode: str = "attitude", speedup: float = 5.0,
                  sets=(), params: dict | None = None, config: Path | None = None, link_via: list[str] | None = None,
                  watcher_kw: dict | None = None, over_pty: int | None = None, adapt_to_load: bool = False) -> Mission:
    """The autopilot and the daemon started at the same moment (a cold boot, as on a vehicle).
    ``over_pty``: ArduPilot's serial0 on a pty pair throttled to that baud rate, the daemon on the
    other end (no ground-station port then: the watcher listens on an unused one). ``adapt_to_load``:
    ``speedup`` is the nominal one, halved on a busy machine (sitl.load_speedup; the tests), else it
    is used as given (the bench)."""
    why = "as given"
    if adapt_to_load:
        speedup, why = load_speedup(speedup)
    connect = None
    if over_pty is not None:
        run = sitl.ardupilot_over_pty(over_pty, name=name, speedup=speedup, params=params)
        connect = run.client_device
    elif autopilot == "px4":
        run = sitl.px4(name, speed_factor=speedup, params=params)
    else:
        run = sitl.ardupilot(name, speedup=speedup, params=params)
    log_dir = run.run_dir / "daemon"
    log_dir.mkdir(parents=True, exist_ok=True)
    port = run.api_port
    linkem = None
    if link_via is not None:
        # inside a SITL's namespace a fixed port; beside the ArduPilot personality (no namespace) a free one
        linkem_port = getattr(run, "linkem_port", LINKEM_PORT)
        linkem = run.spawn([sys.executable, "-m", "fc_linkem.linkem", "--a", f"udpin:127.0.0.1:{run.api_port}",
                            "--b", f"udpout:127.0.0.1:{linkem_port}", "--stats", str(run.run_dir / "linkem.json"),
                            "--stats-interval", "3600", *link_via], "fc-linkem", nice=DAEMON_NICE)
        # its stats file only at start and exit: fc-linkem rewrites it (mkstemp + rename) inside its
        # forwarding loop, and a rename on a disk busy with the suite's other writes blocked it for
        # ~0.5 s once a second (ArduPilot's samples in 0.53-0.57 s bursts, 1 s apart, the outage
        # flight's state stale in the climb at 5x; idle run k1, 2026-12-18)
        # the link emulator stands for the radio between them: at the daemon's priority (as the
        # latency flights run it, latency_flight.FLIGHT_NICE), not at the busy loops' — starved, it
        # would add its own queueing delay to the link it emulates
        port = linkem_port
    daemon = run.spawn(daemon_command(autopilot, log_dir, mode=mode, port=port, sets=sets, config=config,
                                      connect=connect), "fc-companion", nice=DAEMON_NICE)
    kw = {"fast_heartbeat_hz": 10.0}
    kw.update(watcher_kw or {})
    w = run.watcher(**kw)
    return Mission(autopilot, run, daemon, w, log_dir, time.monotonic(), linkem, speedup=speedup, speedup_why=why)


_SETTING = re.compile(r"setting (\w+) (-?[0-9.]+(?:[eE][-+]?[0-9]+)?) -> (-?[0-9.]+(?:[eE][-+]?[0-9]+)?)")
_PUTTING_BACK = re.compile(r"putting back parameters (.+)$", re.MULTILINE)


def params_put_back(m: Mission, timeout_s: float = 10.0) -> dict[str, dict]:
    """The parameters the daemon changed at start (its log: ``setting NAME ORIGINAL -> VALUE``), each
    as {"original", "set", "put_back": named in its ``putting back parameters ...`` line, "now": the
    value the autopilot reports now, read by the ground-station watcher (ArduPilot sends every value
    as the float itself, whatever its type; None: no answer)}. Call after the daemon's exit, with
    the autopilot still up."""
    import struct
    err = m.daemon.stderr_text()
    named = {n.strip() for line in _PUTTING_BACK.findall(err) for n in line.split(",")}
    out: dict[str, dict] = {}
    for name, orig, new in _SETTING.findall(err):
        got = m.watcher.param_get(name, timeout_s=timeout_s)
        if got is None:
            now = None
        elif m.autopilot == "ardupilot":
            now = struct.unpack("<f", got[2])[0]
        else:
            now = float(got[0])
        out[name] = {"original": float(orig), "set": float(new), "put_back": name in named, "now": now}
    return out


def mode_sequence(modes, start_boot_ms: int | None = None) -> list[str]:
    """Mode names in the order the autopilot showed them (consecutive repeats merged)."""
    out: list[str] = []
    for boot_ms, mode, _armed in modes:
        if start_boot_ms is not None and boot_ms is not None and boot_ms < start_boot_ms:
            continue
        if not out or out[-1] != mode:
            out.append(mode)
    return out


def timings(m: Mission) -> dict:
    """A SITL mission's timings on the autopilot's clock (armed, ready, engaged, land, land →
    disarmed) and its wall time and clock rate; its flight quality comes from the daemon's rows
    (fc_companion.analysis.mission_figures.mission_figures with ``dwell_s(m)``)."""
    out: dict = {}
    modes = m.modes()
    armed_at = next((b for b, _mode, armed in modes if armed), None)
    out["armed_boot_s"] = None if armed_at is None else armed_at / 1000.0
    # the daemon's phases on the autopilot's clock: ready = the start-up checks passed (the phase
    # after prepare: arm on PX4; on ArduPilot the GUIDED_NOGPS request comes before arming)
    ph = (m.summary.get("startup") or {}).get("phases") or []
    first = lambda name: next((t for t, p, *_ in ph if p == name), None)  # noqa: E731
    after_prepare = next((t for t, p, *_ in ph if p not in ("connect", "prepare")), None)
    out["ready_s"], out["engaged_s"], out["land_s"] = after_prepare, first("fly"), first("land")
    # the landing as the ground station saw it: the autopilot's landing mode until disarmed
    land_modes = ("AUTO.LAND", "LAND", "AUTO.RTL", "RTL")
    t_land = next((b for b, mode, armed in modes if b is not None and mode in land_modes and armed), None)
    t_dis = None if t_land is None else next((b for b, _mode, armed in modes
                                              if b is not None and b >= t_land and not armed), None)
    out["land_to_disarm_s"] = None if t_dis is None else (t_dis - t_land) / 1000.0
    out["wall_s"] = m.wall_s
    out["clock_rate"] = m.summary.get("loop", {}).get("autopilot_clock_rate")
    return out


def dwell_s(m: Mission) -> float:
    """The hover dwell of the mission's profile (the first waypoint's ``dwell_s``)."""
    try:
        import yaml
        cfg = yaml.safe_load(Path(CONFIGS[m.autopilot]).read_text())
        return float(cfg["trajectory"]["waypoints"]["points"][0].get("dwell_s", 0.0))
    except Exception:  # noqa: BLE001
        return 0.0


def dump(m: Mission, path: Path) -> None:
    Path(path).write_text(json.dumps({"rc": m.rc, "summary": m.summary, "modes": m.modes()}, indent=1, default=str))


class PlainSitl:
    """The ``sitl`` fixture's factory outside pytest (``fc-companion bench --sitl``): runs under
    ``root``, the builds from PX4_SITL_DIR / ARDUPILOT_SITL_DIR, everything stopped by ``close()``."""

    def __init__(self, root: Path):
        from fc_testbed.harness import ProcessGroup
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.group = ProcessGroup(self.root / "procs")
        self.runs: list = []

    def _need(self, which: str) -> Path:
        from fc_testbed.sitl import find_ardupilot, find_px4
        d, why = (find_px4 if which == "px4" else find_ardupilot)()
        if d is None:
            raise RuntimeError(why)
        return d

    def px4(self, name: str, **kw):
        from fc_testbed.sitl import Px4Sitl
        run = Px4Sitl(self.group, self.root / name, self._need("px4"), **kw)
        self.runs.append(run)
        return run.start()

    def ardupilot(self, name: str, **kw):
        from fc_testbed.sitl import ArduPilotSitl
        run = ArduPilotSitl(self.group, self.root / name, self._need("ardupilot"), **kw)
        self.runs.append(run)
        return run.start()

    def stop(self, run) -> None:
        run.stop()

    def close(self) -> None:
        for run in reversed(self.runs):
            try:
                run.stop()
            except Exception:  # noqa: BLE001 - reach every run
                pass
        self.group.stop_all()


def record_truth(w, truth: list, home: dict) -> None:
    """PX4 SIH's simulated truth through the ground-station watcher's own socket: PX4's GCS link
    answers the address it heard from last, so a second socket asking on 18570 loses its replies to
    the watcher's 10 Hz SYSTEM_TIME requests. HIL_STATE_QUATERNION (115) at 20 Hz and HOME_POSITION
    (242) asked for beside the watcher's requests, recorded by its receive thread. PX4 SIH sends the
    truth with time_usec 0: each sample takes the newest autopilot time the watcher has seen (its
    10 Hz SYSTEM_TIME and the heartbeat-rate messages: up to ~0.1 s early)."""
    import threading

    from fc_common.mav import mavlink2 as M
    from fc_testbed.sitl import GcsWatcher
    w.RECORDED = {**GcsWatcher.RECORDED, 115: "HIL_STATE_QUATERNION", 242: "HOME_POSITION"}
    handle = w._handle

    def on(msg, addr, wall):
        tp = msg.get_type()
        if tp == "HIL_STATE_QUATERNION":
            t = msg.time_usec / 1e6 if msg.time_usec else (w.last_boot_ms or 0) / 1000.0
            truth.append((t, msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0))
        elif tp == "HOME_POSITION":
            home.update(lat=msg.latitude / 1e7, lon=msg.longitude / 1e7, alt=msg.altitude / 1000.0,
                        local_ned=(msg.x, msg.y, msg.z))
        handle(msg, addr, wall)
    w._handle = on

    def ask():
        while not w._stop.is_set():
            if w.peer is not None:
                for mid, us in ((115, 50_000), (242, 500_000)):
                    w.send(M.MAVLink_command_long_message(*w.target, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, us,
                                                          0, 0, 0, 0, 0))
            time.sleep(2.0)
    threading.Thread(target=ask, daemon=True).start()
