"""The C twin (``firmware_model/c``) through ctypes: struct mirrors, signatures, a node.

One binding for everyone who runs the C firmware in this process:
``tests/firmware_model/test_c_twin.py`` (against the UBSan build) and
``rig.replay`` (against the plain one). The struct mirrors follow ``fw.h``,
``fw_node.h`` and ``smc_q15.h`` field for field; `check_abi` compares their
sizes and offsets with the ones ``test/abi.c`` compiled into the library, so a
header change that is not mirrored here fails at load, not as wrong numbers.

`CNode` is the C node (``fw.c`` + ``fw_node.c``) with the interface of
`firmware_model.fw_node.FirmwareNode` (``on_frame``, ``both_fresh``, ``tick``).

`cached_library` builds ``libtlfm_fw.so`` with the C directory's Makefile into
a cache folder named by a digest of the C sources, ``$XDG_CACHE_HOME/tlfm-hil/
c-twin/<digest>/`` (``~/.cache/tlfm-hil/...`` by default), so a changed source
is a new build and a checkout never loads another checkout's library. The
build goes to a temporary folder first and is moved into place whole: two
processes building at once never load half a file.
"""

__all__ = [
    "ABI_OFFSETS",
    "ABI_STRUCTS",
    "C_DIR",
    "FW_NODE_MAX_FRAMES",
    "LIBRARY",
    "SIGNATURES",
    "CNode",
    "CTwinError",
    "FwC",
    "FwConfigC",
    "FwFrameC",
    "FwLinkC",
    "FwOutC",
    "FwStatusC",
    "LawOutC",
    "SmcC",
    "SmcLinkC",
    "StepOutC",
    "XcpC",
    "bind",
    "cache_dir",
    "cached_library",
    "check_abi",
    "find_compiler",
    "library_path",
    "link_c",
    "load",
    "load_sized",
    "smc_c",
    "source_digest",
    "u8_array",
]

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Mapping
from ctypes import (
    POINTER,
    Structure,
    byref,
    c_bool,
    c_int8,
    c_int16,
    c_int32,
    c_int64,
    c_uint8,
    c_uint16,
    c_uint32,
)
from dataclasses import fields
from pathlib import Path
from typing import Any

import firmware_model
from firmware_model import supervisor, xcp_map
from firmware_model.smc_q15 import SmcLinkQ15, SmcQ15
from firmware_model.supervisor import FwConfig

C_DIR = Path(firmware_model.__file__).resolve().parent / "c"
FW_NODE_MAX_FRAMES = 2 + xcp_map.MAX_DTO_PER_TICK  # fw_node.h: torque, status, the DTOs
LIBRARY = "libtlfm_fw.so"  # the plain build (-O2); the Makefile's lib target also builds UBSan's
BUILD_TIMEOUT_S = 300


class CTwinError(Exception):
    """The C twin could not be built or loaded: the message says why and what to do."""


# -- ctypes mirrors of the C structs (sizes and offsets checked against test/abi.c) --------


class SmcLinkC(Structure):
    _fields_ = [
        ("thd_fract", c_int16),
        ("thd_rshift", c_uint8),
        ("ph_fract", c_int16),
        ("ph_rshift", c_uint8),
        ("zeta_fract", c_int16),
        ("zeta_lshift", c_uint8),
        ("zeta_rshift", c_uint8),
        ("k_sw", c_int16),
        ("u_lim", c_int16),
        ("bl_fract", c_int16),
        ("bl_rshift", c_uint8),
    ]


class SmcC(Structure):
    _fields_ = [
        ("link1", SmcLinkC),
        ("link2", SmcLinkC),
        ("boundary", c_bool),
        ("ticks", c_uint32),
        ("sat_count", c_uint16),
    ]


class LawOutC(Structure):
    _fields_ = [
        ("u", c_int16),
        ("sgn_s", c_int32),
        ("s_zeta", c_int64),
        ("s_acc", c_int64),
        ("sw", c_int32),
        ("k_term", c_int32),
        ("t_thd", c_int32),
        ("t_ph", c_int32),
        ("acc", c_int32),
    ]


