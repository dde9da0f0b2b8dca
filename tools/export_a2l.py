"""Write the firmware's ASAP2 description (A2L) from its XCP memory map.

Usage::

    python -m tools.export_a2l --out dbc/tlfm_fw.a2l --id-out firmware_model/xcp_a2l_id.py --force
    python -m tools.export_a2l | less

Every object comes from the sources the firmware is built from, never by hand:
the addresses, C types, declared ranges and scales from `firmware_model.xcp_map`
(the map the Python slave, the C twin and the Cortex-M4 image share); the CAN IDs,
the bitrate and the value tables (the supervisor's state, the fault codes, the flags)
from the DBC, checked against the map; the identification (``GET_ID``) from
`firmware_model.xcp`. What goes in:

- ``MOD_PAR``: the EPK (the checksum ``GET_ID`` reports) and its address, and a
  ``MEMORY_SEGMENT`` per area of the map: the calibration page (XCP segment 0, the
  RAM working page 0 and the reference page 1), the measurement page, the
  identification strings;
- a ``CHARACTERISTIC`` per field of ``smc_link_q15_t`` per link, and the commit byte; a
  ``MEASUREMENT`` per value the tick computes, each on event channel 0;
- ``COMPU_METHOD``: one per linear scale (raw x LSB in SI units: each Q format's scale),
  a verbal table per DBC value table, ``UNIT``: the SI units they use;
- ``RECORD_LAYOUT``: one a C type (a single value, ``VALUE``);
- ``IF_DATA XCP``: the protocol layer (MAX_CTO, MAX_DTO, byte order, the optional
  commands, the seed-and-key function), dynamic DAQ (the lists, event channel 0 = the
  1 ms tick, the DTOs a tick may send), paging, XCP on CAN (the IDs, one per DAQ list);
  the ``A2ML`` block declares exactly that part of the XCP grammar, so a parser
  checks it.

Physical settings that are not linear in one raw value (zeta feeds a fraction and two
shifts) are left raw here; the rig converts them through ``smc_init_q15``.

The checksum: zlib's CRC-32 of the A2L's bytes with its EPK string empty (a file cannot
hold its own checksum; the EPK line is the one part left out). The EPK is that CRC in hex,
what ``GET_ID`` type 5 (EPK) reports and what the slave holds at ``ADDR_EPK`` (its ID area;
type 0's text, ``tlfm_fw.a2l crc32 <crc>``, names the file with it);
``--id-out`` writes the module the slave takes name and CRC from
(`firmware_model.xcp_a2l_id`), so a new A2L and what ``GET_ID`` reports change together.

The output is a pure function of those sources (no date, no path), so a fresh generation
is byte-identical to the committed files (``tests/tools/test_export_a2l.py``). Without
``--out`` the A2L goes to stdout; an existing file is replaced only with ``--force``. A
bad path prints one line on stderr and exits 2, and nothing is written.
"""

import argparse
import math
import re
import sys
import zlib
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple

from firmware_model import xcp, xcp_map
from firmware_model.xcp_key import RESOURCE_CAL_PAG, RESOURCE_DAQ
from rig.cli import CliError, Parser, check_output, run_main
from rig.wire.dbc import load_dbc
from tools.out_dir import write_file, write_or_print

PROG = "python -m tools.export_a2l"
A2L_NAME = "tlfm_fw"  # the file's name without path and extension: GET_ID type 1
REPO = Path(__file__).resolve().parent.parent
A2L_PATH = REPO / "dbc" / f"{A2L_NAME}.a2l"
ID_PATH = REPO / "firmware_model" / "xcp_a2l_id.py"
GET_ID_EPK = 5  # GET_ID's identification type EPK: the A2L's EPK, read from ADDR_EPK
ADDR_EPK = xcp_map.ID_BASE + xcp.ID_OFFSETS[xcp.ID_TYPES.index(GET_ID_EPK)]
PROJECT = "tlfm"
MODULE = A2L_NAME
XCP_VERSION = 0x0100  # protocol layer 1.0, as CONNECT reports it
XCP_ON_CAN_VERSION = 0x0100
MAX_CTO = 8  # classic CAN
MAX_DTO = 8
T1_MS = 1000  # command timeout a master should wait
SEED_KEY_FUNCTION = "firmware_model.xcp_key.seed_n_key"

