"""Pieces the command-line entry points share: one-line errors, output paths, parameters."""

__all__ = [
    "EXIT_CODES_HELP",
    "EXIT_FAILED_EXPECTATION",
    "EXIT_OK",
    "EXIT_RUN_FAILED",
    "EXIT_SIGINT",
    "EXIT_SIGTERM",
    "EXIT_USAGE",
    "CliError",
    "Parser",
    "RunFailed",
    "add_param_args",
    "add_scenario_arg",
    "check_output",
    "int_at_least",
    "positive_float",
    "run_main",
    "run_seconds",
    "scenario_config",
    "scenario_targets",
    "smc_params_from_args",
    "write_json",
]

import argparse
import dataclasses
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from firmware_model.params import SmcParamError, SmcParams
from firmware_model.smc_q15 import smc_init_q15
from rig.hil import output_paths, outputs
from rig.plant.physics import DT

if TYPE_CHECKING:
    from rig.hil.config import RunConfig

# The exit codes of every command (rig.run, rig.simulate, tools/*): one table, here.
EXIT_OK = 0  # the run completed (and every expectation held)
EXIT_FAILED_EXPECTATION = 1  # the run completed, an expectation did not hold
EXIT_USAGE = 2  # bad input or a refused set-up; nothing was written
EXIT_RUN_FAILED = 3  # the run could not complete: no peer, a peer died, a write or bus error
EXIT_SIGINT = 128 + 2  # interrupted by SIGINT (Ctrl-C); outputs hold what ran
EXIT_SIGTERM = 128 + 15  # interrupted by SIGTERM
EXIT_CODES_HELP = f"""\
exit codes:
  {EXIT_OK}    the run completed (and every expectation held)
  {EXIT_FAILED_EXPECTATION}    an expectation did not hold (the summary names each failure)
  {EXIT_USAGE}    bad input or a refused set-up (nothing written)
  {EXIT_RUN_FAILED}    the run could not complete (no peer, a peer or child died,
       a write error, a bus error during the run)
  {EXIT_SIGINT}  interrupted by SIGINT (Ctrl-C)
  {EXIT_SIGTERM}  interrupted by SIGTERM"""


class CliError(Exception):
    """Bad input or a refused set-up: the message names the problem and the fix; exit 2."""


class RunFailed(Exception):
    """The run started but could not complete (no peer, a dead child, a bus or write
    error): the message says what happened; exit 3."""


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block, a pointer to --help instead) and
    the exit-code table as the epilog of --help."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("epilog", EXIT_CODES_HELP)
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be a number > 0")
    return v


def int_at_least(low: int) -> Callable[[str], int]:
    """argparse type: an integer >= low."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"{text!r} must be an integer >= {low}")
        return v

    parse.__name__ = f"integer >= {low}"
    return parse


def run_seconds(text: str) -> float:
    """argparse type: a run length in s, finite and at least one 1 ms tick."""
    v = positive_float(text)
    if round(v / DT) < 1:
        raise argparse.ArgumentTypeError(
            f"{text!r} is less than one tick ({DT * 1000:g} ms); give at least {DT:g}"
        )
    return v


def add_param_args(p: argparse.ArgumentParser) -> None:
    """Controller parameter overrides (defaults: the scenario's, else the paper's; None
    when not given, so a scenario's value stands)."""
    g = p.add_argument_group("controller parameters (defaults: the scenario's, or the paper's)")
    g.add_argument("--zeta", type=float, help="surface slope, 1/s (0.1)")
    g.add_argument("--k-sw", type=float, help="switching gain K, N m (0.01)")
    g.add_argument("--u-max", type=float, help="actuator limit, N m (0.5)")
    g.add_argument("--phi", type=float, help="boundary-layer width, rad/s (off: sgn(S))")


def smc_params_from_args(args: argparse.Namespace, base: SmcParams | None = None) -> SmcParams:
    """Build and validate SmcParams: the options given over ``base`` (a scenario's, or
    the paper's); a bad set is a CliError naming the fix."""
    given = {k: getattr(args, k) for k in ("zeta", "k_sw", "u_max", "phi")}
    given = {k: v for k, v in given.items() if v is not None}
    p = dataclasses.replace(base or SmcParams(), **given)
    try:
        smc_init_q15(p)
    except SmcParamError as e:
        raise CliError(f"controller parameters: {e}") from None
    return p


def add_scenario_arg(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--scenario NAME|FILE``: a shipped scenario or a TOML file (options override it)."""
    p.add_argument(
        "--scenario",
        metavar="NAME|FILE",
        help="a shipped scenario (python -m rig.run --list-scenarios) or a TOML file; "
        "options on the command line override it",
    )


def scenario_targets(name_or_file: str | None) -> dict[str, Any]:
    """The scenario's `RunConfig` targets ({} without one); a bad one is a CliError."""
    from rig.hil.scenario_file import ScenarioError, load_scenario, resolve_scenario

    if name_or_file is None:
        return {}
    try:
        return load_scenario(resolve_scenario(name_or_file))
    except ScenarioError as e:
        raise CliError(str(e)) from None


def scenario_config(args: argparse.Namespace) -> "RunConfig":
    """The `rig.hil.config.RunConfig` of ``--scenario`` with the controller options laid
    over it (the offline tools: no bus, so python-can's configuration is not asked)."""
    from rig.hil.config import ConfigError, RunConfig

    targets = scenario_targets(args.scenario)
    try:
        return RunConfig.from_args(args, targets, source=args.scenario or "")
    except (ConfigError, ValueError) as e:
        raise CliError(f"{e}{_in_scenario(args.scenario)}") from None


def _in_scenario(name: str | None) -> str:
    return f" (scenario {name} and the command line)" if name else ""


def check_output(path: Path | None, force: bool, what: str) -> None:
    """Refuse an output path that exists (without --force), is a directory or cannot be
    created (`rig.hil.output_paths.check_path`); creates nothing."""
    if path is None:
        return
    try:
        output_paths.check_path(path, force, what)
    except output_paths.OutputPathError as e:
        raise CliError(str(e)) from None


def write_json(path: Path, obj: object) -> None:
    """Write JSON: a regular file atomically (a reader never sees half a file), a FIFO or
    device by writing into it, never replacing it; a failure is an `OutputError`."""
    outputs.write_json(path, obj)


def run_main(prog: str, main: Callable[[list[str] | None], int], argv: list[str] | None) -> int:
    """Run ``main``; a CliError (exit 2) or a RunFailed (exit 3) becomes one line on
    stderr, ``prog: error: ...``, never a traceback."""
    try:
        return main(argv)
    except CliError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except (RunFailed, outputs.OutputError) as e:  # a write error stops the run: exit 3
        print(f"{prog}: error: {e}", file=sys.stderr)
        return EXIT_RUN_FAILED
    except BrokenPipeError:  # `... | head`: the reader left, nothing to report
        return 0
