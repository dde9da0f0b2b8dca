"""``python -m rig.simulate``: the offline closed loop, no bus.

``--controller f64`` is the paper's set-up (float law on exact states);
``--controller q15`` is the firmware step on sensors quantised exactly as the
CAN rig quantises them, so a lock-step CAN run reproduces its trace bit for
bit. ``--batch N`` runs N Monte Carlo instances vectorised (``--backend c``:
the C twin against a C plant, the same results bit for bit, about 3x faster;
needs a C compiler); ``--ranges`` prints the range instrumentation of the Q15
step.
"""

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from rig.analysis.c_twin import CTwinError
from rig.analysis.ranges import format_ranges, law_ranges
from rig.analysis.trace import ControlSpec, Trace, metrics
from rig.cli import (
    CliError,
    Parser,
    RunFailed,
    add_param_args,
    int_at_least,
    run_main,
    run_seconds,
    smc_params_from_args,
    write_json,
)
from rig.hil.outputs import (
    OutputPathError,
    check_paths,
    write_trace,
)
from rig.offline import c_batch
from rig.offline.batch import BACKENDS, BatchResult, sample_instances
from rig.offline.closed_loop import run_f64, run_q15
from rig.sweep.engine import EngineError, open_client, run_batch

PROG = "python -m rig.simulate"
# Per-instance results of a batch that the summary gives as distributions.
BATCH_KEYS = (
    "theta1_mean", "theta2_mean", "u1_mean", "u2_mean", "phi1_mean", "phi2_mean",
    "phi_abs_max", "output_saturations",
)  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--controller", choices=("q15", "f64"), default="q15")
    p.add_argument("--duration", type=run_seconds, default=15.0, help="seconds (15)")
    p.add_argument("--trace", type=Path, help="write a per-tick CSV trace")
    p.add_argument("--metrics", type=Path, help="write metrics JSON")
    p.add_argument(
        "--batch", type=int_at_least(1), metavar="N", help="run N instances (q15), N >= 1"
    )
    p.add_argument(
        "--spread", type=float, default=2.0, metavar="PCT", help="plant parameter spread, +-%% (2)"
    )
    p.add_argument("--seed", type=int_at_least(0), default=1, help="batch random seed >= 0 (1)")
    p.add_argument(
        "--workers", type=int_at_least(1), help="batch: local Dask worker processes (the cores)"
    )
    p.add_argument(
        "--scheduler", metavar="ADDRESS", help="batch: a running Dask scheduler (tcp://host:8786)"
    )
    p.add_argument(
        "--chunk", type=int_at_least(1), metavar="N", help="batch: instances per task (N/workers)"
    )
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default="numpy",
        help="batch: numpy, or c (the C twin and a C plant, built on first use) (numpy)",
    )
    p.add_argument("--ranges", action="store_true", help="print Q15 intermediate ranges")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    add_param_args(p)
    return p


def _run_on_engine(
    args: argparse.Namespace,
    smcs: list[Any],
    plants: list[Any],
    x0s: list[tuple[float, ...]],
) -> BatchResult:
    """The batch on Dask: a LocalCluster (--workers) or a running cluster (--scheduler)."""
    if args.scheduler is not None and args.workers is not None:
        raise CliError("--workers sizes a local cluster; drop it with --scheduler")
    try:
        if args.backend == "c":
            _check_c_backend()
        with open_client(args.workers, args.scheduler) as client:
            return run_batch(
                client, args.duration, smcs, plants, x0s, args.chunk, backend=args.backend
            )
    except EngineError as e:
        raise CliError(str(e)) from None
    except CTwinError as e:  # a compiler is there, but the build or the load failed
        raise RunFailed(f"--backend c: {e}; or run the numpy backend (drop --backend c)") from None


def _check_c_backend() -> None:
    """Refuse --backend c in one line where the library cannot be built (exit 2)."""
    why = c_batch.unavailable()
    if why is not None:
        raise CliError(
            f"--backend c: {why}; install gcc and make (or set CC), or drop --backend c "
            "for the numpy backend"
        )
    c_batch.library()  # built here once, not by every worker at the same time


def _batch(args: argparse.Namespace) -> int:
    if args.controller != "q15":
        raise CliError("--batch runs the q15 controller; drop --controller f64")
    if args.trace is not None:
        raise CliError("--trace writes one run; drop it with --batch")
    if not 0 <= args.spread < 100:
        raise CliError(f"--spread {args.spread}: must be in [0, 100)")
    smc = smc_params_from_args(args)
    smcs, plants, x0s = sample_instances(args.batch, args.spread, args.seed)
    smcs = [smc] * len(smcs)
    r = _run_on_engine(args, smcs, plants, x0s)
    summary: dict[str, Any] = {
        "instances": args.batch,
        "spread_pct": args.spread,
        "seed": args.seed,
        "duration_s": args.duration,
    }
    for key in BATCH_KEYS:
        v = np.asarray(getattr(r, key), dtype=float)
        summary[key] = {
            "mean": float(v.mean()),
            "std": float(v.std()),
            "min": float(v.min()),
            "max": float(v.max()),
        }
    thd_final = np.abs(r.x_final[:, [1, 5]]).max(axis=1)
    summary["theta_dot_final_abs_max"] = float(thd_final.max())
    if args.metrics:
        write_json(args.metrics, summary)
    if not args.quiet:
        print(
            f"{args.batch} instances, +-{args.spread:g} % plant spread, seed {args.seed}, "
            f"{args.duration:g} s"
        )
        print(f"{'metric':<20} {'mean':>12} {'std':>12} {'min':>12} {'max':>12}")
        for key, v in summary.items():
            if isinstance(v, dict):
                print(
                    f"{key:<20} {v['mean']:>12.4e} {v['std']:>12.4e} {v['min']:>12.4e} "
                    f"{v['max']:>12.4e}"
                )
        print(f"largest |theta_dot| at the end: {summary['theta_dot_final_abs_max']:.3e} rad/s")
    return 0


def _check_outputs(args: argparse.Namespace) -> None:
    try:
        check_paths([("--trace", args.trace), ("--metrics", args.metrics)], args.force)
    except OutputPathError as e:
        raise CliError(str(e)) from None


def _write(args: argparse.Namespace, trace: Trace, m: dict[str, Any]) -> None:
    if args.trace:
        try:
            write_trace(trace, args.trace)  # the rig's trace writer: the same bytes
        except OutputPathError as e:
            raise CliError(str(e)) from None
    if args.metrics:
        write_json(args.metrics, m)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    _check_outputs(args)
    if args.ranges and args.controller != "q15":
        raise CliError("--ranges instruments the q15 step; drop --controller f64")
    if args.batch is not None:
        return _batch(args)
    smc = smc_params_from_args(args)
    run = run_q15 if args.controller == "q15" else run_f64
    trace = run(args.duration, smc)
    m = metrics(trace, ControlSpec(zeta=smc.zeta, u_max=smc.u_max))
    _write(args, trace, m)
    if args.ranges and trace.raw is not None:
        print(format_ranges(law_ranges(trace, smc)))
    if not args.quiet:
        for k, v in m.items():
            print(f"{k:<22} {v:.6e}" if isinstance(v, float) else f"{k:<22} {v}")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(PROG, main, None))
