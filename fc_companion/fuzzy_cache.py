"""A file cache of the fuzzy slope table (the daemon's I/O edge; the table itself is pure).

Building the table imports scikit-fuzzy (~1 s, ~40 MB) and evaluates its ControlSystemSimulation;
the daemon computes it once per fuzzy configuration and scikit-fuzzy version and keeps it under
``$XDG_CACHE_HOME/fc-companion`` (default ``~/.cache/fc-companion``). A missing, unreadable or
mismatching cache file is recomputed; an unwritable cache directory only costs the rebuild.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
from importlib import metadata
from pathlib import Path

from .config import FuzzyConfig
from .control.fuzzy_slope import FuzzySlope, compute_table, table_key

log = logging.getLogger(__name__)


def cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "fc-companion"


def _key_text(cfg: FuzzyConfig) -> str:
    try:
        version = metadata.version("scikit-fuzzy")
    except metadata.PackageNotFoundError:
        version = "unknown"
    return repr((table_key(cfg), version))


def cached_fuzzy_slope(cfg: FuzzyConfig, directory: Path | None = None) -> FuzzySlope:
    key = _key_text(cfg)
    d = directory or cache_dir()
    path = d / f"fuzzy-{hashlib.sha1(key.encode()).hexdigest()[:16]}.json"
    try:
        data = json.loads(path.read_text())
        if data.get("key") == key:
            slope = FuzzySlope.from_table(cfg, data["table"])
            log.debug("fuzzy table from %s", path)
            return slope
    except (OSError, ValueError, KeyError, TypeError):
        pass
    log.info("computing the fuzzy slope table with scikit-fuzzy (cached in %s)", d)
    table = compute_table(cfg)
    try:
        d.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"key": key, "table": list(table)}))
        os.replace(tmp, path)
    except OSError as exc:
        log.warning("fuzzy table cache not written (%s)", exc)
    return FuzzySlope.from_table(cfg, table)
