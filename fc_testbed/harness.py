"""The testbed's processes: real processes over UDP on 127.0.0.1, bounded in time, always reaped.

The testbed drives fc-sim, fc-companion and fc-linkem as processes (``python -m fc_sim.cli`` and the
like); it never imports fc_sim or fc_companion, so the benches of fc_companion can use it.

General pieces (the daemon's e2e tests reuse them; free ports: fc_common.net):
    ManagedProcess / ProcessGroup         start any command with stdout/stderr in files; stop() sends
                                          SIGTERM, waits, then SIGKILLs the process group; always reaps
    MavClient                             a small pymavlink client on a raw UDP socket, one datagram at a
                                          time through fc_common.mav.DatagramParser; optional signing
    sim_command(...), start_sim(...)      fc-sim as a real subprocess, waiting for its first heartbeat
"""
from __future__ import annotations

import contextlib
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from fc_common.mav import DatagramParser, mavlink2 as M, new_mav, setup_signing  # noqa: E402

__all__ = ["ManagedProcess", "ProcessGroup", "MavClient", "sim_command",
           "start_sim", "SimHandle", "M"]


# ---------------------------------------------------------------- processes
class ManagedProcess:
    """A subprocess in its own process group, stdout/stderr into ``log_dir`` (``<name>.stdout`` and
    ``.stderr``, or the files given; one file when both are the same), also its working folder
    unless ``cwd`` is given."""

    def __init__(self, cmd: list[str], name: str, log_dir: Path, env: dict | None = None, cwd: Path | None = None,
                 stdout_path: Path | None = None, stderr_path: Path | None = None):
        self.cmd = list(cmd)
        self.name = name
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.stdout_path = Path(stdout_path) if stdout_path else self.log_dir / f"{name}.stdout"
        self.stderr_path = Path(stderr_path) if stderr_path else self.log_dir / f"{name}.stderr"
        full_env = dict(os.environ)
        full_env["MAVLINK20"] = "1"
        if env:
            full_env.update(env)
        self._out = open(self.stdout_path, "wb")  # noqa: SIM115 - closed in stop()
        self._err = self._out if self.stderr_path == self.stdout_path else open(self.stderr_path, "wb")  # noqa: SIM115
        self.proc = subprocess.Popen(self.cmd, stdout=self._out, stderr=self._err, stdin=subprocess.DEVNULL,
                                     env=full_env, cwd=str(cwd or self.log_dir), start_new_session=True)
        self.pid = self.proc.pid

    @property
    def returncode(self) -> int | None:
        return self.proc.poll()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait(self, timeout: float) -> int:
        return self.proc.wait(timeout)

    def signal(self, sig: int) -> None:
        if self.alive():
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(sig)

    def stop(self, timeout: float = 5.0) -> int:
        """SIGTERM, wait ``timeout``, then SIGKILL the whole process group; always reaps."""
        if self.alive():
            self.signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.pid, signal.SIGKILL)
                self.proc.wait(10)
        # anything left in its group (children it started)
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.pid, signal.SIGKILL)
        for f in (self._out, self._err):
            if not f.closed:
                f.close()
        return self.proc.returncode

    def rss_mb(self) -> float | None:
        """Its resident memory now (MB; Linux /proc), None once it is gone."""
        try:
            for line in Path(f"/proc/{self.pid}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
        except OSError:
            return None
        return None

    def stdout_text(self) -> str:
        if not self._out.closed:            # closed once the process was stopped: all on disk
            self._out.flush()
        return self.stdout_path.read_text(errors="replace")

    def stderr_text(self) -> str:
        if not self._err.closed:
            self._err.flush()
        return self.stderr_path.read_text(errors="replace")


# The priorities of a flight's processes where the machine is shared (the tests, the benches): on a
# vehicle the autopilot has a computer of its own and the companion another; here they share two
# cores with each other, the suite's other worker and whatever else runs. The autopilot (a SITL, or
# fc-sim standing for one) first, the companion next, the rest at the default.
AUTOPILOT_NICE = -10
DAEMON_NICE = -5


def niced(cmd: list[str], nice: int | None) -> list[str]:
    """``cmd`` at niceness ``nice`` (None: as it is; raising a priority needs CAP_SYS_NICE, and GNU
    nice runs the command anyway when it may not)."""
    return list(cmd) if nice is None or not shutil.which("nice") else ["nice", "-n", str(nice), *cmd]


class ProcessGroup:
    """Every process a test starts; ``stop_all()`` (a fixture's teardown) kills and reaps them all."""

    def __init__(self, log_dir: Path):
        self.log_dir = Path(log_dir)
        self.procs: list[ManagedProcess] = []

    def start(self, cmd: list[str], name: str, env: dict | None = None, cwd: Path | None = None,
              stdout_path: Path | None = None, stderr_path: Path | None = None) -> ManagedProcess:
        # what a daemon keeps between runs (its state file) stays with this group's processes, not
        # in the user's home: a daemon restarted in the same group finds its predecessor's
        env = {"XDG_STATE_HOME": str(self.log_dir / "state"), **(env or {})}
        p = ManagedProcess(cmd, f"{name}-{len(self.procs)}", self.log_dir, env=env, cwd=cwd,
                           stdout_path=stdout_path, stderr_path=stderr_path)
        self.procs.append(p)
        return p

    def stop_all(self) -> None:
        for p in reversed(self.procs):
            try:
                p.stop()
            except Exception:  # noqa: BLE001 - teardown must reach every process
                with contextlib.suppress(Exception):
                    os.killpg(p.pid, signal.SIGKILL)
                    p.proc.wait(5)


# ---------------------------------------------------------------- MAVLink client
class MavClient:
    """A listening UDP endpoint (like ``udpin:``): the sim sends to it, it replies to the sender.

    Every datagram is parsed on its own. ``recv_match`` keeps non-matching messages in ``history``.
    """

    def __init__(self, port: int = 0, host: str = "127.0.0.1", sysid: int = 255, compid: int = 190,
                 signing_key: bytes | None = None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        self.sock.bind((host, port))
        self.port = self.sock.getsockname()[1]
        self.mav = new_mav(sysid, compid)
        if signing_key is not None:
            setup_signing(self.mav, signing_key, link_id=7)
        self.rx = DatagramParser(new_mav(sysid, compid))
        if signing_key is not None:
            setup_signing(self.rx.mav, signing_key, link_id=7)
        self.peer: tuple[str, int] | None = None
        self.history: list = []
        self.arrivals: list[tuple[float, object]] = []
        self.record_arrivals = False

    def close(self) -> None:
        self.sock.close()

    # -- receive
    def _recv_once(self, timeout: float) -> list:
        self.sock.settimeout(max(1e-4, timeout))
        try:
            data, addr = self.sock.recvfrom(65535)
        except (socket.timeout, BlockingIOError):
            return []
        except ConnectionRefusedError:
            return []
        self.peer = addr
        msgs = self.rx.parse(data)
        if self.record_arrivals:
            now = time.monotonic()
            for m in msgs:
                self.arrivals.append((now, m))
        return msgs

    def recv_match(self, types=None, timeout: float = 5.0, cond=None):
        """The next message of one of ``types`` (names) satisfying ``cond``, or None on timeout."""
        if isinstance(types, str):
            types = (types,)
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            for m in self._recv_once(remaining):
                if (types is None or m.get_type() in types) and (cond is None or cond(m)):
                    return m
                self.history.append(m)

    def collect(self, seconds: float, types=None) -> list:
        """All messages (of ``types``) for ``seconds``."""
        out = []
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            for m in self._recv_once(deadline - time.monotonic()):
                if types is None or m.get_type() in types:
                    out.append(m)
        return out

    def drain(self) -> None:
        self.sock.setblocking(False)
        try:
            while True:
                self.sock.recvfrom(65535)
        except (BlockingIOError, ConnectionRefusedError):
            pass
        finally:
            self.sock.setblocking(True)

    def wait_heartbeat(self, timeout: float = 30.0):
        return self.recv_match("HEARTBEAT", timeout, cond=lambda m: m.get_srcComponent() == 1)

    # -- send
    def send(self, msg) -> bytes:
        if self.peer is None:
            raise RuntimeError("no peer yet: wait for a heartbeat first")
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        self.sock.sendto(buf, self.peer)
        return buf

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.peer)

    def command_long(self, command: int, *params: float, target=(1, 1), timeout: float = 5.0,
                     wait_ack: bool = True):
        p = list(params) + [0.0] * (7 - len(params))
        self.send(M.MAVLink_command_long_message(target[0], target[1], command, 0, *p))
        if not wait_ack:
            return None
        return self.recv_match("COMMAND_ACK", timeout, cond=lambda m: m.command == command)

    def command_int(self, command: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0, z=0.0, frame=0,
                    target=(1, 1), timeout: float = 5.0):
        self.send(M.MAVLink_command_int_message(target[0], target[1], frame, command, 0, 0, p1, p2, p3, p4, x, y, z))
        return self.recv_match("COMMAND_ACK", timeout, cond=lambda m: m.command == command)

    def set_message_interval(self, msgid: int, interval_us: float, timeout: float = 5.0):
        return self.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, interval_us, timeout=timeout)

    def set_mode(self, main: int, sub: int = 0, timeout: float = 5.0):
        return self.command_long(M.MAV_CMD_DO_SET_MODE, 1, main, sub, timeout=timeout)

    def arm(self, arm: bool = True, force: bool = False, timeout: float = 5.0):
        return self.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0, 21196.0 if force else 0.0,
                                 timeout=timeout)

    def attitude_target(self, q=(1.0, 0.0, 0.0, 0.0), thrust: float = 0.5, time_boot_ms: int = 0,
                        type_mask: int = 7, rates=(0.0, 0.0, 0.0), target=(1, 1)) -> bytes:
        return self.send(M.MAVLink_set_attitude_target_message(time_boot_ms, target[0], target[1], type_mask,
                                                               list(q), rates[0], rates[1], rates[2], thrust))

    def param_set(self, name: str, value: float, timeout: float = 5.0):
        self.send(M.MAVLink_param_set_message(1, 1, name.encode(), float(value), M.MAV_PARAM_TYPE_REAL32))
        return self.recv_match("PARAM_VALUE", timeout, cond=lambda m: _pid(m) == name)

    def param_get(self, name: str, timeout: float = 5.0):
        self.send(M.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
        return self.recv_match("PARAM_VALUE", timeout, cond=lambda m: _pid(m) == name)


def _pid(m) -> str:
    pid = m.param_id
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return pid.rstrip("\x00")


# ---------------------------------------------------------------- the sim
class WarmupError(RuntimeError):
    pass


_WARMED = False


def warm_sim_kernels(timeout_s: float = 900.0, echo: bool = True) -> float:
    """Compile (or load from numba's cache) every kernel fc-sim runs, in a process of its own
    (``python -m fc_sim.warmup``), before any flight's clock starts: a kernel compiled inside a
    lockstep flight stalls the sim for seconds after the first echo and the daemon's heartbeat
    timeout loses the flight. Once per process. With ``echo`` its "compiling ..." lines (only when
    something compiles) go to our stderr as they come. Returns the seconds taken; raises
    WarmupError with the last line of its error."""
    global _WARMED
    if _WARMED:
        return 0.0
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "fc_sim.warmup"], env=dict(os.environ, MAVLINK20="1"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    watchdog = threading.Timer(timeout_s, proc.kill)
    watchdog.start()
    try:
        for line in proc.stderr:
            lines.append(line)
            if echo and line.startswith(("compiling", "simulator")):
                sys.stderr.write(line)
                sys.stderr.flush()
        proc.wait()
    finally:
        watchdog.cancel()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
    if time.monotonic() - t0 >= timeout_s:
        raise WarmupError(f"the sim's kernel warm-up did not finish within {timeout_s:.0f} s")
    if proc.returncode != 0:
        raise WarmupError(f"the sim's kernel warm-up (python -m fc_sim.warmup) exited {proc.returncode}: "
                          f"{last_error_line(''.join(lines))}")
    _WARMED = True
    return time.monotonic() - t0


def last_error_line(text: str) -> str:
    """The last line that reports an error (a logged ERROR, an exception), else the last line."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("[cache]")]
    for ln in reversed(lines):
        if " ERROR " in ln or " CRITICAL " in ln or ln.split(":")[0].endswith(("Error", "Exception")):
            return ln
    return lines[-1] if lines else "(no output)"


def sim_command(api_port: int, gcs_port: int | None = None, *, config: str | Path | None = None,
                lockstep: bool = False, speedup: float | None = None, duration: float | None = None,
                log_dir: str | Path | None = None, seed: int | None = None, signing_key: str | Path | None = None,
                sets: tuple[str, ...] | list[str] = (), log_level: str = "info") -> list[str]:
    cmd = [sys.executable, "-m", "fc_sim.cli", "--link", f"api=127.0.0.1:{api_port}", "--log-level", log_level]
    if gcs_port is not None:
        cmd += ["--link", f"gcs=127.0.0.1:{gcs_port}"]
    if config is not None:
        cmd += ["--config", str(config)]
    if lockstep:
        cmd.append("--lockstep")
    if speedup is not None:
        cmd += ["--speedup", str(speedup)]
    if duration is not None:
        cmd += ["--duration", str(duration)]
    if log_dir is not None:
        cmd += ["--log-dir", str(log_dir)]
    if seed is not None:
        cmd += ["--seed", str(seed)]
    if signing_key is not None:
        cmd += ["--signing-key", str(signing_key)]
    for s in sets:
        cmd += ["--set", s]
    return cmd


@dataclass
class SimHandle:
    proc: ManagedProcess
    api: MavClient
    gcs: MavClient | None
    log_dir: Path
    heartbeat: object = None
    clients: list = field(default_factory=list)

    def stop(self, timeout: float = 10.0) -> int:
        rc = self.proc.stop(timeout)
        for c in self.clients:
            c.close()
        return rc

    def summary(self) -> dict:
        import json
        return json.loads((self.log_dir / "summary.json").read_text())


def start_sim(group: ProcessGroup, log_dir: Path, *, gcs: bool = True, wait: bool = True,
              heartbeat_timeout: float = 60.0, signing_key_bytes: bytes | None = None, **kw) -> SimHandle:
    """Start ``fc-sim`` with an API client (and a GCS client) listening on free ports; wait for the
    first heartbeat on the API link (raises with the sim's stderr if none comes)."""
    api = MavClient(signing_key=signing_key_bytes)
    g = MavClient(signing_key=signing_key_bytes) if gcs else None
    log_dir = Path(log_dir)
    cmd = sim_command(api.port, g.port if g else None, log_dir=log_dir, **kw)
    proc = group.start(cmd, "fc-sim")
    h = SimHandle(proc, api, g, log_dir, clients=[c for c in (api, g) if c is not None])
    if wait:
        hb = api.wait_heartbeat(heartbeat_timeout)
        if hb is None:
            proc.stop()
            raise RuntimeError(f"fc-sim sent no heartbeat within {heartbeat_timeout} s:\n{proc.stderr_text()[-3000:]}")
        h.heartbeat = hb
        if g is not None:
            g.wait_heartbeat(10.0)
    return h


_ = math
