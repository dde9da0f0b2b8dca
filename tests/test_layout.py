"""The layout is the architecture: ARCHITECTURE.md's code map names every package, every
top-level folder and every module, every path and file it names exists, ``rig/`` holds only
thin entry modules, and the firmware imports no rig."""

import ast
import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TOP_LEVEL = ("firmware_model", "rig", "dbc", "docs", "tests", "tools")  # the card's folders
MAX_RIG_MODULES = 8  # rig/ itself: entry modules only (run, simulate, cli, ...)
FIRMWARE_FORBIDDEN = ("can", "time", "threading", "logging", "rig", "socket", "os")
FILE = r"[\w./-]+\.(?:py|c|h|dbc|md|toml)"  # a backticked name with a file's extension


def _code_map() -> dict[str, str]:
    """The code map's rows: the package's folder (``rig.hil`` and ``rig/hil`` both read as
    ``rig/hil/``) to its row's other columns."""
    text = (REPO / "ARCHITECTURE.md").read_text(encoding="utf-8")
    section = text.split("## Code map", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for name, rest in re.findall(r"^\| `([^`]+)`[^|]* \| (.+) \|$", section, flags=re.M):
        rows[name.replace(".", "/").rstrip("/") + "/"] = rest
    return rows


def _packages() -> list[str]:
    found = []
    for top in ("firmware_model", "rig"):
        for init in sorted((REPO / top).rglob("__init__.py")):
            found.append(init.parent.relative_to(REPO).as_posix() + "/")
    return found


def test_the_code_map_names_every_package_and_top_level_folder() -> None:
    rows = _code_map()
    missing = [p for p in [*_packages(), *(t + "/" for t in TOP_LEVEL)] if p not in rows]
    assert not missing, f"ARCHITECTURE.md's code map lacks rows for {missing}"


# The top level is the front door: the card's folders, the README, the map, the project
# file; every other topic is a page under docs/ (a notes file at the top is a notebook).
TOP_LEVEL_FILES = ("README.md", "ARCHITECTURE.md", "pyproject.toml", ".gitignore")


def test_the_top_level_holds_the_folders_and_the_front_door_only() -> None:
    tracked = subprocess.run(
        ["git", "ls-tree", "--name-only", "HEAD"], cwd=REPO, capture_output=True, text=True
    ).stdout.split()
    if not tracked:
        pytest.skip("not a git checkout (an sdist): no tracked top level to check")
    extra = [n for n in tracked if n not in (*TOP_LEVEL, *TOP_LEVEL_FILES, ".ci")]
    assert not extra, f"top-level {extra}: put the topic in a page under docs/"


def test_every_path_in_the_code_map_exists() -> None:
    gone = [p for p in _code_map() if not (REPO / p).is_dir()]
    assert not gone, f"ARCHITECTURE.md's code map names folders that do not exist: {gone}"


def test_every_file_a_code_map_row_names_exists() -> None:
    # A row names its files in backticks: `rig_link.c` is in that row's folder (or below it).
    for folder, what in _code_map().items():
        for name in re.findall(rf"`({FILE})`", what):
            hits = [*(REPO / folder).rglob(Path(name).name)] if "/" not in name else []
            assert (REPO / folder / name).exists() or hits, f"{folder}{name} (ARCHITECTURE.md)"


def test_every_module_of_a_package_is_named_in_its_row() -> None:
    # The row of a Python package names each of its modules, `name` or `name.py`.
    rows = _code_map()
    for package in _packages():
        names = set(re.findall(r"`([\w.]+)`", rows[package]))
        for py in sorted((REPO / package).glob("*.py")):
            if py.stem in ("__init__", "__main__"):
                continue
            dotted = (package + py.stem).replace("/", ".")
            assert names & {py.stem, py.name, dotted}, f"{package}{py.name} (ARCHITECTURE.md)"


def test_rig_holds_only_thin_entry_modules() -> None:
    modules = sorted(p.name for p in (REPO / "rig").glob("*.py"))
    assert len(modules) <= MAX_RIG_MODULES, modules


def test_every_folder_with_python_is_a_regular_package() -> None:
    for top in ("firmware_model", "rig", "tools"):
        for py in (REPO / top).rglob("*.py"):
            if "c" in py.relative_to(REPO).parts[1:2]:
                continue  # firmware_model/c holds no Python package
            assert (py.parent / "__init__.py").exists(), f"{py.parent} lacks __init__.py"


def _modules(path: Path) -> set[str]:
    """Every module ``path`` imports, dotted in full."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _imports(path: Path) -> set[str]:
    return {m.split(".")[0] for m in _modules(path)}


def test_the_firmware_has_no_io_no_clock_and_no_rig() -> None:
    for py in sorted((REPO / "firmware_model").glob("*.py")):
        bad = _imports(py) & set(FIRMWARE_FORBIDDEN)
        assert not bad, f"{py.name} imports {sorted(bad)}"


def test_the_plant_and_the_offline_loops_know_no_bus() -> None:
    for pkg in ("plant", "offline", "analysis", "wire"):
        for py in sorted((REPO / "rig" / pkg).glob("*.py")):
            hil = [m for m in _modules(py) if m.startswith("rig.hil")]
            assert not hil, f"rig/{pkg}/{py.name} imports {hil}"
            assert "can" not in _imports(py), f"rig/{pkg}/{py.name} imports python-can"


def test_entry_modules_talk_to_the_layers_only() -> None:
    # rig.run goes through the HIL and analysis layers, not straight to the firmware or plant.
    for entry in ("run.py", "simulate.py"):
        tree = ast.parse((REPO / "rig" / entry).read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module:
                assert not node.module.startswith(("firmware_model", "rig.plant")), (
                    f"rig/{entry} imports {node.module}"
                )
