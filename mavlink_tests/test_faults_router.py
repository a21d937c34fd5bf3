"""Behind a router: the state as fresh as the design assumes, or the daemon says why not.

* Behind the real MAVProxy (the PyPI package, as companions run it: ``--master`` the autopilot, one
  ``--out`` to the daemon, one to a ground station, ``--daemon --non-interactive``), with its defaults
  (``--streamrate 4``: REQUEST_DATA_STREAM ALL at 4 Hz on connecting and every 15 s) and with
  ``--streamrate -1`` (rates left alone), on each personality of the bundled sim: the mission (ground
  start, take-off, hover, the 4 m square, land) flies as direct. PX4 ignores REQUEST_DATA_STREAM; an
  autopilot with stream groups (ArduPilot: LOCAL_POSITION_NED drops to 4 Hz, ATTITUDE_QUATERNION,
  in no group, flows on) gets the daemon's warning naming the message and MAVProxy's stream request,
  and its rate back by asking again.
* A link that throttles LOCAL_POSITION_NED to 4 Hz while the attitude flows (fc-linkem
  ``--throttle``, what ArduPilot behind MAVProxy does when asking again cannot help): refused before
  arming (exit 1, nothing armed) when it starts so; handed back in flight (HOLD, the reason) when it
  begins in flight and stays; flown on when it passes.

The personalities are rows (``PERSONALITIES``): fc-sim's PX4 one with configs/companion.yaml and its
ArduPilot one (``sim_ardupilot``: Copter 4.7's stream groups, as recorded behind MAVProxy) with the
shipped configs/ardupilot_sitl.yaml. The throttled-link tests fly the PX4 personality with the state
from ATTITUDE_QUATERNION + LOCAL_POSITION_NED (position and attitude apart, as on ArduPilot)."""
from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from fc_common.paths import bundled_config
from fc_companion.analysis.mission_figures import mission_figures, read_rows
from fc_testbed.faults import FAST_LAND, MAVPROXY, daemon_frames, sim_tlog, start_mission
from fc_testbed.harness import AUTOPILOT_NICE, DAEMON_NICE
from fc_testbed.latency_flight import LATENCY_BUSY_PRESSURE
from fc_testbed.sitl import load_speedup

pytestmark = [pytest.mark.e2e]

M_LPOS = 32
DWELL_S = 8.0

# (name, the sim's bundled config, the daemon's bundled profile)
PERSONALITIES = [
    ("px4", "sim", "companion"),
    ("ardupilot", "sim_ardupilot", "ardupilot_sitl"),
]
THROTTLE_ROW = ("px4_attitude_position", "sim", "companion")
# autopilots whose stream groups a router's REQUEST_DATA_STREAM resets (ArduPilot's way)
GROUPS = {"ardupilot"}
# what a row needs beyond its configs: the ArduPilot personality boots as recorded (position 41.6 s
# after boot) at twice real time (its clock; the daemon follows the autopilot's). Not on the shortened
# boot of the inner-loop tests: MAVProxy downloads the autopilot's 1354 parameters when it connects,
# which the recorded boot covers; on the shortened one the download overlapped the flight and, in a
# loaded suite, the state forwarded late took the square's start out of the envelope (4.11 m)
EXTRA = {"px4_attitude_position": {"daemon": {"link": {"state_source": "attitude_position"}}},
         "ardupilot": {"sim_speedup": 2.0}}


def _trajectory(path: Path) -> Path:
    """Hover at 2 m for DWELL_S, then the 4 m square at 1 m/s (paper frame: y west)."""
    pts = [[0.0, 0.0, 2.0], [4.0, 0.0, 2.0], [4.0, -4.0, 2.0], [0.0, -4.0, 2.0], [0.0, 0.0, 2.0]]
    lines = ["kind: waypoints", f"duration_s: {DWELL_S + 16.0}", "waypoints:", "  timing: constant_speed",
             "  speed_m_s: 1.0", "  points:", f"    - {{pos_m: {pts[0]}, dwell_s: {DWELL_S}}}"]
    lines += [f"    - {{pos_m: {p}}}" for p in pts[1:]]
    path.write_text("\n".join(lines) + "\n")
    return path


# real-time flights through a router: the vehicle, the router (MAVProxy is a busy Python process) and
# the companion each have hardware of their own on a vehicle; here they share two cores with the
# suite's other workers (the ArduPilot rows at 2x). Unprioritised, in a loaded run of the whole suite a
# starved MAVProxy delivered the state late (33-59 ms at the daemon, the position 0.1-0.2 m behind the
# truth as the vehicle sank): the daemon held less than hover thrust, then overcorrected, and the
# square's start left the envelope (3.69 m).
FLIGHT_NICE = {"sim": AUTOPILOT_NICE, "linkem": DAEMON_NICE, "daemon": DAEMON_NICE}
# Beside two busy loops on both cores the ArduPilot row behind MAVProxy at 2x still left the envelope at
# the square's start (3.74 m): MAVProxy forwards twice the messages a wall second at 2x. On a contended
# machine (the latency flights' pressure thresholds) a row's speed-up is halved (sitl.load_speedup): the
# same flight on the autopilot's clock, on which the daemon runs, the router's work a second halved.


