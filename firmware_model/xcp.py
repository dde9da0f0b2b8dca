"""XCP-on-CAN slave of the firmware: Python twin of ``c/xcp.c``.

Bus-free and clock-free, as the rest of the firmware: a command (CTO) in, its
response out (``xcp_on_cto``); at a tick boundary a committed calibration set into
the controller (``xcp_take``); after the tick its values onto the measurement page
(``xcp_meas_put``, called by ``fw_node``) and the DTOs of the running DAQ lists out
(``xcp_event``). The memory map, the CAN IDs and the commit point are
`firmware_model.xcp_map`'s; the key function `firmware_model.xcp_key`'s.

Protocol (ASAM XCP 1.x on CAN, MAX_CTO = MAX_DTO = 8, Intel byte order, byte
granularity, address extension 0 only):

* DISCONNECTED: every frame but CONNECT is ignored (no response), as the standard
  says. CONNECT (any time) starts a fresh session: CAL/PAG and DAQ locked, MTA 0,
  XCP page 0, DAQ lists freed, a staged calibration page discarded.
* Commands: CONNECT, DISCONNECT, GET_STATUS, SYNCH, GET_COMM_MODE_INFO, GET_ID,
  GET_SEED, UNLOCK, SET_MTA, UPLOAD, SHORT_UPLOAD, DOWNLOAD, BUILD_CHECKSUM
  (XCP_CRC_32), SET_CAL_PAGE, GET_CAL_PAGE, FREE_DAQ, ALLOC_DAQ, ALLOC_ODT,
  ALLOC_ODT_ENTRY, SET_DAQ_PTR, WRITE_DAQ, SET_DAQ_LIST_MODE, START_STOP_DAQ_LIST,
  START_STOP_SYNCH, GET_DAQ_PROCESSOR_INFO, GET_DAQ_RESOLUTION_INFO,
  GET_DAQ_EVENT_INFO, GET_DAQ_CLOCK. Any other code: ERR_CMD_UNKNOWN. A CTO shorter
  than its command's parameters: ERR_CMD_SYNTAX. A refused command changes nothing.
* Protection: DOWNLOAD, SET_CAL_PAGE and GET_CAL_PAGE need CAL/PAG unlocked; FREE_DAQ
  .. START_STOP_SYNCH need DAQ unlocked (else ERR_ACCESS_LOCKED); the GET_DAQ_*
  queries, UPLOAD and the session commands are open. GET_SEED (mode 0) hands out a
  fresh 4-byte seed for one locked resource (a seed of length 0 for one that is not);
  UNLOCK without a pending seed is ERR_SEQUENCE; a wrong key is ERR_ACCESS_LOCKED and
  drops the session (DISCONNECTED), so every try needs a CONNECT and a new seed.
* Memory: reads only inside the map's three areas (ERR_ACCESS_DENIED outside, or
  across an area's end); writes only to the calibration working page
  (ERR_WRITE_PROTECTED on the reference page, the measurement page and the ID
  strings, ERR_ACCESS_DENIED elsewhere), whole fields, range-checked: see
  `firmware_model.xcp_map` for the commit point.
* DAQ: dynamic, ``MAX_DAQ`` lists, event channel 0 (the control tick) only,
  prescaler 1, identification field ABSOLUTE (PID = the ODT's number over all
  lists), optional 4-byte timestamp in a list's first ODT (unit 1 ms, the slave's
  tick count). The ODTs of all lists are at most ``max_dto`` (a tick sends one DTO
  per ODT of every running list): ALLOC_ODT beyond is ERR_MEMORY_OVERFLOW.
  Allocation follows FREE_DAQ, ALLOC_DAQ, ALLOC_ODT, ALLOC_ODT_ENTRY (ERR_SEQUENCE
  otherwise).

Per-tick work (``xcp_take`` + ``xcp_event``) is bounded: a 41-byte page decode when a
set was committed, then at most ``max_dto`` (<= ``MAX_DTO_PER_TICK`` = 8) DTOs of at
most 7 entries and 7 bytes each; the measurement page's 35 stores only while a master
is connected.

Function ``X`` is C's ``X``, in the C's order. Python-side only: ``Xcp`` is built by
``xcp_init`` (the C fills a caller's ``xcp_t``).
"""

__all__ = [
    "CMD_ALLOC_DAQ",
    "CMD_ALLOC_ODT",
    "CMD_ALLOC_ODT_ENTRY",
    "CMD_BUILD_CHECKSUM",
    "CMD_CONNECT",
    "CMD_DISCONNECT",
    "CMD_DOWNLOAD",
    "CMD_FREE_DAQ",
    "CMD_GET_CAL_PAGE",
    "CMD_GET_COMM_MODE_INFO",
    "CMD_GET_DAQ_CLOCK",
    "CMD_GET_DAQ_EVENT_INFO",
    "CMD_GET_DAQ_PROCESSOR_INFO",
    "CMD_GET_DAQ_RESOLUTION_INFO",
    "CMD_GET_ID",
    "CMD_GET_SEED",
    "CMD_GET_STATUS",
    "CMD_SET_CAL_PAGE",
    "CMD_SET_DAQ_LIST_MODE",
    "CMD_SET_DAQ_PTR",
    "CMD_SET_MTA",
    "CMD_SHORT_UPLOAD",
    "CMD_START_STOP_DAQ_LIST",
    "CMD_START_STOP_SYNCH",
    "CMD_SYNCH",
    "CMD_TRANSPORT_LAYER",
    "CMD_UNLOCK",
    "CMD_UPLOAD",
    "CMD_WRITE_DAQ",
    "ERR_ACCESS_DENIED",
    "ERR_ACCESS_LOCKED",
    "ERR_CMD_BUSY",
    "ERR_CMD_SYNCH",
    "ERR_CMD_SYNTAX",
    "ERR_CMD_UNKNOWN",
    "ERR_DAQ_ACTIVE",
    "ERR_DAQ_CONFIG",
    "ERR_MEMORY_OVERFLOW",
    "ERR_MODE_NOT_VALID",
    "ERR_OUT_OF_RANGE",
    "ERR_PAGE_NOT_VALID",
    "ERR_SEGMENT_NOT_VALID",
    "ERR_SEQUENCE",
    "ERR_WRITE_PROTECTED",
    "ID_STRINGS",
    "PID_ERR",
    "PID_RES",
    "XCP_MAX_DTO_DEFAULT",
    "Xcp",
    "xcp_crc32",
    "xcp_event",
    "xcp_init",
    "xcp_meas_put",
    "xcp_on_cto",
    "xcp_owns",
    "xcp_take",
    "xcp_use_pages",
]

from collections.abc import Callable
from dataclasses import dataclass, field

