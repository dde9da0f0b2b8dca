"""Benchmark of the ``--log`` formats: print numbers, never pass or fail.

``python -m tools.bench_logs`` records the frames of a lock-step run (``rig.run --mode
lockstep``, 3,010 frames a second of run), then feeds them to the rig's log writer
(`rig.hil.outputs.LogSink`, flushed every 300 frames, as a run flushes every 100
ticks) once per format, and prints per format:

* the writer's time per frame (µs, flushes included) and its longest single call;
* the time `stop` takes (BLF: the header; gzip: the trailer; MF4: asammdf writes the file);
* the file's size per frame (B);
* how much the process's resident memory grew while the frames were written (MB).

``--seconds`` sets how much run is fed (default 60 s: 180,600 frames); the ``.mf4`` rows
(the rig's batched writer, and python-can's own for comparison) are printed only with
asammdf installed.
"""

import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import can  # noqa: E402

from rig.cli import EXIT_OK, Parser, run_main, run_seconds  # noqa: E402
from rig.hil.can_internals import asammdf_loaded  # noqa: E402

PROG = "python -m tools.bench_logs"

FORMATS = (".log", ".log.gz", ".asc", ".asc.gz", ".csv", ".csv.gz", ".trc", ".trc.gz", ".blf")
FLUSH_EVERY = 300  # frames: 100 ticks of the rig's 3 frames


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * 4096 / 2**20


def run_frames(seconds: float, folder: Path) -> list[can.Message]:
    """The frames of a lock-step run of ``seconds``, as its log holds them."""
    from rig.run import main as rig_main

    log = folder / "source.blf"
    rig_main(["--mode", "lockstep", "--duration", str(seconds), "--log", str(log), "--quiet"])
    return list(can.LogReader(str(log)))


def bench(
    suffix: str, msgs: list[can.Message], folder: Path, python_cans_mf4: bool = False
) -> dict[str, float]:
    """Write ``msgs`` to a log of ``suffix`` through `LogSink`; its figures.
    ``python_cans_mf4``: with python-can's own MF4 writer, not the rig's batched one."""
    from rig.hil import outputs

    f = outputs._File("--log", folder / f"bench{'-pc' if python_cans_mf4 else ''}{suffix}")
    f.open()
    f.begin()
    if python_cans_mf4:
        original, outputs.writer_class = outputs.writer_class, lambda fmt: can.MF4Writer
    try:
        sink = outputs.LogSink(f)
    finally:
        if python_cans_mf4:
            outputs.writer_class = original
    rss0, worst = _rss_mb(), 0.0
    t0 = time.perf_counter()
    for i, msg in enumerate(msgs, start=1):
        a = time.perf_counter()
        sink.on_message_received(msg)
        if i % FLUSH_EVERY == 0:
            sink.flush()
        worst = max(worst, time.perf_counter() - a)
    t1 = time.perf_counter()
    sink.stop()
    t2 = time.perf_counter()
    return {
        "us_per_frame": 1e6 * (t1 - t0) / len(msgs),
        "worst_us": 1e6 * worst,
        "stop_ms": 1e3 * (t2 - t1),
        "bytes_per_frame": f.path.stat().st_size / len(msgs),
        "rss_growth_mb": _rss_mb() - rss0,
    }


def main(argv: list[str] | None = None) -> int:
    p = Parser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=run_seconds, default=60.0, help="run time fed (60)")
    args = p.parse_args(argv)
    formats = FORMATS + ((".mf4",) if asammdf_loaded() else ())
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        msgs = run_frames(args.seconds, folder)
        print(f"{len(msgs)} frames ({args.seconds:g} s of lock-step run), flushed every "
              f"{FLUSH_EVERY}")  # fmt: skip
        print(f"{'format':8} {'µs/frame':>9} {'longest µs':>11} {'stop ms':>8} "
              f"{'B/frame':>8} {'RSS +MB':>8}")  # fmt: skip
        rows = [(suffix, suffix, False) for suffix in formats]
        if ".mf4" in formats:
            rows.append((".mf4 (python-can's writer)", ".mf4", True))
        for label, suffix, python_cans in rows:
            print(_table_row(label, bench(suffix, msgs, folder, python_cans)))
    return EXIT_OK


def _table_row(label: str, r: dict[str, float]) -> str:
    return (
        f"{label:8} {r['us_per_frame']:9.1f} {r['worst_us']:11.0f} {r['stop_ms']:8.1f} "
        f"{r['bytes_per_frame']:8.1f} {r['rss_growth_mb']:8.1f}"
    )


if __name__ == "__main__":
    sys.exit(run_main(PROG, main, None))
