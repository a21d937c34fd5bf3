"""The autopilot launchers: ``Px4Sitl`` (PX4 SIH) and ``ArduPilotSitl`` (ArduPilot Copter) and their
common base, each starting the autopilot in a namespace, in a fresh working folder, at a speed-up;
and ``ArduPilotPersonality``: fc-sim as ArduPilot Copter (``--config sim_ardupilot``) behind the same
interface as ``ArduPilotSitl``, needing no build and no namespace (free ports on 127.0.0.1), so that
the ArduPilot SITL tests fly it too wherever they run (CI has no builds)."""
from __future__ import annotations

import contextlib
import time
from pathlib import Path

from fc_common.net import free_udp_ports
from fc_common.paths import bundled_config
from fc_testbed.harness import AUTOPILOT_NICE, niced, sim_command
from fc_testbed.sitl.builds import ardupilot_files
from fc_testbed.sitl.mavlink import ARDUPILOT_API_PORT, ARDUPILOT_GCS_PORT, PX4_API_PORT, PX4_GCS_PORT
from fc_testbed.sitl.namespace import Namespace
from fc_testbed.sitl.watcher import GcsWatcher


class _Sitl:
    """Common part: a namespace of its own, a working folder, the autopilot process, its records."""

    kind = "sitl"

    def __init__(self, group, run_dir: Path, *, speedup: float = 1.0, ns: Namespace | None = None,
                 private_tmp: bool = True):
        self.group = group
        self.run_dir = Path(run_dir).resolve()
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.work = self.run_dir / self.kind
        if self.work.exists():
            raise FileExistsError(f"{self.work} exists: every run needs a fresh working folder")
        self.work.mkdir()
        self.speedup = float(speedup)
        self.own_ns = ns is None
        self.ns = ns if ns is not None else Namespace(group, self.run_dir, private_tmp=private_tmp, name=self.kind)
        self.proc = None
        self.started_wall: float | None = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def command(self) -> tuple[list[str], dict]:
        raise NotImplementedError

    def start(self):
        if self.ns.pid is None:
            self.ns.start()
        cmd, env = self.command()
        self.started_wall = time.monotonic()
        # the autopilot is the vehicle's own computer: on a busy machine (the suite's other worker,
        # another job) PX4 SIH starved of CPU loses its simulated sensors ("No valid data from
        # Baro 0", then a blind-land failsafe) — it runs at a higher priority than the rest
        self.proc = self.ns.spawn(cmd, self.kind, env=env, cwd=self.work, nice=AUTOPILOT_NICE)
        return self

    def spawn(self, cmd: list[str], name: str, env: dict | None = None, cwd: Path | None = None,
              nice: int | None = None):
        """Another process inside this SITL's namespace (the daemon, a client)."""
        return self.ns.spawn(cmd, name, env=env, cwd=cwd or self.run_dir, nice=nice)

    def watcher(self, **kw) -> GcsWatcher:
        w = GcsWatcher(self.ns, self.gcs_port, **kw)
        self._watchers.append(w)
        return w

    _watchers: list

    def stdout_text(self) -> str:
        """The autopilot's stdout so far (also after stop())."""
        if self.proc is None:
            return ""
        return self.proc.stdout_path.read_text(errors="replace")

    def log_tail(self, n: int = 60) -> str:
        """The last lines of the autopilot's own output, stdout then stderr (assertion messages)."""
        if self.proc is None:
            return ""
        text = self.stdout_text() + self.proc.stderr_path.read_text(errors="replace")
        return "\n".join(text.splitlines()[-n:])

    def stop(self) -> int | None:
        """Stop the watchers, the autopilot and (if it is ours) the namespace: nothing survives."""
        for w in getattr(self, "_watchers", []):
            with contextlib.suppress(Exception):
                w.close()
        rc = None
        if self.proc is not None:
            rc = self.proc.stop(timeout=5.0)
        if self.own_ns:
            self.ns.close()
        return rc


