"""Search the improved variant ``mpfismc_bl_plus``'s structure options and gains on the TUNING
campaign configs/campaigns/tuning_variant.yaml only (its own scenarios, configs/tuning_campaign_*.yaml,
and its own draws; never the evaluation campaigns paper_gusts, rigid_body_envelope, paper_model_errors
nor the nominal paper scenario).

Procedure:
* the campaign's plan (fc_companion.campaign.plan: the same draws, loop effects and metrics as
  ``fc-companion campaign``) is flown once for the comparators (mpfismc_bl, ismc_bl_kmax, pid_cascade,
  se3_geometric) and once per candidate of the variant (``controller.plus`` replaced in every run);
* stages, each from the best candidate so far (the variant's defaults before this search, START, to
  begin with): ``structure``: integral_start × gain_hold × dhat_feedforward (none, rotational, all);
  ``gains``: pos_scale × beta_scale × z_integral_scale; ``wide``: wider layers (the best β of
  ``gains`` was its largest); ``att``: att_scale; ``mpc``: mpc_variant × mu_effort;
  ``predict``: the assumed round trip over which the variant predicts its state in torque mode
  (PlusConfig.torque_link_delay_s; 0 = off); ``thrust``: the z channel's integral gain
  (PlusConfig.z_integral_scale) × beta_scale 4/6; ``lateral``: x and y's surfaces stiffer with z's
  kept (pos_scale × PlusConfig.z_slope_scale);
* objective, per candidate: the paired position-ISE_paper win rate against each comparator on the
  same draws (a run not ok counts as lost; one the comparator did not fly to the end as won), and the
  median IADU(U) of the variant against each comparator's; and each tuning scenario flown once
  without any perturbation (``nominal``: no noise, no model error, the scenario's own steps). Feasible:
  no run diverged, the median IADU(U) no higher than every comparator's, and on each nominal flight
  the IADU(U) no higher than every comparator's (the draws' medians are their sensor noise's: a
  thrust that overshoots after a force step shows only on the noiseless flights); ranked by
  (feasible, no run diverged, the smallest of the four win rates, their mean).

Every flight's metrics, each candidate's scores and the winner are written to tools/data/tune_variant.json
and tools/data/tune_variant.txt (a partial file is resumed: flights already in it are not flown again).
The winner goes into config.PlusConfig's defaults (and configs/paper.yaml's controller.plus) by hand,
only if it is better on the tuning campaign than the defaults it replaces.

    nice -n 15 .venv/bin/python tools/tune_variant.py [--jobs 2] [--stages structure,gains,wide,att,mpc,predict] [--quick]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fc_companion.campaign.plan import plan  # noqa: E402
from fc_companion.campaign.spec import Perturbations, load_spec  # noqa: E402
from fc_companion.config import Channels  # noqa: E402

SPEC = ROOT / "configs" / "campaigns" / "tuning_variant.yaml"
OUT_JSON = ROOT / "tools" / "data" / "tune_variant.json"
OUT_TXT = ROOT / "tools" / "data" / "tune_variant.txt"
COMPARATORS = ("mpfismc_bl", "ismc_bl_kmax", "pid_cascade", "se3_geometric")
FF = {"none": (0.0,) * 6, "rot": (0.0, 0.0, 0.0, 1.0, 1.0, 1.0), "all": (1.0,) * 6}
# the variant's defaults before this search (config.PlusConfig as it was): the candidate to beat
START = {"integral_start": "surface", "gain_hold": "ramp", "dhat_feedforward": "rot", "pos_scale": 2.5,
         "att_scale": 4.0, "beta_scale": 4.0, "mpc_variant": "moving", "mu_k": 0.1, "mu_effort": 0.0,
         "torque_link_delay_s": 0.0, "z_integral_scale": 1.0, "z_slope_scale": 1.0}
STAGES = {
    "structure": {"integral_start": ("zero", "surface"), "gain_hold": ("step", "ramp"),
                  "dhat_feedforward": ("none", "rot", "all")},
    "gains": {"pos_scale": (1.5, 2.5, 4.0), "beta_scale": (1.0, 2.0, 4.0), "z_integral_scale": (1.0, 0.5)},
    "wide": {"pos_scale": (2.5, 4.0), "beta_scale": (4.0, 6.0, 8.0),    # gains' best β was the grid's edge
             "z_integral_scale": (1.0, 0.5)},
    "att": {"att_scale": (2.0, 4.0, 6.0)},
    "mpc": {"mpc_variant": ("faithful", "moving"), "mu_effort": (0.0, 0.002)},
    "predict": {"torque_link_delay_s": (0.0, 0.01, 0.02, 0.04)},
    "thrust": {"z_integral_scale": (1.0, 0.7, 0.5, 0.35, 0.25), "beta_scale": (4.0, 6.0)},
    # x and y stiffer with z kept where the thrust stage left it (z's scale pos_scale × z_slope_scale = 2.5)
    # or softer, and its integral as soft as the thrust stage's grid
    "lateral": {"pos_scale": (2.5, 3.25, 4.0), "z_slope_scale": (1.0, 0.769, 0.625),
                "z_integral_scale": (0.7, 0.5, 0.35)},
}
QUICK_SEEDS = 2


def _grid(base: dict, axes: dict) -> list[dict]:
    import itertools
    keys = list(axes)
    return [dict(base, **dict(zip(keys, vals))) for vals in itertools.product(*(axes[k] for k in keys))]


# options added after the first stages had been flown: left out of a candidate's key at their
# neutral value (the key names the flights in the results file)
NEUTRAL = {"torque_link_delay_s": 0.0, "z_integral_scale": 1.0, "z_slope_scale": 1.0}


def point_key(p: dict) -> str:
    return " ".join(f"{k}={p[k]}" for k in sorted(p) if not (k in NEUTRAL and p[k] == NEUTRAL[k]))


def plus_of(base, p: dict):
    kw = dict(p)
    kw["dhat_feedforward"] = Channels.of(*FF[p["dhat_feedforward"]])
    return dataclasses.replace(base, **kw)


_FUZZY_MEMO: dict = {}


def _shared_fuzzy() -> None:
    """The variant builds its own (scaled) fuzzy table per flight; memoised per worker here (the
    same table: cached_fuzzy_slope is repr-exact), which saves scikit-fuzzy's second per flight."""
    from fc_companion.control import fuzzy_slope
    from fc_companion.fuzzy_cache import cached_fuzzy_slope
    if getattr(fuzzy_slope.FuzzySlope, "_memoised", False):
        return
    orig = fuzzy_slope.FuzzySlope

    class Memo(orig):
        _memoised = True

        def __new__(cls, cfg, table=None):
            if table is not None:
                return orig(cfg, table)
            if cfg not in _FUZZY_MEMO:
                _FUZZY_MEMO[cfg] = cached_fuzzy_slope(cfg)
            return _FUZZY_MEMO[cfg]

        def __init__(self, *a, **k):
            pass

    fuzzy_slope.FuzzySlope = Memo


