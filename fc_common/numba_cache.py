"""numba's on-disk kernel cache, guarded against what it does not notice (file I/O: kept out of the
dynamics and control modules; run by a package's ``__init__.py``, so before any cached kernel is
loaded: ``fc_sim`` for the simulator's kernels, ``fc_companion`` for the controller's).

numba keys a cached kernel on the source file that defines it, not on the files whose functions it
inlines or calls: the sim's firmware loop (``fc_sim/firmware/loop.py``) compiles in the plant
(``fc_sim/plant.py``), the controllers of ``fc_sim/firmware/`` and Shepperd's conversion of
``fc_common/frames.py``; the companion's controller kernel (``fc_companion/control/ismc_kernel.py``)
the thrust inversion of ``control/allocation.py`` and the conversions of ``fc_common/frames.py``. For
each group of cached kernels :func:`guard` keeps a SHA-256 of the files compiled into them beside the
cache and drops the group's cache entries whenever that digest changed, so a stale plant or
controller is never flown. Where the cache lives follows numba's locators: ``NUMBA_CACHE_DIR`` (a
folder per source folder) when set, else the ``__pycache__`` beside the sources."""
from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import logging
import os
import sys
from pathlib import Path

__all__ = ["cache_dir", "compilations", "compile_estimate_s", "guard", "warmup_main"]

_log = logging.getLogger(__name__)


def cache_dir(src_dir: Path) -> Path:
    """Where numba caches the kernels defined in ``src_dir`` (numba.core.caching's
    UserProvidedCacheLocator, else InTreeCacheLocator)."""
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        sub = os.path.abspath(src_dir)
        return Path(user) / f"{os.path.basename(sub)}_{hashlib.sha1(sub.encode()).hexdigest()}"
    return Path(src_dir) / "__pycache__"


def _digest(root: Path, patterns) -> str:
    h = hashlib.sha256()
    for pattern in patterns:
        for f in sorted(root.glob(pattern)):
            h.update(f.resolve().relative_to(root.parent.resolve()).as_posix().encode() + b"\0")
            h.update(f.read_bytes())
    return h.hexdigest()


def guard(root: Path, groups) -> list[Path]:
    """Drop each group's cache entries when the files compiled into them changed since they were
    written (or when no digest was kept yet); returns the files removed. ``root``: the package;
    ``groups``: (source folder of the cached kernels relative to ``root``, a glob of their cache
    entries, the files compiled into them relative to ``root``). A read-only tree is left alone
    (numba then caches elsewhere or not at all)."""
    removed: list[Path] = []
    for folder, entries, deps in groups:
        src = (root / folder).resolve()
        cache = cache_dir(src)
        name = entries.split(".")[0] if not entries.startswith("*") else "kernels"
        try:
            digest = _digest(root, deps)
            stamp = cache / f"{name}.deps-sha256"
            if stamp.exists() and stamp.read_text().strip() == digest:
                continue
            cache.mkdir(parents=True, exist_ok=True)
            for f in cache.glob(entries):
                f.unlink(missing_ok=True)
                removed.append(f)
            stamp.write_text(digest + "\n")
        except OSError as exc:
            _log.debug("numba cache guard (%s): %s", folder, exc)
    return removed


@contextlib.contextmanager
def compilations(module_prefix: str, on_first=None):
    """The kernels numba compiles inside the block (their ``module.qualname``, of modules starting
    with ``module_prefix``: not numba's own overloads), as a list filled while it runs; ``on_first()``
    is called once, when the first compilation starts (a warm-up announces itself then). A kernel
    loaded from the disk cache is not a compilation."""
    from numba.core import event
    compiled: list[str] = []
    announced = []

    class Listener(event.Listener):
        def on_start(self, ev):
            if not announced and on_first is not None:
                announced.append(True)
                on_first()
            fn = getattr((ev.data or {}).get("dispatcher"), "py_func", None)
            if fn is not None and fn.__module__.startswith(module_prefix):
                compiled.append(f"{fn.__module__}.{fn.__qualname__}")

        def on_end(self, ev):
            pass

    lis = Listener()
    event.register("numba:compile", lis)
    try:
        yield compiled
    finally:
        event.unregister("numba:compile", lis)


def compile_estimate_s(idle_s: float) -> int:
    """A compilation's time to announce: what it took idle, scaled by the machine's load (compiling
    is one CPU-bound process: with more runnable processes than CPUs it gets its share)."""
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = 0.0
    share = max(1.0, (load + 1.0) / (os.cpu_count() or 1))
    return int(5 * round(idle_s * share / 5))


def warmup_main(argv, prog: str, description: str, what: str, idle_s: float, warm) -> int:
    """The command line of a warm-up (``python -m fc_sim.warmup``, ``python -m fc_companion.warmup``):
    ``warm(announce)`` compiles or loads its kernels and returns ``{"compiled": [...], "seconds": S}``;
    at the first real compilation the line ``compiling <what> kernels, once: ~N s`` (``idle_s``
    scaled by the load) goes to stderr, after it how long it took; ``--quiet`` neither, ``--json``
    the result on stdout. Exit 0."""
    ap = argparse.ArgumentParser(prog=prog, description=description)
    ap.add_argument("--quiet", action="store_true", help="no 'compiling' line")
    ap.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    a = ap.parse_args(argv)

    def say():
        if not a.quiet:
            sys.stderr.write(f"compiling {what} kernels, once: ~{compile_estimate_s(idle_s)} s\n")
            sys.stderr.flush()

    res = warm(say)
    if res["compiled"] and not a.quiet:
        sys.stderr.write(f"{what} kernels compiled in {res['seconds']:.0f} s "
                         f"({len(res['compiled'])} compilations; cached for the next start)\n")
    if a.json:
        sys.stdout.write(json.dumps(res) + "\n")
    return 0
