"""``python -m tools.export_a2l``: the committed A2L and the slave's GET_ID module are a fresh
generation; pya2ldb, a real A2L parser, reads the A2L without a warning and finds every
object of the map at its address, with the DBC's IDs and the map's scales."""

import contextlib
import logging
import os
import tempfile
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from firmware_model import formats, xcp, xcp_a2l_id, xcp_map
from rig.wire.dbc import load_dbc
from tools import export_a2l

pya2l = pytest.importorskip("pya2l", reason="the xcp extra: pip install -e '.[xcp]'")
from pya2l import model  # noqa: E402  (after the skip)
from pya2l.api.validate import Validator  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
A2L = REPO / "dbc" / "tlfm_fw.a2l"
ID_MODULE = REPO / "firmware_model" / "xcp_a2l_id.py"
STALE = (
    "stale: python -m tools.export_a2l --out dbc/tlfm_fw.a2l "
    "--id-out firmware_model/xcp_a2l_id.py --force"
)


@pytest.fixture
def run(run_module):
    return lambda *args: run_module("tools.export_a2l", *args)


def test_committed_a2l_and_id_module_are_a_fresh_generation(run, tmp_path: Path) -> None:
    out, ids = tmp_path / "tlfm_fw.a2l", tmp_path / "xcp_a2l_id.py"
    r = run("--out", str(out), "--id-out", str(ids))
    assert r.returncode == 0, r.stderr
    assert out.read_bytes() == A2L.read_bytes(), f"dbc/tlfm_fw.a2l is {STALE}"
    assert ids.read_bytes() == ID_MODULE.read_bytes(), f"firmware_model/xcp_a2l_id.py is {STALE}"
    assert run().stdout == A2L.read_text()  # stdout without --out


def test_get_id_reports_the_a2ls_name_and_checksum() -> None:
    text = A2L.read_text()
    body = text.replace(f'EPK "{xcp.ID_CRC}"', 'EPK ""', 1)
    assert body != text  # the A2L's EPK is GET_ID type 5's (EPK) text
    assert zlib.crc32(body.encode()) == xcp_a2l_id.A2L_CRC32 == export_a2l.a2l_crc(text)
    assert xcp_a2l_id.A2L_NAME == A2L.stem == xcp.ID_FILE
    assert f"tlfm_fw.a2l crc32 {xcp_a2l_id.A2L_CRC32:08x}" == xcp.ID_TEXT
    epk_at = xcp_map.ID_BASE + xcp.ID_OFFSETS[xcp.ID_TYPES.index(5)]
    assert f"ADDR_EPK 0x{epk_at:X}" in text
    assert xcp.ID_AREA[epk_at - xcp_map.ID_BASE :].startswith(xcp.ID_CRC.encode())


def test_existing_out_is_refused_without_force(run, one_line_error, tmp_path: Path) -> None:
    out = tmp_path / "x.a2l"
    out.write_text("precious")
    line = one_line_error(run("--out", str(out)), str(out), "--force")
    assert "already exists" in line and out.read_text() == "precious"
    assert run("--out", str(out), "--force").returncode == 0
    assert out.read_bytes() == A2L.read_bytes()


def test_unwritable_out_is_one_line_exit_2(run, one_line_error) -> None:
    one_line_error(run("--out", "/sys/tlfm_fw.a2l"), "/sys/tlfm_fw.a2l", "Permission denied")


# -- pya2ldb ---------------------------------------------------------------------------------


@contextlib.contextmanager
def _captured_fds() -> Iterator[list[str]]:
    """What this process writes to fd 1 and 2 meanwhile (pya2ldb's C++ parser logs there)."""
    got: list[str] = []
    with tempfile.TemporaryFile() as f:
        saved = [os.dup(1), os.dup(2)]
        try:
            for fd in (1, 2):
                os.dup2(f.fileno(), fd)
            yield got
        finally:
            for fd, old in zip((1, 2), saved, strict=True):
                os.dup2(old, fd)
                os.close(old)
            f.seek(0)
            got.append(f.read().decode(errors="replace"))


