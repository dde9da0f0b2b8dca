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

from rig.analysis.verdict import SIMULATE_METRICS, ExpectationError, parse_expectation
from rig.api import RunResult, SetupError, runner
from rig.campaign.engine import EngineError, open_client, run_batch
from rig.cli import (
    EXIT_FAILED_EXPECTATION,
    CliError,
    Parser,
    RunFailed,
    add_calibrate_arg,
    add_param_args,
    add_scenario_arg,
    add_setting,
    config_of,
    given_settings,
    int_at_least,
    run_main,
    write_json,
)
from rig.hil import toml_writer
from rig.hil.config import RunConfig
from rig.hil.metrics import print_verdict
from rig.hil.output_paths import OutputPathError, check_paths
from rig.hil.settings import ConfigError
from rig.native.twin import CTwinError
from rig.offline import c_batch
from rig.offline.batch import BACKENDS, BatchResult, sample_instances
from rig.offline.ranges import format_ranges, law_ranges

PROG = "python -m rig.simulate"
# Per-instance results of a batch that the summary gives as distributions.
BATCH_KEYS = (
    "theta1_mean", "theta2_mean", "u1_mean", "u2_mean", "phi1_mean", "phi2_mean",
    "phi_abs_max", "output_saturations",
)  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog=PROG, description=__doc__.splitlines()[0])
    add_scenario_arg(p)
    p.add_argument(
        "--print-config", action="store_true", help="print the effective scenario and exit"
    )
    p.add_argument("--controller", choices=("q15", "f64"), default="q15")
    add_setting(p, "run.duration")
    add_setting(p, "outputs.trace")
    add_setting(p, "outputs.metrics")
    p.add_argument(
        "--batch", type=int_at_least(1), metavar="N", help="run N instances (q15), N >= 1"
    )
    p.add_argument(
        "--spread", type=float, default=2.0, metavar="PCT", help="plant parameter spread, +-%% (2)"
    )
    add_setting(p, "run.seed", help="batch: random seed (1); else the scenario's run.seed")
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
    add_setting(p, "expect.checks", action="append", metavar="'NAME OP NUMBER'")
    add_setting(p, "outputs.junit")
    add_setting(p, "outputs.force", action="store_true", default=None)
    add_setting(p, "outputs.quiet", action="store_true", default=None)
    add_param_args(p)
    add_calibrate_arg(p)
    return p


def _batch_args(args: argparse.Namespace) -> RunConfig:
    """The batch's settings: its duration, seed and outputs, checked as a run's are."""
    given = given_settings(args)
    if args.scenario or "expect.checks" in given or "outputs.junit" in given:
        raise CliError(
            "--batch samples the paper's plant and reports distributions; drop --scenario, "
            "--expect and --junit"
        )
    try:
        cfg = RunConfig.layered({"run.seed": 1, **given})  # the batch's seed is 1 by default
    except ConfigError as e:
        raise CliError(str(e)) from None
    try:
        check_paths([("--metrics", cfg.outputs.metrics)], cfg.outputs.force)
    except OutputPathError as e:
        raise CliError(str(e)) from None
    return cfg


def _run_on_engine(
    args: argparse.Namespace,
    duration: float,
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
            return run_batch(client, duration, smcs, plants, x0s, args.chunk, backend=args.backend)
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
    cfg = _batch_args(args)
    if args.controller != "q15":
        raise CliError("--batch runs the q15 controller; drop --controller f64")
    if cfg.outputs.trace is not None:
        raise CliError("--trace writes one run; drop it with --batch")
    if not 0 <= args.spread < 100:
        raise CliError(f"--spread {args.spread}: must be in [0, 100)")
    seed, duration = cfg.run.seed, cfg.run.duration
    smcs, plants, x0s = sample_instances(args.batch, args.spread, seed)
    smcs = [cfg.controller.params] * len(smcs)
    r = _run_on_engine(args, duration, smcs, plants, x0s)
    summary: dict[str, Any] = {
        "instances": args.batch,
        "spread_pct": args.spread,
        "seed": seed,
        "duration_s": duration,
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
    if cfg.outputs.metrics:
        write_json(cfg.outputs.metrics, summary)
    if not cfg.outputs.quiet:
        print(
            f"{args.batch} instances, +-{args.spread:g} % plant spread, seed {seed}, {duration:g} s"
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


def _check_outputs(cfg: RunConfig) -> None:
    o = cfg.outputs
    outs = [("--trace", o.trace), ("--metrics", o.metrics), ("--junit", o.junit)]
    try:
        check_paths(outs, o.force)
    except OutputPathError as e:
        raise CliError(str(e)) from None


def _write(cfg: RunConfig, result: RunResult) -> None:
    try:
        runner.write_offline(cfg, result, f"rig.simulate.{Path(cfg.source).stem or 'run'}")
    except OutputPathError as e:
        raise CliError(str(e)) from None


def _config(args: argparse.Namespace) -> RunConfig:
    """The scenario under the options; an --expect must name a metric of rig.simulate."""
    for text in given_settings(args).get("expect.checks", ()):
        try:
            parse_expectation(text, SIMULATE_METRICS)
        except ExpectationError as e:
            raise CliError(f"--expect: {e}") from None
    return config_of(args)


def _print(m: dict[str, Any]) -> None:
    for k, v in m.items():
        if k not in ("scenario", "verdict"):
            print(f"{k:<22} {v:.6e}" if isinstance(v, float) else f"{k:<22} {v}")
    if "verdict" in m:
        print_verdict(m["verdict"])


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.batch is not None:
        return _batch(args)
    cfg = _config(args)
    if args.print_config:
        sys.stdout.write(toml_writer.dumps(cfg.document()))
        return 0
    _check_outputs(cfg)
    if args.ranges and args.controller != "q15":
        raise CliError("--ranges instruments the q15 step; drop --controller f64")
    judged = bool(args.scenario or cfg.expect.checks or cfg.outputs.junit)
    try:
        result = runner.run_offline(cfg, args.controller, judged)
    except SetupError as e:
        raise CliError(str(e)) from None
    _write(cfg, result)
    trace = result.trace
    if args.ranges and trace is not None and trace.raw is not None:
        print(format_ranges(law_ranges(trace, cfg.controller.params)))
    if not cfg.outputs.quiet:
        _print(result.metrics)
    failed = result.failures if judged else []
    for line in failed:
        print(f"{PROG}: expectation failed: {line}", file=sys.stderr)
    return EXIT_FAILED_EXPECTATION if failed else 0


def console_main() -> int:
    """The console script (``[project.scripts]``): `main` with its errors as one line."""
    return run_main(PROG, main, None)


if __name__ == "__main__":
    sys.exit(console_main())
