"""``python -m rig.run``: the firmware model and the simulated plant over CAN at 1 kHz.

Runs on any python-can bus: the in-process ``virtual`` bus by default,
``--iface vcan0`` for SocketCAN, ``-i pcan -c PCAN_USBBUS1`` and the like
for real adapters. ``--role plant`` makes this a HIL plant for an external
controller (such as the ported firmware on a board); ``--role firmware`` puts
the model against an external plant.

Parse, configure (one `RunConfig`), open and run (`rig.hil.roles`), report.
"""

import argparse
import importlib
import os
import sys
from pathlib import Path
from typing import Any

from rig import cli
from rig.hil.child import tie_to_parent
from rig.hil.config import SPIN_US_DEFAULT, ConfigError, RunConfig
from rig.hil.metrics import print_summary
from rig.hil.outputs import OutputError, OutputPathError, check_paths
from rig.hil.roles import (
    PlantResult,
    RoleError,
    RunError,
    Stopper,
    run_firmware_role,
    run_plant_role,
)
from rig.wire.busload import bus_load
from rig.wire.dbc import DBC_PATH, DbcError, check_dbc, load_dbc

PROG = "python -m rig.run"
_OUTPUTS = ("log", "trace", "metrics", "plot")


def build_parser() -> argparse.ArgumentParser:
    p = cli.Parser(prog=PROG, description=__doc__.splitlines()[0])  # epilog: the exit codes
    bus = p.add_argument_group("bus")
    bus.add_argument("--iface", metavar="CHANNEL", help="SocketCAN device (vcan0, can0)")
    bus.add_argument("-i", "--interface", help="python-can interface (default: virtual)")
    bus.add_argument("-c", "--channel", help="interface channel (virtual: tlfm)")
    bus.add_argument("-b", "--bitrate", type=int, default=1_000_000, help="bit/s (1000000)")
    bus.add_argument(
        "--bus-kwargs",
        nargs="+",
        metavar="KEY=VALUE",
        help="more can.Bus arguments for the driver, e.g. port=43114 fd=True "
        "(numbers and True/False are converted, as python-can's tools do)",
    )
    bus.add_argument("--dbc", type=Path, default=DBC_PATH, help="check this DBC at start-up")
    run = p.add_argument_group("run")
    run.add_argument("--duration", type=cli.run_seconds, default=15.0, help="seconds (15)")
    run.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime")
    run.add_argument("--role", choices=("both", "plant", "firmware"), default="both")
    run.add_argument("--watchdog", type=int, default=3, metavar="N", help="ticks (3)")
    run.add_argument(
        "--spin-us",
        type=int,
        default=SPIN_US_DEFAULT,
        metavar="US",
        help=f"real time only: poll the clock for the last US before each deadline "
        f"({SPIN_US_DEFAULT}: the whole period; 0: sleep)",
    )
    run.add_argument(
        "--start-timeout",
        type=cli.positive_float,
        default=30.0,
        metavar="SECONDS",
        help="plant: repeat START until a firmware answers, this long at most (30)",
    )
    run.add_argument(
        "--fault",
        metavar="SPEC",
        help="inject bus faults, e.g. drop=0.05,corrupt=0.01,delay=2ms,outage=5.0s+0.2s,seed=7",
    )
    run.add_argument(
        "--no-latch", action="store_true", help="a fault clears after good frames (default: latch)"
    )
    out = p.add_argument_group("output")
    out.add_argument("--log", type=Path, help="CAN log, by extension: .asc .blf .log .csv")
    out.add_argument("--trace", type=Path, help="per-tick CSV, the columns of rig.simulate")
    out.add_argument("--metrics", type=Path, help="metrics JSON")
    out.add_argument("--plot", type=Path, help="PNG like the paper's figures 1 and 2")
    out.add_argument("--force", action="store_true", help="overwrite existing output files")
    out.add_argument("--quiet", action="store_true", help="no status line and no summary")
    # A firmware child: its whole configuration (RunConfig JSON), and the pipe to report on.
    p.add_argument("--child-config", help=argparse.SUPPRESS)
    p.add_argument("--ready-fd", type=int, help=argparse.SUPPRESS)
    cli.add_param_args(p)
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


