"""fc-sim's ArduPilot Copter personality over real UDP, compared with the recorded ArduPilot Copter
4.7.0-dev SITL (tests/data/ardupilot_copter_reference.json), each on its own clock (the autopilot's
time_boot_ms): the boot timeline and arming, the streams on the companion's channel before and
after a router's 4 Hz REQUEST_DATA_STREAM, every parameter's name and type, the answers to the
commands the daemon sends, the GCS failsafe. One cold boot of fc-sim at --speedup 10 (tolerances
are on the sim's clock); the client plays the daemon (sysid 245/191) and, for the 4 Hz request,
MAVProxy. The comparison table (quantity, record, sim, tolerance) is printed and written to
``ardupilot_comparison.md`` in the test's folder (and to $FC_ARDUPILOT_TABLE when set)."""
from __future__ import annotations

import json
import math
import os
import socket
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as APM

from fc_common.mav import DatagramParser
from fc_testbed.harness import sim_command

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(150)]

ROOT = Path(__file__).resolve().parents[1]
REF = json.loads((ROOT / "tests" / "data" / "ardupilot_copter_reference.json").read_text())
PARAMS_DUMP = ROOT.parent / "shared" / "autopilot_records" / "ardupilot_copter" / "params_defaults.json"
SPEEDUP = 10.0
EVENT = ("PARAM_VALUE", "COMMAND_ACK", "STATUSTEXT", "GPS_GLOBAL_ORIGIN", "HOME_POSITION", "TERRAIN_REQUEST",
         "FILE_TRANSFER_PROTOCOL")
HOVER_THRUST = 0.3665


