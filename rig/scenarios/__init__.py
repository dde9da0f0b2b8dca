"""The shipped scenarios: ``rig/scenarios/NAME.toml``, installed with the package.

``python -m rig.run --list-scenarios`` lists them; ``--scenario NAME`` runs one.
"""

__all__ = ["DEFAULT", "names", "path"]

from importlib import resources
from pathlib import Path

DEFAULT = "paper"  # the paper's set-up: what a run with no scenario does


def _folder() -> Path:
    return Path(str(resources.files(__name__)))


def names() -> list[str]:
    """The shipped scenarios' names, sorted."""
    return sorted(p.stem for p in _folder().glob("*.toml"))


def path(name: str) -> Path | None:
    """The file of shipped scenario ``name``, or None."""
    p = _folder() / f"{name}.toml"
    return p if name in names() and p.is_file() else None
