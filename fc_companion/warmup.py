"""Compile (or load from numba's disk cache) the in-process controller's kernels.

    python -m fc_companion.warmup [--quiet] [--json]

The in-process flights (``repro``, campaigns, the bench) fly ``CompiledMPFISMC``, whose tick runs in
numba (``control/ismc_kernel.py``); the daemon flies the plain-Python ``MPFISMC`` and needs none of
this. A controller loads its kernels when it is built (``ismc_kernel.load``), so no flight's timing
includes them; on a fresh install the first build compiles them (about 10 s on the 2-core
development VM, idle). ``make test`` and the Docker image run this first, beside the sim's
``python -m fc_sim.warmup``. With a valid cache nothing is printed; when something compiles, the line
``compiling controller kernels, once: ~N s`` goes to stderr at the first compilation. Exit 0; the last
stdout line is JSON ``{"compiled": [kernels compiled], "seconds": S}`` with ``--json``. Where the
cache lives: beside the sources (``fc_companion/control/__pycache__``), or ``NUMBA_CACHE_DIR``.
"""
from __future__ import annotations

import sys
import time

# what the compilation took on the 2-core development VM, idle
IDLE_ESTIMATE_S = 10.0


def warm(announce=None) -> dict:
    """Compile or load every kernel of the controller; ``announce()`` is called once, at the first
    real compilation."""
    from fc_common.numba_cache import compilations

    from .control import ismc_kernel as K
    t0 = time.perf_counter()
    with compilations("fc_companion.", announce) as compiled:
        z3, z6 = (0.0,) * 3, (1.0,) * 6
        p, table, diff = K.params(z6, z6, z6, z6, 1.0, 9.81, 1.0, 20.0, 0.5, z3, z3, (1.0,) * 3, (1.0,) * 3, 1.0, 0.01,
                                  1.0, 10.0, 0.7, None, False, False, "average", True)
        K.load(p, table, diff)
    return {"compiled": compiled, "seconds": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> int:
    from fc_common.numba_cache import warmup_main
    return warmup_main(argv, "python -m fc_companion.warmup", __doc__.splitlines()[0], "controller", IDLE_ESTIMATE_S,
                       warm)


if __name__ == "__main__":
    sys.exit(main())
