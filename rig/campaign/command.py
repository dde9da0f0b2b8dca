"""``python -m rig.campaign SPEC``: a robustness campaign on Dask, from a laptop to a cluster.

SPEC is a shipped spec (``--list``) or a TOML file: a base set-up and the
fields to vary (docs/campaigns.md). Instances without faults run on the
numpy batch path, many a task; those with bus faults, E2E or supervisor
settings on the SIL batch (the whole lock-step rig in C, many a task), or
with ``--lockstep rig`` on the lock-step rig itself, one a task (the same
rows: a cross-check). Results go to ``DIR/results/``
(Parquet, one file per chunk) beside ``DIR/manifest.json``; ``--resume``
runs only the missing chunks; ``--report DIR`` writes the summary, figures
and worst cases; ``--count`` prints the number of instances and runs nothing.
Exit 0: every instance ran and held; 1: some verdict failed; 3: instances
could not run; 2: a bad spec or option.
"""

import argparse
import dataclasses
import signal
import sys
import time
from pathlib import Path
from types import FrameType
from typing import Any

from rig import cli
from rig.campaign.engine import EngineError, open_client
from rig.campaign.execute import Counts, run_pending
from rig.campaign.results import ResultsError, ResultStore
from rig.campaign.spec import LOCKSTEP_BACKENDS, Spec, SpecError, load_spec, shipped_specs
from rig.campaign.summary import write_report
from rig.native.twin import CTwinError
from rig.offline import c_batch, sil_batch
from rig.offline.batch import BACKENDS

PROG = "python -m rig.campaign"
SHOWN_FAILURES = 10