# The A2L name of each map C type, and its record layout.
A2L_TYPES = {
    "uint8_t": "UBYTE",
    "int8_t": "SBYTE",
    "uint16_t": "UWORD",
    "int16_t": "SWORD",
    "uint32_t": "ULONG",
    "int32_t": "SLONG",
}

# The standard's optional commands by code (ASAM XCP 1.x, XCP_common's OPTIONAL_CMD enum);
# CONNECT, DISCONNECT, GET_STATUS and SYNCH are every slave's.
STANDARD_OPTIONAL_CMDS = {
    0xFB: "GET_COMM_MODE_INFO", 0xFA: "GET_ID", 0xF9: "SET_REQUEST", 0xF8: "GET_SEED",
    0xF7: "UNLOCK", 0xF6: "SET_MTA", 0xF5: "UPLOAD", 0xF4: "SHORT_UPLOAD",
    0xF3: "BUILD_CHECKSUM", 0xF2: "TRANSPORT_LAYER_CMD", 0xF1: "USER_CMD", 0xF0: "DOWNLOAD",
    0xEF: "DOWNLOAD_NEXT", 0xEE: "DOWNLOAD_MAX", 0xED: "SHORT_DOWNLOAD", 0xEC: "MODIFY_BITS",
    0xEB: "SET_CAL_PAGE", 0xEA: "GET_CAL_PAGE", 0xE9: "GET_PAG_PROCESSOR_INFO",
    0xE8: "GET_SEGMENT_INFO", 0xE7: "GET_PAGE_INFO", 0xE6: "SET_SEGMENT_MODE",
    0xE5: "GET_SEGMENT_MODE", 0xE4: "COPY_CAL_PAGE", 0xE3: "CLEAR_DAQ_LIST",
    0xE2: "SET_DAQ_PTR", 0xE1: "WRITE_DAQ", 0xE0: "SET_DAQ_LIST_MODE",
    0xDF: "GET_DAQ_LIST_MODE", 0xDE: "START_STOP_DAQ_LIST", 0xDD: "START_STOP_SYNCH",
    0xDC: "GET_DAQ_CLOCK", 0xDB: "READ_DAQ", 0xDA: "GET_DAQ_PROCESSOR_INFO",
    0xD9: "GET_DAQ_RESOLUTION_INFO", 0xD8: "GET_DAQ_LIST_INFO", 0xD7: "GET_DAQ_EVENT_INFO",
    0xD6: "FREE_DAQ", 0xD5: "ALLOC_DAQ", 0xD4: "ALLOC_ODT", 0xD3: "ALLOC_ODT_ENTRY",
}  # fmt: skip
DAQ_PID_OFF = 0x20  # GET_DAQ_PROCESSOR_INFO's DAQ_PROPERTIES bit: PID_OFF supported
DAQ_TIMESTAMP = 0x10  # ... timestamps supported
TIMESTAMP_SIZES = {1: "SIZE_BYTE", 2: "SIZE_WORD", 4: "SIZE_DWORD"}
TIMESTAMP_UNITS = {3: "UNIT_1US", 6: "UNIT_1MS"}  # GET_DAQ_RESOLUTION_INFO's unit codes
CHECKSUM_TYPES = {0x09: "XCP_CRC_32"}  # BUILD_CHECKSUM's type codes


def optional_cmds() -> list[str]:
    """The slave's optional commands (its ``CMD_*`` codes) by the standard's names, in code
    order (highest first, as the standard lists them)."""
    codes = {v for n, v in vars(xcp).items() if n.startswith("CMD_") and isinstance(v, int)}
    return [STANDARD_OPTIONAL_CMDS[c] for c in sorted(codes, reverse=True)
            if c in STANDARD_OPTIONAL_CMDS]  # fmt: skip


def a2ml() -> str:
    """The A2ML block, its OPTIONAL_CMD enum from `STANDARD_OPTIONAL_CMDS`."""
    pairs = [f'"{name}" = 0x{code:02X}' for code, name in STANDARD_OPTIONAL_CMDS.items()]
    lines, line = [], "       "
    for pair in pairs:
        if len(line) + len(pair) + 2 > 88:
            lines.append(line.rstrip())
            line = "       "
        line += f" {pair},"
    lines.append(line.rstrip().rstrip(","))
    return A2ML.replace("{optional_cmd_enum}", "\n".join(lines))


# Measurements whose raw values the DBC names: (DBC message, signal).
VALUE_TABLES = {
    "state": ("FwStatus", "FwStatus_State"),
    "fault_code": ("FwStatus", "FwStatus_FaultCode"),
    "fault": ("TorqueCmd", "TorqueCmd_Fault"),
    "sat1": ("TorqueCmd", "TorqueCmd_Sat1"),
    "sat2": ("TorqueCmd", "TorqueCmd_Sat2"),
}

