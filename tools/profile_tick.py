"""Where a tick's time goes: the daemon and the bundled sim profiled in the flights the bench measures.

    python tools/profile_tick.py realtime --out DIR [--rate 100] [--seconds 20] [--profiler py-spy|cprofile]
    python tools/profile_tick.py lockstep --out DIR [--target daemon|sim]     # the 50 s paper scenario over UDP
    python tools/profile_tick.py sim --out DIR [--seconds 30]                 # the sim alone vs a minimal responder
    python tools/profile_tick.py summary FILE.txt                             # a py-spy raw profile summarised
    python tools/profile_tick.py realtime --profiler none --daemon-prefix 'taskset -c 0' --sim-prefix 'taskset -c 1'

``realtime``: fc-sim (configs/sim_paper.yaml in real time, its API link streaming PX4's onboard set)
and ``fc-companion run`` (torque mode, a hover, ``--rate``) as processes, the daemon under the
profiler. ``lockstep``: the same pair in lockstep on the paper scenario. ``sim``: ``fc-sim --lockstep``
(rigid body, 1 kHz, PX4's onboard stream set on its API link) against ``fc_sim.bench.responder``, the
sim under the profiler. py-spy (a separate install: ``python3 -m venv /tmp/pyspy && /tmp/pyspy/bin/pip
install py-spy``; ``--py-spy PATH``) samples the process without slowing it much and writes its raw
collapsed stacks; the summary gives each part of the loop as a share of the loop's samples (inclusive)
and the leaf functions that took most. cProfile (stdlib) writes ``.prof`` (``python -m pstats``); it
slows small functions several times, so its shares are of calls, not of time.
"""
from __future__ import annotations

import argparse
import collections
import json
import os
import shlex
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# the parts of a tick reported (inclusive shares of the loop's samples), by the frame's function name
DAEMON_PARTS = [
    ("Daemon.tick", "the whole tick"),
    ("Daemon._receive", "  receive: drain the socket, parse, the vehicle view"),
    ("UdpTransport.recv_all", "    recvmsg (+ ancillary stamps)"),
    ("MavLink.receive", "    the link: fast path, parser, counters, tlog"),
    ("VehicleView.handle", "    the vehicle view's handlers"),
    ("Daemon.control", "  control: the setpoint"),
    ("_run_controller", "    the controller's update"),
    ("Output.send", "    encode and send"),
    ("UdpTransport.send", "      sendto"),
    ("Records.tick", "    records (CSV row, history, CPU mark)"),
    ("Daemon._housekeeping", "  housekeeping: heartbeat, mission step, params, commands"),
    ("MissionCore.step", "    the mission's step"),
    ("Daemon.flush", "flush (CSV + tlog write-through)"),
    ("collect", "gc.collect(0)"),
    ("MavLink.wait", "wait (select)"),
]
SIM_PARTS = [
    ("SimServer.advance", "advance: firmware + plant (numba) and the mode machine"),
    ("Streams.publish_due", "publish the due streams"),
    ("Streams.build", "  build (encode) the frames"),
    ("Links.send", "  send them (sendto + tlog)"),
    ("SimServer.truth_row", "truth CSV row"),
    ("Receiver.handle_datagram", "the echo and other datagrams"),
    ("Receiver.poll", "wait for datagrams (select + handling)"),
    ("SimServer._maybe_flush", "log flushes"),
]


def _frame_name(frame: str) -> str:
    return frame.split(" (", 1)[0]


def summarise(path: Path, loop_fn: str, parts: list[tuple[str, str]], top: int = 25) -> str:
    """Shares of the samples inside ``loop_fn`` (the flight's loop) of each part, and the leaves."""
    incl = collections.Counter()
    leaf = collections.Counter()
    total = 0
    for line in path.read_text().splitlines():
        stack, _, n = line.rpartition(" ")
        if not stack or not n.isdigit():
            continue
        frames = [_frame_name(f) for f in stack.split(";")]
        hit = [j for j, f in enumerate(frames) if f == loop_fn or f.endswith("." + loop_fn)]
        if not hit:
            continue
        n = int(n)
        total += n
        i = hit[0]
        inner = frames[i:]
        for name in set(inner):
            incl[name] += n
        leaf[inner[-1] if len(inner) > 1 else loop_fn] += n
    if not total:
        return f"{path}: no samples inside {loop_fn}"
    lines = [f"{path.name}: {total} samples inside {loop_fn} (inclusive shares of them)"]
    for fn, label in parts:
        hits = sum(v for k, v in incl.items() if k == fn or k.endswith("." + fn) or k.endswith(fn))
        lines.append(f"  {100.0 * hits / total:5.1f} %  {label}  [{fn}]")
    lines.append("  leaf functions (self):")
    for fn, n in leaf.most_common(top):
        lines.append(f"  {100.0 * n / total:5.1f} %  {fn}")
    return "\n".join(lines)


