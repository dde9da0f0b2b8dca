"""A run's output files, written as the run goes: the trace CSV, the CAN log, the metrics.

Three steps, so that a refused run leaves every path as it found it:

1. `rig.hil.output_paths.check_paths` (at start-up, no side effects): no two outputs
   on one file, no directory, an existing regular file only with ``--force``, a FIFO or
   character device (``/dev/stdout``) is written into, never replaced.
2. `Outputs.open` (once the bus is up): create the new files, open the existing
   ones without truncating; if any fails, remove what this run created.
3. `Outputs.begin`: truncate, write the headers; then every `FLUSH_TICKS` rows the
   trace and the log are flushed and the metrics JSON rewritten (atomically, for a
   regular file) with ``"complete": false``; the last write says ``true``.

A write that fails (ENOSPC, EIO) is an `OutputError` naming the option, the file
and the cause: the run stops, the other outputs are still closed and the metrics
say ``"error"``; the entry points exit `EXIT_WRITE_ERROR`.
"""

__all__ = [
    "EXIT_WRITE_ERROR",
    "FLUSH_TICKS",
    "LogSink",
    "OutputError",
    "Outputs",
    "TraceSink",
    "write_json",
    "write_trace",
]

import contextlib
import gzip
import io
import itertools
import json
import os
import stat
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any, TypeVar, cast

import can
import numpy as np
from can.io.generic import MessageWriter

from firmware_model.formats import U_LSB_NM
from rig.analysis.trace import ControlSpec, RunningMetrics, Trace, csv_header, csv_row
from rig.hil.can_internals import close_container
from rig.hil.logformats import LogFormatError, log_format, writer_class
from rig.hil.mf4log import BatchedMF4Writer
from rig.hil.output_paths import OutputPathError

FLUSH_TICKS = 100  # trace, log and metrics reach the file at least every 100 ticks (100 ms)
FLUSH_FRAMES = 300  # a log without a trace to pace it (the firmware role): 3 frames a tick
EXIT_WRITE_ERROR = 3  # the run could not complete: an output could not be written
_T = TypeVar("_T")
_FAILURES = itertools.count(1)
# Larger than what comes between two flushes (100 ticks: ~43 KB of trace, ~12 KB of log),
# so the file only ever receives whole lines, at a flush: a killed run leaves whole lines.
_BUFFER = 1 << 20
# A metrics snapshot up to this long is written in place by one write(2), which a signal
# cannot cut: the kernel copies a page whole or not at all (``_MetricsFile``).
_PAGE = 4096
# zlib's default, not gzip's 9: files within 5 % of 9's, written up to twice as fast
# (python -m tools.bench_logs); a real-time tick logs 3 frames.
_GZIP_LEVEL = 6


class OutputError(Exception):
    """Writing an output failed during the run (exit 3).

    Attributes
    ----------
    option : str
        The option that named the file (``--trace``).
    path : Path
    """

    def __init__(self, option: str, path: Path, err: OSError) -> None:
        self.option = option
        self.path = path
        super().__init__(f"{option} {path}: write failed: {err.strerror or err}")


# -- 2. open without truncating ----------------------------------------------------------


class _File:
    """One output path, opened (or created) but not yet truncated."""

    def __init__(self, option: str, path: Path) -> None:
        self.option = option
        self.path = path
        self.fd = -1
        self.created = False
        self.regular = True
        self.failure: OutputError | None = None
        self.failed_at = 0

    def open(self) -> None:
        flags = os.O_WRONLY | os.O_CLOEXEC
        try:
            try:
                self.fd = os.open(self.path, flags | os.O_CREAT | os.O_EXCL, 0o666)
                self.created = True
            except FileExistsError:
                self.fd = os.open(self.path, flags)  # a FIFO blocks here for its reader
            self.regular = stat.S_ISREG(os.fstat(self.fd).st_mode)
        except OSError as e:
            raise OutputPathError(
                f"{self.option} {self.path}: cannot be written ({e.strerror or e}); "
                "choose a writable location"
            ) from None

    def discard(self) -> None:
        """Undo `open`: close, and remove the file if this run created it."""
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1
        if self.created:
            with contextlib.suppress(OSError):
                self.path.unlink()

    def begin(self) -> None:
        if self.regular and not self.created:
            os.ftruncate(self.fd, 0)

    def error(self, e: OSError) -> OutputError:
        """The OutputError of this file; the first is kept, in the order files fail."""
        err = OutputError(self.option, self.path, e)
        if self.failure is None:
            self.failure = err
            self.failed_at = next(_FAILURES)
        return err


