"""The CAN log formats of ``rig.run --log`` and ``rig.replay``: what a file name picks.

python-can chooses a writer or reader by suffix (``can.Logger``, ``can.LogReader``);
its text formats may also be gzipped (``run.asc.gz``), and ``.mf4`` needs asammdf.
This module decides it once, from the name alone, with one-line errors, so a run
refuses a log it cannot write before anything is opened, and the replay one it
cannot read.
"""

__all__ = [
    "BINARY_SUFFIXES",
    "GZIP_SUFFIX",
    "MF4_INSTALL",
    "READ_SUFFIXES",
    "TEXT_SUFFIXES",
    "WRITE_SUFFIXES",
    "LogFormat",
    "LogFormatError",
    "log_format",
    "require_support",
    "writer_class",
]

from dataclasses import dataclass
from pathlib import Path

import can
from can.io.generic import MessageWriter

from rig.hil.can_internals import asammdf_loaded
from rig.hil.mf4log import BatchedMF4Writer

TEXT_SUFFIXES = (".asc", ".csv", ".log", ".trc", ".txt")  # text: each may end in .gz too
BINARY_SUFFIXES = (".blf", ".mf4")  # each compresses its own data: never gzipped
WRITE_SUFFIXES = TEXT_SUFFIXES + BINARY_SUFFIXES
READ_SUFFIXES = (".asc", ".blf", ".csv", ".log", ".trc", ".mf4")  # .txt is write-only
GZIP_SUFFIX = ".gz"
MF4_INSTALL = "pip install '.[mf4]'"  # the project's extra, python-can[mf4]'s asammdf


@dataclass(frozen=True)
class LogFormat:
    """A log's format as its name gives it.

    Attributes
    ----------
    suffix : str
        The format, lower case: ``".asc"`` for ``run.asc`` and ``run.ASC.gz``.
    gzip : bool
        The file is that format gzipped.
    """

    suffix: str
    gzip: bool = False

    @property
    def binary(self) -> bool:
        """Written as bytes (BLF, MF4), not text."""
        return self.suffix in BINARY_SUFFIXES

    @property
    def name(self) -> str:
        """How the name ends: ``.asc.gz``."""
        return self.suffix + (GZIP_SUFFIX if self.gzip else "")


class LogFormatError(ValueError):
    """A log name python-can cannot write or read here; the message names the fix."""


def _known(suffixes: tuple[str, ...]) -> str:
    gzipped = " ".join(s + GZIP_SUFFIX for s in suffixes if s in TEXT_SUFFIXES)
    return f"{' '.join(suffixes)}, or gzipped text: {gzipped}"


def log_format(path: Path, suffixes: tuple[str, ...] = WRITE_SUFFIXES) -> LogFormat:
    """The format of log ``path`` among ``suffixes`` (default: what ``--log`` writes).

    Raises
    ------
    LogFormatError
        If the name ends in no known suffix, or gzips a binary format.
    """
    suffix = path.suffix.lower()
    gzip = suffix == GZIP_SUFFIX
    if gzip:
        suffix = Path(path.stem).suffix.lower()
    if suffix not in suffixes:
        shown = suffix + (GZIP_SUFFIX if gzip else "")
        what = repr(shown) if shown else "(no suffix)"
        raise LogFormatError(f"unknown log format {what}; use one of {_known(suffixes)}")
    if gzip and suffix in BINARY_SUFFIXES:
        raise LogFormatError(
            f"{suffix} compresses its own data and is not gzipped; drop the .gz ({suffix}), "
            "or gzip a text format (.asc.gz)"
        )
    return LogFormat(suffix, gzip)


def require_support(fmt: LogFormat, verb: str) -> None:
    """Refuse a format python-can cannot ``verb`` ("write", "read") here: MF4 without
    asammdf (python-can's own import of it decides, as its MF4 writer and reader do)."""
    if fmt.suffix == ".mf4" and not asammdf_loaded():
        other = "log to" if verb == "write" else "record to"
        raise LogFormatError(
            f"to {verb} MF4, python-can needs the asammdf package (the mf4 extra); "
            f"install it ({MF4_INSTALL}) or {other} .blf or .asc"
        )


def writer_class(fmt: LogFormat) -> type[MessageWriter]:
    """python-can's writer of ``fmt`` (for a gzipped one, of the text inside; for MF4,
    `BatchedMF4Writer`).

    Raises
    ------
    LogFormatError
        As `require_support`.
    """
    require_support(fmt, "write")
    if fmt.suffix == ".mf4":
        return BatchedMF4Writer  # python-can's, fed a batch at each flush
    return can.io.MESSAGE_WRITERS[fmt.suffix]
