"""Every relative link in README.md and docs/*.md points to a file or folder of the repository
(a fresh clone has nothing outside it, so a link there is broken for every user)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

# [text](target) and [text](target "title"); images ![..](..) included
LINK = re.compile(r"\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
FENCE = re.compile(r"^(```|~~~).*?^\1", re.S | re.M)
CODE_SPAN = re.compile(r"`[^`\n]*`")


def relative_links(text: str) -> list[str]:
    """The relative link targets of a Markdown text, without fenced code and code spans and
    without their #fragment."""
    text = CODE_SPAN.sub("", FENCE.sub("", text))
    targets = []
    for target in LINK.findall(text):
        if re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", target) or target.startswith("#"):
            continue  # http:, https:, mailto: ... and links inside the same page
        targets.append(target.split("#", 1)[0])
    return targets


def test_the_link_finder_sees_links_and_skips_code() -> None:
    text = ("see [a](docs/a.md#x), ![img](b.png \"t\"), [web](https://x.org/y.md), "
            "[here](#top), `[not](code.md)`\n```bash\n[no](fenced.md)\n```\n")
    assert relative_links(text) == ["docs/a.md", "b.png"]


def outside_paths(text: str) -> list[str]:
    """Paths in code spans that climb out of the checkout (``../...``): no clone has them."""
    return [s.strip("`") for s in CODE_SPAN.findall(text) if s.startswith("`../")]


def test_the_outside_path_finder() -> None:
    assert outside_paths("see `../shared/NOTES.md` and `docs/x.md`") == ["../shared/NOTES.md"]


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_paths_outside_the_checkout(doc: Path) -> None:
    bad = outside_paths(doc.read_text(encoding="utf-8"))
    assert not bad, f"{doc.relative_to(ROOT)}: paths outside the repository: {bad}"


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve_inside_the_repository(doc: Path) -> None:
    broken = []
    for target in relative_links(doc.read_text(encoding="utf-8")):
        path = (doc.parent / target).resolve()
        if not path.is_relative_to(ROOT) or not path.exists():
            broken.append(target)
    assert not broken, f"{doc.relative_to(ROOT)}: links that resolve to no file of the " \
                       f"repository: {broken}"
