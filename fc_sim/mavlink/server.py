"""The SITL process (PX4's ``mavlink`` module and its main loop): the firmware (``fc_sim.firmware``)
and the MAVLink edge wired together, and the two loops that drive them.

Parts: ``links`` (sockets, peers, sending, STATUSTEXT), ``streams`` (telemetry builders and their
schedule), ``receiver`` (setpoints, commands, stream requests), ``parameters`` (PARAM_*), ``logs``
(sim.tlog, truth.csv, and summary.json written at the end).

Time: sim time is the firmware's plant-step counter. Real time: the plant is advanced to
``speedup × (monotonic − t0)`` whenever a datagram arrives and at every scheduled event (a stream
due, a truth-log row, at least every 10 ms). Lockstep: publish the state stamped with sim time, wait
for the echo on the API link, process everything that arrived in arrival order, advance one period.
"""
from __future__ import annotations

import json
import logging
import math
import signal
import time
from collections import Counter
from pathlib import Path

from fc_sim.config import LinkConfig, SimConfig
from fc_sim.firmware import SEV_NOTICE
from fc_sim.mavlink.links import Links, open_link
from fc_sim.mavlink.logs import TLog, TruthLog
from fc_sim.mavlink.parameters import param_type
from fc_sim.mavlink.personality import personality_of
from fc_sim.mavlink.streams import CAPABILITIES, VERSION

__all__ = ["SimServer", "VERSION", "CAPABILITIES"]

_log = logging.getLogger(__name__)