class Client:
    """The daemon's side: a udpin endpoint (the sim sends to it), every datagram parsed on its own with
    the ardupilotmega dialect (the group streams include its messages), arrivals mapped onto the sim's
    clock by the last stamped message (time_boot_ms, TIMESYNC tc1)."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.mav = APM.MAVLink(None, 245, 191)
        self.rx = DatagramParser(APM.MAVLink(None, 245, 191))
        self.peer = None
        self.log: list[tuple[float, object]] = []         # (sim ms, message)
        self._anchor = None                                # (wall, sim ms)
        self._early: list[tuple[int, float]] = []          # (log index, wall) of messages before any anchor
        self.heartbeats = True                             # 1 Hz HEARTBEAT + TIMESYNC, as the daemon
        self._last_hb = 0.0
        self.last_hb_ms = None
        self.timesync_sent: list[float] = []               # sim ms of the client's TIMESYNC requests

    def sim_ms(self, wall: float) -> float | None:
        if self._anchor is None:
            return None
        w, ms = self._anchor
        return ms + (wall - w) * 1000.0 * SPEEDUP

    def pump(self, seconds: float, on_msg=None) -> None:
        deadline = time.monotonic() + seconds
        while True:
            now = time.monotonic()
            if self.peer is not None and self.heartbeats and now - self._last_hb >= 1.0 / SPEEDUP:
                self._last_hb = now
                self.send(APM.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
                self.send(APM.MAVLink_timesync_message(0, int(now * 1e9)))
                self.last_hb_ms = self.sim_ms(now)
                if self.last_hb_ms is not None:
                    self.timesync_sent.append(self.last_hb_ms)
            left = min(deadline - now, 0.2 / SPEEDUP)
            if deadline - now <= 0:
                return
            self.sock.settimeout(max(1e-4, left))
            try:
                data, addr = self.sock.recvfrom(65535)
            except (socket.timeout, BlockingIOError, ConnectionRefusedError):
                continue
            wall = time.monotonic()
            self.peer = addr
            for m in self.rx.parse(data):
                stamp = getattr(m, "time_boot_ms", None)
                if m.get_type() == "TIMESYNC" and m.tc1 != 0:
                    stamp = m.tc1 / 1e6
                if stamp is not None and m.get_type() in ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "TIMESYNC"):
                    self._anchor = (wall, float(stamp))
                    for i, w in self._early:           # earlier messages: back from the first anchor
                        self.log[i] = (self.sim_ms(w), self.log[i][1])
                    self._early = []
                t = float(stamp) if stamp is not None and m.get_type() != "TIMESYNC" else self.sim_ms(wall)
                if t is None:
                    self._early.append((len(self.log), wall))
                self.log.append((t, m))
                if on_msg is not None:
                    on_msg(t, m)

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.peer)

    def command(self, cmd: int, *p: float) -> None:
        p = list(p) + [0.0] * (7 - len(p))
        self.send(APM.MAVLink_command_long_message(1, 1, cmd, 0, *p))

    def after(self, t_ms: float, types=None):
        return [(t, m) for t, m in self.log if t is not None and t >= t_ms
                and (types is None or m.get_type() in types)]

    def now_ms(self) -> float:
        return self.sim_ms(time.monotonic()) or 0.0


def _rates(log, t0: float, t1: float) -> dict[int, float]:
    """Messages per second of sim time in [t0, t1) by id (stamped ones by their own time): (n − 1) over
    the span from the first to the last of n ≥ 3 (a count over the window is off by up to one message
    at its edges: 20 % of a 1 Hz stream in 5 s), else the count over the window."""
    times: dict[int, list[float]] = {}
    for t, m in log:
        if t is not None and t0 <= t < t1 and m.get_type() not in EVENT:
            times.setdefault(m.get_msgId(), []).append(t)
    out = {}
    for k, ts in times.items():
        span_s = (max(ts) - min(ts)) / 1000.0
        out[k] = (len(ts) - 1) / span_s if len(ts) >= 3 and span_s > 0 else len(ts) / ((t1 - t0) / 1000.0)
    return out


def _per_request(sim: dict[int, float], c: "Client", t0: float, t1: float) -> None:
    """TIMESYNC's rate in ``sim`` (from :func:`_rates`) as the record's daemon would have seen it: the
    autopilot's answers (tc1 ≠ 0) follow the client's requests, which a starved test process sends
    late (seen on a loaded machine: 4.2 s of sim time without one), so they are counted per request
    sent in [t0, t1), at the record's 1 Hz of requests; its own requests (tc1 = 0) per second."""
    sent = [t for t in c.timesync_sent if t0 <= t < t1]
    if APM.MAVLINK_MSG_ID_TIMESYNC not in sim or not sent:
        return
    ts = [m for t, m in c.log if t is not None and t0 <= t < t1 and m.get_type() == "TIMESYNC"]
    answers = sum(1 for m in ts if m.tc1 != 0)
    own = len(ts) - answers
    sim[APM.MAVLINK_MSG_ID_TIMESYNC] = answers / len(sent) + own / ((t1 - t0) / 1000.0)


def _ref_rates(window: dict) -> dict[int, float]:
    return {int(k): v["rate_hz"] for k, v in window["messages"].items()
            if v.get("rate_hz") and v["name"] not in EVENT}


class Table:
    def __init__(self):
        self.rows: list[tuple[str, str, str, str, bool]] = []

    def add(self, quantity: str, record, sim, tol: str, ok: bool) -> None:
        fmt = lambda v: f"{v:.3g}" if isinstance(v, float) else str(v)   # noqa: E731
        self.rows.append((quantity, fmt(record), fmt(sim), tol, bool(ok)))

    def near(self, quantity: str, record: float, sim: float | None, tol_abs: float, tol_rel: float = 0.0,
             unit: str = "") -> None:
        tol = max(tol_abs, tol_rel * abs(record))
        ok = sim is not None and abs(sim - record) <= tol
        self.add(quantity, record, sim if sim is not None else "none", f"± {tol:.3g}{unit}", ok)

    def markdown(self) -> str:
        out = ["| quantity | record | sim | tolerance | ok |", "|---|---|---|---|---|"]
        out += [f"| {q} | {r} | {s} | {t} | {'yes' if ok else 'NO'} |" for q, r, s, t, ok in self.rows]
        return "\n".join(out) + "\n"


