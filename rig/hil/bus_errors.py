"""What can go wrong opening a python-can bus, each said in one line with its fix.

The checks made before python-can is asked (the SocketCAN interface exists and is
up, a driver library is loaded), python-can's exceptions and ``OSError`` numbers
turned into one `BusOpenError`, and python-can's log records held while a bus
opens (`hold_can_logs`), so that a failure is one line. `rig.hil.buses.open_bus`
uses them.
"""

__all__ = [
    "DRIVERS",
    "BusOpenError",
    "HeldLogs",
    "driver_precheck",
    "from_os_error",
    "hold_can_logs",
    "missing_driver",
    "socketcan_precheck",
]

import contextlib
import logging
from collections.abc import Iterator
from pathlib import Path

from rig.hil.can_internals import kvaser_canlib_loaded


class BusOpenError(Exception):
    """The bus could not be opened; the message names the problem and the fix."""


def socketcan_precheck(channel: str) -> None:
    """Refuse a SocketCAN channel that does not exist or is down, as sysfs tells."""
    sysfs = f"/sys/class/net/{channel}"
    try:
        flags = int(Path(f"{sysfs}/flags").read_text(), 16)
    except FileNotFoundError:
        raise BusOpenError(
            f"{channel}: no such CAN interface; create it with tools/vcan-up {channel}"
        ) from None
    except (OSError, ValueError):
        return  # no sysfs to ask: let the socket say what is wrong
    if not flags & 0x1:  # IFF_UP
        raise BusOpenError(
            f"{channel}: interface is down; bring it up with "
            f"`ip link set up {channel}` (or tools/vcan-up {channel})"
        )


# What to install when python-can cannot load an interface's driver library.
DRIVERS = {
    "kvaser": "Kvaser's CANlib (libcanlib.so, the linuxcan package from kvaser.com)",
    "neovi": "python-ics (pip install python-ics) and Intrepid's libicsneo",
    "pcan": "PEAK's PCAN-Basic (libpcanbasic.so, from peak-system.com)",
    "vector": "Vector's XL Driver Library (Windows only)",
}


def missing_driver(interface: str, detail: object) -> BusOpenError:
    """The error of an interface whose driver library did not load: what to install."""
    what = DRIVERS.get(interface, "the interface's driver library")
    said = str(detail).rstrip(".")
    return BusOpenError(f"interface {interface}: driver library not found ({said}); install {what}")


def driver_precheck(interface: str) -> None:
    """Refuse an interface whose driver library python-can could not load."""
    # python-can's kvaser module loads CANlib at import and, without it, fails later in
    # the bus constructor with a NameError; ask the module what it loaded instead.
    if interface == "kvaser" and kvaser_canlib_loaded() is False:
        raise missing_driver(interface, "libcanlib.so did not load")


def from_os_error(e: OSError, interface: str, channel: str | None) -> BusOpenError:
    """The one line that says what an ``OSError`` from opening a bus means, and the fix."""
    if e.errno == 97:  # EAFNOSUPPORT
        return BusOpenError(
            "this kernel has no SocketCAN (AF_CAN not supported); use --interface virtual, "
            "or run in a guest kernel: tools/vcan-vm -- python -m rig.run --iface vcan0"
        )
    if e.errno == 19:  # ENODEV
        return BusOpenError(
            f"{channel}: no such CAN interface; create it with tools/vcan-up {channel}"
        )
    if e.errno == 1 or e.errno == 13:  # EPERM, EACCES
        return BusOpenError(
            f"{channel}: permission denied opening the CAN socket; run as root or grant CAP_NET_RAW"
        )
    if e.errno is None and "library" in str(e) and interface in DRIVERS:  # pcan
        return missing_driver(interface, e)
    return BusOpenError(f"{interface} {channel}: {e.strerror or e}")


class HeldLogs(logging.Handler):
    """Holds python-can's log records while a bus opens."""

    def __init__(self) -> None:
        super().__init__()
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


@contextlib.contextmanager
def hold_can_logs() -> Iterator[HeldLogs]:
    """Hold python-can's log records (logger ``can``) for the caller to replay or drop."""
    log = logging.getLogger("can")
    held, propagate = HeldLogs(), log.propagate
    log.addHandler(held)
    log.propagate = False
    try:
        yield held
    finally:
        log.removeHandler(held)
        log.propagate = propagate
