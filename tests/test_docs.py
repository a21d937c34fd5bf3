"""The README and docs/*.md stay true to the repository: every relative link resolves (the file, and
for ``#anchor`` a heading of the target by GitHub's anchor rules), every image exists, every command
in them exists (``fc-companion SUB --flag``, ``fc-sim --flag``, ``fc-linkem --flag``: the subcommand
and each flag are options of that program's argparse parser, the one its ``--help`` prints;
``make TARGET``: a target of the Makefile; ``python -m MODULE`` / ``python tools/x.py``: the module
or file), every paper-fidelity item the code cites ("paper fidelity: <name>") is a heading of
docs/paper_fidelity.md, every comparator item it cites (``comparator-*``) is an item of
docs/comparators.md, and every docs page the code or the configs cite exists. The README itself is
the front door: at most 250 lines of at most 100 characters, and names ``make demo`` and
``make test``, its two set-up commands (CI runs the latter: .ci/run).

Fast, no network, no processes: the parsers are built in-process. The checks run on any tree (a
root argument); the last tests run them on a deliberately broken one and see each fail."""
from __future__ import annotations

import argparse
import importlib.util
import os
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROGRAMS = ("fc-companion", "fc-sim", "fc-linkem")
README_MAX_LINES = 250
README_MAX_WIDTH = 100
SKIP_DIRS = {".venv", ".git", "build", "dist", "out", "node_modules", "__pycache__", ".lock-venv", ".asv",
             ".pytest_cache"}


# ---------------------------------------------------------------------------------------- markdown
def doc_files(root: Path) -> list[Path]:
    return [p for p in [root / "README.md", *sorted((root / "docs").glob("*.md"))] if p.is_file()]


def split_markdown(text: str) -> tuple[list[tuple[int, str]], list[tuple[int, list[str]]]]:
    """(prose lines with their numbers, code blocks with the number of their first line)."""
    prose, blocks, fence, block, start = [], [], None, [], 0
    for n, line in enumerate(text.splitlines(), 1):
        m = re.match(r"^\s*(`{3,}|~{3,})", line)
        if fence is None and m:
            fence, block, start = m.group(1)[0] * 3, [], n + 1
        elif fence is not None and line.strip().startswith(fence):
            blocks.append((start, block))
            fence = None
        elif fence is not None:
            block.append(line)
        else:
            prose.append((n, line))
    return prose, blocks


LINK = re.compile(r"(!?)\[((?:[^\[\]]|\[[^\[\]]*\])*)\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
INLINE_CODE = re.compile(r"(`+)(.+?)\1")


def links(text: str) -> list[tuple[int, bool, str]]:
    """(line, is_image, target) of every inline link and image outside code."""
    out = []
    for n, line in split_markdown(text)[0]:
        for m in LINK.finditer(INLINE_CODE.sub("", line)):
            out.append((n, m.group(1) == "!", m.group(3)))
    return out


def github_anchor(heading: str) -> str:
    """GitHub's anchor of a heading: its text (links and images by their text, code by its
    content, emphasis marks dropped), lower-cased, every character but letters, digits, ``_``,
    ``-`` and spaces dropped, spaces turned into ``-``."""
    t = re.sub(r"!?\[((?:[^\[\]]|\[[^\[\]]*\])*)\]\([^)]*\)", r"\1", heading)
    t = t.replace("`", "").replace("*", "")
    t = re.sub(r"<[^>]+>", "", t).strip().lower()
    t = re.sub(r"[^\w\- ]", "", t)
    return t.replace(" ", "-")


def anchors(text: str) -> set[str]:
    """Every anchor of a markdown file: its headings' (duplicates numbered -1, -2, ... as GitHub
    does) and explicit ``<a id=...>`` / ``<a name=...>``."""
    seen: dict[str, int] = {}
    out = set()
    for _n, line in split_markdown(text)[0]:
        m = re.match(r"^\s{0,3}#{1,6}\s+(.*?)\s*#*\s*$", line)
        if m:
            a = github_anchor(m.group(1))
            k = seen.get(a, 0)
            out.add(a if k == 0 else f"{a}-{k}")
            seen[a] = k + 1
        out.update(re.findall(r"<a\s+(?:id|name)=\"([^\"]+)\"", line))
    return out


def is_external(target: str) -> bool:
    return bool(re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I))