from firmware_model import xcp_a2l_id
from firmware_model.smc_q15 import SmcLinkQ15, SmcQ15
from firmware_model.xcp_key import KEY_LEN, RESOURCE_CAL_PAG, RESOURCE_DAQ, SEED_LEN, xcp_key
from firmware_model.xcp_map import (
    CAL_BASE,
    CAL_COMMIT,
    CAL_SIZE,
    COMMIT_IDLE,
    COMMIT_REQUEST,
    CTYPES,
    ID_BASE,
    ID_SIZE,
    LINK_FIELDS,
    LINK_SIZE,
    MAX_DAQ,
    MAX_DTO_PER_TICK,
    MAX_ODT_ENTRIES,
    MAX_ODT_ENTRY_SIZE,
    MEAS_BASE,
    MEAS_SIZE,
    XCP_CMD_ID,
    XCP_DAQ_IDS,
    XCP_RES_ID,
)

U16 = 0xFFFF
U32 = 0xFFFFFFFF

PID_RES = 0xFF  # positive response
PID_ERR = 0xFE  # error packet

CMD_CONNECT = 0xFF
CMD_DISCONNECT = 0xFE
CMD_GET_STATUS = 0xFD
CMD_SYNCH = 0xFC
CMD_GET_COMM_MODE_INFO = 0xFB
CMD_GET_ID = 0xFA
CMD_GET_SEED = 0xF8
CMD_UNLOCK = 0xF7
CMD_SET_MTA = 0xF6
CMD_UPLOAD = 0xF5
CMD_SHORT_UPLOAD = 0xF4
CMD_BUILD_CHECKSUM = 0xF3
CMD_TRANSPORT_LAYER = 0xF2
CMD_DOWNLOAD = 0xF0
CMD_SET_CAL_PAGE = 0xEB
CMD_GET_CAL_PAGE = 0xEA
CMD_SET_DAQ_PTR = 0xE2
CMD_WRITE_DAQ = 0xE1
CMD_SET_DAQ_LIST_MODE = 0xE0
CMD_START_STOP_DAQ_LIST = 0xDE
CMD_START_STOP_SYNCH = 0xDD
CMD_GET_DAQ_CLOCK = 0xDC
CMD_GET_DAQ_PROCESSOR_INFO = 0xDA
CMD_GET_DAQ_RESOLUTION_INFO = 0xD9
CMD_GET_DAQ_EVENT_INFO = 0xD7
CMD_FREE_DAQ = 0xD6
CMD_ALLOC_DAQ = 0xD5
CMD_ALLOC_ODT = 0xD4
CMD_ALLOC_ODT_ENTRY = 0xD3

ERR_CMD_SYNCH = 0x00
ERR_CMD_BUSY = 0x10
ERR_DAQ_ACTIVE = 0x11
ERR_CMD_UNKNOWN = 0x20
ERR_CMD_SYNTAX = 0x21
ERR_OUT_OF_RANGE = 0x22
ERR_WRITE_PROTECTED = 0x23
ERR_ACCESS_DENIED = 0x24
ERR_ACCESS_LOCKED = 0x25
ERR_PAGE_NOT_VALID = 0x26
ERR_MODE_NOT_VALID = 0x27
ERR_SEGMENT_NOT_VALID = 0x28
ERR_SEQUENCE = 0x29
ERR_DAQ_CONFIG = 0x2A
ERR_MEMORY_OVERFLOW = 0x30

TL_GET_SLAVE_ID = 0xFF  # TRANSPORT_LAYER_CMD sub-commands of XCP on CAN
TL_GET_DAQ_ID = 0xFE

OK = 0x100  # internal: a handler succeeded (not an XCP code: errors are 0x00..0xFF)

XCP_MAX_DTO_DEFAULT = 4  # DTOs a tick may send unless configured: 4 x 8-byte frames
MAX_CTO = 8
PROTOCOL_VERSION = 1  # XCP protocol layer 1.x
TRANSPORT_VERSION = 1  # XCP on CAN 1.x
RESOURCES = RESOURCE_CAL_PAG | RESOURCE_DAQ  # what CONNECT reports and what is locked
COMM_MODE_BASIC = 0x80  # Intel, byte granularity, no block mode, GET_COMM_MODE_INFO has more
DRIVER_VERSION = 0x10  # GET_COMM_MODE_INFO: the slave's driver 1.0
CHECKSUM_CRC_32 = 0x09  # BUILD_CHECKSUM type XCP_CRC_32
SESSION_DAQ_RUNNING = 0x40  # GET_STATUS session status bit
DAQ_PROPERTIES = 0x21  # dynamic config, PID_OFF supported; no prescaler, no timestamps
DAQ_KEY_BYTE = 0x00  # identification field ABSOLUTE, one address extension, no optimisation
TIMESTAMP_MODE = 0x00  # no DTO timestamps (the measurement page's ticks is one)
EVENT_PROPERTIES = 0x84  # DAQ direction, consistency EVENT: a tick's DTOs are one sample
EVENT_CYCLE = 1  # event channel 0 runs every 1 ...
EVENT_UNIT = 6  # ... ms (EVENT_CHANNEL_TIME_UNIT_1MS)
EVENT_PRIORITY = 0xFF
MODE_PID_OFF = 0x20  # SET_DAQ_LIST_MODE: DTOs without PID, the list's own CAN ID tells
ODT_BYTES = 7  # data bytes of a DTO after its PID
ODT_BYTES_PID_OFF = 8  # ... without one
PAGE_ECU = 0x01  # SET_CAL_PAGE mode bits
PAGE_XCP = 0x02
PAGE_ALL = 0x80
N_PAGES = 2  # 0: RAM working page, 1: reference page (read-only)
SEED_INIT = 0x2545F491  # xorshift32 state at power-up: seeds are a fixed, deterministic stream

# DAQ allocation states: the order FREE_DAQ, ALLOC_DAQ, ALLOC_ODT, ALLOC_ODT_ENTRY.
ALLOC_FREE = 0
ALLOC_DAQ = 1
ALLOC_ODT = 2
ALLOC_ENTRY = 3

AREA_NONE = 0
AREA_CAL = 1
AREA_MEAS = 2
AREA_ID = 3

# GET_ID types answered (others have length 0), and the DAQ event's name: the ID area's
# strings, back to back from ID_BASE (each at a fixed offset: xcp_map.h's XCP_ID_*).
ID_TEXT = xcp_a2l_id.A2L_NAME + ".a2l crc32 " + f"{xcp_a2l_id.A2L_CRC32:08x}"  # type 0
ID_FILE = xcp_a2l_id.A2L_NAME  # type 1: the A2L's name without path and extension
ID_FILE_EXT = xcp_a2l_id.A2L_NAME + ".a2l"  # type 2: with the extension
ID_CRC = f"{xcp_a2l_id.A2L_CRC32:08x}"  # type 5 (EPK): the A2L's CRC-32
EVENT_NAME = "tick"  # event channel 0
ID_STRINGS = (ID_TEXT, ID_FILE, ID_FILE_EXT, ID_CRC, EVENT_NAME)


def _id_area() -> tuple[bytes, tuple[int, ...]]:
    blob = b""
    offsets = []
    for s in ID_STRINGS:
        offsets.append(len(blob))
        blob += s.encode("ascii")
    assert len(blob) <= ID_SIZE
    return blob + bytes(ID_SIZE - len(blob)), tuple(offsets)


