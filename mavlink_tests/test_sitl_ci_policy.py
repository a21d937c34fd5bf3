"""The suite-wide skip policy of the root conftest.py, checked by running pytest on a scratch suite
in a subprocess with the real conftest.py copied beside it:

- under CI=true a skipped test marked docker, ray or mavsdk fails (with the skip's reason); a sitl
  test stays a skip (CI has no autopilot builds: they are not part of the project);
- under FC_REQUIRE_SITL=1 (``make test-sitl``) a skipped sitl test fails;
- elsewhere every skip stays a skip."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT_CONFTEST = Path(__file__).resolve().parents[1] / "conftest.py"

SUITE = textwrap.dedent('''
    import pytest

    @pytest.fixture
    def missing_build():
        pytest.skip("PX4_SITL_DIR is not set")

    @pytest.mark.sitl
    def test_sitl_skips_in_body():
        pytest.skip("no ArduPilot build here")

    @pytest.mark.sitl
    def test_sitl_skips_in_fixture(missing_build):
        pass

    @pytest.mark.docker
    @pytest.mark.skipif(True, reason="podman not installed")
    def test_docker_skipif():
        pass

    @pytest.mark.mavsdk
    def test_mavsdk_importorskip():
        pytest.importorskip("no_such_mavsdk_client_module", reason="mavsdk missing here")

    @pytest.mark.ray
    def test_ray_runs():
        assert True

    def test_plain_skip():
        pytest.skip("an ordinary skip")

    @pytest.mark.sitl
    @pytest.mark.xfail(reason="known", strict=False)
    def test_sitl_xfail():
        assert False
''')


def _run(tmp_path, **flags):
    d = tmp_path / ("_".join(f"{k}{v}" for k, v in flags.items()) or "dev")
    d.mkdir()
    shutil.copy(ROOT_CONFTEST, d / "conftest.py")
    (d / "test_scratch.py").write_text(SUITE)
    (d / "pytest.ini").write_text("[pytest]\nmarkers =\n    sitl: x\n    docker: x\n    ray: x\n    mavsdk: x\n")
    env = {k: v for k, v in os.environ.items() if k not in ("CI", "FC_REQUIRE_SITL")}
    env.update(flags)
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rA", "-p", "no:cacheprovider", "-p", "no:randomly",
                        str(d)], cwd=d, env=env, capture_output=True, text=True, timeout=120)
    return r.returncode, r.stdout + r.stderr


def _summary(out: str) -> str:
    return out.split("short test summary")[-1]


@pytest.mark.timeout(120)
def test_skips_stay_skips_on_a_developer_machine(tmp_path):
    rc, out = _run(tmp_path)
    assert rc == 0, out
    assert "5 skipped" in out and "1 passed" in out and "1 xfailed" in out, out


@pytest.mark.timeout(120)
def test_under_ci_docker_ray_mavsdk_skips_fail_and_sitl_skips_stay(tmp_path):
    rc, out = _run(tmp_path, CI="true")
    assert rc == 1, out
    s = _summary(out)
    assert "test_docker_skipif" in s and "test_mavsdk_importorskip" in s, out
    assert "podman not installed" in out and "mavsdk missing here" in out and "must run there" in out
    # the docker skip comes from a skipif mark, at setup: an error there; the mavsdk one a failure
    assert "1 failed" in out and "1 error" in out, out
    # the SITL tests skip with their reasons, under CI too
    assert "test_sitl_skips_in_body" not in [ln for ln in s.splitlines() if ln.startswith("FAILED")]
    assert "no ArduPilot build here" in out and "PX4_SITL_DIR is not set" in out
    assert "3 skipped" in out and "1 xfailed" in out and "1 passed" in out, out


@pytest.mark.timeout(120)
def test_require_sitl_makes_sitl_skips_fail(tmp_path):
    rc, out = _run(tmp_path, FC_REQUIRE_SITL="1")
    assert rc == 1, out
    s = _summary(out)
    failed = [ln for ln in s.splitlines() if ln.startswith(("FAILED", "ERROR"))]
    assert len(failed) == 2 and all("test_sitl_skips_in" in ln for ln in failed), out
    assert "1 failed" in out and "1 error" in out, out      # the body's skip, the fixture's skip
    assert "FC_REQUIRE_SITL=1" in out and "no ArduPilot build here" in out and "PX4_SITL_DIR is not set" in out
    # docker / mavsdk skips are CI's rule, not this one's; an xfail stays an xfail
    assert "3 skipped" in out and "1 xfailed" in out and "1 passed" in out, out


# ---------------------------------------------------------------- the ArduPilot personality's rows
MARKS_PLUGIN = textwrap.dedent('''
    import json, os

    def pytest_collection_finish(session):
        out = {}
        for it in session.items:
            groups = [m.args[0] if m.args else m.kwargs.get("name") for m in it.iter_markers("xdist_group")]
            skips = [m.kwargs.get("reason", "") for m in it.iter_markers("skip")]
            out[it.nodeid] = {"marks": sorted({m.name for m in it.iter_markers()}), "groups": groups, "skips": skips}
        with open(os.environ["FC_MARKS_OUT"], "w") as f:
            json.dump(out, f)
''')
# the build tests flying ArduPilot that are not rows of a parametrised test, and their personality twin
TWINS = {"test_sitl_boot.py::test_px4_twice_and_ardupilot_boot_cold_in_parallel_and_stop_cleanly":
         "test_sitl_boot.py::test_ardupilot_personality_boots_cold_twice_in_parallel_and_stops_cleanly"
         "[ardupilot_personality]"}
# what the personality cannot fly (skipped there with the documented difference as the reason)
PERSONALITY_SKIPS = {"test_sitl_serial.py": "UDP only"}


@pytest.mark.timeout(120)
def test_every_ardupilot_sitl_row_has_an_unmarked_personality_twin(tmp_path):
    """The ArduPilot SITL tests (test_sitl_*.py) also fly fc-sim's ArduPilot personality: each build
    row (id ``ardupilot``, marked ``sitl``, in the ``sitl`` xdist group) has an ``ardupilot_personality``
    twin that is neither (CI runs it), skipped only where a documented difference says why."""
    import json
    here = Path(__file__).resolve().parent
    (tmp_path / "marks_plugin.py").write_text(MARKS_PLUGIN)
    out = tmp_path / "marks.json"
    env = {**os.environ, "FC_MARKS_OUT": str(out),
           "PYTHONPATH": os.pathsep.join([str(tmp_path), str(here.parent), os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider",
                        "-p", "marks_plugin", *sorted(str(p) for p in here.glob("test_sitl_*.py"))],
                       cwd=here.parent, env=env, capture_output=True, text=True, timeout=100)
    assert r.returncode == 0, r.stdout + r.stderr
    items = {k.split("mavlink_tests/", 1)[-1]: v for k, v in json.loads(out.read_text()).items()}
    build = {k: v for k, v in items.items() if "sitl" in v["marks"]}
    personality = {k: v for k, v in items.items() if k.endswith("ardupilot_personality]")}
    assert personality, sorted(items)
    for k, v in personality.items():
        assert "sitl" not in v["marks"] and "sitl" not in v["groups"], (k, v)
        want = next((why for f, why in PERSONALITY_SKIPS.items() if k.startswith(f)), None)
        if want is None:
            assert not v["skips"], (k, v)
        else:
            assert v["skips"] and all(want in s and s.startswith("ArduPilot personality: ") for s in v["skips"]), (k, v)
    ardupilot_rows = [k for k in build if k.endswith("ardupilot]") or k in TWINS]
    assert ardupilot_rows, sorted(build)
    for k in ardupilot_rows:
        assert "sitl" in build[k]["groups"], (k, build[k])
        twin = TWINS.get(k) or k[: -len("ardupilot]")] + "ardupilot_personality]"
        assert twin in personality, (k, twin, sorted(personality))
