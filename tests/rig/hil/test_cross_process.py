"""Plant and firmware as separate processes over python-can's udp_multicast (it works on
this kernel, which has no SocketCAN): both start orders, a late firmware, a parent that
dies, in the normal pytest run. The vcan0 versions are in test_socketcan.py (guest suite).

Each test uses its own multicast group, never python-can's default one. No test asserts a
wall-clock figure: the delays only make the start order real.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import NO_CHECKS

pytest.importorskip("msgpack", reason="python-can's udp_multicast needs msgpack")

REPO = Path(__file__).resolve().parents[3]
LATE_S = 3.0  # the second process starts this much later (the reproduction)


def _rig(*args: str, cwd: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "rig.run", *args],
        cwd=cwd,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _simulated(tmp_path: Path, duration: str) -> bytes:
    out = tmp_path / "sim.csv"
    subprocess.run(
        [sys.executable, "-m", "rig.simulate", "--controller", "q15", "--duration", duration,
         "--trace", str(out), "--quiet"],
        cwd=REPO, check=True, timeout=120,
    )  # fmt: skip
    return out.read_bytes()


def _finish(p: subprocess.Popen[str], timeout: float = 120) -> tuple[int, str]:
    _out, err = p.communicate(timeout=timeout)
    return p.returncode, err


def _in_order(first: str, group: str, port: str, plant_extra: list[str], cwd: Path) -> dict:
    """A lock-step plant (``plant_extra`` its further options, ``--metrics p.json`` among
    them) and a firmware on udp_multicast: the ``first`` role starts, the other LATE_S
    later; both must exit 0. The plant's metrics."""
    bus = ["-i", "udp_multicast", "-c", group, "--bus-kwargs", f"port={port}",
           "--mode", "lockstep"]  # fmt: skip
    plant_args = [*bus, "--role", "plant", "--quiet", *plant_extra]
    fw_args = [*bus, "--role", "firmware", "--quiet"]
    a = _rig(*(plant_args if first == "plant" else fw_args), cwd=cwd)
    time.sleep(LATE_S)
    b = _rig(*(fw_args if first == "plant" else plant_args), cwd=cwd)
    plant, fw = (a, b) if first == "plant" else (b, a)
    rc, err = _finish(plant)
    assert rc == 0, err
    rc_fw, err_fw = _finish(fw)
    assert rc_fw == 0, err_fw
    metrics: dict = json.loads((cwd / "p.json").read_text())
    return metrics


@pytest.mark.parametrize("first", ["plant", "firmware"])
def test_lockstep_any_start_order_gives_the_offline_trace(
    tmp_path: Path, first: str, udp_port: str
) -> None:
    group = "239.74.163.31" if first == "plant" else "239.74.163.32"
    plant_extra = [*NO_CHECKS, "--duration", "0.5", "--trace", "p.csv", "--metrics", "p.json"]
    m = _in_order(first, group, udp_port, plant_extra, tmp_path)
    assert m["unanswered_ticks"] == 0 and m["lost_frames"] == 0
    # Before the handshake, a plant started first lost its START and first ticks.
    assert (tmp_path / "p.csv").read_bytes() == _simulated(tmp_path, "0.5")


def test_realtime_late_firmware_never_trips_its_watchdog_at_start(
    tmp_path: Path, udp_port: str
) -> None:
    bus = ["-i", "udp_multicast", "-c", "239.74.163.33", "--bus-kwargs", f"port={udp_port}",
           "--mode", "realtime", "--spin-us", "0"]  # fmt: skip
    plant = _rig(*bus, "--role", "plant",
                 *NO_CHECKS, "--duration", "1", "--watchdog", "2", "--quiet",
                 "--metrics", "p.json", cwd=tmp_path)  # fmt: skip
    time.sleep(LATE_S)
    fw = _rig(*bus, "--role", "firmware", "--watchdog", "2", "--quiet", "--metrics", "f.json",
              cwd=tmp_path)  # fmt: skip
    rc, err = _finish(plant)
    assert rc == 0, err
    rc_fw, err_fw = _finish(fw)
    assert rc_fw == 0, err_fw
    f = json.loads((tmp_path / "f.json").read_text())["firmware"]
    m = json.loads((tmp_path / "p.json").read_text())
    # Before the handshake the plant ran its whole second before the firmware existed:
    # every tick driver-off, and the firmware then found no plant. Now the run starts at the
    # firmware's first answer, so the plant's ticks have torques (a stall on a loaded
    # machine can still cost a few) and the firmware took every one of them.
    assert m["driver_off_ticks"] < m["ticks"] // 2, m["driver_off_ticks"]
    assert f["rx_ok"] >= m["ticks"], f


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True,
                         text=True, check=False)  # fmt: skip
    return [int(x) for x in out.stdout.split()]


def test_a_firmware_child_ends_when_its_parent_dies(tmp_path: Path, udp_port: str) -> None:
    parent = _rig("-i", "udp_multicast", "-c", "239.74.163.34", "--bus-kwargs",
                  f"port={udp_port}", "--duration", "60",
                  "--spin-us", "0", "--quiet", cwd=tmp_path)  # fmt: skip
    try:
        children: list[int] = []
        for _ in range(600):  # until the child is up
            children = _children(parent.pid)
            if children:
                break
            time.sleep(0.05)
        assert children, "the firmware child never started"
        parent.send_signal(signal.SIGKILL)
        parent.wait(30)
        child = children[0]
        # PR_SET_PDEATHSIG: the kernel sends the child SIGTERM; it stops like an interrupt.
        for _ in range(600):
            if not Path(f"/proc/{child}").exists() or _is_zombie(child):
                break
            time.sleep(0.05)
        assert not Path(f"/proc/{child}").exists() or _is_zombie(child), "orphan child"
    finally:
        parent.kill()


