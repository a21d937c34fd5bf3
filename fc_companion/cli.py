"""``fc-companion``: command-line front end (argument parsing, logging setup, exit codes).

Exit status: 0 success, 1 a flight aborted or refused (``run``), 2 bad configuration or usage.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import sys
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")          # before anything imports pymavlink

from fc_common.schema import ConfigError  # noqa: E402

log = logging.getLogger("fc_companion")

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


def config_path(name: str | None, default: str) -> Path:
    """The config given on the command line, or the bundled ``configs/<default>``."""
    return Path(name) if name else CONFIG_DIR / default


def setup_logging(level: str) -> None:
    logging.basicConfig(level=getattr(logging, level.upper(), logging.INFO),
                        format="%(asctime)s %(levelname)-7s %(name)s: %(message)s", stream=sys.stderr)


def _write_json(path: str, data: dict) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(data, indent=2, sort_keys=False, default=float) + "\n")
    log.info("wrote %s", p)


def cmd_repro(args) -> int:
    from .repro import format_table, load_scenario, run_experiment
    sc = load_scenario(config_path(args.config, "paper.yaml"))
    if args.controllers:
        from fc_common.schema import replace_path
        sc = replace_path(sc, "controllers", args.controllers.split(","), "--controllers")
    if args.no_variants:
        sc = dataclasses.replace(sc, variants=())
    results, records = run_experiment(sc, progress=True)
    print(format_table(results))
    if args.json:
        _write_json(args.json, results)
    if args.plots:
        from .plots import plot_flights
        plot_flights(records, args.plots, title=sc.name)
    bad = [n for n, r in results["controllers"].items() if r["status"] != "ok" and n.startswith("mpfismc_bl")]
    return 1 if bad else 0


def cmd_bench(args) -> int:
    from .bench import format_bench, run_bench
    from .repro import load_scenario
    sc = load_scenario(config_path(args.config, "paper.yaml"))
    res = run_bench(sc, repeats=args.repeats)
    print(format_bench(res))
    if args.json:
        _write_json(args.json, res)
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="fc-companion", description=__doc__.splitlines()[0])
    ap.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("repro", help="fly the paper scenario in-process with MPFISMC-BL and every baseline")
    p.add_argument("--config", help="scenario YAML (default configs/paper.yaml)")
    p.add_argument("--json", help="write the results as JSON to PATH")
    p.add_argument("--plots", help="write the paper-style figures (PNG) to DIR")
    p.add_argument("--controllers", help="comma-separated subset of controllers")
    p.add_argument("--no-variants", action="store_true", help="skip the named variant runs")
    p.set_defaults(func=cmd_repro)

    p = sub.add_parser("bench", help="benchmark the controller and the in-process scenario")
    p.add_argument("--config", help="scenario YAML (default configs/paper.yaml)")
    p.add_argument("--json", help="write the figures as JSON to PATH")
    p.add_argument("--repeats", type=int, default=5)
    p.set_defaults(func=cmd_bench)
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:              # argparse: 2 on usage errors, 0 on --help
        return int(exc.code or 0)
    setup_logging(args.log_level)
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        log.error("configuration error: %s", exc)
        return 2


if __name__ == "__main__":
    sys.exit(main())