def _profiled(cmd: list[str], out: Path, tag: str, profiler: str, py_spy: str, rate: int) -> list[str]:
    if profiler == "none":
        return cmd
    if profiler == "timer":                 # the daemon's parts timed (tools/tick_timer.py)
        os.environ["FC_TICK_TIMES"] = str(out / f"{tag}_times.json")
        assert cmd[1:3] == ["-m", "fc_companion.cli"]
        return [cmd[0], str(ROOT / "tools" / "tick_timer.py")] + cmd[3:]
    if profiler == "cprofile":
        assert cmd[1] == "-m"
        return [cmd[0], "-m", "cProfile", "-o", str(out / f"{tag}.prof")] + cmd[1:]
    return [py_spy, "record", "--nonblocking", "-r", str(rate), "-f", "raw", "-o", str(out / f"{tag}.txt"), "--"] + cmd


def _hover(tmp: Path, seconds: float) -> str:
    p = tmp / f"hover_{seconds:g}.yaml"
    p.write_text(f"kind: hover\nduration_s: {seconds}\nhover: {{pos_m: [0.0, 0.5, 0.5]}}\n")
    return str(p)


def run_pair(out: Path, lockstep: bool, target: str, profiler: str, py_spy: str, rate_hz: float, seconds: float,
             sample_rate: int, daemon_sets: tuple[str, ...] = (), daemon_prefix: tuple[str, ...] = (),
             sim_prefix: tuple[str, ...] = ()) -> dict:
    from fc_common.net import free_udp_ports
    from fc_common.paths import bundled_config
    from fc_testbed.harness import sim_command, warm_sim_kernels
    from fc_testbed.pair import daemon_command
    warm_sim_kernels()
    out.mkdir(parents=True, exist_ok=True)
    api, gcs = free_udp_ports(2)
    extra = [] if lockstep else ["--trajectory", _hover(out, seconds), "--rate", str(rate_hz)]
    for kv in daemon_sets:
        extra += ["--set", kv]
    dcmd = daemon_command(api, out, mode="torque", lockstep=lockstep, config=bundled_config("companion.yaml"),
                          extra=extra, log_level="warning", json_path=out / "summary.json")
    scmd = sim_command(api, gcs, config=bundled_config("sim_paper.yaml"), lockstep=lockstep, log_dir=out / "sim",
                       log_level="warning")
    tag = f"{'lockstep' if lockstep else 'realtime'}_{target}"
    if target == "daemon":
        dcmd = _profiled(dcmd, out, tag, profiler, py_spy, sample_rate)
    else:
        scmd = _profiled(scmd, out, tag, profiler, py_spy, sample_rate)
    dcmd, scmd = [*daemon_prefix, *dcmd], [*sim_prefix, *scmd]      # e.g. taskset -c 0, chrt -b 0
    env = dict(os.environ, MAVLINK20="1")
    t0 = time.monotonic()
    with open(out / "daemon.log", "w") as dlog, open(out / "sim.log", "w") as slog:
        # each in a process group of its own, stopped by SIGINT to the group: py-spy then writes its
        # profile and the process it runs stops too (a SIGTERM to py-spy alone left the sim running)
        d = subprocess.Popen(dcmd, stdout=subprocess.DEVNULL, stderr=dlog, env=env, start_new_session=True)
        s = subprocess.Popen(scmd, stdout=slog, stderr=slog, env=env, start_new_session=True)
        try:
            d.wait(timeout=240)
        finally:
            for p in (s, d):
                try:
                    os.killpg(p.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
            for p in (s, d):
                try:
                    p.wait(20)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait()
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    lp = summary.get("loop", {})
    fl = summary.get("flight", {})
    res = {"wall_s": time.monotonic() - t0, "daemon_exit": d.returncode, "ticks": lp.get("ticks"),
           "processing_us": lp.get("processing_us"), "state_age_at_send_us": lp.get("state_age_at_send_us"),
           "cpu_per_tick_us": lp.get("cpu_per_tick_us"), "flight_s": fl.get("t_end_s"), "flight_wall_s": fl.get("wall_s")}
    times = out / f"{tag}_times.json"
    if times.exists():
        t = json.loads(times.read_text())
        res["parts_us"] = {k: f"median {v['median_us']:.1f}  p90 {v['p90_us']:.1f}  calls {v['calls']}  "
                                f"total {v['total_ms']:.0f} ms" for k, v in t.items()}
    prof = out / f"{tag}.txt"
    if prof.exists():
        if target == "daemon":
            loop = "_run_lockstep" if lockstep else "_run_real_time"
            res["profile"] = summarise(prof, loop, DAEMON_PARTS)
        else:
            res["profile"] = summarise(prof, "_run_lockstep" if lockstep else "_run_realtime", SIM_PARTS)
    return res


def run_sim_alone(out: Path, profiler: str, py_spy: str, seconds: float, sample_rate: int) -> dict:
    from fc_common.net import free_udp_ports
    from fc_testbed.harness import warm_sim_kernels
    from fc_sim.firmware import Autopilot
    from fc_sim.plant import PlantConfig
    warm_sim_kernels()
    out.mkdir(parents=True, exist_ok=True)
    hover = Autopilot(PlantConfig(model="rigid_body")).hover_thrust
    api, gcs = free_udp_ports(2)
    n_steps = int(round(seconds * 100))
    env = dict(os.environ, MAVLINK20="1")
    resp = subprocess.Popen([sys.executable, "-m", "fc_sim.bench", "_responder", str(api), str(n_steps), "10",
                             repr(hover)], stdout=subprocess.PIPE, text=True, env=env)
    time.sleep(0.3)
    cmd = [sys.executable, "-m", "fc_sim.cli", "--lockstep", "--duration", str(seconds), "--log-dir", str(out / "sim"),
           "--link", f"api=127.0.0.1:{api}", "--link", f"gcs=127.0.0.1:{gcs}", "--log-level", "warning",
           "--set", "plant.model=rigid_body", "--set", "start.airborne=true", "--set", "start.pos_m=[0,0,2]",
           "--set", "lockstep.default_period_s=0.01"]
    cmd = _profiled(cmd, out, "sim_alone", profiler, py_spy, sample_rate)
    subprocess.run(cmd, env=env, capture_output=True, timeout=600)
    resp.communicate(timeout=30)
    s = json.loads((out / "sim" / "summary.json").read_text())
    ls = s["lockstep_stats"]
    res = {"real_time_factor": ls.get("real_time_factor"), "us_per_period": 1e6 * ls["wall_s"] / max(1, ls["periods"])}
    prof = out / "sim_alone.txt"
    if prof.exists():
        res["profile"] = summarise(prof, "_run_lockstep", SIM_PARTS)
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("realtime", "lockstep", "sim", "summary"))
    ap.add_argument("file", nargs="?", help="summary: a py-spy raw profile")
    ap.add_argument("--out", default=None)
    ap.add_argument("--target", choices=("daemon", "sim"), default="daemon")
    ap.add_argument("--profiler", choices=("py-spy", "cprofile", "timer", "none"), default="py-spy")
    ap.add_argument("--py-spy", default=os.environ.get("PY_SPY", "/tmp/pyspy/bin/py-spy"))
    ap.add_argument("--rate", type=float, default=100.0, help="realtime: the control rate, Hz")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--sample-rate", type=int, default=1000, help="py-spy samples per second")
    ap.add_argument("--loop", default="_run_real_time", help="summary: the loop function")
    ap.add_argument("--set", action="append", default=[], help="the daemon's --set KEY=VALUE (repeatable)")
    ap.add_argument("--daemon-prefix", default="", help="a command line the daemon runs under, e.g. 'taskset -c 0'")
    ap.add_argument("--sim-prefix", default="", help="a command line the sim runs under, e.g. 'taskset -c 1'")
    a = ap.parse_args(argv)
    if a.what == "summary":
        parts = SIM_PARTS if "sim" in a.loop or a.loop == "_run_realtime" else DAEMON_PARTS
        print(summarise(Path(a.file), a.loop, parts))
        return 0
    out = Path(a.out or tempfile.mkdtemp(prefix="fc-profile-"))
    if a.what == "sim":
        res = run_sim_alone(out, a.profiler, a.py_spy, a.seconds, a.sample_rate)
    else:
        res = run_pair(out, a.what == "lockstep", a.target, a.profiler, a.py_spy, a.rate, a.seconds, a.sample_rate,
                       tuple(a.set), tuple(shlex.split(a.daemon_prefix)), tuple(shlex.split(a.sim_prefix)))
    prof = res.pop("profile", None)
    print(json.dumps(res, indent=1, default=float))
    if prof:
        print(prof)
    return 0


if __name__ == "__main__":
    sys.exit(main())
