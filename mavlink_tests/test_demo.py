"""make demo's flight runner: a failed flight names the process that failed and why, in one line."""
from __future__ import annotations

from pathlib import Path

import pytest

from fc_companion.demo import failure_line, fly_mode, last_error_line

pytestmark = pytest.mark.e2e


def test_daemon_failure_is_one_line_naming_the_daemon(tmp_path, numba_warm):
    # a bad control rate: the daemon refuses its configuration (exit 2, no summary); the sim is stopped
    s = fly_mode("torque", tmp_path, True, 60.0, ("--rate", "-5"), plots=False)
    assert s["daemon_exit"] == 2
    assert s["sim_exit"] in (0, -15)               # stopped by the runner with SIGTERM (maybe still starting)
    line = s["failure"]
    assert "\n" not in line
    assert line.startswith("daemon exited 2: no summary; ")
    assert "--rate" in line and "configuration error" in line


def test_failure_line_blames_the_sim_when_it_died():
    log = ("2026-01-01 00:00:00,000 INFO    sim: starting\n"
           "2026-01-01 00:00:01,000 ERROR   sim: cannot open the links: [Errno 98] Address already in use\n"
           "[cache] index loaded from 'x'\n")
    s = {"daemon_exit": 1, "sim_exit": 1, "sim_died": True, "reason": "autopilot heartbeat never heard"}
    assert failure_line(s, log) == ("fc-sim exited 1: 2026-01-01 00:00:01,000 ERROR   sim: cannot open the "
                                    "links: [Errno 98] Address already in use")
    # the daemon's own reason, with the sim's lockstep counters when steps were missed
    s = {"daemon_exit": 1, "sim_exit": 0, "reason": "link lost; the autopilot is in AUTO.LOITER: yielding",
         "sim_lockstep": {"missed_steps": 112, "echoes": 1}}
    assert failure_line(s) == ("daemon exited 1: link lost; the autopilot is in AUTO.LOITER: yielding; "
                               "fc-sim lockstep: 112 missed steps, 1 echoes")
    assert failure_line({"daemon_exit": 0, "sim_exit": 0}) is None
    assert failure_line({"daemon_exit": None, "sim_exit": 0, "daemon_timeout": 180.0}).startswith(
        "the daemon did not finish within 180 s")
    assert last_error_line("Traceback (most recent call last):\n  File x\nValueError: bad\n") == "ValueError: bad"


def test_a_relative_out_folder_gets_the_daemon_summary(tmp_path, monkeypatch, numba_warm):
    # make demo passes out/demo, relative; the processes run in their own folder: the summary must
    # still land where the runner reads it (it once landed in out/demo/torque/out/demo/torque)
    monkeypatch.chdir(tmp_path)
    s = fly_mode("torque", Path("out/demo"), True, 120.0, plots=False)
    assert s["daemon_exit"] == 0 and "failure" not in s, s.get("failure")
    assert s["reason"] == "mission flown; landed" and s["flight"]["t_end_s"] > 40.0, s.get("reason")
    assert (tmp_path / "out/demo/torque/summary.json").is_file()
    assert not (tmp_path / "out/demo/torque/out").exists()
