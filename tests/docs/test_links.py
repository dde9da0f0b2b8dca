"""Every relative link of the README and the docs pages reaches a file of the tree, and
every ``#anchor`` a heading of its page (as GitHub and myst-parser slug headings).

Sphinx cannot check the links that leave docs/ (``../firmware_model/c/README.md``), so
docs/conf.py silences them there and this test checks them all."""

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PAGES = [
    REPO / "README.md",
    REPO / "ARCHITECTURE.md",
    REPO / "firmware_model" / "c" / "README.md",
    *sorted((REPO / "docs").glob("*.md")),
]
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def _prose(text: str) -> str:
    """The page without its fenced code blocks (no links or headings in there)."""
    return re.sub(r"^```.*?^```", "", text, flags=re.M | re.S)


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = heading.strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    heads = re.findall(r"^#{1,6} (.+)$", _prose(page.read_text(encoding="utf-8")), flags=re.M)
    return {slug(h) for h in heads}


def test_slug_is_githubs() -> None:
    assert slug("Replay: `python -m rig.replay LOG`") == "replay-python--m-rigreplay-log"
    assert slug("The system (paper eqs. 1-8, Table 1)") == "the-system-paper-eqs-1-8-table-1"
    assert slug("CI: `.ci/run`") == "ci-cirun"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(REPO).as_posix())
def test_every_relative_link_resolves(page: Path) -> None:
    broken = []
    for target in LINK.findall(_prose(page.read_text(encoding="utf-8"))):
        if re.match(r"[a-z]+:", target):
            continue  # https:, mailto:
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            broken.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(f"{target}: no heading #{anchor} in {dest.name}")
    assert not broken, f"{page.name}: {broken}"