ID_AREA, ID_OFFSETS = _id_area()
ID_TYPES = (0, 1, 2, 5)  # GET_ID types, in ID_STRINGS order; others: ERR_OUT_OF_RANGE


def _zeros(n: int) -> Callable[[], list[int]]:
    return lambda: [0] * n


@dataclass(slots=True)
class Xcp:
    """The slave's state (C: ``xcp_t``). Built by ``xcp_init``."""

    max_dto: int = 0  # uint8_t: most DTOs a tick may send, 1..MAX_DTO_PER_TICK
    connected: int = 0  # uint8_t
    locked: int = RESOURCES  # uint8_t: resource bits still locked
    seed_resource: int = 0  # uint8_t: the pending seed's resource, 0 when none
    xcp_page: int = 0  # uint8_t: the page UPLOAD reads and DOWNLOAD writes
    alloc: int = ALLOC_FREE  # uint8_t: the DAQ allocation's step
    n_daq: int = 0  # uint8_t: DAQ lists allocated
    n_odt: int = 0  # uint8_t: ODTs allocated, over all lists
    n_entry: int = 0  # uint8_t: ODT entries allocated, over all ODTs
    ptr_valid: int = 0  # uint8_t: SET_DAQ_PTR done and the entry not past its ODT
    ptr_daq: int = 0  # uint8_t
    ptr_odt: int = 0  # uint8_t: relative to its list
    ptr_entry: int = 0  # uint8_t: relative to its ODT
    res_len: int = 0  # uint8_t: 0 (no response) or 8
    seed_state: int = SEED_INIT  # uint32_t: xorshift32
    seed: int = 0  # uint32_t: the seed handed out
    mta: int = 0  # uint32_t: memory transfer address
    cal_commits: int = 0  # uint32_t: sets taken
    clock: int = 0  # uint32_t: event 0 cycles (ticks), the DAQ timestamp
    cal_work: bytearray = field(default_factory=bytearray)  # uint8_t *: page 0, 41 bytes
    cal_run: bytearray = field(default_factory=lambda: bytearray(CAL_SIZE))  # uint8_t[41]
    cal_ref: bytearray = field(default_factory=lambda: bytearray(CAL_SIZE))  # uint8_t[41]
    meas: bytearray = field(default_factory=bytearray)  # uint8_t *: the last tick's values
    daq_first_odt: list[int] = field(default_factory=_zeros(MAX_DAQ))  # uint8_t[4]
    daq_odt_count: list[int] = field(default_factory=_zeros(MAX_DAQ))  # uint8_t[4]
    daq_mode: list[int] = field(default_factory=_zeros(MAX_DAQ))  # uint8_t[4]
    daq_running: list[int] = field(default_factory=_zeros(MAX_DAQ))  # uint8_t[4]
    daq_selected: list[int] = field(default_factory=_zeros(MAX_DAQ))  # uint8_t[4]
    odt_first_entry: list[int] = field(default_factory=_zeros(MAX_DTO_PER_TICK))  # uint8_t[8]
    odt_entry_count: list[int] = field(default_factory=_zeros(MAX_DTO_PER_TICK))  # uint8_t[8]
    entry_size: list[int] = field(default_factory=_zeros(MAX_ODT_ENTRIES))  # uint8_t[56]
    entry_addr: list[int] = field(default_factory=_zeros(MAX_ODT_ENTRIES))  # uint32_t[56]
    res: bytearray = field(default_factory=lambda: bytearray(MAX_CTO))  # uint8_t[8]
    cal_work_ram: bytearray = field(default_factory=lambda: bytearray(CAL_SIZE))  # storage
    meas_ram: bytearray = field(default_factory=lambda: bytearray(MEAS_SIZE))  # storage


def _le_put(buf: bytearray, offset: int, value: int, size: int) -> None:
    """Store ``value`` little-endian in ``size`` bytes (two's complement: masked per byte)."""
    i = 0
    while i < size:
        buf[offset + i] = (value >> (8 * i)) & 0xFF
        i += 1


def _le_get(buf: bytes | bytearray, offset: int, size: int) -> int:
    """The unsigned little-endian value of ``size`` bytes."""
    v = 0  # uint32_t
    i = 0
    while i < size:
        v = v | (buf[offset + i] << (8 * i))
        i += 1
    return v


def _as_s16(v: int) -> int:
    """int16_t of a uint16_t, sign-extended explicitly (no cast, as in the C)."""
    return (v ^ 0x8000) - 0x8000


def _cal_link_put(page: bytearray, base: int, c: SmcLinkQ15) -> None:
    _le_put(page, base + 0, c.thd_fract, 2)
    _le_put(page, base + 2, c.thd_rshift, 1)
    _le_put(page, base + 4, c.ph_fract, 2)
    _le_put(page, base + 6, c.ph_rshift, 1)
    _le_put(page, base + 8, c.zeta_fract, 2)
    _le_put(page, base + 10, c.zeta_lshift, 1)
    _le_put(page, base + 11, c.zeta_rshift, 1)
    _le_put(page, base + 12, c.k_sw, 2)
    _le_put(page, base + 14, c.u_lim, 2)
    _le_put(page, base + 16, c.bl_fract, 2)
    _le_put(page, base + 18, c.bl_rshift, 1)


def _cal_link_get(page: bytearray, base: int, c: SmcLinkQ15) -> None:
    c.thd_fract = _as_s16(_le_get(page, base + 0, 2))
    c.thd_rshift = page[base + 2]
    c.ph_fract = _as_s16(_le_get(page, base + 4, 2))
    c.ph_rshift = page[base + 6]
    c.zeta_fract = _as_s16(_le_get(page, base + 8, 2))
    c.zeta_lshift = page[base + 10]
    c.zeta_rshift = page[base + 11]
    c.k_sw = _as_s16(_le_get(page, base + 12, 2))
    c.u_lim = _as_s16(_le_get(page, base + 14, 2))
    c.bl_fract = _as_s16(_le_get(page, base + 16, 2))
    c.bl_rshift = page[base + 18]


# The working page's fields as (offset in a link record, size, signed, raw min, raw max):
# xcp_map.LINK_FIELDS in the C's table form (xcp_map.h XCP_CAL_FIELDS_INIT).
_FIELDS = tuple(
    (f.offset, CTYPES[f.ctype].size, int(CTYPES[f.ctype].signed), f.raw_min, f.raw_max)
    for f in LINK_FIELDS
)
N_FIELDS = len(_FIELDS)


def _copy_page(dst: bytearray, src: bytearray) -> None:
    i = 0
    while i < CAL_SIZE:
        dst[i] = src[i]
        i += 1


