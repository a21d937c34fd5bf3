"""The package stands on its own: the wheel built from this checkout, installed into a fresh virtual
environment with nothing pointing back into the checkout, run from a folder outside it.

Checked there: every package imports from the new environment (not from the checkout), the four
commands answer ``--help``, the configurations ship with the package (a bundled profile, sim preset
and campaign spec found by name), a 2 s lockstep flight of fc-sim and fc-companion flown to
"mission flown; landed" with the packaged configs, and ``fc-companion bench --sitl`` runs from the
wheel (its harness, fc_testbed, is installed): with no builds it exits 1 naming each flight that
could not be flown.

Cost: the wheel's dependencies come from pip's cache (``make venv`` filled it), the sim's kernels
compile once in the new environment; about 1–2 minutes on the 2-core VM. Marked ``slow``."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("fc_companion", "fc_common", "fc_sim", "fc_linkem", "fc_testbed")

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900), pytest.mark.xdist_group("packaging")]


def _clean_env(venv: Path, **extra: str) -> dict:
    """An environment with nothing that points into the checkout: no PYTHONPATH, no config folder,
    no outer virtual environment; the new environment's bin first on PATH."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "VIRTUAL_ENV", "FC_COMPANION_CONFIG_DIR", "PYTHONHOME", "NUMBA_CACHE_DIR")
           and not v.startswith(str(REPO))}
    env["PATH"] = os.pathsep.join([str(venv / "bin")] + [p for p in os.environ.get("PATH", "").split(os.pathsep)
                                                          if p and not p.startswith(str(REPO))])
    env["MAVLINK20"] = "1"
    env.update(extra)
    return env


def _run(cmd, cwd: Path, env: dict, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def _ok(r: subprocess.CompletedProcess) -> str:
    assert r.returncode == 0, f"{' '.join(r.args)} exited {r.returncode}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(venv, an empty working folder outside the checkout): the wheel built and installed there."""
    root = tmp_path_factory.mktemp("wheel")
    assert not str(root).startswith(str(REPO))
    dist, venv, work = root / "dist", root / "venv", root / "work"
    work.mkdir()
    _ok(_run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", dist, REPO], root,
             dict(os.environ, PIP_DISABLE_PIP_VERSION_CHECK="1")))
    wheels = sorted(dist.glob("fc_companion-*.whl"))
    assert len(wheels) == 1, wheels
    _ok(_run([sys.executable, "-m", "venv", venv], root, _clean_env(venv)))
    # the exact pins of the lock, the dependencies from pip's cache; the project from the wheel only
    _ok(_run([venv / "bin" / "python", "-m", "pip", "install", "-q", "--disable-pip-version-check",
              "-c", REPO / "constraints.txt", wheels[0]], root, _clean_env(venv)))
    return venv, work


def test_every_package_imports_from_the_new_environment(installed):
    venv, work = installed
    code = ("import importlib, json; print(json.dumps({p: importlib.import_module(p).__file__ for p in "
            + repr(list(PACKAGES)) + "}))")
    import json
    files = json.loads(_ok(_run([venv / "bin" / "python", "-c", code], work, _clean_env(venv))).strip())
    for pkg, f in files.items():
        assert Path(f).resolve().is_relative_to(venv.resolve()), (pkg, f)
        assert not Path(f).resolve().is_relative_to(REPO), (pkg, f)
    # the configurations ship with it, outside any checkout
    out = _ok(_run([venv / "bin" / "python", "-c",
                    "from fc_common.paths import bundled_names, config_dir; print(config_dir()); "
                    "print('\\n'.join(bundled_names()))"], work, _clean_env(venv)))
    cfg_dir, *names = out.splitlines()
    assert Path(cfg_dir).resolve().is_relative_to(venv.resolve()), cfg_dir
    for name in ("paper.yaml", "companion.yaml", "px4.yaml", "ardupilot.yaml", "px4_sih.yaml", "ardupilot_sitl.yaml",
                 "sim.yaml", "sim_paper.yaml", "sim_px4.yaml", "tuning.yaml", "campaigns/paper_gusts.yaml"):
        assert name in names, (name, names)


