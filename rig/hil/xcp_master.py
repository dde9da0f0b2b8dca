"""The rig's own XCP-on-CAN master: calibration and DAQ in lock-step, deterministic.

The plant side runs it (`rig.hil.loops`): at start, after the START handshake, it
CONNECTs and UNLOCKs (the slave answers in any state); for a scheduled calibration at
tick n it sends the gain set's CTOs (SET_MTA and DOWNLOADs over the working page, then
the commit byte) before tick n's end-of-tick marker and waits for each response, so
tick n's step runs on the new set whatever the firmware's speed (the lock-step
protocol's rule, docs/wire.md); with ``--daq`` it sets up one DAQ list on event 0
(the control tick) and `DaqRecorder` decodes its DTOs.

The slave's side of every command is the XCP standard's (ASAM MCD-1 XCP, as pyxcp
and XcpLite speak it): CTO and DTO of 8 bytes on classic CAN, Intel byte order,
identification field ABSOLUTE (the ODT's PID first), addresses with extension 0. The
memory map is `firmware_model.xcp_map`; the key function `firmware_model.xcp_key`.
"""

__all__ = [
    "Cmd",
    "DaqLayout",
    "DaqRecorder",
    "Transport",
    "XcpError",
    "XcpMaster",
    "daq_layout",
    "gain_writes",
    "is_xcp",
]

import enum
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import can

from firmware_model import xcp
from firmware_model.params import SmcParams
from firmware_model.smc_q15 import smc_init_q15
from firmware_model.xcp_key import RESOURCE_CAL_PAG, RESOURCE_DAQ, seed_n_key
from firmware_model.xcp_map import (
    CAL_COMMIT,
    CAL_FIELDS,
    COMMIT_REQUEST,
    CTYPES,
    DAQ_EVENT_TICK,
    MAX_ODT_ENTRY_SIZE,
    XCP_CMD_ID,
    XCP_RES_ID,
    Measurement,
    measurement,
)
from rig.hil.lockstep_protocol import is_xcp

MAX_CTO = xcp.MAX_CTO  # bytes, classic CAN
DOWNLOAD_MAX = MAX_CTO - 2  # a DOWNLOAD's data bytes: command, count, data
PID_RES = xcp.PID_RES
PID_ERR = xcp.PID_ERR
DAQ_LIST = 0  # the master's one dynamic DAQ list
# XCP error codes by the standard's names, as the slave defines them.
ERR_NAMES = {getattr(xcp, n): n for n in xcp.__all__ if n.startswith("ERR_")}


class Cmd(enum.IntEnum):
    """The commands the master sends (the slave's codes, the standard's)."""

    CONNECT = xcp.CMD_CONNECT
    DISCONNECT = xcp.CMD_DISCONNECT
    GET_SEED = xcp.CMD_GET_SEED
    UNLOCK = xcp.CMD_UNLOCK
    SET_MTA = xcp.CMD_SET_MTA
    SHORT_UPLOAD = xcp.CMD_SHORT_UPLOAD
    DOWNLOAD = xcp.CMD_DOWNLOAD
    SET_DAQ_PTR = xcp.CMD_SET_DAQ_PTR
    WRITE_DAQ = xcp.CMD_WRITE_DAQ
    SET_DAQ_LIST_MODE = xcp.CMD_SET_DAQ_LIST_MODE
    START_STOP_DAQ_LIST = xcp.CMD_START_STOP_DAQ_LIST
    START_STOP_SYNCH = xcp.CMD_START_STOP_SYNCH
    FREE_DAQ = xcp.CMD_FREE_DAQ
    ALLOC_DAQ = xcp.CMD_ALLOC_DAQ
    ALLOC_ODT = xcp.CMD_ALLOC_ODT
    ALLOC_ODT_ENTRY = xcp.CMD_ALLOC_ODT_ENTRY


class XcpError(RuntimeError):
    """The slave refused a command, or did not answer: one line naming the command."""


