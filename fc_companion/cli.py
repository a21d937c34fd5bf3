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

from fc_common.paths import bundled_config, resolve_config  # noqa: E402
from fc_common.schema import ConfigError  # noqa: E402

log = logging.getLogger("fc_companion")


def config_path(name: str | None, default: str) -> Path:
    """The config given on the command line (a path, or the name of a bundled one), or the bundled
    ``<default>``."""
    return resolve_config(name) if name else bundled_config(default)


def setup_logging(level: str) -> None:
    logging.basicConfig(level=getattr(logging, level.upper(), logging.INFO),
                        format="%(asctime)s %(levelname)-7s %(name)s: %(message)s", stream=sys.stderr)


def _write_json(path: str, data: dict) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(data, indent=2, sort_keys=False, default=float) + "\n")
    log.info("wrote %s", p)


def cmd_repro(args) -> int:
    from .inprocess import load_scenario
    from .repro import format_table, run_experiment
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
        from .analysis.plots import plot_flights
        plot_flights(records, args.plots, title=sc.name)
    bad = [n for n, r in results["controllers"].items() if r["status"] != "ok" and n.startswith("mpfismc_bl")]
    return 1 if bad else 0


def _report_bench(name: str, res: dict, table: str, failed: list[str], json_path: str | None) -> int:
    """A bench of flights: its table printed, its JSON written; exit 1 naming every flight that failed
    (its figures are not measured), else 0 whatever the targets say."""
    print(table)
    res["failed_flights"] = failed
    if json_path:
        _write_json(json_path, {name: res})
    for f in failed:
        log.error("not measured: %s", f)
    if failed:
        log.error("bench --%s: %d flight(s) failed", name, len(failed))
    return 1 if failed else 0


def cmd_bench(args) -> int:
    """Reports, never fails on a figure: every target printed ✓/✗ and in the JSON as
    {"value", "target", "met"}; exit 0 whenever everything could be measured, 1 (with the error)
    when something could not."""
    if args.sitl:                           # flight quality on PX4 SIH and ArduPilot SITL: bench/sitl.py
        from .bench import sitl as part
        res = part.run_sitl_bench(args.sitl_dir, speedup=args.sitl_speedup)
        return _report_bench("sitl", res, part.format_sitl_bench(res), part.failed_flights(res), args.json)
    if args.latency:                        # latency compensation over fc-linkem: bench/latency.py
        from .bench import latency as part
        res = part.run_latency_bench(args.sitl_dir, repeats=args.latency_repeats)
        return _report_bench("latency", res, part.format_latency_bench(res), part.failed_flights(res), args.json)
    if args.campaign:                       # what the campaign engines cost: bench/campaign.py
        from .bench import campaign as part
        res = part.run_campaign_bench(args.campaign_flights)
        return _report_bench("campaign", res, part.format_campaign_bench(res), part.failed_flights(res), args.json)
    from .bench.inprocess import bench_figures, machine_load, run_bench
    from .bench.report import figures_json, format_figures, missed
    from .inprocess import load_scenario
    sc = load_scenario(config_path(args.config, "paper.yaml"))
    res: dict = {"machine_load_before": machine_load()}
    errors: list[str] = []
    figs = []
    try:
        res.update(run_bench(sc, repeats=args.repeats))
        figs = bench_figures(res)
        print(format_figures(figs, title="in-process"))
    except Exception as exc:  # noqa: BLE001 - reported as the bench's error, with its reason
        log.exception("in-process bench")
        errors.append(f"in-process bench: {type(exc).__name__}: {exc}")
    try:                                    # what the records' write-through flush costs: bench/records.py
        from .bench.records import records_figures, run_records_bench
        res["records"] = run_records_bench()
        rfigs = records_figures(res["records"])
        print(format_figures(rfigs, title="records written through after every tick (flush on vs off)"))
        figs += rfigs
    except Exception as exc:  # noqa: BLE001
        log.exception("records bench")
        errors.append(f"records bench: {type(exc).__name__}: {exc}")
    if args.udp:
        from .bench.udp import run_udp_bench, udp_figures
        try:
            res["udp"] = run_udp_bench(Path(args.json).parent / "bench-udp" if args.json else None)
            errors += res["udp"].get("errors", [])
            ufigs = udp_figures(res["udp"])
            print(format_figures(ufigs, title="over UDP, real processes"))
            figs += ufigs
        except Exception as exc:  # noqa: BLE001
            log.exception("UDP bench")
            errors.append(f"UDP bench: {type(exc).__name__}: {exc}")
    res["machine_load_after"] = machine_load()
    res["figures"] = figures_json(figs)
    res["errors"] = errors
    with_target = [f for f in figs if f.target is not None]
    miss = missed(figs)
    print(f"{sum(f.met is True for f in with_target)} of {len(with_target)} targets met"
          + (f"; missed: {', '.join(f.key for f in miss)}" if miss else "")
          + f" (load average {res['machine_load_before']['loadavg_1_5_15'][0]:.2f} before, "
            f"{res['machine_load_after']['loadavg_1_5_15'][0]:.2f} after, {os.cpu_count()} CPUs)")
    if args.json:
        _write_json(args.json, res)
    for e in errors:
        log.error("not measured: %s", e)
    return 1 if errors else 0


