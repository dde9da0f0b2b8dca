"""The XCP slave's memory map, as data: CAN IDs, segments, measurements, calibration objects.

One source for the slave (`firmware_model.xcp`, C ``xcp.c`` through the generated
``c/xcp_map.h``), the A2L (``tools.export_a2l``) and the rig's XCP master. Every
address is an XCP address (address extension 0): the slave turns it into an offset
into one of its three areas, so the Python model, the SIL node and the Cortex-M4
image answer the same addresses; the image also links the areas there (its
``.xcp_cal``, ``.xcp_meas`` and ``.xcp_id`` sections), so the A2L does not change
with the toolchain.

Areas (nothing else is readable; only the calibration page is writable):

``CAL_BASE`` .. ``CAL_BASE + CAL_SIZE``: the calibration page, segment 0
    Two ``smc_link_q15_t`` records laid out as the C struct is (little-endian,
    natural alignment, 20 bytes each: `CAL_FIELDS`), then the commit byte at
    ``CAL_COMMIT``. Page 0 is the RAM working page the master writes; page 1 is
    the reference page, the gains the firmware was built with, read-only
    (``SET_CAL_PAGE`` with XCP access selects which one UPLOAD reads; ECU access
    is page 0 only). Padding bytes read 0 and are not writable.
``MEAS_BASE`` .. ``MEAS_BASE + MEAS_SIZE``: the measurement page
    What the firmware computed at the last control tick (`MEASUREMENTS`), written
    once per tick after ``fw_tick``; read-only.
``ID_BASE`` .. ``ID_BASE + ID_SIZE``: the identification strings of ``GET_ID``
    Read-only; ``GET_ID`` points the MTA at one of them.

The commit point (the one moment a new gain set reaches the controller):

1. The master DOWNLOADs fields to the working page. Each field is range-checked
   against its raw range (`LinkField.raw_min`, ``raw_max``) before anything is
   stored: one value out of range refuses the whole DOWNLOAD with
   ERR_OUT_OF_RANGE, nothing is written. The running set does not change.
2. The master writes ``COMMIT_REQUEST`` to the commit byte, last. The slave
   checks the staged page as a set (`set_valid`: the one cross-field rule) and
   refuses it with ERR_OUT_OF_RANGE if it fails; otherwise the request is
   latched.
3. At the next tick boundary (``FirmwareNode.tick`` before ``fw_tick``) the slave
   copies the whole staged page into the controller's coefficients and clears the
   commit byte (it reads ``COMMIT_IDLE`` again once taken; ``cal_commits`` counts
   the sets taken). The tick runs on the new set, whole.

Anything else (a lost DOWNLOAD, a DISCONNECT, a RigControl RESET, a new CONNECT)
leaves the running set as it is: DISCONNECT and CONNECT also discard a staged,
uncommitted page (the working page is rewritten from the running set), so the next
session starts from what runs. A set whose commit was answered is taken at the next
tick whatever follows.

A pyxcp-style push of a whole record or page is welcome: padding bytes may be written
as 0, and the commit byte may be the last byte of a DOWNLOAD that also carries fields
(the DOWNLOAD is all or nothing: built on a copy of the page, taken only when every
field is in range and, with the commit, the set is valid). A DOWNLOAD that starts or
ends inside a field is refused (ERR_ACCESS_DENIED). While a committed set waits for
its tick, further field DOWNLOADs get ERR_CMD_BUSY (pyxcp retries); writing 0 to the
commit byte cancels it.
"""

__all__ = [
    "CAL_BASE",
    "CAL_COMMIT",
    "CAL_FIELDS",
    "CAL_SIZE",
    "COMMIT_IDLE",
    "COMMIT_REQUEST",
    "CTYPES",
    "DAQ_EVENT_TICK",
    "ID_BASE",
    "ID_SIZE",
    "LINK_FIELDS",
    "LINK_SIZE",
    "MAX_DAQ",
    "MAX_DTO_PER_TICK",
    "MAX_ODT_ENTRIES",
    "MAX_ODT_ENTRY_SIZE",
    "MEAS",
    "MEASUREMENTS",
    "MEAS_BASE",
    "MEAS_SIZE",
    "XCP_CMD_ID",
    "XCP_DAQ_IDS",
    "XCP_RES_ID",
    "CType",
    "CalField",
    "LinkField",
    "Measurement",
    "cal_field",
    "measurement",
    "set_valid",
]

from typing import NamedTuple

from firmware_model import formats

# CAN IDs (dbc/tlfm.dbc XcpCmd, XcpRes, XcpDaq0..3): 11-bit, above every control frame
# (0x010..0x301) so control wins arbitration, clear of FwStatus 0x300 and FwProfile 0x301.
XCP_CMD_ID = 0x700  # master -> slave: CTO
XCP_RES_ID = 0x701  # slave -> master: RES, ERR, EV
MAX_DAQ = 4  # dynamic DAQ lists the slave can hold, one CAN ID each
XCP_DAQ_IDS = (0x702, 0x703, 0x704, 0x705)  # DTOs of DAQ list 0..3

