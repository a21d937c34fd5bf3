"""Records of a flight: every control tick in ``flight.csv`` (and in memory for the summary), the
loop's timing samples, and the flight part of the summary. A row is one format operation (a
commanded tick's numbers as ``%.17g``: each reads back to the float logged; csv.writer for a row
with a text it would quote).

Timing figures of a control tick (µs, wall clock):
* ``state_age_at_send``: from the arrival of the state used (the kernel's receive stamp) to the
  setpoint leaving: what the autopilot's state had aged when our answer to it went out;
* ``processing``: from the tick's start to the setpoint leaving (our own work);
* ``lateness``: from what triggered the tick (a state's arrival, or the fallback deadline when no
  state came) to the tick's start (wake-up delay).

CPU time per tick (µs, ``cpu_per_tick_us`` in the loop summary): the process's CPU time, every thread
of it (``getrusage(RUSAGE_SELF)``: user and system), from the first recorded tick of the flight to
the last, over the ticks between them; beside it the wall time per tick over the same stretch (the
period, when the loop holds its rate). The CPU is read once per recorded tick, after its setpoint
left (one ``getrusage``, outside ``processing``); children's CPU (``RUSAGE_CHILDREN``: the children
waited for, none in a flight) is read at the first tick and when the summary is made.
"""
from __future__ import annotations

import csv
import os
import resource
import threading
import time
from pathlib import Path

from ..datatypes import CHANNELS

CSV_COLUMNS = (["t_s", "stamp_ms", "phase", "mode", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s",
                "phi_rad", "theta_rad", "psi_rad", "p_rad_s", "q_rad_s", "r_rad_s",
                "x_ref_m", "y_ref_m", "z_ref_m", "vx_ref_m_s", "vy_ref_m_s", "vz_ref_m_s", "psi_ref_rad",
                "thrust_n", "thrust_norm", "phi_cmd_rad", "theta_cmd_rad", "psi_cmd_rad",
                "p_cmd_rad_s", "q_cmd_rad_s", "r_cmd_rad_s", "tau_phi_nm", "tau_theta_nm", "tau_psi_nm"]
               + [f"e_{c}" for c in CHANNELS] + [f"s_{c}" for c in CHANNELS]
               + [f"k_{c}" for c in CHANNELS] + [f"lam_{c}" for c in CHANNELS]
               + ["mpc_status", "lateness_us", "compute_us", "state_age_us", "autopilot_s", "segment"])
# One row of flight.csv in one format operation, where csv.writer (excel dialect) would quote no
# field: the texts that could (the autopilot's mode label, the trajectory's segment) are checked,
# ours never need it. A commanded tick's numbers as %.17g: every float reads back to the same float
# (it round-trips) and costs 25 µs a row of 59 floats here against 35 µs for repr's shortest form
# (csv.writer's own: 52 µs); a level-hover row as str (= repr); anything else by csv.writer.
_TEXT_COLUMNS = frozenset(("stamp_ms", "phase", "mode", "mpc_status", "segment"))
_CSV_LINE = ",".join(["%s"] * len(CSV_COLUMNS)) + "\r\n"
_CMD_LINE = ",".join("%s" if c in _TEXT_COLUMNS else "%.17g" for c in CSV_COLUMNS) + "\r\n"


def _needs_quoting(text) -> bool:
    return not isinstance(text, str) or any(c in text for c in ',"\r\n')