def cmd_campaign(args) -> int:
    """``campaign SPEC.yaml [...]`` flies a campaign; ``campaign report DIR`` redraws its report."""
    if args.target[0] == "report":
        if len(args.target) != 2:
            log.error("usage: fc-companion campaign report DIR")
            return 2
        from .campaign.report import make_report
        try:
            text, _ = make_report(args.target[1], plots=not args.no_plots)
        except FileNotFoundError as exc:
            log.error("%s", exc)
            return 2
        print(text)
        return 0
    if len(args.target) != 1:
        log.error("usage: fc-companion campaign SPEC.yaml [--engine local|ray] [--workers N] [--out DIR] [--resume]")
        return 2
    if args.workers is not None and args.workers < 1:
        raise ConfigError("--workers", "workers", f"{args.workers} is out of range (allowed: >= 1)")
    if args.address and args.engine != "ray":
        raise ConfigError("--address", "address", "is for --engine ray (a Ray cluster)")
    from .campaign.driver import run_campaign
    from .campaign.report import make_report
    try:
        stats = run_campaign(args.target[0], engine=args.engine, workers=args.workers, address=args.address,
                             out=args.out, resume=args.resume)
    except RuntimeError as exc:             # e.g. engine 'ray' without the extra installed
        log.error("%s", exc)
        return 2
    except KeyboardInterrupt:
        log.error("interrupted: every finished run is in the store; --resume flies the rest")
        return 130
    log.info("campaign: %d runs flown in %.1f s (engine start-up %.2f s), %d stored in %s", stats["flown"],
             stats["wall_s"], stats["startup_s"], stats["stored"], stats["out"])
    text, _ = make_report(stats["out"], plots=not args.no_plots)
    print(text)
    return 0


def _profiles() -> dict[str, str]:
    """``--profile`` → its bundled config: the bundled sim's, and one per autopilot dialect
    (``<name>.yaml``)."""
    from .autopilots import DIALECTS
    return {"sim": "companion.yaml", **{name: f"{name}.yaml" for name in DIALECTS}}


PROFILE_CONFIGS = _profiles()