DAQ_EVENT_TICK = 0  # event channel 0: the 1 ms control tick
MAX_DTO_PER_TICK = 8  # compile-time ceiling of the DTOs one tick may send (XcpConfig.max_dto)
MAX_ODT_ENTRY_SIZE = 7  # bytes: a DTO is the PID and 7 bytes
MAX_ODT_ENTRIES = 7 * MAX_DTO_PER_TICK  # every entry is >= 1 byte, so an ODT holds <= 7


class CType(NamedTuple):
    """A C integer type of the map: its size in bytes and signedness."""

    name: str
    size: int
    signed: bool


CTYPES: dict[str, CType] = {
    c.name: c
    for c in (
        CType("uint8_t", 1, False),
        CType("int8_t", 1, True),
        CType("uint16_t", 2, False),
        CType("int16_t", 2, True),
        CType("uint32_t", 4, False),
        CType("int32_t", 4, True),
    )
}


class LinkField(NamedTuple):
    """One field of ``smc_link_q15_t`` as calibration declares it.

    ``raw_min``..``raw_max`` is the declared range: every value in it keeps the
    step's overflow proof (`firmware_model.smc_q15`'s docstring) true.
    Physical value = raw * ``factor`` in ``unit`` (linear, offset 0).
    """

    field: str  # the C struct field
    offset: int  # bytes from the record's start (the C layout)
    ctype: str
    raw_min: int
    raw_max: int
    factor: float
    unit: str
    comment: str


Q15 = 2.0**-15  # a Q15 fraction's LSB

# smc_link_q15_t in declaration order (tools/export_gains.py LINK_FIELDS), with the C offsets.
LINK_FIELDS: tuple[LinkField, ...] = (
    LinkField(
        "thd_fract", 0, "int16_t", -32768, 32767, Q15, "", "rate gain fraction (b - Je zeta)"
    ),
    LinkField("thd_rshift", 2, "uint8_t", 1, 30, 1.0, "", "rate gain right shift"),
    LinkField("ph_fract", 4, "int16_t", 0, 32767, Q15, "", "deflection gain fraction (k)"),
    LinkField("ph_rshift", 6, "uint8_t", 1, 30, 1.0, "", "deflection gain right shift"),
    LinkField("zeta_fract", 8, "int16_t", 0, 32767, Q15, "", "surface gain fraction (zeta)"),
    LinkField("zeta_lshift", 10, "uint8_t", 0, 14, 1.0, "", "surface gain left shift"),
    LinkField("zeta_rshift", 11, "uint8_t", 0, 15, 1.0, "", "surface gain right shift"),
    LinkField("k_sw", 12, "int16_t", 1, 32767, formats.U_LSB_NM, "N m", "switching gain K"),
    LinkField("u_lim", 14, "int16_t", 1, 32767, formats.U_LSB_NM, "N m", "actuator limit u_max"),
    LinkField("bl_fract", 16, "int16_t", 0, 32767, Q15, "", "boundary-layer gain fraction (1/phi)"),
    LinkField("bl_rshift", 18, "uint8_t", 0, 62, 1.0, "", "boundary-layer gain right shift"),
)
LINK_SIZE = 20  # sizeof(smc_link_q15_t): 19 bytes of fields, 1 of tail padding

CAL_BASE = 0x20000000  # segment 0, the calibration page (working page 0, reference page 1)
CAL_COMMIT = CAL_BASE + 2 * LINK_SIZE  # the commit byte, written last
CAL_SIZE = 2 * LINK_SIZE + 1  # bytes: link 1, link 2, the commit byte
COMMIT_IDLE = 0  # the commit byte: nothing pending (also once a set is taken)
COMMIT_REQUEST = 1  # the commit byte: take the staged page at the next tick boundary


class CalField(NamedTuple):
    """A calibration object: one field of one link at its address."""

    name: str  # "link1.thd_fract"
    link: int  # 1 or 2
    address: int
    spec: LinkField


CAL_FIELDS: tuple[CalField, ...] = tuple(
    CalField(f"link{link}.{f.field}", link, CAL_BASE + (link - 1) * LINK_SIZE + f.offset, f)
    for link in (1, 2)
    for f in LINK_FIELDS
)


def set_valid(zeta_lshift: int, zeta_rshift: int) -> bool:
    """The cross-field rule of a link's set: one of the surface gain's two shifts is 0."""
    return zeta_lshift == 0 or zeta_rshift == 0


class Measurement(NamedTuple):
    """A measurement: what one tick computed, at its address on the measurement page.

    Physical value = raw * ``factor`` in ``unit``. ``source`` names the value the
    firmware writes there (`firmware_model.fw_node`, C ``fw_node.c``).
    """

    name: str
    address: int
    ctype: str
    factor: float
    unit: str
    source: str
    comment: str


MEAS_BASE = 0x20000100  # the measurement page

_S = formats.THD_LSB_RAD_S  # S = th' + zeta th is a rate: the joint rate's LSB
_U = formats.U_LSB_NM

