"""Suite-wide policy, whichever folder a test lives in.

Under CI (``CI=true``, set by .ci/run) a test marked ``sitl``, ``docker`` or ``ray`` that is skipped
is a failure: those tests skip on a developer machine that lacks the SITL builds, a container engine
or Ray, but CI has them, and a skip there would hide that the test never ran. The report keeps the
skip's reason."""
from __future__ import annotations

import os

import pytest

MUST_RUN_IN_CI = ("sitl", "docker", "ray")


def _skip_reason(rep) -> str:
    lr = rep.longrepr
    if isinstance(lr, tuple) and len(lr) == 3:
        return str(lr[2])
    return str(lr)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    if not rep.skipped or hasattr(rep, "wasxfail"):
        return
    if os.environ.get("CI", "").strip().lower() != "true":
        return
    marks = [m for m in MUST_RUN_IN_CI if item.get_closest_marker(m) is not None]
    if not marks:
        return
    rep.outcome = "failed"
    rep.longrepr = (f"skipped under CI (CI=true), but a test marked '{marks[0]}' must run there: "
                    f"{_skip_reason(rep)}")
    # a skip raised by a fixture or a skipif mark happens at setup: report it as the test's failure
    # (pytest would call a failed setup an "error"); the test body is not run either way
    rep.when = "call"


@pytest.hookimpl(trylast=True)          # after -k / -m deselected what will not run
def pytest_collection_modifyitems(session, config, items):
    """The image build of the docker tests takes minutes (mmdebstrap, pip inside, the kernels'
    warm-up), mostly waiting on the network and the disk: it starts in the background as soon as
    the tests are collected, and the docker tests run last, by when it is (nearly) done."""
    docker = [it for it in items if it.get_closest_marker("docker") is not None]
    if not docker or config.option.collectonly:
        return
    items[:] = [it for it in items if it.get_closest_marker("docker") is None] + docker
    start = getattr(docker[0].module, "start_background_build", None)
    if start is not None:
        start(config)


def pytest_sessionfinish(session, exitstatus):
    """A background build still running when the session ends (interrupted) is stopped with it."""
    import sys
    mod = sys.modules.get("test_docker")
    stop = getattr(mod, "stop_background_build", None)
    if stop is not None:
        stop()
