"""Every relative link in README.md and docs/ resolves, and every document the code names exists."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted([ROOT / "README.md", *(ROOT / "docs").rglob("*.md")])
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
CODE_DOC = re.compile(r"\b(docs/[\w./-]+\.md|[A-Z][A-Z_]+\.md)\b")  # docs pages and README-style names


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to dashes."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    out, fence = set(), False
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("```"):
            fence = not fence
        elif not fence and line.startswith("#"):
            out.add(_slug(line.lstrip("#")))
    return out


def _links(path: Path) -> list[str]:
    text, fence, out = path.read_text(encoding="utf-8"), False, []
    for line in text.splitlines():
        if line.startswith("```"):
            fence = not fence
        elif not fence:
            out += LINK.findall(line)
    return out


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(doc: Path) -> None:
    broken = []
    for target in _links(doc):
        if re.match(r"^[a-z]+:", target):  # http:, https:, mailto:
            continue
        file_part, _, anchor = target.partition("#")
        dest = (doc.parent / file_part).resolve() if file_part else doc
        if not dest.exists():
            broken.append(target)
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            broken.append(target)
    assert not broken, f"{doc.relative_to(ROOT)}: broken links {broken}"


def test_documents_named_in_code_exist() -> None:
    missing = []
    for src in sorted([*ROOT.glob("lumenseg/**/*.py"), *ROOT.glob("deploy/**/*.py"),
                       *ROOT.glob("servo/**/*.py"), *ROOT.glob("tests/**/*.py"),
                       *ROOT.glob("benchmarks/*.py"), *ROOT.glob("configs/**/*.yaml")]):
        if src == Path(__file__).resolve():
            continue
        for name in CODE_DOC.findall(src.read_text(encoding="utf-8")):
            if name == "MODEL_CARD.md":
                continue  # written by the code next to a model, not a document of the repository
            candidates = [ROOT / name, ROOT / "docs" / name]
            if not any(c.exists() for c in candidates):
                missing.append(f"{src.relative_to(ROOT)}: {name}")
    assert not missing, "documents named in code do not exist: " + "; ".join(missing)