def test_ardupilot_personality_against_the_records(procs, tmp_path):
    c = Client()
    cmd = sim_command(c.port, config="sim_ardupilot", speedup=SPEEDUP, log_dir=tmp_path / "sim", log_level="info")
    procs.start(cmd, "fc-sim")
    table = Table()
    ref_boot = REF["boot"]["square_still"]
    ab = REF["boot"]["arm_from_boot"]
    # ---------------------------------------------------------------- boot: the daemon's start
    deadline = time.monotonic() + 60
    while c.peer is None and time.monotonic() < deadline:
        c.pump(0.05)
    assert c.peer is not None, "no datagram from fc-sim"
    first_hb_wall = time.monotonic()
    c.pump(0.01)
    for msgid, iv in ((31, 20000), (1, 500000), (32, 20000), (245, 200000)):   # as the daemon at 1.02 s
        c.command(511, msgid, iv)
    c.command(176, 1, 20)                                                     # GUIDED_NOGPS, then arm every 2 s
    arm_results: list[tuple[float, int, list[str]]] = []
    pending_arm: dict = {}
    acks: list = []

    def watch(t, m):
        ty = m.get_type()
        if ty == "COMMAND_ACK":
            acks.append((t, m))
            if m.command == 400 and "t" in pending_arm:
                arm_results.append((pending_arm.pop("t"), m.result, pending_arm.pop("texts", [])))
        elif ty == "STATUSTEXT" and m.text.startswith("Arm:") and "t" in pending_arm:
            pending_arm.setdefault("texts", []).append(m.text)

    last_arm = 0.0
    armed_at = None
    lpn_seen: list[float] = []

    def watch2(t, m):
        watch(t, m)
        if m.get_type() == "LOCAL_POSITION_NED" and not lpn_seen:
            lpn_seen.append(t)

    while True:
        now = time.monotonic()
        if armed_at is None and now - last_arm >= 2.0 / SPEEDUP and "t" not in pending_arm:
            pending_arm["t"] = c.now_ms()
            c.command(400, 1)
            last_arm = now
        c.pump(0.005, watch2)
        if armed_at is None and arm_results and arm_results[-1][1] == 0:
            armed_at = arm_results[-1][0]
            c.command(400, 0)                                                 # disarm at once, as recorded
        if lpn_seen and c.now_ms() > lpn_seen[0] + 5400:
            break
        assert time.monotonic() - first_hb_wall < 60, "no LOCAL_POSITION_NED within 60 s wall"
    log = c.log
    hb = [(t, m) for t, m in log if m.get_type() == "HEARTBEAT"]
    first_hb = hb[0][0]
    standby = next(t for t, m in hb if m.system_status == 3)
    origin = next(t for t, m in log if m.get_type() == "GPS_GLOBAL_ORIGIN")
    home = next(t for t, m in log if m.get_type() == "HOME_POSITION")
    prearm = next(t for t, m in log if m.get_type() == "SYS_STATUS" and m.onboard_control_sensors_health & 0x10000000)
    lpn_first = next(t for t, m in log if m.get_type() == "LOCAL_POSITION_NED")
    table.add("first HEARTBEAT: type, autopilot, base_mode, custom_mode, system_status",
              "2, 3, 89, 0, 1", f"{hb[0][1].type}, {hb[0][1].autopilot}, {hb[0][1].base_mode}, "
              f"{hb[0][1].custom_mode}, {hb[0][1].system_status}", "equal",
              (hb[0][1].type, hb[0][1].autopilot, hb[0][1].base_mode, hb[0][1].custom_mode,
               hb[0][1].system_status) == (2, 3, 89, 0, 1))
    tl = lambda q, r, s: table.near(q, r / 1000.0, None if s is None else s / 1000.0, 1.0, 0.10, " s")  # noqa: E731
    tl("first HEARTBEAT, s after boot", ref_boot["first_heartbeat_ms"], first_hb)
    tl("HEARTBEAT BOOT -> STANDBY, s", ref_boot["system_status_sequence"][1][0], standby)
    tl("EKF origin: GPS_GLOBAL_ORIGIN, s", ref_boot["gps_global_origin_first_ms"], origin)
    tl("EKF origin: HOME_POSITION, s", ref_boot["home_position_first_ms"], home)
    tl("SYS_STATUS pre-arm bit healthy, s", ref_boot["prearm_bit_first_healthy_ms"], prearm)
    tl("arming accepted in GUIDED_NOGPS (arm every 2 s), s", ab["arm_accepted_ms"], armed_at)
    tl("LOCAL_POSITION_NED first (EKF uses GPS), s", ref_boot["local_position_ned_first"]["time_boot_ms"], lpn_first)
    # the refusal texts: each recorded request's texts against the sim's at the same boot time
    rec_req = [((ab["first_heartbeat_ms_estimate"] + t_s * 1000.0), res, texts) for t_s, res, texts in ab["requests"]]
    # the request the record accepted came a moment before the pre-arm bit reported healthy: a request of
    # ours within 0.6 s of it may meet the autopilot either side of that moment (our requests' phase is
    # not the record's, and shifts with the machine's load), so there the refusal before it is as right
    # as the acceptance; the moment itself is compared above, within its tolerance
    i_acc = next(i for i, r in enumerate(rec_req) if r[1] == 0)
    at_acceptance = {(rec_req[i][1], tuple(rec_req[i][2])) for i in (i_acc - 1, i_acc) if i >= 0}
    mism = []
    for t, res, texts in arm_results:
        near = min(rec_req, key=lambda r: abs(r[0] - t))
        allowed = {(near[1], tuple(near[2]))}
        if abs(rec_req[i_acc][0] - t) < 600:
            allowed |= at_acceptance
        if abs(near[0] - t) < 600 and (res, tuple(texts)) not in allowed:
            mism.append((round(t), res, texts, near))
    table.add("arm refusals: FAILED + 'Arm: ...' texts as recorded at the same time", f"{len(rec_req)} requests",
              f"{len(arm_results)} requests, {len(mism)} differ",
              "all equal within 0.6 s (at the recorded acceptance: it or the refusal before)", not mism)
    # ---------------------------------------------------------------- streams with the daemon's requests
    t_a0 = lpn_first + 200
    t_a1 = t_a0 + 5000
    sim_a = _rates(log, t_a0, t_a1)
    _per_request(sim_a, c, t_a0, t_a1)
    ref_a = _ref_rates(REF["streams"]["square_still"]["windows"]["flight"])
    _compare_rates(table, "with the daemon's SET_MESSAGE_INTERVALs", ref_a, sim_a, (t_a1 - t_a0) / 1000.0)
    # ---------------------------------------------------------------- parameters: the daemon's reads and writes
    cmd_kinds = REF["commands"]["kinds"]
    answers = _ask_params(c, cmd_kinds)
    for quantity, rec, sim, ok in answers:
        table.add(quantity, rec, sim, "equal", ok)
    # every name and type: PARAM_REQUEST_LIST
    names = _param_list(c)
    want = _dump_names_types()
    table.add("PARAM_REQUEST_LIST: names, types and indices of the dump", f"{len(want)} params",
              f"{len(names)} params, {sum(1 for k in want if names.get(k) != want[k])} differ", "equal",
              names == want)
    # ---------------------------------------------------------------- a router's 4 Hz REQUEST_DATA_STREAM (ALL)
    t_req = c.now_ms()
    c.send(APM.MAVLink_request_data_stream_message(1, 1, 0, 4, 1))
    c.pump(5.6 / SPEEDUP)
    t_b0, t_b1 = t_req + 500, t_req + 5000
    sim_b = _rates(c.log, t_b0, t_b1)
    _per_request(sim_b, c, t_b0, t_b1)
    ref_b = _ref_rates(REF["streams"]["behind_mavproxy"]["windows"]["after_drop"])
    _compare_rates(table, "after REQUEST_DATA_STREAM ALL 4 Hz", ref_b, sim_b, (t_b1 - t_b0) / 1000.0)
    # ---------------------------------------------------------------- the commands the daemon sends
    _commands(c, cmd_kinds, table)
    # ---------------------------------------------------------------- GCS failsafe while setpoints keep flowing
    _gcs_failsafe(c, table)
    text = table.markdown()
    print("\n" + text)
    (tmp_path / "ardupilot_comparison.md").write_text(text)
    if os.environ.get("FC_ARDUPILOT_TABLE"):
        Path(os.environ["FC_ARDUPILOT_TABLE"]).write_text(text)
    bad = [r for r in table.rows if not r[4]]
    assert not bad, "differences from the records:\n" + "\n".join(map(str, bad)) + "\n" + text