class StepOutC(Structure):
    _fields_ = [
        ("u1", c_int16),
        ("u2", c_int16),
        ("sat1", c_uint8),
        ("sat2", c_uint8),
        ("sgn1", c_int8),
        ("sgn2", c_int8),
        ("s1", c_int32),
        ("s2", c_int32),
        ("u_eq1", c_int32),
        ("u_eq2", c_int32),
        ("u_sw1", c_int32),
        ("u_sw2", c_int32),
    ]


class XcpC(Structure):
    _fields_ = [
        ("max_dto", c_uint8),
        ("connected", c_uint8),
        ("locked", c_uint8),
        ("seed_resource", c_uint8),
        ("xcp_page", c_uint8),
        ("alloc", c_uint8),
        ("n_daq", c_uint8),
        ("n_odt", c_uint8),
        ("n_entry", c_uint8),
        ("ptr_valid", c_uint8),
        ("ptr_daq", c_uint8),
        ("ptr_odt", c_uint8),
        ("ptr_entry", c_uint8),
        ("res_len", c_uint8),
        ("seed_state", c_uint32),
        ("seed", c_uint32),
        ("mta", c_uint32),
        ("cal_commits", c_uint32),
        ("clock", c_uint32),
        ("cal_work", POINTER(c_uint8)),
        ("cal_run", c_uint8 * xcp_map.CAL_SIZE),
        ("cal_ref", c_uint8 * xcp_map.CAL_SIZE),
        ("meas", POINTER(c_uint8)),
        ("daq_first_odt", c_uint8 * xcp_map.MAX_DAQ),
        ("daq_odt_count", c_uint8 * xcp_map.MAX_DAQ),
        ("daq_mode", c_uint8 * xcp_map.MAX_DAQ),
        ("daq_running", c_uint8 * xcp_map.MAX_DAQ),
        ("daq_selected", c_uint8 * xcp_map.MAX_DAQ),
        ("odt_first_entry", c_uint8 * xcp_map.MAX_DTO_PER_TICK),
        ("odt_entry_count", c_uint8 * xcp_map.MAX_DTO_PER_TICK),
        ("entry_size", c_uint8 * xcp_map.MAX_ODT_ENTRIES),
        ("entry_addr", c_uint32 * xcp_map.MAX_ODT_ENTRIES),
        ("res", c_uint8 * 8),
        ("cal_work_ram", c_uint8 * xcp_map.CAL_SIZE),
        ("meas_ram", c_uint8 * xcp_map.MEAS_SIZE),
    ]


class FwConfigC(Structure):
    _fields_ = [
        ("watchdog_ticks", c_uint8),
        ("latch", c_bool),
        ("clear_ticks", c_uint16),
        ("xcp_max_dto", c_uint8),
    ]


class FwLinkC(Structure):
    _fields_ = [
        ("counter", c_int8),
        ("th", c_int16),
        ("thd", c_int16),
        ("ph", c_int16),
        ("valid", c_uint8),
        ("fresh", c_uint8),
        ("age", c_uint16),
        ("last_reject", c_uint8),
    ]


class FwC(Structure):
    _fields_ = [
        ("cfg", FwConfigC),
        ("smc", SmcC),
        ("state", c_uint8),
        ("fault_code", c_uint8),
        ("link1", FwLinkC),
        ("link2", FwLinkC),
        ("seq", c_uint16),
        ("tx_counter", c_uint8),
        ("good_ticks", c_uint16),
        ("ticks", c_uint32),
        ("rx_ok", c_uint32),
        ("rx_rejected", c_uint32),
        ("rejects", c_uint32 * supervisor.N_REASONS),
        ("lost_frames", c_uint32),
        ("trips", c_uint32),
        ("trip_tick", c_uint32),
        ("xcp", XcpC),
    ]


