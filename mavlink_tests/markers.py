"""Markers the SITL tests share (kept apart from sitl_flight.py, which the bench imports without pytest).

    sitl_build_marks()            the marks of a row flying a real build: ``sitl`` (skipped with the
                                  reason where no build is found, a failure under FC_REQUIRE_SITL=1)
                                  and the ``sitl`` xdist group (one worker flies the SITLs)
    sitl_targets(*autopilots)     the rows of a SITL test, ("autopilot", "sitl"): one per real build
                                  (id: the autopilot), and with "ardupilot" also a row flying fc-sim's
                                  ArduPilot personality (id ``ardupilot_personality``: ``sitl`` indirect
                                  = "personality", no build needed, so not marked ``sitl`` and not
                                  pinned to its group: it runs wherever the suite runs, CI included)
    sitl_kinds(...)               the same rows for a test of ArduPilot alone without an ``autopilot``
                                  argument: ``sitl`` only

``personality_skip``: the reason a row cannot be flown on the personality, naming the documented
difference (docs/sim_ardupilot.md) — the row is then skipped, the build's assertion unchanged."""
from __future__ import annotations

import pytest

from fc_testbed.sitl_flight import PX4_SENSOR_LOSS, PX4_SENSOR_LOSS_REFLIGHTS

# a test failing with the PX4-SITL-SENSOR-LOSS tag, and only such a failure, is flown again from a fresh boot
REFLOWN_ON_PX4_SENSOR_LOSS = pytest.mark.flaky(reruns=PX4_SENSOR_LOSS_REFLIGHTS, only_rerun=[PX4_SENSOR_LOSS])

PERSONALITY_ID = "ardupilot_personality"


def sitl_build_marks() -> tuple:
    """The marks of a row flying a real build (made when asked: this module is imported by scratch
    suites too, where an unregistered mark made at import would warn)."""
    return (pytest.mark.sitl, pytest.mark.xdist_group("sitl"))


def _personality_marks(personality_skip: str | None) -> tuple:
    return (pytest.mark.skip(reason=f"ArduPilot personality: {personality_skip}"),) if personality_skip else ()


def sitl_targets(*autopilots: str, personality_skip: str | None = None):
    """``@sitl_targets("px4", "ardupilot")``: parametrize ("autopilot", "sitl") over the real builds
    and fc-sim's ArduPilot personality (``autopilot`` "ardupilot" there too: the body is the same)."""
    rows = [pytest.param(ap, "build", id=ap, marks=sitl_build_marks()) for ap in autopilots]
    if "ardupilot" in autopilots:
        rows.append(pytest.param("ardupilot", "personality", id=PERSONALITY_ID,
                                 marks=_personality_marks(personality_skip)))
    return pytest.mark.parametrize(("autopilot", "sitl"), rows, indirect=["sitl"])


def sitl_kinds(personality_skip: str | None = None):
    """``@sitl_kinds(...)``: an ArduPilot test without an ``autopilot`` argument, on the build and on
    the personality (``sitl`` indirect)."""
    rows = [pytest.param("build", id="ardupilot", marks=sitl_build_marks()),
            pytest.param("personality", id=PERSONALITY_ID, marks=_personality_marks(personality_skip))]
    return pytest.mark.parametrize("sitl", rows, indirect=True)
