"""constraints.txt, the lock `make venv` installs with: exact pins of every package, dependencies of
dependencies included; consistent with pyproject's ranges; and the running environment is exactly it
(`pip freeze` of the made venv matches the lock; `make lock` refreshes it, `make check-lock` diffs)."""
from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parent.parent
LOCK = ROOT / "constraints.txt"


def pins() -> dict[str, str]:
    out = {}
    for line in LOCK.read_text().splitlines():
        if not line or line.startswith("#"):
            continue
        m = re.fullmatch(r"([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s=;]+)", line)
        assert m, f"constraints.txt: not an exact pin: {line!r}"
        out[canonicalize_name(m.group(1))] = m.group(2)
    return out


def extras() -> list[str]:
    m = re.search(r"^EXTRAS\s*:?=\s*(\S+)", (ROOT / "Makefile").read_text(), re.M)
    assert m, "Makefile: no EXTRAS"
    return m.group(1).split(",")


def test_lock_pins_every_requirement_within_pyproject_ranges():
    p = pins()
    proj = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = list(proj["dependencies"])
    for e in extras():
        reqs += proj["optional-dependencies"][e]
    for r in map(Requirement, reqs):
        name = canonicalize_name(r.name)
        assert name in p, f"{r.name} ({r}) is not in constraints.txt"
        assert r.specifier.contains(p[name], prereleases=True), f"constraints.txt pins {r.name}=={p[name]}, outside {r}"


def test_the_environment_is_exactly_the_lock():
    frozen = subprocess.run([sys.executable, "-m", "pip", "freeze", "--exclude-editable"], capture_output=True,
                            text=True, timeout=120, check=True).stdout
    have = {}
    for line in frozen.splitlines():
        name, _, version = line.partition("==")
        have[canonicalize_name(name)] = version
    want = pins()
    extra = {k: v for k, v in have.items() if k not in want}
    missing = {k: v for k, v in want.items() if k not in have}
    differ = {k: (have[k], want[k]) for k in want.keys() & have.keys() if have[k] != want[k]}
    assert not (extra or missing or differ), (f"pip freeze differs from constraints.txt (make venv, or make lock "
                                              f"to re-pin): installed but not locked {extra}, locked but not "
                                              f"installed {missing}, other versions (installed, locked) {differ}")


def test_the_no_deps_mavproxy_pin_is_in_the_lock():
    """MAVProxy is installed by `make venv` with --no-deps (its declared dependencies pull its GUI):
    the Makefile's pin is the lock's, and what it needs to route is the mavproxy extra."""
    m = re.search(r"^MAVPROXY\s*:?=\s*MAVProxy==(\S+)", (ROOT / "Makefile").read_text(), re.M)
    assert m, "Makefile: no MAVPROXY pin"
    assert pins().get("mavproxy") == m.group(1), (m.group(1), pins().get("mavproxy"))
    assert "mavproxy" in extras()
