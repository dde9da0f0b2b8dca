"""pyxcp, the anchor XCP master written by others, against the Python firmware in another
process over python-can's udp_multicast, as an engineer's laptop would talk to an ECU:
its own scripts ``xcp-info`` and ``xcp-id-scanner`` with the shipped configuration
(``dbc/pyxcp_conf.py``, the interface and channel on the command line), and a session
(``tests/rig/hil/pyxcp_session.py``) that unlocks, reads the gains, downloads new ones
through the commit point and runs a DAQ list at 1 kHz in real time.

Each test has its own multicast group and port (``udp_port``). No assertion is on a
wall-clock figure; the session's round-trip times are printed, not judged.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import can
import pytest

from firmware_model import codec, formats, xcp, xcp_map
from firmware_model.fw_node import FirmwareNode
from firmware_model.params import SmcParams
from firmware_model.smc_q15 import smc_init_q15
from firmware_model.supervisor import FwConfig
from tests.conftest import NO_CHECKS

pytest.importorskip("msgpack", reason="python-can's udp_multicast needs msgpack")
pytest.importorskip("pyxcp", reason="the xcp extra: pip install -e '.[xcp]'")

REPO = Path(__file__).resolve().parents[3]
CONF = REPO / "dbc" / "pyxcp_conf.py"
RUN_TIMEOUT_S = 120  # against hangs only
SESSION_TIMEOUT_S = 300  # the session on a loaded machine (three processes, two cores)
# pyxcp's answer timeout in the session: on two loaded cores the real-time firmware answers
# a command seconds late at worst, and a late answer pyxcp has given up on would be taken
# for the next command's (its retries re-read from the first address): wait for it.
PYXCP_TIMEOUT_S = 10


def pyxcp_script(name: str) -> str:
    """One of pyxcp's console scripts, beside this interpreter (a venv) or on PATH."""
    beside = Path(sys.executable).with_name(name)
    found = str(beside) if beside.exists() else shutil.which(name)
    if found is None:
        pytest.skip(f"{name} not found (pip install -e '.[xcp]')")
    return found


def udp_args(group: str, port: str) -> list[str]:
    """pyxcp's interface and channel for a udp_multicast bus: all a user sets."""
    return ["--Can.interface=udp_multicast", f"--Can.channel={group}",
            f"--Udp_Multicast.port={port}"]  # fmt: skip


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO), "COLUMNS": "120"}