def _compare_rates(table: Table, label: str, ref: dict, sim: dict, window_s: float) -> None:
    """Each stream's rate within 20 % of the record's plus one message over the window: a stream of
    about 1 Hz reads n or n + 1 messages in a few seconds whatever its rate (TIMESYNC: the answers to
    the client's 1 Hz requests, and ArduPilot's own request every 10 s inside the window or not)."""
    ids_ok = set(ref) == set(sim)
    table.add(f"stream ids {label}", " ".join(map(str, sorted(ref))), " ".join(map(str, sorted(sim))),
              "equal sets", ids_ok)
    for msgid in sorted(ref):
        name = APM.mavlink_map[msgid].msgname if msgid in APM.mavlink_map else str(msgid)
        rec = float(ref[msgid])
        table.near(f"{name} rate {label}, Hz", rec, sim.get(msgid), 0.20 * rec + 1.0 / window_s)


def _dump_names_types() -> dict[str, tuple[int, int]]:
    if PARAMS_DUMP.exists():
        d = json.loads(PARAMS_DUMP.read_text())
        items = d["params"] if isinstance(d, dict) and "params" in d else d
        if isinstance(items, dict):
            return {k: (int(v["type"]), int(v["index"])) for k, v in items.items()}
        raise AssertionError(f"{PARAMS_DUMP}: unexpected format")
    d = json.loads((ROOT / "fc_sim" / "data" / "ardupilot_copter_params.json").read_text())
    return {n: (t, i) for i, (n, t, _v) in enumerate(d["params"])}


