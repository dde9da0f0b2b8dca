"""rig.hil.can_internals: every python-can internal the rig relies on is there, and each
fast path without its internal falls back to python-can's public API, with the same frames.

Taking an internal away is done by giving the module a name python-can does not have
(what an installed python-can without it looks like to the accessors): deleting the
attribute itself would break python-can's own code that uses it.
"""

import itertools
import socket
import threading
from pathlib import Path

import can
import pytest

from firmware_model.fw_node import FirmwareNode
from firmware_model.params import PAPER_PARAMS
from firmware_model.smc_q15 import smc_init_q15
from rig.hil import can_internals
from rig.hil.bus_errors import BusOpenError
from rig.hil.buses import UDP_RCVBUF, open_bus
from rig.hil.loops import BothNodes, lockstep_both
from rig.hil.plant_node import PlantNode
from rig.hil.port import Port
from rig.hil.recorder import Recorder
from rig.plant.simulator import PlantSim

_channels = itertools.count()


def test_the_installed_python_can_has_every_internal_the_rig_relies_on():
    assert can_internals.missing() == []


def test_every_missing_internal_is_named(monkeypatch):
    monkeypatch.setattr(can_internals, "VIRTUAL_ATTRS", (*can_internals.VIRTUAL_ATTRS, "_gone"))
    monkeypatch.setattr(can_internals, "BLF_FLUSH", "_flush_gone")
    monkeypatch.setattr(can_internals, "MF4_ATTRS", ("_mdf", "_start_gone"))
    monkeypatch.setattr(can_internals, "MF4_DTYPE_NAMES", ("STD_DTYPE", "ERR_GONE", "RTR_DTYPE"))
    monkeypatch.setattr(can_internals, "MF4_ASAMMDF", "asammdf_gone")
    monkeypatch.setattr(can_internals, "KVASER_CANLIB", "__canlib_gone")
    mf4 = ["can.MF4Writer()._start_gone"] if can_internals.asammdf_loaded() else []
    assert can_internals.missing() == [
        "can.interfaces.virtual.VirtualBus()._gone",
        "can.BLFWriter._flush_gone",
        *mf4,
        "can.io.mf4.ERR_GONE",
        "can.io.mf4.asammdf_gone",
        "can.interfaces.kvaser.canlib.__canlib_gone",
    ]


class _Log(can.Listener):
    def __init__(self) -> None:
        self.frames: list[tuple[int, bytes, bool]] = []

    def on_message_received(self, msg: can.Message) -> None:
        self.frames.append((msg.arbitration_id, bytes(msg.data), msg.is_rx))


def _lockstep(n_ticks: int) -> tuple[Recorder, _Log, _Log, bool]:
    """The one-process lock-step run on python-can's virtual bus: its trace, both logs,
    and whether the Ports took the fast path."""
    channel = f"test-can-internals-{next(_channels)}"
    plant = PlantNode(PlantSim())
    fw = FirmwareNode(smc_init_q15(PAPER_PARAMS))
    plog, flog = _Log(), _Log()
    with (
        can.Bus(interface="virtual", channel=channel) as a,
        can.Bus(interface="virtual", channel=channel) as b,
    ):
        pport, fport = Port(a, plog, channel), Port(b, flog, channel)
        rec = Recorder()
        lockstep_both(BothNodes(plant, fw, pport, fport, rec), n_ticks, threading.Event())
        fast = pport._virtual is not None and fport._virtual is not None
    return rec, plog, flog, fast


