"""ARCHITECTURE.md's "may import" column is a fact: import-linter's contracts in
pyproject.toml ([tool.importlinter]) hold on the tree, and a tree that breaks one fails."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("firmware_model", "rig", "tools")
_LINT = (
    "import sys; from importlinter.cli import lint_imports; "
    "sys.exit(lint_imports(no_cache=True, no_logo=True))"
)


def _lint(root: Path) -> subprocess.CompletedProcess[str]:
    # A process of its own, rooted at `root`: grimp finds the packages on its sys.path.
    env = {"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin", "COLUMNS": "400"}
    return subprocess.run(
        [sys.executable, "-c", _LINT],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def _copy_tree(dst: Path) -> Path:
    shutil.copy(REPO / "pyproject.toml", dst / "pyproject.toml")
    for pkg in PACKAGES:
        shutil.copytree(REPO / pkg, dst / pkg, ignore=shutil.ignore_patterns("*.c", "*.h", "*.o"))
    return dst


def test_the_tree_keeps_every_contract() -> None:
    done = _lint(REPO)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "0 broken" in done.stdout


@pytest.mark.parametrize(
    ("module", "line", "contract"),
    [
        ("firmware_model/q15.py", "import rig.hil.roles", "floors"),  # a floor imports up
        ("rig/plant/physics.py", "import rig.offline.batch", "floors"),
        ("firmware_model/codec.py", "import time", "the firmware is what gets ported"),
        ("rig/plant/sensors.py", "import can", "know no bus and no clock"),
        ("rig/hil/metrics.py", "import pytest", "only the plugin imports pytest"),
    ],
)
def test_a_broken_rule_fails(tmp_path: Path, module: str, line: str, contract: str) -> None:
    root = _copy_tree(tmp_path)
    path = root / module
    path.write_text(path.read_text(encoding="utf-8") + f"\n{line}  # noqa\n", encoding="utf-8")
    done = _lint(root)
    assert done.returncode != 0, done.stdout
    broken = [ln for ln in done.stdout.splitlines() if ln.endswith("BROKEN")]
    assert any(contract in ln for ln in broken), done.stdout