def _is_zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z"
    except OSError:
        return True


def test_faults_against_a_firmware_in_another_process(tmp_path: Path, udp_port: str) -> None:
    # Before, --fault needed both nodes in one process' wrappers; now the plant damages what
    # it sends and what it receives, so the firmware can be a child, a process or a board.
    p = _rig("-i", "udp_multicast", "-c", "239.74.163.35", "--bus-kwargs", f"port={udp_port}",
             *NO_CHECKS, "--duration", "1", "--spin-us", "0",
             "--no-latch", "--fault", "corrupt=0.05,seed=3", "--quiet", "--metrics", "m.json",
             cwd=tmp_path)  # fmt: skip
    rc, err = _finish(p)
    assert rc == 0, err
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["faults"]["corrupt"]["injected"] > 0
    assert m["firmware"]["rejected"]["bad_crc"] > 0  # sensor frames damaged on the way out
    assert m["plant_rx"]["bad_crc"] > 0  # torque frames damaged on the way in
    assert "faults" not in m["firmware_process"]  # the child ran clean


LOCKSTEP_FAULTS = "drop=0.05,corrupt=0.02,delay=2ms,outage=0.3s+0.05s,seed=7"


def _one_process_fault_trace(tmp_path: Path) -> bytes:
    out = tmp_path / "one.csv"
    subprocess.run(
        [sys.executable, "-m", "rig.run", "--mode", "lockstep", *NO_CHECKS, "--duration", "1",
         "--fault", LOCKSTEP_FAULTS, "--trace", str(out), "--quiet"],
        cwd=REPO, check=True, timeout=120,
    )  # fmt: skip
    return out.read_bytes()


@pytest.mark.parametrize("first", ["plant", "firmware"])
def test_lockstep_faults_against_another_process_give_the_one_process_trace(
    tmp_path: Path, first: str, udp_port: str
) -> None:
    # Before, --fault in lock-step was refused across processes: a lock-step firmware ticked
    # when both links were fresh, so a dropped sensor frame left it silent. Now the plant
    # ends each tick with a marker the faults never touch, and the firmware ticks on it.
    group = "239.74.163.36" if first == "plant" else "239.74.163.37"
    plant_extra = [*NO_CHECKS, "--duration", "1", "--fault", LOCKSTEP_FAULTS,
                   "--trace", "p.csv", "--metrics", "p.json"]  # fmt: skip
    m = _in_order(first, group, udp_port, plant_extra, tmp_path)
    assert m["unanswered_ticks"] == 0
    assert m["faults"]["drop"]["injected"] > 0 and m["faults"]["outage"]["injected"] > 0
    assert (tmp_path / "p.csv").read_bytes() == _one_process_fault_trace(tmp_path)


def test_a_two_process_lockstep_log_replays_exactly(tmp_path: Path, udp_port: str) -> None:
    # The log holds the lock-step protocol (START, its answers, a marker per tick): the
    # replay ticks on the markers and leaves the START answers out of the comparison.
    p = _rig("-i", "udp_multicast", "-c", "239.74.163.38", "--bus-kwargs", f"port={udp_port}",
             "--mode", "lockstep", *NO_CHECKS,
             "--duration", "0.5", "--log", "run.log", "--quiet", cwd=tmp_path)  # fmt: skip
    rc, err = _finish(p)
    assert rc == 0, err
    r = subprocess.run(
        [sys.executable, "-m", "rig.replay", "run.log"], cwd=tmp_path, capture_output=True,
        text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(REPO)},
    )  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.parametrize(("fault", "rc_wanted"), [(None, 0), ("outage=0.2s+0.1s", 1)])
def test_a_plant_alone_judges_no_fault_by_the_firmwares_reports(
    tmp_path: Path, udp_port: str, fault: str | None, rc_wanted: int
) -> None:
    # The firmware runs in another process, so its watchdog count is not in the plant's
    # document: no_fault is measured by the FwStatus reports of FAULT the plant saw.
    (tmp_path / "s.toml").write_text("[expect]\nno_fault = true\n")
    bus = ["-i", "udp_multicast", "-c", "239.74.163.40", "--bus-kwargs", f"port={udp_port}",
           "--mode", "lockstep"]  # fmt: skip
    faults = ["--fault", fault] if fault else []
    plant = _rig(*bus, "--role", "plant", "--scenario", "s.toml", "--duration", "0.6",
                 *faults, "--quiet", "--metrics", "p.json", cwd=tmp_path)  # fmt: skip
    fw = _rig(*bus, "--role", "firmware", "--quiet", cwd=tmp_path)
    rc, err = _finish(plant)
    _finish(fw)
    assert rc == rc_wanted, err
    m = json.loads((tmp_path / "p.json").read_text())
    (check,) = m["verdict"]["checks"]
    assert check["metric"] == "firmware_fault_reports"
    assert "measured as firmware_fault_reports" in check["check"]
    assert check["measured"] == (1 if fault else 0)
    assert check["passed"] is (fault is None)