@pytest.mark.parametrize("cmd", [("fc-companion", "--help"), ("fc-sim", "--help"), ("fc-companion", "bench", "--help"),
                                 ("fc-linkem", "--help")])
def test_commands_answer_help(installed, cmd):
    venv, work = installed
    out = _ok(_run([venv / "bin" / cmd[0], *cmd[1:]], work, _clean_env(venv), timeout=120))
    assert out.startswith("usage:"), out[:300]


def test_a_lockstep_flight_with_the_packaged_configs(installed):
    venv, work = installed
    env = _clean_env(venv)
    _ok(_run([venv / "bin" / "python", "-m", "fc_sim.warmup", "--quiet"], work, env))
    (work / "hover.yaml").write_text("kind: hover\nduration_s: 2.0\nhover: {pos_m: [0.0, 0.5, 0.5]}\n")
    import socket
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    api, gcs = (s.getsockname()[1] for s in socks)
    for s in socks:
        s.close()
    # a bundled preset by its name: no path into any checkout
    sim = subprocess.Popen([str(venv / "bin" / "fc-sim"), "--config", "sim_paper", "--lockstep",
                            "--link", f"api=127.0.0.1:{api}", "--link", f"gcs=127.0.0.1:{gcs}",
                            "--log-dir", str(work / "simlog"), "--log-level", "warning"],
                           cwd=work, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                           start_new_session=True)
    try:
        r = _run([venv / "bin" / "fc-companion", "--log-level", "warning", "run", "--connect", f"udpin:127.0.0.1:{api}",
                  "--mode", "torque", "--lockstep", "--trajectory", work / "hover.yaml", "--log-dir", work / "run",
                  "--describe"], work, env, timeout=120)
        assert r.returncode == 0 and "controller.kind" in r.stdout, r.stderr[-2000:]
        r = _run([venv / "bin" / "fc-companion", "--log-level", "warning", "run", "--connect", f"udpin:127.0.0.1:{api}",
                  "--mode", "torque", "--lockstep", "--trajectory", work / "hover.yaml", "--log-dir", work / "run"],
                 work, env, timeout=180)
    finally:
        if sim.poll() is None:
            os.killpg(sim.pid, signal.SIGTERM)
        sim_out = sim.communicate(timeout=30)[0]
    assert r.returncode == 0, f"daemon exit {r.returncode}:\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}\n--- sim\n{sim_out[-2000:]}"
    assert "mission: exit 0 - mission flown; landed" in r.stdout + r.stderr, (r.stdout[-2000:], r.stderr[-2000:])
    assert (work / "run" / "flight.csv").is_file() and (work / "simlog" / "truth.csv").is_file()


def test_bench_sitl_runs_from_the_wheel_and_names_what_it_could_not_fly(installed, tmp_path):
    venv, work = installed
    empty = tmp_path / "no-build"
    empty.mkdir()
    env = _clean_env(venv, PX4_SITL_DIR=str(empty), ARDUPILOT_SITL_DIR=str(empty))
    r = _run([venv / "bin" / "fc-companion", "bench", "--sitl", "--sitl-dir", tmp_path / "records", "--json",
              tmp_path / "sitl.json"], work, env, timeout=300)
    assert r.returncode == 1, (r.returncode, r.stdout[-2000:], r.stderr[-3000:])
    assert "ImportError" not in r.stderr and "ModuleNotFoundError" not in r.stderr, r.stderr[-3000:]
    # every flight of the bench named, with why it could not be flown
    for key in ("px4/mpfismc_bl", "ardupilot/mpfismc_bl", "ardupilot-wind/autopilot"):
        assert f"not measured: {key}: " in r.stderr, (key, r.stderr[-3000:])
    assert "missing bin/px4" in r.stderr and "missing bin/arducopter" in r.stderr, r.stderr[-3000:]
