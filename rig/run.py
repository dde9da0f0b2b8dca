"""``python -m rig.run``: the firmware model and the simulated plant over CAN at 1 kHz.

Runs on any python-can bus: the in-process ``virtual`` bus by default,
``--iface vcan0`` for SocketCAN, ``-i pcan -c PCAN_USBBUS1`` and the like
for real adapters. ``--role plant`` makes this a HIL plant for an external
controller (such as the ported firmware on a board); ``--role firmware`` puts
the model against an external plant.

Parse, configure (one `RunConfig`), run (`rig.api.runner.run_config`), report.
"""

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from rig import api, cli, scenarios
from rig.analysis.verdict import failures
from rig.api import runner
from rig.hil import toml_writer
from rig.hil.child import tie_to_parent
from rig.hil.config import RunConfig
from rig.hil.live import LIVE_DEFAULT_GROUP
from rig.hil.metrics import print_summary, print_verdict
from rig.hil.outputs import OutputError
from rig.hil.roles import Stopper
from rig.wire.dbc import DbcError

PROG = "python -m rig.run"


def build_parser() -> argparse.ArgumentParser:
    """rig.run's options: each setting's flags, help and dest (its name, such as
    ``controller.zeta``) come from the setting (`rig.cli.add_setting`)."""
    p = cli.Parser(prog=PROG, description=__doc__.splitlines()[0])  # epilog: the exit codes
    bus = p.add_argument_group("bus")
    bus.add_argument("--iface", metavar="CHANNEL", help="SocketCAN device (vcan0, can0)")
    cli.add_setting(
        bus, "bus.interface", help="python-can interface (default: the scenario's, "
        "python-can's configuration, else virtual)",
    )  # fmt: skip
    for name in ("bus.channel", "bus.bitrate"):
        cli.add_setting(bus, name)
    cli.add_setting(
        bus,
        "bus.kwargs",
        nargs="+",
        metavar="KEY=VALUE",
        help="more can.Bus arguments for the driver, e.g. port=43114 fd=True "
        "(numbers and True/False are converted, as python-can's tools do)",
    )
    cli.add_setting(bus, "bus.dbc")
    run = p.add_argument_group("run")
    cli.add_scenario_arg(run)
    run.add_argument(
        "--print-config",
        action="store_true",
        help="print the effective scenario as TOML and exit (nothing runs)",
    )
    run.add_argument(
        "--list-scenarios", action="store_true", help="print the shipped scenarios, one a line"
    )
    cli.add_setting(run, "run.duration")
    cli.add_setting(run, "run.mode", metavar="MODE")
    cli.add_setting(run, "run.role", metavar="ROLE")
    cli.add_setting(run, "supervisor.watchdog", metavar="N")
    cli.add_setting(run, "run.seed")
    cli.add_setting(run, "run.spin_us", metavar="US")
    cli.add_setting(run, "run.start_timeout", metavar="SECONDS")
    cli.add_setting(run, "faults.spec", metavar="SPEC")
    cli.add_setting(run, "supervisor.latch", action=argparse.BooleanOptionalAction)
    verdict = p.add_argument_group("verdict")
    cli.add_setting(verdict, "expect.checks", action="append", metavar="'NAME OP NUMBER'")
    cli.add_setting(verdict, "outputs.junit")
    out = p.add_argument_group("output")
    for name in ("outputs.log", "outputs.trace", "outputs.metrics", "outputs.plot"):
        cli.add_setting(out, name)
    cli.add_setting(out, "outputs.report", metavar="DIR")
    view = p.add_argument_group("live view")
    cli.add_setting(view, "live.group", nargs="?", const=LIVE_DEFAULT_GROUP, metavar="GROUP")
    cli.add_setting(view, "live.port", metavar="PORT")
    cli.add_setting(view, "live.plotjuggler", metavar="HOST:PORT")
    cli.add_setting(out, "outputs.force", action="store_true", default=None)
    cli.add_setting(out, "outputs.quiet", action="store_true", default=None)
    # A firmware child: its whole configuration (RunConfig JSON), and the pipe to report on.
    p.add_argument("--child-config", help=argparse.SUPPRESS)
    p.add_argument("--ready-fd", type=int, help=argparse.SUPPRESS)
    cli.add_param_args(p)
    xcp = p.add_argument_group("XCP (the rig's master, lock-step: docs/xcp.md)")
    cli.add_calibrate_arg(xcp)
    cli.add_setting(xcp, "outputs.daq", metavar="FILE.mf4")
    cli.add_setting(xcp, "daq.measure", nargs="+", metavar="NAME")
    return p


