"""Processor in the loop: the firmware image on an emulated Cortex-M4 against the Python rig.

``make -C firmware_model/c target`` builds ``tlfm_fw_cm4.elf`` (the unchanged C
twin behind an SLCAN front end on UART0, target/); QEMU's mps2-an386 runs it
with the UART on a TCP socket, and python-can's slcan interface talks to it
(``socket://127.0.0.1:PORT``), through ``tools.pil`` or in process.

* the image: freestanding (no C library, heap, semihosting or floating point);
* SLCAN: the channel commands python-can sends, and the error replies;
* lock-step: ``rig.run --role plant`` against the target writes a trace
  byte-identical to ``rig.simulate --controller q15`` (2 s; 3 s with
  ``HYPOTHESIS_PROFILE=ci``), and another plant and initial state in process
  give exactly the offline run of that plant (the target computes; it does not
  play a recording back);
* tools.pil leaves no QEMU behind, whether the rig ends, fails or is
  interrupted;
* fault reaction: a real-time run with the sensor frames withheld for 300 ms
  trips the watchdog on the target, and every TorqueCmd and FwStatus frame
  equals what the Python FirmwareNode sends when fed the same frames;
* FwProfile: the SysTick windows of the step and of the frame handling, under
  ``-icount shift=0``.

Skipped where make, arm-none-eabi-gcc or qemu-system-arm is missing. No
assertion is on a wall-clock time: runs wait for events (a port that accepts,
a frame, a process exit), with generous timeouts only against hangs.
"""

import copy
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest

from firmware_model import codec
from firmware_model.fw_node import FirmwareNode
from firmware_model.params import SmcParams
from firmware_model.smc_q15 import smc_init_q15
from firmware_model.supervisor import FAULT_SENSOR_TIMEOUT, FW_FAULT, FwConfig
from rig.hil.buses import open_bus
from rig.hil.lockstep_protocol import is_start_answer
from rig.hil.plant_node import PlantNode
from rig.offline.closed_loop import run_q15
from rig.plant.physics import PlantParams
from rig.plant.simulator import PAPER_X0, PlantSim
from tests.conftest import NO_CHECKS

pytestmark = pytest.mark.pil

REPO = Path(__file__).resolve().parents[2]
C_DIR = REPO / "firmware_model" / "c"
LONG = os.environ.get("HYPOTHESIS_PROFILE") == "ci"
# 3 s over SLCAN prove what 15 s did, byte for byte the rig.simulate trace of the same
# duration, at a fifth of the emulated target's time, as the guest's SIL runs do: the C
# twin's whole 15 s closed loop is proven on the host (tests/firmware_model/test_c_twin.py,
# the step and the node), the Arm build's arithmetic on five cores (test_c_cores.py).
DURATION_S = "3" if LONG else "2"
WIDE_WATCHDOG = 50  # ticks: the test image's watchdog for the real-time run (see below)
RUN_TIMEOUT_S = 1800  # against hangs only
Run = Callable[..., subprocess.CompletedProcess[str]]  # the run_module and make_c fixtures


def _need_tools() -> None:
    for tool in ("make", "arm-none-eabi-gcc", "arm-none-eabi-nm", "qemu-system-arm"):
        if shutil.which(tool) is None:
            pytest.skip(
                f"{tool} not found (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi "
                "qemu-system-arm)"
            )


from tools import pil  # noqa: E402  (after the skip helpers, as the module's own imports)


def _build(make_c: Run, build: Path, defs: str = "") -> Path:
    r = make_c("target", build, f"TARGET_DEFS={defs}")
    assert r.returncode == 0, r.stdout + r.stderr
    elf = build / "tlfm_fw_cm4.elf"
    assert elf.is_file()
    return elf


@pytest.fixture(scope="module")
def image(tmp_path_factory: pytest.TempPathFactory, make_c: Run) -> Path:
    _need_tools()
    return _build(make_c, tmp_path_factory.mktemp("target"))