def link_problems(root: Path) -> list[str]:
    """Dead relative links, missing anchors, missing images, links out of the repository."""
    bad = []
    root = root.resolve()
    for f in doc_files(root):
        text = f.read_text(encoding="utf-8")
        rel = f.relative_to(root)
        for n, image, target in links(text):
            if is_external(target):
                continue
            path, _, anchor = target.partition("#")
            dest = (f.parent / path).resolve() if path else f
            where = f"{rel}:{n}: {'image' if image else 'link'} {target!r}"
            if root not in dest.parents and dest != root:
                bad.append(f"{where}: points outside the repository")
                continue
            if not dest.exists():
                bad.append(f"{where}: {'no such image' if image else 'no such file'}")
                continue
            if image and not dest.is_file():
                bad.append(f"{where}: not a file")
            if anchor and dest.suffix == ".md" and anchor not in anchors(dest.read_text(encoding="utf-8")):
                bad.append(f"{where}: no heading #{anchor} in {dest.relative_to(root)}")
    return bad


# ---------------------------------------------------------------------------------------- commands
def program_parsers() -> dict[str, argparse.ArgumentParser]:
    """The parsers of the [project.scripts] entry points, built in-process (what --help prints)."""
    from fc_companion.cli import build_parser as companion
    from fc_linkem.linkem import build_parser as linkem
    from fc_sim.cli import build_parser as sim
    return {"fc-companion": companion(), "fc-sim": sim(), "fc-linkem": linkem()}


def options_of(parser: argparse.ArgumentParser) -> tuple[set[str], dict[str, argparse.ArgumentParser]]:
    """The option strings a parser accepts (suppressed ones too: ``--ab-X`` of fc-linkem, which its
    --help names in the epilog), and its subcommands."""
    opts, subs = set(), {}
    for action in parser._actions:
        opts.update(action.option_strings)
        if isinstance(action, argparse._SubParsersAction):
            subs.update(action.choices)
    return opts, subs


def make_targets(root: Path) -> set[str]:
    mk = root / "Makefile"
    if not mk.is_file():
        return set()
    return {m.group(1) for m in re.finditer(r"^([A-Za-z0-9_.-]+)\s*:(?!=)", mk.read_text(), re.M)}


def command_lines(text: str) -> list[tuple[int, str]]:
    """Every shell command of the fenced code blocks (continuations joined, comments dropped) and
    every inline code span that starts with one of the programs or ``make``."""
    out = []
    for start, block in split_markdown(text)[1]:
        cur, cur_n = None, 0
        for i, raw in enumerate(block):
            line = re.sub(r"(^|\s)#.*$", "", raw).rstrip()
            cont = cur is not None and (cur.endswith("\\") or re.match(r"^\s+(\[?--|\[)", line))
            if cont:
                cur = cur.rstrip("\\") + " " + line.strip()
                continue
            if cur:
                out.append((cur_n, cur.rstrip("\\")))
            cur, cur_n = (line, start + i) if line.strip() else (None, 0)
        if cur:
            out.append((cur_n, cur.rstrip("\\")))
    for n, line in split_markdown(text)[0]:
        for m in INLINE_CODE.finditer(line):
            span = m.group(2).strip()
            if re.match(rf"^(?:\.venv/bin/)?(?:{'|'.join(PROGRAMS)}|make)(\s|$)", span):
                out.append((n, span))
    return out


def _tokens(command: str) -> list[str]:
    command = re.sub(r"[\[\]]", " ", command)
    try:
        toks = shlex.split(command)
    except ValueError:
        toks = command.split()
    return toks