def _speedup(pname: str) -> tuple[float | None, str]:
    """The row's sim speed-up and why: its nominal one (EXTRA), halved when the machine is busy
    (FC_SITL_SPEEDUP forces it, as for the SITL flights)."""
    nominal = EXTRA.get(pname, {}).get("sim_speedup")
    if nominal is None:
        return None, "real time"
    return load_speedup(nominal, *LATENCY_BUSY_PRESSURE)


def _fly(procs, tmp_path, row, name, mavproxy_args=None, linkem_args=None, daemon=None, speedup=None):
    """One mission of ``row``; ``speedup`` the sim's (default: the row's nominal one, EXTRA)."""
    pname, sim_cfg, profile = row
    extra = EXTRA.get(pname, {})
    nominal = extra.get("sim_speedup")
    speedup = nominal if speedup is None else speedup
    over = {"mission": {"takeoff_alt_m": 2.0}}
    for part in (extra.get("daemon", {}), daemon or {}):
        for k, v in part.items():
            over.setdefault(k, {}).update(v)
    m = start_mission(procs, tmp_path, sim_config=bundled_config(f"{sim_cfg}.yaml"),
                      sim_sets=FAST_LAND + tuple(extra.get("sim_sets", ())), trajectory=_trajectory(tmp_path / "t.yaml"),
                      daemon_base=bundled_config(f"{profile}.yaml"), daemon_overrides=over, name=name,
                      mavproxy_args=mavproxy_args, linkem_args=linkem_args, sim_speedup=speedup,
                      nice=FLIGHT_NICE)
    rc = m.wait_daemon(150 * (nominal or 1.0) / (speedup or 1.0))     # the same autopilot time
    m.stop_sim()
    if m.router is not None:
        m.router.proc.stop(10.0)
    s = m.daemon_summary()
    return m, rc, s


def _figures(m, s) -> dict:
    f = mission_figures(read_rows(m.daemon_dir / "flight.csv"), DWELL_S, settle_s=3.0, hover_window_s=5.0)
    rates = {n: {k: v.get(k) for k in ("min_hz", "mean_hz", "delivered_hz", "below_episodes", "below_s", "re_requests")}
             for n, v in s["state_rates"]["messages"].items()}
    return {"hover_rms_m": f["hover"]["rms_m"], "square_rms_m": f["square"]["rms_m"],
            "square_max_m": f["square"]["max_m"], "rates": rates}


# --streamrate -1 changes MAVProxy's stream request, which only an autopilot with stream groups obeys:
# not flown on the PX4 personality, which ignores the request (its row behind the defaults shows it)
ROUTER_ROWS = [(row, router) for row in PERSONALITIES for router in ("direct", "mavproxy", "mavproxy_streamrate_-1")
               if router != "mavproxy_streamrate_-1" or row[0] in GROUPS]