def xcp_init(max_dto: int, smc: SmcQ15) -> Xcp:
    """A slave, disconnected and locked, whose reference and working pages hold ``smc``'s gains.

    ``max_dto``: the most DTOs a tick may send, 1..MAX_DTO_PER_TICK (the C returns -1
    outside; here ValueError).
    """
    if max_dto < 1 or max_dto > MAX_DTO_PER_TICK:
        raise ValueError(f"xcp_max_dto = {max_dto}: must be in 1..{MAX_DTO_PER_TICK}")
    x = Xcp()
    x.max_dto = max_dto
    x.cal_work = x.cal_work_ram
    x.meas = x.meas_ram
    _cal_link_put(x.cal_ref, 0, smc.link1)
    _cal_link_put(x.cal_ref, LINK_SIZE, smc.link2)
    _copy_page(x.cal_run, x.cal_ref)
    _copy_page(x.cal_work, x.cal_ref)
    return x


def xcp_use_pages(x: Xcp, cal_work: bytearray, meas: bytearray) -> None:
    """Put both pages in the caller's storage (an image's fixed-address objects), contents too."""
    _copy_page(cal_work, x.cal_work)
    i = 0
    while i < MEAS_SIZE:
        meas[i] = x.meas[i]
        i += 1
    x.cal_work = cal_work
    x.meas = meas


def xcp_owns(can_id: int, is_extended: bool, is_remote: bool, is_error: bool) -> int:
    """1 if the frame is XCP's (a standard data frame on an XCP ID): never ``fw_rx``'s.

    The command ID is the slave's input; the response and DTO IDs are its own
    transmissions (echoed by some buses) and are dropped.
    """
    if is_extended or is_remote or is_error:
        return 0
    if can_id == XCP_CMD_ID or can_id == XCP_RES_ID:  # noqa: SIM109 -- the C's ==
        return 1
    if can_id >= XCP_DAQ_IDS[0] and can_id <= XCP_DAQ_IDS[MAX_DAQ - 1]:
        return 1
    return 0


def _in_area(addr: int, n: int, base: int, size: int) -> int:
    """1 if ``[addr, addr + n)`` lies wholly in ``[base, base + size)`` (n >= 1)."""
    if addr >= base and n <= size and addr - base <= size - n:
        return 1  # n <= size first: the C's unsigned size - n must not wrap
    return 0


def _mem_area(addr: int, n: int) -> int:
    """The area ``[addr, addr + n)`` lies in wholly, AREA_NONE if none (n >= 1)."""
    if _in_area(addr, n, CAL_BASE, CAL_SIZE):
        return AREA_CAL
    if _in_area(addr, n, MEAS_BASE, MEAS_SIZE):
        return AREA_MEAS
    if _in_area(addr, n, ID_BASE, ID_SIZE):
        return AREA_ID
    return AREA_NONE


def _mem_byte(x: Xcp, area: int, addr: int) -> int:
    """The byte at a mapped address (``_mem_area`` said ``area``)."""
    if area == AREA_CAL:
        if x.xcp_page == 0:
            return x.cal_work[addr - CAL_BASE]
        return x.cal_ref[addr - CAL_BASE]
    if area == AREA_MEAS:
        return x.meas[addr - MEAS_BASE]
    return ID_AREA[addr - ID_BASE]


def _mem_read(x: Xcp, area: int, addr: int, dst: bytearray, pos: int, n: int) -> None:
    """Copy ``n`` bytes of a mapped range (``_mem_area`` said ``area``) into ``dst[pos:]``."""
    i = 0
    while i < n:
        dst[pos + i] = _mem_byte(x, area, addr + i)
        i += 1


def _res_clear(x: Xcp) -> None:
    i = 0
    while i < MAX_CTO:
        x.res[i] = 0
        i += 1
    x.res[0] = PID_RES
    x.res_len = MAX_CTO


def _discard_staged(x: Xcp) -> None:
    """The working page back to the running set: a staged, uncommitted set is dropped.

    A committed one is not: its commit was answered, so it runs from the next tick.
    """
    if x.cal_work[CAL_COMMIT - CAL_BASE] != COMMIT_REQUEST:
        _copy_page(x.cal_work, x.cal_run)


def _daq_ptr_clear(x: Xcp) -> None:
    """No DAQ pointer: WRITE_DAQ wants a SET_DAQ_PTR first."""
    x.ptr_valid = 0
    x.ptr_daq = 0
    x.ptr_odt = 0
    x.ptr_entry = 0


def _daq_free(x: Xcp) -> None:
    i = 0
    while i < MAX_DAQ:
        x.daq_first_odt[i] = 0
        x.daq_odt_count[i] = 0
        x.daq_mode[i] = 0
        x.daq_running[i] = 0
        x.daq_selected[i] = 0
        i += 1
    i = 0
    while i < MAX_DTO_PER_TICK:
        x.odt_first_entry[i] = 0
        x.odt_entry_count[i] = 0
        i += 1
    i = 0
    while i < MAX_ODT_ENTRIES:
        x.entry_addr[i] = 0
        x.entry_size[i] = 0
        i += 1
    x.n_daq = 0
    x.n_odt = 0
    x.n_entry = 0
    _daq_ptr_clear(x)
    x.alloc = ALLOC_FREE


def _session_start(x: Xcp) -> None:
    x.connected = 1
    x.locked = RESOURCES
    x.seed_resource = 0
    x.mta = 0
    x.xcp_page = 0
    _daq_free(x)
    _discard_staged(x)


def _session_end(x: Xcp) -> None:
    x.connected = 0
    x.locked = RESOURCES
    x.seed_resource = 0
    x.xcp_page = 0
    _daq_free(x)
    _discard_staged(x)


def _cmd_connect(x: Xcp, n: int) -> int:
    if n < 2:
        return ERR_CMD_SYNTAX
    _session_start(x)
    x.res[1] = RESOURCES
    x.res[2] = COMM_MODE_BASIC
    x.res[3] = MAX_CTO
    _le_put(x.res, 4, MAX_CTO, 2)  # MAX_DTO
    x.res[6] = PROTOCOL_VERSION
    x.res[7] = TRANSPORT_VERSION
    return OK


def _cmd_get_status(x: Xcp) -> int:
    running = 0
    i = 0
    while i < MAX_DAQ:
        running = running | x.daq_running[i]
        i += 1
    x.res[1] = SESSION_DAQ_RUNNING if running else 0
    x.res[2] = x.locked
    return OK  # state number and session configuration ID 0


def _cmd_get_comm_mode_info(x: Xcp) -> int:
    x.res[7] = DRIVER_VERSION  # optional modes 0, MAX_BS 0, MIN_ST 0, queue 0
    return OK


def _cmd_get_id(x: Xcp, d: bytes, n: int) -> int:
    if n < 2:
        return ERR_CMD_SYNTAX
    i = 0
    while i < 4:
        if d[1] == ID_TYPES[i]:
            x.mta = ID_BASE + ID_OFFSETS[i]
            _le_put(x.res, 4, len(ID_STRINGS[i]), 4)
            return OK  # transfer mode 0: the master UPLOADs from the MTA
        i += 1
    return ERR_OUT_OF_RANGE  # not available (pyxcp's id_scanner goes on)


def _next_seed(x: Xcp) -> int:
    s = x.seed_state  # uint32_t: xorshift32
    s = s ^ ((s << 13) & U32)
    s = s ^ (s >> 17)
    s = s ^ ((s << 5) & U32)
    x.seed_state = s
    return s