def command_problems(root: Path, parsers: dict[str, argparse.ArgumentParser] | None = None) -> list[str]:
    """Unknown programs' subcommands and flags, make targets, python modules and tool files."""
    parsers = program_parsers() if parsers is None else parsers
    targets = make_targets(root)
    bad = []
    for f in doc_files(root):
        rel = f.relative_to(root)
        for n, cmd in command_lines(f.read_text(encoding="utf-8")):
            # one line may hold several commands: a && b, a; b, a &
            elsewhere = False                                  # after a `cd`: another tree's make
            for part in re.split(r"\s(?:&&|\|\||;|&)\s|\s&$|;\s*$", cmd):
                toks = [t for t in _tokens(part) if t not in ("|", "...", "…")]
                while toks and re.match(r"^[A-Z_][A-Z0-9_]*=", toks[0]):
                    toks.pop(0)                                # VAR=value make test
                if not toks:
                    continue
                prog = toks[0].removeprefix(".venv/bin/")
                where = f"{rel}:{n}: `{part.strip()}`"
                if prog == "cd":
                    elsewhere = True
                elif elsewhere:
                    continue
                elif prog in parsers:
                    bad += _check_program(where, prog, parsers[prog], toks[1:])
                elif prog == "make":
                    for t in toks[1:]:
                        if not t.startswith("-") and "=" not in t and t not in targets:
                            bad.append(f"{where}: no make target {t!r} in the Makefile")
                elif re.match(r"^(python3?|\.venv/bin/python3?)$", toks[0]):
                    bad += _check_python(where, root, toks[1:])
    return bad


def _check_program(where: str, prog: str, parser: argparse.ArgumentParser, args: list[str]) -> list[str]:
    opts, subs = options_of(parser)
    bad = []
    sub = None
    if subs:
        i = 0
        while i < len(args) and args[i].startswith("-"):
            i += 2 if args[i] in ("--log-level",) else 1     # options of the program before the subcommand
        if i < len(args):
            name = args[i]
            if name not in subs:
                return [f"{where}: {prog} has no subcommand {name!r} (it has {', '.join(sorted(subs))})"]
            sub = subs[name]
            opts = opts | options_of(sub)[0]
    for t in args:
        flag = t.split("=", 1)[0].rstrip(".,)")
        if flag.startswith("--") and len(flag) > 2 and flag not in opts:
            bad.append(f"{where}: {prog}{' ' + sub.prog.split()[-1] if sub else ''} has no option {flag}")
    return bad


def _check_python(where: str, root: Path, args: list[str]) -> list[str]:
    if len(args) >= 2 and args[0] == "-m":
        mod = args[1]
        try:
            found = importlib.util.find_spec(mod) is not None
        except (ImportError, ValueError):
            found = False
        return [] if found else [f"{where}: no python module {mod!r}"]
    if args and args[0].endswith(".py") and not (root / args[0]).is_file():
        return [f"{where}: no file {args[0]}"]
    return []


# ---------------------------------------------------------------------------------------- fidelity
def source_files(root: Path, exts: tuple[str, ...] = (".py",)) -> list[Path]:
    """The project's files with these suffixes; SKIP_DIRS are pruned, not walked (a venv or asv's
    environments hold tens of thousands of files)."""
    out = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = [d for d in dirnames if d not in SKIP_DIRS]
        here = Path(dirpath)
        for name in filenames:
            p = here / name
            if p.suffix in exts and p.is_file():
                if p.relative_to(root).parts[0] != "tests" or p.name != "test_docs.py":
                    out.append(p)
    return sorted(out)


FIDELITY_CITE = re.compile(r"paper\s+fidelity:(?:\s|#)*([a-z][a-z0-9]*(?:-[a-z0-9]+)*)", re.I)
COMPARATOR_CITE = re.compile(r"\bcomparator-[a-z0-9]+(?:-[a-z0-9]+)*(-?\*)?")


def fidelity_citations(root: Path) -> list[tuple[str, int, str]]:
    out = []
    for f in source_files(root):
        text = f.read_text(encoding="utf-8", errors="replace")
        for m in FIDELITY_CITE.finditer(text):
            out.append((str(f.relative_to(root)), text.count("\n", 0, m.start()) + 1, m.group(1).lower()))
    return out


def comparator_citations(root: Path) -> list[tuple[str, int, str]]:
    out = []
    for f in source_files(root):
        text = f.read_text(encoding="utf-8", errors="replace")
        # a name broken over two lines ("comparator-\n    mpchinf-...") is one name
        joined = re.sub(r"(comparator-(?:[a-z0-9]+-)*)\n[\s#]*", r"\1", text)
        for m in COMPARATOR_CITE.finditer(joined):
            out.append((str(f.relative_to(root)), joined.count("\n", 0, m.start()) + 1, m.group(0)))
    return out