# SI units: (name, display, SI exponents: length, mass, time, current, temperature,
# amount of substance, luminous intensity). A radian is dimensionless.
SI_UNITS = {
    "N m": ("U_N_m", "newton metre", (2, 1, -2, 0, 0, 0, 0)),
    "rad": ("U_rad", "radian", (0, 0, 0, 0, 0, 0, 0)),
    "rad/s": ("U_rad_s", "radian per second", (0, 0, -1, 0, 0, 0, 0)),
    "s": ("U_s", "second", (0, 0, 1, 0, 0, 0, 0)),
}
TICK_S = 0.001  # one control tick

ID_MODULE = '''"""The A2L's identity for GET_ID: its name and CRC-32 (C: ``c/xcp_map.h`` XCP_A2L_*).

Written with the A2L by ``python -m tools.export_a2l --id-out`` (its docstring says what
the CRC covers), so the slave names the file that describes it.
"""

__all__ = ["A2L_CRC32", "A2L_NAME"]

A2L_NAME = "{name}"  # the A2L's file name without path and extension
A2L_CRC32 = 0x{crc:08X}  # CRC-32 (zlib's) of the A2L's bytes, its EPK string empty
'''

# The part of the ASAM XCP grammar (XCP_common and XCP_on_CAN) this A2L uses; a parser
# reads IF_DATA XCP by it.
A2ML = """\
/begin A2ML
  struct Protocol_Layer {
    uint; /* XCP protocol layer version */
    uint; uint; uint; uint; uint; uint; uint; /* T1 .. T7 [ms] */
    uchar; /* MAX_CTO */
    uint; /* MAX_DTO */
    enum { "BYTE_ORDER_MSB_LAST" = 0, "BYTE_ORDER_MSB_FIRST" = 1 };
    enum {
      "ADDRESS_GRANULARITY_BYTE" = 1,
      "ADDRESS_GRANULARITY_WORD" = 2,
      "ADDRESS_GRANULARITY_DWORD" = 4
    };
    taggedstruct {
      ("OPTIONAL_CMD" enum {
{optional_cmd_enum}
      })*;
      "SEED_AND_KEY_EXTERNAL_FUNCTION" char[256];
    };
  };
  struct Segment {
    uchar; /* SEGMENT_NUMBER */
    uchar; /* number of pages */
    uchar; /* ADDRESS_EXTENSION */
    uchar; /* COMPRESSION_METHOD */
    uchar; /* ENCRYPTION_METHOD */
    taggedstruct {
      block "CHECKSUM" struct {
        enum {
          "XCP_ADD_11" = 1, "XCP_ADD_12" = 2, "XCP_ADD_14" = 3, "XCP_ADD_22" = 4,
          "XCP_ADD_24" = 5, "XCP_ADD_44" = 6, "XCP_CRC_16" = 7, "XCP_CRC_16_CITT" = 8,
          "XCP_CRC_32" = 9, "XCP_USER_DEFINED" = 255
        };
        taggedstruct { "MAX_BLOCK_SIZE" ulong; "EXTERNAL_FUNCTION" char[256]; };
      };
      (block "PAGE" struct {
        uchar; /* PAGE_NUMBER */
        enum {
          "ECU_ACCESS_NOT_ALLOWED" = 0, "ECU_ACCESS_WITHOUT_XCP_ONLY" = 1,
          "ECU_ACCESS_WITH_XCP_ONLY" = 2, "ECU_ACCESS_DONT_CARE" = 3
        };
        enum {
          "XCP_READ_ACCESS_NOT_ALLOWED" = 0, "XCP_READ_ACCESS_WITHOUT_ECU_ONLY" = 1,
          "XCP_READ_ACCESS_WITH_ECU_ONLY" = 2, "XCP_READ_ACCESS_DONT_CARE" = 3
        };
        enum {
          "XCP_WRITE_ACCESS_NOT_ALLOWED" = 0, "XCP_WRITE_ACCESS_WITHOUT_ECU_ONLY" = 1,
          "XCP_WRITE_ACCESS_WITH_ECU_ONLY" = 2, "XCP_WRITE_ACCESS_DONT_CARE" = 3
        };
        taggedstruct { "INIT_SEGMENT" uchar; };
      })*;
    };
  };
  struct Daq {
    enum { "STATIC" = 0, "DYNAMIC" = 1 };
    uint; /* MAX_DAQ */
    uint; /* MAX_EVENT_CHANNEL */
    uchar; /* MIN_DAQ */
    enum { "OPTIMISATION_TYPE_DEFAULT" = 0 };
    enum { "ADDRESS_EXTENSION_FREE" = 0, "ADDRESS_EXTENSION_ODT" = 1,
           "ADDRESS_EXTENSION_DAQ" = 3 };
    enum { "IDENTIFICATION_FIELD_TYPE_ABSOLUTE" = 0 };
    enum { "GRANULARITY_ODT_ENTRY_SIZE_DAQ_BYTE" = 1 };
    uchar; /* MAX_ODT_ENTRY_SIZE_DAQ */
    enum { "NO_OVERLOAD_INDICATION" = 0 };
    taggedstruct {
      "PID_OFF_SUPPORTED";
      block "TIMESTAMP_SUPPORTED" struct {
        uint; /* TIMESTAMP_TICKS */
        enum { "NO_TIME_STAMP" = 0, "SIZE_BYTE" = 1, "SIZE_WORD" = 2, "SIZE_DWORD" = 4 };
        enum {
          "UNIT_1NS" = 0, "UNIT_10NS" = 1, "UNIT_100NS" = 2, "UNIT_1US" = 3,
          "UNIT_10US" = 4, "UNIT_100US" = 5, "UNIT_1MS" = 6, "UNIT_10MS" = 7,
          "UNIT_100MS" = 8, "UNIT_1S" = 9
        };
        taggedstruct { "TIMESTAMP_FIXED"; };
      };
      (block "EVENT" struct {
        char[101]; /* EVENT_CHANNEL_NAME */
        char[9]; /* EVENT_CHANNEL_SHORT_NAME */
        uint; /* EVENT_CHANNEL_NUMBER */
        enum { "DAQ" = 1, "STIM" = 2, "DAQ_STIM" = 3 };
        uchar; /* MAX_DAQ_LIST */
        uchar; /* EVENT_CHANNEL_TIME_CYCLE */
        uchar; /* EVENT_CHANNEL_TIME_UNIT */
        uchar; /* EVENT_CHANNEL_PRIORITY */
      })*;
    };
  };
  taggedunion Daq_Event {
    "FIXED_EVENT_LIST" taggedstruct { ("EVENT" uint)*; };
  };
  struct Pag {
    uchar; /* MAX_SEGMENTS */
    taggedstruct { "FREEZE_SUPPORTED"; };
  };
  taggedstruct Common_Parameters {
    block "PROTOCOL_LAYER" struct Protocol_Layer;
    block "SEGMENT" struct Segment;
    block "DAQ" struct Daq;
    block "PAG" struct Pag;
    block "DAQ_EVENT" taggedunion Daq_Event;
  };
  struct CAN_Parameters {
    uint; /* XCP on CAN version */
    taggedstruct {
      "CAN_ID_MASTER" ulong; /* CMD/STIM CAN-ID, master -> slave */
      "CAN_ID_SLAVE" ulong; /* RES/ERR/EV/SERV CAN-ID, slave -> master */
      "BAUDRATE" ulong; /* [Hz] */
      "MAX_DLC_REQUIRED";
      (block "DAQ_LIST_CAN_ID" struct {
        uint; /* DAQ_LIST_NUMBER */
        taggedstruct { "VARIABLE"; "FIXED" ulong; };
      })*;
    };
  };
  block "IF_DATA" taggedunion if_data {
    "XCP" struct {
      taggedstruct Common_Parameters;
      taggedstruct {
        block "XCP_ON_CAN" struct {
          struct CAN_Parameters;
          taggedstruct Common_Parameters;
        };
      };
    };
  };
/end A2ML"""


