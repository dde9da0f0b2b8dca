"""Software in the loop over SocketCAN: the C firmware (sil_node) against the Python plant.

``firmware_model/c/sil_node`` runs the C twin behind a raw CAN socket on
vcan0; ``python -m rig.run --role plant --mode lockstep`` drives the plant
against it for 3 s. The plant's trace must be byte-identical to the offline
``python -m rig.simulate --controller q15`` trace: the C firmware, the
generated codec and the E2E CRC on a real kernel bus change nothing.

Runs only where vcan0 exists (the socketcan marker), e.g. in the guest::

    tools/vcan-vm -- python3 -m pytest -q -m socketcan tests/firmware_model/test_c_sil.py
"""

import json
import select
import subprocess
import time
from pathlib import Path

import pytest

from tests.conftest import NO_CHECKS

pytestmark = pytest.mark.socketcan

REPO = Path(__file__).resolve().parents[2]
C_DIR = REPO / "firmware_model" / "c"
IFACE = "vcan0"
DURATION_S = "3"  # as tests/rig/hil/test_socketcan.py: 3 s prove the bytes 15 s did
TICKS = 3_000
START_TIMEOUT_S = "600"


@pytest.fixture(scope="module")
def sil_node(request):
    if not Path(f"/sys/class/net/{IFACE}").exists():
        pytest.skip(f"no {IFACE} here: run in the guest, tools/vcan-vm -- pytest -m socketcan")
    return request.getfixturevalue("sil_node_exe")  # the build test_c_vectors.py checks


def _start(sil: Path) -> subprocess.Popen:
    # The plant is a Python process that loads numpy, python-can and the DBC before it sends
    # START: under emulation (tools/vcan-vm, QEMU/TCG) that can exceed sil_node's default 30 s.
    proc = subprocess.Popen(
        [str(sil), IFACE, "--start-timeout", START_TIMEOUT_S],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], 60)
    line = proc.stdout.readline() if ready else ""
    if line.strip() != "ready":
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"sil_node did not come up: {line!r} {out!r} {err!r}")
    return proc


def test_sil_lockstep_trace_is_byte_identical_to_simulate(
    sil_node, run_module, check_lockstep_run, tmp_path
):
    trace = tmp_path / "sil.csv"
    metrics = tmp_path / "sil.json"
    proc = _start(sil_node)
    t0 = time.monotonic()
    try:
        # NO_CHECKS: a firmware elsewhere reports no watchdog trips, so no_fault is unmeasured
        plant = run_module("rig.run", "--iface", IFACE, "--role", "plant", "--mode", "lockstep",
                           *NO_CHECKS, "--duration", DURATION_S, "--trace", str(trace),
                           "--metrics", str(metrics), "--quiet", timeout=1800)  # fmt: skip
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    wall = time.monotonic() - t0
    assert plant.returncode == 0, plant.stdout + plant.stderr
    assert proc.returncode == 0, out + err
    assert "ended stop" in out, out  # the plant's RigControl STOP ended it
    assert f"ticks {TICKS}," in out, out
    assert check_lockstep_run(metrics, trace, DURATION_S)["ticks"] == TICKS
    print(f"SIL lock-step {TICKS} ticks in {wall:.1f} s wall; sil_node: {out.strip()}")


def test_sil_calibration_lands_on_its_tick_as_in_simulate(
    sil_node, run_module, simulate_trace, tmp_path
):
    """The rig's XCP master against the C slave sil_node carries (fw_node.c): a gain set
    committed before tick 1500's marker runs from tick 1500 on, as rig.simulate's, and
    the DAQ list delivers every tick."""
    cal = ["--calibrate", "controller.zeta=0.2@1.5s", "--calibrate", "controller.k_sw=0.02@1.5s"]
    trace, metrics = tmp_path / "sil.csv", tmp_path / "sil.json"
    proc = _start(sil_node)
    try:
        plant = run_module("rig.run", "--iface", IFACE, "--role", "plant", "--mode", "lockstep",
                           *NO_CHECKS, "--duration", DURATION_S, *cal, "--measure", "u1", "s1",
                           "--trace", str(trace), "--metrics", str(metrics), "--quiet",
                           timeout=1800)  # fmt: skip
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert plant.returncode == 0, plant.stdout + plant.stderr
    assert proc.returncode == 0, out + err
    assert trace.read_bytes() == simulate_trace("--duration", DURATION_S, *cal)
    x = json.loads(metrics.read_text())["xcp"]
    assert (x["commits"], x["daq_samples"], x["daq_broken"]) == (1, TICKS, 0)


def test_sil_node_exits_after_idle(sil_node):
    """No plant at all: the start wait ends it (exit 1, 'no plant'); --idle is honoured."""
    t0 = time.monotonic()
    r = subprocess.run(
        [str(sil_node), IFACE, "--start-timeout", "1", "--idle", "1"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert r.returncode == 1 and "ended no plant" in r.stdout, r.stdout + r.stderr
    assert time.monotonic() - t0 < 30
