"""Whether a path may be an output: checked at start-up, before anything is created.

No two outputs on one file, no directory, an existing regular file only with
``--force``, a FIFO or character device (``/dev/stdout``) is written into, never
replaced. The checks touch nothing; `rig.hil.outputs` creates the files later.
"""

__all__ = ["OutputPathError", "check_path", "check_paths"]

import os
import stat
from collections.abc import Sequence
from pathlib import Path


class OutputPathError(ValueError):
    """A path that cannot be an output (bad input: exit 2); nothing was created."""


def _kind(mode: int) -> str | None:
    """What an existing path is, if it is not something an output may be written into."""
    if stat.S_ISDIR(mode):
        return "is a directory; give a file name"
    if stat.S_ISREG(mode) or stat.S_ISFIFO(mode) or stat.S_ISCHR(mode):
        return None
    return "is neither a file, a FIFO nor a character device; give a file name"


def check_path(path: Path, force: bool, option: str) -> None:
    """Refuse an output path that exists (a regular file, without --force), is a
    directory, or cannot be created. Touches nothing: root passes every permission
    check, so what cannot be created (in /proc) is found by `Outputs.open`."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    except OSError as e:
        raise OutputPathError(f"{option} {path}: {e.strerror or e}") from None
    if st is not None:
        why = _kind(st.st_mode)
        if why is not None:
            raise OutputPathError(f"{option} {path}: {why}")
        if stat.S_ISREG(st.st_mode) and not force:
            raise OutputPathError(
                f"{option} {path}: already exists; choose another name or pass --force"
            )
        if not os.access(path, os.W_OK):
            raise OutputPathError(f"{option} {path}: cannot be written (permission denied)")
        return
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise OutputPathError(f"{option} {path}: folder {parent} does not exist; create it first")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputPathError(
            f"{option} {path}: cannot be written (permission denied); choose a writable location"
        )
    if os.statvfs(parent).f_flag & os.ST_RDONLY:
        raise OutputPathError(
            f"{option} {path}: cannot be written (read-only file system); "
            "choose a writable location"
        )


def _identity(path: Path) -> tuple[int, int] | str:
    try:
        st = os.stat(path)
    except OSError:
        return os.path.realpath(path)
    return st.st_dev, st.st_ino


def check_paths(outputs: Sequence[tuple[str, Path | None]], force: bool) -> None:
    """`check_path` each (option, path) given, and refuse two options naming one file."""
    seen: dict[tuple[int, int] | str, str] = {}
    for option, path in outputs:
        if path is None:
            continue
        check_path(path, force, option)
        key = _identity(path)
        if key in seen:
            raise OutputPathError(
                f"{seen[key]} and {option} both name {path}; give each output its own file"
            )
        seen[key] = option
