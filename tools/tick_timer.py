"""``fc-companion run`` with the parts of its tick timed (perf_counter_ns around each), for
tools/profile_tick.py ``--profiler timer``: the median and p90 wall µs of each part per call, and
beside each (``PART (thread CPU)``) the thread's CPU time in it: a part whose wall time is far above
its CPU time waited or was preempted. Written to ``$FC_TICK_TIMES`` (JSON) at exit. Wraps methods of
the daemon's classes, so each part costs its own time plus ~1 µs of the wrapper."""
from __future__ import annotations

import atexit
import functools
import json
import os
import sys
import time

PARTS = {
    "fc_companion.daemon:Daemon": ["tick", "_receive", "control", "_housekeeping", "flush", "_run_controller",
                                   "_check_jump", "drain"],
    "fc_companion.link:MavLink": ["receive", "send_actuator_controls", "send_attitude_target", "_tlog"],
    "fc_companion.link:UdpTransport": ["recv_all", "send"],
    "fc_companion.vehicle:VehicleView": ["handle"],
    "fc_companion.runtime.records:Records": ["tick", "_cpu_mark"],
    "fc_companion.runtime.output:Output": ["send"],
    "fc_companion.runtime.mission.core:MissionCore": ["step"],
    "fc_common.fastmav:FastDecoder": ["decode"],
}
TIMES: dict[str, list[int]] = {}


def _wrap(name, fn):
    ns = TIMES.setdefault(name, [])
    cpu_ns = TIMES.setdefault(name + " (thread CPU)", [])
    perf, cpu = time.perf_counter_ns, time.thread_time_ns

    @functools.wraps(fn)
    def w(*a, **kw):
        c0 = cpu()
        t0 = perf()
        try:
            return fn(*a, **kw)
        finally:
            ns.append(perf() - t0)
            cpu_ns.append(cpu() - c0)
    return w


def _dump():
    out = {}
    for name, ns in TIMES.items():
        if not ns:
            continue
        v = sorted(ns)
        n = len(v)
        out[name] = {"calls": n, "median_us": v[n // 2] / 1e3, "p90_us": v[int(0.9 * n)] / 1e3,
                     "total_ms": sum(v) / 1e6}
    path = os.environ.get("FC_TICK_TIMES")
    if path:
        with open(path, "w") as f:
            json.dump(out, f, indent=1)


def main() -> None:
    import importlib
    for spec, methods in PARTS.items():
        mod, cls = spec.split(":")
        c = getattr(importlib.import_module(mod), cls)
        for m in methods:
            if hasattr(c, m):
                setattr(c, m, _wrap(f"{cls}.{m}", getattr(c, m)))
    atexit.register(_dump)
    from fc_companion.cli import main as cli_main
    sys.argv = ["fc-companion"] + sys.argv[1:]
    sys.exit(cli_main())


if __name__ == "__main__":
    main()
