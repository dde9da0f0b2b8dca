"""pyxcp, the anchor XCP master written by others, against the Python firmware in another
process over python-can's udp_multicast, as an engineer's laptop would talk to an ECU:
its own scripts ``xcp-info`` and ``xcp-id-scanner`` with the shipped configuration
(``dbc/pyxcp_conf.py``, the interface and channel on the command line), and a session
(``tests/rig/hil/pyxcp_session.py``) that unlocks, reads the gains, downloads new ones
through the commit point and runs a DAQ list at 1 kHz in real time.

Each test has its own multicast group and port (``udp_port``). No assertion is on a
wall-clock figure; the session's round-trip times are printed, not judged.
"""

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from firmware_model import xcp, xcp_map

pytest.importorskip("msgpack", reason="python-can's udp_multicast needs msgpack")
pytest.importorskip("pyxcp", reason="the xcp extra: pip install -e '.[xcp]'")

REPO = Path(__file__).resolve().parents[3]
CONF = REPO / "dbc" / "pyxcp_conf.py"
RUN_TIMEOUT_S = 120  # against hangs only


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