def test_without_the_virtual_bus_internals_a_port_asks_the_bus_for_the_same_frames(monkeypatch):
    ref, plog, flog, fast = _lockstep(300)
    assert fast
    monkeypatch.setattr(can_internals, "VIRTUAL_ATTRS", (*can_internals.VIRTUAL_ATTRS, "_gone"))
    sent: list[int] = []
    send = can.interfaces.virtual.VirtualBus.send

    def counting_send(bus: can.BusABC, msg: can.Message, timeout: float | None = None) -> None:
        sent.append(msg.arbitration_id)
        send(bus, msg, timeout)

    monkeypatch.setattr(can.interfaces.virtual.VirtualBus, "send", counting_send)
    rec, plog2, flog2, fast = _lockstep(300)
    assert not fast and 2 * len(sent) == len(plog2.frames) + len(flog2.frames)
    assert rec.x == ref.x and rec.raw == ref.raw
    assert plog2.frames == plog.frames and flog2.frames == flog.frames


def _write_blf(path, monkeypatch_name: str | None, monkeypatch) -> int:
    """Write 600 frames to a BLF file, closing the container every 100; the file's size
    after the first close."""
    if monkeypatch_name is not None:
        monkeypatch.setattr(can_internals, "BLF_FLUSH", monkeypatch_name)
    w = can.BLFWriter(str(path))
    size = -1
    for i in range(600):
        w.on_message_received(
            can.Message(timestamp=i * 1e-3, arbitration_id=0x100 + i % 3, data=bytes([i % 256] * 8))
        )
        if i % 100 == 99:
            can_internals.close_container(w)
            if size < 0:
                w.file.flush()
                size = path.stat().st_size
    w.stop()
    return size


def test_without_blfs_flush_the_log_holds_the_same_frames(tmp_path, monkeypatch):
    fast, plain = tmp_path / "fast.blf", tmp_path / "plain.blf"
    written = _write_blf(fast, None, monkeypatch)
    held = _write_blf(plain, "_flush_gone", monkeypatch)
    assert written > held  # the private closes the container: its frames reach the file
    want, got = list(can.LogReader(str(fast))), list(can.LogReader(str(plain)))
    assert len(got) == 600
    assert all(g.equals(w, timestamp_delta=1e-6) for g, w in zip(got, want, strict=True))


def test_without_kvasers_canlib_handle_a_missing_library_is_still_one_line(monkeypatch):
    if can_internals.kvaser_canlib_loaded():
        pytest.skip("Kvaser's CANlib is installed here")
    with pytest.raises(BusOpenError, match=r"driver library not found.*Kvaser's CANlib"):
        open_bus("kvaser", "0", None)
    monkeypatch.setattr(can_internals, "KVASER_CANLIB", "__canlib_gone")
    assert can_internals.kvaser_canlib_loaded() is None  # cannot tell: python-can says
    with pytest.raises(BusOpenError, match=r"driver library not found.*Kvaser's CANlib"):
        open_bus("kvaser", "0", None)


def test_without_the_asammdf_attribute_the_installed_package_decides(monkeypatch):
    import importlib.util

    installed = importlib.util.find_spec("asammdf") is not None
    assert can_internals.asammdf_loaded() is installed
    monkeypatch.setattr(can_internals, "MF4_ASAMMDF", "asammdf_gone")
    assert can_internals.asammdf_loaded() is installed


def test_a_udp_multicast_bus_gets_a_wide_receive_buffer(udp_port):
    """A loaded process pausing a few tens of ms must not lose frames (an XCP command
    lost hangs pyxcp while DTOs flow): the socket holds ~4 MB, not the kernel's ~200 kB."""
    cap = int(Path("/proc/sys/net/core/rmem_max").read_text())
    default = int(Path("/proc/sys/net/core/rmem_default").read_text())
    if min(cap, UDP_RCVBUF) <= default:
        pytest.skip(f"net.core.rmem_max {cap} allows no wider buffer than the default")
    bus = open_bus("udp_multicast", "239.74.163.60", None, {"port": int(udp_port)})
    try:
        sock = can_internals.udp_socket(bus.inner)
        assert sock is not None
        # Linux doubles the size asked for (its bookkeeping) and reports the doubled one.
        assert sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) >= min(cap, UDP_RCVBUF)
    finally:
        bus.shutdown()