@dataclass
class Transport:
    """How the master reaches the slave from the plant's side.

    ``send(can_id, data)`` puts a CTO on the bus; ``recv(timeout)`` takes the next frame
    (None: none within ``timeout`` s); ``other(msg)`` gets every frame that is not the
    awaited response (the plant's, the DTOs); ``pump()`` lets a firmware in this
    process take what was sent and answer (across processes: nothing to do).
    """

    send: Callable[[int, bytes], None]
    recv: Callable[[float], can.Message | None]
    other: Callable[[can.Message], None]
    pump: Callable[[], None] = lambda: None
    timeout_s: float = 2.0


def _u32(v: int) -> bytes:
    return struct.pack("<I", v)


def gain_writes(params: SmcParams) -> list[tuple[int, bytes]]:
    """The calibration page's writes for a gain set: ``(address, bytes)`` runs of
    contiguous whole fields (no padding), each at most one DOWNLOAD's data, in address
    order; the raw values are `smc_init_q15`'s, the firmware's own derivation."""
    s = smc_init_q15(params)
    runs: list[tuple[int, bytes]] = []
    for f in CAL_FIELDS:
        link = s.link1 if f.link == 1 else s.link2
        c = CTYPES[f.spec.ctype]
        raw = int(getattr(link, f.spec.field)).to_bytes(c.size, "little", signed=c.signed)
        if runs and runs[-1][0] + len(runs[-1][1]) == f.address:
            start, data = runs[-1]
            if len(data) + len(raw) <= DOWNLOAD_MAX:
                runs[-1] = (start, data + raw)
                continue
        runs.append((f.address, raw))
    return runs