class FwOutC(Structure):
    # fw_out_t (fw.h) is the step's smc_out_q15_t with the safe-state flag after the
    # saturation flags.
    _fields_ = [*StepOutC._fields_[:4], ("fault", c_uint8), *StepOutC._fields_[4:]]


class FwStatusC(Structure):
    _fields_ = [
        ("state", c_uint8),
        ("fault_code", c_uint8),
        ("rx_ok", c_uint16),
        ("rx_rejected", c_uint16),
        ("ticks", c_uint16),
        ("sat_count", c_uint8),
    ]


class FwFrameC(Structure):
    _fields_ = [("id", c_uint32), ("len", c_uint8), ("data", c_uint8 * 8)]


# C type name -> its mirror; (C type, field) -> the mirror's field, as test/abi.c exports them.
ABI_STRUCTS: dict[str, type[Structure]] = {
    "smc_link_q15_t": SmcLinkC,
    "smc_q15_t": SmcC,
    "smc_law_out_q15_t": LawOutC,
    "smc_out_q15_t": StepOutC,
    "fw_config_t": FwConfigC,
    "fw_link_t": FwLinkC,
    "fw_t": FwC,
    "fw_out_t": FwOutC,
    "fw_status_t": FwStatusC,
    "fw_frame_t": FwFrameC,
    "xcp_t": XcpC,
}
ABI_OFFSETS: dict[tuple[str, str], Any] = {
    ("smc_q15_t", "ticks"): SmcC.ticks,
    ("smc_q15_t", "sat_count"): SmcC.sat_count,
    ("smc_law_out_q15_t", "acc"): LawOutC.acc,
    ("fw_t", "smc"): FwC.smc,
    ("fw_t", "link1"): FwC.link1,
    ("fw_t", "link2"): FwC.link2,
    ("fw_t", "ticks"): FwC.ticks,
    ("fw_t", "rejects"): FwC.rejects,
    ("fw_t", "trip_tick"): FwC.trip_tick,
    ("fw_t", "xcp"): FwC.xcp,
    ("xcp_t", "seed_state"): XcpC.seed_state,
    ("xcp_t", "cal_work"): XcpC.cal_work,
    ("xcp_t", "entry_addr"): XcpC.entry_addr,
    ("xcp_t", "res"): XcpC.res,
}
LINK_FIELDS = tuple(f.name for f in fields(SmcLinkQ15))

