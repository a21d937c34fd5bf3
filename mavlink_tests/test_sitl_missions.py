"""The daemon flies the real autopilots from a cold boot (started at the same moment, as on a
vehicle): ground start → take-off → hover → the 4 m square at 1 m/s → land → disarm, exit 0, in
attitude and in rates mode, on PX4 SIH and on ArduPilot Copter SITL, faster than real time (the
daemon on the autopilot's clock). Behaviour is asserted — the mission completed, the modes in order
on the autopilot's own clock, a sanity bound on the square; flight-quality figures come from
``fc-companion bench --sitl``. The parameters the daemon wrote at start (ArduPilot: MAV_GCS_SYSID,
FS_GCS_ENABLE, GUID_OPTIONS) are read back from the autopilot after its exit: put back.

Every ArduPilot row is flown on fc-sim's ArduPilot personality too (``ardupilot_personality``:
configs/ardupilot_sitl.yaml unchanged but for the connection; no build, so in CI)."""
from __future__ import annotations

import json

import pytest

from mavlink_tests.markers import REFLOWN_ON_PX4_SENSOR_LOSS, sitl_targets
from fc_companion.bench.sitl import flight_figures
from fc_testbed.sitl_flight import mode_sequence, params_put_back, start_mission

# the rows on a build are marked sitl and pinned to the sitl xdist group (markers.sitl_targets)
pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300), REFLOWN_ON_PX4_SENSOR_LOSS]
# the parameters the ArduPilot profile writes at start (profile.set_params) and must put back
SET_AT_START = {"px4": set(), "ardupilot": {"MAV_GCS_SYSID", "FS_GCS_ENABLE"}}

# the nominal speed-up of each mode (halved on a busy machine: sitl.load_speedup): a stall of the
# daemon at 5x is 5x longer in the autopilot's time, and in rates mode the held rate command
# integrates through it (attitude mode holds an attitude): rates at 2x (at 3x PX4's rates flight left
# the envelope — tilt 1.10 rad — in 1 of 3 suite runs on an idle machine, 2026-12-17). (PX4 SIH's
# sensor loss at arming, once blamed on lower speed-ups, is the tone alarm's: docs/limits.md.)
SPEEDUP = {("px4", "attitude"): 5.0, ("ardupilot", "attitude"): 5.0, ("px4", "rates"): 2.0,
           ("ardupilot", "rates"): 2.0}
# (PX4 shows AUTO.LOITER between its take-off and OFFBOARD for well under a second at 5x: a watcher
# sampling 1 Hz heartbeats of the autopilot's clock on a busy machine may not see it)
EXPECTED = {"px4": ["AUTO.LOITER", "AUTO.TAKEOFF", "OFFBOARD", "AUTO.LAND"],
            "ardupilot": ["STABILIZE", "GUIDED_NOGPS", "LAND"]}


@sitl_targets("px4", "ardupilot")
@pytest.mark.parametrize("mode", ["attitude", "rates"])
def test_mission_from_cold_boot(sitl, autopilot, mode, record_property):
    m = start_mission(sitl, autopilot, f"{autopilot}-{mode}", mode=mode, speedup=SPEEDUP[(autopilot, mode)],
                      adapt_to_load=True).wait(240)
    speedup = m.speedup
    assert m.rc == 0 and m.summary.get("reason") == "mission flown; landed", m.explain()
    seq = mode_sequence(m.modes())
    # the autopilot's modes in order, as its ground station saw them (its own clock)
    it = iter(seq)
    assert all(any(s == e for s in it) for e in EXPECTED[autopilot]), (seq, m.explain())
    armed = [armed for _b, _mode, armed in m.modes()]
    assert armed[-1] is False and True in armed, m.modes()
    f = flight_figures(m)
    record_property("figures", json.dumps(f, default=str))
    record_property("speedup", speedup)
    record_property("speedup_why", m.speedup_why)
    print(f"\n{autopilot} {mode} x{speedup:g}:", json.dumps(f, default=str))
    assert f["square"]["rms_m"] < 1.0 and f["hover"]["rms_m"] < 1.0, f      # sanity, not quality
    # what the daemon changed at start, put back at its exit (read from the autopilot, still up)
    back = params_put_back(m)
    record_property("params_put_back", json.dumps(back))
    print(f"{autopilot} {mode}: parameters put back {back}")
    assert SET_AT_START[autopilot] <= set(back), (back, m.explain())
    assert all(v["put_back"] and v["now"] == v["original"] for v in back.values()), (back, m.explain())
