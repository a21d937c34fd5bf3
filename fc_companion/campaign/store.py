"""The results store: one SQLite database per campaign (``DIR/results.sqlite``), one row per
finished run, keyed by the run key.

Why SQLite in WAL mode: each finished run is one small transaction appended to the write-ahead log
(no rewrite of what is there, unlike a Parquet file, which would have to be written per run and
compacted later); a committed row survives a SIGKILL of the writer (the commit is in the WAL file
before ``commit()`` returns; ``synchronous=NORMAL`` gives up only the last commits on a power cut,
which ``--resume`` reruns); the PRIMARY KEY makes "every run exactly once" a constraint rather than a
hope; readers (``campaign report``) can read while the campaign writes; and it is in the standard
library. Only the driver writes (workers return rows), so there is one writer.
"""
from __future__ import annotations

import json
import math
import sqlite3
import time
from pathlib import Path

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    run_key TEXT PRIMARY KEY,
    idx INTEGER NOT NULL,
    scenario TEXT NOT NULL,
    controller TEXT NOT NULL,
    seed INTEGER NOT NULL,
    config_hash TEXT NOT NULL,
    status TEXT NOT NULL,
    reason TEXT NOT NULL,
    draw TEXT NOT NULL,
    metrics TEXT NOT NULL,
    wall_s REAL,
    sim_s REAL,
    worker TEXT,
    peak_rss_mb REAL,
    engine TEXT,
    finished_at REAL
);
"""

RESULT_COLUMNS = ("run_key", "idx", "scenario", "controller", "seed", "config_hash", "status", "reason",
                  "draw", "metrics")


def _dumps(obj) -> str:
    # repr-exact floats (json uses repr): a float read back is the float written, bit for bit
    return json.dumps(obj, sort_keys=True, allow_nan=True)


class Store:
    FILE = "results.sqlite"

    def __init__(self, directory: str | Path, create: bool = True):
        self.dir = Path(directory)
        if create:
            self.dir.mkdir(parents=True, exist_ok=True)
        self.path = self.dir / self.FILE
        if not create and not self.path.exists():
            raise FileNotFoundError(f"no campaign store at {self.path}")
        self.db = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=NORMAL")
        self.db.executescript(SCHEMA)

    def close(self) -> None:
        self.db.close()

    # -- meta
    def get_meta(self, key: str):
        r = self.db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return json.loads(r[0]) if r else None

    def set_meta(self, key: str, value) -> None:
        self.db.execute("INSERT INTO meta (key, value) VALUES (?, ?) ON CONFLICT(key) DO UPDATE SET value = excluded.value",
                        (key, _dumps(value)))

    # -- runs
    def done_keys(self) -> set[str]:
        return {r[0] for r in self.db.execute("SELECT run_key FROM runs")}

    def count(self) -> int:
        return self.db.execute("SELECT COUNT(*) FROM runs").fetchone()[0]

    def add(self, row: dict, engine: str) -> bool:
        """Store one finished run at once (its own transaction); False if its key was already there."""
        cur = self.db.execute(
            "INSERT INTO runs (run_key, idx, scenario, controller, seed, config_hash, status, reason, draw, metrics,"
            " wall_s, sim_s, worker, peak_rss_mb, engine, finished_at) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)"
            " ON CONFLICT(run_key) DO NOTHING",
            (row["run_key"], row["index"], row["scenario"], row["controller"], row["seed"], row["config_hash"],
             row["status"], row["reason"], _dumps(row["draw"]), _dumps(row["metrics"]),
             _real(row.get("wall_s")), _real(row.get("sim_s")), row.get("worker", ""),
             _real(row.get("peak_rss_mb")), engine, time.time()))
        return cur.rowcount == 1

    def rows(self) -> list[dict]:
        cols = ("run_key", "idx", "scenario", "controller", "seed", "config_hash", "status", "reason", "draw",
                "metrics", "wall_s", "sim_s", "worker", "peak_rss_mb", "engine", "finished_at")
        out = []
        for r in self.db.execute(f"SELECT {', '.join(cols)} FROM runs ORDER BY idx"):
            d = dict(zip(cols, r))
            d["draw"] = json.loads(d["draw"])
            d["metrics"] = json.loads(d["metrics"])
            out.append(d)
        return out


def _real(v):
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)