class Linear(NamedTuple):
    """A linear COMPU_METHOD: physical = ``factor`` x raw, in ``unit``."""

    factor: float
    unit: str


class Can(NamedTuple):
    """What the A2L takes from the DBC: the XCP IDs, the bitrate, the value tables."""

    cmd_id: int
    res_id: int
    daq_ids: tuple[int, ...]
    bitrate: int
    tables: dict[str, dict[int, str]]  # measurement name -> raw value -> name


def _num(x: float) -> str:
    """A float as the shortest text that reads back to it (every scale here is exact)."""
    return str(int(x)) if x == int(x) and abs(x) < 2**53 else repr(x)


def _hex(x: int) -> str:
    return f"0x{x:X}"


def _slug(unit: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in unit) or "1"


def compu_name(c: Linear) -> str:
    """``CM_<unit>_Q<n>`` for raw x 2**-n in ``unit``; ``CM_<unit>`` for raw x 1."""
    n = -math.log2(c.factor)
    if n != int(n):
        raise ValueError(f"scale {c.factor!r} is not a power of two")
    stem = f"CM_{_slug(c.unit)}" if c.unit else "CM"
    return f"{stem}_Q{int(n)}" if n else (stem if c.unit else "CM_RAW")


def _digits(factor: float) -> int:
    """Decimals that show one LSB of ``factor``."""
    return max(0, math.ceil(-math.log10(factor))) if factor < 1 else 0


