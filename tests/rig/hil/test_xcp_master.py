"""The rig's XCP master: scheduled calibration lands on its tick in lock-step (the trace is
``rig.simulate``'s with the same change, in one process and across processes), DAQ
records what the firmware computed at every tick, XCP is exempt from faults and never
the plant's input, and a DAQ list the bus cannot carry is refused with the figure."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import can
import pytest

from firmware_model.params import SmcParams
from firmware_model.smc_q15 import smc_init_q15
from firmware_model.xcp_map import CAL_FIELDS, CTYPES, XCP_DAQ_IDS, XCP_RES_ID
from rig import cli
from rig.hil.plant_node import PlantNode, PlantRxReason
from rig.hil.xcp_master import DOWNLOAD_MAX, DaqRecorder, daq_layout, gain_writes
from rig.plant.simulator import PlantSim
from rig.run import PROG
from rig.run import main as run_main
from rig.simulate import main as simulate_main
from tests.conftest import NO_CHECKS

REPO = Path(__file__).resolve().parents[3]
DURATION = "1.5"
CAL = ("--calibrate", "controller.zeta=0.2@0.5s", "--calibrate", "controller.k_sw=0.02@0.5s")
MEASURE = ("u1", "u2", "th1", "thd2", "ph1", "ticks")
TRACE_RAW = {"u1": "u1_raw", "u2": "u2_raw", "th1": "th1_raw", "thd2": "th2_dot_raw",
             "ph1": "ph1_raw"}  # fmt: skip


def _simulated(tmp_path: Path, *extra: str) -> bytes:
    out = tmp_path / "sim.csv"
    argv = ["--duration", DURATION, "--trace", str(out), "--quiet", "--force", *extra]
    assert simulate_main(argv) == 0
    return out.read_bytes()


def _lockstep(tmp_path: Path, *extra: str, name: str = "ls") -> tuple[bytes, dict]:
    trace, metrics = tmp_path / f"{name}.csv", tmp_path / f"{name}.json"
    argv = [*NO_CHECKS, "--mode", "lockstep", "--duration", DURATION, "--quiet", "--force",
            "--trace", str(trace), "--metrics", str(metrics), *extra]  # fmt: skip
    assert cli.run_main(PROG, run_main, argv) == 0
    return trace.read_bytes(), json.loads(metrics.read_text())


# -- the pure parts ---------------------------------------------------------------------


def test_a_gain_set_is_every_field_once_in_whole_downloads() -> None:
    p = SmcParams(zeta=0.2, k_sw=0.02)
    s = smc_init_q15(p)
    written: dict[int, int] = {}
    for address, data in gain_writes(p):
        assert 1 <= len(data) <= DOWNLOAD_MAX
        for f in CAL_FIELDS:
            c = CTYPES[f.spec.ctype]
            if address <= f.address < address + len(data):
                raw = data[f.address - address : f.address - address + c.size]
                written[f.address] = int.from_bytes(raw, "little", signed=c.signed)
    want = {
        f.address: getattr(s.link1 if f.link == 1 else s.link2, f.spec.field) for f in CAL_FIELDS
    }
    assert written == want


def test_the_daq_layout_packs_each_measurement_once_into_full_dtos() -> None:
    layout = daq_layout(MEASURE)
    assert sorted(layout.names) == sorted(MEASURE)
    for odt in layout.odts:
        assert sum(CTYPES[m.ctype].size for m in odt) <= 7
    # 4 + 2 bytes, 2 + 2 + 2, 2: 7-byte DTOs hold no better packing of these
    assert layout.dtos_per_tick == 3


def _dto(pid: int, payload: bytes, can_id: int = XCP_DAQ_IDS[0]) -> can.Message:
    return can.Message(arbitration_id=can_id, data=bytes([pid]) + payload.ljust(7, b"\0"),
                       is_extended_id=False)  # fmt: skip


def test_a_lost_dto_breaks_its_sample_and_no_other() -> None:
    rec = DaqRecorder(daq_layout(("ticks", "u1", "u2", "th1", "thd2")), first_pid=4)
    for tick in (1, 2, 3):
        if tick != 2:
            rec.take(_dto(4, tick.to_bytes(4, "little") + b"\1\0"))
        rec.take(_dto(5, b"\2\0\3\0\4\0"))
    assert rec.samples == [(1, 1, 2, 3, 4), (3, 1, 2, 3, 4)]
    assert (rec.dtos, rec.broken) == (5, 0)  # the lone ODT 1 begins no sample
    rec.take(_dto(4, b"\5\0\0\0\1\0"))
    rec.take(_dto(4, b"\6\0\0\0\1\0"))  # its ODT 1 lost
    assert rec.broken == 1


def test_the_plant_never_takes_an_xcp_frame() -> None:
    plant = PlantNode(PlantSim())
    before = (plant.u1, plant.u2, plant.cmd_counter)
    for can_id in (XCP_RES_ID, *XCP_DAQ_IDS):
        r = plant.on_frame(can_id, False, False, bytes(range(8)))
        assert r == PlantRxReason.NOT_FOR_PLANT
    assert (plant.u1, plant.u2, plant.cmd_counter) == before


# -- lock-step runs ---------------------------------------------------------------------


def test_a_calibration_lands_on_its_tick_as_in_rig_simulate(tmp_path: Path) -> None:
    trace, m = _lockstep(tmp_path, *CAL)
    assert trace == _simulated(tmp_path, *CAL)
    assert trace != _simulated(tmp_path)  # the change took effect
    assert m["xcp"]["commits"] == 1
    plain, plain_m = _lockstep(tmp_path, name="plain")
    assert "xcp" not in plain_m


def test_the_scenario_files_calibrate_tables_are_the_options(tmp_path: Path) -> None:
    sc = tmp_path / "cal.toml"
    sc.write_text("[[calibrate]]\nat = 0.5\ncontroller.zeta = 0.2\ncontroller.k_sw = 0.02\n")
    assert _simulated(tmp_path, "--scenario", str(sc)) == _simulated(tmp_path, *CAL)


def _trace_columns(trace: bytes) -> dict[str, list[int]]:
    rows = list(csv.DictReader(trace.decode().splitlines()))
    return {k: [int(r[k]) for r in rows] for k in TRACE_RAW.values()}


def test_daq_records_what_the_firmware_computed_at_every_tick(tmp_path: Path) -> None:
    asammdf = pytest.importorskip("asammdf")
    daq = tmp_path / "daq.mf4"
    trace, m = _lockstep(tmp_path, *CAL, "--daq", str(daq), "--measure", *MEASURE)
    assert trace == _simulated(tmp_path, *CAL)  # DAQ on changes no tick
    ticks = round(float(DURATION) * 1000)
    x = m["xcp"]
    assert (x["daq_ticks"], x["daq_samples"], x["daq_broken"]) == (ticks, ticks, 0)
    assert x["daq_dtos"] == ticks * x["daq_dtos_per_tick"]
    mdf = asammdf.MDF(daq)
    got = {name: mdf.get(name, raw=True).samples.tolist() for name in MEASURE}
    cols = _trace_columns(trace)
    # Trace row n: the sensors of tick n and its torque; the firmware's values of tick n.
    assert got["u1"] == cols["u1_raw"] and got["u2"] == cols["u2_raw"]
    assert got["th1"] == cols["th1_raw"] and got["thd2"] == cols["th2_dot_raw"]
    assert got["ph1"] == cols["ph1_raw"]
    assert got["ticks"] == list(range(1, ticks + 1))
    assert mdf.get("u1").unit == "N m"
    assert mdf.get("u1").samples[0] == pytest.approx(cols["u1_raw"][0] * 2.0**-15)


def test_daq_does_not_change_a_fault_runs_damage(tmp_path: Path) -> None:
    pytest.importorskip("asammdf")
    fault = ("--fault", "drop=0.05,corrupt=0.02,seed=4")
    plain, pm = _lockstep(tmp_path, *fault, name="plain")
    daq = ("--daq", str(tmp_path / "d.mf4"), "--measure", *MEASURE)
    with_daq, dm = _lockstep(tmp_path, *fault, *daq, name="daq")
    assert with_daq == plain
    assert dm["faults"] == pm["faults"] and dm["plant_rx"] == pm["plant_rx"]
    assert dm["xcp"]["daq_samples"] == round(float(DURATION) * 1000)


@pytest.mark.parametrize(
    ("words", "needle"),
    [
        (["--daq", "d.mf4"], "--daq FILE.mf4 records the measurements --measure names"),
        (["--measure", "u1"], "--daq FILE.mf4 records the measurements --measure names"),
        (["--daq", "d.csv", "--measure", "u1"], "outputs.daq = 'd.csv': must be an .mf4 file"),
        (["--daq", "d.mf4", "--measure", "u9"], "u9 is no measurement of the firmware"),
        (["-b", "500000", "--daq", "d.mf4", "--measure", "s1", "s2"],
         "--measure: 2 measurements take 2 DTOs a tick, 2000 frames/s; a 500000 bit/s bus "
         "carries at most 1494 frames/s"),
        (["--mode", "realtime", "--calibrate", "controller.zeta=0.2@1s"],
         "run the rig's XCP master in lock-step: add --mode lockstep"),
        (["--calibrate", "controller.zeta=0.2@20s"], "the run's last tick is at 14.999s"),
    ],
)  # fmt: skip
def test_a_refused_xcp_set_up_is_one_line_and_writes_nothing(
    tmp_path: Path, words: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    os.chdir(tmp_path)
    argv = [*NO_CHECKS, "--mode", "lockstep", "--trace", "t.csv", *words]
    assert cli.run_main(PROG, run_main, argv) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err, err
    assert list(tmp_path.iterdir()) == []


# -- across processes -------------------------------------------------------------------


def _rig(*args: str, cwd: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "rig.run", *args], cwd=cwd,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def test_across_processes_a_calibration_lands_on_its_tick(tmp_path: Path, udp_port: str) -> None:
    pytest.importorskip("msgpack", reason="python-can's udp_multicast needs msgpack")
    pytest.importorskip("asammdf")
    bus = ["-i", "udp_multicast", "-c", "239.74.163.51", "--bus-kwargs", f"port={udp_port}",
           "--mode", "lockstep", "--quiet"]  # fmt: skip
    fw = _rig(*bus, "--role", "firmware", cwd=tmp_path)
    plant = _rig(*bus, "--role", "plant", *NO_CHECKS, "--duration", DURATION, *CAL,
                 "--daq", "d.mf4", "--measure", *MEASURE, "--trace", "p.csv",
                 "--metrics", "p.json", cwd=tmp_path)  # fmt: skip
    _out, err = plant.communicate(timeout=120)
    assert plant.returncode == 0, err
    _out, err_fw = fw.communicate(timeout=60)
    assert fw.returncode == 0, err_fw
    assert (tmp_path / "p.csv").read_bytes() == _simulated(tmp_path, *CAL)
    x = json.loads((tmp_path / "p.json").read_text())["xcp"]
    ticks = round(float(DURATION) * 1000)
    assert (x["commits"], x["daq_samples"], x["daq_broken"]) == (1, ticks, 0)
