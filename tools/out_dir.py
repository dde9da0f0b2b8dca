"""Where the tools write: refuse to overwrite without ``--force``, fail in one line.

Every check raises `rig.cli.CliError` (one line on stderr, exit 2, via
`rig.cli.run_main`) before anything is written. Writability is tried, not
guessed: root passes every permission check, yet cannot create files in
``/sys`` or on a read-only mount.
"""

__all__ = ["check_out_dir", "write_file", "write_or_print", "write_texts"]

import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

from rig.cli import CliError


def _refuse_folders(out: Path, paths: Sequence[Path]) -> None:
    dirs = [str(p) for p in paths if p.is_dir()]
    if dirs:
        raise CliError(f"--out {out}: {', '.join(dirs)} is a folder; remove it first")


def _refuse_existing(out: Path, paths: Sequence[Path], force: bool) -> None:
    existing = [str(p) for p in paths if p.exists()]
    if existing and not force:
        verb = "exists" if len(existing) == 1 else "exist"
        raise CliError(
            f"--out {out}: {', '.join(existing)} already {verb}; "
            "pass --force to overwrite or choose another folder"
        )


def _check_writable(out: Path) -> None:
    try:
        with tempfile.NamedTemporaryFile(dir=out, prefix=".tlfm-probe-"):
            pass
    except OSError as e:
        raise CliError(
            f"--out {out}: cannot write into it ({e.strerror or e}); choose a writable folder"
        ) from None


def check_out_dir(out: Path, names: Sequence[str], force: bool, create: bool = False) -> None:
    """Refuse ``out`` unless the files ``names`` can be written into it.

    Parameters
    ----------
    out : Path
        The output folder. If it does not exist: fine when ``create`` (the caller
        makes it), else refused.
    names : sequence of str
        The files the tool writes there.
    force : bool
        Overwrite existing files (``--force``); without it an existing one is refused.
    create : bool
        Whether the tool creates a missing ``out``.
    """
    if out.exists() and not out.is_dir():
        raise CliError(f"--out {out}: is not a folder; give a folder name")
    if not out.exists():
        if create:
            return
        raise CliError(f"--out {out}: not a directory; create it first")
    paths = [out / name for name in names]
    _refuse_folders(out, paths)
    _refuse_existing(out, paths, force)
    _check_writable(out)


def write_texts(out: Path, texts: Mapping[str, str], encoding: str = "ascii") -> None:
    """Write ``{name: text}`` into ``out`` with LF line ends; an OSError is one line."""
    for name, text in texts.items():
        path = out / name
        try:
            path.write_text(text, encoding=encoding, newline="\n")
        except OSError as e:
            raise CliError(f"--out {out}: cannot write {path} ({e.strerror or e})") from None


def write_file(path: Path, text: str, what: str) -> None:
    """Write ``text`` to ``path`` (the option ``what``), ASCII with LF line ends; an
    OSError is one line."""
    try:
        path.write_text(text, encoding="ascii", newline="\n")
    except OSError as e:
        raise CliError(f"{what} {path}: {e.strerror or e}") from None


def write_or_print(path: Path | None, text: str, what: str = "--out") -> None:
    """`write_file` to ``path``, or onto stdout when it is None (no ``--out``)."""
    if path is None:
        sys.stdout.write(text)
    else:
        write_file(path, text, what)
