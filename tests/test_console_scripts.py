"""The console scripts of ``[project.scripts]``: one per entry module, named as the module
is (``tlfm-run`` is ``python -m rig.run``), each a callable that answers ``--help``."""

import importlib
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ENTRY_MODULES = ("rig.run", "rig.simulate", "rig.replay", "rig.campaign")


def _scripts() -> dict[str, str]:
    with open(REPO / "pyproject.toml", "rb") as f:
        scripts: dict[str, str] = tomllib.load(f)["project"]["scripts"]
    return scripts


def test_every_entry_module_has_its_script_named_as_it_is() -> None:
    named = {f"tlfm-{m.split('.')[1]}": m for m in ENTRY_MODULES}
    scripts = _scripts()
    assert sorted(scripts) == sorted(named)
    for name, target in scripts.items():
        assert target.split(":")[0].startswith(named[name]), (name, target)


@pytest.mark.parametrize("name", sorted(_scripts()))
def test_a_script_answers_help(name: str, monkeypatch, capsys) -> None:
    module, attr = _scripts()[name].split(":")
    entry = getattr(importlib.import_module(module), attr)
    monkeypatch.setattr("sys.argv", [name, "--help"])
    with pytest.raises(SystemExit) as done:
        entry()
    assert done.value.code == 0
    assert "usage:" in capsys.readouterr().out
