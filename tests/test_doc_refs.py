"""The project's references stay inside it: every docs/ page the code and the docs cite
exists (with the numbered section cited), and nothing cites a document outside the
repository."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SUFFIXES = {".py", ".md", ".xml", ".yaml", ".yml", ".toml", ".txt", ".cfg", ".json5"}
SKIP_DIRS = {"runs", "build", "dist", "node_modules", "__pycache__"}
#: a docs/ page, optionally followed by the section cited: "§3", "section 3", or a bare "3"
#: (not a quantity such as "3 mm" after the page name)
CITE = re.compile(
    r"docs/([A-Za-z0-9_/.-]+?\.md)"
    r"(?:,? ?(?:§ ?|sections? )?(\d+)\b(?![.\d]*\s*(?:mm|cm|m|s|rad|deg|%)))?"
)
#: documents that live outside the repository (the design, notes and paper files it grew
#: from, beside the checkout); spelled in pieces so that this file does not match itself
_D, _S = "DESI" + "GN", "sha" + "red"
OUTSIDE = re.compile(
    rf"{_D}\.md|{_D} §|{_D} \d|NOTES-" + r"ecosystem|PAPER-" + rf"bicompodiff|\.\./{_S}/"
)


def project_text_files() -> list[Path]:
    out = []
    for p in REPO.rglob("*"):
        rel = p.relative_to(REPO)
        if any(part.startswith(".") or part in SKIP_DIRS for part in rel.parts[:-1]):
            continue
        if any(part.endswith(".egg-info") for part in rel.parts):
            continue
        if p.is_file() and (p.suffix in SUFFIXES or p.name == "Makefile"):
            out.append(p)
    return sorted(out)


def sections(page: Path) -> set[str]:
    """The numbers of a page's numbered headings ("## 3. Arm frames" -> "3")."""
    return set(re.findall(r"^#+ (\d+)\.", page.read_text(), flags=re.M))


def test_cited_docs_pages_and_sections_exist():
    bad = []
    for f in project_text_files():
        for n, line in enumerate(f.read_text(errors="replace").splitlines(), 1):
            for m in CITE.finditer(line):
                page = REPO / "docs" / m.group(1)
                where = f"{f.relative_to(REPO)}:{n}"
                if not page.is_file():
                    bad.append(f"{where}: no {page.relative_to(REPO)}")
                elif m.group(2) and sections(page) and m.group(2) not in sections(page):
                    bad.append(f"{where}: {page.relative_to(REPO)} has no section {m.group(2)}")
    assert not bad, "\n".join(bad)


def test_nothing_cites_a_document_outside_the_repository():
    bad = [
        f"{f.relative_to(REPO)}:{n}: {line.strip()[:90]}"
        for f in project_text_files()
        for n, line in enumerate(f.read_text(errors="replace").splitlines(), 1)
        if OUTSIDE.search(line)
    ]
    assert not bad, "\n".join(bad)


def test_the_checks_can_fail():
    assert OUTSIDE.search(f"the contracts of ../{_S}/{_D}.md hold")
    assert OUTSIDE.search(f"({_D} 9 Exec)")
    assert not OUTSIDE.search("the design notes (docs/design-notes.md)")
    m = CITE.search("grasp frame of docs/frames.md §3 (origin")
    assert m and m.groups() == ("frames.md", "3")
    assert CITE.search("see docs/frames.md section 2.").group(2) == "2"
    assert "3" in sections(REPO / "docs" / "frames.md")
