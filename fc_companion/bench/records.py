"""What writing the records through after every control tick costs (``fc-companion bench``).

The daemon flushes ``flight.csv`` and ``flight.tlog`` after each control tick (runtime/loop.py: a
SIGKILL loses at most the last tick). Measured here in one run, side by side: the daemon's tick
(the real controller, the records open on a real file system, the setpoint and the state written
to the tlog) with the flush after it and without (the buffers then written only when they fill,
64 KB), in alternating blocks of ticks so that the machine's load falls on both alike; and the
flush alone. The autopilot is the testbed's fake (no sockets: the tick's own work only)."""
from __future__ import annotations

import logging
import tempfile
import time
from pathlib import Path

from ..analysis import indices
from .report import Figure

log = logging.getLogger(__name__)

__all__ = ["run_records_bench", "records_figures"]


def _daemon(log_dir: Path):
    from fc_common.schema import load_mapping
    from fc_testbed.fake_autopilot import FakeAutopilot, FakeClock, FakeTransport
    from ..config import CompanionConfig
    from ..daemon import Daemon
    from ..link import MavLink
    cfg = load_mapping(CompanionConfig, {
        "trajectory": {"kind": "hover", "duration_s": 3600.0, "hover": {"pos_m": [0, 0, 1]}},
        "loop": {"rate_hz": 100, "calibrate_timer_s": 0.0},
        "mission": {"ready_hold_s": 0.0, "on_airborne": "engage", "state_file": "none"}}, "(bench)")
    ap, clock = FakeAutopilot(), FakeClock()
    link = MavLink("udpin:fake", cfg.link.source_system, cfg.link.source_component, "", clock=clock,
                   transport=FakeTransport(ap))
    d = Daemon(cfg, link=link, clock=clock)
    d.open_records(log_dir)
    return d, ap, clock


def _step(d, ap, clock) -> None:
    clock.advance(0.01)
    ap.t_ms += 10
    if ap.t_ms % 500 == 0 or ap.t_ms == 10:
        ap.heartbeat()
        ap.status()
    ap.odometry(ap.t_ms, (0.0, 0.0, 1.0))


def run_records_bench(blocks: int = 20, block_ticks: int = 100, log_dir: Path | None = None) -> dict:
    """``blocks`` pairs of ``block_ticks`` control ticks each, flush on then off (then off then on:
    the order alternates); µs per tick."""
    from ..daemon import Phase
    with tempfile.TemporaryDirectory(prefix="fc-records-bench-") as tmp:
        d, ap, clock = _daemon(Path(log_dir or tmp))
        for _ in range(3000):                         # up to flying (the controller built on a thread)
            _step(d, ap, clock)
            d.tick(clock())
            if d.phase == Phase.FLY and d.controller is not None and d.stats.ticks > 200:
                break
            if d.phase != Phase.FLY:
                time.sleep(0.001)
        if d.phase != Phase.FLY:
            raise RuntimeError(f"the bench's daemon is not flying ({d.phase.value}): {d.exit_reason}")
        on, off, flush = [], [], []
        pc = time.perf_counter_ns
        for b in range(blocks):
            for flushing in ((True, False) if b % 2 == 0 else (False, True)):
                for _ in range(block_ticks):
                    _step(d, ap, clock)
                    t0 = pc()
                    d.tick(clock())
                    if flushing:
                        t1 = pc()
                        d.flush()
                        t2 = pc()
                        flush.append((t2 - t1) / 1e3)
                        on.append((t2 - t0) / 1e3)
                    else:
                        off.append((pc() - t0) / 1e3)
        size = sum(p.stat().st_size for p in Path(log_dir or tmp).iterdir() if p.is_file())
        ticks = d.stats.ticks
        d.close()
    s_on, s_off, s_fl = indices.timing_stats(on), indices.timing_stats(off), indices.timing_stats(flush)
    return {"tick_flush_on_us": s_on, "tick_flush_off_us": s_off, "flush_us": s_fl,
            "added_median_us": s_on["median"] - s_off["median"],
            "added_fraction_of_tick": (s_on["median"] - s_off["median"]) / s_off["median"],
            "bytes_per_tick": size / max(1, ticks), "ticks": len(on) + len(off)}


def records_figures(res: dict) -> list[Figure]:
    on, off, fl = res["tick_flush_on_us"], res["tick_flush_off_us"], res["flush_us"]
    return [
        Figure("records.tick_flush_off_us.median", "control tick, records buffered (no flush), median",
               off["median"], "us", note=f"p99 {off['p99']:.0f} us"),
        Figure("records.tick_flush_on_us.median", "control tick + write-through flush, median", on["median"], "us",
               note=f"p99 {on['p99']:.0f} us"),
        Figure("records.flush_us.median", "  the flush alone (flight.csv + flight.tlog), median", fl["median"], "us",
               "<=", 50, note=f"p99 {fl['p99']:.0f} us, {res['bytes_per_tick']:.0f} B a tick"),
        Figure("records.flush_us.p99", "  the flush alone, p99 (a 100 Hz tick is 10 000 us)", fl["p99"], "us",
               "<=", 500),
    ]