def _cmd_get_seed(x: Xcp, d: bytes, n: int) -> int:
    if n < 3:
        return ERR_CMD_SYNTAX
    if d[1] > 1:
        return ERR_OUT_OF_RANGE
    if d[1] == 1:  # remaining part: the whole seed went out in the first
        if x.seed_resource == 0:
            return ERR_SEQUENCE
        return OK  # remaining length 0
    if d[2] != RESOURCE_CAL_PAG and d[2] != RESOURCE_DAQ and d[2] != 0x08 and d[2] != 0x10:
        return ERR_OUT_OF_RANGE  # one resource bit: CAL_PAG, DAQ, STIM or PGM
    if (x.locked & d[2]) == 0:
        x.seed_resource = 0
        return OK  # not locked: seed length 0
    x.seed = _next_seed(x)
    x.seed_resource = d[2]
    x.res[1] = SEED_LEN
    _le_put(x.res, 2, x.seed, SEED_LEN)
    return OK


def _cmd_unlock(x: Xcp, d: bytes, n: int) -> int:
    if n < 2:
        return ERR_CMD_SYNTAX
    if x.seed_resource == 0:
        return ERR_SEQUENCE
    if d[1] != KEY_LEN or n < 2 + KEY_LEN:
        return ERR_CMD_SYNTAX
    if _le_get(d, 2, KEY_LEN) != xcp_key(x.seed_resource, x.seed):
        _session_end(x)  # a wrong key drops the session
        return ERR_ACCESS_LOCKED
    x.locked = x.locked & ~x.seed_resource & 0xFF
    x.seed_resource = 0
    x.res[1] = x.locked
    return OK


def _cmd_set_mta(x: Xcp, d: bytes, n: int) -> int:
    if n < 8:
        return ERR_CMD_SYNTAX
    if d[3] != 0:
        return ERR_OUT_OF_RANGE  # address extension 0 only
    x.mta = _le_get(d, 4, 4)
    return OK


def _upload_from(x: Xcp, addr: int, size: int) -> int:
    if size < 1 or size > MAX_CTO - 1:
        return ERR_OUT_OF_RANGE
    area = _mem_area(addr, size)
    if area == AREA_NONE:
        return ERR_ACCESS_DENIED
    _mem_read(x, area, addr, x.res, 1, size)
    x.mta = (addr + size) & U32
    return OK


def _cmd_upload(x: Xcp, d: bytes, n: int) -> int:
    if n < 2:
        return ERR_CMD_SYNTAX
    return _upload_from(x, x.mta, d[1])


def _cmd_short_upload(x: Xcp, d: bytes, n: int) -> int:
    if n < 8:
        return ERR_CMD_SYNTAX
    if d[3] != 0:
        return ERR_OUT_OF_RANGE
    return _upload_from(x, _le_get(d, 4, 4), d[1])


def xcp_crc32(x: Xcp, area: int, addr: int, size: int) -> int:
    """CRC-32 (XCP_CRC_32: reflected 0x04C11DB7, init and xor-out 0xFFFFFFFF) of a range."""
    crc = U32  # uint32_t
    i = 0
    while i < size:
        crc = crc ^ _mem_byte(x, area, addr + i)
        k = 0
        while k < 8:
            if crc & 1:
                crc = (crc >> 1) ^ 0xEDB88320
            else:
                crc = crc >> 1
            k += 1
        i += 1
    return crc ^ U32


def _cmd_build_checksum(x: Xcp, d: bytes, n: int) -> int:
    if n < 8:
        return ERR_CMD_SYNTAX
    size = _le_get(d, 4, 4)
    if size < 1 or size > CAL_SIZE + MEAS_SIZE + ID_SIZE:
        return ERR_OUT_OF_RANGE
    area = _mem_area(x.mta, size)
    if area == AREA_NONE:
        return ERR_ACCESS_DENIED
    x.res[1] = CHECKSUM_CRC_32
    _le_put(x.res, 4, xcp_crc32(x, area, x.mta, size), 4)
    x.mta = (x.mta + size) & U32
    return OK


def _field_at(offset: int) -> int:
    """The field starting at a page offset (its _FIELDS index), N_FIELDS for padding, -1 inside."""
    base = 0
    if offset >= LINK_SIZE:
        base = LINK_SIZE
    rel = offset - base
    i = 0
    while i < N_FIELDS:
        if _FIELDS[i][0] == rel:
            return i
        if rel > _FIELDS[i][0] and rel < _FIELDS[i][0] + _FIELDS[i][1]:
            return -1
        i += 1
    return N_FIELDS


def _check_fields(d: bytes, off: int, size: int) -> int:
    """OK if ``d[2:2+size]`` covers whole fields from page offset ``off``, each in range.

    Padding bytes may be written, as 0 only (a master writing a whole record sends them).
    """
    pos = 0
    while pos < size:
        f = _field_at(off + pos)
        if f < 0:
            return ERR_ACCESS_DENIED  # the download starts inside a field
        if f == N_FIELDS:
            if d[2 + pos] != 0:
                return ERR_OUT_OF_RANGE
            pos += 1
        else:
            fsize = _FIELDS[f][1]
            if pos + fsize > size:
                return ERR_ACCESS_DENIED  # the download ends inside the field
            v = _le_get(d, 2 + pos, fsize)
            if _FIELDS[f][2]:
                v = _as_s16(v)
            if v < _FIELDS[f][3] or v > _FIELDS[f][4]:
                return ERR_OUT_OF_RANGE
            pos += fsize
    return OK


def _page_after(x: Xcp, d: bytes, off: int, n_fields: int, k: int) -> int:
    """The working page's byte at offset ``k`` once ``d``'s ``n_fields`` bytes are at ``off``."""
    if k >= off and k < off + n_fields:
        return d[2 + k - off]
    return x.cal_work[k]


def _set_valid_after(x: Xcp, d: bytes, off: int, n_fields: int) -> int:
    """1 if the page after the write may run: in each link one surface shift is 0."""
    if _page_after(x, d, off, n_fields, 10) != 0 and _page_after(x, d, off, n_fields, 11) != 0:
        return 0  # link 1: zeta_lshift and zeta_rshift both set
    lshift2 = _page_after(x, d, off, n_fields, LINK_SIZE + 10)
    if lshift2 != 0 and _page_after(x, d, off, n_fields, LINK_SIZE + 11) != 0:
        return 0  # link 2
    return 1


def _cmd_download(x: Xcp, d: bytes, n: int) -> int:
    if n < 2:
        return ERR_CMD_SYNTAX
    size = d[1]
    if size < 1 or size > MAX_CTO - 2:
        return ERR_OUT_OF_RANGE
    if n < 2 + size:
        return ERR_CMD_SYNTAX
    if x.locked & RESOURCE_CAL_PAG:
        return ERR_ACCESS_LOCKED
    area = _mem_area(x.mta, size)
    if area == AREA_NONE:
        return ERR_ACCESS_DENIED
    if area != AREA_CAL or x.xcp_page != 0:
        return ERR_WRITE_PROTECTED  # measurements, ID strings, the reference page
    r = _cal_write(x, d, x.mta - CAL_BASE, size)
    if r == OK:
        x.mta = (x.mta + size) & U32
    return r


