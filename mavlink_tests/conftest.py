"""Fixtures of the end-to-end tests: a process group torn down after every test (every process a test
starts is killed and reaped, even on failure) and a one-time numba warm-up, so that no test pays
the first compilation of the sim's kernels inside its time bound."""
from __future__ import annotations

import subprocess
import sys

import pytest

from mavlink_tests.harness import REPO, ProcessGroup


@pytest.fixture(scope="session")
def numba_warm():
    """Compile (or load) the sim's numba kernels once per session, outside the tests' timeouts."""
    subprocess.run([sys.executable, "-m", "sim.warmup"], cwd=str(REPO), check=True, timeout=600)
    return True


@pytest.fixture
def procs(tmp_path, numba_warm):
    group = ProcessGroup(tmp_path / "procs")
    try:
        yield group
    finally:
        group.stop_all()
