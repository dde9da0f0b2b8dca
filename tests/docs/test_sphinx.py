"""The docs build with Sphinx, warnings as errors (as .ci/run builds them): the Markdown
pages under docs/ (myst-parser) and the API reference under docs/api/."""

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DOCS = REPO / "docs"


def test_the_docs_build_without_warnings(tmp_path: Path) -> None:
    pytest.importorskip("sphinx", reason="sphinx is not installed (pip install -e '.[docs]')")
    pytest.importorskip("myst_parser", reason="myst-parser is not installed (the docs extra)")
    out = tmp_path / "html"
    r = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "-q", "-b", "html", str(DOCS), str(out)],
        capture_output=True, text=True, timeout=600, cwd=REPO, check=False,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    page = (out / "api" / "api.html").read_text(encoding="utf-8")
    for name in ("RunResult", "Scenario", "SetupError", "FirmwareCommand"):
        assert name in page, f"{name} missing from the API page"
    assert "tlfm_rig" in (out / "api" / "plugin.html").read_text(encoding="utf-8")
    # Every page of docs/ is in the build, and the root's toctree reaches it.
    index = (out / "index.html").read_text(encoding="utf-8")
    for md in sorted(DOCS.glob("*.md")):
        if md.stem != "index":
            assert (out / f"{md.stem}.html").exists(), md.name
            assert f'href="{md.stem}.html"' in index, f"{md.name} is not in the index's toctree"
    wire = (out / "wire.html").read_text(encoding="utf-8")
    assert "The lock-step protocol" in wire and "<ol" in wire  # the rules, numbered