def _cal_write(x: Xcp, d: bytes, off: int, size: int) -> int:
    """DOWNLOAD's write at page offset ``off``: whole fields, then maybe the commit byte.

    All or nothing: every check runs on the page as it would be, before the first store.
    """
    n_fields = size
    commit = 0
    if off + size == CAL_SIZE:  # the download ends with the commit byte
        n_fields = size - 1
        commit = 1
    if n_fields > 0 and x.cal_work[CAL_COMMIT - CAL_BASE] == COMMIT_REQUEST:
        return ERR_CMD_BUSY  # a committed set waits for the tick: no changes under it
    r = _check_fields(d, off, n_fields)
    if r != OK:
        return r
    value = d[2 + n_fields] if commit else COMMIT_IDLE
    if value != COMMIT_IDLE and value != COMMIT_REQUEST:
        return ERR_OUT_OF_RANGE
    if value == COMMIT_REQUEST and _set_valid_after(x, d, off, n_fields) == 0:
        return ERR_OUT_OF_RANGE
    i = 0
    while i < n_fields:
        x.cal_work[off + i] = d[2 + i]
        i += 1
    if commit:
        x.cal_work[CAL_COMMIT - CAL_BASE] = value  # REQUEST: taken at the next tick; IDLE: cancel
    return OK


def _cmd_set_cal_page(x: Xcp, d: bytes, n: int) -> int:
    if n < 4:
        return ERR_CMD_SYNTAX
    if x.locked & RESOURCE_CAL_PAG:
        return ERR_ACCESS_LOCKED
    mode = d[1]
    if (mode & ~(PAGE_ECU | PAGE_XCP | PAGE_ALL) & 0xFF) != 0 or (mode & 0x03) == 0:
        return ERR_MODE_NOT_VALID
    if (mode & PAGE_ALL) == 0 and d[2] != 0:
        return ERR_SEGMENT_NOT_VALID
    if d[3] >= N_PAGES:
        return ERR_PAGE_NOT_VALID
    if (mode & PAGE_ECU) and d[3] != 0:
        return ERR_PAGE_NOT_VALID  # the controller runs the working page only
    if mode & PAGE_XCP:
        x.xcp_page = d[3]
    return OK


def _cmd_get_cal_page(x: Xcp, d: bytes, n: int) -> int:
    if n < 3:
        return ERR_CMD_SYNTAX
    if x.locked & RESOURCE_CAL_PAG:
        return ERR_ACCESS_LOCKED
    if d[1] != PAGE_ECU and d[1] != PAGE_XCP:
        return ERR_MODE_NOT_VALID
    if d[2] != 0:
        return ERR_SEGMENT_NOT_VALID
    x.res[3] = x.xcp_page if d[1] == PAGE_XCP else 0
    return OK


def _cmd_free_daq(x: Xcp) -> int:
    _daq_free(x)
    return OK


def _cmd_alloc_daq(x: Xcp, d: bytes, n: int) -> int:
    if n < 4:
        return ERR_CMD_SYNTAX
    if x.alloc != ALLOC_FREE:
        return ERR_SEQUENCE
    count = _le_get(d, 2, 2)
    if count > MAX_DAQ:
        return ERR_MEMORY_OVERFLOW
    x.n_daq = count
    x.alloc = ALLOC_DAQ
    return OK


def _cmd_alloc_odt(x: Xcp, d: bytes, n: int) -> int:
    if n < 5:
        return ERR_CMD_SYNTAX
    if x.alloc != ALLOC_DAQ and x.alloc != ALLOC_ODT:
        return ERR_SEQUENCE
    daq = _le_get(d, 2, 2)
    if daq >= x.n_daq:
        return ERR_OUT_OF_RANGE
    if x.daq_odt_count[daq] != 0:
        return ERR_SEQUENCE  # a list's ODTs are allocated once
    if d[4] > x.max_dto - x.n_odt:
        return ERR_MEMORY_OVERFLOW  # more DTOs a tick than the slave may send
    x.daq_first_odt[daq] = x.n_odt
    x.daq_odt_count[daq] = d[4]
    x.n_odt = x.n_odt + d[4]
    x.alloc = ALLOC_ODT
    return OK


def _cmd_alloc_odt_entry(x: Xcp, d: bytes, n: int) -> int:
    if n < 6:
        return ERR_CMD_SYNTAX
    if x.alloc != ALLOC_ODT and x.alloc != ALLOC_ENTRY:
        return ERR_SEQUENCE
    daq = _le_get(d, 2, 2)
    if daq >= x.n_daq or d[4] >= x.daq_odt_count[daq]:
        return ERR_OUT_OF_RANGE
    odt = x.daq_first_odt[daq] + d[4]
    if x.odt_entry_count[odt] != 0:
        return ERR_SEQUENCE  # an ODT's entries are allocated once
    if d[5] > MAX_ODT_ENTRY_SIZE:
        return ERR_OUT_OF_RANGE  # an entry is >= 1 byte and a DTO carries 7
    if d[5] > MAX_ODT_ENTRIES - x.n_entry:
        return ERR_MEMORY_OVERFLOW
    x.odt_first_entry[odt] = x.n_entry
    x.odt_entry_count[odt] = d[5]
    x.n_entry = x.n_entry + d[5]
    x.alloc = ALLOC_ENTRY
    return OK


def _cmd_set_daq_ptr(x: Xcp, d: bytes, n: int) -> int:
    if n < 6:
        return ERR_CMD_SYNTAX
    if x.alloc != ALLOC_ENTRY:
        return ERR_SEQUENCE
    daq = _le_get(d, 2, 2)
    if daq >= x.n_daq or d[4] >= x.daq_odt_count[daq]:
        return ERR_OUT_OF_RANGE
    if d[5] >= x.odt_entry_count[x.daq_first_odt[daq] + d[4]]:
        return ERR_OUT_OF_RANGE
    if x.daq_running[daq]:
        return ERR_DAQ_ACTIVE
    x.ptr_daq = daq
    x.ptr_odt = d[4]
    x.ptr_entry = d[5]
    x.ptr_valid = 1
    return OK


def _odt_bytes(x: Xcp, odt: int) -> int:
    """Bytes of an ODT's written entries."""
    total = 0
    i = 0
    while i < x.odt_entry_count[odt]:
        total += x.entry_size[x.odt_first_entry[odt] + i]
        i += 1
    return total


