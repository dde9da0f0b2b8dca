"""Print the worst-case CAN bus load of a DBC from its GenMsgCycleTime attributes.

Usage::

    python -m tools.busload dbc/tlfm.dbc --bitrate 1000000

Frame lengths count worst-case bit stuffing and the 3-bit inter-frame space
(see `rig.wire.frame_bits`). Bad input (missing file, unparsable DBC, bitrate <= 0)
prints one line on stderr and exits with status 2.
"""

import argparse
import sys
from typing import Any

from rig.cli import CliError, Parser, run_main
from rig.wire.dbc import DbcError, load_dbc
from rig.wire.frame_bits import bus_load

PROG = "python -m tools.busload"
DEFAULT_BITRATE = 1_000_000  # bit/s, when neither --bitrate nor the DBC's Baudrate is given


def _format_table(path: str, load: dict[str, Any]) -> str:
    lines = [
        f"Bus load of {path} at {load['bitrate']} bit/s "
        "(worst-case bit stuffing, 3-bit inter-frame space included)",
        "",
        f"{'message':<14} {'ID':>6} {'DLC':>3} {'cycle ms':>8} {'bits stuffed':>12} "
        f"{'unstuffed':>9} {'kbit/s':>8} {'% bitrate':>9}",
    ]
    for name, m in load["messages"].items():
        frame_id = f"0x{m['frame_id']:08X}" if m["extended"] else f"0x{m['frame_id']:03X}"
        cycle = "event" if m["cycle_ms"] is None else f"{m['cycle_ms']:g}"
        lines.append(
            f"{name:<14} {frame_id:>6} {m['dlc']:>3} {cycle:>8} {m['bits_stuffed']:>12} "
            f"{m['bits_unstuffed']:>9} {m['bit_s'] / 1000:>8.2f} {m['percent']:>9.3f}"
        )
    lines.append("")
    for cycle_ms, group in load["by_cycle_ms"].items():
        rate = f"{1000 / cycle_ms:g} Hz"
        label = f"cycle {cycle_ms:g} ms ({rate}, {len(group['messages'])} msg)"
        lines.append(f"{label:<57} {group['bit_s'] / 1000:>8.2f} {group['percent']:>9.3f}")
    label = "total, all cyclic messages"
    lines.append(f"{label:<57} {load['total_bit_s'] / 1000:>8.2f} {load['total_percent']:>9.3f}")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("dbc", help="DBC file, e.g. dbc/tlfm.dbc")
    p.add_argument(
        "--bitrate",
        type=int,
        default=None,
        help="nominal bit rate in bit/s (default: the DBC's Baudrate, else 1000000)",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, print the table; return the exit status."""
    args = build_parser().parse_args(argv)
    if args.bitrate is not None and args.bitrate <= 0:
        raise CliError(f"--bitrate must be a positive number of bit/s, got {args.bitrate}")
    try:
        db = load_dbc(args.dbc)
    except DbcError as exc:
        raise CliError(str(exc)) from None
    bitrate = args.bitrate
    if bitrate is None:
        baudrates = [bus.baudrate for bus in db.buses if bus.baudrate]
        bitrate = baudrates[0] if baudrates else DEFAULT_BITRATE
    try:
        load = bus_load(db, bitrate)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    print(_format_table(args.dbc, load))
    return 0


if __name__ == "__main__":
    sys.exit(run_main(PROG, main, None))