def _firmware(group: str, port: str, *extra: str, cwd: Path) -> subprocess.Popen[str]:
    """``rig.run --role firmware`` on the group: idle until a plant's START, its XCP
    slave answering meanwhile."""
    return subprocess.Popen(
        [sys.executable, "-m", "rig.run", "-i", "udp_multicast", "-c", group,
         "--bus-kwargs", f"port={port}", "--role", "firmware", "--quiet", *extra],
        cwd=cwd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def _stop(p: subprocess.Popen[str]) -> str:
    """SIGINT (the rig stops as on Ctrl-C) and its stderr."""
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
    _out, err = p.communicate(timeout=RUN_TIMEOUT_S)
    return err


def run_script(name: str, *args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """pyxcp's script with the shipped configuration; CONNECT retried while the firmware
    comes up."""
    return subprocess.run(
        [pyxcp_script(name), "-c", str(CONF), "--General.connect_retries=20", *args],
        cwd=cwd, env=_env(), capture_output=True, text=True, timeout=RUN_TIMEOUT_S, check=False,
    )  # fmt: skip


def assert_clean(r: subprocess.CompletedProcess[str]) -> str:
    """Exit 0, no traceback, no error logged; the output."""
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    assert "Traceback" not in out and "ERROR" not in out, out
    return out


def test_xcp_info_and_xcp_id_scanner_run_clean(tmp_path: Path, udp_port: str) -> None:
    group = "239.74.163.51"
    fw = _firmware(group, udp_port, cwd=tmp_path)
    try:
        info = assert_clean(run_script("xcp-info", *udp_args(group, udp_port), cwd=tmp_path))
        scan = assert_clean(run_script("xcp-id-scanner", *udp_args(group, udp_port), cwd=tmp_path))
    finally:
        err = _stop(fw)
    ids = [f"ASCII_TEXT: {xcp.ID_TEXT}", f"FILENAME: {xcp.ID_FILE}",
           f"FILE_AND_PATH: {xcp.ID_FILE_EXT}"]  # fmt: skip
    for line in ids:
        assert line in info and line in scan, (line, info, scan)
    # What CONNECT and the DAQ queries announce, and both locks found closed (then opened
    # with the configuration's key function: a wrong key would have ended the session).
    for fact in ("'supportsCalpag': True", "'supportsDaq': True", "'maxCto': 8",
                 "'byteOrder': EnumIntegerString.new(0, 'INTEL')", "daq   : True",
                 "calpag: True", "'name': 'tick'", f"'maxDaq': {xcp_map.MAX_DAQ}",
                 "'pidOffSupported': True", "one CAN-ID per DAQ-list", "Done."):  # fmt: skip
        assert fact in info, (fact, info)
    # GET_SLAVE_ID and GET_DAQ_ID (XCP on CAN's transport-layer commands): the DBC's IDs.
    assert f"identifier = {xcp_map.XCP_CMD_ID}" in info, info
    for n, daq_id in enumerate(xcp_map.XCP_DAQ_IDS):
        assert f"DAQ-list #{n}: Container: \n    canIdFixed = (enum) FIXED 1\n" \
               f"    identifier = {daq_id}\n" in info, info  # fmt: skip
    assert "Traceback" not in err, err


# -- a session in real time ------------------------------------------------------------------

SESSION = REPO / "tests" / "rig" / "hil" / "pyxcp_session.py"
DAQ_TICKS = 10_000  # the 10 s at 1 kHz
# Two lists, two DTOs a tick: pyxcp's process reads every frame of the multicast group in
# Python, and a response it drops while DAQ runs is waited for forever (DTOs keep
# resetting its timeout), so the test keeps the group's load near the control traffic's.
DAQ_LISTS = 2
MIN_ARRIVED = 0.999  # of the DTOs the firmware sent, per list
K_SW_NM = 0.015  # the new switching gain K (the paper's is 0.01 N m)
# A wide, non-latching watchdog: on two busy cores the plant's frames come late now and
# then, and the test is about what the firmware computed, not about its fault reaction.
WATCHDOG = 50


def _values(fw: FirmwareNode) -> dict[str, int]:
    """What the tick just run computed, from the model's own state (not through XCP)."""
    f, out = fw.fw, fw.last
    return {"ticks": f.ticks, "ticks16": f.ticks & 0xFFFF, "u1": out.u1, "u2": out.u2,
            "s1": out.s1, "state": f.state, "fault_code": f.fault_code, "u_eq1": out.u_eq1,
            "sat1": out.sat1, "sat2": out.sat2, "u_sw1": out.u_sw1, "sgn1": out.sgn1,
            "sgn2": out.sgn2}  # fmt: skip


def replay(log: Path) -> tuple[dict[int, dict[str, int]], dict[int, int]]:
    """The firmware's log through a fresh model: every frame it received (Rx), in its order,
    and a tick at each TorqueCmd it sent (Tx), as its real-time loop ran them. Returns what
    each tick computed, keyed by the tick counter, and the DTOs it sent per DAQ list."""
    node = FirmwareNode(smc_init_q15(SmcParams()), FwConfig(watchdog_ticks=WATCHDOG, latch=False))
    ticks: dict[int, dict[str, int]] = {}
    sent = dict.fromkeys(range(len(xcp_map.XCP_DAQ_IDS)), 0)
    for msg in can.LogReader(str(log)):
        i, data = msg.arbitration_id, bytes(msg.data)
        if msg.is_rx:
            node.on_frame(i, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame, data)
            node.reply()
        elif i == codec.TORQUE_ID:
            frames = node.tick()
            assert frames[0] == (i, data), "the replay left the live run"
            ticks[node.fw.ticks] = _values(node)
        elif i in xcp_map.XCP_DAQ_IDS:
            sent[xcp_map.XCP_DAQ_IDS.index(i)] += 1
    return ticks, sent


def _udp_rcvbuf_errors() -> int:
    """This machine's UDP datagrams dropped for a full receive buffer (all sockets)."""
    lines = [ln.split() for ln in Path("/proc/net/snmp").read_text().splitlines()
             if ln.startswith("Udp:")]  # fmt: skip
    return int(dict(zip(lines[0], lines[1], strict=True))["RcvbufErrors"])


def _check_samples(doc: dict, ticks: dict[int, dict[str, int]], sent: dict[int, int]) -> None:
    by16 = {k & 0xFFFF: v for k, v in ticks.items()}
    for n, (names, samples) in enumerate(zip(doc["lists"], doc["samples"], strict=True)):
        for values in samples:
            got = dict(zip(names, values, strict=True))
            ref = ticks[got["ticks"]] if "ticks" in got else by16[got["ticks16"]]
            assert got == {k: ref[k] for k in names}, got
        got = len(samples)
        print(f"DAQ list {n} {names}: {got} of {sent[n]} DTOs sent arrived ({sent[n] - got} lost)")
        assert got >= MIN_ARRIVED * sent[n], (n, got, sent[n])


def test_a_pyxcp_session_calibrates_and_measures_at_1_khz(tmp_path: Path, udp_port: str) -> None:
    group = "239.74.163.52"
    bus = ["-i", "udp_multicast", "-c", group, "--bus-kwargs", f"port={udp_port}",
           "--mode", "realtime", "--spin-us", "0"]  # fmt: skip
    fw = _firmware(group, udp_port, "--mode", "realtime", "--spin-us", "0",
                   "--watchdog", str(WATCHDOG),
                   "--no-latch", "--log", "fw.log", cwd=tmp_path)  # fmt: skip
    plant = subprocess.Popen(
        [sys.executable, "-m", "rig.run", *bus, "--role", "plant", *NO_CHECKS,
         "--duration", "300", "--watchdog", str(WATCHDOG), "--no-latch", "--quiet"],
        cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    drops = _udp_rcvbuf_errors()
    try:
        r = subprocess.run(
            [sys.executable, str(SESSION), "-c", str(CONF), *udp_args(group, udp_port),
             "--General.connect_retries=20", f"--Transport.timeout={PYXCP_TIMEOUT_S}",
             "--ticks", str(DAQ_TICKS), "--lists", str(DAQ_LISTS), "--k-sw", str(K_SW_NM),
             "--rtt", "100",
             "--out", str(tmp_path / "session.json")],
            cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=SESSION_TIMEOUT_S,
            check=False,
        )  # fmt: skip
    finally:
        _stop(plant)
        _stop(fw)
    drops = _udp_rcvbuf_errors() - drops
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads((tmp_path / "session.json").read_text())
    rtt = doc["rtt_us"]
    print(
        f"SHORT_UPLOAD over udp_multicast: median {rtt['median']:.0f} us, p99 "
        f"{rtt['p99']:.0f} us, min {rtt['min']:.0f} us ({rtt['n']} round trips)"
    )
    s = smc_init_q15(SmcParams())
    assert doc["gains_before"]["link1.k_sw"] == s.link1.k_sw  # the paper's K
    raw = round(K_SW_NM / formats.U_LSB_NM)
    assert doc["gains_after"]["link1.k_sw"] == doc["gains_after"]["link2.k_sw"] == raw
    assert doc["commit"]["commits_after"] == doc["commit"]["commits_before"] + 1
    ticks, sent = replay(tmp_path / "fw.log")
    daq = doc["daq"]
    assert len(daq["samples"][0]) >= DAQ_TICKS
    print(
        f"{daq['seconds']:.1f} s of DAQ; UDP receive-buffer drops on this machine "
        f"meanwhile: {drops}"
    )
    _check_samples(daq, ticks, sent)
