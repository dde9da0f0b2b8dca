"""python-can's internals, reached here and nowhere else in the project.

The rig takes three shortcuts through python-can 4.x (``python-can>=4.3,<5``) where
its public API costs a tick's budget or hides a fact:

- the virtual bus: `rig.hil.port.Port` fills a channel's queues and takes waiting
  frames from its own queue itself (`virtual_bus`, `plain_virtual`, `virtual_send`,
  `waiting_frames`), ~1.4 µs a frame against ~3.6 through ``send`` and ``recv``;
- the log writers: BLF's open container is closed at each flush (`close_container`),
  so a killed run's file holds every flushed frame; the MF4 writer is fed a batch per
  flush (`mf4_batches`, `mf4_document`, `mf4_start_time`, `set_mf4_start`,
  `MF4_DTYPES`) instead of one asammdf call a frame;
- udp_multicast's socket (`udp_socket`): its receive buffer is widened (the bus has no
  option for it);
- the drivers: whether Kvaser's CANlib loaded (`kvaser_canlib_loaded`) and whether
  python-can's MF4 support found asammdf (`asammdf_loaded`), said before a bus or a
  log is opened.

Every accessor checks that the private thing exists. When an installed python-can
lacks one, the accessor says so (None, False) and its caller takes the public API
(``VirtualBus.send`` and ``recv``, the writer's ``on_message_received`` and ``stop``,
python-can's own error from the bus constructor): slower, or flushed later, never
wrong. `PRIVATES` lists every name relied on; `missing` tells which of them the
installed python-can lacks (``tests/rig/hil/test_can_internals.py`` fails on any).
"""

__all__ = [
    "MF4_DTYPES",
    "PRIVATES",
    "asammdf_loaded",
    "close_container",
    "kvaser_canlib_loaded",
    "mf4_batches",
    "mf4_document",
    "mf4_start_time",
    "missing",
    "plain_virtual",
    "set_mf4_start",
    "udp_socket",
    "virtual_bus",
    "virtual_send",
    "waiting_frames",
]

import importlib
import importlib.util
import io
import socket
import time
from collections import deque
from collections.abc import Callable
from datetime import datetime
from typing import Any

import can
import numpy as np
from can.interfaces.virtual import VirtualBus
from can.io import mf4
from can.typechecking import Channel

# The names, as python-can 4.x spells them. Tests replace one with a name python-can
# does not have to see the public path taken instead.
VIRTUAL_ATTRS = (  # a VirtualBus's: what `virtual_send` and `Port.recv` read
    "channel",  # the channel's list of queues, one per bus
    "channel_id",
    "queue",  # this bus's queue.Queue (its deque: ``queue.queue``)
    "receive_own_messages",
    "preserve_timestamps",
    "_open",
)
BLF_FLUSH = "_flush"  # BLFWriter: compress and write the open container
MF4_ATTRS = ("_mdf", "_start_time")  # MF4Writer: asammdf's document, the times' origin
MF4_DTYPE_NAMES = ("STD_DTYPE", "ERR_DTYPE", "RTR_DTYPE")  # can.io.mf4: the records' types
MF4_ASAMMDF = "asammdf"  # can.io.mf4: asammdf as python-can imported it (None: absent)
UDP_ATTRS = (
    "_multicast",
    "_socket",
)  # UdpMulticastBus: its GeneralPurposeUdpMulticastBus, its socket
KVASER_MODULE = "can.interfaces.kvaser.canlib"
KVASER_CANLIB = "__canlib"  # that module's CANlib handle (None: the library did not load)

PRIVATES = (
    *(f"can.interfaces.virtual.VirtualBus().{a}" for a in VIRTUAL_ATTRS),
    "can.interfaces.virtual.VirtualBus().queue.queue",
    f"can.BLFWriter.{BLF_FLUSH}",
    *(f"can.MF4Writer().{a}" for a in MF4_ATTRS),
    *(f"can.io.mf4.{n}" for n in MF4_DTYPE_NAMES),
    f"can.io.mf4.{MF4_ASAMMDF}",
    f"{KVASER_MODULE}.{KVASER_CANLIB}",
)