@dataclass(frozen=True)
class DaqLayout:
    """One DAQ list on event 0: its ODTs, each a tuple of measurements that fill at most
    the 7 data bytes of a DTO."""

    odts: tuple[tuple[Measurement, ...], ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(m.name for odt in self.odts for m in odt)

    @property
    def dtos_per_tick(self) -> int:
        return len(self.odts)


def daq_layout(names: Sequence[str]) -> DaqLayout:
    """The named measurements packed into as few ODTs as first-fit decreasing finds (the
    larger first, each into the first ODT with room; ties in the order given), so a
    tick sends as few DTOs as it can. KeyError: no such measurement."""
    odts: list[list[Measurement]] = []
    used: list[int] = []
    by_size = sorted((measurement(n) for n in names), key=lambda m: -CTYPES[m.ctype].size)
    for m in by_size:
        size = CTYPES[m.ctype].size
        i = next((i for i, u in enumerate(used) if u + size <= MAX_ODT_ENTRY_SIZE), len(used))
        if i == len(used):
            odts.append([])
            used.append(0)
        odts[i].append(m)
        used[i] += size
    return DaqLayout(tuple(tuple(o) for o in odts))


@dataclass
class DaqRecorder:
    """The DTOs of the master's DAQ list, decoded into one sample a tick: raw values by
    measurement. A sample is complete when its last ODT came; ODT 0 starts one."""

    layout: DaqLayout
    first_pid: int = 0
    samples: list[tuple[int, ...]] = field(default_factory=list)
    dtos: int = 0  # DTOs taken
    broken: int = 0  # samples begun but not completed (a lost DTO)
    _part: list[int] | None = None
    _next_odt: int = 0

    def take(self, msg: can.Message) -> None:
        """One DTO of the list (others are not this list's: ignored)."""
        data = bytes(msg.data)
        n = self.layout.dtos_per_tick
        odt = data[0] - self.first_pid if data else -1
        if not 0 <= odt < n:
            return
        self.dtos += 1
        if odt == 0:
            self.broken += self._part is not None
            self._part = []
        elif self._part is None or odt != self._next_odt:
            self.broken += self._part is not None
            self._part = None
            return
        self._part.extend(_decode_odt(self.layout.odts[odt], data[1:]))
        self._next_odt = odt + 1
        if self._next_odt == n:
            self.samples.append(tuple(self._part))
            self._part = None


def _decode_odt(odt: tuple[Measurement, ...], data: bytes) -> list[int]:
    out = []
    at = 0
    for m in odt:
        c = CTYPES[m.ctype]
        out.append(int.from_bytes(data[at : at + c.size], "little", signed=c.signed))
        at += c.size
    return out


class XcpMaster:
    """An XCP session with the firmware's slave over ``transport`` (`Transport`).

    Every request waits for its response (positive or an error packet) before the next
    goes out: the standard's standard communication mode, and what makes a lock-step
    calibration land before the tick's marker.
    """

    def __init__(self, transport: Transport) -> None:
        self.t = transport
        self.ctos = 0  # commands sent
        self.commits = 0  # gain sets committed

    def request(self, cto: bytes) -> bytes:
        """Send one CTO and return its positive response (8 bytes); XcpError on an
        error packet or no answer within the transport's timeout."""
        self.t.send(XCP_CMD_ID, cto)
        self.ctos += 1
        deadline = time.monotonic() + self.t.timeout_s
        while True:
            self.t.pump()
            msg = self.t.recv(min(max(deadline - time.monotonic(), 0.0), 0.05))
            if msg is None:
                if time.monotonic() >= deadline:
                    raise XcpError(
                        f"XCP {_name(cto)}: no response within {self.t.timeout_s:g} s; is the "
                        "firmware one with the XCP slave (firmware_model.xcp)?"
                    )
                continue
            if msg.arbitration_id != XCP_RES_ID or msg.is_extended_id:
                self.t.other(msg)
                continue
            data = bytes(msg.data)
            if data[:1] == bytes([PID_ERR]):
                code = data[1] if len(data) > 1 else -1
                raise XcpError(f"XCP {_name(cto)}: the slave answered {_err(code)}")
            if data[:1] == bytes([PID_RES]):
                return data.ljust(MAX_CTO, b"\0")
            self.t.other(msg)  # an event or service packet: not the answer

    # -- session -----------------------------------------------------------------------

    def connect(self, resources: Sequence[int] = (RESOURCE_CAL_PAG, RESOURCE_DAQ)) -> None:
        """CONNECT (normal mode), then unlock each of ``resources`` that is locked."""
        self.request(bytes([Cmd.CONNECT, 0]))
        for resource in resources:
            self.unlock(resource)

    def unlock(self, resource: int) -> None:
        """GET_SEED and UNLOCK with the firmware's key function (a seed of length 0: the
        resource is not locked)."""
        res = self.request(bytes([Cmd.GET_SEED, 0, resource]))
        n = res[1]
        if n == 0:
            return
        seed = res[2 : 2 + n]
        if len(seed) != n:
            raise XcpError(f"XCP GET_SEED: a seed of {n} bytes needs more than one response")
        key = seed_n_key(resource, seed)
        self.request(bytes([Cmd.UNLOCK, len(key), *key]))

    def disconnect(self) -> None:
        self.request(bytes([Cmd.DISCONNECT]))

    # -- memory ------------------------------------------------------------------------

    def set_mta(self, address: int) -> None:
        self.request(bytes([Cmd.SET_MTA, 0, 0, 0]) + _u32(address))

    def download(self, address: int, data: bytes) -> None:
        """SET_MTA and one DOWNLOAD (at most `DOWNLOAD_MAX` bytes)."""
        self.set_mta(address)
        self.request(bytes([Cmd.DOWNLOAD, len(data)]) + data)

    def short_upload(self, address: int, n: int) -> bytes:
        res = self.request(bytes([Cmd.SHORT_UPLOAD, n, 0, 0]) + _u32(address))
        return res[1 : 1 + n]

    def calibrate(self, params: SmcParams) -> None:
        """Download the whole gain set of ``params`` to the working page and commit it:
        the firmware takes it, whole, at its next tick boundary."""
        for address, data in gain_writes(params):
            self.download(address, data)
        self.download(CAL_COMMIT, bytes([COMMIT_REQUEST]))
        self.commits += 1

    # -- DAQ ---------------------------------------------------------------------------

    def setup_daq(self, layout: DaqLayout) -> DaqRecorder:
        """Allocate one dynamic DAQ list on event 0 with ``layout``'s ODTs, select it
        and start it (START_STOP_SYNCH): its DTOs flow from the next tick on."""
        self.request(bytes([Cmd.FREE_DAQ]))
        self.request(bytes([Cmd.ALLOC_DAQ, 0]) + struct.pack("<H", 1))
        self.request(bytes([Cmd.ALLOC_ODT, 0]) + struct.pack("<HB", DAQ_LIST, len(layout.odts)))
        for i, odt in enumerate(layout.odts):
            self.request(
                bytes([Cmd.ALLOC_ODT_ENTRY, 0]) + struct.pack("<HBB", DAQ_LIST, i, len(odt))
            )
        for i, odt in enumerate(layout.odts):
            self.request(bytes([Cmd.SET_DAQ_PTR, 0]) + struct.pack("<HBB", DAQ_LIST, i, 0))
            for m in odt:
                size = CTYPES[m.ctype].size
                self.request(bytes([Cmd.WRITE_DAQ, 0xFF, size, 0]) + _u32(m.address))
        mode = 0x00  # no timestamp, no alternating, direction DAQ
        self.request(
            bytes([Cmd.SET_DAQ_LIST_MODE, mode])
            + struct.pack("<HHBB", DAQ_LIST, DAQ_EVENT_TICK, 1, 0)
        )
        res = self.request(bytes([Cmd.START_STOP_DAQ_LIST, 2]) + struct.pack("<H", DAQ_LIST))
        self.request(bytes([Cmd.START_STOP_SYNCH, 1]))
        return DaqRecorder(layout, first_pid=res[1])

    def stop_daq(self) -> None:
        self.request(bytes([Cmd.START_STOP_SYNCH, 0]))


def _name(cto: bytes) -> str:
    try:
        return Cmd(cto[0]).name
    except ValueError:
        return f"0x{cto[0]:02X}"


def _err(code: int) -> str:
    return ERR_NAMES.get(code, f"error 0x{code:02X}")


class PlantXcp:
    """The plant side's XCP work in a lock-step run: the session at the start, each
    scheduled gain set before its tick's end-of-tick marker, the DTOs into the recorder,
    and at the end the last tick's DTOs, DAQ stopped and DISCONNECT.

    ``calibrations``: ``(tick, params)`` (`rig.hil.config.RunConfig.calibrations`);
    ``measure``: the DAQ list's measurements (none: no DAQ).
    """

    def __init__(
        self, calibrations: Sequence[tuple[int, SmcParams]], measure: Sequence[str]
    ) -> None:
        self.calibrations = dict(calibrations)
        self.layout = daq_layout(measure) if measure else None
        self.master: XcpMaster | None = None
        self.recorder: DaqRecorder | None = None
        self.ticks = 0  # ticks the DAQ list ran for (the samples expected)
        self.close_error: str | None = None  # real time: the command left unanswered

    def open(self, transport: Transport) -> None:
        """CONNECT, unlock, and start the DAQ list: before tick 0's marker."""
        self.master = XcpMaster(transport)
        self.master.connect()
        if self.layout is not None:
            self.recorder = self.master.setup_daq(self.layout)

    def before_marker(self, n: int) -> None:
        """Tick n's CTOs, each answered, before its marker: the gain set it runs on."""
        params = self.calibrations.get(n)
        if params is not None and self.master is not None:
            self.master.calibrate(params)
        self.ticks = n + 1

    def take(self, msg: can.Message) -> None:
        """A frame on an XCP ID outside a request: a DTO, or a stray response."""
        if self.recorder is not None and msg.arbitration_id != XCP_RES_ID:
            self.recorder.take(msg)

    def close(self, wait_s: float, strict: bool = True) -> None:
        """Wait up to ``wait_s`` for the DTOs of the ticks run, stop DAQ, DISCONNECT.

        ``strict``: a command unanswered raises XcpError (lock-step: nothing is lost);
        else (real time, where a busy host's bus may lose a frame) the run stands and
        `close_error` says which command went unanswered."""
        if self.master is None:
            return
        try:
            self._close(wait_s)
        except XcpError as e:
            if strict:
                raise
            self.close_error = str(e)

    def _close(self, wait_s: float) -> None:
        assert self.master is not None
        rec, t = self.recorder, self.master.t
        deadline = time.monotonic() + wait_s
        while rec is not None and len(rec.samples) < self.ticks:
            t.pump()
            msg = t.recv(min(max(deadline - time.monotonic(), 0.0), 0.05))
            if msg is not None:
                t.other(msg)
            elif time.monotonic() >= deadline:
                break
        if rec is not None:
            self.master.stop_daq()
        self.master.disconnect()
