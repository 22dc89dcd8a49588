"""The repository documents itself: no citation of design notes outside it, every cited `docs/` file and
section exists (a bare § number in code means a section of docs/algorithm.md, docs/README.md)."""
from __future__ import annotations

import pathlib
import re
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
THIS = pathlib.Path(__file__).resolve()
SKIP_SUFFIXES = {".png", ".jpg", ".exr", ".whl", ".zip", ".npz", ".npy", ".blend", ".csv"}

# The names of the old external notes, assembled so that this file does not match itself.
_NOTES = "|".join(("ALGO" + "RITHM", "PLAT" + "FORM", "VALI" + "DATION"))
FORBIDDEN = re.compile(rf"\b(?:{_NOTES})\.md|\.\./shared|\b(?:{_NOTES})\b\s*(?:§|\d|section)")
DOC_PATH = re.compile(r"(?<![\w./-])docs/([\w-]+)\.md")
SECTION = re.compile(r"§\s?(\d+(?:\.\d+)*)(?:\s?[-–]\s?§?(\d+(?:\.\d+)*))?")
HEADING = re.compile(r"^#{2,4}\s+(\d+(?:\.\d+)*)\.?(?:\s|$)", re.M)
SEGMENT_BREAK = re.compile(r"[;()]")
HEADER_LINES = 25                      # a module's docstring or leading comment


def _files() -> list[pathlib.Path]:
    """Tracked files plus new files git does not ignore (a doc added in the same change counts)."""
    try:
        out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"],
                             cwd=ROOT, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    paths = []
    for name in out.splitlines():
        p = ROOT / name
        if p.suffix.lower() in SKIP_SUFFIXES or not p.is_file():
            continue
        paths.append(p)
    return paths


def _text(p: pathlib.Path) -> str | None:
    try:
        return p.read_text(encoding="utf-8")
    except (UnicodeDecodeError, OSError):
        return None


def _sources():
    for p in _files():
        text = _text(p)
        if text is not None:
            yield p, text


def _headings(doc: str) -> set[str]:
    p = ROOT / "docs" / f"{doc}.md"
    return set(HEADING.findall(p.read_text(encoding="utf-8"))) if p.is_file() else set()


def _citations(line: str, default: str | None):
    """(doc, section, explicit) of each § number in a line.  A number belongs to the last `docs/<name>.md`
    named before it in the same segment (segments end at ';', '(' and ')'), otherwise to ``default``
    (None: not attributed, skipped)."""
    for segment in SEGMENT_BREAK.split(line):
        tokens = sorted([(m.start(), "doc", m.group(1)) for m in DOC_PATH.finditer(segment)]
                        + [(m.start(), "sec", m.groups()) for m in SECTION.finditer(segment)])
        doc, explicit = default, False
        for _, kind, value in tokens:
            if kind == "doc":
                doc, explicit = value, True
            elif doc is not None:
                for number in value:
                    if number:
                        yield doc, number, explicit


def _rel(p: pathlib.Path) -> str:
    return str(p.relative_to(ROOT))


def test_no_citation_of_external_design_notes():
    bad = [f"{_rel(p)}:{i}: {line.strip()[:120]}"
           for p, text in _sources() if p.resolve() != THIS
           for i, line in enumerate(text.splitlines(), 1) if FORBIDDEN.search(line)]
    assert not bad, "cite docs/ instead of the external design notes:\n" + "\n".join(bad)


def test_cited_docs_files_exist():
    bad = [f"{_rel(p)}:{i}: docs/{m.group(1)}.md"
           for p, text in _sources()
           for i, line in enumerate(text.splitlines(), 1)
           for m in DOC_PATH.finditer(line) if not (ROOT / "docs" / f"{m.group(1)}.md").is_file()]
    assert not bad, "missing docs files:\n" + "\n".join(bad)


def test_cited_sections_exist():
    """Bare § numbers in .py/.glsl are docs/algorithm.md sections; `docs/<name>.md §n` anywhere must be
    a numbered heading of that file."""
    assert len(_headings("algorithm")) > 50
    cache: dict[str, set[str]] = {}
    bad = []
    for p, text in _sources():
        default = "algorithm" if p.suffix in (".py", ".glsl") else None
        for i, line in enumerate(text.splitlines(), 1):
            for doc, number, _ in _citations(line, default):
                headings = cache.setdefault(doc, _headings(doc))
                if number not in headings:
                    bad.append(f"{_rel(p)}:{i}: docs/{doc}.md §{number}")
    assert not bad, "cited sections without a heading:\n" + "\n".join(bad)


def test_modules_with_bare_sections_name_algorithm_md():
    """A module that uses bare § numbers says in its header (docstring or leading comment) that they are
    sections of docs/algorithm.md."""
    bad = []
    for p, text in _sources():
        if p.suffix not in (".py", ".glsl"):
            continue
        lines = text.splitlines()
        bare = any(not explicit for line in lines for _, _, explicit in _citations(line, "algorithm"))
        if bare and "docs/algorithm.md" not in "\n".join(lines[:HEADER_LINES]):
            bad.append(_rel(p))
    assert not bad, "say in the module header that § numbers refer to docs/algorithm.md:\n" + "\n".join(bad)


def test_parser_attributes_sections():
    line = "(docs/validation.md §3.4, §3.9; docs/algorithm.md §4.1-4.2, §5.1) §6-7"
    assert list(_citations(line, "algorithm")) == [
        ("validation", "3.4", True), ("validation", "3.9", True), ("algorithm", "4.1", True),
        ("algorithm", "4.2", True), ("algorithm", "5.1", True), ("algorithm", "6", False),
        ("algorithm", "7", False)]
    assert list(_citations("§5.4 steps 2-5", None)) == []
    assert HEADING.findall("## 4. SRBF\n### 4.4 Equirect\n#### 10.2 Cosines\n# 1 title\n") == ["4", "4.4", "10.2"]