def deep_merge(base, frag, source: str):
    """``frag`` over ``base``: mappings merged key by key, anything else replaced."""
    if not isinstance(frag, dict):
        raise ConfigError(source, "", f"a config fragment must be a mapping, got {type(frag).__name__}")
    out = dict(base) if isinstance(base, dict) else {}
    for k, v in frag.items():
        out[k] = deep_merge(out.get(k), v, source) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_companion_config(args):
    """The run configuration: --config or the profile's bundled file, then command-line overrides."""
    from fc_common.schema import load_file, load_mapping, read_yaml, replace_path
    from .config import CompanionConfig
    from .trajectory import TrajectoryConfig
    path = config_path(args.config, PROFILE_CONFIGS[args.profile or "sim"])
    if getattr(args, "with_", None):
        # fragments (e.g. `fc-companion identify`'s controller.inner_loop) merged over the file
        data = read_yaml(path) or {}
        for frag in args.with_:
            data = deep_merge(data, read_yaml(frag) or {}, frag)
        cfg = load_mapping(CompanionConfig, data, f"{path} + {' + '.join(args.with_)}")
    else:
        cfg = load_file(CompanionConfig, path)
    if args.profile and args.config and cfg.profile_name != args.profile:
        raise ConfigError("--profile", "profile", f"{args.profile!r} given but {path} is for {cfg.profile_name!r}")
    overrides = [("link.connect", args.connect, "--connect"), ("output.mode", args.mode, "--mode"),
                 ("loop.rate_hz", args.rate, "--rate"), ("log_dir", args.log_dir, "--log-dir"),
                 ("link.signing_key_file", args.signing_key, "--signing-key")]
    if args.lockstep:
        overrides.append(("loop.lockstep", True, "--lockstep"))
    for item in getattr(args, "set", None) or []:
        key, sep, val = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError("--set", item, "expected KEY=VALUE (a dotted key, e.g. loop.rate_hz=50)")
        import yaml
        try:
            value = yaml.safe_load(val)
        except yaml.YAMLError as exc:
            raise ConfigError(f"--set {item}", key.strip(), f"malformed value: {exc}") from exc
        if value is None:
            raise ConfigError(f"--set {item}", key.strip(), "a value is required")
        overrides.append((key.strip(), value, f"--set {item}"))
    for key, value, flag in overrides:
        if value is not None:
            cfg = replace_path(cfg, key, value, flag)
    if args.trajectory:
        if args.trajectory in ("paper", "hover", "waypoints", "helix"):
            cfg = replace_path(cfg, "trajectory.kind", args.trajectory, "--trajectory")
        else:
            data = read_yaml(args.trajectory)
            data = data.get("trajectory", data) if isinstance(data, dict) else data
            traj = load_mapping(TrajectoryConfig, data, args.trajectory)
            cfg = dataclasses.replace(cfg, trajectory=traj)
    try:
        cfg = dataclasses.replace(cfg)      # re-run cross-field checks after the overrides
    except ValueError as exc:
        raise ConfigError(str(path), "(overrides)", str(exc)) from exc
    from .config import output_refusal
    why = output_refusal(cfg)
    if why is not None:
        raise ConfigError(str(path), "controller.kind", why)
    return cfg


def format_run_summary(s: dict) -> str:
    lines = [f"mission: exit {s['exit_code']} - {s['reason']}",
             f"profile {s['profile']}, output {s['output_mode']}, {s['rate_hz']:g} Hz"
             f"{' lockstep' if s['lockstep'] else ''}, trajectory {s['trajectory']}, controller {s['controller']}"]
    f = s.get("flight")
    if f and "window_0_40" not in f:            # position mode: the autopilot's controller flew
        lines.append(f"flown {f['t_end_s']:.2f} s; position error RMS {f['position_error_rms_m']:.3f} m, "
                     f"max {f['position_error_max_m']:.3f} m")
    elif f:
        w, a = f["window_0_40"], f["whole_run"]
        lines.append(f"flown {f['t_end_s']:.2f} s, {f['ticks']} control ticks")
        lines.append(f"{'':8s}{'ISE_paper 0-40':>16s}{'ISE_paper all':>16s}{'ISE all':>12s}{'max |e|':>10s}")
        for n in metrics_states():
            lines.append(f"{n:8s}{w['ise_paper'][n]:16.4f}{a['ise_paper'][n]:16.4f}{a['ise'][n]:12.4f}"
                         f"{f['max_abs_error'][n]:10.3f}")
        lines.append(f"{'':8s}{'IADU 0-40':>16s}{'IADU all':>16s}")
        for n in ("U", "tau_phi", "tau_theta", "tau_psi"):
            lines.append(f"{n:8s}{w['iadu'][n]:16.4f}{a['iadu'][n]:16.4f}")
    lp = s["loop"]
    la, bare, cu, lat = lp["lateness_us"], lp["bare_timer_lateness_us"], lp["compute_us"], lp["state_to_setpoint_us"]
    rate = lp.get("autopilot_clock_rate")
    lines.append(f"loop: {lp['ticks']} ticks, {lp['overruns']} overruns"
                 f"{f', autopilot clock x{rate:.2f}' if rate else ''}; wake-up lateness p50 {la['median']:.0f} us "
                 f"p99 {la['p99']:.0f} us (bare timer p50 {bare['median']:.0f} p99 {bare['p99']:.0f}); "
                 f"processing p50 {cu['median']:.0f} us p99 {cu['p99']:.0f} us; "
                 f"state age at send p50 {lat['median']:.0f} us p99 {lat['p99']:.0f} us")
    c = s["counters"]
    lines.append(f"counters: setpoints {c['setpoints_sent']}, controller errors {c['controller_errors']}, "
                 f"non-finite {c['nonfinite_outputs']}, level-hover ticks {c['level_hover_ticks']}, "
                 f"MPC failures {c['mpc_failures']}, refused frames {sum(c['refused_frames'].values())}")
    return "\n".join(lines)


