"""The suite-wide CI policy of the root conftest.py: under CI=true a skipped test marked sitl, docker
or ray fails (with the skip's reason); elsewhere it stays a skip. Checked by running pytest on a
scratch suite in a subprocess with the real conftest.py copied beside it."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap

import pytest

from mavlink_tests.harness import REPO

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


def _run(tmp_path, ci: str | None):
    d = tmp_path / ("ci" if ci else "dev")
    d.mkdir()
    shutil.copy(REPO / "conftest.py", d / "conftest.py")
    (d / "test_scratch.py").write_text(SUITE)
    (d / "pytest.ini").write_text("[pytest]\nmarkers =\n    sitl: x\n    docker: x\n    ray: x\n")
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    if ci is not None:
        env["CI"] = ci
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rA", "-p", "no:cacheprovider", "-p", "no:randomly",
                        str(d)], cwd=d, env=env, capture_output=True, text=True, timeout=120)
    return r.returncode, r.stdout + r.stderr


@pytest.mark.timeout(120)
def test_skips_of_must_run_tests_fail_under_ci_only(tmp_path):
    rc, out = _run(tmp_path, None)
    assert rc == 0, out
    assert "4 skipped" in out and "1 passed" in out and "1 xfailed" in out, out
    rc, out = _run(tmp_path, "true")
    assert rc == 1, out
    assert "FAILED" in out and "test_sitl_skips_in_body" in out
    assert "test_sitl_skips_in_fixture" in out and "test_docker_skipif" in out
    assert "no ArduPilot build here" in out and "PX4_SITL_DIR is not set" in out and "podman not installed" in out
    assert "must run there" in out and "3 failed" in out and "error" not in out.lower().split("short test summary")[-1]
    # an unmarked skip and an xfail stay what they are
    assert "1 skipped" in out and "1 xfailed" in out and "1 passed" in out, out