def fidelity_problems(root: Path) -> list[str]:
    bad = []
    page = root / "docs" / "paper_fidelity.md"
    names = anchors(page.read_text(encoding="utf-8")) if page.is_file() else set()
    for rel, n, name in fidelity_citations(root):
        if name not in names:
            bad.append(f"{rel}:{n}: cites 'paper fidelity: {name}', not a heading of docs/paper_fidelity.md")
    comp = root / "docs" / "comparators.md"
    items = set(re.findall(r"\*\*(comparator-[a-z0-9-]+)\*\*", comp.read_text(encoding="utf-8"))) \
        if comp.is_file() else set()
    for rel, n, cited in comparator_citations(root):
        if cited.endswith("*"):
            prefix = cited.rstrip("*")
            ok = any(i.startswith(prefix) for i in items)
        else:
            ok = cited in items
        if not ok:
            bad.append(f"{rel}:{n}: cites {cited}, not an item of docs/comparators.md")
    return bad


DOC_CITE = re.compile(r"\bdocs/([A-Za-z0-9_.-]+\.md)(?:#([A-Za-z0-9_-]+))?")


def doc_citation_problems(root: Path) -> list[str]:
    """Pages of docs/ (and their anchors) cited from code, configs and the Makefile."""
    bad = []
    files = source_files(root, (".py", ".yaml", ".yml", ".toml"))
    files += [p for p in (root / "Makefile", root / ".ci" / "run") if p.is_file()]
    for f in files:
        text = f.read_text(encoding="utf-8", errors="replace")
        for m in DOC_CITE.finditer(text):
            page = root / "docs" / m.group(1)
            n = text.count("\n", 0, m.start()) + 1
            where = f"{f.relative_to(root)}:{n}: cites {m.group(0)}"
            if not page.is_file():
                bad.append(f"{where}: no such page")
            elif m.group(2) and m.group(2) not in anchors(page.read_text(encoding="utf-8")):
                bad.append(f"{where}: no such heading")
    return bad


def readme_problems(root: Path) -> list[str]:
    readme = root / "README.md"
    lines = readme.read_text(encoding="utf-8").splitlines()
    bad = []
    if len(lines) > README_MAX_LINES:
        bad.append(f"README.md: {len(lines)} lines, more than {README_MAX_LINES}")
    bad += [f"README.md:{n}: {len(line)} characters, more than {README_MAX_WIDTH}"
            for n, line in enumerate(lines, 1) if len(line) > README_MAX_WIDTH]
    commands = {c.strip() for _n, c in command_lines(readme.read_text(encoding="utf-8"))}
    for cmd in ("make demo", "make test"):
        if cmd not in commands:
            bad.append(f"README.md: does not give `{cmd}` as a command")
    return bad


# ---------------------------------------------------------------------------------------- the tests
def test_every_relative_link_and_image_resolves():
    bad = link_problems(ROOT)
    assert not bad, "\n".join(bad)


def test_every_command_in_the_docs_exists():
    bad = command_problems(ROOT)
    assert not bad, "\n".join(bad)


def test_every_fidelity_item_cited_from_the_code_exists():
    assert len(fidelity_citations(ROOT)) >= 10, "the code's 'paper fidelity: <name>' citations were not found"
    assert comparator_citations(ROOT), "the code's comparator-* citations were not found"
    bad = fidelity_problems(ROOT)
    assert not bad, "\n".join(bad)


def test_every_docs_page_cited_from_the_code_exists():
    bad = doc_citation_problems(ROOT)
    assert not bad, "\n".join(bad)


def test_the_readme_is_the_front_door():
    bad = readme_problems(ROOT)
    assert not bad, "\n".join(bad)


def test_github_anchors():
    assert github_anchor("The improved variant (`mpfismc_bl_plus`)") == "the-improved-variant-mpfismc_bl_plus"
    assert github_anchor("On the real autopilots (`fc-companion bench --sitl`)") == \
        "on-the-real-autopilots-fc-companion-bench---sitl"
    assert github_anchor("SITL builds (real PX4 and ArduPilot)") == "sitl-builds-real-px4-and-ardupilot"
    assert anchors("# A\n## A\n```\n# not a heading\n```\n### A\n") == {"a", "a-1", "a-2"}


