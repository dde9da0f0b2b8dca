"""Print the worst-case CAN bus load of a DBC from its GenMsgCycleTime attributes.

Usage::

    python tools/busload.py dbc/tlfm.dbc --bitrate 1000000

Frame lengths count worst-case bit stuffing and the 3-bit inter-frame space
(see `rig.wire.busload`). Bad input (missing file, unparsable DBC, bitrate <= 0)
prints one line on stderr and exits with status 2.
"""

import argparse
import sys
from pathlib import Path
from typing import NoReturn

try:
    import rig  # noqa: F401  (installed, or run from the repo root with -m)
except ImportError:  # run as a script from a checkout: put the repo root on the path
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from rig.cli import EXIT_CODES_HELP, EXIT_USAGE
from rig.wire.busload import bus_load
from rig.wire.dbc import DbcError, load_dbc

DEFAULT_BITRATE = 1_000_000  # bit/s, when neither --bitrate nor the DBC's Baudrate is given


class _OneLineParser(argparse.ArgumentParser):
    """Argument errors as one line on stderr, exit 2 (argparse adds a usage block)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _format_table(path: str, load: dict) -> str:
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


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, print the table; return the exit status."""
    parser = _OneLineParser(
        description=__doc__.splitlines()[0],
        epilog=EXIT_CODES_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("dbc", help="DBC file, e.g. dbc/tlfm.dbc")
    parser.add_argument(
        "--bitrate",
        type=int,
        default=None,
        help="nominal bit rate in bit/s (default: the DBC's Baudrate, else 1000000)",
    )
    args = parser.parse_args(argv)
    if args.bitrate is not None and args.bitrate <= 0:
        parser.error(f"--bitrate must be a positive number of bit/s, got {args.bitrate}")
    try:
        db = load_dbc(args.dbc)
    except DbcError as exc:
        parser.error(str(exc))
    bitrate = args.bitrate
    if bitrate is None:
        baudrates = [bus.baudrate for bus in db.buses if bus.baudrate]
        bitrate = baudrates[0] if baudrates else DEFAULT_BITRATE
    try:
        load = bus_load(db, bitrate)
    except ValueError as exc:
        parser.error(str(exc))
    print(_format_table(args.dbc, load))
    return 0


if __name__ == "__main__":
    sys.exit(main())
