"""The daemon flies the real autopilots from a cold boot (started at the same moment, as on a
vehicle): ground start → take-off → hover → the 4 m square at 1 m/s → land → disarm, exit 0, in
attitude and in rates mode, on PX4 SIH and on ArduPilot Copter SITL, faster than real time (the
daemon on the autopilot's clock). Behaviour is asserted — the mission completed, the modes in order
on the autopilot's own clock, a sanity bound on the square; flight-quality figures come from
``fc-companion bench --sitl``."""
from __future__ import annotations

import json

import pytest

from mavlink_tests.sitl_flight import figures, mode_sequence, start_mission

pytestmark = [pytest.mark.sitl, pytest.mark.e2e, pytest.mark.timeout(300)]

SPEEDUP = {"px4": 5.0, "ardupilot": 5.0}
EXPECTED = {"px4": ["AUTO.LOITER", "AUTO.TAKEOFF", "AUTO.LOITER", "OFFBOARD", "AUTO.LAND"],
            "ardupilot": ["STABILIZE", "GUIDED_NOGPS", "LAND"]}


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
@pytest.mark.parametrize("mode", ["attitude", "rates"])
def test_mission_from_cold_boot(sitl, autopilot, mode, record_property):
    m = start_mission(sitl, autopilot, f"{autopilot}-{mode}", mode=mode, speedup=SPEEDUP[autopilot]).wait(240)
    assert m.rc == 0 and m.summary.get("reason") == "mission flown; landed", m.explain()
    seq = mode_sequence(m.modes())
    # the autopilot's modes in order, as its ground station saw them (its own clock)
    it = iter(seq)
    assert all(any(s == e for s in it) for e in EXPECTED[autopilot]), (seq, m.explain())
    armed = [armed for _b, _mode, armed in m.modes()]
    assert armed[-1] is False and True in armed, m.modes()
    f = figures(m)
    record_property("figures", json.dumps(f, default=str))
    print(f"\n{autopilot} {mode} x{SPEEDUP[autopilot]:g}:", json.dumps(f, default=str))
    assert f["square"]["rms_m"] < 1.0 and f["hover"]["rms_m"] < 1.0, f      # sanity, not quality
