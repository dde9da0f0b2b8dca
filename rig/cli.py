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
    "add_calibrate_arg",
    "add_param_args",
    "add_scenario_arg",
    "add_setting",
    "check_output",
    "config_of",
    "given_settings",
    "int_at_least",
    "positive_float",
    "run_main",
    "run_seconds",
    "smc_params_from_args",
    "write_json",
]

import argparse
import dataclasses
import math
import sys
import types
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from firmware_model.params import SmcParams
from rig.hil import output_paths, outputs, settings
from rig.hil.config import RunConfig, parse_bus_kwargs, python_can_bus
from rig.hil.scenario_file import ScenarioError, scenario_values
from rig.hil.settings import ConfigError
from rig.plant.physics import DT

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


def _option_type(name: str) -> Any:
    """The argparse type of setting ``name``'s option: its field's scalar type."""
    cls, f = settings.names(RunConfig)[name]
    kind = typing.get_type_hints(cls)[f.name]
    args = [a for a in typing.get_args(kind) if a is not type(None)]
    kind = args[0] if isinstance(kind, types.UnionType) else kind
    return kind if kind in (int, float, Path) else None


def add_setting(
    p: argparse.ArgumentParser | argparse._ArgumentGroup, name: str, **kwargs: Any
) -> None:
    """The option of setting ``name`` (``controller.zeta``): its flags and help from the
    setting's metadata (`rig.hil.config`), its dest the setting's name, None when not
    given (so a scenario's value stands). ``kwargs``: argparse's, for an option that is
    not a plain value (a flag, a list)."""
    _, f = settings.names(RunConfig)[name]
    s = settings.meta(f)
    if f.default is not None and f.default is not dataclasses.MISSING and f.default != ():
        shown = str(f.default.name) if isinstance(f.default, Path) else f"{f.default}"
        kwargs.setdefault("help", f"{s.help} ({shown})")
    kwargs.setdefault("help", s.help)
    if "action" not in kwargs and "type" not in kwargs:
        kwargs["type"] = _option_type(name)
    p.add_argument(*s.option, dest=name, **kwargs)


def add_param_args(p: argparse.ArgumentParser) -> None:
    """Controller parameter overrides (defaults: the scenario's, else the paper's; None
    when not given, so a scenario's value stands)."""
    g = p.add_argument_group("controller parameters (defaults: the scenario's, or the paper's)")
    for name in ("controller.zeta", "controller.k_sw", "controller.u_max", "controller.phi"):
        add_setting(g, name)


def add_calibrate_arg(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--calibrate SETTING=VALUE@TIME``, repeatable: a gain change at a tick."""
    add_setting(p, "calibrate.schedule", action="append", metavar="SETTING=VALUE@TIME")


def smc_params_from_args(args: argparse.Namespace, base: SmcParams | None = None) -> SmcParams:
    """Build and validate the controller's parameters: the options given over ``base``
    (a scenario's, or the paper's); a bad set is a CliError naming the setting."""
    b = base or SmcParams()
    given = {k: v for k, v in given_settings(args).items() if k.startswith("controller.")}
    fields = {
        "controller.zeta": b.zeta, "controller.k_sw": b.k_sw, "controller.u_max": b.u_max,
        "controller.phi": b.phi, "controller.b_eq": b.b_eq, "controller.k_stiff": b.k_stiff,
        "controller.j_eq": b.j_eq, **given,
    }  # fmt: skip
    try:
        return settings.build(RunConfig, fields).controller.params
    except ConfigError as e:
        raise CliError(str(e)) from None


def add_scenario_arg(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--scenario NAME|FILE``: a shipped scenario or a TOML file (options override it)."""
    p.add_argument(
        "--scenario",
        metavar="NAME|FILE",
        help="a shipped scenario (python -m rig.run --list-scenarios) or a TOML file; "
        "options on the command line override it",
    )


def given_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The settings given on the command line (the options whose dest is a setting's
    name; None: not given), as their fields hold them. ``--iface X`` is
    ``bus.interface`` socketcan and ``bus.channel`` X."""
    out = {k: v for k, v in vars(args).items() if "." in k and v is not None}
    try:
        if "bus.kwargs" in out:
            out["bus.kwargs"] = parse_bus_kwargs(out["bus.kwargs"])
    except ConfigError as e:
        raise CliError(str(e)) from None
    for name in ("expect.checks", "calibrate.schedule", "daq.measure"):  # lists
        if name in out:
            out[name] = tuple(out[name])
    iface = getattr(args, "iface", None)
    if iface:
        interface, channel = out.get("bus.interface"), out.get("bus.channel")
        if interface and interface != "socketcan":
            raise CliError(f"--iface implies socketcan; drop -i {interface} or --iface")
        if channel and channel != iface:
            raise CliError("--iface is the channel; drop -c/--channel")
        out["bus.interface"], out["bus.channel"] = "socketcan", iface
    return out


def config_of(args: argparse.Namespace, python_can: bool = False) -> RunConfig:
    """The `rig.hil.config.RunConfig` of the command line: its options over
    ``--scenario`` (none: `rig.hil.scenario_file.default_checks`) over (with
    ``python_can``, when neither names an interface) python-can's own configuration; a
    bad value is a CliError, one line naming it."""
    source = getattr(args, "scenario", None) or ""
    given = given_settings(args)
    try:
        values = scenario_values(source, given)
    except ScenarioError as e:
        raise CliError(str(e)) from None
    try:
        named = given.get("bus.interface") or values.get("bus.interface")
        pycan = python_can_bus() if python_can and not named else {}
        return RunConfig.layered(given, values, pycan, source)
    except ConfigError as e:
        raise CliError(str(e)) from None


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