@pytest.mark.mavproxy
@pytest.mark.timeout(360)       # a row's speed-up halved on a busy machine (2x: real time)
@pytest.mark.parametrize("row,router", ROUTER_ROWS, ids=[f"{r[0]}-{k}" for r, k in ROUTER_ROWS])
def test_mission_behind_mavproxy_flies_as_direct(procs, tmp_path, row, router, record_property):
    if router != "direct" and MAVPROXY is None:
        pytest.skip("MAVProxy is not installed (make venv installs it: the Makefile's MAVPROXY pin)")
    args = None if router == "direct" else (["--streamrate", "-1"] if router.endswith("-1") else [])
    speedup, why = _speedup(row[0])
    record_property("speedup", json.dumps({"speedup": speedup, "why": why}))
    m, rc, s = _fly(procs, tmp_path, row, f"{row[0]}-{router}", mavproxy_args=args, speedup=speedup)
    log = m.daemon_log()
    assert rc == 0 and s["reason"] == "mission flown; landed", (rc, s.get("reason"), log[-3000:])
    fig = _figures(m, s)
    frames = sim_tlog(m.sim_dir / "sim.tlog")
    rds = [f.msg for f in frames if f.msg.get_type() == "REQUEST_DATA_STREAM"]
    fig["request_data_stream"] = sorted({(r.get_srcSystem(), r.req_stream_id, r.req_message_rate) for r in rds})
    record_property("figures", json.dumps({"row": row[0], "router": router, **fig}))
    print(f"\n{row[0]} {router}:", json.dumps(fig))
    # what MAVProxy sends the autopilot: every stream at 4 Hz by default, nothing with -1
    mavproxy_rds = [r for r in rds if r.get_srcSystem() == 255]
    if router == "mavproxy":
        assert any(r.req_stream_id == 0 and r.req_message_rate == 4 and r.start_stop == 1 for r in mavproxy_rds), \
            fig["request_data_stream"]
    else:
        assert not mavproxy_rds, fig["request_data_stream"]
    starved = row[0] in GROUPS and router == "mavproxy"
    warned = "delivered at" in log and "below the" in log
    if starved:
        # LOCAL_POSITION_NED reset to 4 Hz by MAVProxy's request: said, with the likely cause, and
        # asked for again (and got back: the mission flew)
        assert warned and "LOCAL_POSITION_NED delivered at" in log and "--streamrate" in log, log[-3000:]
        lp = fig["rates"]["LOCAL_POSITION_NED"]
        assert lp["re_requests"] >= 1 and lp["delivered_hz"] >= s["state_rates"]["needed_hz"], lp
        # got back within about a second of each reset (MAVProxy's request every 15 s)
        assert lp["below_s"] <= 1.5 * lp["below_episodes"], lp
        # meanwhile the position was carried to the attitude's stamps (vehicle._combine)
        assert s["counters"]["vehicle"].get("position_carried", 0) >= 5, s["counters"]["vehicle"]
        # ATTITUDE_QUATERNION is in no stream group: MAVProxy's resets leave it alone (that the 4 Hz
        # request leaves its interval alone, on the sim's own clock, is test_sim_ardupilot's). Behind a
        # loaded router it can still go missing for a moment (seen once on a CI machine with every
        # core busy: 1.7 s at 4 Hz in the start-up while the sim streamed 50 Hz): at most one such
        # episode, got back within the time a re-request takes, and delivered at the rate needed
        aq = fig["rates"]["ATTITUDE_QUATERNION"]
        assert aq["below_episodes"] <= 1 and aq["below_s"] <= 2.5 and aq["re_requests"] <= 1, aq
        assert aq["delivered_hz"] >= s["state_rates"]["needed_hz"], aq
    elif router == "direct":
        assert not warned, log[-3000:]
    else:
        # no request from MAVProxy (asserted above), so nothing reset: at most the one brief loss a
        # loaded router can cause (as above), of any state message
        for name, r in fig["rates"].items():
            assert r["below_episodes"] <= 1 and r["below_s"] <= 2.5, (name, r)
    # the mission as direct. Measured (one worker, quiet machine): hover < 1 mm throughout; PX4
    # personality square 0.15 m direct, 0.20 m behind MAVProxy (defaults or -1); ArduPilot personality
    # 0.21 m direct, 0.21 m behind MAVProxy with its groups reset every 15 s (the target,
    # ArduPilot behind MAVProxy: 0.25 m); on a loaded machine up to 0.34 m. Sanity
    # bounds for a loaded machine (the 4 Hz flight of the issue: 0.74 m); the figures are recorded
    # (on failure, what the daemon saw: its re-anchorings on position jumps, the stream-rate lines)
    seen = {"estimator_resets": s["counters"].get("estimator_resets"),
            "lines": [ln for ln in log.splitlines() if "Hz" in ln or "re-anchored" in ln][-12:]}
    assert fig["hover_rms_m"] < 0.1 and fig["square_rms_m"] < 0.5, (fig, seen)


@pytest.mark.timeout(360)       # the speed-up halved on a busy machine (2x: real time)
def test_ardupilot_position_at_4_hz_throughout_flies_as_direct_carried(procs, tmp_path, record_property):
    """LOCAL_POSITION_NED at 4 Hz of the autopilot's clock from the climb to the landing, while the
    attitude flows at 50 Hz (the recorded ArduPilot flight behind MAVProxy had it so for 218
    intervals, its daemon not asking again), the hand-back deferred: the position carried to the
    attitude's stamps (vehicle._combine), the mission flies as direct. Measured (quiet machine, two
    flights each): square RMS 0.215 / 0.216 m, hover 0.2 mm carried; 0.68 / 0.62 m (max 1.7 m), hover
    0.15-0.22 m with the state waiting for the position (link.position_extrapolation_s 0)."""
    row = PERSONALITIES[1]
    speedup, why = _speedup(row[0])
    record_property("speedup", json.dumps({"speedup": speedup, "why": why}))
    rate = 4.0 * speedup                 # fc-linkem's throttle runs on the wall clock
    start = 52.0 / speedup               # the sim's 52 s: the climb (the position from 41.6 s)
    m, rc, s = _fly(procs, tmp_path, row, "ap-4hz", linkem_args=["--ab-throttle", f"{M_LPOS}:{rate:g}:{start:g}:0"],
                    daemon={"link": {"stream_rate_timeout_s": 120.0}}, speedup=speedup)
    assert rc == 0 and s["reason"] == "mission flown; landed", (rc, s.get("reason"), m.daemon_log()[-3000:])
    fig = _figures(m, s)
    fig["carried"] = s["counters"]["vehicle"].get("position_carried", 0)
    record_property("figures", json.dumps(fig))
    lp = fig["rates"]["LOCAL_POSITION_NED"]
    assert lp["below_s"] >= 20.0 and lp["min_hz"] < 6, lp          # 4 Hz through hover and square
    assert fig["carried"] >= 500, fig
    assert fig["hover_rms_m"] < 0.05 and fig["square_rms_m"] < 0.35, fig


