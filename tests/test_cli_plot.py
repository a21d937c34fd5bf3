"""fc-companion plot on a directory it cannot plot: exit 2, one line naming the path and the problem."""
from __future__ import annotations

import subprocess
import sys

import pytest


def _plot(*args):
    r = subprocess.run([sys.executable, "-m", "fc_companion.cli", "plot", *map(str, args)],
                       capture_output=True, text=True, timeout=60, env={"MAVLINK20": "1", "PATH": "/usr/bin:/bin"})
    return r.returncode, r.stdout, r.stderr.strip().splitlines()


@pytest.mark.parametrize("case", ["empty", "missing", "file", "bad_csv"])
def test_plot_refuses_with_one_line(tmp_path, case):
    d = tmp_path / "run"
    if case == "empty":
        d.mkdir()
        want = f"{d}: no flight.csv in this directory"
    elif case == "missing":
        want = f"{d}: no such directory"
    elif case == "file":
        d.write_text("x")
        want = f"{d}: not a directory"
    else:
        d.mkdir()
        (d / "flight.csv").write_text("t_s,x_m\n0.0,1.0\n")
        want = f"{d / 'flight.csv'}: not a readable flight CSV: missing column"
    rc, out, err = _plot(d)
    assert rc == 2 and out == ""
    assert len(err) == 1 and want in err[0], err
    assert not (d / "plots").exists()
