"""Suite-wide policy, whichever folder a test lives in.

Some tests skip on a developer machine that lacks what they need: a container engine (``docker``),
Ray (``ray``), the MAVSDK client (``mavsdk``), MAVProxy (``mavproxy``), a PX4 or ArduPilot SITL build (``sitl``). Under CI
(``CI=true``, set by .ci/run) a skipped ``docker``, ``ray``, ``mavsdk`` or ``mavproxy`` test is a failure: CI
installs what they need, and a skip there would hide that the test never ran. SITL builds are not
part of the project and CI has none: ``sitl`` tests skip with their reason, under CI too, unless
``FC_REQUIRE_SITL=1`` (``make test-sitl``) makes their skips failures as well. The report keeps
the skip's reason."""
from __future__ import annotations

import os

import pytest

MUST_RUN_IN_CI = ("docker", "ray", "mavsdk", "mavproxy")
MUST_RUN_WITH_REQUIRE_SITL = ("sitl",)


def _flag(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() in ("1", "true", "yes")


def _skip_reason(rep) -> str:
    lr = rep.longrepr
    if isinstance(lr, tuple) and len(lr) == 3:
        return str(lr[2])
    return str(lr)


def _must_run(item) -> tuple[str, str] | None:
    """(the mark, who requires it) when a skip of ``item`` is a failure here, else None."""
    if _flag("FC_REQUIRE_SITL"):
        for m in MUST_RUN_WITH_REQUIRE_SITL:
            if item.get_closest_marker(m) is not None:
                return m, "FC_REQUIRE_SITL=1"
    if _flag("CI"):
        for m in MUST_RUN_IN_CI:
            if item.get_closest_marker(m) is not None:
                return m, "under CI (CI=true)"
    return None


# innermost of the report wrappers (trylast), so that pytest-rerunfailures sees the failure this makes
# of a skip and, its only_rerun filter not matching a missing build, does not re-run it
@pytest.hookimpl(hookwrapper=True, trylast=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    if not rep.skipped or hasattr(rep, "wasxfail"):
        return
    must = _must_run(item)
    if must is None:
        return
    mark, who = must
    rep.outcome = "failed"
    rep.longrepr = f"skipped {who}, but a test marked '{mark}' must run there: {_skip_reason(rep)}"
    # a skip raised by a fixture or a skipif mark happens at setup: pytest reports it as an error at
    # setup, a skip in the test's body as a failure; either fails the run


@pytest.fixture(autouse=True)
def _state_files_in_the_test(tmp_path_factory, monkeypatch):
    """What a daemon keeps between runs (its state file, XDG_STATE_HOME) goes to a folder of the
    test's own, never to the user's home (nor to another test's): the processes a test starts
    inherit it (fc_testbed's process groups give each group its own as well)."""
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path_factory.mktemp("xdg-state")))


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