class Px4Sitl(_Sitl):
    """PX4 SITL with SIH (its built-in quadrotor), instance 0, in its own namespace.

    ``speed_factor`` → PX4_SIM_SPEED_FACTOR (note: PX4's rcS then sets COM_OF_LOSS_T, COM_RC_LOSS_T,
    COM_DL_LOSS_T and COM_OBC_LOSS_T to factor × their SITL values; set them over MAVLink after boot
    if a test needs other values). ``params``: PX4_PARAM_<name> environment overrides applied by rcS
    at boot (before the speed-factor block). Records: ``px4.stdout`` in the group's log folder, the
    working folder ``<run>/px4`` (parameters, dataman, ``log/**/*.ulg``)."""

    kind = "px4"
    api_port = PX4_API_PORT
    gcs_port = PX4_GCS_PORT
    # Parameters every run boots with (``params`` may override them).
    # CBRK_BUZZER: the tone alarm off. With it on, PX4 SITL (this build, SIH, lockstep, 5x) lost its
    # simulated baro, magnetometer and GPS right at arming in 2 of 8 flights on an idle machine (and
    # more under load): after the arming tune, the interval-scheduled work items of hp_default and
    # lp_default (sensor_baro_sim, sensor_mag_sim, sensor_gps_sim, one of battery/system_power
    # simulator, load_mon, gyro_calibration) stop being triggered, all but one (as if the HRT
    # call-out queue lost entries while the tone alarm scheduled its notes with hrt_call_at and
    # ScheduleAt; the mechanism is not established, the trigger is), and PX4 then "blind lands" ("Preflight Fail: No valid data from Baro 0 / Compass 0"). With the
    # buzzer's circuit breaker set (the tone alarm stops at its first run): 0 failures in 20 flights,
    # 10 of them with both cores busy. Recorded in docs/limits.md.
    BOOT_PARAMS = {"CBRK_BUZZER": 782097}

    def __init__(self, group, run_dir: Path, px4_dir: Path, *, speed_factor: float = 1.0,
                 params: dict | None = None, model: str = "sihsim_quadx", **kw):
        super().__init__(group, run_dir, speedup=speed_factor, **kw)
        self.px4_dir = Path(px4_dir)
        self.params = {**self.BOOT_PARAMS, **dict(params or {})}
        self.model = model
        self._watchers = []

    def command(self):
        env = {"HEADLESS": "1", "PX4_SIM_MODEL": self.model, "PX4_SIMULATOR": "sihsim"}
        if self.speedup != 1.0:
            env["PX4_SIM_SPEED_FACTOR"] = f"{self.speedup:g}"
        for k, v in self.params.items():
            env[f"PX4_PARAM_{k}"] = str(v)
        cmd = [str(self.px4_dir / "bin" / "px4"), "-d", "-w", str(self.work), str(self.px4_dir / "etc")]
        return cmd, env

    def ulogs(self) -> list[Path]:
        return sorted(self.work.glob("log/**/*.ulg"))


class ArduPilotSitl(_Sitl):
    """ArduPilot Copter SITL (``--model +``) in its own namespace and working folder.

    ``serial0`` / ``serial1``: the MAVLink ports (default ``udpclient:127.0.0.1:14550`` for the GCS
    watcher and ``udpclient:127.0.0.1:14551`` for the companion; ``uart:/dev/pts/N:BAUD`` for a pty).
    ``params``: written to ``<work>/extra.parm`` and loaded after copter.parm (``--defaults a,b``).
    Records: ``ardupilot.stdout``, ``<run>/ardupilot/logs/`` (dataflash logs), eeprom.bin."""

    kind = "ardupilot"
    gcs_port = ARDUPILOT_GCS_PORT
    api_port = ARDUPILOT_API_PORT

    def __init__(self, group, run_dir: Path, ardupilot_dir: Path, *, speedup: float = 1.0,
                 params: dict | None = None, serial0: str | None = f"udpclient:127.0.0.1:{ARDUPILOT_GCS_PORT}",
                 serial1: str | None = f"udpclient:127.0.0.1:{ARDUPILOT_API_PORT}", model: str = "+",
                 extra_args: tuple[str, ...] = (), **kw):
        kw.setdefault("private_tmp", False)
        super().__init__(group, run_dir, speedup=speedup, **kw)
        self.ap_dir = Path(ardupilot_dir)
        self.params = dict(params or {})
        self.serial0, self.serial1 = serial0, serial1
        self.model = model
        self.extra_args = tuple(extra_args)
        self._watchers = []

    def command(self):
        binary, parm = ardupilot_files(self.ap_dir)
        defaults = str(parm)
        if self.params:
            extra = self.work / "extra.parm"
            extra.write_text("".join(f"{k} {v}\n" for k, v in self.params.items()))
            defaults += "," + str(extra)
        cmd = [str(binary), "--model", self.model, "--speedup", f"{self.speedup:g}",
               "--defaults", defaults, "-I0", "-w"]
        if self.serial0:
            cmd += ["--serial0", self.serial0]
        if self.serial1:
            cmd += ["--serial1", self.serial1]
        return cmd + list(self.extra_args), {}

    def logs(self) -> list[Path]:
        return sorted((self.work / "logs").glob("*"))


