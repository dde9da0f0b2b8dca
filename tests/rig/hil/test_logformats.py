"""rig.hil.logformats: what a log's name picks, and the one-line refusals."""

from pathlib import Path

import can
import pytest

from rig.hil import logformats
from rig.hil.can_internals import asammdf_loaded
from rig.hil.logformats import (
    READ_SUFFIXES,
    WRITE_SUFFIXES,
    LogFormat,
    LogFormatError,
    log_format,
    require_support,
    writer_class,
)
from rig.hil.mf4log import BatchedMF4Writer

NAMES = {
    "run.asc": LogFormat(".asc"),
    "run.blf": LogFormat(".blf"),
    "run.csv": LogFormat(".csv"),
    "run.log": LogFormat(".log"),
    "run.trc": LogFormat(".trc"),
    "run.mf4": LogFormat(".mf4"),
    "run.txt": LogFormat(".txt"),
    "run.asc.gz": LogFormat(".asc", gzip=True),
    "run.csv.gz": LogFormat(".csv", gzip=True),
    "run.log.gz": LogFormat(".log", gzip=True),
    "run.trc.gz": LogFormat(".trc", gzip=True),
    "RUN.ASC.GZ": LogFormat(".asc", gzip=True),
    "2026.12.16.log": LogFormat(".log"),
}


@pytest.mark.parametrize("name", sorted(NAMES))
def test_a_name_picks_its_format(name):
    fmt = log_format(Path("out") / name)
    assert fmt == NAMES[name]
    assert fmt.binary == (fmt.suffix in (".blf", ".mf4"))
    assert fmt.name == name.lower()[-len(fmt.name) :]


REFUSED = {
    "run.pcap": ("unknown log format '.pcap'", ".asc.gz"),
    "run": ("unknown log format (no suffix)",),
    "run.gz": ("unknown log format '.gz'",),
    "run.blf.gz": (".blf compresses its own data", "drop the .gz"),
    "run.mf4.gz": (".mf4 compresses its own data", "drop the .gz"),
    "run.zip": ("unknown log format '.zip'",),
}


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_a_name_without_a_writable_format_is_one_line(name):
    with pytest.raises(LogFormatError) as exc:
        log_format(Path(name))
    text = str(exc.value)
    assert "\n" not in text
    for words in REFUSED[name]:
        assert words in text, text


def test_the_replay_reads_what_python_can_reads_but_the_printer():
    assert set(READ_SUFFIXES) == set(WRITE_SUFFIXES) - {".txt"}
    with pytest.raises(LogFormatError, match=r"unknown log format '\.txt'"):
        log_format(Path("run.txt"), READ_SUFFIXES)
    assert log_format(Path("run.trc.gz"), READ_SUFFIXES) == LogFormat(".trc", gzip=True)


def test_every_format_has_a_python_can_writer():
    for suffix in WRITE_SUFFIXES:
        if suffix == ".mf4":
            continue
        assert writer_class(LogFormat(suffix)) is can.io.MESSAGE_WRITERS[suffix]
        assert (
            writer_class(LogFormat(suffix, gzip=suffix not in (".blf",)))
            is (can.io.MESSAGE_WRITERS[suffix])
        )


def test_mf4_writes_in_batches():
    if not asammdf_loaded():
        pytest.skip("asammdf is not installed")
    assert writer_class(LogFormat(".mf4")) is BatchedMF4Writer
    assert issubclass(BatchedMF4Writer, can.MF4Writer)


@pytest.mark.parametrize("verb", ["write", "read"])
def test_mf4_without_asammdf_names_the_extra(monkeypatch, verb):
    monkeypatch.setattr(can.io.mf4, "asammdf", None)
    with pytest.raises(LogFormatError) as exc:
        require_support(LogFormat(".mf4"), verb)
    text = str(exc.value)
    assert f"to {verb} MF4" in text and "needs the asammdf package" in text
    assert logformats.MF4_INSTALL in text and "pip install '.[mf4]'" in text
    require_support(LogFormat(".blf"), verb)  # the others need nothing
