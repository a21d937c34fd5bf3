"""The code speaks of the code: no references to an issue tracker, a work round or a closing note in
the repository's Python, YAML, TOML or Makefile. A reader of the code has no tracker; a comment that
says "issue 12 item 3" explains nothing to them (the paper's fidelity items are cited by name)."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("fc_common", "fc_companion", "fc_sim", "fc_linkem", "fc_testbed", "tests", "mavlink_tests", "tools",
           "benchmarks", "configs")
TOP_FILES = ("conftest.py", "pyproject.toml", "Makefile", "Dockerfile")
SUFFIXES = {".py", ".yaml", ".yml", ".toml"}
# "issue 18", "issue #18", "issues 3-5", "round 2", "closing note"
PROCESS = re.compile(r"\bissues? ?#?\d+|\bround \d\b|\bclosing note", re.IGNORECASE)


def files(root: Path = ROOT):
    for name in TOP_FILES:
        if (root / name).is_file():
            yield root / name
    for folder in FOLDERS:
        base = root / folder
        if base.is_dir() and not base.is_symlink():
            yield from (p for p in sorted(base.rglob("*")) if p.suffix in SUFFIXES and p.is_file()
                        and "__pycache__" not in p.parts)


def process_references(root: Path = ROOT) -> list[str]:
    out = []
    for path in files(root):
        for n, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            m = PROCESS.search(line)
            if m and path.name != "test_hygiene.py":
                out.append(f"{path.relative_to(root)}:{n}: {m.group(0)!r}")
    return out


def test_no_issue_tracker_references_in_the_code():
    found = process_references()
    assert not found, "\n".join(found)


def test_a_reference_to_an_issue_is_named(tmp_path):
    (tmp_path / "fc_sim").mkdir()
    (tmp_path / "fc_sim" / "x.py").write_text("x = 1\n# as issue 12 item 3 asked\n")
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "t.py").write_text('"""See the closing note."""\n')
    (tmp_path / "Makefile").write_text("# round 2 added this\n")
    found = process_references(tmp_path)
    assert found == ["Makefile:1: 'round 2'", "fc_sim/x.py:2: 'issue 12'", "tests/t.py:1: 'closing note'"], found