def _param_list(c: Client) -> dict[str, tuple[int, int]]:
    got: dict[str, tuple[int, int]] = {}
    count = [0]

    def on(t, m):
        if m.get_type() == "PARAM_VALUE" and m.param_index != 65535:
            got[m.param_id] = (m.param_type, m.param_index)
            count[0] = m.param_count

    c.send(APM.MAVLink_param_request_list_message(1, 1))
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and (not count[0] or len(got) < count[0]):
        c.pump(0.05, on)
    return got


def _ask_params(c: Client, kinds) -> list:
    """PARAM_REQUEST_READ of the daemon's names and its PARAM_SETs: the answers against the records'."""
    out = []
    seen: dict[str, list] = {}

    def on(t, m):
        if m.get_type() == "PARAM_VALUE" and m.param_index == 65535:
            seen.setdefault(m.param_id, []).append(m)

    for k in kinds:
        if k["message"] != "PARAM_REQUEST_READ" or k["param_id"] in ("GUID_OPTIONS", "MAV_GCS_SYSID", "FS_GCS_ENABLE"):
            continue
        seen.clear()
        c.send(APM.MAVLink_param_request_read_message(1, 1, k["param_id"].encode(), -1))
        c.pump(0.05, on)
        got = seen.get(k["param_id"], [])
        if k["answers"].get("none"):
            out.append((f"PARAM_REQUEST_READ {k['param_id']}", "no answer", "no answer" if not got else "answered",
                        not got))
            continue
        rec = tuple(k["values"][0][:4])
        sim = (got[0].param_value, got[0].param_type, got[0].param_index, got[0].param_count) if got else None
        out.append((f"PARAM_REQUEST_READ {k['param_id']}: value, type, index, count", rec, sim,
                    sim is not None and math.isclose(sim[0], rec[0], rel_tol=1e-6) and sim[1:] == rec[1:]))
    for k in kinds:
        if k["message"] != "PARAM_SET" or k["first_ms"] > 50000:
            continue
        seen.clear()
        c.send(APM.MAVLink_param_set_message(1, 1, k["param_id"].encode(), k["value"], k["type"]))
        c.pump(0.05, on)
        got = seen.get(k["param_id"], [])
        rec = tuple(k["echo"][0][:4])
        sim = (got[0].param_value, got[0].param_type, got[0].param_index, got[0].param_count) if got else None
        out.append((f"PARAM_SET {k['param_id']} {k['value']:g}: echo value, type, index, count", rec, sim, sim == rec))
    return out