def _format(factor: float, ctype: str) -> str:
    size = xcp_map.CTYPES[ctype].size
    digits = _digits(factor)
    length = len(str(2 ** (8 * size))) + digits + 2
    return f'"%{length}.{digits}"'


def dbc_facts() -> Can:
    """The XCP IDs, the bitrate and the value tables from the DBC, checked against the map."""
    db = load_dbc()
    cmd = db.get_message_by_name("XcpCmd").frame_id
    res = db.get_message_by_name("XcpRes").frame_id
    daq = tuple(db.get_message_by_name(f"XcpDaq{i}").frame_id for i in range(xcp_map.MAX_DAQ))
    if (cmd, res, daq) != (xcp_map.XCP_CMD_ID, xcp_map.XCP_RES_ID, xcp_map.XCP_DAQ_IDS):
        raise CliError(
            "the DBC's XCP IDs disagree with firmware_model.xcp_map: "
            f"{_hex(cmd)}, {_hex(res)}, {[_hex(i) for i in daq]}"
        )
    tables: dict[str, dict[int, str]] = {}
    for name, (msg, sig) in VALUE_TABLES.items():
        choices = db.get_message_by_name(msg).get_signal_by_name(sig).choices or {}
        tables[name] = {int(k): str(v) for k, v in sorted(choices.items())}
    return Can(cmd, res, daq, int(db.dbc.attributes["Baudrate"].value), tables)


# -- the blocks -------------------------------------------------------------------------------


def _block(head: str, body: Iterable[str]) -> list[str]:
    """``/begin HEAD``, the body indented by two, ``/end KEYWORD``."""
    keyword = head.split()[0]
    return [f"/begin {head}", *(f"  {line}" if line else "" for line in body), f"/end {keyword}"]


def _mod_common() -> list[str]:
    return _block(
        'MOD_COMMON "little-endian, natural alignment (Arm EABI)"',
        [
            "BYTE_ORDER MSB_LAST",
            "ALIGNMENT_BYTE 1",
            "ALIGNMENT_WORD 2",
            "ALIGNMENT_LONG 4",
            "ALIGNMENT_INT64 8",
            "ALIGNMENT_FLOAT32_IEEE 4",
            "ALIGNMENT_FLOAT64_IEEE 8",
        ],
    )


def _page(n: int, ecu: str, write: str) -> list[str]:
    return _block(
        f"PAGE {n} ECU_ACCESS_{ecu} XCP_READ_ACCESS_DONT_CARE XCP_WRITE_ACCESS_{write}", []
    )


def _cal_segment() -> list[str]:
    # Page 0: the RAM working page the controller runs on and the master writes; page 1:
    # the reference page (the gains the firmware was built with), read-only.
    segment = _block(
        "SEGMENT 0 2 0 0 0",
        [
            *_block(f"CHECKSUM {CHECKSUM_TYPES[xcp.CHECKSUM_CRC_32]}", []),
            *_page(0, "DONT_CARE", "DONT_CARE"),
            *_page(1, "NOT_ALLOWED", "NOT_ALLOWED"),
        ],
    )
    return _block(
        f'MEMORY_SEGMENT xcp_cal "calibration page: two smc_link_q15_t and the commit byte" '
        f"DATA RAM INTERN {_hex(xcp_map.CAL_BASE)} {_hex(xcp_map.CAL_SIZE)} -1 -1 -1 -1 -1",
        _block("IF_DATA XCP", segment),
    )