# -- 3. the writers ----------------------------------------------------------------------


def _log_writer_class(path: Path) -> type[MessageWriter]:
    try:
        return writer_class(log_format(path))
    except LogFormatError as e:
        raise OutputPathError(f"--log {path}: {e}") from None


def _log_streams(file: _File) -> tuple[IO[Any], IO[bytes]]:
    """The stream a log writer writes to, and the buffered file under it.

    Text goes through a `TextIOWrapper`, gzipped text through a `GzipFile` (no time
    stamp, so the same frames give the same bytes) between the two. The file object is
    named after the path: writers that record it (TRC's header) or reopen by name
    (asammdf's save) need a name, not a descriptor.
    """
    fmt = log_format(file.path)
    raw = os.fdopen(file.fd, "wb", buffering=_BUFFER)
    file.fd = -1  # the file object owns it now
    cast(Any, raw).raw.name = os.fspath(file.path)
    if fmt.binary:
        return raw, raw
    inner: IO[bytes] = raw
    if fmt.gzip:
        gz = gzip.GzipFile(os.fspath(file.path), "wb", _GZIP_LEVEL, fileobj=raw, mtime=0)
        inner = cast(IO[bytes], gz)
    return io.TextIOWrapper(cast(Any, inner), encoding="utf-8"), raw


class LogSink(can.Listener):
    """A python-can writer (chosen by the log's suffix) on an opened file, flushed every
    `FLUSH_FRAMES` frames and whenever `flush` is called; a write error is an
    `OutputError`, after which the log takes no more frames.

    ``.asc``, ``.log``, ``.csv`` and ``.trc`` are text: a flush puts every line on the
    file. Gzipped (``.asc.gz``), a flush is a zlib sync flush: the file ends on a
    whole deflate block holding every line so far, but its gzip trailer is only
    written by `stop` (``zcat`` reads a killed run's file and then says "unexpected
    end of file"). ``.blf`` keeps frames in a compressed container; a flush closes the
    container (`rig.hil.can_internals.close_container`) and writes it, so the file holds
    every flushed frame, though its header's counts are only written by `stop`
    (python-can's reader does not need them). ``.mf4``: asammdf keeps the frames in
    a temporary file of its own and writes the log only at `stop`, so until then
    the file is empty (a SIGKILL leaves it empty, and asammdf's file in ``$TMPDIR``).
    """

    def __init__(self, file: _File) -> None:
        self.file = file
        self.failed = False
        self.stopped = False
        self._frames = 0
        cls = _log_writer_class(file.path)
        self.io, self._raw = _log_streams(file)
        # Every file writer takes an open file as well as a path (python-can's docs).
        self.writer = cast(Callable[[IO[Any]], MessageWriter], cls)(self.io)

    def on_message_received(self, msg: can.Message) -> None:
        if self.failed:
            return
        try:
            self.writer.on_message_received(msg)
            self._frames += 1
            if self._frames % FLUSH_FRAMES == 0:
                self._flush()
        except OSError as e:
            self.failed = True
            raise self.file.error(e) from None

    def _flush(self) -> None:
        if isinstance(self.writer, BatchedMF4Writer):
            self.writer.flush_batch()
        else:
            close_container(self.writer)  # BLF: close the open container
        self.io.flush()

    def flush(self) -> None:
        if self.failed:
            return
        try:
            self._flush()
        except OSError as e:
            self.failed = True
            raise self.file.error(e) from None

    def _close(self) -> None:
        # A GzipFile leaves the file it was given open: close both.
        for stream in (self.io, self._raw):
            with contextlib.suppress(OSError, ValueError):
                stream.close()

    def stop(self) -> None:
        """Finish the file (BLF: its header; gzip: its trailer; MF4: all of it); after a
        failure, only close it. Once."""
        if self.stopped:
            return
        self.stopped = True
        if self.failed:
            self._close()
            return
        try:
            self.writer.stop()
            self._raw.close()  # flushes what the writer left in the buffer (gzip's trailer)
        except OSError as e:
            self.failed = True
            self._close()
            raise self.file.error(e) from None