def metrics_states():
    from .analysis.indices import STATES
    return STATES


def check_writable(path: Path, is_dir: bool) -> str | None:
    """None if ``path`` (a directory to create, or a file to write) can be written; else why not."""
    target = path if is_dir else path.parent
    try:
        if is_dir and path.exists() and not path.is_dir():
            return "exists and is not a directory"
        if not is_dir and path.is_dir():
            return "is a directory"
        target.mkdir(parents=True, exist_ok=True)
        probe = target / f".fc-write-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        return f"not writable ({exc.strerror or exc})"
    return None


def cmd_run(args) -> int:
    import time
    from fc_common.schema import describe_rows
    from .config import CompanionConfig
    if args.describe:
        try:
            for key, typ, rng, default, doc in describe_rows(CompanionConfig):
                print(f"{key:48s} {typ:12s} {rng:34s} {default:24s} {doc}")
        except BrokenPipeError:                 # `| head`: the reader has what it wanted
            sys.stdout = None
        return 0
    from .daemon import Daemon, install_signal_handlers, write_summary
    from .link import LinkError
    from fc_common.mav import SigningKeyError
    cfg = load_companion_config(args)
    # paths first: a summary must never be lost after the flight (it goes into the log directory
    # first, then to --json)
    for path, is_dir, flag in ((cfg.log_dir, True, "--log-dir"), (args.json, False, "--json")):
        if path:
            why = check_writable(Path(path), is_dir)
            if why:
                log.error("%s %s: %s", flag, path, why)
                return 2
    try:
        daemon = Daemon(cfg, progress=not args.quiet)
    except (LinkError, OSError, SigningKeyError) as exc:
        log.error("cannot open the link %s: %s", cfg.link.connect, exc)
        return 2
    install_signal_handlers(daemon)
    if cfg.log_dir:
        daemon.open_records(cfg.log_dir)
    # first heartbeat out before the heavy imports (numpy, osqp, the fuzzy table): tick for a moment
    # so that an autopilot already talking to us is answered at once
    t_end = time.monotonic() + 0.3
    while time.monotonic() < t_end and daemon.link.sent["HEARTBEAT"] == 0:
        daemon.tick(time.monotonic())
        daemon.link.wait(0.01)
    if cfg.output.mode != "position":
        daemon.controllers.start_building()   # imports and the fuzzy table while the link is serviced
    try:
        code = daemon.run()
        if not cfg.loop.lockstep:         # the bare timer loop, once the vehicle needs us no more
            daemon.calibrate_timer(cfg.loop.calibrate_timer_s)
    finally:
        daemon.close()
        if daemon.progress and sys.stderr.isatty():
            sys.stderr.write("\n")
    summary = daemon.summary()
    if cfg.log_dir:
        write_summary(daemon, Path(cfg.log_dir) / "summary.json")
    print(format_run_summary(summary))
    if args.json:
        try:
            write_summary(daemon, args.json)
        except OSError as exc:
            log.error("--json %s: %s (the summary is in %s)", args.json, exc.strerror or exc,
                      Path(cfg.log_dir) / "summary.json" if cfg.log_dir else "nowhere else")
            return 2 if code == 0 else code
    return code