def _mod_par(epk: str, addr_epk: int) -> list[str]:
    body = [
        f'VERSION "{MODULE}"',
        f"ADDR_EPK {_hex(addr_epk)}",
        f'EPK "{epk}"',
        'CPU_TYPE "Cortex-M4 (MPS2 AN386); the Python model and the SIL node share its map"',
        *_cal_segment(),
        *_block(
            f'MEMORY_SEGMENT xcp_meas "measurement page: what the last tick computed" '
            f"VARIABLES RAM INTERN {_hex(xcp_map.MEAS_BASE)} {_hex(xcp_map.MEAS_SIZE)} "
            "-1 -1 -1 -1 -1",
            [],
        ),
        *_block(
            f'MEMORY_SEGMENT xcp_id "GET_ID identification strings" '
            f"DATA FLASH INTERN {_hex(xcp_map.ID_BASE)} {_hex(xcp_map.ID_SIZE)} -1 -1 -1 -1 -1",
            [],
        ),
    ]
    return _block('MOD_PAR "the XCP memory map (firmware_model.xcp_map)"', body)


def _protocol_layer() -> list[str]:
    return _block(
        "PROTOCOL_LAYER",
        [
            f"0x{XCP_VERSION:04X} /* XCP protocol layer version */",
            f"{T1_MS} 0 0 0 0 0 0 /* T1 .. T7 [ms] */",
            f"{MAX_CTO} /* MAX_CTO */ {MAX_DTO} /* MAX_DTO */",
            "BYTE_ORDER_MSB_LAST",
            "ADDRESS_GRANULARITY_BYTE",
            *(f"OPTIONAL_CMD {c}" for c in optional_cmds()),
            f'SEED_AND_KEY_EXTERNAL_FUNCTION "{SEED_KEY_FUNCTION}" '
            f"/* resources 0x{RESOURCE_CAL_PAG:02X} CAL/PAG, 0x{RESOURCE_DAQ:02X} DAQ */",
        ],
    )


def _daq_options() -> list[str]:
    """The DAQ block's optional part: what GET_DAQ_PROCESSOR_INFO's properties announce."""
    out = ["PID_OFF_SUPPORTED"] if xcp.DAQ_PROPERTIES & DAQ_PID_OFF else []
    if xcp.DAQ_PROPERTIES & DAQ_TIMESTAMP:
        size = TIMESTAMP_SIZES[xcp.TIMESTAMP_SIZE]
        unit = TIMESTAMP_UNITS[xcp.TIMESTAMP_MODE >> 4]
        out += _block(f"TIMESTAMP_SUPPORTED {xcp.TIMESTAMP_TICKS} {size} {unit}", [])
    return out


def _daq() -> list[str]:
    # One event: the control tick, every EVENT_CYCLE x EVENT_UNIT (1 x 1 ms).
    event = _block(
        f'EVENT "control tick" "{xcp.EVENT_NAME}" {xcp_map.DAQ_EVENT_TICK} DAQ '
        f"{xcp_map.MAX_DAQ} {xcp.EVENT_CYCLE} {xcp.EVENT_UNIT} {xcp.EVENT_PRIORITY}",
        [],
    )
    return _block(
        f"DAQ DYNAMIC {xcp_map.MAX_DAQ} /* MAX_DAQ */ 1 /* MAX_EVENT_CHANNEL */ 0 /* MIN_DAQ */",
        [
            "OPTIMISATION_TYPE_DEFAULT ADDRESS_EXTENSION_FREE IDENTIFICATION_FIELD_TYPE_ABSOLUTE",
            f"GRANULARITY_ODT_ENTRY_SIZE_DAQ_BYTE {xcp_map.MAX_ODT_ENTRY_SIZE} "
            "/* MAX_ODT_ENTRY_SIZE_DAQ */ NO_OVERLOAD_INDICATION",
            f"/* DTOs a tick, all lists together: at most the slave's max_dto "
            f"({xcp.XCP_MAX_DTO_DEFAULT} unless configured, {xcp_map.MAX_DTO_PER_TICK} at most); "
            "an ALLOC_ODT beyond it is refused with ERR_MEMORY_OVERFLOW */",
            *_daq_options(),
            *event,
        ],
    )


def _xcp_on_can(can: Can) -> list[str]:
    lists: list[str] = []
    for n, daq_id in enumerate(can.daq_ids):
        lists += _block(f"DAQ_LIST_CAN_ID {n} FIXED {_hex(daq_id)}", [])
    return _block(
        f"XCP_ON_CAN 0x{XCP_ON_CAN_VERSION:04X}",
        [
            f"CAN_ID_MASTER {_hex(can.cmd_id)} /* CMD, XcpCmd */",
            f"CAN_ID_SLAVE {_hex(can.res_id)} /* RES, ERR, EV: XcpRes */",
            f"BAUDRATE {can.bitrate}",
            *lists,
        ],
    )