class TraceSink:
    """The trace CSV, a row at a time, in the bytes of `rig.analysis.trace.write_trace_csv`."""

    def __init__(self, file: _File, dt: float, raw: bool = True) -> None:
        self.file = file
        self.dt = dt
        self.raw = raw
        self.ticks = 0
        self.failed = False
        self.io = os.fdopen(file.fd, "w", encoding="ascii", newline="", buffering=_BUFFER)
        file.fd = -1

    def _do(self, fn: Callable[[], object]) -> None:
        if self.failed:
            return
        try:
            fn()
        except OSError as e:
            self.failed = True
            raise self.file.error(e) from None

    def header(self) -> None:
        self._do(lambda: self.io.write(csv_header(self.raw)))

    def write(self, x: Sequence[float], u: Sequence[float], raw: Sequence[int] | None) -> None:
        if self.failed:
            return
        n = self.ticks
        self.ticks += 1
        self._do(lambda: self.io.write(csv_row(n, self.dt, x, u, raw)))
        if self.ticks % FLUSH_TICKS == 0:
            self.flush()

    def flush(self) -> None:
        self._do(self.io.flush)

    def close(self) -> None:
        if self.failed:
            with contextlib.suppress(OSError, ValueError):
                self.io.close()
            return
        self._do(self.io.close)


def write_trace(trace: Trace, path: Path, option: str = "--trace") -> None:
    """A whole trace (rig.simulate) through `TraceSink`: the rig's bytes, its errors."""
    f = _File(option, path)
    f.open()
    try:
        f.begin()
    except OSError as e:
        f.discard()
        raise f.error(e) from None
    sink = TraceSink(f, trace.dt, raw=trace.raw is not None)
    try:
        sink.header()
        for n in range(trace.ticks):
            raw = trace.raw[n].tolist() if trace.raw is not None else None
            sink.write(trace.x[n].tolist(), trace.u[n].tolist(), raw)
    finally:
        sink.close()


def _dumps(obj: object) -> str:
    return json.dumps(obj, indent=2, sort_keys=True) + "\n"


def _compact(obj: object) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":")) + "\n"