class ArduPilotPersonality:
    """fc-sim's ArduPilot Copter personality (``fc-sim --config sim_ardupilot``, docs/sim_ardupilot.md)
    presented as :class:`ArduPilotSitl`: ``api_port`` (where the autopilot sends the companion's link:
    the daemon listens there, ``udpin``), ``gcs_port`` (its ground-station link: ``watcher()``),
    ``linkem_port`` (a further free port: fc-linkem's daemon side), ``spawn()``, ``watcher()``,
    ``stdout_text()`` / ``log_tail()``, ``stop()``, ``speedup`` (fc-sim's ``--speedup``: its clock, which
    the daemon follows, runs that much faster than the wall's). It boots as recorded (first heartbeat
    1 s, EKF origin 20 s, pre-arm 23.4 s, LOCAL_POSITION_NED from 41.6 s of its own clock).

    No build and no namespace: every port is a free one of 127.0.0.1 (fc_common.net), chosen when the
    launcher is made; ``ns`` is None. ``params``: boot values differing from the parameter dump
    (``ardupilot.params``, as ArduPilotSitl's extra.parm); ``sets``: further ``--set`` of the sim's
    YAML. Records: the sim's ``summary.json``, ``sim.tlog``, ``truth.csv`` in ``<run>/sim_ardupilot``
    (``work``), its output in the group's log folder. ``stop()`` stops the watchers, every process
    started through ``spawn()`` (newest first) and the sim."""

    kind = "sim_ardupilot"
    personality = True
    config = bundled_config("sim_ardupilot.yaml")

    def __init__(self, group, run_dir: Path, *, speedup: float = 1.0, params: dict | None = None,
                 sets: tuple[str, ...] | list[str] = (), log_level: str = "info"):
        self.group = group
        self.run_dir = Path(run_dir).resolve()
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.work = self.run_dir / self.kind
        if self.work.exists():
            raise FileExistsError(f"{self.work} exists: every run needs a fresh working folder")
        self.work.mkdir()
        self.speedup = float(speedup)
        self.params = dict(params or {})
        self.sets = tuple(sets)
        self.log_level = log_level
        self.api_port, self.gcs_port, self.linkem_port = free_udp_ports(3)
        self.ns = None
        self.own_ns = False
        self.proc = None
        self.started_wall: float | None = None
        self._watchers: list[GcsWatcher] = []
        self._spawned: list = []

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def command(self) -> tuple[list[str], dict]:
        sets = list(self.sets)
        if self.params:
            sets.append("ardupilot.params=[" + ", ".join(f"{{name: {k}, value: {v}}}" for k, v in self.params.items())
                        + "]")
        return sim_command(self.api_port, self.gcs_port, config=self.config, speedup=self.speedup,
                           log_dir=self.work, sets=sets, log_level=self.log_level), {}

    def start(self):
        cmd, env = self.command()
        self.started_wall = time.monotonic()
        # the autopilot's priority, as the SITLs' (ArduPilotSitl.start)
        self.proc = self.group.start(niced(cmd, AUTOPILOT_NICE), self.kind, env=env, cwd=self.work)
        return self

    def spawn(self, cmd: list[str], name: str, env: dict | None = None, cwd: Path | None = None,
              nice: int | None = None):
        """Another process beside the autopilot (the daemon, fc-linkem, a client), stopped with it."""
        p = self.group.start(niced(cmd, nice), name, env=env, cwd=cwd or self.run_dir)
        self._spawned.append(p)
        return p

    def watcher(self, **kw) -> GcsWatcher:
        w = GcsWatcher(None, self.gcs_port, **kw)
        self._watchers.append(w)
        return w

    def stdout_text(self) -> str:
        """The sim's output so far (its log goes to stderr; also after stop())."""
        if self.proc is None:
            return ""
        return self.proc.stdout_path.read_text(errors="replace") + self.proc.stderr_path.read_text(errors="replace")

    def log_tail(self, n: int = 60) -> str:
        if self.proc is None:
            return ""
        return "\n".join(self.stdout_text().splitlines()[-n:])

    def summary(self) -> dict:
        """The sim's summary.json (written when it stops)."""
        import json
        return json.loads((self.work / "summary.json").read_text())

    def stop(self) -> int | None:
        """Stop the watchers, what was spawned beside it and the sim: nothing survives."""
        for w in self._watchers:
            with contextlib.suppress(Exception):
                w.close()
        for p in reversed(self._spawned):
            with contextlib.suppress(Exception):
                p.stop(timeout=5.0)
        rc = None
        if self.proc is not None:
            rc = self.proc.stop(timeout=10.0)
        return rc
