"""Tune the PID baseline honestly: equal control effort, on a scenario that is not the paper's.

Procedure (docs/controller.md#baselines): keep PX4's cascade structure and its gain *ratios* (PX4 defaults
MPC_XY_P, MPC_XY_VEL_*_ACC, MPC_Z_*, MC_*_P), scale the position/velocity loops by s_pos (P and D
terms by s, the velocity I term by s²: the loop's bandwidth scales by s) and the attitude P by s_att.
On configs/tuning.yaml (the paper's plant and gust sizes, another trajectory and other gust times)
pick the (s_pos, s_att) with the lowest position ISE whose control effort — IADU(U) and
IADU(τφ) + IADU(τθ) — does not exceed MPFISMC-BL's on the same scenario. Prints the grid and the winner; the winner's gains are written
into configs/paper.yaml's controller.pid by hand (with this script named beside them).

    .venv/bin/python tools/tune_pid.py
"""
import dataclasses
import itertools
import logging

from fc_companion.inprocess import fly, load_scenario
from fc_companion.repro import summarize


def scaled(pid, s_pos, s_att):
    return dataclasses.replace(pid, pos_p=tuple(v * s_pos for v in pid.pos_p),
                               vel_p=tuple(v * s_pos for v in pid.vel_p),
                               vel_i=tuple(v * s_pos ** 2 for v in pid.vel_i),
                               vel_d=tuple(v * s_pos for v in pid.vel_d),
                               att_p=tuple(v * s_att for v in pid.att_p))


def main():
    logging.basicConfig(level=logging.WARNING)
    sc = load_scenario("configs/tuning.yaml")
    from fc_companion.config import PidConfig
    px4 = PidConfig()
    ref = summarize(sc, fly(sc, "mpfismc_bl"))
    budget = ref["iadu"]["U"]
    tq = lambda r: r["iadu"]["tau_phi"] + r["iadu"]["tau_theta"]  # noqa: E731
    budget_tq = tq(ref)
    pos = lambda r: r["ise_paper"]["x"] + r["ise_paper"]["y"] + r["ise_paper"]["z"]  # noqa: E731
    print(f"mpfismc_bl on the tuning scenario: position ISE_paper {pos(ref):.2f}, IADU(U) {budget:.2f}, "
          f"IADU(tau_phi + tau_theta) {budget_tq:.3f}")
    best = None
    for s_pos, s_att in itertools.product((1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0), (1.0, 1.5, 2.0, 3.0)):
        pid = scaled(px4, s_pos, s_att)
        s2 = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, pid=pid))
        r = summarize(s2, fly(s2, "pid_cascade"))
        ok = r["status"] == "ok" and r["iadu"]["U"] <= budget and tq(r) <= budget_tq
        print(f"s_pos {s_pos:4.2f} s_att {s_att:3.1f}: position ISE_paper {pos(r):8.2f}, "
              f"attitude ISE_paper {r['ise_paper']['phi'] + r['ise_paper']['theta']:6.2f}, "
              f"IADU(U) {r['iadu']['U']:6.2f}, IADU(tau) {tq(r):6.3f} "
              f"{'ok' if ok else 'over budget' if r['status'] == 'ok' else r['status']}")
        if ok and (best is None or pos(r) < best[0]):
            best = (pos(r), s_pos, s_att, pid)
    _, s_pos, s_att, pid = best
    print(f"\nchosen: s_pos {s_pos}, s_att {s_att}")
    for f in ("pos_p", "vel_p", "vel_i", "vel_d", "att_p"):
        print(f"    {f}: [{', '.join(f'{v:.4g}' for v in getattr(pid, f))}]")


if __name__ == "__main__":
    main()