# ------------------------------------------------------------------ a broken tree: each check fails
BROKEN_README = """# broken

![a figure](docs/figures/missing.png)
See [the page](docs/page.md), [a heading it lacks](docs/page.md#no-such-heading), [gone](docs/gone.md)
and [outside](../elsewhere.md); [fine](docs/page.md#the-page) and [web](https://example.org/x).

```sh
make demo
make test
make no-such-target
cd ~/src/PX4-Autopilot && make px4_sitl_default
.venv/bin/fc-companion run --profile sim --no-such-flag
.venv/bin/fc-companion fly --fast
fc-sim --lockstep --warp 9
fc-linkem --a udpin:127.0.0.1:1 --ab-drop 0.1 --ab-teleport 1
python -m fc_no_such_module
```

Inline: `fc-companion campaign SPEC.yaml --engine ray --turbo`.
"""
BROKEN_PAGE = "# The page\n\nBack to the [README](../README.md#broken).\n"
BROKEN_FIDELITY = "# Paper fidelity\n\n### command-filter\n\ntext\n"
BROKEN_COMPARATORS = "# Comparators\n\n* **comparator-bs-gains**: text\n"
BROKEN_CODE = '''"""A module (paper fidelity: command-filter) citing comparator-bs-gains and comparator-bs-*."""
# paper fidelity: no-such-item
# deviation (comparator-se3-
#   made-up), see docs/no_such_page.md and docs/page.md#nowhere
'''
BROKEN_MAKEFILE = "demo:\n\techo demo\ntest:\n\techo test\n"


@pytest.fixture
def broken(tmp_path: Path) -> Path:
    (tmp_path / "docs").mkdir()
    (tmp_path / "README.md").write_text(BROKEN_README)
    (tmp_path / "docs" / "page.md").write_text(BROKEN_PAGE)
    (tmp_path / "docs" / "paper_fidelity.md").write_text(BROKEN_FIDELITY)
    (tmp_path / "docs" / "comparators.md").write_text(BROKEN_COMPARATORS)
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "mod.py").write_text(BROKEN_CODE)
    (tmp_path / "Makefile").write_text(BROKEN_MAKEFILE)
    return tmp_path


def test_a_broken_tree_fails_the_link_check(broken):
    bad = link_problems(broken)
    print("\n".join(bad))
    assert len(bad) == 4, bad
    assert "image 'docs/figures/missing.png': no such image" in bad[0]
    assert "link 'docs/page.md#no-such-heading': no heading #no-such-heading in docs/page.md" in bad[1]
    assert "link 'docs/gone.md': no such file" in bad[2]
    assert "link '../elsewhere.md': points outside the repository" in bad[3]


def test_a_broken_tree_fails_the_command_check(broken):
    bad = command_problems(broken)
    print("\n".join(bad))
    expected = ["no make target 'no-such-target'", "fc-companion run has no option --no-such-flag",
                "fc-companion has no subcommand 'fly'", "fc-sim has no option --warp",
                "fc-linkem has no option --ab-teleport", "no python module 'fc_no_such_module'",
                "fc-companion campaign has no option --turbo"]
    assert len(bad) == len(expected), bad
    for line, want in zip(bad, expected):
        assert want in line, (line, want)


def test_a_broken_tree_fails_the_fidelity_check(broken):
    bad = fidelity_problems(broken)
    print("\n".join(bad))
    assert len(bad) == 2, bad
    assert "pkg/mod.py:2: cites 'paper fidelity: no-such-item'" in bad[0]
    assert "pkg/mod.py:3: cites comparator-se3-made-up" in bad[1]


def test_a_broken_tree_fails_the_code_citation_check(broken):
    bad = doc_citation_problems(broken)
    print("\n".join(bad))
    assert len(bad) == 2, bad
    assert "cites docs/no_such_page.md: no such page" in bad[0]
    assert "cites docs/page.md#nowhere: no such heading" in bad[1]


def test_a_broken_readme_fails_the_front_door_check(broken):
    (broken / "README.md").write_text("# r\n\n" + "x" * 101 + "\n" + "line\n" * 250 + "`make test`\n")
    bad = readme_problems(broken)
    print("\n".join(bad))
    assert bad[0] == "README.md: 254 lines, more than 250"
    assert bad[1] == "README.md:3: 101 characters, more than 100"
    assert bad[2:] == ["README.md: does not give `make demo` as a command"]