class Records:
    def __init__(self):
        self.csv = None
        self._csv_file = None
        self.history: list[tuple] = []
        self.track: list[tuple] = []           # (t, pos, ref pos) of every flight tick
        self.lateness_us: list[float] = []
        self.compute_us: list[float] = []
        self.state_age_us: list[float] = []
        self.bare_lateness_us: list[float] = []
        self.cpu_ticks = 0                     # recorded ticks with a CPU reading
        self._cpu_first: tuple | None = None   # (monotonic s, rusage self, rusage children, threads)
        self._cpu_last: tuple | None = None    # (monotonic s, rusage self)
        self._plain: set = {""}                # strings seen that csv.writer would not quote

    def open(self, log_dir: str | Path) -> None:
        d = Path(log_dir)
        d.mkdir(parents=True, exist_ok=True)
        self._csv_file = open(d / "flight.csv", "w", newline="", buffering=1 << 16)  # noqa: SIM115
        self.csv = csv.writer(self._csv_file)
        self.csv.writerow(CSV_COLUMNS)
        self._write = self._csv_file.write

    def tick(self, t: float, sample, phase: str, mode: str, ref, cmd, thrust_norm: float,
             lateness_s: float, compute_s: float, state_age_s: float | None, autopilot_s: float,
             segment: str, new_state: bool) -> None:
        """One control tick of the flight (FLY or STALE)."""
        st = sample.state
        self.track.append((t, st.pos_m, ref.pos_m))
        self.lateness_us.append(lateness_s * 1e6)
        self.compute_us.append(compute_s * 1e6)
        if state_age_s is not None and new_state:
            self.state_age_us.append(state_age_s * 1e6)
        if cmd is not None:
            d = cmd.diag
            self.history.append((t, st.pos_m, ref.pos_m, st.euler_rad, cmd.attitude_rad, d.error, cmd.thrust_n,
                                 cmd.torque_nm, cmd.ang_acc_rad_s2, d.s, d.k, d.lam))
        self._cpu_mark()
        if self.csv is None:
            return
        age = "" if state_age_s is None else state_age_s * 1e6
        tail = (lateness_s * 1e6, compute_s * 1e6, age, autopilot_s, segment)
        if cmd is not None:
            d = cmd.diag
            row = (t, sample.stamp_ms, phase, mode, *st.pos_m, *st.vel_m_s, *st.euler_rad,
                   *st.body_rate_rad_s, *ref.pos_m, *ref.vel_m_s, ref.yaw_rad, cmd.thrust_n,
                   thrust_norm, *cmd.attitude_rad, *cmd.body_rate_rad_s, *cmd.torque_nm,
                   *d.error, *d.s, *d.k, *d.lam, d.mpc_status, *tail)
            line = _CMD_LINE
        else:
            row = (t, sample.stamp_ms, phase, mode, *st.pos_m, *st.vel_m_s, *st.euler_rad,
                   *st.body_rate_rad_s, *ref.pos_m, *ref.vel_m_s, ref.yaw_rad, "", thrust_norm,
                   *([""] * 9), *([""] * 24), "level_hover", *tail)
            line = _CSV_LINE
        plain = self._plain
        if mode not in plain or segment not in plain:
            if _needs_quoting(mode) or _needs_quoting(segment):
                self.csv.writerow(row)
                return
            plain.update((mode, segment))
        try:
            text = line % row
        except TypeError:                      # a text (or None) where a number goes: csv.writer's
            self.csv.writerow(row)
            return
        self._write(text)

    def _cpu_mark(self) -> None:
        """The process's CPU time now (all threads), after this tick's setpoint left."""
        now = (time.monotonic(), resource.getrusage(resource.RUSAGE_SELF))
        self.cpu_ticks += 1
        if self._cpu_first is None:
            self._cpu_first = now + (resource.getrusage(resource.RUSAGE_CHILDREN), _threads())
        self._cpu_last = now

    def cpu_per_tick(self) -> dict | None:
        """CPU and wall time per tick over the recorded ticks (µs): from the first tick's reading to
        the last one's, divided by the ticks between them; None before two ticks."""
        first, last = self._cpu_first, self._cpu_last
        n = self.cpu_ticks - 1
        if first is None or last is None or n < 1:
            return None
        children = resource.getrusage(resource.RUSAGE_CHILDREN)
        user = last[1].ru_utime - first[1].ru_utime
        system = last[1].ru_stime - first[1].ru_stime
        kids = (children.ru_utime - first[2].ru_utime) + (children.ru_stime - first[2].ru_stime)
        wall = last[0] - first[0]
        per = lambda x: x / n * 1e6  # noqa: E731
        return {"total": per(user + system + kids), "user": per(user), "system": per(system),
                "children": per(kids), "wall_per_tick_us": per(wall), "ticks": n,
                "cpu_s": user + system + kids, "wall_s": wall,
                "cpu_fraction": (user + system + kids) / wall if wall > 0 else None,
                "threads": max(first[3], _threads())}

    def flush(self) -> None:
        if self._csv_file is not None:
            self._csv_file.flush()

    def close(self) -> None:
        if self._csv_file is not None:
            self._csv_file.close()
            self._csv_file = None
            self.csv = None

    def flight_summary(self, wall_s: float | None) -> dict | None:
        import numpy as np                    # (numpy and the indices: not before the first heartbeat)
        from ..analysis import indices
        if not self.history:
            if not self.track:
                return None
            # no controller commands (output mode position: the autopilot's own controller flew)
            t = np.asarray([x[0] for x in self.track])
            e = np.linalg.norm(np.asarray([x[1] for x in self.track]) - np.asarray([x[2] for x in self.track]), axis=1)
            return {"ticks": int(t.size), "t_end_s": float(t[-1]), "wall_s": wall_s,
                    "position_error_rms_m": float(np.sqrt(np.mean(e ** 2))), "position_error_max_m": float(np.max(e))}
        cols = list(zip(*self.history))
        t = np.asarray(cols[0])
        err = np.asarray(cols[5])
        thr = np.asarray(cols[6])
        tq = np.asarray(cols[7])
        errors = {n: err[:, i] for i, n in enumerate(indices.STATES)}
        signals = {"U": thr, "tau_phi": tq[:, 0], "tau_theta": tq[:, 1], "tau_psi": tq[:, 2]}
        pos_err = np.linalg.norm(np.asarray(cols[1]) - np.asarray(cols[2]), axis=1)
        return {"ticks": int(t.size), "t_end_s": float(t[-1]), "wall_s": wall_s,
                "whole_run": indices.tracking_indices(t, errors, signals),
                "window_0_40": indices.tracking_indices(t, errors, signals, 0.0, 40.0),
                "max_abs_error": {n: float(np.max(np.abs(err[:, i]))) for i, n in enumerate(indices.STATES)},
                "position_error_rms_m": float(np.sqrt(np.mean(pos_err ** 2))),
                "position_error_max_m": float(np.max(pos_err))}

    def loop_summary(self) -> dict:
        from ..analysis import indices
        return {"lateness_us": indices.timing_stats(self.lateness_us),
                "bare_timer_lateness_us": indices.timing_stats(self.bare_lateness_us),
                "compute_us": indices.timing_stats(self.compute_us),
                "processing_us": indices.timing_stats(self.compute_us),
                "state_age_at_send_us": indices.timing_stats(self.state_age_us),
                "state_to_setpoint_us": indices.timing_stats(self.state_age_us),
                "cpu_per_tick_us": self.cpu_per_tick()}


def _threads() -> int:
    """The process's threads, native ones included (Linux: /proc/self/task), else Python's."""
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return threading.active_count()
