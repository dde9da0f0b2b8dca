"""The C twin (firmware_model/c) against the Python firmware model, through ctypes.

Builds ``libtlfm_fw_ubsan.so`` (the C twin under -fsanitize=undefined) into a
temporary directory with ``make -C firmware_model/c lib``, binds it with
``rig.native.twin`` (the struct mirrors, signatures and ``CNode`` that
``rig.replay`` uses too), then compares, on
hypothesis-generated inputs, every output and intermediate of

* the Q15 primitives (``q15.h`` vs ``firmware_model.q15``),
* ``smc_law_q15`` and ``smc_step_q15`` (coefficients from ``smc_init_q15``
  over random parameters, and arbitrary coefficients in the documented ranges),
* ``fw_rx`` / ``fw_tick`` / ``fw_status`` and the node's frames
  (``fw_node.c`` vs ``firmware_model.fw_node.FirmwareNode``) over random frame sequences,

and requires two 15 s closed loops driven by the C code to reproduce
``run_q15(15.0)`` exactly.

The source is checked too, without building: each twin pair (``q15``,
``smc_q15``, ``e2e_p2``, ``supervisor``, ``fw_node``, and the rig's plant node
``rig/hil/plant_node.py`` with the SIL batch's ``rig/offline/c/plant_node.c``)
defines the same functions in the same order (minus the explicit allow-lists
PY_ONLY and C_ONLY), every C struct of the headers has a Python class with its fields in
its order, and the twin functions use no Python-only idiom (comprehension,
chained comparison, ``in``). Any UBSan report on stderr fails the test. The
example counts come from the hypothesis profile (tests/conftest.py): 200 by
default, 10,000 with ``HYPOTHESIS_PROFILE=ci``.
"""

import ast
import copy
import ctypes
import functools
import re
import shutil
import subprocess
from ctypes import byref, c_uint8
from dataclasses import astuple, fields
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from firmware_model import codec, e2e_p2, q15, smc_q15, supervisor, xcp, xcp_key, xcp_map
from firmware_model.fw_node import FirmwareNode
from firmware_model.params import PAPER_PARAMS, SmcParamError, SmcParams
from firmware_model.smc_q15 import (
    LAW_INTERMEDIATES,
    SmcLinkQ15,
    SmcQ15,
    smc_init_q15,
    smc_law_q15,
    smc_step_q15,
)
from firmware_model.supervisor import FwConfig, fw_status
from rig.analysis.trace import Trace, write_trace_csv
from rig.hil.lockstep_protocol import is_command, marker_seq
from rig.hil.plant_node import PlantNode
from rig.native import twin as c_twin
from rig.native.twin import (
    ABI_STRUCTS,
    C_DIR,
    LINK_FIELDS,
    CNode,
    FwC,
    FwConfigC,
    FwLinkC,
    FwStatusC,
    LawOutC,
    SmcC,
    StepOutC,
    XcpC,
    link_c,
    smc_c,
    u8_array,
)
from rig.offline.closed_loop import run_q15
from rig.plant.simulator import PlantSim
from tools import xcp_fuzz
from tools.corners import param_sets

REPO = Path(__file__).resolve().parents[2]
PAPER_S = 15.0

INT16 = st.integers(-32768, 32767)
INT32 = st.integers(-(2**31), 2**31 - 1)
INT64 = st.integers(-(2**63), 2**63 - 1)

# Supported parameter ranges, as tests/firmware_model/test_smc_q15.py draws them, plus phi.
PARAMS = param_sets(phi=True)


# -- building and loading ----------------------------------------------------------------