def _slim(row: dict) -> dict:
    m = row["metrics"] or {}
    return {"status": row["status"].split(":")[0], "ise_paper_pos": m.get("ise_paper_pos", math.nan),
            "ise_paper_att": m.get("ise_paper_att", math.nan), "iadu_thrust_n": m.get("iadu_thrust_n", math.nan),
            "iadu_torque_nm": m.get("iadu_torque_nm", math.nan), "max_error_m": m.get("max_error_m", math.nan)}


def _fly(job):
    """(cache key, task, plus point or None) → (cache key, slim row)."""
    from fc_companion.campaign.runner import execute
    logging.basicConfig(level=logging.WARNING)
    _shared_fuzzy()
    key, task, point = job
    if point is not None:
        sc = task.scenario
        sc = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, plus=plus_of(sc.controller.plus, point)))
        task = dataclasses.replace(task, scenario=sc)
    return key, _slim(execute(task))


def draw_id(t) -> str:
    return f"{t.scenario_name}|seed{t.seed}"


def score(variant: dict[str, dict], comps: dict[str, dict[str, dict]], nominal: dict[str, dict] | None = None,
          nominal_comps: dict[str, dict[str, dict]] | None = None) -> dict:
    """Paired win rates of the variant's position ISE_paper against each comparator; median IADU(U);
    the nominal flights' IADU(U) (``nominal``: scenario → row, ``nominal_comps``: comparator → scenario → row)."""
    out = {"win_rate": {}, "median_iadu_u": {}, "diverged": 0, "nominal_iadu_u": {}}
    flown = lambda r: r is not None and r["status"] in ("ok",)   # noqa: E731
    iv = [r["iadu_thrust_n"] for r in variant.values() if flown(r)]
    out["median_iadu_u"]["mpfismc_bl_plus"] = float(np.median(iv)) if iv else math.nan
    out["median_ise_pos"] = float(np.median([r["ise_paper_pos"] for r in variant.values() if flown(r)] or [math.nan]))
    out["diverged"] = sum(not flown(r) for r in variant.values())
    for c, rows in comps.items():
        wins = []
        for d, rv in variant.items():
            rc = rows.get(d)
            fv, fc = flown(rv), flown(rc)
            if fv and fc:
                a, b = rv["ise_paper_pos"], rc["ise_paper_pos"]
                wins.append(1.0 if a < b else (0.5 if a == b else 0.0))
            else:
                wins.append(1.0 if fv and not fc else (0.0 if fc and not fv else 0.5))
        out["win_rate"][c] = float(np.mean(wins)) if wins else math.nan
        ic = [r["iadu_thrust_n"] for r in rows.values() if flown(r)]
        out["median_iadu_u"][c] = float(np.median(ic)) if ic else math.nan
    mv = out["median_iadu_u"]["mpfismc_bl_plus"]
    nominal_ok = True
    nominal_comps = nominal_comps or {}
    for scn, rv in (nominal or {}).items():
        row = {"mpfismc_bl_plus": rv["iadu_thrust_n"] if flown(rv) else math.nan}
        for c, rows in nominal_comps.items():
            row[c] = rows[scn]["iadu_thrust_n"] if flown(rows[scn]) else math.nan
        out["nominal_iadu_u"][scn] = row
        nominal_ok = nominal_ok and flown(rv) and all(
            row["mpfismc_bl_plus"] <= row[c] for c in nominal_comps if not math.isnan(row[c]))
    out["feasible"] = bool(out["diverged"] == 0 and nominal_ok
                           and all(mv <= out["median_iadu_u"][c] for c in comps))
    out["min_win"] = min(out["win_rate"].values())
    out["mean_win"] = float(np.mean(list(out["win_rate"].values())))
    return out


