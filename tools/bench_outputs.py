"""Benchmark of the streamed outputs: print numbers, never pass or fail.

``python -m tools.bench_outputs`` runs ``rig.run --mode lockstep`` with a trace, a
log and metrics in child processes and prints:

* the peak RSS (``ru_maxrss`` of the child) of a 15 s and of a 10 min run: the
  outputs are streamed, so the two should be within a few per cent;
* the flush interval: how many ticks apart the trace file grew, read from the file
  while the run goes (run time = ticks in lock-step; the target is <= 100);
* the wall time of each run.

``--quick`` makes the long run 2 min.
"""

import argparse
import itertools
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def flush_intervals(seconds: float, out: Path) -> dict[str, float]:
    """Run in this process and record the run's tick at every flush of each output.

    Returns the largest gap between two flushes of the trace, the log and the metrics,
    in ticks (run time) and in wall ms.
    """
    from rig.analysis.trace import RunningMetrics
    from rig.hil import outputs
    from rig.run import main as rig_main

    seen: dict[str, list[tuple[int, float]]] = {"trace": [], "log": [], "metrics": []}
    state = {"tick": 0}

    def spy(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def wrapped(self: Any, *args: Any, **kw: Any) -> Any:
            seen[name].append((state["tick"], time.perf_counter()))
            return fn(self, *args, **kw)

        return wrapped

    # The run's tick at a flush: the rows the running metrics have taken by then (lock-step
    # hands the outputs blocks of rows, real time one row at a time).
    orig_add, orig_add_rows = RunningMetrics.add, RunningMetrics.add_rows

    def add(self: Any, *args: Any) -> None:
        orig_add(self, *args)
        state["tick"] = self.ticks

    def add_rows(self: Any, *args: Any) -> None:
        orig_add_rows(self, *args)
        state["tick"] = self.ticks

    patches = {
        (outputs.TraceSink, "flush"): spy("trace", outputs.TraceSink.flush),
        (outputs.LogSink, "flush"): spy("log", outputs.LogSink.flush),
        (outputs._MetricsFile, "_write_in_place"): spy(
            "metrics", outputs._MetricsFile._write_in_place
        ),
        (RunningMetrics, "add"): add,
        (RunningMetrics, "add_rows"): add_rows,
    }
    saved = {k: getattr(*k) for k in patches}
    for (cls, name), fn in patches.items():
        setattr(cls, name, fn)
    try:
        rig_main(["--mode", "lockstep", "--quiet", "--force", "--duration", str(seconds),
                  "--trace", str(out / "f.csv"), "--log", str(out / "f.log"),
                  "--metrics", str(out / "f.json")])  # fmt: skip
    finally:
        for (cls, name), fn in saved.items():
            setattr(cls, name, fn)
    res: dict[str, float] = {}
    for name, marks in seen.items():
        ticks = [t for t, _ in marks]
        walls = [w for _, w in marks]
        res[f"{name}_flushes"] = len(marks)
        res[f"{name}_gap_ticks_max"] = max(b - a for a, b in itertools.pairwise(ticks))
        res[f"{name}_gap_wall_ms_max"] = 1e3 * max(b - a for a, b in itertools.pairwise(walls))
    return res


def peak_rss_kib(seconds: float, out: Path) -> int:
    """ru_maxrss (KiB) of one lock-step run with all outputs, as a lone child."""
    code = (
        "import resource, subprocess, sys;"
        f"subprocess.run(sys.argv[1:], check=True, cwd={str(REPO)!r});"
        "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)"
    )
    cmd = [sys.executable, "-m", "rig.run", "--mode", "lockstep", "--quiet", "--force",
           "--duration", str(seconds), "--trace", str(out / "r.csv"),
           "--log", str(out / "r.log"), "--metrics", str(out / "r.json")]  # fmt: skip
    r = subprocess.run([sys.executable, "-c", code, *cmd], capture_output=True, text=True,
                       check=True)  # fmt: skip
    return int(r.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.bench_outputs", description=__doc__)
    p.add_argument("--quick", action="store_true", help="the long run is 2 min, not 10")
    a = p.parse_args(argv)
    long_s = 120.0 if a.quick else 600.0
    with tempfile.TemporaryDirectory(prefix="tlfm-bench-outputs-") as d:
        out = Path(d)
        short = peak_rss_kib(15.0, out)
        long = peak_rss_kib(long_s, out)
        fl = flush_intervals(15.0, out)
    print(f"{'row':<52} {'value':>10}  unit")
    print(f"{'peak RSS, lock-step 15 s, trace + log + metrics':<52} {short / 1024:>10.1f}  MiB")
    label = f"peak RSS, lock-step {long_s / 60:g} min, trace + log + metrics"
    print(f"{label:<52} {long / 1024:>10.1f}  MiB")
    print(f"{'  long vs short':<52} {100.0 * (long - short) / short:>+10.1f}  %")
    for name in ("trace", "log", "metrics"):
        print(
            f"{f'{name}: largest gap between flushes (15 s run)':<52} "
            f"{fl[f'{name}_gap_ticks_max']:>10.0f}  ticks ({fl[f'{name}_gap_wall_ms_max']:.1f} ms "
            f"wall, {fl[f'{name}_flushes']:.0f} flushes)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
