"""Campaign engines and the store: identical results on any engine and worker count, nothing lost when
the driver or a worker is SIGKILLed, failing runs as rows with their status, the report from the
store alone. Real processes (the CLI, its pool workers), real SQLite, short flights."""
import json
import os
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import psutil
import pytest

from fc_companion import cli
from fc_companion.campaign.driver import run_campaign
from fc_companion.campaign.report import analyse, make_report
from fc_companion.campaign.store import RESULT_COLUMNS, Store

REPO = Path(__file__).resolve().parent.parent

SPEC20 = """
name: twenty
scenarios: [paper]
controllers: [mpfismc_bl, ismc_bl_kmax]
seeds: 10
duration_s: 3.0
comparison_window_s: [0, 3]
max_error_after_s: 1.0
perturbations:
  gust_amplitude_scale: {dist: uniform, lo: 0.5, hi: 2.0, per_event: true}
  gust_time_shift_s: {dist: uniform, lo: -3.0, hi: 0.0}
  mass_error_frac: {dist: truncnormal, mean: 0.0, std: 0.1, lo: -0.2, hi: 0.2}
  link_delay_ms: {dist: choice, values: [0, 3, 10]}
  pos_noise_m: {dist: uniform, lo: 0.0, hi: 0.01}
"""


def write(tmp_path, text, name="spec.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def result_rows(out):
    db = sqlite3.connect(Path(out) / Store.FILE)
    try:
        return db.execute(f"SELECT {', '.join(RESULT_COLUMNS)} FROM runs ORDER BY run_key").fetchall()
    finally:
        db.close()


def stored(out) -> int:
    try:
        db = sqlite3.connect(Path(out) / Store.FILE, timeout=5)
        try:
            return db.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
        finally:
            db.close()
    except sqlite3.Error:
        return 0


def tables(out):
    """The report's tables as data (the result, without the execution figures)."""
    s = Store(out, create=False)
    try:
        rows, ctrls = s.rows(), s.get_meta("spec")["controllers"]
    finally:
        s.close()
    return json.dumps(analyse(rows, ctrls), sort_keys=True)


@pytest.fixture(scope="module")
def local_twenty(tmp_path_factory):
    d = tmp_path_factory.mktemp("twenty")
    spec = write(d, SPEC20)
    stats = run_campaign(str(spec), "local", workers=2, out=str(d / "w2"), progress=False)
    assert stats["flown"] == stats["planned"] == 20
    return spec, d / "w2"


@pytest.mark.slow                # long: not in make test-fast
def test_worker_count_does_not_change_a_bit(local_twenty, tmp_path):
    spec, out2 = local_twenty
    run_campaign(str(spec), "local", workers=1, out=str(tmp_path / "w1"), progress=False)
    a, b = result_rows(out2), result_rows(tmp_path / "w1")
    assert len(a) == 20 and a == b                     # draws, statuses and metrics as stored, float for float
    assert tables(out2) == tables(tmp_path / "w1")
    assert {r[6] for r in a} == {"ok"}
    # the draws did act: no two seeds flew the same metrics
    ise = [json.loads(r[9])["ise_pos"] for r in a]
    assert len(set(ise)) == 20


@pytest.mark.ray
@pytest.mark.xdist_group("ray")   # one Ray instance at a time (make test: --dist loadgroup)
@pytest.mark.slow                # long: not in make test-fast
# Ray's start-up and the 20 runs: 20 s on a quiet machine, 74 s beside one busy loop, over 120 s with
# both cores held by busy loops (as the other Ray tests, a bound for a starved machine)
@pytest.mark.timeout(400)
def test_ray_engine_gives_the_local_tables(local_twenty, tmp_path):
    pytest.importorskip("ray", reason="the [ray] extra is not installed (pip install 'fc-companion[ray]')")
    spec, out_local = local_twenty
    stats = run_campaign(str(spec), "ray", workers=2, out=str(tmp_path / "ray"), progress=False)
    assert stats["flown"] == 20
    assert result_rows(tmp_path / "ray") == result_rows(out_local)
    assert tables(tmp_path / "ray") == tables(out_local)
    s = Store(tmp_path / "ray", create=False)
    assert {r["engine"] for r in s.rows()} == {"ray"}
    s.close()


def campaign_cmd(spec, out, *extra):
    return [sys.executable, "-m", "fc_companion.cli", "campaign", str(spec), "--out", str(out), "--workers", "2",
            "--no-plots", *extra]


SLOW = SPEC20.replace("seeds: 10", "seeds: 15").replace("duration_s: 3.0", "duration_s: 6.0")


def start_driver(spec, out):
    env = dict(os.environ, MAVLINK20="1")
    return subprocess.Popen(campaign_cmd(spec, out), cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


def wait_for_rows(out, n, proc, timeout_s=120.0):
    deadline = time.monotonic() + timeout_s
    while stored(out) < n:
        assert proc.poll() is None, f"driver exited early: {proc.stderr.read()[-2000:]}"
        assert time.monotonic() < deadline, "no progress"
        time.sleep(0.005)


def flight_records(out) -> dict[str, list[tuple]]:
    """run key -> its flights as (attempt, outcome, status, reason), in attempt order."""
    db = sqlite3.connect(Path(out) / Store.FILE)
    try:
        recs = db.execute("SELECT run_key, attempt, outcome, status, reason FROM flights ORDER BY run_key, attempt")
        out_ = {}
        for key, *rest in recs:
            out_.setdefault(key, []).append(tuple(rest))
        return out_
    finally:
        db.close()


def assert_complete(out, planned):
    """Every planned run stored once, and flown to a stored result exactly once: one ``stored`` flight
    per key, no duplicate, attempts numbered 1..n. Returns the flight records for more checks."""
    db = sqlite3.connect(Path(out) / Store.FILE)
    keys = [k for (k,) in db.execute("SELECT run_key FROM runs")]
    plan = set(json.loads(db.execute("SELECT value FROM meta WHERE key='plan_keys'").fetchone()[0]))
    statuses = {s for (s,) in db.execute("SELECT status FROM runs")}
    db.close()
    assert len(keys) == len(set(keys)) == planned and set(keys) == plan
    assert statuses == {"ok"}, statuses
    fl = flight_records(out)
    assert set(fl) == plan, set(fl) ^ plan
    for key, recs in fl.items():
        outcomes = [r[1] for r in recs]
        assert [r[0] for r in recs] == list(range(1, len(recs) + 1)), (key, recs)
        assert outcomes.count("stored") == 1 and outcomes[-1] == "stored" and "duplicate" not in outcomes, (key, recs)
    return fl


@pytest.mark.slow                # long: not in make test-fast
def test_sigkill_of_the_driver_loses_no_finished_run(tmp_path):
    spec = write(tmp_path, SLOW)
    out = tmp_path / "out"
    drv = start_driver(spec, out)
    try:
        wait_for_rows(out, 12, drv)
        workers = [c.pid for c in psutil.Process(drv.pid).children()]
        drv.kill()
        drv.wait(10)
    finally:
        if drv.poll() is None:
            drv.kill()
            drv.wait(10)
    before = {r[0]: r for r in result_rows(out)}
    assert 12 <= len(before) < 30
    # the pool's workers die with the driver (PR_SET_PDEATHSIG): nothing flies on unobserved
    deadline = time.monotonic() + 10
    while any(psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE for p in workers):
        assert time.monotonic() < deadline, "pool workers outlived the driver"
        time.sleep(0.05)
    stats = run_campaign(str(spec), "local", workers=2, out=str(out), resume=True, progress=False)
    assert (stats["planned"], stats["already_done"], stats["flown"]) == (30, len(before), 30 - len(before))
    after = {r[0]: r for r in result_rows(out)}
    assert all(after[k] == before[k] for k in before)          # finished runs kept as they were
    assert_complete(out, 30)


@pytest.mark.slow                # long: not in make test-fast
def test_sigkill_of_a_worker_reruns_its_runs(tmp_path):
    spec = write(tmp_path, SLOW)
    out = tmp_path / "out"
    drv = start_driver(spec, out)
    try:
        wait_for_rows(out, 8, drv)
        victims = psutil.Process(drv.pid).children()
        assert victims, "no pool worker found"
        before = {r[0] for r in result_rows(out)}
        victims[0].kill()
        rc = drv.wait(120)
        err = drv.stderr.read()
    finally:
        if drv.poll() is None:
            drv.kill()
            drv.wait(10)
    assert rc == 0, err[-3000:]
    assert "a worker process died" in err
    fl = assert_complete(out, 30)
    # the runs in flight in the broken pool (at most its window, 2 per worker) were flown twice: attempt 1
    # lost to the worker's death, attempt 2 stored; every other run once; the log names each re-flown run
    twice = {k for k, recs in fl.items() if len(recs) > 1}
    assert 1 <= len(twice) <= 4 and not twice & before, (twice, before)
    for k in twice:
        assert [r[:2] for r in fl[k]] == [(1, "lost"), (2, "stored")], fl[k]
        assert fl[k][0][2] is None and "worker process died" in fl[k][0][3], fl[k]
        assert f"run {k} re-flown: attempt 2" in err, err[-3000:]
    assert all([r[:2] for r in recs] == [(1, "stored")] for k, recs in fl.items() if k not in twice)
    stats = run_campaign(str(spec), "local", workers=2, out=str(out), resume=True, progress=False)
    assert (stats["already_done"], stats["flown"]) == (30, 0)
    assert (stats["reflown"], stats["duplicates"]) == ({}, [])
    text, data = make_report(out, plots=False)
    assert f"Execution: {len(twice)} runs re-flown after a worker death ({len(twice)} attempts lost" in text
    assert "0 duplicate rows refused" in text
    ex = data["execution"]
    assert (ex["reflown_runs"], set(ex["reflown"]), ex["lost_attempts"], ex["duplicate_rows"]) == (
        len(twice), twice, len(twice), 0)
    assert ex["flights"] == 30 + len(twice)


@pytest.mark.slow                # long: not in make test-fast
def test_failing_runs_are_rows_with_their_status(tmp_path, capsys):
    spec = write(tmp_path, """
    name: failing
    scenarios: [paper]
    controllers: [mpfismc_bl, ismc_bl_kmin]
    seeds: 4
    duration_s: 12.0
    perturbations:
      gust_amplitude_scale: {dist: choice, values: [1.0, 6.0]}
    """)
    assert cli.main(["campaign", str(spec), "--out", str(tmp_path / "a"), "--workers", "2"]) == 0
    rows = Store(tmp_path / "a", create=False).rows()
    assert len(rows) == 8
    by = {(r["controller"], r["draw"]["gust_amplitude_scale"]): r["status"] for r in rows}
    assert by[("ismc_bl_kmin", 6.0)] in ("fly_away", "diverged"), by
    assert by[("mpfismc_bl", 1.0)] == "ok"
    text = capsys.readouterr().out
    assert "fly_away" in text or "diverged" in text
    for f in ("box_metrics.png", "cdf_errors.png", "failure_map.png"):
        assert (tmp_path / "a" / "figures" / f).stat().st_size > 10_000
    # a draw the plant cannot fly (too heavy for its motors) and a wall-time limit: rows, not a dead campaign
    spec2 = write(tmp_path, """
    name: broken
    scenarios: [rigid_body_dryden]
    controllers: [pid_cascade]
    seeds: 2
    duration_s: 6.0
    run_timeout_s: 0.01
    perturbations:
      mass_error_frac: {dist: choice, values: [0.0, 1.0]}
      thrust_limit_n: {dist: fixed, value: 14.0}
    """, "broken.yaml")
    assert cli.main(["campaign", str(spec2), "--out", str(tmp_path / "b"), "--workers", "1", "--no-plots"]) == 0
    rows = {r["draw"]["mass_error_frac"]: r for r in Store(tmp_path / "b", create=False).rows()}
    assert rows[1.0]["status"] == "crashed" and "cannot hover" in rows[1.0]["reason"]
    assert rows[0.0]["status"] == "timeout" and rows[0.0]["metrics"]["t_end_s"] < 6.0


@pytest.mark.slow                # long: not in make test-fast
def test_report_redraws_from_the_store_alone(local_twenty, tmp_path, capsys):
    _spec, out = local_twenty
    copy = tmp_path / "copy"
    copy.mkdir()
    src = sqlite3.connect(Path(out) / Store.FILE)
    dst = sqlite3.connect(copy / Store.FILE)
    src.backup(dst)                                     # only the database: no spec file, no figures
    src.close()
    dst.close()
    assert cli.main(["campaign", "report", str(copy)]) == 0
    text = capsys.readouterr().out
    assert "| mpfismc_bl | 10 |" in text and "win rate" in text
    data = json.loads((copy / "report.json").read_text())
    st = data["results"]["stats"]["mpfismc_bl"]["ise_pos"]
    ise = sorted(json.loads(r[9])["ise_pos"] for r in result_rows(out) if r[3] == "mpfismc_bl")
    assert st["n"] == 10 and st["median"] == pytest.approx((ise[4] + ise[5]) / 2, rel=1e-12)
    assert st["ci95"][0] <= st["mean"] <= st["ci95"][1]
    assert (copy / "figures" / "failure_map.png").exists()
    assert cli.main(["campaign", "report", str(tmp_path / "nothing")]) == 2


@pytest.mark.e2e
def test_over_udp_flies_the_same_runs_through_the_sim_and_the_daemon(tmp_path):
    """The same draws over MAVLink (fc-sim + fc-companion run in lockstep, torque mode) as in-process:
    the tracking indices agree closely (docs/results.md, the UDP table: torque mode reproduces in-process)."""
    text = """
    name: udp
    scenarios: [paper]
    controllers: [mpfismc_bl]
    seeds: 2
    duration_s: 8.0
    comparison_window_s: [0, 8]
    perturbations:
      gust_amplitude_scale: {dist: uniform, lo: 0.5, hi: 1.5}
      mass_error_frac: {dist: uniform, lo: -0.1, hi: 0.1}
    """
    inproc = run_campaign(str(write(tmp_path, text, "a.yaml")), "local", workers=2, out=str(tmp_path / "a"),
                          progress=False)
    udp = run_campaign(str(write(tmp_path, text + "over: udp\n", "b.yaml")), "local", workers=2,
                       out=str(tmp_path / "b"), progress=False)
    assert inproc["flown"] == udp["flown"] == 2
    a = {r["seed"]: r for r in Store(tmp_path / "a", create=False).rows()}
    b = {r["seed"]: r for r in Store(tmp_path / "b", create=False).rows()}
    for s in (0, 1):
        assert a[s]["draw"] == b[s]["draw"]
        assert a[s]["status"] == "ok" and b[s]["status"].split(":")[0] == "ok", b[s]["reason"]
        ia, ib = a[s]["metrics"]["ise_paper_pos"], b[s]["metrics"]["ise_paper_pos"]
        assert abs(ia - ib) < 0.1 * ia, (ia, ib)
    assert a[0]["metrics"]["ise_paper_pos"] != a[1]["metrics"]["ise_paper_pos"]
