"""``python -m tools.busload``, and the pure rig.wire.frame_bits it prints."""

import pytest

from rig.wire.dbc import DBC_PATH, load_dbc
from rig.wire.frame_bits import bus_load, frame_bits

BUS_LOAD_LIMIT_PERCENT = 50.0  # budget for the 1 kHz set


@pytest.fixture
def run(run_module):
    return lambda *args, **kw: run_module("tools.busload", *args, **kw)


def _row(stdout: str, label: str) -> list[str]:
    (line,) = [line for line in stdout.splitlines() if line.startswith(label)]
    return line.split()


# -- frame lengths -----------------------------------------------------------------------


@pytest.mark.parametrize("n", range(9))
def test_frame_bits_closed_forms(n):
    assert frame_bits(n) == (55 + 10 * n, 47 + 8 * n)
    assert frame_bits(n, extended=True) == (80 + 10 * n, 67 + 8 * n)


def test_frame_bits_rejects_more_than_8_bytes():
    with pytest.raises(ValueError, match=r"0\.\.8"):
        frame_bits(9)


# -- the pure function -------------------------------------------------------------------


def test_bus_load_of_the_1khz_set():
    load = bus_load(load_dbc(), 1_000_000)
    fast = load["by_cycle_ms"][1]
    assert sorted(fast["messages"]) == ["SensorLink1", "SensorLink2", "TorqueCmd"]
    assert fast["bit_s"] == 3 * 135 * 1000
    assert fast["percent"] == pytest.approx(40.5)
    assert fast["percent"] <= BUS_LOAD_LIMIT_PERCENT
    assert load["messages"]["FwStatus"]["percent"] == pytest.approx(0.135)
    assert load["messages"]["RigControl"]["cycle_ms"] is None
    assert load["messages"]["RigControl"]["bit_s"] == 0
    assert load["total_percent"] == pytest.approx(40.635)
    assert list(load["messages"]) == [
        "RigControl",
        "TorqueCmd",
        "SensorLink1",
        "SensorLink2",
        "FwStatus",
        "FwProfile",
        *("XcpCmd", "XcpRes", "XcpDaq0", "XcpDaq1", "XcpDaq2", "XcpDaq3"),
    ]
    # XCP is event-driven (no cycle time): the rig's own budget counts a DAQ list itself
    assert all(load["messages"][m]["bit_s"] == 0 for m in ("XcpCmd", "XcpRes", "XcpDaq0"))


def test_bus_load_scales_with_bitrate():
    load = bus_load(load_dbc(), 500_000)
    assert load["by_cycle_ms"][1]["percent"] == pytest.approx(81.0)


@pytest.mark.parametrize("bitrate", [0, -1])
def test_bus_load_rejects_non_positive_bitrate(bitrate):
    with pytest.raises(ValueError, match="positive"):
        bus_load(load_dbc(), bitrate)


# -- the script --------------------------------------------------------------------------


def test_script_prints_40_5_percent_at_1_mbit(run):
    result = run("dbc/tlfm.dbc", "--bitrate", "1000000")
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    assert _row(result.stdout, "cycle 1 ms")[-2:] == ["405.00", "40.500"]
    assert _row(result.stdout, "TorqueCmd") == [
        "TorqueCmd",
        "0x100",
        "8",
        "1",
        "135",
        "111",
        "135.00",
        "13.500",
    ]
    assert _row(result.stdout, "RigControl")[3] == "event"
    assert _row(result.stdout, "total")[-1] == "40.635"


def test_script_prints_81_percent_at_500_kbit_from_another_cwd(run, tmp_path):
    result = run(str(DBC_PATH), "--bitrate", "500000", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert _row(result.stdout, "cycle 1 ms")[-1] == "81.000"


def test_script_defaults_to_the_dbc_baudrate(run):
    result = run("dbc/tlfm.dbc")
    assert result.returncode == 0, result.stderr
    assert "at 1000000 bit/s" in result.stdout


@pytest.mark.parametrize(
    ("case", "args", "message"),
    [
        ("missing file", ["no/such.dbc"], "not found"),
        ("unparsable", ["@garbage"], "cannot parse DBC"),
        ("zero bitrate", ["dbc/tlfm.dbc", "--bitrate", "0"], "positive"),
        ("negative bitrate", ["dbc/tlfm.dbc", "--bitrate", "-500000"], "positive"),
        ("non-numeric bitrate", ["dbc/tlfm.dbc", "--bitrate", "fast"], "invalid int"),
        ("no arguments", [], "required"),
    ],
    ids=lambda v: v if isinstance(v, str) else None,
)
def test_script_bad_input_exits_2_with_one_line(run, one_line_error, tmp_path, case, args, message):
    garbage = tmp_path / "garbage.dbc"
    garbage.write_bytes(b"this is not a DBC\x00\xff\n")
    args = [str(garbage) if a == "@garbage" else a for a in args]
    one_line_error(run(*args), message)