@pytest.fixture(scope="module")
def wide_image(tmp_path_factory: pytest.TempPathFactory, make_c: Run) -> Path:
    """The image with a 50-tick watchdog. The emulated UART carries a few hundred sensor
    pairs a second (docs/pil.md: not the 1,000 a real-time run needs), so with the default
    3 ticks a real-time run starves and trips by itself; the fault test needs RUN first."""
    _need_tools()
    return _build(
        make_c, tmp_path_factory.mktemp("target_wide"), f"-DTARGET_WATCHDOG_TICKS={WIDE_WATCHDOG}u"
    )


def _nm(elf: Path) -> dict[str, str]:
    out = subprocess.run(
        ["arm-none-eabi-nm", str(elf)], capture_output=True, text=True, check=True
    ).stdout
    return {line.split()[-1]: line.split()[0] for line in out.splitlines() if line.strip()}


# -- the image -----------------------------------------------------------------------------


def test_image_is_freestanding(image: Path) -> None:
    syms = _nm(image)
    assert int(syms["vector_table"], 16) == 0  # the core boots from address 0
    for fn in (
        "Reset_Handler",
        "SysTick_Handler",
        "UART0RX_IRQHandler",
        "main",
        "fw_node_tick",
        "fw_node_on_frame",
        "smc_step_q15",
        "tlfm_fw_profile_pack",
    ):
        assert fn in syms, fn  # fmt: skip
    # No C library, heap or semihosting; no soft-float helper anywhere in the image.
    for bad in ("malloc", "_sbrk", "initialise_monitor_handles", "_start", "printf"):
        assert bad not in syms, bad
    assert not [s for s in syms if s.startswith(("__aeabi_d", "__aeabi_f"))]
    dis = subprocess.run(
        ["arm-none-eabi-objdump", "-d", str(image)], capture_output=True, text=True, check=True
    ).stdout
    assert not re.search(r"\bbkpt\s+0x00ab\b", dis)  # semihosting trap
    assert not re.search(r"\tv(add|sub|mul|div|ldr|str|mov|cvt)\.?", dis)  # no FPU instruction


# -- SLCAN -----------------------------------------------------------------------------------


def _ask(s: socket.socket, line: bytes) -> bytes:
    """Send one line, return the reply up to its CR or BEL."""
    s.sendall(line)
    reply = b""
    while not reply.endswith((b"\r", b"\a")):
        chunk = s.recv(64)
        assert chunk, "target closed the connection"
        reply += chunk
    return reply


def test_slcan_commands_as_an_slcan_adapter_answers(image: Path) -> None:
    with pil.qemu_target(image) as q, socket.create_connection(("127.0.0.1", q.port)) as s:
        s.settimeout(30)
        # python-can's open sequence: C (already closed: BEL), S8, an empty line, O, O again.
        assert _ask(s, b"C\r") == b"\a"
        assert _ask(s, b"S8\r") == b"\r"
        assert _ask(s, b"\r") == b"\r"
        assert _ask(s, b"t1100\r") == b"\a"  # a frame while closed
        assert _ask(s, b"O\r") == b"\r"
        assert _ask(s, b"O\r") == b"\a"
        assert _ask(s, b"S6\r") == b"\a"  # bit rate only while closed
        assert _ask(s, b"V\r") == b"V0101\r"
        assert _ask(s, b"N\r") == b"NTLFM\r"
        assert _ask(s, b"F\r") == b"F00\r"
        assert _ask(s, b"X\r") == b"\a"
        assert _ask(s, b"t2008" + b"00" * 8 + b"\r") == b"z\r"  # not for the firmware: rejected
        assert _ask(s, b"t2009" + b"00" * 8 + b"\r") == b"\a"  # DLC 9
        assert _ask(s, b"t20020\r") == b"\a"  # odd data length
        assert _ask(s, b"T123456782ABCD\r") == b"Z\r"
        assert _ask(s, b"r1108\r") == b"z\r"
        assert _ask(s, b"t" + b"1" * 40 + b"\r") == b"\a"  # too long
        assert _ask(s, b"C\r") == b"\r"
        assert _ask(s, b"L\r") == b"\r"  # listen-only: no frames from the host
        assert _ask(s, b"t2000\r") == b"\a"


# -- lock-step closed loop -------------------------------------------------------------------