def _if_data(can: Can) -> list[str]:
    return _block(
        "IF_DATA XCP",
        [*_protocol_layer(), *_block("PAG 1 /* MAX_SEGMENTS */", []), *_daq(),
         *_xcp_on_can(can)],
    )  # fmt: skip


def _units() -> list[str]:
    out: list[str] = []
    for display, (name, long_name, exps) in SI_UNITS.items():
        out += _block(
            f'UNIT {name} "{long_name}" "{display}" EXTENDED_SI',
            ["SI_EXPONENTS " + " ".join(map(str, exps))],
        )
    out += _block(
        'UNIT U_tick "control tick" "tick" DERIVED',
        [
            f"REF_UNIT {SI_UNITS['s'][0]}",
            f"UNIT_CONVERSION {_num(TICK_S)} 0 /* s = {TICK_S} x tick */",
        ],
    )
    return out


def _ref_unit(unit: str) -> list[str]:
    if unit in SI_UNITS:
        return [f"REF_UNIT {SI_UNITS[unit][0]}"]
    return ["REF_UNIT U_tick"] if unit == "tick" else []


def _linear_method(c: Linear) -> list[str]:
    scale = f"raw x {_num(c.factor)} {c.unit}".rstrip()
    if c.factor == 1.0:
        head = f'COMPU_METHOD {compu_name(c)} "{scale}" IDENTICAL "%10.0" "{c.unit}"'
        return _block(head, _ref_unit(c.unit))
    head = f'COMPU_METHOD {compu_name(c)} "{scale}" LINEAR "%12.{_digits(c.factor)}" "{c.unit}"'
    return _block(head, [f"COEFFS_LINEAR {_num(c.factor)} 0", *_ref_unit(c.unit)])


def _verbal(name: str, table: dict[int, str]) -> list[str]:
    pairs = [f'{raw} "{text}"' for raw, text in table.items()]
    out = _block(
        f'COMPU_METHOD CM_{name} "DBC value table" TAB_VERB "%4.0" ""', [f"COMPU_TAB_REF VT_{name}"]
    )
    out += _block(f'COMPU_VTAB VT_{name} "DBC value table" TAB_VERB {len(table)}', pairs)
    return out


def _linears() -> list[Linear]:
    seen: dict[Linear, None] = {}
    for f in xcp_map.LINK_FIELDS:
        seen[Linear(f.factor, f.unit)] = None
    for m in xcp_map.MEASUREMENTS:
        seen[Linear(m.factor, m.unit)] = None
    seen[Linear(1.0, "")] = None  # the commit byte
    return list(seen)


def _compu_methods(can: Can) -> list[str]:
    out: list[str] = []
    for c in _linears():
        out += _linear_method(c)
    for name, table in can.tables.items():
        out += _verbal(name, table)
    return out


def _record_layouts() -> list[str]:
    out: list[str] = []
    for a2l in dict.fromkeys(A2L_TYPES.values()):
        out += _block(f"RECORD_LAYOUT RL_VALUE_{a2l} FNC_VALUES 1 {a2l} COLUMN_DIR DIRECT", [])
    return out


