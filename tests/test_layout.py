"""The import arrows of the layout, read from the sources (every ``import`` and ``from ... import``,
at any depth of a module, by the ast): a module importing what it must not fails here, naming the
file, the line and the rule.

    tests, mavlink_tests, tools  →  fc_testbed  →  fc_common
    fc_companion (its process-level drivers: the benches, the demo, campaigns over UDP) → fc_testbed
    fc_companion, fc_sim, fc_linkem  →  fc_common
    fc_companion → fc_sim only for the in-process flight (inprocess.py)

The product packages never import test code; the sim and the daemon never import each other
(MAVLink is their only interface); the link emulator is a network tool that knows neither; the
testbed drives fc-sim, fc-companion and fc-linkem as processes and imports none of them."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PRODUCT = ("fc_common", "fc_companion", "fc_sim", "fc_linkem", "fc_testbed")
# test code and scripts: the product never imports them (benchmarks: the asv suite, docs/benchmarks.md)
TEST_CODE = ("tests", "mavlink_tests", "tools", "benchmarks", "conftest")

# package -> the top-level packages of this repository it must never import
FORBIDDEN = {
    "fc_common": {"fc_companion", "fc_sim", "fc_linkem", "fc_testbed"},
    "fc_sim": {"fc_companion", "fc_linkem", "fc_testbed"},
    "fc_linkem": {"fc_companion", "fc_sim", "fc_testbed"},
    "fc_testbed": {"fc_companion", "fc_sim", "fc_linkem"},
    "fc_companion": {"fc_linkem"},
}
# package -> {imported package: the only files of it allowed to import that one}
ONLY_FROM = {
    # the process-level drivers fly the sim and the daemon as processes through the testbed's pair
    "fc_companion": {"fc_sim": ("fc_companion/inprocess.py",),
                     "fc_testbed": ("fc_companion/bench/", "fc_companion/demo.py", "fc_companion/campaign/udp.py")},
}


def imports_of(path: Path, root: Path = ROOT) -> list[tuple[int, str]]:
    """(line, dotted module) of every import in ``path``; relative imports resolved to absolute."""
    tree = ast.parse(path.read_text(), str(path))
    pkg_parts = list(path.relative_to(root).parts[:-1])
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg_parts[:len(pkg_parts) - (node.level - 1)] if node.level > 1 else pkg_parts
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((node.lineno, mod))
    return out


def violations(root: Path = ROOT) -> list[str]:
    bad = []
    for pkg in PRODUCT:
        for f in sorted((root / pkg).rglob("*.py")):
            rel = str(f.relative_to(root))
            for line, mod in imports_of(f, root):
                top = mod.split(".")[0]
                where = f"{rel}:{line} imports {mod}"
                if top in TEST_CODE:
                    bad.append(f"{where}: the product never imports test code")
                if top in FORBIDDEN.get(pkg, ()):
                    bad.append(f"{where}: {pkg} must not import {top}")
                allowed = ONLY_FROM.get(pkg, {}).get(top)
                if allowed is not None and not rel.startswith(allowed):
                    bad.append(f"{where}: only {', '.join(allowed)} may import {top}")
    return bad


def test_the_import_arrows_hold():
    bad = violations()
    assert not bad, "\n".join(bad)


def test_every_product_package_is_checked():
    assert all((ROOT / p / "__init__.py").is_file() for p in PRODUCT)
    # a new top-level package beside them is a decision about the arrows: add it here
    pkgs = {p.parent.name for p in ROOT.glob("*/__init__.py")} - set(TEST_CODE)
    assert pkgs == set(PRODUCT), pkgs


@pytest.mark.parametrize("snippet, rule", [
    ("from fc_companion.daemon import CSV_COLUMNS\n", "fc_testbed must not import fc_companion"),
    ("import mavlink_tests.markers\n", "the product never imports test code"),
    ("def f():\n    from fc_sim import plant\n", "fc_testbed must not import fc_sim"),
])
def test_a_forbidden_import_is_named(tmp_path, snippet, rule):
    """The check itself, on a scratch tree: a module of fc_testbed with a forbidden import (at the
    top or inside a function) is reported with its file, line and rule; a clean one is not."""
    (tmp_path / "fc_testbed").mkdir()
    (tmp_path / "fc_testbed" / "ok.py").write_text("from fc_common.mav import mavlink2\nfrom . import harness\n")
    (tmp_path / "fc_testbed" / "probe.py").write_text(snippet)
    bad = violations(tmp_path)
    assert len(bad) == 1 and bad[0].startswith("fc_testbed/probe.py:") and rule in bad[0], bad


def test_relative_imports_resolve_to_their_package():
    assert "fc_companion.inprocess" in [m for _l, m in imports_of(ROOT / "fc_companion" / "bench" / "inprocess.py")]


# ---------------------------------------------------------------- the autopilot dialect in one place
DIALECT_NAMES = {"px4", "ardupilot"}
# where a dialect's name may stand: the dialects themselves; the benches, which name the SITL builds
# they fly (fc_testbed's), not a dialect of the daemon
DIALECT_HOMES = ("fc_companion/autopilots/", "fc_companion/bench/")


def dialect_checks(root: Path = ROOT) -> list[str]:
    """Every string constant naming an autopilot in fc_companion outside its dialect package."""
    bad = []
    for f in sorted((root / "fc_companion").rglob("*.py")):
        rel = str(f.relative_to(root))
        if rel.startswith(DIALECT_HOMES):
            continue
        for node in ast.walk(ast.parse(f.read_text(), rel)):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value.lower() in DIALECT_NAMES:
                bad.append(f"{rel}:{node.lineno}: {node.value!r} outside fc_companion/autopilots/ (ask the dialect)")
    return bad


def test_no_autopilot_is_named_outside_its_dialect():
    bad = dialect_checks()
    assert not bad, "\n".join(bad)


def test_a_check_for_an_autopilot_outside_the_dialects_is_named(tmp_path):
    (tmp_path / "fc_companion" / "autopilots").mkdir(parents=True)
    (tmp_path / "fc_companion" / "autopilots" / "px4.py").write_text('name = "px4"\n')
    (tmp_path / "fc_companion" / "mission.py").write_text('def f(cfg):\n    return cfg.autopilot == "ardupilot"\n')
    bad = dialect_checks(tmp_path)
    assert len(bad) == 1 and bad[0].startswith("fc_companion/mission.py:2: 'ardupilot'"), bad


def test_every_dialect_implements_the_interface():
    from fc_companion.autopilots import DIALECTS, Dialect
    from fc_companion.config import ProfileConfig
    abstract = [n for n, v in vars(Dialect).items() if callable(v) and getattr(v, "__code__", None) is not None
                and "NotImplementedError" in ast.dump(ast.parse(__import__("inspect").getsource(v).strip()))]
    assert abstract, "the interface lost its abstract methods"
    for name, cls in DIALECTS.items():
        assert cls.name == name
        d = cls(ProfileConfig(autopilot=name))
        missing = [m for m in abstract if getattr(cls, m) is getattr(Dialect, m)]
        assert not missing, (name, missing)
        for output in ("attitude", "position"):
            mode = lambda role: d.custom_mode_of(*d.mode_request(role, output))  # noqa: E731
            assert d.in_control_mode(mode("offboard"), output) and not d.in_safe_mode(mode("offboard")), name
            assert d.in_safe_mode(mode("hold")) and d.in_safe_mode(mode("land")), name
            assert not d.in_control_mode(mode("hold"), output), name
            assert d.mode_name(mode("offboard")) == d.control_mode_label(output), name


# ---------------------------------------------------------------- pure cores: no I/O
# the controller's laws and models, the sim's dynamics (plant, wind, firmware): time comes in as an
# argument; no sockets, clocks, files, processes or logging set-up (getLogger is fine)
PURE = ("fc_companion/control/", "fc_companion/autopilots/", "fc_sim/plant.py", "fc_sim/wind.py",
        "fc_sim/firmware/")
IO_MODULES = {"socket", "select", "selectors", "time", "datetime", "subprocess", "threading", "multiprocessing",
              "asyncio", "os", "pathlib", "io", "shutil", "tempfile", "sqlite3", "logging.config",
              "pymavlink.mavutil", "fc_common.net", "fc_common.paths", "fc_companion.link"}
IO_CALLS = {"open", "print", "input", "basicConfig"}


def impurities(root: Path = ROOT) -> list[str]:
    bad = []
    for pure in PURE:
        base = root / pure
        files = sorted(base.rglob("*.py")) if pure.endswith("/") else ([base] if base.exists() else [])
        for f in files:
            rel = str(f.relative_to(root))
            for line, mod in imports_of(f, root):
                if mod in IO_MODULES or mod.split(".")[0] in IO_MODULES or ".".join(mod.split(".")[:2]) in IO_MODULES:
                    bad.append(f"{rel}:{line} imports {mod}: a pure core touches no I/O")
            for node in ast.walk(ast.parse(f.read_text(), rel)):
                if isinstance(node, ast.Call):
                    fn = node.func
                    name = fn.id if isinstance(fn, ast.Name) else fn.attr if isinstance(fn, ast.Attribute) else ""
                    if name in IO_CALLS:
                        bad.append(f"{rel}:{node.lineno} calls {name}(): a pure core touches no I/O")
    return bad


def test_the_pure_cores_touch_no_io():
    bad = impurities()
    assert not bad, "\n".join(bad)


def test_an_impure_core_is_named(tmp_path):
    (tmp_path / "fc_companion" / "control").mkdir(parents=True)
    (tmp_path / "fc_companion" / "control" / "law.py").write_text(
        "import math\n\ndef f():\n    import time\n    return time.monotonic()\n\ndef g():\n    print('x')\n")
    bad = impurities(tmp_path)
    assert len(bad) == 2 and "law.py:4 imports time" in bad[0] and "law.py:8 calls print()" in bad[1], bad