class Interrupted(Exception):
    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def build_parser() -> argparse.ArgumentParser:
    p = cli.Parser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("spec", nargs="?", metavar="SPEC", help="a shipped spec's name or a TOML file")
    p.add_argument("--list", action="store_true", help="print the shipped specs, one a line")
    p.add_argument(
        "--count", action="store_true", help="print the spec's number of instances; run nothing"
    )
    p.add_argument("--out", type=Path, metavar="DIR", help="results directory (campaign-NAME)")
    p.add_argument("--workers", type=cli.int_at_least(1), help="local worker processes (cores)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler (tcp://...)")
    p.add_argument("--chunk", type=cli.int_at_least(1), metavar="N", help="batch instances a task")
    p.add_argument("--resume", action="store_true", help="finish the chunks DIR lacks")
    p.add_argument("--force", action="store_true", help="replace the results DIR holds")
    p.add_argument("--report", type=Path, metavar="DIR", help="write summary, figures, worst cases")
    p.add_argument("--worst", type=cli.int_at_least(1), default=5, metavar="N", help="(5)")
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        help="the batch path's: numpy, or c (the C twin and a C plant, built on first use; "
        "the same results); default the spec's [run] backend, else numpy",
    )
    p.add_argument(
        "--lockstep",
        choices=LOCKSTEP_BACKENDS,
        help="the lock-step parts': sil (the SIL batch: the whole rig in C, built on first "
        "use) or rig (rig.run --mode lockstep's own code, one instance a task: the same "
        "rows, to cross-check); default the spec's [run] lockstep, else sil",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    return p


def _load(args: argparse.Namespace) -> Spec:
    try:
        return load_spec(args.spec)
    except SpecError as e:
        raise cli.CliError(str(e)) from None


# The options only a run uses: with --count they would do nothing, so they are refused.
_RUN_OPTIONS = (
    "out", "workers", "scheduler", "chunk", "resume", "force", "report", "backend", "lockstep",
)  # fmt: skip


def _count(args: argparse.Namespace) -> int:
    """``--count``: the spec's instances, as a run would make them; no cluster, no files."""
    given = [name for name in _RUN_OPTIONS if getattr(args, name) not in (None, False)]
    if given:
        flag = "--" + given[0]
        raise cli.CliError(f"--count runs nothing, so {flag} does nothing; drop {flag}")
    print(_load(args).instances)
    return cli.EXIT_OK


def _store(args: argparse.Namespace) -> ResultStore:
    spec = _load(args)
    if args.backend is not None:  # the results are the same: the spec's digest stays
        spec = dataclasses.replace(spec, backend=args.backend)
    if args.lockstep is not None:  # the same rows: the digest stays (the plan does not)
        spec = dataclasses.replace(spec, lockstep=args.lockstep)
    if spec.backend == "c" and any(p.path == "batch" for p in spec.parts):
        _check_c_backend()
    if spec.lockstep == "sil" and any(p.path == "lockstep" for p in spec.parts):
        _check_sil()
    out = args.out or Path(f"campaign-{spec.name}")
    store = ResultStore(out, spec, args.chunk or spec.chunk)
    if args.scheduler is not None and args.workers is not None:
        raise cli.CliError("--workers sizes a local cluster; drop it with --scheduler")
    if args.report is not None and args.report.exists() and not args.report.is_dir():
        raise cli.CliError(f"--report {args.report}: not a directory; give a directory")
    try:
        store.check(args.resume, args.force)
    except ResultsError as e:
        raise cli.CliError(str(e)) from None
    return store


def _check_c_backend() -> None:
    """The C backend where it cannot be built: one line, exit 2; built here once, not by
    every local worker at the same time (a remote worker builds its own)."""
    why = c_batch.unavailable()
    if why is not None:
        raise cli.CliError(
            f"--backend c: {why}; install gcc and make (or set CC), or use the numpy backend"
        )
    try:
        c_batch.library()
    except CTwinError as e:
        raise cli.RunFailed(f"--backend c: {e}; or run the numpy backend") from None


def _check_sil() -> None:
    """The SIL batch where it cannot be built: one line naming the rig, exit 2; built
    here once, as the C backend is."""
    why = c_batch.unavailable()
    if why is not None:
        raise cli.CliError(
            f"the lock-step parts run on the SIL batch: {why}; install gcc and make (or set "
            "CC), or run them on the rig: --lockstep rig"
        )
    try:
        sil_batch.library()
    except CTwinError as e:
        raise cli.RunFailed(
            f"the SIL batch: {e}; or run the lock-step parts with --lockstep rig"
        ) from None


def _progress(total: int, done: int, quiet: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, initial=done, unit="inst", disable=quiet, smoothing=0.1)


def _on_signal(signum: int, _frame: FrameType | None) -> None:
    raise Interrupted(signum)


def _run(args: argparse.Namespace, store: ResultStore) -> Counts:
    spec = store.spec
    pending = list(range(len(store.plan))) if args.force else store.pending()
    if not pending:  # complete already (a --resume to add a --report): no cluster needed
        return Counts()
    left = sum(b - a for a, b in (store.plan[k] for k in pending))
    with open_client(args.workers, args.scheduler) as client:
        nw = len(client.scheduler_info()["workers"])
        if not args.quiet:
            print(
                f"{spec.name}: {spec.instances} instances, {len(store.plan)} tasks "
                f"({left} instances to run) on {nw} workers; dashboard {client.dashboard_link}",
                flush=True,
            )
        store.begin(args.force)
        info = {"status": "running", "scheduler": args.scheduler or "local", "workers": nw}
        store.write_manifest(info)
        with _progress(spec.instances, spec.instances - left, args.quiet) as bar:
            counts = run_pending(client, store, pending, bar)
    tasks = counts.task_s
    store.write_manifest({
        **info, "status": "complete", "wall_s": counts.wall_s, "tasks_run": counts.chunks,
        "instances_run": counts.instances, "task_s_total": sum(tasks),
        "task_s_mean": sum(tasks) / len(tasks) if tasks else 0.0,
        "tasks_per_worker": dict(counts.workers),
    })  # fmt: skip
    return counts


def _verdicts(store: ResultStore, quiet: bool) -> tuple[int, int, int]:
    table = store.read()
    rows = table.select(["instance", "verdict", "failed", "error"]).to_pylist()
    bad = [r for r in rows if r["verdict"] != "pass"]
    n_fail = sum(r["verdict"] == "fail" for r in rows)
    n_err = sum(r["verdict"] == "error" for r in rows)
    if not quiet:
        print(f"{len(rows) - len(bad)} of {len(rows)} held, {n_fail} failed, {n_err} could not run")
        for r in bad[:SHOWN_FAILURES]:
            print(f"  instance {r['instance']} {r['verdict']}: {r['failed'] or r['error']}")
        if len(bad) > SHOWN_FAILURES:
            print(f"  ... {len(bad) - SHOWN_FAILURES} more (--report DIR lists them)")
    return len(rows), n_fail, n_err


def _exit_code(spec: Spec, rows: int, n_fail: int, n_err: int) -> int:
    if n_err or rows < spec.instances:
        return cli.EXIT_RUN_FAILED
    return cli.EXIT_FAILED_EXPECTATION if n_fail else cli.EXIT_OK


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.list:
        print("\n".join(shipped_specs()))
        return cli.EXIT_OK
    if args.spec is None:
        raise cli.CliError("give a SPEC (a shipped name, see --list, or a TOML file)")
    if args.count:
        return _count(args)
    store = _store(args)
    old = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.perf_counter()
    try:
        _run(args, store)
    except EngineError as e:
        raise cli.CliError(str(e)) from None
    except Interrupted as e:
        print(f"{PROG}: interrupted; {store.out} keeps the chunks written: --resume finishes it",
              file=sys.stderr)  # fmt: skip
        return 128 + e.signum
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    rows, n_fail, n_err = _verdicts(store, args.quiet)
    if args.report is not None:
        write_report(store.read(), store.spec, args.report, args.worst)
        if not args.quiet:
            print(f"report in {args.report} ({time.perf_counter() - t0:.1f} s in all)")
    return _exit_code(store.spec, rows, n_fail, n_err)


def console_main() -> int:
    """The console script (``[project.scripts]``): `main` with its errors as one line."""
    return cli.run_main(PROG, main, None)


if __name__ == "__main__":
    sys.exit(console_main())
