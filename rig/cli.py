"""Pieces the command-line entry points share: one-line errors, output paths, parameters."""

__all__ = [
    "CliError",
    "Parser",
    "add_param_args",
    "check_output",
    "positive_float",
    "run_main",
    "smc_params_from_args",
    "write_json",
]

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

from firmware_model.params import SmcParamError, SmcParams
from firmware_model.smc_q15 import smc_init_q15
from rig.hil import outputs


class CliError(Exception):
    """Bad input: the message names the problem and the fix; exit code 2."""


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors: no usage block, a pointer to --help instead."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be a number > 0")
    return v


def add_param_args(p: argparse.ArgumentParser) -> None:
    """Controller parameter overrides (defaults: the paper's)."""
    d = SmcParams()
    g = p.add_argument_group("controller parameters (defaults: the paper's)")
    g.add_argument("--zeta", type=float, default=d.zeta, help="surface slope, 1/s (0.1)")
    g.add_argument("--k-sw", type=float, default=d.k_sw, help="switching gain K, N m (0.01)")
    g.add_argument("--u-max", type=float, default=d.u_max, help="actuator limit, N m (0.5)")
    g.add_argument(
        "--phi", type=float, default=None, help="boundary-layer width, rad/s (off: sgn(S))"
    )


def smc_params_from_args(args: argparse.Namespace) -> SmcParams:
    """Build and validate SmcParams; a bad set is a CliError naming the fix."""
    p = SmcParams(zeta=args.zeta, k_sw=args.k_sw, u_max=args.u_max, phi=args.phi)
    try:
        smc_init_q15(p)
    except SmcParamError as e:
        raise CliError(f"controller parameters: {e}") from None
    return p


def check_output(path: Path | None, force: bool, what: str) -> None:
    """Refuse an output path that exists (without --force), is a directory or cannot be
    created (`rig.hil.outputs.check_path`); creates nothing."""
    if path is None:
        return
    try:
        outputs.check_path(path, force, what)
    except outputs.OutputPathError as e:
        raise CliError(str(e)) from None


def write_json(path: Path, obj: object) -> None:
    """Write JSON: a regular file atomically (a reader never sees half a file), a FIFO or
    device by writing into it, never replacing it; a failure is an `OutputError`."""
    outputs.write_json(path, obj)


def run_main(prog: str, main: Callable[[list[str] | None], int], argv: list[str] | None) -> int:
    """Run ``main``; a CliError becomes one line on stderr and exit 2, never a traceback."""
    try:
        return main(argv)
    except CliError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `... | head`: the reader left, nothing to report
        return 0