def _replace_atomically(path: Path, text: str | bytes) -> None:
    """Write beside ``path`` and rename over it: a reader never sees half a file."""
    target = Path(os.path.realpath(path))  # a symlink's target, not the link, is replaced
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(text.encode() if isinstance(text, str) else text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_json(path: Path, obj: object, option: str = "--metrics") -> None:
    """Write JSON: a regular file (or a new one) atomically, anything else (a FIFO,
    /dev/stdout) by writing into it. A failure is an `OutputError`."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    except OSError as e:
        raise OutputError(option, path, e) from None
    try:
        if st is None or stat.S_ISREG(st.st_mode):
            _replace_atomically(path, _dumps(obj))
        else:
            with open(path, "w", encoding="utf-8") as f:
                f.write(_dumps(obj))
    except OSError as e:
        raise OutputError(option, path, e) from None


class _MetricsFile:
    """The metrics JSON: rewritten while the run goes (a regular file), or written into
    once at the end (a FIFO or device: one document, not many).

    The first and the final documents replace a regular file by rename (the final one
    indented, for people; the others compact). The snapshots in between are written
    over it in place, in the caller's thread: a rename over a file makes ext4 start
    writing the new data back there and then (~100 us of the kernel's, then the disk's
    interrupts), which was the real-time rows' p99 lateness whether the rename ran in
    the loop or in a thread of its own. A snapshot is compact JSON padded with spaces
    to the file's length, written by one ``pwrite`` at offset 0 (~1 us) when that fits
    `_PAGE`: the kernel copies a one-page write whole or not at all (it checks for a
    fatal signal before each page), so a SIGKILL leaves the last snapshot or the one
    before. A larger snapshot is written by rename (and the next that fits goes in
    place again).
    A reader that reads during the write can catch half of one: read again.
    """

    def __init__(self, file: _File) -> None:
        self.file = file
        self.failed = False
        self._fd = -1  # the file that the rename made, for the snapshots in place
        self._size = 0  # its length, bytes: every snapshot is padded to it

    def write(self, obj: dict[str, Any], final: bool, in_place: bool = False) -> None:
        """Write ``obj``: the first or final document (``final``), or a snapshot while
        the run goes (``in_place``: see the class)."""
        if self.failed or not (final or self.file.regular):
            return
        try:
            if not self.file.regular:
                os.write(self.file.fd, _dumps(obj).encode())
            elif final or not in_place or not self._write_in_place(obj):
                # compact but for the last: the next snapshot is padded to this length
                data = (_dumps(obj) if final else _compact(obj)).encode()
                _replace_atomically(self.file.path, data)
                self._reopen(len(data))
        except OSError as e:
            self.failed = True
            raise self.file.error(e) from None

    def _write_in_place(self, obj: dict[str, Any]) -> bool:
        data = _compact(obj).encode()
        if self._fd < 0 or max(len(data), self._size) > _PAGE:
            return False
        data = data.ljust(self._size)  # JSON may end in whitespace: an older tail is blanked
        if os.pwrite(self._fd, data, 0) != len(data):
            return False  # short (a full disk): the rename says why
        self._size = len(data)
        return True

    def _reopen(self, size: int) -> None:
        self.close()
        self._fd = os.open(self.file.path, os.O_WRONLY | os.O_CLOEXEC)
        self._size = size

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
        if self.file.fd >= 0:
            os.close(self.file.fd)
            self.file.fd = -1


class Outputs:
    """The plant's or the firmware's outputs for one run, and the trace's running metrics.

    `row` is a `rig.hil.recorder.RowSink`: each trace row goes to the CSV and the running
    metrics; every `FLUSH_TICKS` rows the trace and the log are flushed and the
    metrics rewritten from ``snapshot``. A failing output raises `OutputError` once
    (the run stops) and is written no more; `errors` keeps what failed.

    Parameters
    ----------
    log, trace, metrics : Path or None
        The files (``--log``, ``--trace``, ``--metrics``).
    planned_ticks : int
        The rows a complete run has (the running means are numpy's exactly then).
    dt : float
        Tick, s.
    control : ControlSpec or None
        The controller the running controller metrics assume (default: the paper's).
    """

    def __init__(
        self,
        log: Path | None,
        trace: Path | None,
        metrics: Path | None,
        planned_ticks: int = 0,
        dt: float = 1e-3,
        control: ControlSpec | None = None,
    ) -> None:
        self._files = {
            opt: _File(opt, p)
            for opt, p in (("--log", log), ("--trace", trace), ("--metrics", metrics))
            if p is not None
        }
        self.dt = dt
        self.stats = RunningMetrics(planned_ticks, control, dt)
        self.log: LogSink | None = None
        self.trace: TraceSink | None = None
        self.metrics: _MetricsFile | None = None
        self.snapshot: Callable[[], dict[str, Any]] | None = None

    def open(self) -> None:
        """Create or open every file, truncating and writing nothing; on a failure
        remove what this call created and raise `OutputPathError`."""
        if "--log" in self._files:
            _log_writer_class(self._files["--log"].path)
        try:
            for f in self._files.values():
                f.open()
        except BaseException:
            for f in self._files.values():
                f.discard()
            raise
        m = self._files.get("--metrics")
        if m is not None and m.regular:
            os.close(m.fd)  # rewritten by rename; the descriptor was only the check
            m.fd = -1

    def begin(self, first: dict[str, Any]) -> None:
        """Truncate what existed, start the writers (the log's and trace's headers) and
        write a first metrics file."""
        if "--metrics" in self._files:  # first: a failure below still gets its metrics
            self.metrics = _MetricsFile(self._files["--metrics"])
        for opt in ("--log", "--trace"):
            f = self._files.get(opt)
            if f is not None:
                self._guard(f, f.begin)
        if "--log" in self._files:
            f = self._files["--log"]
            self.log = self._guard(f, lambda: LogSink(f))
        if "--trace" in self._files:
            self.trace = TraceSink(self._files["--trace"], self.dt)
        self.write_metrics({**first, "complete": False}, final=False)
        if self.trace is not None:
            self._guard(self.trace.file, self.trace.header)
            self._guard(self.trace.file, self.trace.flush)  # a header from the start

    def _guard(self, f: _File, fn: Callable[[], _T]) -> _T:
        try:
            return fn()
        except OSError as e:
            raise f.error(e) from None

    @property
    def errors(self) -> list[OutputError]:
        """The outputs that failed, first failure first."""
        failed = sorted((f for f in self._files.values() if f.failure), key=lambda f: f.failed_at)
        return [f.failure for f in failed if f.failure is not None]

    def row(self, x: Sequence[float], raw: Sequence[int]) -> None:
        u = (raw[6] * U_LSB_NM, raw[7] * U_LSB_NM)  # as Trace.u: raw * LSB, in float64
        self.stats.add(x, u)
        trace = self.trace
        if trace is not None:
            self._guard(trace.file, lambda: trace.write(x, u, raw))
        if self.stats.ticks % FLUSH_TICKS == 0:
            self.flush()

    def rows(
        self,
        xs: list[tuple[float, ...]],
        raws: list[tuple[int, ...]],
        x: np.ndarray,
        u: np.ndarray,
    ) -> None:
        """`row` of each row of a block (`rig.hil.recorder.RowSink`), the running metrics
        with numpy; split at each multiple of FLUSH_TICKS rows, so that the files are
        flushed where `row` flushes them."""
        a = 0
        while a < len(xs):
            b = min(len(xs), a + FLUSH_TICKS - self.stats.ticks % FLUSH_TICKS)
            self.stats.add_rows(x[a:b], u[a:b])
            trace = self.trace
            if trace is not None:
                for xr, rr in zip(xs[a:b], raws[a:b], strict=True):
                    ur = (rr[6] * U_LSB_NM, rr[7] * U_LSB_NM)
                    self._guard(trace.file, lambda: trace.write(xr, ur, rr))  # noqa: B023
            if self.stats.ticks % FLUSH_TICKS == 0:
                self.flush()
            a = b

    def flush(self) -> None:
        """Put what the run has so far on every file (the trace flushes itself, every
        FLUSH_TICKS rows; the metrics come from ``snapshot``)."""
        if self.log is not None:
            self._guard(self.log.file, self.log.flush)
        if self.snapshot is not None and self.metrics is not None and self.metrics.file.regular:
            self.write_metrics({**self.snapshot(), "complete": False}, final=False, in_place=True)

    def write_metrics(self, m: dict[str, Any], final: bool, in_place: bool = False) -> None:
        metrics = self.metrics
        if metrics is not None:
            self._guard(metrics.file, lambda: metrics.write(m, final, in_place))

    def close_log(self) -> None:
        """Finish the log (call after the last frame); a failure goes to `errors`."""
        if self.log is not None:
            with contextlib.suppress(OutputError):
                self._guard(self.log.file, self.log.stop)

    def close_streams(self) -> None:
        """Finish the trace and the log; failures go to `errors`, nothing raises."""
        self.close_log()
        if self.trace is not None:
            with contextlib.suppress(OutputError):
                self._guard(self.trace.file, self.trace.close)

    def finish(self, m: dict[str, Any]) -> OutputError | None:
        """Close the streams, write the final metrics (``complete``, and ``error`` if an
        output failed); return the first failure, if any."""
        self.close_streams()
        if self.errors:
            m.setdefault("error", str(self.errors[0]))
        m["complete"] = True
        with contextlib.suppress(OutputError):
            self.write_metrics(m, final=True)
        if self.metrics is not None:
            self.metrics.close()
        return self.errors[0] if self.errors else None