def _throttle_row():
    return THROTTLE_ROW


@pytest.mark.timeout(120)
def test_position_throttled_from_the_start_refuses_before_arming(procs, tmp_path, record_property):
    """LOCAL_POSITION_NED at 4 Hz from the start while the attitude flows: warned, asked again, then
    refused before arming (exit 1, the stream and its rate named), nothing armed."""
    m, rc, s = _fly(procs, tmp_path, _throttle_row(), "thr0", linkem_args=["--ab-throttle", f"{M_LPOS}:4"],
                    daemon={"link": {"stream_rate_timeout_s": 4.0}})
    log = m.daemon_log()
    record_property("figures", json.dumps({"rc": rc, "reason": s.get("reason"), "rates": s.get("state_rates")}))
    assert rc == 1 and s["reason"].startswith("not starting: LOCAL_POSITION_NED delivered at"), (rc, s.get("reason"))
    assert "nothing armed" in s["reason"] and "--streamrate" in s["reason"]
    assert "asking for it again" in log
    lp = s["state_rates"]["messages"]["LOCAL_POSITION_NED"]
    assert lp["delivered_hz"] < 6 and lp["re_requests"] >= 2, lp
    assert s["state_rates"]["messages"]["ATTITUDE_QUATERNION"]["delivered_hz"] > 80
    frames = sim_tlog(m.sim_dir / "sim.tlog")
    arms = [f for f in daemon_frames(frames, "COMMAND_LONG") if f.msg.command == 400]
    assert not arms and not [f for f in daemon_frames(frames, "SET_ATTITUDE_TARGET")], "something was commanded"


@pytest.mark.timeout(150)
@pytest.mark.parametrize("duration_s", [3.0, 0.0], ids=["for-a-moment", "for-good"])
def test_position_throttled_in_flight(procs, tmp_path, duration_s, record_property):
    """LOCAL_POSITION_NED at 4 Hz once flying (the state stale limit of the ArduPilot profile, 0.5 s:
    a 4 Hz state is not stale, it would fly blind): warned and asked again, the position carried to
    the attitude's stamps meanwhile; for a moment, the mission flies on; for good, control is
    handed back (HOLD) with the reason."""
    start = 25.0          # the sim's proxy-relative time: flying by then (take-off ~10 s after start)
    m, rc, s = _fly(procs, tmp_path, _throttle_row(), f"thr-{duration_s:g}",
                    linkem_args=["--ab-throttle", f"{M_LPOS}:4:{start}:{duration_s}"],
                    daemon={"failsafe": {"stale_state_s": 0.5, "stale_grace_s": 1.0}})
    log = m.daemon_log()
    record_property("figures", json.dumps({"rc": rc, "reason": s.get("reason"), "rates": s.get("state_rates")}))
    assert "LOCAL_POSITION_NED delivered at" in log and "asking for it again" in log, log[-3000:]
    lp = s["state_rates"]["messages"]["LOCAL_POSITION_NED"]
    assert lp["below_episodes"] >= 1 and lp["min_hz"] < 6, lp
    # meanwhile the state kept the attitude's rate: the position carried to each attitude's stamp
    # (vehicle._combine; at least 3 s at 50 Hz, half of it on a loaded machine)
    carried = s["counters"]["vehicle"].get("position_carried", 0)
    assert carried >= 75, carried
    if duration_s:
        assert rc == 0 and s["reason"] == "mission flown; landed", (rc, s.get("reason"), log[-3000:])
        assert "LOCAL_POSITION_NED delivered at" in log and "Hz again" in log
    else:
        assert rc == 1 and "aborted by a failsafe: LOCAL_POSITION_NED delivered at" in s["reason"], (rc, s["reason"])
        assert "HOLD requested" in log
        phases = [p[1] for p in s["startup"]["phases"]]
        assert "fly" in phases and "failsafe" in phases, phases
    _ = time
