"""The repository explains itself: no citation of a design page a clone does not have, and every
`docs/<file>.md#anchor` it cites exists, so a reader who follows a comment lands somewhere."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
SKIP_DIRS = {".git", ".venv", "venv", "recordings", "__pycache__", "build", "dist", "node_modules"}
SUFFIXES = {".py", ".md", ".toml"}

# The external design page the code once cited (spelt so this file does not match itself), and
# notes kept in the issue tracker, which a clone lacks too: state the reason or cite docs/*.md.
_EXTERNAL = "design".upper()
EXTERNAL = re.compile(rf"{_EXTERNAL}(\.md|\s*§|\s+section\b)|(?i:issue (\d+ )?notes)")
# docs/<file>.md[#anchor] anywhere (comments, docstrings, docs, README, toml).
DOC_REF = re.compile(r"(?<![\w./-])docs/([\w.-]+\.md)(?:#([\w-]+))?")
# Relative Markdown links inside a Markdown file: [text](file.md#anchor) or [text](#anchor).
MD_LINK = re.compile(r"\]\((?!https?:)([\w./-]*\.md)?(?:#([\w-]+))?\)")
HEADING = re.compile(r"^(#{1,6})\s+(.+?)\s*#*\s*$")
EXPLICIT = re.compile(r"<a\s+(?:id|name)=\"([^\"]+)\"", re.IGNORECASE)


def repo_files() -> list[Path]:
    """Every .py, .md and .toml file of the repository (not the environment or results)."""
    out = []
    for path in ROOT.rglob("*"):
        rel = path.relative_to(ROOT).parts
        if path.suffix in SUFFIXES and path.is_file() and not SKIP_DIRS.intersection(rel[:-1]):
            if not any(p.endswith(".egg-info") for p in rel):
                out.append(path)
    return sorted(out)


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: link text kept, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # [text](url) → text
    text = re.sub(r"<[^>]+>", "", text).strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """The anchors a Markdown file defines: its headings' slugs and explicit <a id=…> tags."""
    found: set[str] = set()
    seen: dict[str, int] = {}
    fenced = False
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        if fenced:
            continue
        found.update(EXPLICIT.findall(line))
        m = HEADING.match(line)
        if m:
            base = slug(m.group(2))
            n = seen.get(base, 0)
            seen[base] = n + 1
            found.add(base if n == 0 else f"{base}-{n}")
    return found


def citations(path: Path) -> list[tuple[Path, str | None, int]]:
    """(target file, anchor or None, line) of every docs citation and relative Markdown link."""
    out = []
    for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        for name, anchor in DOC_REF.findall(line):
            out.append((DOCS / name, anchor or None, i))
        if path.suffix == ".md":
            for name, anchor in MD_LINK.findall(line):
                if name or anchor:
                    target = (path.parent / name).resolve() if name else path
                    out.append((target, anchor or None, i))
    return out


def test_slug_follows_github():
    assert slug("1. Link") == "1-link"
    assert slug("Cost (benchmarks/recording_bench.py)") == "cost-benchmarksrecording_benchpy"
    assert slug("Task model: the flat-foot stance and B (Eq. 12–13)") == (
        "task-model-the-flat-foot-stance-and-b-eq-1213"
    )


def test_no_citation_of_an_external_design_page():
    hits = [
        f"{path.relative_to(ROOT)}:{i}: {line.strip()}"
        for path in repo_files()
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if EXTERNAL.search(line)
    ]
    assert not hits, "cite docs/*.md instead:\n" + "\n".join(hits)


def test_every_cited_doc_and_anchor_exists():
    cache: dict[Path, set[str]] = {}
    bad = []
    for path in repo_files():
        for target, anchor, line in citations(path):
            where = f"{path.relative_to(ROOT)}:{line}"
            if not target.is_file():
                bad.append(f"{where}: no file {target.relative_to(ROOT)}")
            elif anchor is not None:
                if target not in cache:
                    cache[target] = anchors(target)
                if anchor not in cache[target]:
                    bad.append(f"{where}: no anchor #{anchor} in {target.relative_to(ROOT)}")
    assert not bad, "\n".join(bad)
    assert DOCS / "design.md" in cache, "the code cites docs/design.md sections"
