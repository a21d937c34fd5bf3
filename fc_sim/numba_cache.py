"""The simulator's groups of numba kernels for ``fc_common.numba_cache``'s guard (run by
``fc_sim/__init__.py``, before any cached kernel is loaded): the firmware loop compiles in the plant,
the firmware's controllers and ``fc_common/frames.py``; the truth-row formatter reads the plant's and
the firmware's layouts; the wind kernels the plant's."""
from __future__ import annotations

from pathlib import Path

from fc_common.numba_cache import cache_dir
from fc_common.numba_cache import guard as _guard

__all__ = ["GUARDED", "ROOT", "cache_dir", "guard"]

ROOT = Path(__file__).resolve().parent          # the fc_sim package

# (source folder of the cached kernels, relative to fc_sim; their cache entries; the files compiled
# into them, relative to fc_sim)
GUARDED = (
    ("firmware", "*.nb[ic]", ("plant.py", "firmware/*.py", "../fc_common/frames.py")),
    ("mavlink", "logs.*.nb[ic]", ("plant.py", "firmware/layout.py")),
    (".", "wind.*.nb[ic]", ("plant.py",)),
)


def guard(root: Path = ROOT, groups=GUARDED) -> list[Path]:
    """``fc_common.numba_cache.guard`` on the simulator's kernels."""
    return _guard(root, groups)
