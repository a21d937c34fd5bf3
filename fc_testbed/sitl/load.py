"""The machine's load policy of the SITL flights: the CPU pressure (PSI), whether the machine is busy,
and the speed-up a SITL flight runs at on it."""
from __future__ import annotations

import os
from pathlib import Path

# CPU pressure (/proc/pressure/cpu "some": the share of time in which some runnable task waited for a
# core) at or above which a SITL flight runs at half its nominal speed-up: over the last minute, or
# over the last 10 s. Measured 2026-12-17 on this 2-core machine, sampled every 5 s: the suite on two
# workers alone 7–60 % over 10 s, at most 39 % over 60 s; beside two busy loops at least 66 % over
# 10 s, 55 % over 60 s (with 5x flights then losing heartbeats, 3x rates flights leaving the envelope)
BUSY_CPU_PRESSURE_60S = 0.45
BUSY_CPU_PRESSURE_10S = 0.75


def cpu_pressure() -> dict[str, float] | None:
    """/proc/pressure/cpu "some" averages as fractions, {"avg10", "avg60"} (None without PSI)."""
    try:
        for line in Path("/proc/pressure/cpu").read_text().splitlines():
            if line.startswith("some "):
                out = {}
                for kv in line.split()[1:]:
                    k, _, v = kv.partition("=")
                    if k in ("avg10", "avg60"):
                        out[k] = float(v) / 100.0
                return out if len(out) == 2 else None
    except (OSError, ValueError):
        return None
    return None


def machine_busy(p60: float = BUSY_CPU_PRESSURE_60S, p10: float = BUSY_CPU_PRESSURE_10S) -> tuple[bool, str]:
    """Whether the CPU is contended (CPU pressure ≥ ``p60`` over 60 s or ≥ ``p10`` over 10 s, by
    default 45 % and 75 %; without PSI, a load above 1.5 per core), and the figures that say so."""
    p = cpu_pressure()
    if p is not None:
        busy = p["avg60"] >= p60 or p["avg10"] >= p10
        return busy, f"CPU pressure {p['avg60']:.0%} over 60 s, {p['avg10']:.0%} over 10 s"
    per_core = os.getloadavg()[0] / (os.cpu_count() or 1)
    return per_core >= 1.5, f"load {per_core:.2f} per core (1 min)"


def load_speedup(nominal: float, p60: float = BUSY_CPU_PRESSURE_60S,
                 p10: float = BUSY_CPU_PRESSURE_10S) -> tuple[float, str]:
    """The speed-up a SITL flight runs at, and why: ``nominal`` on a machine with cores to spare,
    half of it (at least 1) when the CPU is contended — a SITL at a speed-up needs that many times
    its real-time CPU, and starved it goes silent in bursts that its speed-up multiplies on its own
    clock (beside two busy loops at 5x: heartbeats 3–4 s apart in autopilot time). ``p60`` / ``p10``:
    the pressures that make the machine busy (``machine_busy``). ``FC_SITL_SPEEDUP`` forces a value."""
    forced = os.environ.get("FC_SITL_SPEEDUP")
    if forced:
        return float(forced), "FC_SITL_SPEEDUP"
    busy, why = machine_busy(p60, p10)
    if busy:
        return max(1.0, nominal / 2.0), f"{why}: busy, half the nominal {nominal:g}x"
    return nominal, why
