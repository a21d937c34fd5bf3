"""The improved variant's evaluation tables and figures from the campaigns' stores (``fc-companion
campaign`` of configs/campaigns/paper_gusts.yaml, rigid_body_envelope.yaml, paper_model_errors.yaml).

Per campaign and comparator (mpfismc_bl, ismc_bl_kmax, pid_cascade, se3_geometric), on the same draws:
* paired win rate of mpfismc_bl_plus on position ISE_paper (x+y+z): share of the draws where the
  variant's is lower (ties ½; a run not flown to the end loses against one that was), with the 95 %
  Wilson score interval;
* the median of each controller's IADU(U) over its runs flown to the end, with a 95 % bootstrap CI
  (percentile, 2000 resamples, seed 0);
* runs not ok (diverged, nan, fly-away, crashed, timeout) per controller.
Targets (printed ✓/✗): win rate ≥ 0.8 against each, the variant's median IADU(U) ≤ each's, none diverged.
Beside them, where the campaign flew it, ismc_bl_plus_kmax (the variant with its MPC off, k = k_max):
the variant against it, paired, on position ISE_paper and on IADU(U), over all draws and per link delay.

    .venv/bin/python tools/eval_variant.py DIR [DIR ...] [--figures docs/figures] [--json tools/data/eval_variant.json]
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fc_companion.campaign.report import bootstrap_ci  # noqa: E402
from fc_companion.campaign.store import Store  # noqa: E402

VARIANT = "mpfismc_bl_plus"
COMPARATORS = ("mpfismc_bl", "ismc_bl_kmax", "pid_cascade", "se3_geometric")
# the variant with its MPC off at fixed k_max: not a comparator of the targets, the measure of what
# the variant's online gains are worth (the mpc_vs_fixed tables)
MPC_OFF = "ismc_bl_plus_kmax"
METRIC = "ise_paper_pos"


def wilson(k: float, n: int, z: float = 1.959964) -> tuple[float, float]:
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    den = 1.0 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, c - h), min(1.0, c + h))


def _ok(r) -> bool:
    return r is not None and r["status"].split(":")[0] == "ok"


def paired_rate(ds, a: str, b: str, metric: str) -> dict:
    """Share of the draws where ``a``'s metric is lower than ``b``'s (ties ½, a run not ok loses), Wilson CI."""
    wins = []
    for d in ds:
        if a not in d or b not in d:
            continue
        ra, rb = d[a], d[b]
        if _ok(ra) and _ok(rb):
            x, y = ra["metrics"][metric], rb["metrics"][metric]
            wins.append(1.0 if x < y else (0.5 if x == y else 0.0))
        else:
            wins.append(1.0 if _ok(ra) else (0.0 if _ok(rb) else 0.5))
    n, k = len(wins), float(np.sum(wins))
    return {"pairs": n, "win_rate": k / n if n else math.nan, "wilson95": list(wilson(k, n))}


def analyse_store(directory: Path) -> dict:
    st = Store(directory, create=False)
    try:
        rows = st.rows()
        spec = st.get_meta("spec") or {}
        keys = set(st.get_meta("plan_keys") or [])
    finally:
        st.close()
    if keys:
        rows = [r for r in rows if r["run_key"] in keys]
    draws: dict = {}
    for r in rows:
        draws.setdefault((r["scenario"], r["seed"]), {})[r["controller"]] = r
    ctrls = [VARIANT] + [c for c in COMPARATORS if any(c in d for d in draws.values())]
    extra = [MPC_OFF] if any(MPC_OFF in d for d in draws.values()) else []
    out = {"campaign": spec.get("name", directory.name), "draws": len(draws), "controllers": {}, "paired": {}}
    for c in ctrls + extra:
        rs = [d[c] for d in draws.values() if c in d]
        iadu = np.array([r["metrics"]["iadu_thrust_n"] for r in rs if _ok(r)], float)
        ise = np.array([r["metrics"][METRIC] for r in rs if _ok(r)], float)
        out["controllers"][c] = {
            "runs": len(rs), "not_ok": sum(not _ok(r) for r in rs),
            "median_iadu_u": float(np.median(iadu)) if iadu.size else math.nan,
            "median_iadu_u_ci95": list(bootstrap_ci(iadu, stat=np.median)) if iadu.size else [math.nan, math.nan],
            "median_ise_pos": float(np.median(ise)) if ise.size else math.nan,
            "median_ise_pos_ci95": list(bootstrap_ci(ise, stat=np.median)) if ise.size else [math.nan, math.nan],
            "mean_ise_pos": float(np.mean(ise)) if ise.size else math.nan,
        }
    v_iadu = out["controllers"][VARIANT]["median_iadu_u"]
    for c in ctrls[1:]:
        wins, ratios = [], []
        for d in draws.values():
            if VARIANT not in d or c not in d:
                continue
            a, b = d[VARIANT], d[c]
            if _ok(a) and _ok(b):
                x, y = a["metrics"][METRIC], b["metrics"][METRIC]
                wins.append(1.0 if x < y else (0.5 if x == y else 0.0))
                ratios.append(x / y if y > 0 else math.nan)
            else:
                wins.append(1.0 if _ok(a) else (0.0 if _ok(b) else 0.5))
        n = len(wins)
        k = float(np.sum(wins))
        lo, hi = wilson(k, n)
        c_iadu = out["controllers"][c]["median_iadu_u"]
        out["paired"][c] = {"pairs": n, "win_rate": k / n if n else math.nan, "wilson95": [lo, hi],
                            "median_ise_ratio": float(np.nanmedian(ratios)) if ratios else math.nan,
                            "win_target_met": bool(n and k / n >= 0.8),
                            "iadu_target_met": bool(v_iadu <= c_iadu)}
    out["none_diverged"] = out["controllers"][VARIANT]["not_ok"] == 0
    # the faithful MPC's online gains against the same laws at fixed k_max (and the variant against
    # both), on position ISE and on IADU(U), over all draws and per drawn link delay
    out["mpc_vs_fixed"] = {}
    for a, b in (("mpfismc_bl", "ismc_bl_kmax"), (VARIANT, "ismc_bl_kmax"), (VARIANT, MPC_OFF)):
        if a not in ctrls + extra or b not in ctrls + extra:
            continue
        groups: dict = {"all": list(draws.values())}
        for d in draws.values():
            r = next(iter(d.values()))
            if "link_delay_ms" in r["draw"]:
                groups.setdefault(f"link_delay_ms={r['draw']['link_delay_ms']:g}", []).append(d)
        res_ab = {}
        for g, ds in sorted(groups.items()):
            res_ab[g] = {m: paired_rate(ds, a, b, m) for m in (METRIC, "iadu_thrust_n")}
        out["mpc_vs_fixed"][f"{a} vs {b}"] = res_ab
    out["_rows"] = draws
    return out


def format_campaign(res: dict) -> str:
    mark = lambda b: "✓" if b else "✗"   # noqa: E731
    lines = [f"### {res['campaign']} ({res['draws']} draws)", "",
             "| comparator | variant wins on position ISE_paper | 95 % Wilson CI | median ISE ratio variant/other | "
             "median IADU(U) variant vs other [N] | targets (≥ 80 %, IADU ≤) |", "|---|---|---|---|---|---|"]
    v = res["controllers"][VARIANT]
    for c, p in res["paired"].items():
        o = res["controllers"][c]
        lines.append(f"| {c} | {100 * p['win_rate']:.0f} % ({p['pairs']}) | [{100 * p['wilson95'][0]:.0f}, "
                     f"{100 * p['wilson95'][1]:.0f}] % | {p['median_ise_ratio']:.3f} | {v['median_iadu_u']:.2f} vs "
                     f"{o['median_iadu_u']:.2f} | {mark(p['win_target_met'])} {mark(p['iadu_target_met'])} |")
    lines += ["", "| controller | runs | not ok | median ISE_paper x+y+z [95 % CI] | mean | median IADU(U) [95 % CI] |",
              "|---|---|---|---|---|---|"]
    for c, s in res["controllers"].items():
        lines.append(f"| {c} | {s['runs']} | {s['not_ok']} | {s['median_ise_pos']:.2f} [{s['median_ise_pos_ci95'][0]:.2f}, "
                     f"{s['median_ise_pos_ci95'][1]:.2f}] | {s['mean_ise_pos']:.2f} | {s['median_iadu_u']:.2f} "
                     f"[{s['median_iadu_u_ci95'][0]:.2f}, {s['median_iadu_u_ci95'][1]:.2f}] |")
    lines.append(f"\nvariant runs not ok: {v['not_ok']} {mark(res['none_diverged'])}\n")
    for pair, groups in res.get("mpc_vs_fixed", {}).items():
        lines += [f"{pair}: share of draws where the first is lower (95 % Wilson CI)", "",
                  "| draws | pairs | position ISE_paper | IADU(U) |", "|---|---|---|---|"]
        for g, m in groups.items():
            p, q = m[METRIC], m["iadu_thrust_n"]
            lines.append(f"| {g} | {p['pairs']} | {100 * p['win_rate']:.0f} % [{100 * p['wilson95'][0]:.0f}, "
                         f"{100 * p['wilson95'][1]:.0f}] | {100 * q['win_rate']:.0f} % [{100 * q['wilson95'][0]:.0f}, "
                         f"{100 * q['wilson95'][1]:.0f}] |")
        lines.append("")
    return "\n".join(lines)


def figure(res: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    draws = res["_rows"]
    ctrls = list(res["controllers"])
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    for i, c in enumerate(ctrls):
        ise = [d[c]["metrics"][METRIC] for d in draws.values() if c in d and _ok(d[c])]
        iadu = [d[c]["metrics"]["iadu_thrust_n"] for d in draws.values() if c in d and _ok(d[c])]
        if not ise:
            continue
        jit = np.random.default_rng(i).uniform(-0.18, 0.18, len(ise))
        ax[0].scatter(np.asarray(iadu), np.asarray(ise), s=9, alpha=0.55, label=c)
        ax[1].boxplot([ise], positions=[i], widths=0.6, showfliers=False)
        ax[1].scatter(i + jit, ise, s=5, alpha=0.4)
    ax[0].set_xlabel("IADU(U) [N]")
    ax[0].set_ylabel("position ISE_paper x+y+z [m²]")
    ax[0].set_yscale("log")
    ax[0].legend(fontsize=7)
    ax[0].set_title("per run: thrust effort vs position error")
    ax[1].set_xticks(range(len(ctrls)), [c.replace("_", "\n", 1) for c in ctrls], fontsize=7)
    ax[1].set_yscale("log")
    ax[1].set_ylabel("position ISE_paper x+y+z [m²]")
    ax[1].set_title("position ISE_paper per controller")
    fig.suptitle(f"{res['campaign']}: {res['draws']} draws")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", help="campaign result directories (out/campaigns/NAME)")
    ap.add_argument("--figures", help="write findings_<campaign>.png here")
    ap.add_argument("--json", help="write the tables as JSON here")
    args = ap.parse_args(argv)
    allres = []
    for d in args.dirs:
        res = analyse_store(Path(d))
        print(format_campaign(res))
        if args.figures:
            figure(res, Path(args.figures) / f"findings_{res['campaign']}.png")
        allres.append({k: v for k, v in res.items() if k != "_rows"})
    if args.json:
        Path(args.json).write_text(json.dumps(allres, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