def cmd_identify(args) -> int:
    """``fc-companion identify``: attitude doublets in flight, first order + delay fitted per axis,
    a ``controller.inner_loop`` fragment written (fc_companion/identify.py)."""
    from fc_common.schema import replace_path
    from .identify import identify_config, run_identify
    args.mode, args.trajectory, args.rate = None, None, getattr(args, "rate", None)
    cfg = load_companion_config(args)
    if not cfg.log_dir:
        cfg = replace_path(cfg, "log_dir", "out/identify", "identify")
    for key, value, flag in (("controller.excitation.amplitude_rad", args.amplitude, "--amplitude"),
                             ("controller.excitation.step_s", args.step, "--step"),
                             ("controller.excitation.repeats", args.repeats, "--repeats"),
                             ("controller.excitation.axes", args.axes.split(",") if args.axes else None, "--axes"),
                             ("controller.excitation.inner", args.controller, "--controller")):
        if value is not None:
            cfg = replace_path(cfg, key, value, flag)
    cfg = identify_config(cfg)
    out = Path(args.out) if args.out else Path(cfg.log_dir) / "inner_loop.yaml"
    code, report = run_identify(cfg, out)
    for axis, f in report.get("fits", {}).items():
        print(f"{axis:6s} tau {f['tau_s']:.4f} s  delay {f['delay_s']:.4f} s  offset {f['offset']:+.4f} rad  "
              f"rmse {f['rmse']:.2e} rad  r2 {f['r2']:.4f}  ({f['n']} samples)")
    if "fragment" in report:
        print(f"wrote {report['fragment']}")
    else:
        print(f"identify failed: {report.get('error', 'flight exit ' + str(report.get('flight_exit')))}")
    if args.json:
        _write_json(args.json, report)
    return code


def cmd_plot(args) -> int:
    """Exit 2 with one line naming the path when there is nothing to plot or nowhere to write."""
    from .analysis.flight_csv import read_flight_csv
    d = Path(args.dir)
    csv_path = d / "flight.csv"
    if not d.is_dir():
        log.error("%s: %s", d, "not a directory" if d.exists() else "no such directory")
        return 2
    if not csv_path.is_file():
        log.error("%s: no flight.csv in this directory (a run's --log-dir holds one)", d)
        return 2
    try:
        rec = read_flight_csv(csv_path)
    except (OSError, ValueError, KeyError, csv_error()) as exc:
        why = f"missing column {exc}" if isinstance(exc, KeyError) else str(exc).replace(f"{csv_path}: ", "")
        log.error("%s: not a readable flight CSV: %s", csv_path, why)
        return 2
    out = Path(args.out) if args.out else d / "plots"
    try:
        out.mkdir(parents=True, exist_ok=True)
        if not os.access(out, os.W_OK):
            raise PermissionError("not writable")
    except OSError as exc:
        log.error("%s: cannot write the figures there: %s", out, exc.strerror or exc)
        return 2
    from .analysis.plots import plot_flights
    files = plot_flights({"flight": rec}, out, title=d.name)
    print("\n".join(str(f) for f in files))
    return 0


