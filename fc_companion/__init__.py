"""``fc-companion``: the MPFISMC-BL companion flight controller (control/: the pure controller;
runtime/ and daemon.py: the MAVLink daemon; inprocess.py, campaign/, repro.py: flights without I/O).

The in-process controller's numba kernel (control/ismc_kernel.py) compiles in control/allocation.py and
fc_common/frames.py, which numba's disk cache does not watch: ``fc_common.numba_cache.guard`` drops
its cache entries when they changed, here, before any cached kernel is loaded."""
from pathlib import Path as _Path

from fc_common import numba_cache as _numba_cache

# (source folder of the cached kernels, relative to fc_companion; their cache entries; the files
# compiled into them, relative to fc_companion)
NUMBA_GUARDED = (
    ("control", "ismc_kernel.*.nb[ic]", ("control/ismc_kernel.py", "control/allocation.py", "../fc_common/frames.py")),
)

_numba_cache.guard(_Path(__file__).resolve().parent, NUMBA_GUARDED)