_I16, _I32, _I64, _U8, _U16, _U32 = c_int16, c_int32, c_int64, c_uint8, c_uint16, c_uint32
# Every exported function: name -> (restype, argtypes).
SIGNATURES: dict[str, tuple[Any, list[Any]]] = {
    "ssat": (_I32, [_I32, _U32]),
    "clip": (_I32, [_I32, _I32, _I32]),
    "clip_q63": (_I64, [_I64, _I64, _I64]),
    "add_q15": (_I16, [_I16, _I16]),
    "sub_q15": (_I16, [_I16, _I16]),
    "mult_q15": (_I16, [_I16, _I16]),
    "scale_q15": (_I16, [_I16, _I16, _I32]),
    "shift_q15": (_I16, [_I16, _I32]),
    "negate_q15": (_I16, [_I16]),
    "abs_q15": (_I16, [_I16]),
    "sign": (_I32, [_I64]),
    "e2e_p2_crc": (_U8, [POINTER(_U8), POINTER(_U8)]),
    "smc_reset_q15": (None, [POINTER(SmcC)]),
    "smc_law_q15": (None, [POINTER(SmcLinkC), c_bool, _I16, _I16, _I16, POINTER(LawOutC)]),
    "smc_step_q15": (None, [POINTER(SmcC), *([_I16] * 6), POINTER(StepOutC)]),
    "fw_init": (c_int32, [POINTER(FwC), POINTER(FwConfigC), POINTER(SmcC)]),
    "fw_reset": (None, [POINTER(FwC)]),
    "fw_rx": (_U8, [POINTER(FwC), _U32, c_bool, c_bool, c_bool, POINTER(_U8), _U8]),
    "fw_tick": (None, [POINTER(FwC), POINTER(FwOutC)]),
    "fw_status": (None, [POINTER(FwC), POINTER(FwStatusC)]),
    "fw_node_on_frame": (_U8, [POINTER(FwC), _U32, c_bool, c_bool, c_bool, POINTER(_U8), _U8]),
    "fw_node_reply": (_U32, [POINTER(FwC), POINTER(FwFrameC)]),
    "fw_node_both_fresh": (c_bool, [POINTER(FwC)]),
    "xcp_key": (_U32, [_U8, _U32]),
    "xcp_init": (c_int32, [POINTER(XcpC), _U8, POINTER(SmcC)]),
    "xcp_use_pages": (None, [POINTER(XcpC), POINTER(_U8), POINTER(_U8)]),
    "xcp_owns": (_U8, [_U32, c_bool, c_bool, c_bool]),
    "xcp_crc32": (_U32, [POINTER(XcpC), _U8, _U32, _U32]),
    "xcp_on_cto": (_U8, [POINTER(XcpC), POINTER(_U8), _U8]),
    "xcp_take": (_U8, [POINTER(XcpC), POINTER(SmcC)]),
    "xcp_meas_put": (None, [POINTER(XcpC), _U32, _U32, _U8]),
    "xcp_event": (_U32, [POINTER(XcpC), POINTER(FwFrameC)]),
    "fw_node_tick": (_U32, [POINTER(FwC), POINTER(FwOutC), POINTER(FwFrameC)]),
    "rig_link_is_control": (c_bool, [_U32, c_bool, c_bool, POINTER(_U8), _U8, _U8]),
    "rig_link_marker_seq": (c_bool, [_U32, c_bool, c_bool, POINTER(_U8), _U8, POINTER(_U16)]),
}


def bind(lib: ctypes.CDLL) -> ctypes.CDLL:
    """Set the restype and argtypes of every function in `SIGNATURES`; returns ``lib``."""
    for name, (restype, argtypes) in SIGNATURES.items():
        fn = getattr(lib, name)
        fn.restype = restype
        fn.argtypes = argtypes
    return lib


def check_abi(lib: ctypes.CDLL) -> list[str]:
    """The mirrors whose size or offset differs from the library's (empty: all agree)."""
    bad = []
    for name, struct in ABI_STRUCTS.items():
        if c_uint32.in_dll(lib, f"abi_sizeof_{name}").value != ctypes.sizeof(struct):
            bad.append(f"sizeof({name})")
    for (name, field), desc in ABI_OFFSETS.items():
        if c_uint32.in_dll(lib, f"abi_offsetof_{name}_{field}").value != desc.offset:
            bad.append(f"offsetof({name}, {field})")
    return bad


# -- conversions ---------------------------------------------------------------------------


def link_c(c: SmcLinkQ15) -> SmcLinkC:
    """The C ``smc_link_q15_t`` of a Python link's coefficients."""
    return SmcLinkC(*(int(getattr(c, f)) for f in LINK_FIELDS))


def smc_c(s: SmcQ15) -> SmcC:
    """The C ``smc_q15_t`` of a Python controller instance."""
    return SmcC(link_c(s.link1), link_c(s.link2), bool(s.boundary), s.ticks, s.sat_count)


def u8_array(data: bytes) -> Any:
    """A ``uint8_t[]`` copy of ``data`` (one byte at least, so a 0-byte frame has a pointer)."""
    return (c_uint8 * max(len(data), 1)).from_buffer_copy(data.ljust(1, b"\0"))