# python-can's own send and recv: a class patched since import is asked, always.
_VIRTUAL_SEND, _BUS_RECV = VirtualBus.send, VirtualBus.recv
_ABSENT = object()


def _dtypes() -> tuple[np.dtype[Any], ...] | None:
    found = tuple(getattr(mf4, n, None) for n in MF4_DTYPE_NAMES)
    return None if any(d is None for d in found) else found  # type: ignore[return-value]


MF4_DTYPES = _dtypes()  # python-can's records of data, error and remote frames, or None


# -- the virtual bus -------------------------------------------------------------------------


def virtual_bus(bus: can.BusABC) -> VirtualBus | None:
    """``bus`` if it is python-can's own VirtualBus with every internal the fast path
    reads (`VIRTUAL_ATTRS`, a queue holding a deque), else None: ask it through its own
    ``send`` and ``recv``."""
    if type(bus) is not VirtualBus or not all(hasattr(bus, a) for a in VIRTUAL_ATTRS):
        return None
    q = bus.queue
    if not isinstance(getattr(q, "queue", None), deque) or not hasattr(q, "maxsize"):
        return None
    return bus


def waiting_frames(bus: VirtualBus) -> tuple[deque[can.Message], bool]:
    """The frames waiting in ``bus``'s queue (a `virtual_bus`), and whether taking one
    with ``popleft`` is what the queue's ``get`` does (an unbounded queue: no sender can
    be waiting for room in it)."""
    return bus.queue.queue, bus.queue.maxsize == 0


def plain_virtual(bus: can.BusABC) -> bool:
    """An open virtual bus whose send and recv are python-can's own: one that a test or
    a user has wrapped or patched (a send that fails, a spy) is asked, always."""
    d = bus.__dict__
    return (
        bus._open  # type: ignore[attr-defined]
        and "send" not in d
        and "recv" not in d
        and VirtualBus.send is _VIRTUAL_SEND
        and VirtualBus.recv is _BUS_RECV
    )


def virtual_send(
    bus: VirtualBus,
    msg: can.Message,
    copy: Callable[[int, bytes | bytearray, float, Channel | None], can.Message],
) -> None:
    """``VirtualBus.send(msg)``: every other queue on its channel gets a copy stamped as
    python-can stamps it, made by ``copy(can_id, data, timestamp, channel)`` instead of
    ``copy.deepcopy``.

    A frame through python-can's virtual bus costs ~3.6 us sent and received, three a
    tick; ~1.4 us this way (`Port.recv` takes it from the queue as its ``get`` does).
    The queues' own ``put`` keeps their lock, a bounded queue's wait and the wake-up of
    a receiver waiting in another thread.
    """
    ts = msg.timestamp if bus.preserve_timestamps else time.time()
    own = bus.queue
    for q in bus.channel:
        if q is own and not bus.receive_own_messages:
            continue
        rx = copy(msg.arbitration_id, msg.data, ts, bus.channel_id)
        rx.is_rx = q is not own
        q.put(rx)


# -- the log writers -------------------------------------------------------------------------


def close_container(writer: can.Listener) -> None:
    """Close a BLFWriter's open container, so the file holds every frame so far. Other
    writers hold no container. A python-can whose BLFWriter lacks ``_flush`` writes a
    container when it fills and the last one at ``stop``: the same frames, later."""
    if isinstance(writer, can.BLFWriter):
        flush = getattr(writer, BLF_FLUSH, None)
        if callable(flush):
            flush()


