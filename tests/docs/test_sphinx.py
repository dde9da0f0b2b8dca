"""The API reference builds with Sphinx, warnings as errors (as .ci/run builds it)."""

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def test_the_api_reference_builds_without_warnings(tmp_path):
    pytest.importorskip("sphinx", reason="sphinx is not installed (pip install -e '.[docs]')")
    out = tmp_path / "html"
    r = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "-q", "-b", "html", str(REPO / "docs" / "api"),
         str(out)],
        capture_output=True, text=True, timeout=600, cwd=REPO, check=False,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    page = (out / "api.html").read_text(encoding="utf-8")
    for name in ("RunResult", "Scenario", "SetupError", "FirmwareCommand"):
        assert name in page, f"{name} missing from the API page"
    assert "tlfm_rig" in (out / "plugin.html").read_text(encoding="utf-8")