class CNode:
    """The C firmware node (fw.c + fw_node.c) with FirmwareNode's interface.

    Parameters
    ----------
    lib : ctypes.CDLL
        The library, bound (`load` or `bind`).
    smc : SmcQ15
        Controller instance; copied into the C ``fw_t``.
    cfg : FwConfig
        Supervisor parameters.
    """

    def __init__(self, lib: ctypes.CDLL, smc: SmcQ15, cfg: FwConfig) -> None:
        self.lib = lib
        self.fw = FwC()
        self.cfg = FwConfigC(cfg.watchdog_ticks, cfg.latch, cfg.clear_ticks, cfg.xcp_max_dto)
        s = smc_c(smc)
        if lib.fw_init(byref(self.fw), byref(self.cfg), byref(s)) != 0:
            raise ValueError(f"fw_init refused {cfg}")
        self.last: tuple[int, ...] = (0,) * len(FwOutC._fields_)

    def on_frame(
        self, can_id: int, is_extended: bool, is_remote: bool, is_error: bool, data: bytes
    ) -> int:
        """``fw_node_on_frame``: RX_OK or the REJ_* reason."""
        result: int = self.lib.fw_node_on_frame(
            byref(self.fw), can_id, is_extended, is_remote, is_error, u8_array(data), len(data)
        )
        return result

    def rx(
        self, can_id: int, is_extended: bool, is_remote: bool, is_error: bool, data: bytes
    ) -> int:
        """``fw_rx`` itself, without the node's echo filter."""
        result: int = self.lib.fw_rx(
            byref(self.fw), can_id, is_extended, is_remote, is_error, u8_array(data), len(data)
        )
        return result

    def reply(self) -> list[tuple[int, bytes]]:
        """``fw_node_reply``: the XCP response to the last command, if any."""
        frame = FwFrameC()
        if self.lib.fw_node_reply(byref(self.fw), byref(frame)) == 0:
            return []
        return [(frame.id, bytes(frame.data[: frame.len]))]

    def both_fresh(self) -> bool:
        """``fw_node_both_fresh``: the lock-step trigger."""
        return bool(self.lib.fw_node_both_fresh(byref(self.fw)))

    def tick(self) -> list[tuple[int, bytes]]:
        """``fw_node_tick``: the frames to send, as (can_id, data)."""
        out = FwOutC()
        frames = (FwFrameC * FW_NODE_MAX_FRAMES)()
        n = self.lib.fw_node_tick(byref(self.fw), byref(out), frames)
        self.last = tuple(getattr(out, name) for name, _ in FwOutC._fields_)
        return [(f.id, bytes(f.data[: f.len])) for f in frames[:n]]

    def status(self) -> tuple[int, ...]:
        """``fw_status``: (state, fault_code, rx_ok, rx_rejected, ticks, sat_count)."""
        st = FwStatusC()
        self.lib.fw_status(byref(self.fw), byref(st))
        return (st.state, st.fault_code, st.rx_ok, st.rx_rejected, st.ticks, st.sat_count)


# -- building and loading ----------------------------------------------------------------


def find_compiler() -> str | None:
    """Why the C twin cannot be built here, or None if ``make`` and the compiler exist.

    The compiler is ``$CC`` if set (as the Makefile takes it), else ``gcc``.
    """
    cc = os.environ.get("CC") or "gcc"
    if shutil.which(cc.split()[0]) is None:
        return f"no C compiler ({cc} not found)"
    if shutil.which("make") is None:
        return "no make"
    return None