# (name, C type, factor, unit, source, comment), in page order: 4-byte, 2-byte, 1-byte
# values, each naturally aligned.
_MEAS: tuple[tuple[str, str, float, str, str, str], ...] = (
    ("ticks", "uint32_t", 1.0, "tick", "fw.ticks", "control ticks since reset"),
    ("rx_ok", "uint32_t", 1.0, "", "fw.rx_ok", "sensor frames accepted"),
    ("rx_rejected", "uint32_t", 1.0, "", "fw.rx_rejected", "frames rejected, any reason"),
    ("lost_frames", "uint32_t", 1.0, "", "fw.lost_frames", "frames missed (counter jumps)"),
    ("trips", "uint32_t", 1.0, "", "fw.trips", "watchdog trips"),
    ("trip_tick", "uint32_t", 1.0, "tick", "fw.trip_tick", "ticks at the last trip"),
    ("smc_ticks", "uint32_t", 1.0, "tick", "fw.smc.ticks", "controller steps since reset"),
    ("cal_commits", "uint32_t", 1.0, "", "xcp.cal_commits", "calibration sets taken"),
    ("s1", "int32_t", _S, "rad/s", "out.s1", "link 1 sliding surface S"),
    ("u_eq1", "int32_t", _U, "N m", "out.u_eq1", "link 1 equivalent torque (before the limit)"),
    ("u_sw1", "int32_t", _U, "N m", "out.u_sw1", "link 1 switching torque -K sw"),
    ("s2", "int32_t", _S, "rad/s", "out.s2", "link 2 sliding surface S"),
    ("u_eq2", "int32_t", _U, "N m", "out.u_eq2", "link 2 equivalent torque (before the limit)"),
    ("u_sw2", "int32_t", _U, "N m", "out.u_sw2", "link 2 switching torque -K sw"),
    ("u1", "int16_t", _U, "N m", "out.u1", "link 1 torque command"),
    ("u2", "int16_t", _U, "N m", "out.u2", "link 2 torque command"),
    ("th1", "int16_t", formats.TH_LSB_RAD, "rad", "fw.link1.th", "link 1 angle, last good sample"),
    ("thd1", "int16_t", _S, "rad/s", "fw.link1.thd", "link 1 rate, last good sample"),
    ("ph1", "int16_t", formats.PH_LSB_RAD, "rad", "fw.link1.ph", "link 1 deflection"),
    ("th2", "int16_t", formats.TH_LSB_RAD, "rad", "fw.link2.th", "link 2 angle, last good sample"),
    ("thd2", "int16_t", _S, "rad/s", "fw.link2.thd", "link 2 rate, last good sample"),
    ("ph2", "int16_t", formats.PH_LSB_RAD, "rad", "fw.link2.ph", "link 2 deflection"),
    ("age1", "uint16_t", 1.0, "tick", "fw.link1.age", "link 1 watchdog: ticks without a sample"),
    ("age2", "uint16_t", 1.0, "tick", "fw.link2.age", "link 2 watchdog: ticks without a sample"),
    ("seq", "uint16_t", 1.0, "tick", "fw.seq", "plant tick of the last link 1 sample"),
    ("sat_count", "uint16_t", 1.0, "tick", "fw.smc.sat_count", "ticks with a clipped torque"),
    ("good_ticks", "uint16_t", 1.0, "tick", "fw.good_ticks", "fresh ticks in FAULT"),
    ("state", "uint8_t", 1.0, "", "fw.state", "supervisor state: 0 INIT, 1 RUN, 2 FAULT"),
    ("fault_code", "uint8_t", 1.0, "", "fw.fault_code", "cause of the last FAULT"),
    ("fault", "uint8_t", 1.0, "", "out.fault", "1: safe state, torque 0"),
    ("sat1", "uint8_t", 1.0, "", "out.sat1", "link 1 torque clipped"),
    ("sat2", "uint8_t", 1.0, "", "out.sat2", "link 2 torque clipped"),
    ("sgn1", "int8_t", 1.0, "", "out.sgn1", "link 1 sign of S"),
    ("sgn2", "int8_t", 1.0, "", "out.sgn2", "link 2 sign of S"),
)


def _layout() -> tuple[tuple[Measurement, ...], int]:
    out = []
    offset = 0
    for name, ctype, factor, unit, source, comment in _MEAS:
        size = CTYPES[ctype].size
        assert offset % size == 0, name  # natural alignment, as the table is ordered
        out.append(Measurement(name, MEAS_BASE + offset, ctype, factor, unit, source, comment))
        offset += size
    return tuple(out), offset


MEASUREMENTS, MEAS_SIZE = _layout()
MEAS: dict[str, int] = {m.name: m.address for m in MEASUREMENTS}  # name -> address

ID_BASE = 0x00080000  # GET_ID's strings, read-only (the image's flash)
ID_SIZE = 64  # bytes reserved: firmware_model.xcp ID_TEXT etc. sit inside


def measurement(name: str) -> Measurement:
    """The measurement called ``name`` (KeyError if none)."""
    for m in MEASUREMENTS:
        if m.name == name:
            return m
    raise KeyError(name)


def cal_field(name: str) -> CalField:
    """The calibration object called ``name`` ("link1.k_sw"; KeyError if none)."""
    for c in CAL_FIELDS:
        if c.name == name:
            return c
    raise KeyError(name)