def _check_log_writer(log: Path | None) -> None:
    """python-can writes .mf4 only with asammdf installed; say so before anything opens."""
    if log is None or log.suffix.lower() != ".mf4":
        return
    try:
        importlib.import_module("asammdf")
    except ImportError:
        raise cli.CliError(
            f"--log {log}: the MF4 format needs the asammdf package; install it "
            "(pip install 'python-can[mf4]') or log to .blf or .asc"
        ) from None


def configure(args: argparse.Namespace) -> RunConfig:
    """The run's configuration: a child's is given whole, a user's is built and checked."""
    _check_ready_fd(args.ready_fd)
    try:
        if args.child_config is not None:
            return RunConfig.from_json(args.child_config)
        cfg = RunConfig.from_args(args)
    except ConfigError as e:
        raise cli.CliError(str(e)) from None
    except (ValueError, KeyError, TypeError) as e:  # a --child-config that is not one
        raise cli.CliError(f"--child-config: not a run configuration ({e!r})") from None
    _check_log_writer(cfg.log)
    try:
        check_paths([(f"--{opt}", getattr(cfg, opt)) for opt in _OUTPUTS], cfg.force)
    except OutputPathError as e:
        raise cli.CliError(str(e)) from None
    return cfg


def wire_load(cfg: RunConfig) -> float:
    """Load the DBC once: check it against the codec, and return its worst-case bus load
    at the run's bitrate, % (the plant's metrics report it)."""
    try:
        db = load_dbc(cfg.dbc)
        check_dbc(db)
    except DbcError as e:
        raise cli.CliError(f"--dbc: {e}") from None
    return float(bus_load(db, cfg.bitrate)["total_percent"])


def _report_plant(cfg: RunConfig, r: PlantResult) -> None:
    # The trace, the log and the metrics were written as the run went (rig.hil.outputs).
    if cfg.plot and r.trace is not None:
        from rig.analysis.plot import plot_run

        title = f"rig.run {cfg.mode} on {cfg.interface}"
        try:
            plot_run({"q15 over CAN": r.trace}, cfg.plot, title=title)
        except OSError as e:
            raise OutputError("--plot", cfg.plot, e) from None
    if not cfg.quiet:
        print_summary(r.metrics)


def _end_firmware(
    cfg: RunConfig, m: dict[str, Any], write_error: OutputError | None, stopper: Stopper
) -> int:
    if not cfg.quiet:
        print_summary(m)
    if write_error is not None:
        raise write_error
    if m["ended"] == "no plant" and not stopper.exit_code:
        raise cli.RunFailed(
            f"no plant started a run on {cfg.interface} {cfg.channel}; start one on the "
            "same bus (python -m rig.run --role plant ...)"
        )
    return stopper.exit_code


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    cfg = configure(args)
    if args.child_config is not None:
        tie_to_parent()  # the parent checked the DBC
    else:
        dbc_load = wire_load(cfg)
    stopper = Stopper()
    stopper.install()
    try:
        if cfg.role == "firmware":
            m, write_error = run_firmware_role(cfg, stopper, args.ready_fd)
        else:
            result = run_plant_role(cfg, stopper, dbc_load)
    except RoleError as e:  # a refused set-up: exit 2
        raise cli.CliError(str(e)) from None
    except RunError as e:  # started, could not complete: exit 3
        raise cli.RunFailed(str(e)) from None
    if cfg.role == "firmware":
        return _end_firmware(cfg, m, write_error, stopper)
    _report_plant(cfg, result)
    if result.write_error is not None:
        raise result.write_error
    if result.error:
        raise cli.RunFailed(result.error)
    return stopper.exit_code


if __name__ == "__main__":
    sys.exit(cli.run_main(PROG, main, None))