def _build(target: str, out: Path) -> None:
    if shutil.which("gcc") is None or shutil.which("make") is None:
        pytest.skip("gcc or make not found: the C twin cannot be built here")
    r = subprocess.run(
        ["make", "-C", str(C_DIR), target, f"BUILD={out}"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert r.returncode == 0, f"make {target} failed:\n{r.stdout}\n{r.stderr}"


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    out = tmp_path_factory.mktemp("c_twin")
    _build("lib", out)
    return c_twin.bind(ctypes.CDLL(str(out / "libtlfm_fw_ubsan.so")))


def counting(fn):
    """Count the examples an inner @given test passes (proves the profile's count ran)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        fn(*args, **kwargs)
        wrapper.passed += 1

    wrapper.passed = 0
    return wrapper


def ran_enough(check, wanted: int | None = None) -> None:
    """At least ``wanted`` examples passed (the profile's count; conftest.CI_EXAMPLES'
    for a property that draws fewer, through the ci_examples fixture)."""
    n = check.hypothesis.inner_test.passed
    print(f"{check.hypothesis.inner_test.__qualname__}: {n} passing examples")
    assert n >= (settings().max_examples if wanted is None else wanted), n


@pytest.fixture
def no_ub(capfd):
    """Fails the test if the UBSan runtime reported anything on stderr (fd 2)."""
    yield
    err = capfd.readouterr().err
    assert "runtime error" not in err, err


# -- conversions ---------------------------------------------------------------------------


def law_c(lib, c: SmcLinkQ15, boundary: bool, th: int, thd: int, ph: int) -> tuple[int, ...]:
    out = LawOutC()
    cc = link_c(c)
    lib.smc_law_q15(byref(cc), boundary, th, thd, ph, byref(out))
    return tuple(getattr(out, name) for name in LAW_INTERMEDIATES)


def law_py(c: SmcLinkQ15, boundary: bool, th: int, thd: int, ph: int) -> tuple[int, ...]:
    r = smc_law_q15(c, boundary, th, thd, ph)
    return tuple(getattr(r, name) for name in LAW_INTERMEDIATES)


def fw_state(fw: "supervisor.Firmware | FwC") -> dict:
    """The whole firmware state, read the same way from the Python model and the C struct."""

    def link(lk: "supervisor.FwLink | FwLinkC") -> tuple:
        return (lk.counter, lk.th, lk.thd, lk.ph, lk.valid, lk.fresh, lk.age, lk.last_reject)

    return {
        "state": fw.state,
        "fault_code": fw.fault_code,
        "link1": link(fw.link1),
        "link2": link(fw.link2),
        "seq": fw.seq,
        "tx_counter": fw.tx_counter,
        "good_ticks": fw.good_ticks,
        "ticks": fw.ticks,
        "rx_ok": fw.rx_ok,
        "rx_rejected": fw.rx_rejected,
        "rejects": tuple(fw.rejects),
        "lost_frames": fw.lost_frames,
        "trips": fw.trips,
        "trip_tick": fw.trip_tick,
        "smc": (fw.smc.ticks, fw.smc.sat_count),
        "coefficients": tuple(
            int(getattr(lk, f)) for lk in (fw.smc.link1, fw.smc.link2) for f in LINK_FIELDS
        ),
        "xcp": xcp_state(fw.xcp),
    }


def xcp_state(x: "xcp.Xcp | XcpC") -> dict:
    """Every field of the XCP slave, read the same way from the Python model and the C struct."""
    pages = {"cal_work": xcp_map.CAL_SIZE, "meas": xcp_map.MEAS_SIZE}  # the C's uint8_t *
    out = {}
    for f in fields(xcp.Xcp):
        v = getattr(x, f.name)
        if f.name in pages:
            out[f.name] = tuple(v[: pages[f.name]])
        else:
            out[f.name] = tuple(v) if not isinstance(v, int) else v
    return out


# -- ABI and constants -------------------------------------------------------------------


def test_struct_layouts_match_the_c_compiler(lib):
    assert c_twin.check_abi(lib) == []  # rig.native.twin's mirrors: sizes and offsets
    assert ctypes.sizeof(SmcC) <= 64  # the budget: controller state in at most 64 B


def test_abi_check_sees_a_wrong_mirror(lib, monkeypatch):
    """check_abi is not vacuous: a mirror one field short is named."""

    class Short(ctypes.Structure):
        _fields_ = FwStatusC._fields_[:-1]

    monkeypatch.setitem(c_twin.ABI_STRUCTS, "fw_status_t", Short)
    assert c_twin.check_abi(lib) == ["sizeof(fw_status_t)"]


def test_crc_table_and_data_id_lists_are_pythons(lib):
    assert bytes((c_uint8 * 256).in_dll(lib, "CRC8H2F_TABLE")) == e2e_p2.CRC8H2F_TABLE
    for name in ("TORQUE_DATA_IDS", "SENSOR1_DATA_IDS", "SENSOR2_DATA_IDS"):
        assert tuple((c_uint8 * 16).in_dll(lib, name)) == getattr(e2e_p2, name), name


@given(st.binary(min_size=8, max_size=8), st.sampled_from(sorted(e2e_p2.DATA_ID_LISTS)))
def test_e2e_crc(lib, data, frame_id):
    ids = e2e_p2.DATA_ID_LISTS[frame_id]
    got = lib.e2e_p2_crc(u8_array(data), (c_uint8 * 16)(*ids))
    assert got == e2e_p2.e2e_p2_crc(data, ids)


_CONTROL_PAYLOADS = st.builds(
    lambda cmd, mode, seq, tail: bytes([cmd, mode, seq & 0xFF, seq >> 8, *tail]),
    st.integers(0, codec.RigCommand.RESET + 1),
    st.integers(0, codec.RigMode.LOCKSTEP + 1),
    st.integers(0, 0xFFFF),
    st.sampled_from([b"\0\0\0\0"] * 3 + [b"\0\0\0\1", b"\0\0", b"\0\0\0\0\0"]),
)


@given(
    can_id=st.sampled_from([codec.CONTROL_ID] * 4 + [codec.TORQUE_ID, codec.STATUS_ID, 0x7FF]),
    ext=st.booleans(),
    remote=st.booleans(),
    data=_CONTROL_PAYLOADS | st.binary(max_size=8),
    command=st.none() | st.integers(0, 255),  # None: the payload's own command byte
)
def test_rig_link_reads_rig_control_as_the_rig_does(lib, can_id, ext, remote, data, command):
    # sil_node.c and the target's main.c take the lock-step protocol from rig_link.c: it
    # must read RigControl as rig.hil.lockstep_protocol does (the Python firmware's reading).
    if command is None:
        command = data[0] if data else 0
    msg = can.Message(
        arbitration_id=can_id, is_extended_id=ext, is_remote_frame=remote, data=data, check=False
    )
    buf = u8_array(data.ljust(8, b"\0"))  # a remote frame's DLC still says len(data)
    assert lib.rig_link_is_control(can_id, ext, remote, buf, len(data), command) == is_command(
        msg, command
    )
    seq = ctypes.c_uint16(0xBEEF)
    got = lib.rig_link_marker_seq(can_id, ext, remote, buf, len(data), byref(seq))
    want = marker_seq(msg)
    assert got == (want is not None)
    assert seq.value == (0xBEEF if want is None else want)


# -- the source: same functions in the same order, same struct fields ---------------------
#
# The twins are read, not run: the C with regular expressions (comments stripped), the
# Python with ast. A Python function ``_x`` is the C ``static x``; FirmwareNode's method
# ``x`` is the C ``fw_node_x``. The allow-lists name everything one side has and the
# other has not, with the reason; an entry that no longer exists fails too.

PY_ONLY = {
    "q15": {
        "round_to_int": "offline quantisation of a float (never in a step)",
        "float_to_q15": "float conversion, for comparing against CMSIS",
        "q15_to_float": "float conversion, for comparing against CMSIS",
    },
    "smc_q15": {
        "fract_shift": "offline: gains from SI floats (C takes smc_gains_paper.h)",
        "_init_link": "offline: gains from SI floats",
        "smc_init_q15": "offline: gains from SI floats (tools/export_gains.py writes the C's)",
    },
    "e2e_p2": {
        "_make_table": "builds CRC8H2F_TABLE, a constant written out in e2e_p2.c",
        "_data_id_list": "builds the DataIDLists, constants written out in e2e_p2.c",
        "crc8_h2f": "general AUTOSAR form for the tests and tools (cantools is its oracle)",
        "profile2_crc": "general profile 2 form for the tests and tools",
        "data_id": "general profile 2 form for the tests and tools",
    },
    "supervisor": {
        "_smc_idle": "builds _SMC_IDLE, the constant SMC_IDLE of fw.c",
    },
    "fw_node": {
        "__init__": "the C caller runs fw_init on its own fw_t",
        "rejects": "diagnostics for the rig's reports",
    },
    "xcp": {
        "_id_area": "builds the ID strings' area, a constant xcp_map.h writes out",
        "_zeros": "Xcp's list defaults (the C's arrays)",
    },
    "xcp_key": {
        "seed_n_key": "pyxcp's seed_n_key_function: bytes in and out around xcp_key",
    },
    "plant_node": {},
}
C_ONLY = {
    "fw_node": {
        "encode_torque": "codec.encode_torque on the Python side",
        "encode_status": "codec.encode_status on the Python side",
    },
    "xcp": {
        "zero_u8": "zeroing through a volatile pointer (no memset call); Python assigns 0s",
        "zero_u32": "the same for uint32_t arrays",
    },
    "plant_node": {
        "sim_quantise": "rig.plant.sensors.quantise, which PlantSim.sense calls",
        "sim_sense": "PlantSim.sense (rig/plant/simulator.py)",
        "sim_apply_raw": "PlantSim.apply_raw",
        "encode_sensor": "codec.encode_sensor on the Python side",
        "le_i16": "codec.decode_torque's struct unpacking on the Python side",
    },
}
# Python module -> the C file that defines its functions (q15's are inline in q15.h).
TWIN_SOURCES = {
    "q15": "q15.h",
    "smc_q15": "smc_q15.c",
    "e2e_p2": "e2e_p2.c",
    "supervisor": "fw.c",
    "fw_node": "fw_node.c",
    "xcp": "xcp.c",
    "xcp_key": "xcp_key.c",
    # the rig's plant node and its C twin in the SIL batch (tests/rig/offline/test_sil_batch.py)
    "plant_node": str(REPO / "rig" / "offline" / "c" / "plant_node.c"),
}
# A twin whose functions are one class's methods: the class, and the C prefix of its names.
TWIN_CLASSES = {"fw_node": ("FirmwareNode", "fw_node_"), "plant_node": ("PlantNode", "plant_node_")}
PY_FILES = {"plant_node": REPO / "rig" / "hil" / "plant_node.py"}  # else firmware_model/X.py
# C struct -> (Python module, class) with the same fields in the same order.
_TWINS = {  # C struct -> its Python class, module.Class
    "smc_link_q15_t": "smc_q15.SmcLinkQ15",
    "smc_q15_t": "smc_q15.SmcQ15",
    "smc_law_out_q15_t": "smc_q15.SmcLawOutQ15",
    "smc_out_q15_t": "smc_q15.SmcOutQ15",
    "fw_config_t": "supervisor.FwConfig",
    "fw_link_t": "supervisor.FwLink",
    "fw_t": "supervisor.Firmware",
    "fw_out_t": "supervisor.FwOut",
    "fw_status_t": "supervisor.FwStatus",
    "xcp_t": "xcp.Xcp",
}
TWIN_STRUCTS = {c: tuple(py.split(".")) for c, py in _TWINS.items()}
C_ONLY_STRUCTS = {
    "xcp_frame_t": "the Python node and xcp_event return (can_id, data) tuples (fw_frame_t)",
}
TWIN_HEADERS = ("q15.h", "smc_q15.h", "e2e_p2.h", "xcp_key.h", "xcp.h", "fw.h", "fw_node.h")

C_FUNCTION = re.compile(
    r"^(?!typedef\b)([A-Za-z_][\w \t*]*?)\b([A-Za-z_]\w*)\s*\([^()]*\)\s*\{", re.M
)
C_STRUCT = re.compile(r"typedef struct\s*\{(.*?)\}\s*(\w+)\s*;", re.S)


def _c_code(name: str) -> str:
    """A C file's text with its comments blanked out (``name``: in C_DIR, or a whole path)."""
    text = (C_DIR / name).read_text()
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    return re.sub(r"//[^\n]*", "", text)


def c_functions(text: str) -> list[str]:
    """Names of the functions a C text defines, in order; ``static`` ones prefixed ``_``."""
    return [
        ("_" if re.match(r"static\b", m.group(1)) else "") + m.group(2)
        for m in C_FUNCTION.finditer(text)
    ]


def c_structs(text: str) -> dict[str, list[str]]:
    """Field names of each ``typedef struct {...} name;`` of a C text, in order."""
    out = {}
    for m in C_STRUCT.finditer(text):
        decls = [d.strip() for d in m.group(1).split(";") if d.strip()]
        out[m.group(2)] = [re.search(r"(\w+)\s*(?:\[[^\]]*\])?$", d).group(1) for d in decls]
    return out


def _py_tree(module: str) -> ast.Module:
    path = PY_FILES.get(module, REPO / "firmware_model" / f"{module}.py")
    return ast.parse(path.read_text())


def _py_body(module: str) -> list[ast.stmt]:
    """A twin module's top level, or for a class twin (`TWIN_CLASSES`) its class's body."""
    tree = _py_tree(module)
    if module not in TWIN_CLASSES:
        return tree.body
    name = TWIN_CLASSES[module][0]
    (node,) = (n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == name)
    return node.body


def py_functions(module: str) -> list[str]:
    """Names of a twin module's functions in order (the class's methods for a class twin)."""
    return [n.name for n in _py_body(module) if isinstance(n, ast.FunctionDef)]


def _as_c_name(module: str, name: str) -> str:
    """The C name of a Python function: a class twin's methods gain the C prefix, and its
    ``__init__`` is the C's ``<prefix>init`` (the plant node's)."""
    if module not in TWIN_CLASSES:
        return name
    prefix = TWIN_CLASSES[module][1]
    if name == "__init__":
        return prefix + "init"
    return ("_" if name.startswith("_") else "") + prefix + name.lstrip("_")


def _without(names: list[str], allowed: dict[str, str], side: str) -> list[str]:
    missing = sorted(set(allowed) - set(names))
    assert not missing, f"{side} allow-list names what the code no longer has: {missing}"
    return [n for n in names if n not in allowed]


def _c_only_names(module: str) -> dict[str, str]:
    return {"_" + n: why for n, why in C_ONLY.get(module, {}).items()}


@pytest.mark.parametrize("module", sorted(TWIN_SOURCES))
def test_twin_has_the_same_functions_in_the_same_order(module):
    py = _without(py_functions(module), PY_ONLY[module], f"{module}.py")
    py = [_as_c_name(module, n) for n in py]
    c = _without(c_functions(_c_code(TWIN_SOURCES[module])), _c_only_names(module), "C")
    assert py == c, f"firmware_model/{module}.py vs c/{TWIN_SOURCES[module]}"


@pytest.mark.parametrize("module", sorted(set(TWIN_SOURCES) - {"q15"}))
def test_header_declares_the_public_functions_in_the_definition_order(module):
    header = TWIN_SOURCES[module].replace(".c", ".h")
    declared = re.findall(r"^[A-Za-z_][\w \t*]*?\b(\w+)\s*\([^()]*\)\s*;", _c_code(header), re.M)
    defined = [n for n in c_functions(_c_code(TWIN_SOURCES[module])) if not n.startswith("_")]
    assert declared == defined, header


def test_q15_c_defines_each_inline_primitive_once_in_the_header_order():
    externs = re.findall(r"^extern inline [\w ]*?\b(\w+)\(", _c_code("q15.c"), flags=re.M)
    assert externs == c_functions(_c_code("q15.h"))


def _mirrored_classes(module: str) -> list[str]:
    wanted = {cls for mod, cls in TWIN_STRUCTS.values() if mod == module}
    return [
        n.name for n in _py_tree(module).body if isinstance(n, ast.ClassDef) and n.name in wanted
    ]


def test_twin_structs_have_the_c_fields_in_the_c_order():
    structs: dict[str, list[str]] = {}
    order: list[str] = []
    for header in TWIN_HEADERS:
        found = c_structs(_c_code(header))
        structs.update(found)
        order += list(found)
    assert sorted(set(structs) - set(C_ONLY_STRUCTS)) == sorted(TWIN_STRUCTS)
    modules = {"smc_q15": smc_q15, "supervisor": supervisor, "xcp": xcp}
    for c_name, (module, cls) in TWIN_STRUCTS.items():
        py_fields = [f.name for f in fields(getattr(modules[module], cls))]
        assert py_fields == structs[c_name], f"{module}.{cls} vs {c_name}"
    aliases = {"fw_frame_t": "xcp_frame_t"}  # fw_node.h: typedef xcp_frame_t fw_frame_t
    for c_name, ctype in ABI_STRUCTS.items():  # this file's ctypes mirrors, too
        assert [f[0] for f in ctype._fields_] == structs[aliases.get(c_name, c_name)], c_name
    for module in ("smc_q15", "supervisor", "xcp"):
        c_order = [TWIN_STRUCTS[s][1] for s in order if TWIN_STRUCTS.get(s, ("",))[0] == module]
        assert _mirrored_classes(module) == c_order, module


def _step_functions(module: str):
    for node in _py_body(module):
        if isinstance(node, ast.FunctionDef) and node.name not in PY_ONLY[module]:
            yield node


# The firmware is ported, so its Python reads as C; the rig's plant node is not ported (its C
# twin runs it in the SIL batch), so its Python may read as Python.
@pytest.mark.parametrize("module", sorted(set(TWIN_SOURCES) - {"plant_node"}))
def test_twin_functions_use_no_python_only_idioms(module):
    """No comprehension, chained comparison or ``x in (a, b)`` where C has none."""
    for fn in _step_functions(module):
        for node in ast.walk(fn):
            where = f"{module}.{fn.name}, line {getattr(node, 'lineno', '?')}"
            comp = ast.ListComp | ast.SetComp | ast.DictComp | ast.GeneratorExp | ast.Lambda
            assert not isinstance(node, comp), where
            if isinstance(node, ast.Compare):
                assert len(node.ops) == 1, f"chained comparison: {where}"
                assert not isinstance(node.ops[0], ast.In | ast.NotIn), f"`in`: {where}"


def test_the_source_check_sees_drift():
    """The parsers notice a swap, a rename and a moved field (the check is not vacuous)."""
    c = _c_code("fw.c")
    assert c_functions(c)[:3] == ["fw_config_check", "_link_clear", "fw_init"]
    swapped = c.replace("int fw_config_check(", "int fw_config_chek(")
    assert c_functions(swapped)[0] == "fw_config_chek"
    text = "typedef struct {\n    q15_t u2;\n    q15_t u1;\n    uint32_t r[N];\n} x_t;"
    assert c_structs(text) == {"x_t": ["u2", "u1", "r"]}


# -- primitives ----------------------------------------------------------------------------


def test_primitives(lib, no_ub, ci_examples):
    @settings(max_examples=ci_examples)
    @given(INT16, INT16, INT32, st.integers(1, 32), INT64, st.data())
    @counting
    def check(a, b, x32, bits, x64, data):
        assert lib.add_q15(a, b) == q15.add_q15(a, b)
        assert lib.sub_q15(a, b) == q15.sub_q15(a, b)
        assert lib.mult_q15(a, b) == q15.mult_q15(a, b)
        assert lib.negate_q15(a) == q15.negate_q15(a)
        assert lib.abs_q15(a) == q15.abs_q15(a)
        shift = data.draw(st.integers(-14, 15), "scale shift")
        assert lib.scale_q15(a, b, shift) == q15.scale_q15(a, b, shift)
        shift = data.draw(st.integers(-31, 16), "shift")
        assert lib.shift_q15(a, shift) == q15.shift_q15(a, shift)
        assert lib.ssat(x32, bits) == q15.ssat(x32, bits)
        lo, hi = sorted(data.draw(st.tuples(INT32, INT32), "clip bounds"))
        assert lib.clip(x32, lo, hi) == q15.clip(x32, lo, hi)
        lo, hi = sorted(data.draw(st.tuples(INT64, INT64), "clip_q63 bounds"))
        assert lib.clip_q63(x64, lo, hi) == q15.clip_q63(x64, lo, hi)
        assert lib.sign(x64) == q15.sign(x64)

    check()
    ran_enough(check, ci_examples)


# -- the law and the step ------------------------------------------------------------------


def _arbitrary_link(draw) -> SmcLinkQ15:
    """Any coefficient set in the ranges smc_q15.h documents (wider than the init's)."""
    zl, zr = draw(
        st.one_of(
            st.tuples(st.integers(0, 14), st.just(0)), st.tuples(st.just(0), st.integers(0, 15))
        )
    )
    return SmcLinkQ15(
        thd_fract=draw(INT16),
        thd_rshift=draw(st.integers(1, 30)),
        ph_fract=draw(INT16),
        ph_rshift=draw(st.integers(1, 30)),
        zeta_fract=draw(INT16),
        zeta_lshift=zl,
        zeta_rshift=zr,
        k_sw=draw(st.integers(1, 32767)),
        u_lim=draw(st.integers(1, 32767)),
        bl_fract=draw(INT16),
        bl_rshift=draw(st.integers(0, 62)),
    )


def _init_or_reject(p: SmcParams) -> SmcQ15:
    try:
        return smc_init_q15(p)
    except SmcParamError:
        assume(False)
        raise


def test_law_on_init_coefficients(lib, no_ub, ci_examples):
    @settings(max_examples=ci_examples)
    @given(PARAMS, st.sampled_from([1, 2]), st.booleans(), INT16, INT16, INT16)
    @counting
    def check(p, link, boundary, th, thd, ph):
        s = _init_or_reject(p)
        c = s.link1 if link == 1 else s.link2
        boundary = boundary and s.boundary  # bl_fract = 0 without phi: sgn(S) only
        assert law_c(lib, c, boundary, th, thd, ph) == law_py(c, boundary, th, thd, ph)

    check()
    ran_enough(check, ci_examples)


def test_law_on_any_coefficients_in_range(lib, no_ub, ci_examples):
    @settings(max_examples=ci_examples)
    @given(st.data(), st.booleans(), INT16, INT16, INT16)
    @counting
    def check(data, boundary, th, thd, ph):
        c = data.draw(st.composite(lambda draw: _arbitrary_link(draw))(), "link")
        assert law_c(lib, c, boundary, th, thd, ph) == law_py(c, boundary, th, thd, ph)

    check()
    ran_enough(check, ci_examples)


def test_step_sequences(lib, no_ub, ci_examples):
    inputs = st.tuples(INT16, INT16, INT16, INT16, INT16, INT16)

    @settings(max_examples=ci_examples)
    @given(
        PARAMS,
        st.integers(0, 2**32 - 1),
        st.integers(0, 0xFFFF),
        st.lists(inputs, min_size=1, max_size=8),
    )
    @counting
    def check(p, ticks, sat_count, seq):
        s = _init_or_reject(p)
        s.ticks = ticks
        s.sat_count = sat_count
        sc = smc_c(s)
        out = StepOutC()
        for x in seq:
            expected = smc_step_q15(s, *x)
            lib.smc_step_q15(byref(sc), *x, byref(out))
            got = tuple(getattr(out, name) for name, _ in StepOutC._fields_)
            assert got == astuple(expected)
            assert (sc.ticks, sc.sat_count) == (s.ticks, s.sat_count)
        lib.smc_reset_q15(byref(sc))
        assert (sc.ticks, sc.sat_count) == (0, 0)

    check()
    ran_enough(check, ci_examples)


# -- the supervisor and the node -----------------------------------------------------------

COUNTER = st.integers(0, 15)
SENSOR_VALUE = st.one_of(
    st.integers(-2000, 2000), st.sampled_from([-32768, -32767, 32766, 32767]), INT16
)


@st.composite
def sensor_event(draw):
    link = draw(st.sampled_from([1, 2]))
    frame = codec.encode_sensor(
        link, draw(COUNTER), draw(SENSOR_VALUE), draw(SENSOR_VALUE), draw(SENSOR_VALUE)
    )
    can_id = codec.SENSOR_ID[link]
    flags = [False, False, False]
    damage = draw(st.sampled_from(["none"] * 6 + ["flip", "short", "flag", "id"]))
    if damage == "flip":
        b = bytearray(frame)
        b[draw(st.integers(0, 7))] ^= 1 << draw(st.integers(0, 7))
        frame = bytes(b)
    elif damage == "short":
        frame = frame[: draw(st.integers(0, 7))]
    elif damage == "flag":
        flags[draw(st.integers(0, 2))] = True
    elif damage == "id":
        can_id = codec.SENSOR_ID[3 - link]
    return ("frame", can_id, *flags, frame)


@st.composite
def control_event(draw):
    data = codec.encode_control(
        draw(st.sampled_from(list(codec.RigCommand))), 1, draw(st.integers(0, 65535))
    )
    if draw(st.booleans()) and draw(st.booleans()):
        data = data[: draw(st.integers(0, 7))]
    return ("frame", codec.CONTROL_ID, False, False, False, data)


RAW_EVENT = st.tuples(
    st.just("frame"),
    st.one_of(st.integers(0, 0x7FF), st.sampled_from([0x100, 0x110, 0x111, 0x300, 0x010])),
    st.booleans(),
    st.booleans(),
    st.booleans(),
    st.binary(max_size=8),
)
EVENT = st.one_of(sensor_event(), sensor_event(), control_event(), RAW_EVENT, st.just(("tick",)))
FW_CONFIG = st.builds(
    FwConfig,
    watchdog_ticks=st.one_of(st.integers(1, 5), st.integers(1, 255)),
    latch=st.booleans(),
    clear_ticks=st.one_of(st.integers(1, 5), st.integers(1, 65535)),
)


@st.composite
def good_pairs(draw):
    """Runs of in-sequence good frames on both links, so RUN and the step are reached."""
    start = draw(COUNTER)
    events = []
    for k in range(draw(st.integers(0, 6))):
        for link in (1, 2):
            frame = codec.encode_sensor(link, (start + k) & 0x0F, *draw(st.tuples(*[INT16] * 3)))
            events.append(("frame", codec.SENSOR_ID[link], False, False, False, frame))
        events.append(("tick",))
    return events


def test_supervisor_and_node_on_random_frame_sequences(lib, no_ub, ci_examples):
    @settings(max_examples=ci_examples)
    @given(
        st.one_of(st.just(PAPER_PARAMS), PARAMS),
        FW_CONFIG,
        st.lists(st.one_of(EVENT.map(lambda e: [e]), good_pairs()), max_size=12),
        st.booleans(),
    )
    @counting
    def check(p, cfg, chunks, through_node):
        s = _init_or_reject(p)
        py = FirmwareNode(copy.deepcopy(s), copy.copy(cfg))
        cn = CNode(lib, s, cfg)
        for ev in (e for chunk in chunks for e in chunk):
            if ev[0] == "tick":
                assert cn.tick() == py.tick()
                assert cn.last == astuple(py.last)
                assert cn.status() == astuple(fw_status(py.fw))
            elif through_node:
                assert cn.on_frame(*ev[1:]) == py.on_frame(*ev[1:])
                assert cn.both_fresh() == py.both_fresh()
            else:
                assert cn.rx(*ev[1:]) == supervisor.fw_rx(py.fw, *ev[1:])
            assert fw_state(cn.fw) == fw_state(py.fw)
        lib.fw_reset(byref(cn.fw))
        supervisor.fw_reset(py.fw)
        assert fw_state(cn.fw) == fw_state(py.fw)

    check()
    ran_enough(check, ci_examples)


def test_fw_init_refuses_what_fwconfig_check_refuses(lib):
    s = smc_c(smc_init_q15(PAPER_PARAMS))
    fw = FwC()
    cases = (
        (0, 10, 4, False),
        (3, 0, 4, False),
        (3, 10, 0, False),
        (3, 10, 9, False),
        (1, 1, 1, True),
        (255, 65535, 8, True),
    )
    for watchdog, clear, max_dto, ok in cases:
        cfg = FwConfigC(watchdog, True, clear, max_dto)
        assert (lib.fw_init(byref(fw), byref(cfg), byref(s)) == 0) is ok
        py_cfg = FwConfig(watchdog_ticks=watchdog, clear_ticks=clear, xcp_max_dto=max_dto)
        if ok:
            supervisor.fw_config_check(py_cfg)
        else:
            with pytest.raises(SmcParamError):
                supervisor.fw_config_check(py_cfg)


# -- closed loops: the C code in the 15 s paper run ---------------------------------------


def _c_step_loop(lib, duration: float) -> Trace:
    """rig.offline.closed_loop.run_q15 with the C smc_step_q15 in place of the Python one."""
    sc = smc_c(smc_init_q15(SmcParams()))
    out = StepOutC()

    def c_step(_s, th1, thd1, ph1, th2, thd2, ph2):  # the C instance, not the Python one
        lib.smc_step_q15(byref(sc), th1, thd1, ph1, th2, thd2, ph2, byref(out))
        return out

    return run_q15(duration, step=c_step)


def _c_node_loop(lib, duration: float) -> tuple[Trace, CNode]:
    """rig.hil.loops.lockstep_both without a bus: the Python plant node and the C firmware node."""
    plant = PlantNode(PlantSim())
    fw = CNode(lib, smc_init_q15(SmcParams()), FwConfig())
    n = round(duration / plant.sim.dt)
    xs, raws = [], []
    for _ in range(n):
        frames = plant.sensor_frames()
        sensed = plant.sensed
        for can_id, data in frames:
            fw.on_frame(can_id, False, False, False, data)
        assert fw.both_fresh()
        for can_id, data in fw.tick():
            plant.on_frame(can_id, False, False, data)
        xs.append(plant.step())
        raws.append((*sensed, *plant.applied))
    raw = np.array(raws, dtype=np.int64).reshape(n, 8)
    trace = Trace(
        controller="q15",
        dt=plant.sim.dt,
        x=np.array(xs, dtype=float).reshape(n, 8),
        u=raw[:, 6:8] * 2.0**-15,
        raw=raw,
    )
    return trace, fw


@pytest.fixture(scope="module")
def paper_trace():
    return run_q15(PAPER_S)


def _csv(trace: Trace, path: Path) -> bytes:
    write_trace_csv(trace, path)
    return path.read_bytes()


def test_c_step_in_the_closed_loop_reproduces_run_q15(lib, paper_trace, tmp_path, no_ub):
    trace = _c_step_loop(lib, PAPER_S)
    assert np.array_equal(trace.raw, paper_trace.raw)
    assert np.array_equal(trace.sat, paper_trace.sat)
    assert np.array_equal(trace.x, paper_trace.x)  # exact: the same torques, the same RK4
    assert _csv(trace, tmp_path / "c.csv") == _csv(paper_trace, tmp_path / "py.csv")


def test_c_firmware_node_over_frames_reproduces_run_q15(lib, paper_trace, tmp_path, no_ub):
    trace, fw = _c_node_loop(lib, PAPER_S)
    assert np.array_equal(trace.raw, paper_trace.raw)
    assert np.array_equal(trace.x, paper_trace.x)
    assert fw.fw.state == supervisor.FW_RUN and fw.fw.trips == 0
    assert fw.fw.rx_ok == 2 * paper_trace.ticks and fw.fw.rx_rejected == 0
    # rig.simulate --trace writes this CSV (state, torque, raw columns): the same bytes.
    assert _csv(trace, tmp_path / "c.csv") == _csv(paper_trace, tmp_path / "py.csv")


def test_ubsan_build_is_what_was_loaded(lib):
    """The library under test really is instrumented (else no_ub would prove nothing)."""
    out = Path(lib._name).parent
    assert (out / "libtlfm_fw_ubsan.so").exists()
    r = subprocess.run(
        ["nm", "-D", str(out / "libtlfm_fw_ubsan.so")], capture_output=True, text=True
    )
    if r.returncode != 0:
        pytest.skip("nm not available")
    assert "__ubsan_handle" in r.stdout


# -- the XCP slave: random command sequences through both nodes ---------------------------

# The fuzzer's commands (tools.xcp_fuzz.CODES) but TRANSPORT_LAYER.
XCP_CODES = st.sampled_from([c for c in xcp_fuzz.CODES if c != xcp.CMD_TRANSPORT_LAYER])
# Addresses at and around the map's edges, little-endian, and small parameter bytes.
XCP_ADDR = st.one_of(
    st.sampled_from(
        [
            m + d
            for m in (xcp_map.CAL_BASE, xcp_map.MEAS_BASE, xcp_map.ID_BASE)
            for d in (-1, 0, 1, 10, 12, 20, 38, 40, 41, 88, 89)
        ]
    ),
    st.integers(0, 2**32 - 1),
)
SMALL = st.one_of(st.integers(0, 8), st.integers(0, 255))


@st.composite
def xcp_cto(draw) -> bytes:
    """One CTO: a known command with plausible parameters, or any bytes."""
    if draw(st.integers(0, 9)) == 0:
        return draw(st.binary(min_size=0, max_size=9))
    code = draw(XCP_CODES)
    params = [draw(SMALL) for _ in range(3)]
    addr = draw(XCP_ADDR).to_bytes(4, "little")
    cto = bytes([code, *params]) + addr
    return cto[: draw(st.integers(1, 8))] if draw(st.integers(0, 4)) == 0 else cto


MEAS_ADDR = st.sampled_from([m.address for m in xcp_map.MEASUREMENTS])


@st.composite
def xcp_daq_setup(draw) -> list[bytes]:
    """A DAQ configuration as a master sends it: one list, its ODTs; half of them valid."""
    clean = draw(st.booleans())
    pid_off = draw(st.booleans())
    n_odt = draw(st.integers(0, 9))
    if clean:  # max_dto 4 by default; without PIDs one ODT a list
        n_odt = 1 if pid_off else draw(st.integers(1, 4))
    ctos = [bytes([xcp.CMD_FREE_DAQ]), bytes([xcp.CMD_ALLOC_DAQ, 0, 1, 0])]
    ctos.append(bytes([xcp.CMD_ALLOC_ODT, 0, 0, 0, n_odt]))
    entry = st.sampled_from([1, 2]) if clean else st.sampled_from([1, 2, 4])
    sizes = [draw(st.lists(entry, min_size=1, max_size=3)) for _ in range(n_odt)]
    for j, entry_sizes in enumerate(sizes):
        ctos.append(bytes([xcp.CMD_ALLOC_ODT_ENTRY, 0, 0, 0, j, len(entry_sizes)]))
    for j, entry_sizes in enumerate(sizes):
        ctos.append(bytes([xcp.CMD_SET_DAQ_PTR, 0, 0, 0, j, 0]))
        for size in entry_sizes:
            addr = draw(MEAS_ADDR if clean else st.one_of(MEAS_ADDR, XCP_ADDR))
            addr = (
                addr - size
                if clean and addr + size > xcp_map.MEAS_BASE + xcp_map.MEAS_SIZE
                else addr
            )
            ctos.append(bytes([xcp.CMD_WRITE_DAQ, 0xFF, size, 0]) + addr.to_bytes(4, "little"))
    mode = xcp.MODE_PID_OFF if pid_off else 0
    ctos.append(bytes([xcp.CMD_SET_DAQ_LIST_MODE, mode, 0, 0, 0, 0, 1, 0]))
    ctos.append(bytes([xcp.CMD_START_STOP_DAQ_LIST, draw(st.sampled_from([1, 2])), 0, 0]))
    ctos.append(bytes([xcp.CMD_START_STOP_SYNCH, 1]))
    return ctos


@st.composite
def xcp_calibration(draw) -> list[bytes]:
    """A field written (in range or not) and, maybe, the commit byte."""
    f = draw(st.sampled_from(xcp_map.CAL_FIELDS))
    size = xcp_map.CTYPES[f.spec.ctype].size
    value = draw(st.one_of(st.integers(f.spec.raw_min, f.spec.raw_max), st.integers(-40, 80)))
    data = (value & ((1 << (8 * size)) - 1)).to_bytes(size, "little")
    ctos = [bytes([xcp.CMD_SET_MTA, 0, 0, 0]) + f.address.to_bytes(4, "little")]
    ctos.append(bytes([xcp.CMD_DOWNLOAD, size]) + data)
    if draw(st.booleans()):
        ctos.append(bytes([xcp.CMD_SET_MTA, 0, 0, 0]) + xcp_map.CAL_COMMIT.to_bytes(4, "little"))
        ctos.append(bytes([xcp.CMD_DOWNLOAD, 1, draw(st.sampled_from([0, 1, 1, 2]))]))
    return ctos


@st.composite
def xcp_page_write(draw) -> list[bytes]:
    """The page from an offset to its end as pyxcp pushes it: DOWNLOADs of 6 bytes, MTA on."""
    s = smc_init_q15(PAPER_PARAMS)
    page = bytearray(xcp_map.CAL_SIZE)
    xcp._cal_link_put(page, 0, s.link1)
    xcp._cal_link_put(page, xcp_map.LINK_SIZE, s.link2)
    for _ in range(draw(st.integers(0, 3))):  # a few bytes changed, some out of range
        page[draw(st.integers(0, xcp_map.CAL_SIZE - 2))] = draw(st.integers(0, 255))
    page[-1] = draw(st.sampled_from([0, 1, 1, 2]))
    start = draw(st.sampled_from([0, 0, 2, 20, 36]))
    ctos = [bytes([xcp.CMD_SET_MTA, 0, 0, 0]) + (xcp_map.CAL_BASE + start).to_bytes(4, "little")]
    for i in range(start, xcp_map.CAL_SIZE, 6):
        chunk = bytes(page[i : i + 6])
        ctos.append(bytes([xcp.CMD_DOWNLOAD, len(chunk)]) + chunk)
    return ctos


XCP_EVENT = st.one_of(
    xcp_page_write().map(lambda cs: ("ctos", cs)),
    xcp_cto().map(lambda c: ("ctos", [c])),
    xcp_cto().map(lambda c: ("ctos", [c])),
    st.tuples(xcp_daq_setup(), st.integers(0, 5)).map(  # a DAQ set-up, then ticks
        lambda s: ("seq", [("ctos", s[0]), *[("tick",)] * s[1]])
    ),
    xcp_calibration().map(lambda cs: ("ctos", cs)),
    st.sampled_from([xcp.RESOURCE_CAL_PAG, xcp.RESOURCE_DAQ]).map(lambda r: ("unlock", r)),
    st.just(("ctos", [bytes([xcp.CMD_CONNECT, 0])])),
    st.just(("session",)),
    st.just(("session",)),
    st.just(("tick",)),
    st.just(("tick",)),
)


def _both_cto(cn, py, cto: bytes) -> bytes:
    for node in (cn, py):
        node.on_frame(xcp_map.XCP_CMD_ID, False, False, False, cto)
    got, want = cn.reply(), py.reply()
    assert got == want, cto.hex()
    return want[0][1] if want else b""


def _xcp_event(cn, py, ev) -> None:
    """One event of the XCP property, on both nodes."""
    if ev[0] == "tick":
        assert cn.tick() == py.tick()
    elif ev[0] == "seq":
        for sub in ev[1]:
            _xcp_event(cn, py, sub)
    elif ev[0] == "frame":
        assert cn.on_frame(*ev[1:]) == py.on_frame(*ev[1:])
    elif ev[0] == "session":  # CONNECT and both resources unlocked: what a master does first
        _both_cto(cn, py, bytes([xcp.CMD_CONNECT, 0]))
        _xcp_event(cn, py, ("unlock", xcp.RESOURCE_CAL_PAG))
        _xcp_event(cn, py, ("unlock", xcp.RESOURCE_DAQ))
    elif ev[0] == "unlock":
        res = _both_cto(cn, py, bytes([xcp.CMD_GET_SEED, 0, ev[1]]))
        if res[:1] == b"\xff" and res[1] == xcp_key.SEED_LEN:
            key = xcp_key.seed_n_key(ev[1], res[2:6])
            _both_cto(cn, py, bytes([xcp.CMD_UNLOCK, xcp_key.KEY_LEN, *key]))
    else:
        for cto in ev[1]:
            _both_cto(cn, py, cto)


def test_xcp_slave_on_random_command_sequences(lib, no_ub, ci_examples):
    """Every response, every DTO and the whole slave state agree after every command."""

    @settings(max_examples=ci_examples)
    @given(
        st.booleans(),
        st.lists(st.one_of(XCP_EVENT, good_pairs().map(lambda e: ("seq", e))), max_size=40),
    )
    @counting
    def check(session_first, events):
        s = smc_init_q15(PAPER_PARAMS)
        py = FirmwareNode(copy.deepcopy(s), FwConfig())
        cn = CNode(lib, s, FwConfig())
        for ev in [("session",)] * session_first + events:
            _xcp_event(cn, py, ev)
            assert fw_state(cn.fw) == fw_state(py.fw)

    check()
    ran_enough(check, ci_examples)


@settings(max_examples=500)
@given(st.sampled_from([0, 1, 2, 4, 8, 0x10, 0xFF]), st.integers(0, 2**32 - 1))
def test_xcp_key_is_pythons(lib, resource, seed):
    assert lib.xcp_key(resource, seed) == xcp_key.xcp_key(resource, seed)