def _cmd_write_daq(x: Xcp, d: bytes, n: int) -> int:
    if n < 8:
        return ERR_CMD_SYNTAX
    if x.ptr_valid == 0:
        return ERR_SEQUENCE
    if d[1] != 0xFF or d[2] < 1 or d[2] > MAX_ODT_ENTRY_SIZE or d[3] != 0:
        return ERR_OUT_OF_RANGE  # no bit entries, 1..7 bytes, address extension 0
    addr = _le_get(d, 4, 4)
    if _mem_area(addr, d[2]) == AREA_NONE:
        return ERR_ACCESS_DENIED
    odt = x.daq_first_odt[x.ptr_daq] + x.ptr_odt
    e = x.odt_first_entry[odt] + x.ptr_entry
    if _odt_bytes(x, odt) - x.entry_size[e] + d[2] > ODT_BYTES_PID_OFF:
        return ERR_DAQ_CONFIG  # the ODT would not fit one DTO (START checks its mode's room)
    x.entry_addr[e] = addr
    x.entry_size[e] = d[2]
    x.ptr_entry = x.ptr_entry + 1
    if x.ptr_entry >= x.odt_entry_count[odt]:
        x.ptr_valid = 0  # past the ODT's last entry: SET_DAQ_PTR again
    return OK


def _cmd_set_daq_list_mode(x: Xcp, d: bytes, n: int) -> int:
    if n < 8:
        return ERR_CMD_SYNTAX
    daq = _le_get(d, 2, 2)
    if daq >= x.n_daq:
        return ERR_OUT_OF_RANGE
    if _le_get(d, 4, 2) != 0 or d[6] != 1:
        return ERR_OUT_OF_RANGE  # event channel 0, prescaler 1
    if (d[1] & ~MODE_PID_OFF & 0xFF) != 0:
        return ERR_MODE_NOT_VALID  # no alternating, STIM, DTO counter or timestamp
    if x.daq_running[daq]:
        return ERR_DAQ_ACTIVE
    x.daq_mode[daq] = d[1]
    return OK


def _daq_valid(x: Xcp, daq: int) -> int:
    """1 if a list can run: ODTs (one with PID_OFF), every entry written, each fits its DTO."""
    if x.daq_odt_count[daq] == 0:
        return 0
    if (x.daq_mode[daq] & MODE_PID_OFF) and x.daq_odt_count[daq] != 1:
        return 0  # without PIDs one ODT a list: its CAN ID names it
    j = 0
    while j < x.daq_odt_count[daq]:
        odt = x.daq_first_odt[daq] + j
        if x.odt_entry_count[odt] == 0:
            return 0
        i = 0
        while i < x.odt_entry_count[odt]:
            if x.entry_size[x.odt_first_entry[odt] + i] == 0:
                return 0
            i += 1
        if (x.daq_mode[daq] & MODE_PID_OFF) == 0 and _odt_bytes(x, odt) > ODT_BYTES:
            return 0
        j += 1
    return 1


def _cmd_start_stop_daq_list(x: Xcp, d: bytes, n: int) -> int:
    if n < 4:
        return ERR_CMD_SYNTAX
    daq = _le_get(d, 2, 2)
    if d[1] > 2:
        return ERR_MODE_NOT_VALID
    if daq >= x.n_daq:
        return ERR_OUT_OF_RANGE
    if d[1] != 0 and _daq_valid(x, daq) == 0:
        return ERR_DAQ_CONFIG
    if d[1] == 0:
        x.daq_running[daq] = 0
        x.daq_selected[daq] = 0
    elif d[1] == 1:
        x.daq_running[daq] = 1
    else:
        x.daq_selected[daq] = 1
    x.res[1] = x.daq_first_odt[daq]  # FIRST_PID
    return OK


def _cmd_start_stop_synch(x: Xcp, d: bytes, n: int) -> int:
    if n < 2:
        return ERR_CMD_SYNTAX
    if d[1] > 2:
        return ERR_MODE_NOT_VALID
    i = 0
    while i < MAX_DAQ:
        if d[1] == 0:
            x.daq_running[i] = 0
        elif x.daq_selected[i]:
            x.daq_running[i] = 1 if d[1] == 1 else 0
        x.daq_selected[i] = 0
        i += 1
    return OK


def _cmd_get_daq_clock(x: Xcp) -> int:
    _le_put(x.res, 4, x.clock, 4)
    return OK


def _cmd_get_daq_processor_info(x: Xcp) -> int:
    x.res[1] = DAQ_PROPERTIES
    _le_put(x.res, 2, MAX_DAQ, 2)
    _le_put(x.res, 4, 1, 2)  # one event channel
    x.res[6] = 0  # MIN_DAQ: no predefined lists
    x.res[7] = DAQ_KEY_BYTE
    return OK


def _cmd_get_daq_resolution_info(x: Xcp) -> int:
    x.res[1] = 1  # granularity of a DAQ entry: byte
    x.res[2] = MAX_ODT_ENTRY_SIZE
    x.res[3] = 1  # STIM: byte granularity, size 0 (no STIM)
    x.res[5] = TIMESTAMP_MODE  # timestamp ticks 0
    return OK


def _cmd_get_daq_event_info(x: Xcp, d: bytes, n: int) -> int:
    if n < 4:
        return ERR_CMD_SYNTAX
    if _le_get(d, 2, 2) != 0:
        return ERR_OUT_OF_RANGE
    x.res[1] = EVENT_PROPERTIES
    x.res[2] = MAX_DAQ
    x.res[3] = len(EVENT_NAME)
    x.res[4] = EVENT_CYCLE
    x.res[5] = EVENT_UNIT
    x.res[6] = EVENT_PRIORITY
    x.mta = ID_BASE + ID_OFFSETS[4]  # the master UPLOADs the name
    return OK


def _cmd_transport_layer(x: Xcp, d: bytes, n: int) -> int:
    """TRANSPORT_LAYER_CMD: GET_SLAVE_ID and GET_DAQ_ID of XCP on CAN (xcp-info asks both)."""
    if n < 2:
        return ERR_CMD_SYNTAX
    if d[1] == TL_GET_SLAVE_ID:
        if n < 6:
            return ERR_CMD_SYNTAX
        if d[2] != 0x58 or d[3] != 0x43 or d[4] != 0x50 or d[5] > 1:
            return ERR_OUT_OF_RANGE  # "XCP", mode 0 (echo) or 1 (inverse echo)
        x.res[1] = 0x58 if d[5] == 0 else 0xA7
        x.res[2] = 0x43 if d[5] == 0 else 0xBC
        x.res[3] = 0x50 if d[5] == 0 else 0xAF
        _le_put(x.res, 4, XCP_CMD_ID, 4)
        return OK
    if d[1] == TL_GET_DAQ_ID:
        if n < 4:
            return ERR_CMD_SYNTAX
        if _le_get(d, 2, 2) >= MAX_DAQ:
            return ERR_OUT_OF_RANGE  # past the DBC's lists: xcp-info's loop ends here
        x.res[1] = 1  # the ID is fixed
        _le_put(x.res, 4, XCP_DAQ_IDS[0] + _le_get(d, 2, 2), 4)
        return OK
    return ERR_CMD_UNKNOWN