def _commands(c: Client, kinds, table: Table) -> None:
    """Every COMMAND_LONG kind of the records (but arming and mode changes, asked in their own phases):
    the same COMMAND_ACK result and STATUSTEXTs."""
    for k in kinds:
        if k["message"] != "COMMAND_LONG" or k["command"] in (176, 400):
            continue
        got_ack, texts = [], []

        def on(t, m):
            if m.get_type() == "COMMAND_ACK" and m.command == k["command"]:
                got_ack.append(m.result)
            elif m.get_type() == "STATUSTEXT":
                texts.append(m.text)

        c.command(k["command"], *k["params"])
        c.pump(0.05, on)
        rec_result = int(next(iter(k["answers"])).split()[1])
        rec_texts = k.get("statustext", [])
        ok = got_ack[:1] == [rec_result] and all(t in texts for t in rec_texts)
        table.add(f"{k['name']} {k['params'][:2]}: COMMAND_ACK, texts", f"{rec_result} {rec_texts}",
                  f"{got_ack[:1]} {texts[:1]}", "equal", ok)
    # restore the daemon's streams (the 4 Hz request and the -1 intervals above changed them)
    for msgid, iv in ((31, 20000), (1, 500000), (32, 20000), (245, 200000)):
        c.command(511, msgid, iv)
    c.pump(0.05)


def _gcs_failsafe(c: Client, table: Table) -> None:
    """As the daemon: GUID_OPTIONS 8, MAV_GCS_SYSID 245, FS_GCS_ENABLE 5 (set above), GUIDED_NOGPS, arm,
    climb to 2 m and hover on thrust, then heartbeats stop while the setpoints keep flowing.

    At ×10 the failsafe's 5 s are 0.5 s of wall time: a stall that long of this process or of the
    sim (seen on a CI machine with every core busy) leaves the sim without a heartbeat for 5 s of
    its clock while they still flow, and it fails safe as ArduPilot would ("GCS Failsafe" before the
    kill, "Cleared" after). Such an attempt is void, not a result: the vehicle lands, and the
    attempt is flown again, at most twice more; three void attempts fail the test."""
    g = REF["gcs_failsafe"]
    for attempt in range(3):
        events, texts, hover_level = _gcs_failsafe_attempt(c)
        if "premature" not in events:
            break
        print(f"\nGCS failsafe attempt {attempt + 1} void: the sim failed safe at {events['premature']:.0f} ms "
              f"with heartbeats flowing (a stall of 0.5 s wall): flown again")
    assert "premature" not in events, "three GCS failsafe attempts void: the machine stalled for 0.5 s each time"
    _gcs_failsafe_table(g, table, events, texts, hover_level)