class _Warnings(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.records: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(f"{record.name}: {record.getMessage()}")


@pytest.fixture(scope="module")
def parsed() -> Iterator[tuple[Any, str, list[str], tuple[Any, ...]]]:
    """The committed A2L through pya2ldb: the session, the parser's output, the warnings
    logged, the validator's diagnostics."""
    handler = _Warnings()
    logging.getLogger().addHandler(handler)
    try:
        with _captured_fds() as out:
            session = pya2l.import_a2l(
                str(A2L), in_memory=True, progress_bar=False, loglevel="WARN"
            )
            diagnostics = Validator(session)()
    finally:
        logging.getLogger().removeHandler(handler)
    yield session, out[0], handler.records, diagnostics
    session.close()


def test_pya2ldb_reads_it_without_a_warning(parsed) -> None:
    _session, output, warnings, diagnostics = parsed
    assert "[warning]" not in output and "[error]" not in output, output
    assert warnings == [] and diagnostics == ()


def test_every_measurement_at_its_address_type_and_scale(parsed) -> None:
    session = parsed[0]
    got = {m.name: m for m in session.query(model.Measurement).all()}
    assert sorted(got) == sorted(m.name for m in xcp_map.MEASUREMENTS)
    for m in xcp_map.MEASUREMENTS:
        a = got[m.name]
        assert a.ecu_address.address == m.address, m.name
        assert a.datatype == export_a2l.A2L_TYPES[m.ctype], m.name
        cm = session.query(model.CompuMethod).filter_by(name=a.conversion).one()
        if m.name in export_a2l.VALUE_TABLES:
            assert cm.conversionType == "TAB_VERB", m.name
        elif m.factor == 1.0:
            assert cm.conversionType == "IDENTICAL", m.name
        else:
            assert (cm.coeffs_linear.a, cm.coeffs_linear.b, cm.unit) == (m.factor, 0, m.unit)


def test_every_calibration_field_at_its_address_with_its_declared_range(parsed) -> None:
    session = parsed[0]
    got = {c.name: c for c in session.query(model.Characteristic).all()}
    assert sorted(got) == sorted([*(c.name for c in xcp_map.CAL_FIELDS), "cal_commit"])
    for c in xcp_map.CAL_FIELDS:
        a, f = got[c.name], c.spec
        assert (a.type, a.address) == ("VALUE", c.address), c.name
        assert a.deposit == f"RL_VALUE_{export_a2l.A2L_TYPES[f.ctype]}", c.name
        assert (a.lowerLimit, a.upperLimit) == (f.raw_min * f.factor, f.raw_max * f.factor)
    assert got["cal_commit"].address == xcp_map.CAL_COMMIT
    torque = session.query(model.CompuMethod).filter_by(name=got["link2.k_sw"].conversion).one()
    assert torque.coeffs_linear.a == formats.U_LSB_NM and torque.ref_unit.unit == "U_N_m"


def test_memory_segments_and_epk(parsed) -> None:
    session = parsed[0]
    segs = {s.name: s for s in session.query(model.MemorySegment).all()}
    assert {n: (s.address, s.size) for n, s in segs.items()} == {
        "xcp_cal": (xcp_map.CAL_BASE, xcp_map.CAL_SIZE),
        "xcp_meas": (xcp_map.MEAS_BASE, xcp_map.MEAS_SIZE),
        "xcp_id": (xcp_map.ID_BASE, xcp_map.ID_SIZE),
    }
    (segment,) = session.parse_ifdata(segs["xcp_cal"].if_data)[0]["XCP"]
    number, options = segment["SEGMENT"][0], segment["SEGMENT"][5]
    assert number == 0 and [p[0] for p in options["PAGE"]] == [0, 1]  # working, reference
    assert options["CHECKSUM"] == ["XCP_CRC_32"]  # what BUILD_CHECKSUM computes
    mod_par = session.query(model.ModPar).one()
    assert mod_par.epk.identifier == xcp.ID_CRC
    assert [a.address for a in mod_par.addr_epk] == [export_a2l.ADDR_EPK]


def test_if_data_xcp_holds_the_dbcs_ids_and_the_daq_event(parsed) -> None:
    session = parsed[0]
    module = session.query(model.Module).one()
    common, on_can = session.parse_ifdata(module.if_data)[0]["XCP"]
    layer = common["PROTOCOL_LAYER"]
    assert layer[8:12] == [8, 8, "BYTE_ORDER_MSB_LAST", "ADDRESS_GRANULARITY_BYTE"]
    assert layer[12]["SEED_AND_KEY_EXTERNAL_FUNCTION"] == "firmware_model.xcp_key.seed_n_key"
    # Every command the slave takes but the four every slave has, by the standard's name.
    codes = {v for k, v in vars(xcp).items() if k.startswith("CMD_")} - {0xFF, 0xFE, 0xFD, 0xFC}
    assert sorted(layer[12]["OPTIONAL_CMD"]) == sorted(
        export_a2l.STANDARD_OPTIONAL_CMDS[c] for c in codes
    )
    daq = common["DAQ"]
    assert daq[:4] == ["DYNAMIC", xcp_map.MAX_DAQ, 1, 0]
    (event,) = daq[10]["EVENT"]
    assert event[1:] == [
        xcp.EVENT_NAME,
        xcp_map.DAQ_EVENT_TICK,
        "DAQ",
        xcp_map.MAX_DAQ,
        1,
        6,
        xcp.EVENT_PRIORITY,
    ]  # every 1 x 1 ms
    has_timestamps = bool(xcp.DAQ_PROPERTIES & export_a2l.DAQ_TIMESTAMP)
    assert ("TIMESTAMP_SUPPORTED" in daq[10]) == has_timestamps
    assert ("PID_OFF_SUPPORTED" in daq[10]) == bool(xcp.DAQ_PROPERTIES & export_a2l.DAQ_PID_OFF)
    can = on_can["XCP_ON_CAN"][0][1]
    db = load_dbc()
    assert can["CAN_ID_MASTER"] == db.get_message_by_name("XcpCmd").frame_id
    assert can["CAN_ID_SLAVE"] == db.get_message_by_name("XcpRes").frame_id
    assert can["BAUDRATE"] == db.dbc.attributes["Baudrate"].value
    assert [d[1]["FIXED"] for d in can["DAQ_LIST_CAN_ID"]] == [
        db.get_message_by_name(f"XcpDaq{i}").frame_id for i in range(xcp_map.MAX_DAQ)
    ]
    # Every measurement is on event channel 0 (pya2ldb drops the value 0 from an EVENT
    # list, a truthiness test in its IF_DATA parser, so the key is what it shows).
    for m in session.query(model.Measurement).all():
        assert "FIXED_EVENT_LIST" in session.parse_ifdata(m.if_data)[0]["XCP"][0]["DAQ_EVENT"]
    assert "FIXED_EVENT_LIST EVENT 0\n" in A2L.read_text()