def rank_key(s: dict):
    return (s["feasible"], s["diverged"] == 0, s["min_win"], s["mean_win"], -s["median_ise_pos"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=1, help="processes (the machine is shared: default 1)")
    ap.add_argument("--stages", default="structure,gains,wide,att,mpc,predict,thrust,lateral",
                    help="stages to run, in order")
    ap.add_argument("--quick", action="store_true", help=f"{QUICK_SEEDS} seeds per scenario (a smoke run)")
    ap.add_argument("--out", default=str(OUT_JSON), help="results JSON (resumed if present)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    spec = load_spec(SPEC)
    tasks = plan(spec, str(SPEC))
    if args.quick:
        tasks = [t for t in tasks if t.seed < QUICK_SEEDS]
    out_path = Path(args.out)
    data = json.loads(out_path.read_text()) if out_path.is_file() else {}
    flights: dict[str, dict] = data.get("flights", {})
    data["candidates"] = {}            # scored afresh (the flights are kept: a flown one is not flown again)
    base_plus = tasks[0].scenario.controller.plus
    pool = ProcessPoolExecutor(args.jobs) if args.jobs > 1 else None

    def run(jobs):
        jobs = [j for j in jobs if j[0] not in flights]
        if not jobs:
            return
        t0 = time.perf_counter()
        it = pool.map(_fly, jobs, chunksize=1) if pool else map(_fly, jobs)
        for n, (k, row) in enumerate(it, 1):
            flights[k] = row
            if n % 10 == 0 or n == len(jobs):
                save()
                logging.warning("%d/%d flights (%.1f s)", n, len(jobs), time.perf_counter() - t0)

    def save():
        out_path.write_text(json.dumps({"spec": str(SPEC.relative_to(ROOT)), "comparators": COMPARATORS,
                                        "start": START, "stages": STAGES, "flights": flights,
                                        "candidates": data["candidates"], "chosen": data.get("chosen")},
                                       indent=1, sort_keys=True, default=str))

    comp_tasks = [t for t in tasks if t.controller in COMPARATORS]
    run([(f"{t.controller}|{draw_id(t)}", t, None) for t in comp_tasks])
    comps = {c: {draw_id(t): flights[f"{c}|{draw_id(t)}"] for t in comp_tasks if t.controller == c} for c in COMPARATORS}
    var_tasks = [t for t in tasks if t.controller == "mpfismc_bl_plus"]
    # each tuning scenario once without any perturbation (the nominal flights of the criterion)
    nominal = plan(dataclasses.replace(spec, perturbations=Perturbations(), seeds=1), str(SPEC))
    nom_comp = [t for t in nominal if t.controller in COMPARATORS]
    run([(f"{t.controller}|nominal|{t.scenario_name}", t, None) for t in nom_comp])
    nominal_comps = {c: {t.scenario_name: flights[f"{c}|nominal|{t.scenario_name}"] for t in nom_comp
                         if t.controller == c} for c in COMPARATORS}
    nom_var = [t for t in nominal if t.controller == "mpfismc_bl_plus"]

    def evaluate(points):
        run([(f"plus[{point_key(p)}]|{draw_id(t)}", t, p) for p in points for t in var_tasks]
            + [(f"plus[{point_key(p)}]|nominal|{t.scenario_name}", t, p) for p in points for t in nom_var])
        res = []
        for p in points:
            v = {draw_id(t): flights[f"plus[{point_key(p)}]|{draw_id(t)}"] for t in var_tasks}
            nv = {t.scenario_name: flights[f"plus[{point_key(p)}]|nominal|{t.scenario_name}"] for t in nom_var}
            s = score(v, comps, nv, nominal_comps)
            data["candidates"][point_key(p)] = {"point": p, **s}
            res.append((p, s))
        save()
        return res

    best_p, best_s = evaluate([START])[0]
    start_s = best_s
    for stage in args.stages.split(","):
        for p, s in evaluate(_grid(best_p, STAGES[stage])):
            if rank_key(s) > rank_key(best_s):
                best_p, best_s = p, s
    data["chosen"] = {"point": best_p, "score": best_s, "start_score": start_s,
                      "better_than_start": rank_key(best_s) > rank_key(start_s)}
    save()
    if pool:
        pool.shutdown()
    write_text(data, comps)
    print(OUT_TXT.read_text())
    return 0


def write_text(data: dict, comps) -> None:
    lines = [f"tools/tune_variant.py on {data['spec']} ({len(next(iter(comps.values())))} draws); "
             "win rate = share of draws where mpfismc_bl_plus's position ISE_paper is lower; "
             "feasible = no run diverged, median IADU(U) <= every comparator's and, on each tuning scenario "
             "flown without perturbation (nominal), IADU(U) <= every comparator's", ""]
    any_c = next(iter(data["candidates"].values()))
    lines.append("median IADU(U) of the comparators: " + ", ".join(
        f"{c} {any_c['median_iadu_u'][c]:.3f}" for c in COMPARATORS))
    scns = sorted(any_c["nominal_iadu_u"])
    for scn in scns:
        lines.append(f"nominal {scn}, IADU(U) of the comparators: " + ", ".join(
            f"{c} {any_c['nominal_iadu_u'][scn][c]:.3f}" for c in COMPARATORS))
    lines.append("")
    lines.append("| candidate | wins vs " + " | ".join(COMPARATORS) + " | median ISE_paper pos | median IADU(U) | "
                 + " | ".join(f"nominal IADU(U) {scn}" for scn in scns) + " | diverged | feasible |")
    lines.append("|---|" + "---|" * (len(COMPARATORS) + 4 + len(scns)))
    for k, c in data["candidates"].items():
        lines.append(f"| {k} | " + " | ".join(f"{c['win_rate'][x]:.2f}" for x in COMPARATORS)
                     + f" | {c['median_ise_pos']:.3f} | {c['median_iadu_u']['mpfismc_bl_plus']:.3f} | "
                     + "".join(f"{c['nominal_iadu_u'][scn]['mpfismc_bl_plus']:.3f} | " for scn in scns)
                     + f"{c['diverged']} | " + ("yes" if c["feasible"] else "no") + " |")
    ch = data["chosen"]
    lines += ["", f"chosen: {point_key(ch['point'])}",
              f"  min win rate {ch['score']['min_win']:.2f} (start {ch['start_score']['min_win']:.2f}), "
              f"feasible {ch['score']['feasible']} (start {ch['start_score']['feasible']}), "
              f"better than the start: {ch['better_than_start']}"]
    OUT_TXT.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    sys.exit(main())