def _is_daq_cmd(cmd: int) -> int:
    """1 for the DAQ list commands the DAQ resource locks."""
    if cmd == CMD_FREE_DAQ or cmd == CMD_ALLOC_DAQ or cmd == CMD_ALLOC_ODT:  # noqa: SIM109
        return 1
    if cmd == CMD_ALLOC_ODT_ENTRY or cmd == CMD_SET_DAQ_PTR or cmd == CMD_WRITE_DAQ:  # noqa: SIM109
        return 1
    if cmd == CMD_SET_DAQ_LIST_MODE or cmd == CMD_START_STOP_DAQ_LIST:  # noqa: SIM109
        return 1
    if cmd == CMD_START_STOP_SYNCH:
        return 1
    return 0


def _dispatch_daq(x: Xcp, d: bytes, n: int) -> int:  # noqa: C901 -- the C's switch
    """The DAQ commands that need DAQ unlocked (C: a switch's second half)."""
    if x.locked & RESOURCE_DAQ:
        return ERR_ACCESS_LOCKED
    cmd = d[0]
    if cmd == CMD_FREE_DAQ:
        return _cmd_free_daq(x)
    if cmd == CMD_ALLOC_DAQ:
        return _cmd_alloc_daq(x, d, n)
    if cmd == CMD_ALLOC_ODT:
        return _cmd_alloc_odt(x, d, n)
    if cmd == CMD_ALLOC_ODT_ENTRY:
        return _cmd_alloc_odt_entry(x, d, n)
    if cmd == CMD_SET_DAQ_PTR:
        return _cmd_set_daq_ptr(x, d, n)
    if cmd == CMD_WRITE_DAQ:
        return _cmd_write_daq(x, d, n)
    if cmd == CMD_SET_DAQ_LIST_MODE:
        return _cmd_set_daq_list_mode(x, d, n)
    if cmd == CMD_START_STOP_DAQ_LIST:
        return _cmd_start_stop_daq_list(x, d, n)
    if cmd == CMD_START_STOP_SYNCH:
        return _cmd_start_stop_synch(x, d, n)
    return ERR_CMD_UNKNOWN


def _dispatch(x: Xcp, d: bytes, n: int) -> int:  # noqa: C901 -- the C's switch
    cmd = d[0]
    if cmd == CMD_CONNECT:
        return _cmd_connect(x, n)
    if cmd == CMD_DISCONNECT:
        _session_end(x)
        return OK
    if cmd == CMD_GET_STATUS:
        return _cmd_get_status(x)
    if cmd == CMD_SYNCH:
        return ERR_CMD_SYNCH
    if cmd == CMD_GET_COMM_MODE_INFO:
        return _cmd_get_comm_mode_info(x)
    if cmd == CMD_GET_ID:
        return _cmd_get_id(x, d, n)
    if cmd == CMD_GET_SEED:
        return _cmd_get_seed(x, d, n)
    if cmd == CMD_UNLOCK:
        return _cmd_unlock(x, d, n)
    if cmd == CMD_SET_MTA:
        return _cmd_set_mta(x, d, n)
    if cmd == CMD_UPLOAD:
        return _cmd_upload(x, d, n)
    if cmd == CMD_SHORT_UPLOAD:
        return _cmd_short_upload(x, d, n)
    if cmd == CMD_BUILD_CHECKSUM:
        return _cmd_build_checksum(x, d, n)
    if cmd == CMD_DOWNLOAD:
        return _cmd_download(x, d, n)
    if cmd == CMD_SET_CAL_PAGE:
        return _cmd_set_cal_page(x, d, n)
    if cmd == CMD_GET_CAL_PAGE:
        return _cmd_get_cal_page(x, d, n)
    if cmd == CMD_GET_DAQ_CLOCK:
        return _cmd_get_daq_clock(x)
    if cmd == CMD_GET_DAQ_PROCESSOR_INFO:
        return _cmd_get_daq_processor_info(x)
    if cmd == CMD_GET_DAQ_RESOLUTION_INFO:
        return _cmd_get_daq_resolution_info(x)
    if cmd == CMD_GET_DAQ_EVENT_INFO:
        return _cmd_get_daq_event_info(x, d, n)
    if cmd == CMD_TRANSPORT_LAYER:
        return _cmd_transport_layer(x, d, n)
    if _is_daq_cmd(cmd):
        return _dispatch_daq(x, d, n)
    return ERR_CMD_UNKNOWN


def xcp_on_cto(x: Xcp, data: bytes) -> bytes:
    """Handle one command (CTO, 1..8 bytes); return its 8-byte response, or b"" for none.

    Scaling and overflow: addresses and sizes are uint32_t and checked against the
    map before use (``addr - base <= size - n``: no wrap); counters wrap as their C
    types do.
    """
    n = len(data)
    x.res_len = 0
    if n < 1 or n > MAX_CTO:
        return b""  # not a CTO: classic CAN carries 1..8 bytes
    if x.connected == 0 and data[0] != CMD_CONNECT:
        return b""  # DISCONNECTED: only CONNECT is answered
    _res_clear(x)
    r = _dispatch(x, data, n)
    if r != OK:
        _res_clear(x)
        x.res[0] = PID_ERR
        x.res[1] = r
    return bytes(x.res)


def xcp_take(x: Xcp, smc: SmcQ15) -> int:
    """At a tick boundary: take a committed working page into ``smc``, whole. 1 if taken."""
    if x.cal_work[CAL_COMMIT - CAL_BASE] != COMMIT_REQUEST:
        return 0
    _cal_link_get(x.cal_work, 0, smc.link1)
    _cal_link_get(x.cal_work, LINK_SIZE, smc.link2)
    x.cal_work[CAL_COMMIT - CAL_BASE] = COMMIT_IDLE
    _copy_page(x.cal_run, x.cal_work)
    x.cal_commits = (x.cal_commits + 1) & U32
    return 1


def xcp_meas_put(x: Xcp, address: int, value: int, size: int) -> None:
    """Store one measurement (``size`` bytes, little-endian, two's complement) at its address."""
    _le_put(x.meas, address - MEAS_BASE, value, size)


def xcp_event(x: Xcp) -> list[tuple[int, bytes]]:
    """Event channel 0 (once per tick, after the measurement page is written): the DTOs.

    One DTO per ODT of each running list, lists in order: ``(XCP_DAQ_IDS[list], 8 bytes)``.
    """
    x.clock = (x.clock + 1) & U32
    dtos: list[tuple[int, bytes]] = []
    daq = 0
    while daq < MAX_DAQ:
        if x.daq_running[daq]:
            j = 0
            while j < x.daq_odt_count[daq]:
                odt = x.daq_first_odt[daq] + j
                dto = bytearray(MAX_CTO)
                pos = 0
                if (x.daq_mode[daq] & MODE_PID_OFF) == 0:
                    dto[0] = odt  # PID: the ODT's absolute number
                    pos = 1
                i = 0
                while i < x.odt_entry_count[odt]:
                    e = x.odt_first_entry[odt] + i
                    addr = x.entry_addr[e]
                    _mem_read(x, _mem_area(addr, x.entry_size[e]), addr, dto, pos, x.entry_size[e])
                    pos += x.entry_size[e]
                    i += 1
                dtos.append((XCP_DAQ_IDS[daq], bytes(dto)))
                j += 1
        daq += 1
    return dtos
