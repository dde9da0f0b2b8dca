"""The rig's XCP master: scheduled calibration lands on its tick in lock-step (the trace is
``rig.simulate``'s with the same change, in one process and across processes), DAQ
records what the firmware computed at every tick, XCP is exempt from faults and never
the plant's input, and a DAQ list the bus cannot carry is refused with the figure."""

import csv
import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import can
import pytest

from firmware_model import codec
from firmware_model.fw_node import FirmwareNode
from firmware_model.params import SmcParams
from firmware_model.smc_q15 import smc_init_q15
from firmware_model.supervisor import FwConfig
from firmware_model.xcp import xcp_take
from firmware_model.xcp_map import CAL_BASE, CAL_FIELDS, CTYPES, XCP_DAQ_IDS, XCP_RES_ID
from rig import cli
from rig.hil.buses import open_bus
from rig.hil.loops import lockstep_firmware
from rig.hil.plant_node import PlantNode, PlantRxReason
from rig.hil.port import Port
from rig.hil.xcp_master import (
    DOWNLOAD_MAX,
    DaqRecorder,
    Transport,
    XcpError,
    XcpMaster,
    daq_layout,
    gain_writes,
)
from rig.native import twin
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
    before = (plant.cmd, plant.cmd_counter)
    for can_id in (XCP_RES_ID, *XCP_DAQ_IDS):
        r = plant.on_frame(can_id, False, False, bytes(range(8)))
        assert r == PlantRxReason.NOT_FOR_PLANT
    assert (plant.cmd, plant.cmd_counter) == before


def _direct(fw: FirmwareNode, answer: bool = True) -> Transport:
    """The master wired straight to a firmware node: each CTO fed, its reply queued."""
    queue: list[can.Message] = []

    def send(can_id: int, data: bytes) -> None:
        fw.on_frame(can_id, False, False, False, data)
        for rid, rdata in fw.reply() if answer else ():
            queue.append(can.Message(arbitration_id=rid, data=rdata, is_extended_id=False))

    return Transport(send, lambda _t: queue.pop(0) if queue else None, lambda _m: None,
                     timeout_s=0.2)  # fmt: skip


def test_the_master_names_the_slaves_refusal() -> None:
    fw = FirmwareNode(smc_init_q15(SmcParams()))
    m = XcpMaster(_direct(fw))
    m.connect(resources=())  # connected, nothing unlocked
    with pytest.raises(XcpError, match=r"^XCP DOWNLOAD: the slave answered ERR_ACCESS_LOCKED$"):
        m.download(CAL_BASE, b"\0\0")
    m.connect()
    m.calibrate(SmcParams(zeta=0.2))
    # CONNECT, SET_MTA + the refused DOWNLOAD; CONNECT, GET_SEED + UNLOCK twice; then
    # SET_MTA + DOWNLOAD for each run of fields and for the commit byte.
    assert (m.commits, m.ctos) == (1, 3 + 5 + 2 * (len(gain_writes(SmcParams())) + 1))
    assert xcp_take(fw.fw.xcp, fw.fw.smc) == 1  # committed: the tick boundary takes it
    new = smc_init_q15(SmcParams(zeta=0.2))
    assert (fw.fw.smc.link1, fw.fw.smc.link2) == (new.link1, new.link2)


def test_a_silent_slave_is_one_line_naming_the_command() -> None:
    m = XcpMaster(_direct(FirmwareNode(smc_init_q15(SmcParams())), answer=False))
    with pytest.raises(XcpError, match=r"^XCP CONNECT: no response within 0.2 s"):
        m.connect()


# -- lock-step runs ---------------------------------------------------------------------


def test_a_calibration_lands_on_its_tick_as_in_rig_simulate(tmp_path: Path) -> None:
    trace, m = _lockstep(tmp_path, *CAL)
    assert trace == _simulated(tmp_path, *CAL)
    assert trace != _simulated(tmp_path)  # the change took effect
    assert m["xcp"]["commits"] == 1
    _, plain_m = _lockstep(tmp_path, name="plain")
    assert "xcp" not in plain_m


def test_calibrate_without_a_mode_runs_in_lock_step(tmp_path: Path) -> None:
    """``rig.run --calibrate ...`` as typed: no layer chose a mode, so the run is the
    lock-step one its gain set lands on (an explicit real-time mode is refused)."""
    trace, metrics = tmp_path / "t.csv", tmp_path / "m.json"
    argv = [*NO_CHECKS, "--duration", DURATION, "--quiet", "--force",
            "--trace", str(trace), "--metrics", str(metrics), *CAL]  # fmt: skip
    assert cli.run_main(PROG, run_main, argv) == 0
    assert json.loads(metrics.read_text())["scenario"]["run"]["mode"] == "lockstep"
    assert trace.read_bytes() == _simulated(tmp_path, *CAL)


