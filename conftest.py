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
