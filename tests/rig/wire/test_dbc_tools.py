"""dbc/tlfm.dbc as the DBC tools show it: cantools' dump and list, canmatrix and its canconvert.

cantools' command line prints value tables (``dump``, ``list``) and start values
(``list``: "Initial value") but no user-defined attributes, so the E2E attributes
are checked through its API in test_dbc.py and here through canmatrix, whose
``canconvert --jsonExportAll`` prints every attribute.
"""

import json
import re
import subprocess
import sys

import canmatrix.formats
import pytest

from firmware_model.e2e_p2 import DATA_ID_LISTS
from rig.wire.dbc import DBC_PATH, E2E_ATTRIBUTES
from tests.rig.wire.dbc_tables import FLAG_TABLES

OTHER_TABLES = {
    "RigControl_Command": {0: "NOP", 1: "START", 2: "STOP", 3: "RESET"},
    "RigControl_Mode": {0: "REALTIME", 1: "LOCKSTEP"},
    "FwStatus_State": {0: "INIT", 1: "RUN", 2: "FAULT"},
    "FwProfile_Section": {0: "STEP", 1: "FRAME"},
}
# Raw start values that are not 0: each CRC of its start frame, and the plant's 0.1 rad/s.
NONZERO_STARTS = {
    "TorqueCmd_CRC": 0x0E,
    "SensorLink1_CRC": 0x13,
    "SensorLink2_CRC": 0x3C,
    "SensorLink1_ThetaDot": 819,
    "SensorLink2_ThetaDot": 819,
}
PROTECTED = {"TorqueCmd": 0x100, "SensorLink1": 0x110, "SensorLink2": 0x111}


def _run(*args: str) -> str:
    r = subprocess.run(
        [sys.executable, "-m", *args], capture_output=True, text=True, timeout=120, check=False
    )
    assert r.returncode == 0, r.stderr
    return r.stdout


@pytest.fixture(scope="module")
def cantools_dump() -> str:
    return _run("cantools", "dump", str(DBC_PATH))


@pytest.fixture(scope="module")
def cantools_list() -> str:
    return _run("cantools", "list", "--all", str(DBC_PATH))


@pytest.fixture(scope="module")
def canconvert_json(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("canconvert") / "tlfm.json"
    _run("canmatrix.cli.convert", "--jsonExportAll", str(DBC_PATH), str(out))
    return json.loads(out.read_text())


@pytest.fixture(scope="module")
def matrix():
    return canmatrix.formats.loadp_flat(str(DBC_PATH))


def _list_details(text: str, signal: str) -> str:
    """The block `cantools list` prints for one signal."""
    m = re.search(rf"^    {signal}:\n((?:      .*\n)+)", text, flags=re.M)
    assert m is not None, signal
    return m.group(1)


@pytest.mark.parametrize("signal", sorted(FLAG_TABLES | OTHER_TABLES))
def test_cantools_dump_shows_the_value_tables(cantools_dump, signal):
    table = (FLAG_TABLES | OTHER_TABLES)[signal]
    rows = "".join(f"        {value} {name}\n" for value, name in sorted(table.items()))
    assert f"    {signal}\n{rows}" in cantools_dump


def test_cantools_list_shows_a_start_value_for_every_signal(cantools_list, matrix):
    for frame in matrix.frames:
        for sig in frame.signals:
            details = _list_details(cantools_list, sig.name)
            assert "      Initial value: " in details, sig.name


@pytest.mark.parametrize("signal", sorted(NONZERO_STARTS))
def test_cantools_list_shows_the_nonzero_start_values(cantools_list, signal):
    details = _list_details(cantools_list, signal)
    raw = NONZERO_STARTS[signal]
    shown = f"{raw * 2**-13!r} rad/s" if signal.endswith("ThetaDot") else str(raw)
    assert f"      Initial value: {shown}\n" in details


@pytest.mark.parametrize("signal", sorted(FLAG_TABLES))
def test_cantools_list_names_the_flag_start_values(cantools_list, signal):
    details = _list_details(cantools_list, signal)
    assert f"      Initial value: {FLAG_TABLES[signal][0]}\n" in details
    for value, name in FLAG_TABLES[signal].items():
        assert f"        {value}: {name}\n" in details


def test_canmatrix_sees_the_e2e_attributes(matrix):
    for name, frame_id in PROTECTED.items():
        frame = matrix.frame_by_name(name)
        assert frame.arbitration_id.id == frame_id
        for attr, want in E2E_ATTRIBUTES.items():
            assert str(frame.attribute(attr, matrix)) == str(want), (name, attr)
        ids = tuple(int(x, 16) for x in frame.attribute("E2EDataIDList", matrix).split(","))
        assert ids == DATA_ID_LISTS[frame_id]
    for name in ("FwStatus", "RigControl", "FwProfile"):
        assert matrix.frame_by_name(name).attribute("E2EProfile", matrix) == "NONE"


def test_canmatrix_sees_the_value_tables_and_start_values(matrix):
    tables = FLAG_TABLES | OTHER_TABLES
    for frame in matrix.frames:
        for sig in frame.signals:
            raw = int(sig.attributes["GenSigStartValue"])
            assert raw == NONZERO_STARTS.get(sig.name, 0), sig.name
            if sig.name in tables:
                assert sig.values == tables[sig.name], sig.name


def test_canconvert_prints_the_attributes(canconvert_json):
    messages = {m["name"]: m for m in canconvert_json["messages"]}
    for name in PROTECTED:
        attrs = messages[name]["attributes"]
        assert {k: attrs[k] for k in E2E_ATTRIBUTES} == {
            k: str(v) for k, v in E2E_ATTRIBUTES.items()
        }
    sat = {s["name"]: s for s in messages["TorqueCmd"]["signals"]}["TorqueCmd_Sat1"]
    assert sat["values"] == {"0": "IN_RANGE", "1": "SATURATED"}
    thd = {s["name"]: s for s in messages["SensorLink1"]["signals"]}["SensorLink1_ThetaDot"]
    assert thd["attributes"]["GenSigStartValue"] == "819"