class SimServer:
    """The SITL process: links + firmware + records (see the module docstring)."""

    param_type = staticmethod(param_type)

    def __init__(self, cfg: SimConfig, *, lockstep: bool = False, speedup: float = 1.0,
                 duration_s: float | None = None, log_dir: str | Path | None = None,
                 signing_key: bytes | None = None, links: tuple[LinkConfig, ...] | None = None):
        self.cfg = cfg
        self.lockstep = lockstep
        self.speedup = float(speedup)
        self.duration_s = duration_s
        self.personality = personality_of(cfg)
        if lockstep and not self.personality.supports_lockstep:
            raise ValueError(f"--lockstep: the {self.personality.name} personality runs in real time only")
        self.ap = self.personality.make_autopilot(cfg)
        self.step_us = self.ap.step_us
        self.counters: Counter[str] = Counter()
        self._running = True
        self.boot_unix_us = int(time.time() * 1e6)
        self.signing_key = signing_key
        opened = [open_link(i, lc, cfg, signing_key) for i, lc in enumerate(links if links is not None else cfg.links)]
        self.links = Links(opened, self.ap, self.boot_unix_us, self.counters, cfg.statustext_interval_s)
        self.api = self.links.api
        self.streams, self.parameters, self.receiver = self.personality.make_edge(
            cfg, self.ap, self.links, self.counters, self._for_us, lockstep=lockstep, boot_unix_us=self.boot_unix_us)
        # records
        self.log_dir = Path(log_dir) if log_dir else None
        self.tlog = None
        self.truth = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            if cfg.log.tlog:
                self.tlog = self.links.tlog = TLog(self.log_dir / "sim.tlog")
            self.truth = TruthLog(self.log_dir / "truth.csv", self.ap)
        self.truth_every_steps = max(1, int(round(cfg.plant.rate_hz / cfg.log.truth_rate_hz)))
        # lockstep bookkeeping
        self.ls = {"periods": 0, "echoes": 0, "missed_steps": 0, "announces": 0, "wall_s": 0.0,
                   "sim_s": 0.0, "first_echo_wall": None}
        self._ever_echoed = False
        self._wall0 = time.monotonic()
        self._last_flush = self._wall0
        for ln in self.links.all:
            _log.info("link %s: local %s:%d -> %s:%d", ln.role, *ln.local, ln.cfg.remote_host, ln.cfg.remote_port)

    def _for_us(self, tsys: int, tcomp: int | None) -> bool:
        return tsys in (0, self.cfg.system_id) and (tcomp is None or tcomp in (0, self.cfg.component_id))

    def statustext(self, severity: int, text: str, key: str | None = None) -> None:
        self.links.statustext(severity, text, key)

    # ------------------------------------------------------------ stepping
    def _after_advance(self) -> None:
        for sev, text in self.ap.pop_events():
            self.statustext(sev, text)
        self.personality.after_advance(self)

    def advance(self, n: int) -> None:
        self.ap.advance(n)
        self._after_advance()

    def truth_row(self) -> None:
        if self.truth is not None:
            self.truth.record(self.ap)

    def _maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last_flush >= self.cfg.log.flush_interval_s:
            self._last_flush = now
            if self.tlog is not None:
                self.tlog.flush()
            if self.truth is not None:
                self.truth.flush()

    def _done(self) -> bool:
        return self.duration_s is not None and self.ap.t_s >= self.duration_s - 1e-12

    def stop(self) -> None:
        """Ask the loop to end (signal-safe)."""
        self._running = False
        self.links.wake()

    def run(self) -> dict:
        """Run until --duration, SIGTERM/SIGINT or ``stop()``; returns the summary."""
        self._wall0 = time.monotonic()
        old = {}
        for sig in (signal.SIGTERM, signal.SIGINT):
            try:
                old[sig] = signal.signal(sig, lambda *_: self.stop())
            except ValueError:              # not the main thread
                pass
        try:
            self.streams.publish_due()
            self.truth_row()
            if self.lockstep:
                self._run_lockstep()
            else:
                self._run_realtime()
        finally:
            for sig, h in old.items():
                signal.signal(sig, h)
            summary = self.close()
        return summary

    def _run_realtime(self) -> None:
        ap = self.ap
        streams, rx = self.streams, self.receiver
        dt = ap.dt_s
        k_wall0 = ap.k
        t0 = time.monotonic()
        scale = self.speedup / dt
        max_chunk = max(1, int(round(0.01 / dt)))
        next_truth = ap.k + self.truth_every_steps
        while self._running and not self._done():
            k = ap.k
            due_k = math.ceil(streams.next_due_us() / self.step_us - 1e-9)
            k_event = min(max(due_k, k + 1), next_truth, k + max_chunk)
            if self.duration_s is not None:
                k_event = min(k_event, int(math.ceil(self.duration_s / dt - 1e-9)))
            wall_event = t0 + (k_event - k_wall0) / scale
            wait = wall_event - time.monotonic()
            if wait > 0:
                ready = self.links.wait_readable(wait)
                if ready:
                    # bring the plant to "now" first: a datagram takes effect at the sim time it arrived
                    k_now = k_wall0 + int((time.monotonic() - t0) * scale)
                    if k_now > ap.k:
                        self.advance(min(k_now, k_event) - ap.k)
                    for ln in ready:
                        rx.drain(ln)
                    if ap.k < k_event:
                        continue
                    # a stall put "now" at or past the event: publish it at its own step, not one later
                    # (continuing would re-plan from k + 1 and stamp a due stream a step or two late)
            if k_event > ap.k:
                self.advance(k_event - ap.k)
            self._process_pending()
            if ap.k >= next_truth:
                self.truth_row()
                next_truth += self.truth_every_steps
            streams.publish_due()
            self._maybe_flush()

    def _process_pending(self) -> None:
        """Datagrams that came while advancing: handled at the current sim time."""
        for ln in self.links.all:
            self.receiver.drain(ln)

    def _run_lockstep(self) -> None:
        ap = self.ap
        cfg = self.cfg.lockstep
        announce_iv = 1.0 / cfg.announce_hz
        degraded = False
        spin_s = cfg.spin_us * 1e-6
        api = self.api
        api_sock = api.sock if api is not None else None
        links = self.links.all
        others = [ln for ln in links if ln is not api]
        streams, rx = self.streams, self.receiver
        send, build = self.links.send, streams.build
        if api_sock is None:
            spin_s = 0.0
        lockstep_wall0 = None
        lockstep_cpu0 = 0.0
        while self._running and not self._done():
            n = streams.lockstep_period_steps()
            rx.stamp_us = ap.now_us
            rx.released = False
            state_id = streams.state_msgid()
            if api is not None and api.streams[state_id].interval_us <= 0:
                # neither state message enabled: the lockstep state is ODOMETRY anyway
                send(api, build(api, 331))
            t_wait0 = time.monotonic()
            last_announce = t_wait0
            timeout = cfg.timeout_s if not degraded else n * self.step_us * 1e-6 / max(self.speedup, 1e-9)
            while self._running and not rx.released:
                now = time.monotonic()
                if not self._ever_echoed:
                    if now - last_announce >= announce_iv:
                        last_announce = now
                        self.ls["announces"] += 1
                        # the client may choose its state stream (and so the period) before its first echo
                        state_id = streams.state_msgid()
                        n = streams.lockstep_period_steps()
                        for ln in links:
                            send(ln, build(ln, 0))
                        if api is not None:
                            send(api, build(api, state_id))
                    rx.poll(max(0.0, last_announce + announce_iv - now))
                    continue
                remaining = t_wait0 + timeout - now
                if remaining <= 0:
                    break
                if now < t_wait0 + spin_s:
                    # busy-poll the API socket briefly: a blocking wake-up costs 50-90 µs on this kind of
                    # (virtual) machine, a spinning receiver sees the echo in ~20 µs
                    try:
                        data, addr = api_sock.recvfrom(8192)
                    except BlockingIOError:
                        continue
                    except OSError as exc:
                        self.counters["recv_error." + type(exc).__name__] += 1
                        continue
                    rx.handle_datagram(api, data, addr)
                    if rx.released:
                        for ln in others:           # whatever else arrived meanwhile, before advancing
                            rx.drain(ln)
                    continue
                rx.poll(remaining)
            if not self._running:
                break
            if rx.released:
                self.ls["echoes"] += 1
                degraded = False
                if not self._ever_echoed:
                    self._ever_echoed = True
                    lockstep_wall0 = time.monotonic()
                    lockstep_cpu0 = time.process_time()
                    self.ls["first_echo_sim_s"] = ap.t_s
                    _log.info("lockstep: first echo at t=%.3f s", ap.t_s)
            else:
                self.ls["missed_steps"] += 1
                degraded = True
            self.advance(n)
            self.ls["periods"] += 1
            streams.publish_lockstep_state()     # the state first: the client computes while we
            streams.publish_due()                # send the rest and log
            self.truth_row()
            self._maybe_flush()
        if lockstep_wall0 is not None:
            self.ls["wall_s"] = time.monotonic() - lockstep_wall0
            self.ls["cpu_s"] = time.process_time() - lockstep_cpu0
            self.ls["sim_s"] = ap.t_s - self.ls.get("first_echo_sim_s", 0.0)

    # ------------------------------------------------------------ shutdown
    def summary(self) -> dict:
        ap = self.ap
        c = ap.commander
        pe = Counter()
        for ln in self.links.all:
            for k, v in ln.parser.errors.items():
                pe[f"datagram.{k}"] += v
        counters = dict(sorted((self.counters + pe).items()))
        wall = time.monotonic() - self._wall0
        ls = dict(self.ls)
        if ls.get("wall_s"):
            ls["real_time_factor"] = ls["sim_s"] / ls["wall_s"]
        return {
            "name": self.cfg.name, "plant": self.cfg.plant.model, "lockstep": self.lockstep,
            "speedup": self.speedup, "sim_time_s": ap.t_s, "steps": ap.k, "wall_time_s": wall,
            "frames_sent": self.links.sent, "frames_received": self.receiver.received,
            "datagrams": sum(ln.parser.datagrams for ln in self.links.all),
            "refusals": counters, "lockstep_stats": ls if self.lockstep else None,
            "personality": self.personality.name,
            "final": {"mode": ap.mode_label, "armed": c.armed, "crashed": c.crashed,
                      "landed_state": c.landed_state, "pos_ned_m": list(self.streams.state()[0])},
            "links": [{"role": ln.role, "local": list(ln.local), "peers": [list(p) for p in ln.peers]}
                      for ln in self.links.all],
            "truth_rows": self.truth.rows if self.truth is not None else 0,
            "max_thrust_n": ap.max_thrust_n, "hover_thrust": ap.hover_thrust,
        }

    def close(self) -> dict:
        s = self.summary()
        refused = {k: v for k, v in s["refusals"].items() if not k.startswith("command_result.")}
        text = "Refusals: " + (", ".join(f"{k}={v}" for k, v in refused.items()) or "none")
        self.statustext(SEV_NOTICE, text)
        _log.info("summary: %s", json.dumps(s["refusals"]))
        if self.tlog is not None:
            self.tlog.close()
        if self.truth is not None:
            self.truth.close()
        if self.log_dir is not None:
            (self.log_dir / "summary.json").write_text(json.dumps(s, indent=2, default=float) + "\n")
        self.links.close()
        return s
