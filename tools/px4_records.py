"""Recorded PX4 SIH flights → the attitude loop's responses as first order + delay, per set of gains.

Reads the daemon-side tlogs of the real PX4 SIH SITL flights in ``../shared/autopilot_records/px4_sih``
(the hover + 4 m square, stock gains and three re-tuned sets: ``retuned_<set>/changed.params``) and
writes ``tests/data/px4_sih_reference.json``: for each flight and for roll and pitch, the command
(SET_ATTITUDE_TARGET, at the tlog's send time mapped onto PX4's clock) against the attitude PX4
reported (ODOMETRY's quaternion at its own ``time_usec``), fitted as y' = (u(t − d) + offset − y)/τ
for every whole-ms delay d (``tools/ardupilot_records.py``'s ``scan_delay``, its clock map too:
PX4's TIMESYNC and ``time_boot_ms`` stamps are the anchors), over the airborne part of the flight.

    .venv/bin/python tools/px4_records.py [--records DIR] [--out REFERENCE_JSON]

Needs pymavlink (``MAVLINK20=1`` is set here), numpy and scipy; deterministic for given records.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import ardupilot_records as ar  # noqa: E402  (the clock map, the tlog reader, the fit)
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_RECORDS = ROOT / ".." / "shared" / "autopilot_records" / "px4_sih"
DEFAULT_OUT = ROOT / "tests" / "data" / "px4_sih_reference.json"
PX4_SYS, PX4_COMP = 1, 1
DAEMON_COMP = 191                              # the daemon as PX4's companion: sysid 1, component 191
FLIGHTS = {"stock": "square_daemon.tlog", "att_p_half": "retuned_att_p_half/square_daemon.tlog",
           "rate_p_half": "retuned_rate_p_half/square_daemon.tlog",
           "rate_p_double": "retuned_rate_p_double/square_daemon.tlog"}


def changed_params(records: Path, name: str) -> dict:
    if name == "stock":
        return {}
    out = {}
    for line in (records / f"retuned_{name}" / "changed.params").read_text().splitlines():
        parts = line.split()
        if len(parts) == 2:
            out[parts[0]] = float(parts[1])
    return out


def flight(records: Path, name: str) -> dict:
    recs = ar.load_tlog(records / FLIGHTS[name])
    cm = ar.map_times(recs)
    sat = [r for r in recs if r.sys == PX4_SYS and r.comp == DAEMON_COMP and r.type == "SET_ATTITUDE_TARGET"]
    odo = [r for r in recs if r.from_ap and r.type == "ODOMETRY"]
    t_cmd = np.asarray([r.t for r in sat])
    q_cmd = np.asarray([r.msg.q for r in sat], float)
    t_od = np.asarray([r.msg.time_usec / 1000.0 for r in odo])
    q_od = np.asarray([r.msg.q for r in odo], float)
    keep = np.concatenate([[True], np.diff(t_od) > 0])
    t_od, q_od = t_od[keep], q_od[keep]
    z_od = np.asarray([r.msg.z for r in odo])[keep]
    # airborne: from the first ODOMETRY above 0.5 m after the first setpoint to the last setpoint
    air = t_od[(z_od < -0.5) & (t_od > t_cmd[0])]
    t0, t1 = float(air[0]), float(t_cmd[-1])
    cr, cp, _ = ar.euler_deg(q_cmd)
    mr, mp, _ = ar.euler_deg(q_od)
    fits = {}
    for axis, u, y in (("roll", cr, mr), ("pitch", cp, mp)):
        scan, _profile = ar.scan_delay(t_cmd, u, t_od, y, t0, t1)
        fits[axis] = {"scan_1ms": scan}
    return {"changed_params": changed_params(records, name), "fit_window_ms": [ar.r1(t0), ar.r1(t1)],
            "setpoints": len(sat), "odometry": int(t_od.size),
            "clock": cm.summary(recs[0].wall), "fit": fits}


def build(records: Path) -> dict:
    return {"source": "PX4 SIH SITL (main 752ecd3d1b, 1.17.0-dev, sihsim_quadx), daemon-side tlogs of the "
                      "hover + 4 m square flown with configs/px4_sih.yaml (../shared/autopilot_records/px4_sih)",
            "time_base": "SET_ATTITUDE_TARGET at the tlog's send time mapped onto PX4's clock; attitude at "
                         "ODOMETRY.time_usec",
            "inner_loop": {"records": {name: flight(records, name) for name in FLIGHTS}}}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--records", type=Path, default=DEFAULT_RECORDS,
                    help="folder of the PX4 SIH records (default: %(default)s)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="the file written (default: %(default)s)")
    a = ap.parse_args(argv)
    if not (a.records / FLIGHTS["stock"]).is_file():
        ap.error(f"no PX4 SIH records in {a.records}")
    ref = build(a.records)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(ref, indent=1) + "\n")
    for name, f in ref["inner_loop"]["records"].items():
        r, p = f["fit"]["roll"]["scan_1ms"], f["fit"]["pitch"]["scan_1ms"]
        print(f"{name:14s} roll tau {r['tau_ms']:6.1f} delay {r['delay_ms']:3d} ms (r2 {r['r2']:.4f}) | "
              f"pitch tau {p['tau_ms']:6.1f} delay {p['delay_ms']:3d} ms (r2 {p['r2']:.4f})")
    print(f"{a.out}: {a.out.stat().st_size} bytes")


if __name__ == "__main__":
    main()