def source_digest(c_dir: Path = C_DIR, also: tuple[Path, ...] = ()) -> str:
    """A digest of the library's sources: every ``.c``, ``.h`` and the Makefile.

    ``also`` names further folders whose ``.c`` and ``.h`` the Makefile compiles
    (the batch backend's builds on the C twin's and the plant's).
    """
    named = [(p.relative_to(c_dir).as_posix(), p) for p in _sources(c_dir, c_dir / "Makefile")]
    named += [(f"{d.name}/{p.relative_to(d).as_posix()}", p) for d in also for p in _sources(d)]
    h = hashlib.sha256()
    for name, path in named:
        h.update(name.encode() + b"\0")
        h.update(path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def _sources(d: Path, *first: Path) -> list[Path]:
    """``first``, then every ``.c`` and ``.h`` below ``d`` outside its build folders."""
    paths = [*first, *sorted(d.rglob("*.c")), *sorted(d.rglob("*.h"))]
    return [p for p in paths if "build" not in p.relative_to(d).parts]


def cache_dir() -> Path:
    """``$XDG_CACHE_HOME/tlfm-hil/c-twin`` (``~/.cache/tlfm-hil/c-twin`` without it)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "tlfm-hil" / "c-twin"


def library_path(
    c_dir: Path = C_DIR,
    root: Path | None = None,
    library: str = LIBRARY,
    also: tuple[Path, ...] = (),
) -> Path:
    """Where the cached ``libtlfm_fw.so`` (or ``library``) of these sources is (or will be)."""
    return (root or cache_dir()) / source_digest(c_dir, also) / library


def cached_library(
    c_dir: Path = C_DIR,
    root: Path | None = None,
    library: str = LIBRARY,
    also: tuple[Path, ...] = (),
) -> Path:
    """The path of ``libtlfm_fw.so`` for these sources, built first if it is not cached.

    ``library`` is another target of ``c_dir``'s Makefile (built the same way),
    ``also`` the further source folders it compiles (see `source_digest`).

    Raises
    ------
    CTwinError
        If the cache cannot be written or ``make`` fails (its last lines in the message).
    """
    lib = library_path(c_dir, root, library, also)
    final = lib.parent
    if lib.is_file():
        return lib
    try:
        final.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=".build-", dir=final))
    except OSError as e:
        raise CTwinError(f"cannot create the build cache {final}: {e.strerror or e}") from None
    try:
        target = tmp / library
        r = subprocess.run(
            ["make", "-C", str(c_dir), f"BUILD={tmp}", str(target)],
            capture_output=True,
            text=True,
            timeout=BUILD_TIMEOUT_S,
            check=False,
        )
        if r.returncode != 0:
            tail = " | ".join((r.stderr or r.stdout).strip().splitlines()[-3:])
            raise CTwinError(f"make {library} failed in {c_dir}: {tail}")
        os.replace(target, lib)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise CTwinError(f"building {library} into {final} failed: {e}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return lib


def load(path: Path) -> ctypes.CDLL:
    """Load and bind the library at ``path``, refusing one whose structs differ from these.

    Raises
    ------
    CTwinError
        If it does not load, lacks a function, or its ABI differs from the mirrors.
    """
    try:
        lib = bind(ctypes.CDLL(str(path)))
        bad = check_abi(lib)
    except (OSError, AttributeError, ValueError) as e:
        raise CTwinError(f"{path}: not the C twin's library ({e})") from None
    if bad:
        raise CTwinError(f"{path}: struct layout differs from rig.native.twin: {bad}")
    return lib


def load_sized(
    path: Path,
    what: str,
    signatures: Mapping[str, tuple[Any, Any]],
    sizes: Mapping[str, type[Any]],
    mirrors: str,
) -> ctypes.CDLL:
    """Load the library at ``path``, give its functions ``signatures`` and check each
    ``uint32`` size it exports (named by the keys of ``sizes``) against its mirror.

    The loader of the batch libraries (`rig.offline.c_batch`, `rig.offline.sil_batch`,
    `rig.offline.c_fault_lane`); ``what`` names the library, ``mirrors`` the module
    holding the struct mirrors, both for the messages.

    Raises
    ------
    CTwinError
        If it does not load, lacks a function or a size, or a size differs from its mirror.
    """
    try:
        lib = ctypes.CDLL(str(path))
        for name, (restype, argtypes) in signatures.items():
            fn = getattr(lib, name)
            fn.restype, fn.argtypes = restype, argtypes
        got = {name: c_uint32.in_dll(lib, name).value for name in sizes}
    except (OSError, AttributeError, ValueError) as e:
        raise CTwinError(f"{path}: not {what} ({e})") from None
    bad = {n: (v, ctypes.sizeof(sizes[n])) for n, v in got.items() if v != ctypes.sizeof(sizes[n])}
    if bad:
        raise CTwinError(f"{path}: struct sizes differ from {mirrors}'s: {bad}")
    return lib
