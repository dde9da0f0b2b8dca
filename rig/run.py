"""``python -m rig.run``: the firmware model and the simulated plant over CAN at 1 kHz.

Runs on any python-can bus: the in-process ``virtual`` bus by default,
``--iface vcan0`` for SocketCAN, ``-i pcan -c PCAN_USBBUS1`` and the like
for real adapters. ``--role plant`` makes this a HIL plant for an external
controller (such as the ported firmware on a board); ``--role firmware`` puts
the model against an external plant.

Parse, configure (one `RunConfig`), open and run (`rig.hil.roles`), report.
"""

import argparse
import sys
from pathlib import Path

from rig import cli
from rig.hil.config import SPIN_US_DEFAULT, ConfigError, RunConfig
from rig.hil.metrics import print_summary
from rig.hil.outputs import EXIT_WRITE_ERROR, OutputError, OutputPathError, check_paths
from rig.hil.roles import PlantResult, RoleError, Stopper, run_firmware_role, run_plant_role
from rig.wire.dbc import DBC_PATH, DbcError, check_dbc, load_dbc

PROG = "python -m rig.run"
_OUTPUTS = ("log", "trace", "metrics", "plot")


def build_parser() -> argparse.ArgumentParser:
    p = cli.Parser(prog=PROG, description=__doc__.splitlines()[0])
    bus = p.add_argument_group("bus")
    bus.add_argument("--iface", metavar="CHANNEL", help="SocketCAN device (vcan0, can0)")
    bus.add_argument("-i", "--interface", help="python-can interface (default: virtual)")
    bus.add_argument("-c", "--channel", help="interface channel (virtual: tlfm)")
    bus.add_argument("-b", "--bitrate", type=int, default=1_000_000, help="bit/s (1000000)")
    bus.add_argument("--dbc", type=Path, default=DBC_PATH, help="check this DBC at start-up")
    run = p.add_argument_group("run")
    run.add_argument("--duration", type=cli.positive_float, default=15.0, help="seconds (15)")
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


def configure(args: argparse.Namespace) -> RunConfig:
    """The run's configuration: a child's is given whole, a user's is built and checked."""
    try:
        if args.child_config is not None:
            return RunConfig.from_json(args.child_config)
        cfg = RunConfig.from_args(args)
    except ConfigError as e:
        raise cli.CliError(str(e)) from None
    try:
        check_paths([(f"--{opt}", getattr(cfg, opt)) for opt in _OUTPUTS], cfg.force)
    except OutputPathError as e:
        raise cli.CliError(str(e)) from None
    try:
        check_dbc(load_dbc(cfg.dbc))
    except DbcError as e:
        raise cli.CliError(f"--dbc: {e}") from None
    return cfg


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


def main(argv: list[str] | None = None) -> int:
    """Run; a failed output is one line and exit 3, after every other output is written."""
    try:
        return _main(argv)
    except OutputError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return EXIT_WRITE_ERROR


def _main(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    cfg = configure(args)
    stopper = Stopper()
    stopper.install()
    try:
        if cfg.role == "firmware":
            m, write_error = run_firmware_role(cfg, stopper, args.ready_fd)
        else:
            result = run_plant_role(cfg, stopper)
    except RoleError as e:
        raise cli.CliError(str(e)) from None
    if cfg.role == "firmware":
        if not cfg.quiet:
            print_summary(m)
        if write_error is not None:
            raise write_error
        return stopper.exit_code or (0 if m["ended"] != "no plant" else 1)
    _report_plant(cfg, result)
    if result.write_error is not None:
        raise result.write_error
    if result.error:
        print(f"{PROG}: error: {result.error}", file=sys.stderr)
        return 1
    return stopper.exit_code


if __name__ == "__main__":
    sys.exit(cli.run_main(PROG, main, None))