def csv_error():
    import csv
    return csv.Error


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
    p.add_argument("--udp", action=argparse.BooleanOptionalAction, default=True,
                   help="also the figures over UDP with real processes (about 2 minutes)")
    p.add_argument("--campaign", action="store_true",
                   help="only the campaign figures: N paper flights in a plain loop, the local engine and Ray "
                        "at 1 and 2 workers (about 4 minutes for 200)")
    p.add_argument("--campaign-flights", type=int, default=200, metavar="N", help="flights of --campaign (200)")
    p.add_argument("--sitl", action="store_true",
                   help="only the SITL flight-quality figures: every controller and the autopilot's own position "
                        "controller on PX4 SIH and ArduPilot SITL (PX4_SITL_DIR, ARDUPILOT_SITL_DIR or the default "
                        "folders)")
    p.add_argument("--sitl-dir", help="keep the SITL (or --latency) flights' records here (default: a temporary folder)")
    p.add_argument("--latency", action="store_true",
                   help="only the latency-compensation figures: real-time flights direct and through fc-linkem "
                        "(50 +- 20 ms each way), ISE ratios (about 3 minutes)")
    p.add_argument("--latency-repeats", type=int, default=1, metavar="N", help="flights of each --latency case (1)")
    p.add_argument("--sitl-speedup", type=float, default=5.0, help="SITL speed-up of --sitl (5)")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("campaign", help="Monte Carlo campaign from a spec (or: campaign report DIR)")
    p.add_argument("target", nargs="+", metavar="SPEC.yaml | report DIR",
                   help="the campaign spec (configs/campaigns/*.yaml), or 'report DIR' to redraw a report")
    p.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="local: a process pool (default); ray: Ray (the [ray] extra)")
    p.add_argument("--workers", type=int, help="worker processes (default: the core count; ray: its CPUs)")
    p.add_argument("--address", help="ray: 'auto' or a cluster address (default: a local Ray)")
    p.add_argument("--out", help="results directory (default out/campaigns/<spec name>)")
    p.add_argument("--resume", action="store_true", help="continue the campaign in --out (same spec)")
    p.add_argument("--no-plots", action="store_true", help="tables only, no figures")
    p.set_defaults(func=cmd_campaign)

    p = sub.add_parser("run", help="fly a vehicle over MAVLink (bundled sim, PX4 OFFBOARD, ArduPilot GUIDED_NOGPS)")
    p.add_argument("--config", help="YAML (default: the profile's configs/companion.yaml, px4.yaml, ardupilot.yaml)")
    p.add_argument("--connect", help="MAVLink URL, e.g. udpin:127.0.0.1:14540, tcp:HOST:PORT, /dev/ttyACM0,921600")
    p.add_argument("--profile", choices=tuple(PROFILE_CONFIGS))
    p.add_argument("--mode", choices=("attitude", "rates", "torque", "position"),
                   help="output mode (position: the autopilot's own position controller flies the reference)")
    p.add_argument("--trajectory", help="paper, hover, waypoints, helix, or a YAML file with a trajectory")
    p.add_argument("--rate", type=float, help="control rate, Hz")
    p.add_argument("--lockstep", action="store_true", help="tick on each sim state, echo its stamp")
    p.add_argument("--log-dir", help="write flight.csv, flight.tlog and summary.json here")
    p.add_argument("--json", help="write the summary as JSON to PATH")
    p.add_argument("--signing-key", help="file with the 32-byte MAVLink 2 signing key")
    p.add_argument("--with", dest="with_", action="append", default=[], metavar="FRAGMENT.yaml",
                   help="merge a config fragment over --config (repeatable), e.g. the controller.inner_loop "
                        "that `fc-companion identify` wrote")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config key (dotted, YAML value; repeatable), e.g. --set mission.takeoff_alt_m=2")
    p.add_argument("--describe", action="store_true", help="print every config key with type, range, default; exit")
    p.add_argument("--quiet", action="store_true", help="no progress line while flying")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("identify", help="measure the autopilot's attitude loop in flight (first order + delay "
                                        "per axis) and write a controller.inner_loop fragment")
    p.add_argument("--config", help="YAML (default: the profile's configs/companion.yaml, px4.yaml, ardupilot.yaml)")
    p.add_argument("--connect", help="MAVLink URL, e.g. udpin:127.0.0.1:14540")
    p.add_argument("--profile", choices=tuple(PROFILE_CONFIGS))
    p.add_argument("--lockstep", action="store_true", help="tick on each sim state, echo its stamp")
    p.add_argument("--log-dir", help="the flight's records (default out/identify)")
    p.add_argument("--out", help="the fragment (default LOG_DIR/inner_loop.yaml)")
    p.add_argument("--json", help="write the fits as JSON to PATH")
    p.add_argument("--signing-key", help="file with the 32-byte MAVLink 2 signing key")
    p.add_argument("--controller", help="the controller holding position meanwhile (default mpfismc_bl)")
    p.add_argument("--amplitude", type=float, help="doublet size, rad (default 0.06, at most 0.2)")
    p.add_argument("--step", type=float, help="duration of each half of a doublet, s (default 0.8)")
    p.add_argument("--repeats", type=int, help="doublets per axis (default 2)")
    p.add_argument("--axes", help="comma-separated: roll,pitch[,yaw] (default roll,pitch)")
    p.set_defaults(func=cmd_identify)

    p = sub.add_parser("plot", help="paper-style figures from a flight's CSV (a run's --log-dir)")
    p.add_argument("dir", help="the run's log directory (holding flight.csv)")
    p.add_argument("--out", help="figure directory (default DIR/plots)")
    p.set_defaults(func=cmd_plot)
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
