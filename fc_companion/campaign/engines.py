"""Engines: who runs :func:`runner.execute` on the tasks. Neither is home-made: ``local`` is
``concurrent.futures.ProcessPoolExecutor``, ``ray`` is Ray's task API. Both take the same
picklable tasks, call the same function and yield ``(task, row)`` as runs finish, in any order.

Failure handling: a worker that dies (SIGKILL, OOM) breaks a process pool; the pool is rebuilt and
the runs that were in flight are resubmitted. A run that was in flight in ``MAX_BREAKS`` broken
pools (it may be the one killing its worker) becomes a ``crashed`` row. Ray retries a task whose
worker died by itself (``max_retries``); a task that still fails becomes a ``crashed`` row.
"""
from __future__ import annotations

import concurrent.futures as cf
import ctypes
import logging
import multiprocessing
import os
import signal
import sys
import time
from typing import Iterable, Iterator

from .runner import crashed_row, execute, warm

log = logging.getLogger(__name__)

MAX_BREAKS = 3


def _die_with_parent() -> None:
    """Worker initializer: the kernel kills this worker when the driver dies (Linux
    PR_SET_PDEATHSIG), so a SIGKILLed driver leaves no orphan flying on."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)          # PR_SET_PDEATHSIG = 1
        except OSError:
            pass
    signal.signal(signal.SIGINT, signal.SIG_IGN)            # Ctrl-C is the driver's to handle


def _pid(_=None) -> int:
    return os.getpid()


class LocalEngine:
    name = "local"

    def __init__(self, workers: int | None = None, window: int | None = None):
        self.workers = max(1, workers or os.cpu_count() or 1)
        self.window = window or 2 * self.workers
        self.pool: cf.ProcessPoolExecutor | None = None
        self.startup_s = 0.0

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        # fork: the workers start with the driver's imports (numpy, numba kernels) already loaded
        ctx = multiprocessing.get_context("fork") if sys.platform.startswith("linux") else None
        return cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx, initializer=_die_with_parent)

    def start(self) -> float:
        t0 = time.perf_counter()
        warm()                                          # in the driver: the forked workers inherit it
        self.pool = self._new_pool()
        # start every worker now (the pool forks lazily): start-up is measured apart from the runs
        list(self.pool.map(_pid, range(self.workers)))
        self.startup_s = time.perf_counter() - t0
        return self.startup_s

    def worker_pids(self) -> list[int]:
        return [p.pid for p in (self.pool._processes or {}).values()] if self.pool else []

    def run(self, tasks: Iterable) -> Iterator[tuple[object, dict]]:
        todo = list(tasks)
        todo.reverse()                                  # pop() from the end keeps the plan's order
        inflight: dict[cf.Future, object] = {}
        breaks: dict[str, int] = {}
        while todo or inflight:
            while todo and len(inflight) < self.window:
                t = todo.pop()
                try:
                    inflight[self.pool.submit(execute, t)] = t
                except cf.process.BrokenProcessPool:
                    todo.append(t)
                    break
            if not inflight:
                self._rebuild()
                continue
            done, _ = cf.wait(inflight, return_when=cf.FIRST_COMPLETED)
            broken = []
            for f in done:
                t = inflight.pop(f)
                exc = f.exception()
                if exc is None:
                    yield t, f.result()
                elif isinstance(exc, cf.process.BrokenProcessPool):
                    broken.append(t)
                else:                                   # execute() never raises; pickling might
                    yield t, crashed_row(t, f"{type(exc).__name__}: {exc}")
            if broken or getattr(self.pool, "_broken", False):
                # every future of a broken pool fails: collect the rest, rebuild, resubmit
                for f in list(inflight):
                    t = inflight.pop(f)
                    if f.done() and f.exception() is None:
                        yield t, f.result()
                    else:
                        broken.append(t)
                log.warning("a worker process died: rebuilding the pool, resubmitting %d runs", len(broken))
                for t in broken:
                    breaks[t.run_key] = breaks.get(t.run_key, 0) + 1
                    if breaks[t.run_key] >= MAX_BREAKS:
                        yield t, crashed_row(t, f"worker process died ({MAX_BREAKS} times while this run was in flight)")
                    else:
                        todo.append(t)
                self._rebuild()

    def _rebuild(self) -> None:
        try:
            self.pool.shutdown(wait=False, cancel_futures=True)
        except Exception:  # noqa: BLE001
            pass
        self.pool = self._new_pool()

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = None


class RayEngine:
    name = "ray"

    def __init__(self, workers: int | None = None, address: str | None = None, window: int | None = None,
                 cpus_per_task: int = 1):
        self.workers = workers
        self.address = address
        self.window = window
        self.cpus_per_task = cpus_per_task      # > 1: fewer runs at once on the same cluster (bench)
        self.startup_s = 0.0
        self._started_here = False

    def start(self) -> float:
        try:
            import ray
        except ImportError as exc:
            raise RuntimeError("engine 'ray' needs the optional extra: pip install 'fc-companion[ray]'") from exc
        self.ray = ray
        t0 = time.perf_counter()
        if not ray.is_initialized():
            kw = dict(include_dashboard=False, logging_level=logging.WARNING, log_to_driver=True)
            if self.address:
                ray.init(address=self.address, **kw)
            else:
                ray.init(num_cpus=self.workers or os.cpu_count(), object_store_memory=200 * 1024 * 1024, **kw)
            self._started_here = True
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.workers = self.workers or cpus
        self.window = self.window or 2 * min(self.workers, cpus)
        self._remote = ray.remote(num_cpus=self.cpus_per_task, max_retries=2)(execute)
        # one warm-up task per worker (imports, numba kernels, fuzzy table) before the clock of the runs starts
        ray.get([ray.remote(num_cpus=1)(warm).remote() for _ in range(min(self.workers, cpus))])
        self.startup_s = time.perf_counter() - t0
        return self.startup_s

    def run(self, tasks: Iterable) -> Iterator[tuple[object, dict]]:
        ray = self.ray
        todo = list(tasks)
        todo.reverse()
        inflight: dict = {}
        while todo or inflight:
            while todo and len(inflight) < self.window:
                t = todo.pop()
                inflight[self._remote.remote(t)] = t
            ready, _ = ray.wait(list(inflight), num_returns=1)
            for ref in ready:
                t = inflight.pop(ref)
                try:
                    yield t, ray.get(ref)
                except ray.exceptions.RayError as exc:   # worker died beyond the retries, or similar
                    yield t, crashed_row(t, f"{type(exc).__name__}: {str(exc)[:2000]}")

    def close(self) -> None:
        if self._started_here:
            self.ray.shutdown()


def make_engine(name: str, workers: int | None = None, address: str | None = None):
    if name == "local":
        return LocalEngine(workers)
    if name == "ray":
        return RayEngine(workers, address)
    raise ValueError(f"unknown engine {name!r}")