def test_the_scenario_files_calibrate_tables_are_the_options(tmp_path: Path) -> None:
    sc = tmp_path / "cal.toml"
    sc.write_text("[[calibrate]]\nat = 0.5\ncontroller.zeta = 0.2\ncontroller.k_sw = 0.02\n")
    assert _simulated(tmp_path, "--scenario", str(sc)) == _simulated(tmp_path, *CAL)
    half = tmp_path / "half.toml"  # the command line's entries add to the file's
    half.write_text("[[calibrate]]\nat = 0.5\ncontroller.zeta = 0.2\n")
    got = _simulated(tmp_path, "--scenario", str(half), "--calibrate", CAL[3])
    assert got == _simulated(tmp_path, *CAL)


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
        (["--daq", "d.csv", "--measure", "u1"], "outputs.daq = 'd.csv': must be an .mf4 file"),
        (["--daq", "d.mf4", "--measure", "u9"], "u9 is no measurement of the firmware"),
        (["-b", "500000", "--daq", "d.mf4", "--measure", "s1", "s2"],
         "--measure: 2 measurements take 2 DTOs a tick, 2000 frames/s; a 500000 bit/s bus "
         "carries at most 1494 frames/s"),
        (["--mode", "realtime", "--calibrate", "controller.zeta=0.2@1s"],
         "--calibrate lands a gain set on its tick in lock-step: add --mode lockstep"),
        (["--calibrate", "controller.zeta=0.2@20s"], "the run's last tick is at 14.999s"),
    ],
)  # fmt: skip
def test_a_refused_xcp_set_up_is_one_line_and_writes_nothing(
    tmp_path: Path, words: list[str], needle: str, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    monkeypatch.chdir(tmp_path)
    argv = [*NO_CHECKS, "--mode", "lockstep", "--trace", "t.csv", *words]
    assert cli.run_main(PROG, run_main, argv) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err, err
    assert list(tmp_path.iterdir()) == []


def test_in_real_time_daq_delivers_every_tick_in_one_process(tmp_path: Path) -> None:
    m = tmp_path / "rt.json"
    argv = [*NO_CHECKS, "--duration", "0.5", "--spin-us", "0", "--measure", "ticks", "u1",
            "--metrics", str(m), "--quiet"]  # fmt: skip
    assert cli.run_main(PROG, run_main, argv) == 0
    x = json.loads(m.read_text())["xcp"]
    assert (x["daq_ticks"], x["daq_samples"], x["daq_broken"]) == (500, 500, 0)
    assert "close_error" not in x


def test_the_firmware_role_refuses_the_masters_options(
    capsys: pytest.CaptureFixture[str],
) -> None:
    argv = ["--role", "firmware", "-i", "udp_multicast", "--mode", "lockstep", "--measure", "s1"]
    assert cli.run_main(PROG, run_main, argv) == cli.EXIT_USAGE
    assert capsys.readouterr().err == (
        f"{PROG}: error: --calibrate, --daq and --measure are the plant's XCP master's; "
        "give them to the plant (a firmware-only run has none)\n"
    )


def test_a_firmware_without_the_slave_fails_the_run_in_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(FirmwareNode, "reply", lambda self: [])  # a firmware that never answers
    argv = [*NO_CHECKS, "--mode", "lockstep", "--duration", "0.1", "--measure", "s1",
            "--metrics", str(tmp_path / "m.json"), "--quiet"]  # fmt: skip
    assert cli.run_main(PROG, run_main, argv) == cli.EXIT_RUN_FAILED
    err = capsys.readouterr().err
    assert err == (
        f"{PROG}: error: XCP CONNECT: no response within 2 s; is the firmware one with the "
        "XCP slave (firmware_model.xcp)?\n"
    )
    assert json.loads((tmp_path / "m.json").read_text())["error"].startswith("XCP CONNECT")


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


class _CFirmware(twin.CNode):
    """The C firmware node (fw.c, fw_node.c and its XCP slave, xcp.c: what sil_node.c
    runs behind its socket), answering START as the lock-step loop asks."""

    def status_frame(self) -> tuple[int, bytes]:
        return codec.STATUS_ID, codec.encode_status(*self.status())


def test_the_c_slave_takes_the_calibration_on_its_tick(tmp_path: Path, udp_port: str) -> None:
    pytest.importorskip("msgpack", reason="python-can's udp_multicast needs msgpack")
    if twin.find_compiler() is not None:
        pytest.skip(twin.find_compiler() or "")
    lib = twin.load(twin.cached_library())
    fw = _CFirmware(lib, smc_init_q15(SmcParams()), FwConfig())
    group = "239.74.163.52"
    port = Port(open_bus("udp_multicast", group, None, {"port": int(udp_port)}))
    stop = threading.Event()
    loop = threading.Thread(target=lockstep_firmware, args=(fw, port, stop, 60.0))
    loop.start()
    try:
        plant = _rig("-i", "udp_multicast", "-c", group, "--bus-kwargs", f"port={udp_port}",
                     "--mode", "lockstep", "--quiet", "--role", "plant", *NO_CHECKS,
                     "--duration", DURATION, *CAL, "--measure", *MEASURE, "--trace", "p.csv",
                     "--metrics", "p.json", cwd=tmp_path)  # fmt: skip
        _out, err = plant.communicate(timeout=120)
    finally:
        stop.set()
        loop.join(10)
        port.bus.shutdown()
    assert plant.returncode == 0, err
    assert (tmp_path / "p.csv").read_bytes() == _simulated(tmp_path, *CAL)
    x = json.loads((tmp_path / "p.json").read_text())["xcp"]
    assert (x["commits"], x["daq_samples"], x["daq_broken"]) == (
        1,
        round(float(DURATION) * 1000),
        0,
    )