def _raw_range(ctype: str) -> tuple[int, int]:
    t = xcp_map.CTYPES[ctype]
    bits = 8 * t.size
    return (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if t.signed else (0, 2**bits - 1)


def _characteristic(name: str, comment: str, address: int, ctype: str, conv: str,
                    lo: float, hi: float) -> list[str]:  # fmt: skip
    a2l = A2L_TYPES[ctype]
    return _block(
        f'CHARACTERISTIC {name} "{comment}" VALUE {_hex(address)} RL_VALUE_{a2l} 0 {conv} '
        f"{_num(lo)} {_num(hi)}",
        [],
    )


def _characteristics() -> list[str]:
    out: list[str] = []
    for c in xcp_map.CAL_FIELDS:
        f = c.spec
        conv = compu_name(Linear(f.factor, f.unit))
        comment = f"link {c.link}: {f.comment}, raw {f.raw_min}..{f.raw_max}"
        out += _characteristic(c.name, comment, c.address, f.ctype, conv,
                               f.raw_min * f.factor, f.raw_max * f.factor)  # fmt: skip
    out += _characteristic(
        "cal_commit",
        f"commit byte: write {xcp_map.COMMIT_REQUEST} last to take the staged page at the next "
        f"tick; reads {xcp_map.COMMIT_IDLE} once taken",
        xcp_map.CAL_COMMIT,
        "uint8_t",
        "CM_RAW",
        xcp_map.COMMIT_IDLE,
        xcp_map.COMMIT_REQUEST,
    )
    return out


def _measurement(m: xcp_map.Measurement, can: Can) -> list[str]:
    lo, hi = _raw_range(m.ctype)
    conv = f"CM_{m.name}" if m.name in can.tables else compu_name(Linear(m.factor, m.unit))
    event = _block(
        "IF_DATA XCP",
        _block(f"DAQ_EVENT FIXED_EVENT_LIST EVENT {xcp_map.DAQ_EVENT_TICK}", []),
    )
    return _block(
        f'MEASUREMENT {m.name} "{m.comment} ({m.source})" {A2L_TYPES[m.ctype]} {conv} 0 0 '
        f"{_num(lo * m.factor)} {_num(hi * m.factor)}",
        [f"ECU_ADDRESS {_hex(m.address)}", f"FORMAT {_format(m.factor, m.ctype)}", *event],
    )


def _groups() -> list[str]:
    gains = _block("REF_CHARACTERISTIC", [*(c.name for c in xcp_map.CAL_FIELDS), "cal_commit"])
    signals = _block("REF_MEASUREMENT", [m.name for m in xcp_map.MEASUREMENTS])
    return [
        *_block('GROUP gains "the calibration page: the gain set and its commit byte"',
                ["ROOT", *gains]),
        *_block('GROUP tick "what each control tick computed"', ["ROOT", *signals]),
    ]  # fmt: skip


def render_a2l(epk: str, addr_epk: int) -> str:
    """The A2L text: the map, the DBC's facts, and the EPK ``GET_ID`` reports at ``addr_epk``."""
    can = dbc_facts()
    module = [
        *a2ml().splitlines(),
        *_mod_common(),
        *_mod_par(epk, addr_epk),
        *_if_data(can),
        *_units(),
        *_compu_methods(can),
        *_record_layouts(),
        *_characteristics(),
        *(line for m in xcp_map.MEASUREMENTS for line in _measurement(m, can)),
        *_groups(),
    ]
    lines = [
        "/* The firmware's XCP description, by python -m tools.export_a2l: do not edit */",
        "ASAP2_VERSION 1 71",
        *_block(
            f'PROJECT {PROJECT} "Q15 sliding-mode controller of a two-link flexible manipulator"',
            _block(f'MODULE {MODULE} "the firmware: its XCP on CAN slave"', module),
        ),
    ]
    return "\n".join(lines) + "\n"


def epk_text(crc: int) -> str:
    """The EPK: what ``GET_ID`` type 5 (EPK) reports (`firmware_model.xcp.ID_CRC`), the CRC."""
    return f"{crc:08x}"


def a2l_crc(text: str) -> int:
    """The A2L's CRC-32 (zlib's) over its bytes with the EPK string empty (``EPK ""``):
    a file cannot hold its own checksum, so the EPK line is the one part it leaves out."""
    body = re.sub(r'^(\s*EPK )".*"$', r'\1""', text, count=1, flags=re.M)
    return zlib.crc32(body.encode("ascii"))


def generate() -> tuple[str, int]:
    """The A2L and its CRC (what ``GET_ID`` reports once `id_module` is written)."""
    crc = a2l_crc(render_a2l("", ADDR_EPK))
    text = render_a2l(epk_text(crc), ADDR_EPK)
    assert a2l_crc(text) == crc
    return text, crc


def id_module(crc: int) -> str:
    """``firmware_model/xcp_a2l_id.py`` for the A2L's CRC."""
    return ID_MODULE.format(name=A2L_NAME, crc=crc)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, help="A2L to write (default: stdout)")
    p.add_argument(
        "--id-out",
        type=Path,
        help="also write the slave's GET_ID module (firmware_model/xcp_a2l_id.py) for this A2L",
    )
    p.add_argument("--force", action="store_true", help="overwrite an existing --out, --id-out")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    check_output(args.out, args.force, "--out")
    check_output(args.id_out, args.force, "--id-out")
    text, crc = generate()
    write_or_print(args.out, text)
    if args.id_out is not None:
        write_file(args.id_out, id_module(crc), "--id-out")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(PROG, main, None))