def _check_ready_fd(fd: int | None) -> None:
    """The firmware child's pipe to its parent (a hidden option) must be open."""
    if fd is None:
        return
    try:
        os.fstat(fd)
    except (OSError, OverflowError):
        raise cli.CliError(
            f"--ready-fd {fd}: not an open file descriptor (an internal option of the "
            "firmware child; drop it)"
        ) from None


def configure(args: argparse.Namespace) -> RunConfig:
    """The run's configuration: a child's is given whole, a user's is built and checked."""
    _check_ready_fd(args.ready_fd)
    if args.child_config is None:
        cfg = cli.config_of(args, python_can=True)
    else:
        try:
            cfg = RunConfig.from_json(args.child_config)
        except (ValueError, KeyError, TypeError) as e:  # a --child-config that is not one
            raise cli.CliError(f"--child-config: not a run configuration ({e!r})") from None
    if args.print_config:
        return cfg  # prints, runs nothing: its outputs are not checked
    try:
        runner.check_run(cfg)
    except api.SetupError as e:
        raise cli.CliError(str(e)) from None
    return cfg


def wire_load(cfg: RunConfig) -> float:
    """Load the DBC once: check it against the codec, and return its worst-case bus load
    at the run's bitrate, % (the plant's metrics report it)."""
    try:
        return runner.dbc_load(cfg)
    except DbcError as e:
        raise cli.CliError(f"--dbc: {e}") from None


def _report_plant(cfg: RunConfig, r: api.RunResult) -> None:
    # The trace, the log and the metrics were written as the run went (rig.hil.outputs).
    runner.write_plot(cfg, r)
    runner.write_report(cfg, r)
    if not cfg.outputs.quiet:
        print_summary(r.metrics)
        print_verdict(r.verdict)
    runner.write_junit(cfg, r, f"rig.run.{Path(cfg.source).stem or 'run'}")


def _expectation_exit(m: dict[str, Any]) -> int:
    """Exit 1 when a check failed: each failure on stderr, measured and wanted."""
    failed = failures(m["verdict"])
    for line in failed:
        print(f"{PROG}: expectation failed: {line}", file=sys.stderr)
    return cli.EXIT_FAILED_EXPECTATION if failed else cli.EXIT_OK


def _end_firmware(
    cfg: RunConfig, m: dict[str, Any], write_error: OutputError | None, stopper: Stopper
) -> int:
    if not cfg.outputs.quiet:
        print_summary(m)
    if write_error is not None:
        raise write_error
    if m["ended"] == "no plant" and not stopper.exit_code:
        raise cli.RunFailed(
            f"no plant started a run on {cfg.bus.interface} {cfg.bus.channel}; start one on the "
            "same bus (python -m rig.run --role plant ...)"
        )
    return stopper.exit_code


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.list_scenarios:
        print("\n".join(scenarios.names()))
        return cli.EXIT_OK
    cfg = configure(args)
    if args.print_config:
        sys.stdout.write(toml_writer.dumps(cfg.document()))
        return cli.EXIT_OK
    if args.child_config is not None:
        tie_to_parent()  # the parent checked the DBC
        dbc_load = 0.0  # a firmware alone reports no bus load
    else:
        dbc_load = wire_load(cfg)
    stopper = Stopper()
    stopper.install()
    try:
        result = runner.run_config(cfg, stopper, dbc_load, args.ready_fd, keep_trace=False)
    except api.SetupError as e:  # a refused set-up: exit 2
        raise cli.CliError(str(e)) from None
    except api.RunFailedError as e:  # started, could not complete: exit 3
        raise cli.RunFailed(str(e)) from None
    finally:
        stopper.uninstall()
    if cfg.run.role == "firmware":
        return _end_firmware(cfg, result.metrics, result.write_error, stopper)
    _report_plant(cfg, result)
    if result.write_error is not None:
        raise result.write_error
    if result.error:
        raise cli.RunFailed(result.error)
    return stopper.exit_code or _expectation_exit(result.metrics)


def console_main() -> int:
    """The console script (``[project.scripts]``): `main` with its errors as one line."""
    return cli.run_main(PROG, main, None)


if __name__ == "__main__":
    sys.exit(console_main())
