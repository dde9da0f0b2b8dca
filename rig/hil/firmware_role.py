"""The firmware role of ``rig.run`` (``--role firmware``, and the firmware child): the
firmware model alone on the bus, against a plant elsewhere.

`run_firmware_role` waits for the plant's START (the XCP slave answering meanwhile), runs
the firmware's loop of `rig.hil.loops` in lock-step or real time until the plant stops it,
an idle bus ends it or a signal comes, and returns its metrics. It opens its bus, log and
live view as the plant role does (`rig.hil.roles`' `RunBuses`, `open_outputs`,
`open_view`) and always closes them.
"""

__all__ = ["IDLE_TIMEOUT_S", "run_firmware_role"]

import os
import threading
import time
from typing import Any

import can

from firmware_model.fw_node import FirmwareNode
from firmware_model.smc_q15 import smc_init_q15
from rig.hil.clocks import FW_PHASE_NS, Schedule, WallClock, no_gc_pauses
from rig.hil.config import RunConfig
from rig.hil.fault_report import fault_report
from rig.hil.histogram import Tally
from rig.hil.live import tee
from rig.hil.lockstep_protocol import is_start, is_xcp
from rig.hil.loops import lockstep_firmware, realtime_firmware
from rig.hil.measure import faults_record, firmware_role_metrics
from rig.hil.metrics import FirmwareRoleMetrics, as_json
from rig.hil.outputs import OutputError, Outputs
from rig.hil.port import Port
from rig.hil.roles import RunBuses, Stopper, fw_config, open_outputs, open_view

IDLE_TIMEOUT_S = 5.0  # a firmware-only run ends after this long without a frame


def _wait_start(
    port: Port, fw: FirmwareNode, stop: threading.Event, timeout: float, lockstep: bool
) -> bool:
    """Firmware role: wait for RigControl START (in lock-step answered with a FwStatus,
    by the lock-step protocol). Meanwhile the XCP slave answers its commands (an XCP
    master, pyxcp's ``xcp-info`` say, may connect before a plant starts the run); other
    frames are ignored."""
    end = time.monotonic() + timeout
    while not stop.is_set() and time.monotonic() < end:
        msg = port.recv(0.05)
        if msg is None:
            continue
        if is_start(msg):
            if lockstep:
                port.send(*fw.status_frame())
            return True
        if is_xcp(msg):
            _answer_xcp(port, fw, msg)
    return False


def _answer_xcp(port: Port, fw: FirmwareNode, msg: can.Message) -> None:
    data = bytes(msg.data)
    fw.on_frame(msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, False, data)
    for can_id, res in fw.reply():
        port.send(can_id, res)


def _firmware_loops(
    cfg: RunConfig, port: Port, fw: FirmwareNode, stopper: Stopper, cpu: Tally
) -> tuple[str, Schedule | None]:
    lockstep = cfg.run.mode == "lockstep"
    if not _wait_start(port, fw, stopper.event, IDLE_TIMEOUT_S * 6, lockstep):
        return ("interrupted" if stopper.event.is_set() else "no plant"), None
    if lockstep:
        return lockstep_firmware(fw, port, stopper.event, IDLE_TIMEOUT_S), None
    with no_gc_pauses():
        sched = Schedule(
            time.perf_counter_ns() + FW_PHASE_NS, catch_up=False, spin_ns=cfg.run.spin_us * 1000
        )
        idle = int(IDLE_TIMEOUT_S * 1000)
        return realtime_firmware(fw, port, None, stopper.event, sched, cpu, idle), sched


def _firmware_run(
    cfg: RunConfig, port: Port, fw: FirmwareNode, stopper: Stopper, ready_fd: int | None
) -> dict[str, Any]:
    if ready_fd is not None:
        os.write(ready_fd, b"ready\n")
        os.close(ready_fd)
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    cpu = Tally()
    ended, sched = _firmware_loops(cfg, port, fw, stopper, cpu)
    wall = time.perf_counter() - t0
    timing = (wall, time.process_time() - cpu0, cpu.mean())
    return firmware_role_metrics(cfg, port, fw, ended, sched, timing)


def run_firmware_role(
    cfg: RunConfig, stopper: Stopper, ready_fd: int | None
) -> tuple[dict[str, Any], OutputError | None]:
    """The firmware model alone on the bus, against a plant elsewhere.

    Returns its metrics (already written to --metrics) and the output that failed, if any.
    """
    fw = FirmwareNode(smc_init_q15(cfg.controller.params), fw_config(cfg))
    buses = RunBuses(cfg, WallClock())
    outs = Outputs(cfg.outputs.log, None, cfg.outputs.metrics)
    fields: dict[str, Any] = {"role": "firmware", "ended": "error"}
    view = open_view(cfg)
    try:
        port = buses.port(cfg.run.fault_stream, None)
        open_outputs(outs, {"role": "firmware"})
        port.logger = tee(outs.log, view.listener if view else None)
        fields = _firmware_run(cfg, port, fw, stopper, ready_fd)
    except OutputError:
        pass  # in outs.errors; the metrics say so
    finally:
        buses.shutdown()
        outs.close_log()
        if view is not None:
            view.stop()
    faults = None
    if buses.spec is not None:
        faults = faults_record(fault_report(buses.spec, buses.faulty, {}))
    record = FirmwareRoleMetrics(
        **fields,
        stop_latency_ms=stopper.stop_ms(),
        interrupted=bool(stopper.signum),
        faults=faults,
        live=view.stats() if view is not None else None,
    )
    m = as_json(record)
    return m, outs.finish(m)