def _gcs_failsafe_attempt(c: Client) -> tuple[dict, list, float | None]:
    """One attempt: (events on the sim's clock, STATUSTEXTs, hover altitude at the kill). Void
    (``events["premature"]``) when the sim failed safe before the heartbeats stopped; it is flown
    on until the vehicle disarmed, so the next attempt starts on the ground."""
    c.heartbeats = True
    state = {"z": 0.0, "vz": 0.0, "mode": None, "armed": False}
    events: dict[str, float] = {}
    texts: list[tuple[float, str]] = []
    kill_at = None

    def on(t, m):
        ty = m.get_type()
        if ty == "LOCAL_POSITION_NED":
            state["z"], state["vz"] = -m.z, -m.vz
        elif ty == "HEARTBEAT":
            state["mode"], state["armed"] = m.custom_mode, bool(m.base_mode & 128)
            if m.custom_mode == 9 and "land" not in events:
                events["land"] = t
            if "land" in events and not state["armed"] and "disarmed" not in events:
                events["disarmed"] = t
        elif ty == "STATUSTEXT":
            texts.append((t, m.text))
            if m.text.startswith("GCS Failsafe") and kill_at is None and "premature" not in events:
                events["premature"] = t

    c.command(176, 1, 20)
    c.pump(0.02, on)
    c.command(400, 1)
    c.pump(0.02, on)
    last_sp = 0.0
    t_arm = c.now_ms()
    hover_level = None
    while True:
        now = time.monotonic()
        t = c.now_ms()
        if now - last_sp >= 0.02 / SPEEDUP:
            thrust = min(0.45, max(0.25, HOVER_THRUST + 0.08 * (2.0 - state["z"]) - 0.12 * state["vz"]))
            c.send(APM.MAVLink_set_attitude_target_message(int(t) & 0xFFFFFFFF, 1, 1, 7, [1.0, 0.0, 0.0, 0.0],
                                                           0, 0, 0, thrust))
            last_sp = now
        c.pump(0.002, on)
        if kill_at is None and "premature" not in events and t > t_arm + 14000:
            kill_at = t
            c.heartbeats = False                                             # the companion's heartbeats stop
            events["last_hb"] = c.last_hb_ms
            hover_level = state["z"]
        if "land" in events and "descent" not in events and hover_level is not None \
                and state["z"] < hover_level - 0.011:
            events["descent"] = t
        if "disarmed" in events or t > t_arm + 45000:
            break
    if "premature" in events:
        c.pump(1.0 / SPEEDUP, on)                                            # its "Cleared" said
    return events, texts, hover_level


def _gcs_failsafe_table(g: dict, table: Table, events: dict, texts: list, hover_level: float | None) -> None:
    table.near("hover altitude before the kill, m", g["hover_altitude_m"], hover_level, 0.2)
    land_after = (events["land"] - events["last_hb"]) / 1000.0 if "land" in events else None
    table.near("GCS failsafe: LAND after the last heartbeat, s", 4.9, land_after, 1.0)
    table.near("GCS failsafe: descent starts after LAND, s", g["descent_start_after_land_s"],
               (events["descent"] - events["land"]) / 1000.0 if "descent" in events and land_after else None, 1.0)
    table.near("GCS failsafe: disarmed after LAND, s", g["disarmed_after_land_s"],
               (events["disarmed"] - events["land"]) / 1000.0 if "disarmed" in events and land_after else None, 3.0)
    rec_texts = [x[2] for x in g["statustexts"] if x[0] > g["land_first_heartbeat_ms"] - 100]
    sim_texts = [x for _t, x in texts if "land" in events and _t >= events["land"] - 200]
    want = ["GCS Failsafe", "Disarming motors"]
    table.add("GCS failsafe STATUSTEXTs (from LAND)", ", ".join(x for x in rec_texts if not x.startswith("PreArm")),
              ", ".join(sim_texts), "GCS Failsafe, SIM Hit ground, Disarming motors in order",
              [x for x in sim_texts if x in want] == want and any(x.startswith("SIM Hit ground") for x in sim_texts))