def mf4_batches(writer: can.MF4Writer) -> bool:
    """Whether ``writer`` (built) and python-can's MF4 module have what a batch needs:
    asammdf's document, the times' origin and the records' dtypes. False: feed it one
    frame at a time through its own ``on_message_received``."""
    return MF4_DTYPES is not None and all(hasattr(writer, a) for a in MF4_ATTRS)


def mf4_document(writer: can.MF4Writer) -> Any:
    """asammdf's ``MDF4`` the writer extends (a `mf4_batches` writer)."""
    return getattr(writer, MF4_ATTRS[0])


def mf4_start_time(writer: can.MF4Writer) -> float:
    """The time the writer's stored times count from, s since the epoch."""
    return float(getattr(writer, MF4_ATTRS[1]))


def set_mf4_start(writer: can.MF4Writer, t: float) -> None:
    """Count the writer's times from ``t`` (s since the epoch), in the file's header too."""
    setattr(writer, MF4_ATTRS[1], t)
    mf4_document(writer).header.start_time = datetime.fromtimestamp(t)


def asammdf_loaded() -> bool:
    """Whether python-can's MF4 support has asammdf (python-can's own import decides, as
    its writer and reader do; without that attribute, whether asammdf is installed)."""
    found = getattr(mf4, MF4_ASAMMDF, _ABSENT)
    if found is _ABSENT:
        return importlib.util.find_spec("asammdf") is not None
    return found is not None


# -- udp_multicast -----------------------------------------------------------------------------


def udp_socket(bus: can.BusABC) -> socket.socket | None:
    """The socket of python-can's udp_multicast bus ``bus``, or None (another bus, or a
    python-can that keeps it elsewhere: the kernel's default buffer then)."""
    sock = getattr(getattr(bus, UDP_ATTRS[0], None), UDP_ATTRS[1], None)
    return sock if isinstance(sock, socket.socket) else None


# -- the drivers -----------------------------------------------------------------------------


def kvaser_canlib_loaded() -> bool | None:
    """Whether python-can's kvaser module loaded Kvaser's CANlib; None when that module
    keeps no handle to tell (python-can's own error then comes from the constructor)."""
    canlib = importlib.import_module(KVASER_MODULE)
    found = getattr(canlib, KVASER_CANLIB, _ABSENT)
    return None if found is _ABSENT else found is not None


# -- the check -------------------------------------------------------------------------------


def _mf4_missing() -> list[str]:
    if not asammdf_loaded():
        return []  # no MF4 here at all: nothing of it is relied on
    writer = can.MF4Writer(io.BytesIO())
    try:
        return [f"can.MF4Writer().{a}" for a in MF4_ATTRS if not hasattr(writer, a)]
    finally:
        writer.stop()


def missing() -> list[str]:
    """The names of `PRIVATES` the installed python-can lacks (builds a virtual bus, and
    an MF4 writer in memory when asammdf is there, to look at their attributes)."""
    out: list[str] = []
    bus = VirtualBus(channel="rig-hil-can-internals-probe")
    try:
        out += [
            f"can.interfaces.virtual.VirtualBus().{a}" for a in VIRTUAL_ATTRS if not hasattr(bus, a)
        ]
        if not isinstance(getattr(getattr(bus, "queue", None), "queue", None), deque):
            out.append("can.interfaces.virtual.VirtualBus().queue.queue")
    finally:
        bus.shutdown()
    if not callable(getattr(can.BLFWriter, BLF_FLUSH, None)):
        out.append(f"can.BLFWriter.{BLF_FLUSH}")
    out += _mf4_missing()
    out += [f"can.io.mf4.{n}" for n in MF4_DTYPE_NAMES if getattr(mf4, n, None) is None]
    if not hasattr(mf4, MF4_ASAMMDF):
        out.append(f"can.io.mf4.{MF4_ASAMMDF}")
    if not hasattr(importlib.import_module(KVASER_MODULE), KVASER_CANLIB):
        out.append(f"{KVASER_MODULE}.{KVASER_CANLIB}")
    return out