def test_pil_lockstep_trace_is_byte_identical_to_simulate(
    image: Path,
    run_module: Run,
    check_lockstep_run: Callable[..., dict[str, Any]],
    tmp_path: Path,
) -> None:
    trace = tmp_path / "pil.csv"
    metrics = tmp_path / "pil.json"
    r = run_module("tools.pil", "--elf", str(image), "--role", "plant", "--mode", "lockstep",
                   *NO_CHECKS, "--duration", DURATION_S, "--trace", str(trace),
                   "--metrics", str(metrics), "--quiet", timeout=RUN_TIMEOUT_S)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    m = check_lockstep_run(metrics, trace, DURATION_S)
    print(f"PIL lock-step {m['ticks']} ticks: {m['wall_s']:.1f} s wall, trace byte-identical")


def test_pil_calibration_lands_on_its_tick_as_in_simulate(
    image: Path, run_module: Run, tmp_path: Path
) -> None:
    """The rig's XCP master against the image's slave (fw_node.c, xcp.c on the M4): the
    gain set committed before tick 1000's marker runs from tick 1000 on, as
    rig.simulate's, and the DAQ list delivers every tick over the emulated UART."""
    cal = ["--calibrate", "controller.zeta=0.2@1s", "--calibrate", "controller.k_sw=0.02@1s"]
    trace, metrics, sim = tmp_path / "pil.csv", tmp_path / "pil.json", tmp_path / "sim.csv"
    r = run_module("tools.pil", "--elf", str(image), "--role", "plant", "--mode", "lockstep",
                   *NO_CHECKS, "--duration", DURATION_S, *cal, "--measure", "u1", "s1",
                   "--trace", str(trace), "--metrics", str(metrics), "--quiet",
                   timeout=RUN_TIMEOUT_S)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    r = run_module("rig.simulate", "--duration", DURATION_S, *cal, "--trace", str(sim),
                   "--quiet", timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert trace.read_bytes() == sim.read_bytes()
    x = json.loads(metrics.read_text())["xcp"]
    ticks = round(float(DURATION_S) * 1000)
    assert (x["commits"], x["daq_samples"], x["daq_broken"]) == (1, ticks, 0)


def test_pil_rig_started_before_the_target_gives_the_same_trace(
    image: Path, check_lockstep_run: Callable[..., dict[str, Any]], tmp_path: Path
) -> None:
    # Whichever starts first: the rig retries the target's socket and repeats START.
    port = pil.free_port()
    trace = tmp_path / "pil.csv"
    metrics = tmp_path / "pil.json"
    rig = subprocess.Popen(
        [*pil.rig_command(port, ["--role", "plant", "--mode", "lockstep", *NO_CHECKS,
                                 "--duration", DURATION_S, "--trace", str(trace),
                                 "--metrics", str(metrics), "--quiet"])],
        cwd=REPO, env=pil.rig_env(), stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        time.sleep(2.0)  # the rig is up and retrying before QEMU exists
        q = pil.start_qemu(image, port)
        try:
            _out, err = rig.communicate(timeout=RUN_TIMEOUT_S)
        finally:
            pil.stop_qemu(q)
    finally:
        rig.kill()
    assert rig.returncode == 0, err
    check_lockstep_run(metrics, trace, DURATION_S)


def test_pil_other_plant_and_initial_state_compute_the_offline_run(image: Path) -> None:
    params = PlantParams(b_eq=1.5, k_stiff=15.0, j_eq=(0.12, 0.08), j_link=(0.003, 0.007))
    x0 = (0.3, -0.2, 0.01, 0.0, -0.25, 0.15, -0.005, 0.0)
    n = 1500
    with pil.qemu_target(image) as q:
        rec, missing = pil.run_lockstep(q.port, PlantNode(PlantSim(params, x0)), n)
    assert missing == 0
    ref = run_q15(n / 1000, None, params, x0)
    raw = np.array(rec.raw, dtype=np.int64)
    assert np.array_equal(raw, ref.raw)  # sensors and torques, bit for bit
    assert np.array_equal(np.array(rec.x, dtype=float), ref.x)
    paper = run_q15(n / 1000, None, None, PAPER_X0)
    assert not np.array_equal(raw[:, 6:8], paper.raw[:, 6:8])  # a different run, not a replay
    assert np.count_nonzero(raw[:, 6:8]) > n  # the controller acted


# -- tools.pil never leaves QEMU behind -------------------------------------------------


def _qemu_pid(stderr_line: str) -> int:
    m = re.search(r"qemu-system-arm pid (\d+) on 127\.0\.0\.1:(\d+)", stderr_line)
    assert m is not None, stderr_line
    return int(m.group(1))


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_pil_stops_qemu_on_sigint(image: Path, tmp_path: Path) -> None:
    trace = tmp_path / "t.csv"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.pil", "--elf", str(image), "--role", "plant", "--mode",
         "lockstep", "--duration", "600", "--trace", str(trace)],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    assert proc.stderr is not None
    try:
        pid = _qemu_pid(proc.stderr.readline())
        assert not _gone(pid)
        # Wait for the rig's status line (stderr, once a second) to show simulated time.
        for line in proc.stderr:
            m = re.search(r"\| sim\s+([\d.]+) s", line)
            if m and float(m.group(1)) > 0:
                break
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + signal.SIGINT, err
    assert _gone(pid)
    assert trace.read_text().count("\n") > 1  # the interrupted run still wrote what it ran


def test_pil_stops_qemu_when_the_rig_fails(image: Path, run_module: Run) -> None:
    r = run_module("tools.pil", "--elf", str(image), "--role", "plant", "--watchdog", "0",
                   timeout=300)  # fmt: skip
    assert r.returncode == 2, r.stderr  # rig.run refused --watchdog 0, by its setting's name
    assert "supervisor.watchdog = 0: must be an integer in 1..255" in r.stderr
    assert _gone(_qemu_pid(r.stderr))


def test_pil_reports_a_missing_image(tmp_path: Path, run_module: Run) -> None:
    r = run_module("tools.pil", "--elf", str(tmp_path / "none.elf"), "--role", "plant")
    assert r.returncode == 2 and "no such image" in r.stderr, r.stderr


# -- fault reaction ---------------------------------------------------------------------------

# Real-time run, phases by target tick (one TorqueCmd per tick).
OUTAGE_START = 400  # ticks of streaming before the outage
OUTAGE_TICKS = 300  # nothing sent
RESET_AT = 900  # streaming again (latched: FAULT holds), then RESET, then streaming
END_AT = 1200


def _sensor_pair(p: int) -> list[tuple[int, bytes]]:
    """Pair p (counter p mod 16): slowly moving values, so the torques depend on which
    samples the firmware holds."""
    c = p & 0x0F
    w = p % 64
    return [
        (codec.SENSOR1_ID, codec.encode_sensor(1, c, 800 + 5 * w, -300 + 3 * w, 40 - w)),
        (codec.SENSOR2_ID, codec.encode_sensor(2, c, -600 + 4 * w, 250 - 2 * w, -20 + w)),
    ]


def _control(bus: can.BusABC, command: int, mode: int = codec.RigMode.REALTIME) -> None:
    data = codec.encode_control(command, mode, 0)
    bus.send(can.Message(arbitration_id=codec.CONTROL_ID, data=data, is_extended_id=False))


def _next_pair(t: int, tick_field: int, pair: int) -> bool:
    """Paced by the target: the next pair once the last one's link-1 counter shows in the
    TorqueCmd's Tick field (its low nibble: after the outage the target's seq steps by its
    own tick count, not by this plant's pairs), and once when the outage ends."""
    streaming = not OUTAGE_START <= t < OUTAGE_START + OUTAGE_TICKS
    return streaming and ((tick_field & 0x0F) == (pair & 0x0F) or t == OUTAGE_START + OUTAGE_TICKS)


def _drive_realtime_outage(bus: can.BusABC) -> tuple[list[tuple[int, bytes]], list[int], list]:
    """Act as a plant paced by the target's ticks: a new sensor pair once the previous
    pair's link-1 frame shows in a TorqueCmd (its Tick field is link 1's extended alive
    counter), except during the outage.

    Returns the frames sent after START in order, and per target tick the number of them
    sent before its TorqueCmd arrived (the frames it can have consumed) and the frames it
    sent (TorqueCmd, FwStatus; FwProfile dropped).
    """
    sent: list[tuple[int, bytes]] = []
    bound: list[int] = []
    ticks: list[list[tuple[int, bytes]]] = []

    def send(can_id: int, data: bytes) -> None:
        bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
        sent.append((can_id, data))

    _control(bus, codec.RigCommand.START)
    pair = 1
    for f in _sensor_pair(pair):
        send(*f)
    while len(ticks) < END_AT:
        msg = bus.recv(30.0)
        assert msg is not None, "the target sent nothing for 30 s"
        data = bytes(msg.data)
        if msg.arbitration_id == codec.STATUS_ID and ticks:
            ticks[-1].append((codec.STATUS_ID, data))
        if msg.arbitration_id != codec.TORQUE_ID:
            continue
        ticks.append([(codec.TORQUE_ID, data)])
        bound.append(len(sent))
        t = len(ticks)
        if t == RESET_AT:
            send(codec.CONTROL_ID, codec.encode_control(codec.RigCommand.RESET, 0, 0))
        if t < END_AT and _next_pair(t, codec.decode_torque(data)[6], pair):
            pair += 1
            for f in _sensor_pair(pair):
                send(*f)
    _control(bus, codec.RigCommand.STOP)
    _drain_after_stop(bus, ticks)
    return sent, bound, ticks


def _drain_after_stop(bus: can.BusABC, ticks: list[list[tuple[int, bytes]]]) -> None:
    """The last tick's FwStatus may follow its TorqueCmd; the ticks the target ran before
    it read our STOP are not part of the run."""
    while (msg := bus.recv(1.0)) is not None:
        if msg.arbitration_id == codec.TORQUE_ID:
            return
        if msg.arbitration_id == codec.STATUS_ID:
            ticks[-1].append((codec.STATUS_ID, bytes(msg.data)))


class _Cons:
    """A candidate's feeding history: per tick, how many frames it had consumed."""

    __slots__ = ("k", "prev")

    def __init__(self, k: int, prev: "_Cons | None") -> None:
        self.k = k
        self.prev = prev

    def to_list(self) -> list[int]:
        out = []
        node: _Cons | None = self
        while node is not None:
            out.append(node.k)
            node = node.prev
        return out[::-1]


def _replay(
    sent: list[tuple[int, bytes]], bound: list[int], ticks: list, cfg: FwConfig
) -> list[int]:
    """Feed the Python FirmwareNode the sent frames, in order, choosing per tick how many
    had reached the target (at most bound[t]); keep every choice under which the model's
    frames of that tick equal the target's. Returns, for one consistent history, the number
    of frames consumed by each tick; fails if no history reproduces every frame."""
    start = FirmwareNode(smc_init_q15(SmcParams()), cfg)
    cands: list[tuple[int, FirmwareNode, _Cons | None]] = [(0, start, None)]
    for t, (b, want) in enumerate(zip(bound, ticks, strict=True)):
        nxt: dict[tuple[int, str], tuple[int, FirmwareNode, _Cons]] = {}
        for k, node, hist in cands:
            for k2 in range(k, b + 1):
                n2 = copy.deepcopy(node)
                for can_id, data in sent[k:k2]:
                    n2.on_frame(can_id, False, False, False, data)
                if n2.tick() == want:
                    nxt.setdefault((k2, repr(n2.fw)), (k2, n2, _Cons(k2, hist)))
        assert nxt, f"tick {t + 1}: no feeding of the sent frames gives the target's {want}"
        cands = list(nxt.values())
    hist = cands[0][2]
    assert hist is not None
    return hist.to_list()


def test_fault_reaction_on_target_matches_the_python_model(wide_image: Path) -> None:
    cfg = FwConfig(watchdog_ticks=WIDE_WATCHDOG)
    with pil.qemu_target(wide_image) as q:
        bus = open_bus("slcan", pil.slcan_channel(q.port), 1_000_000)
        try:
            sent, bound, ticks = _drive_realtime_outage(bus)
        finally:
            bus.shutdown()
    assert len(ticks) == END_AT
    consumed = _replay(sent, bound, ticks, cfg)  # every TorqueCmd and FwStatus, exactly

    faults = [codec.decode_torque(tk[0][1])[5] for tk in ticks]
    status = {
        t + 1: codec.decode_status(f[1]) for t, tk in enumerate(ticks) for f in tk[1:]
    }  # tick -> (state, fault_code, rx_ok, rx_rejected, ticks, sat_count)
    run, fault = codec.FwState.RUN, codec.FwState.FAULT
    assert status[OUTAGE_START][0] == run, "the target was not in RUN before the outage"
    assert not any(faults[:OUTAGE_START])
    # The last link-1 frame before the outage, and the tick that consumed it.
    last_l1 = max(i for i, (cid, _) in enumerate(sent[: bound[OUTAGE_START]])
                  if cid == codec.SENSOR1_ID)  # fmt: skip
    fed_at = next(t + 1 for t, k in enumerate(consumed) if k > last_l1)
    trip = next(t + 1 for t, f in enumerate(faults) if f)
    assert trip - fed_at == WIDE_WATCHDOG  # safe state exactly when the watchdog runs out
    assert trip < OUTAGE_START + OUTAGE_TICKS
    after = [s for t, s in status.items() if trip <= t < RESET_AT]
    assert after and all(s[:2] == (fault, codec.FaultCode.SENSOR_TIMEOUT) for s in after)
    assert all(faults[trip - 1 : RESET_AT])  # latched through the resumed frames
    back = [s for t, s in status.items() if t > RESET_AT + WIDE_WATCHDOG]
    assert back and all(s[:2] == (run, codec.FaultCode.NONE) for s in back)
    l1_index = [i for i, (cid, _) in enumerate(sent[: last_l1 + 1]) if cid == codec.SENSOR1_ID]
    l1_fed = [next(t + 1 for t, k in enumerate(consumed) if k > i) for i in l1_index]
    gaps = np.diff(l1_fed)
    print(
        f"real time: {len(l1_fed)} sensor pairs in {fed_at} ticks, largest gap {gaps.max()} "
        f"ticks (a 3-tick watchdog trips on a gap of 3)"
    )
    print(
        f"outage: link 1 last fed at tick {fed_at}, safe state at {trip} "
        f"({trip - fed_at} ticks, watchdog {WIDE_WATCHDOG}); {len(status)} FwStatus frames "
        f"equal to the Python model's"
    )


# -- cycle profile --------------------------------------------------------------------------


def test_profile_frames_under_icount(image: Path) -> None:
    log = pil.FrameLog()
    n = 1050  # the reports after ticks 100..1000 arrive before the plant's last tick ends
    with pil.qemu_target(image, icount=True) as q:
        rec, missing = pil.run_lockstep(q.port, PlantNode(PlantSim()), n, log)
    assert missing == 0 and len(rec.x) == n
    prof = pil.profile_summary(log.frames)
    assert set(prof) == {"step", "frame"}
    windows = n // 100
    assert prof["step"]["windows"] == windows and prof["step"]["samples"] == 100 * windows
    assert prof["frame"]["samples"] == 200 * windows  # two sensor frames a tick, START not fed
    for p in prof.values():
        assert 0 < p["min"] <= p["mean"] <= p["max"] < 25_000  # within one 1 ms SysTick period
    print(f"FwProfile under -icount shift=0 (SysTick counts; x40 = instructions): {prof}")


def test_port_report_prints_the_measured_instructions(tmp_path: Path, run_module: Run) -> None:
    _need_tools()
    out = tmp_path / "report.json"
    r = run_module("tools.port_report", "--pil", "--pil-ticks", "250", "--json", str(out),
                   "--build", str(tmp_path / "build"), timeout=900)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(out.read_text())["pil"]
    assert rep["image"]["data"] == 0 and 0 < rep["image"]["bss"] < rep["image"]["stack_reserved"]
    assert rep["profile_counts"]["step"]["windows"] == 2
    ipt = rep["instructions_per_tick"]
    assert 0 < ipt["mean"] <= ipt["max"]
    assert [h["hz"] for h in rep["headroom"]] == [168_000_000, 16_000_000]
    for h in rep["headroom"]:
        assert h["cycles_per_tick"] == ipt["max"] * h["cpi"]
        assert h["headroom_factor"] == h["budget_cycles"] / h["cycles_per_tick"]
    xcp = rep["xcp"]  # the same run with the rig's master and a DAQ list (tools.pil.DAQ_PROFILE)
    assert xcp["dtos_per_tick"] == 4 and xcp["step_with_daq"]["windows"] == 2
    assert 0 < xcp["per_tick"]["mean"] < xcp["step_with_daq"]["mean"] * rep["insn_per_count"]
    assert "the XCP work of a tick" in r.stdout
    assert "cycle profile: QEMU mps2-an386 -icount shift=0" in r.stdout
    assert "headroom x" in r.stdout


# -- the fault reaction through the rig's own fault injection, in lock-step -------------------

RIG_OUTAGE = "outage=1.0s+0.05s"  # 50 ticks of silence both ways from tick 1000
RIG_OUTAGE_TICK = 1000


def _status_frames(log: Path) -> list[tuple[int, ...]]:
    """The FwStatus frames of a run's log, decoded, the lock-step START answers left out."""
    with can.LogReader(str(log)) as reader:
        return [
            codec.decode_status(bytes(m.data))
            for m in reader
            if m.arbitration_id == codec.STATUS_ID and not is_start_answer(m)
        ]


def test_rig_outage_puts_the_target_in_the_safe_state_as_the_python_model(
    image: Path, run_module: Run, tmp_path: Path
) -> None:
    """``--fault outage=...`` of ``rig.run`` itself, against the unchanged image (3-tick
    watchdog) in lock-step: the plant injects the outage on its side of the bus, as against
    any external firmware. The target's trace and FwStatus sequence equal those of the same
    run with the Python firmware in the rig's process."""
    run = [*NO_CHECKS, "--mode", "lockstep", "--duration", "2", "--fault", RIG_OUTAGE, "--quiet"]
    pil_out = [f"--{k}={tmp_path / ('pil.' + e)}" for k, e in (("trace", "csv"), ("log", "log"))]
    one_out = [f"--{k}={tmp_path / ('one.' + e)}" for k, e in (("trace", "csv"), ("log", "log"))]
    r = run_module("tools.pil", "--elf", str(image), "--role", "plant", *run, *pil_out,
                   "--metrics", str(tmp_path / "pil.json"), timeout=RUN_TIMEOUT_S)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    r = run_module("rig.run", *run, *one_out, timeout=RUN_TIMEOUT_S)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (tmp_path / "pil.csv").read_bytes() == (tmp_path / "one.csv").read_bytes()
    target, model = _status_frames(tmp_path / "pil.log"), _status_frames(tmp_path / "one.log")
    assert target == model
    # The safe state: FAULT (latched) with SENSOR_TIMEOUT from the first FwStatus after the
    # outage on; zero torque applied from the watchdog's tick on.
    states = [(s[0], s[1]) for s in target]
    fault = (FW_FAULT, FAULT_SENSOR_TIMEOUT)
    assert fault not in states[: RIG_OUTAGE_TICK // 100] and states[-1] == fault
    rows = (tmp_path / "pil.csv").read_text().splitlines()[1:]
    u = [tuple(float(v) for v in row.split(",")[-2:]) for row in rows]
    trip = next(n for n in range(RIG_OUTAGE_TICK, len(u)) if u[n] == (0.0, 0.0))
    assert trip - RIG_OUTAGE_TICK <= FwConfig().watchdog_ticks + 1
    assert all(x == (0.0, 0.0) for x in u[trip:])
    m = json.loads((tmp_path / "pil.json").read_text())
    assert m["unanswered_ticks"] == 0
    print(
        f"PIL outage: trace and {len(target)} FwStatus frames equal the Python model's; "
        f"zero torque from tick {trip} ({trip - RIG_OUTAGE_TICK} after the outage began)"
    )
