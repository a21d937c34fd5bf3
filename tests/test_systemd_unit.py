"""The example systemd unit (docs/fc-companion.service) restarts what a restart can fix and never
what it cannot: its RestartPreventExitStatus is the daemon's configuration and refusal codes."""
from __future__ import annotations

import configparser
from pathlib import Path

from fc_companion.runtime.mission import EXIT_ABORTED, EXIT_CONFIG, EXIT_OK, EXIT_REFUSED

UNIT = Path(__file__).resolve().parent.parent / "docs" / "fc-companion.service"


def test_restart_policy_matches_the_exit_codes():
    cp = configparser.ConfigParser(strict=False, interpolation=None)
    cp.optionxform = str
    cp.read_string(UNIT.read_text())
    svc = cp["Service"]
    assert svc["Restart"] == "on-failure"                       # 0 (flown, stopped) is not restarted
    prevent = {int(x) for x in svc["RestartPreventExitStatus"].split()}
    assert prevent == {EXIT_CONFIG, EXIT_REFUSED}
    assert EXIT_ABORTED not in prevent and EXIT_OK == 0
    assert "fc-companion run" in svc["ExecStart"] and svc["KillSignal"] == "SIGTERM"
