"""``python -m rig.run``: the firmware model and the simulated plant over CAN at 1 kHz.

Runs on any python-can bus: the in-process ``virtual`` bus by default,
``--iface vcan0`` for SocketCAN, ``-i pcan -c PCAN_USBBUS1`` and the like
for real adapters. ``--role plant`` makes this a HIL plant for an external
controller (such as the ported firmware on a board); ``--role firmware`` puts
the model against an external plant.
"""

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import can
import numpy as np

from firmware_model import codec
from firmware_model.formats import U_LSB_NM
from firmware_model.fw_node import FirmwareNode
from firmware_model.smc_q15 import smc_init_q15
from firmware_model.supervisor import FW_FAULT, FW_RUN, FwConfig
from rig.analysis.trace import Trace, metrics, write_trace_csv
from rig.cli import (
    CliError,
    Parser,
    add_param_args,
    check_output,
    positive_float,
    run_main,
    smc_params_from_args,
    write_json,
)
from rig.hil.faults import (
    FaultSpecError,
    FaultyBus,
    detected_from_counters,
    fault_report,
    parse_fault_spec,
)
from rig.hil.loop import (
    FW_PHASE_NS,
    PERIOD_NS,
    VIRTUAL_CHANNEL,
    BusOpenError,
    Port,
    Recorder,
    Schedule,
    lockstep_both,
    lockstep_firmware,
    lockstep_plant,
    no_gc_pauses,
    open_bus,
    realtime_both,
    realtime_firmware,
    realtime_plant,
)
from rig.hil.plant_node import PlantNode, PlantRxReason
from rig.hil.status import StatusLine
from rig.plant.physics import DT
from rig.plant.simulator import PlantSim
from rig.wire.busload import bus_load
from rig.wire.dbc import DBC_PATH, DbcError, check_dbc, load_dbc

PROG = "python -m rig.run"
LOG_SUFFIXES = (".asc", ".blf", ".log", ".csv", ".trc", ".mf4", ".txt")
ANSWER_TIMEOUT_S = 1.0  # lock-step: how long the plant waits for the torque of a tick
IDLE_TIMEOUT_S = 5.0  # a firmware-only run ends after this long without a frame
SPIN_US_DEFAULT = 1000  # real time: poll the clock, never sleep (a HIL rig's dedicated core)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog=PROG, description=__doc__.splitlines()[0])
    bus = p.add_argument_group("bus")
    bus.add_argument("--iface", metavar="CHANNEL", help="SocketCAN device (vcan0, can0)")
    bus.add_argument("-i", "--interface", help="python-can interface (default: virtual)")
    bus.add_argument("-c", "--channel", help="interface channel (virtual: tlfm)")
    bus.add_argument("-b", "--bitrate", type=int, default=1_000_000, help="bit/s (1000000)")
    bus.add_argument("--dbc", type=Path, default=DBC_PATH, help="check this DBC at start-up")
    run = p.add_argument_group("run")
    run.add_argument("--duration", type=positive_float, default=15.0, help="seconds (15)")
    run.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime")
    run.add_argument("--role", choices=("both", "plant", "firmware"), default="both")
    run.add_argument("--watchdog", type=int, default=3, metavar="N", help="ticks (3)")
    run.add_argument(
        "--spin-us",
        type=int,
        default=SPIN_US_DEFAULT,
        metavar="US",
        help=f"real time only: poll the clock for the last US before each deadline "
        f"({SPIN_US_DEFAULT}: the whole period; 0: sleep)",
    )
    run.add_argument(
        "--fault",
        metavar="SPEC",
        help="inject bus faults, e.g. drop=0.05,corrupt=0.01,delay=2ms,outage=5.0s+0.2s,seed=7",
    )
    run.add_argument(
        "--no-latch", action="store_true", help="a fault clears after good frames (default: latch)"
    )
    out = p.add_argument_group("output")
    out.add_argument("--log", type=Path, help="CAN log, by extension: .asc .blf .log .csv")
    out.add_argument("--trace", type=Path, help="per-tick CSV, the columns of rig.simulate")
    out.add_argument("--metrics", type=Path, help="metrics JSON")
    out.add_argument("--plot", type=Path, help="PNG like the paper's figures 1 and 2")
    out.add_argument("--force", action="store_true", help="overwrite existing output files")
    out.add_argument("--quiet", action="store_true", help="no status line and no summary")
    p.add_argument("--ready-fd", type=int, help=argparse.SUPPRESS)  # child: report readiness
    p.add_argument("--fault-stream", type=int, default=0, help=argparse.SUPPRESS)
    add_param_args(p)
    return p


class Stopper:
    """SIGINT/SIGTERM set an event the loops poll every tick; the run then ends cleanly."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signum = 0
        self.at = 0.0  # perf_counter() when the signal came

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handler)

    def _handler(self, signum: int, _frame: object) -> None:
        self.signum = signum
        self.at = time.perf_counter()
        self.event.set()

    def stop_ms(self) -> float | None:
        """Milliseconds from the signal to now (the loops have returned), if one came."""
        return (time.perf_counter() - self.at) * 1000.0 if self.signum else None

    @property
    def exit_code(self) -> int:
        return 128 + self.signum if self.signum else 0


def _resolve_bus(args: argparse.Namespace) -> tuple[str, str | None]:
    if args.iface:
        if args.interface and args.interface != "socketcan":
            raise CliError(f"--iface implies socketcan; drop -i {args.interface} or --iface")
        if args.channel and args.channel != args.iface:
            raise CliError("--iface is the channel; drop -c/--channel")
        return "socketcan", args.iface
    return args.interface or "virtual", args.channel


def _check_args(args: argparse.Namespace) -> None:
    for opt in ("log", "trace", "metrics", "plot"):
        check_output(getattr(args, opt), args.force, f"--{opt}")
    if args.log is not None and args.log.suffix.lower() not in LOG_SUFFIXES:
        raise CliError(
            f"--log {args.log}: unknown log format {args.log.suffix!r}; "
            f"use one of {' '.join(LOG_SUFFIXES)}"
        )
    if args.plot is not None and args.plot.suffix.lower() != ".png":
        raise CliError(f"--plot {args.plot}: must end in .png")
    if args.bitrate <= 0:
        raise CliError(f"--bitrate {args.bitrate}: must be > 0")
    if not 1 <= args.watchdog <= 255:
        raise CliError(f"--watchdog {args.watchdog}: must be in 1..255")
    if not 0 <= args.spin_us <= PERIOD_NS // 1000:
        raise CliError(f"--spin-us {args.spin_us}: must be in 0..{PERIOD_NS // 1000}")
    if args.role == "firmware" and (args.trace or args.plot):
        raise CliError("--trace and --plot record the plant; a firmware-only run has none")


def _open_logger(path: Path | None) -> can.Listener | None:
    if path is None:
        return None
    try:
        return can.Logger(str(path))
    except (OSError, ValueError) as e:
        raise CliError(f"--log {path}: {e}") from None


def _percentiles(seconds: list[float]) -> tuple[float, float]:
    if not seconds:
        return 0.0, 0.0
    a = np.asarray(seconds, dtype=float) * 1e6
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def _firmware_metrics(fw: FirmwareNode) -> dict[str, Any]:
    f = fw.fw
    return {
        "state": codec.FwState(f.state).name,
        "fault_code": codec.FaultCode(f.fault_code).name,
        "rx_ok": f.rx_ok,
        "rejected": fw.rejects(),
        "lost_frames": f.lost_frames,
        "watchdog_trips": f.trips,
        "ticks": f.ticks,
        "output_saturations": f.smc.sat_count,
    }


def _child_cmd(
    args: argparse.Namespace, interface: str, channel: str | None, mfile: str, ready_fd: int
) -> list[str]:
    cmd = [
        sys.executable,
        "-m",
        "rig.run",
        "--role",
        "firmware",
        "--mode",
        args.mode,
        "--interface",
        interface,
        "--quiet",
        "--force",
        "--metrics",
        mfile,
        "--watchdog",
        str(args.watchdog),
        "--spin-us",
        str(args.spin_us),
        "--zeta",
        repr(args.zeta),
        "--k-sw",
        repr(args.k_sw),
        "--u-max",
        repr(args.u_max),
        "--ready-fd",
        str(ready_fd),
        "--dbc",
        str(args.dbc),
    ]
    if channel:
        cmd += ["--channel", channel]
    if args.phi is not None:
        cmd += ["--phi", repr(args.phi)]
    if args.no_latch:
        cmd.append("--no-latch")
    if args.fault is not None:
        cmd += ["--fault", args.fault, "--fault-stream", "1"]
    return cmd


def _send_control(port: Port, command: codec.RigCommand, mode: str) -> None:
    m = codec.RigMode.LOCKSTEP if mode == "lockstep" else codec.RigMode.REALTIME
    port.send(codec.CONTROL_ID, codec.encode_control(command, m, 0))


def _wait_start(port: Port, fw: FirmwareNode, stop: threading.Event, timeout: float) -> bool:
    """Firmware role: wait for RigControl START (or a first sensor frame, fed to fw)."""
    end = time.monotonic() + timeout
    while not stop.is_set() and time.monotonic() < end:
        msg = port.recv(0.05)
        if msg is None:
            continue
        if msg.arbitration_id == codec.CONTROL_ID and len(msg.data) == 8:
            if msg.data[0] == codec.RigCommand.START:
                return True
            continue
        if msg.arbitration_id in (codec.SENSOR1_ID, codec.SENSOR2_ID):
            fw.on_frame(
                msg.arbitration_id,
                msg.is_extended_id,
                msg.is_remote_frame,
                msg.is_error_frame,
                bytes(msg.data),
            )
            return True
    return False


def _run_firmware_role(
    args: argparse.Namespace, port: Port, fw: FirmwareNode, stopper: Stopper
) -> dict[str, Any]:
    if args.ready_fd is not None:
        os.write(args.ready_fd, b"ready\n")
        os.close(args.ready_fd)
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    cpu: list[int] = []
    sched = None
    if not _wait_start(port, fw, stopper.event, IDLE_TIMEOUT_S * 6):
        ended = "interrupted" if stopper.event.is_set() else "no plant"
    elif args.mode == "lockstep":
        if fw.both_fresh():
            for can_id, data in fw.tick():
                port.send(can_id, data)
        ended = lockstep_firmware(fw, port, stopper.event, IDLE_TIMEOUT_S)
    else:
        with no_gc_pauses():
            sched = Schedule(
                time.perf_counter_ns() + FW_PHASE_NS, catch_up=False, spin_ns=args.spin_us * 1000
            )
            idle = int(IDLE_TIMEOUT_S * 1000)
            ended = realtime_firmware(fw, port, None, stopper.event, sched, cpu, idle)
    wall = time.perf_counter() - t0
    m: dict[str, Any] = {
        "role": "firmware",
        "ended": ended,
        "wall_s": wall,
        "frames_tx": port.frames_tx,
        "frames_rx": port.frames_rx,
        "firmware": _firmware_metrics(fw),
    }
    if sched is not None:
        m["firmware_schedule"] = sched.stats()
        m["cpu_us_per_tick_firmware"] = float(np.mean(cpu)) / 1000 if cpu else 0.0
        m.update(_schedule_cost(args, time.process_time() - cpu0, wall))
    return m


def _schedule_cost(args: argparse.Namespace, cpu_s: float, wall: float) -> dict[str, float]:
    """What a real-time schedule cost this process: with --spin-us at a full period it
    holds a core for the whole run, whatever the CPU per tick says."""
    return {
        "spin_us": args.spin_us,
        "process_cpu_percent": 100.0 * cpu_s / wall if wall > 0 else 0.0,
    }


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    _check_args(args)
    try:
        db = load_dbc(args.dbc)
        check_dbc(db)
    except DbcError as e:
        raise CliError(f"--dbc: {e}") from None
    smc_params = smc_params_from_args(args)
    cfg = FwConfig(watchdog_ticks=args.watchdog, latch=not args.no_latch)
    interface, channel = _resolve_bus(args)
    faults = None
    if args.fault is not None:
        try:
            faults = parse_fault_spec(args.fault)
        except FaultSpecError as e:
            raise CliError(f"--fault: {e}") from None
        if args.mode == "lockstep" and interface != "virtual":
            raise CliError(
                "--fault in lock-step needs both nodes in one process (the virtual bus); "
                "across processes use --mode realtime"
            )
    stopper = Stopper()
    stopper.install()
    n_ticks = round(args.duration / DT)
    cross_process = interface != "virtual"

    plant = PlantNode(PlantSim(), cfg.watchdog_ticks)
    faulty: list[FaultyBus] = []
    t_origin = time.monotonic()

    def clock() -> float:
        # Lock-step: simulated time, so held frames land whole ticks later, reproducibly.
        if args.mode == "lockstep":
            return plant.tick * DT
        return time.monotonic() - t_origin

    def bus(stream: int = 0) -> can.BusABC:
        try:
            b = open_bus(interface, channel, args.bitrate)
        except BusOpenError as e:
            raise CliError(str(e)) from None
        if faults is None:
            return b
        fb = FaultyBus(b, faults, clock, stream)
        faulty.append(fb)
        return fb

    if args.role == "firmware":
        fw = FirmwareNode(smc_init_q15(smc_params), cfg)
        logger = _open_logger(args.log)
        b = bus(args.fault_stream)
        port = Port(b, logger, channel or VIRTUAL_CHANNEL)
        try:
            m = _run_firmware_role(args, port, fw, stopper)
            m["stop_latency_ms"] = stopper.stop_ms()
        finally:
            b.shutdown()
            if logger is not None:
                logger.stop()
        m["interrupted"] = bool(stopper.signum)
        if faults is not None:
            m["faults"] = fault_report(faults, faulty, {})
        if args.metrics:
            write_json(args.metrics, m)
        if not args.quiet:
            _print_summary(m)
        return stopper.exit_code or (0 if m["ended"] != "no plant" else 1)

    rec = Recorder()
    fw_node: FirmwareNode | None = None
    child: subprocess.Popen[bytes] | None = None
    child_metrics = None
    pbus = bus()
    logger = _open_logger(args.log)
    pport = Port(pbus, logger, channel or VIRTUAL_CHANNEL)
    fbus = None
    fport = None
    cpu_plant: list[int] = []
    cpu_fw: list[int] = []
    psched = fsched = None
    status = StatusLine(enabled=not args.quiet, plant=plant, port=pport, bitrate=args.bitrate)
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    error: str | None = None
    missing = 0
    try:
        if args.role == "both" and not cross_process:
            fw_node = FirmwareNode(smc_init_q15(smc_params), cfg)
            fbus = bus(1)
            fport = Port(fbus, None, channel or VIRTUAL_CHANNEL)
        elif args.role == "both":
            mfile = tempfile.mkstemp(prefix="tlfm-fw-", suffix=".json")[1]
            child_metrics = Path(mfile)
            r, w = os.pipe()
            child = subprocess.Popen(_child_cmd(args, interface, channel, mfile, w), pass_fds=(w,))
            os.close(w)
            with os.fdopen(r, "rb") as ready:
                if ready.readline() != b"ready\n":
                    child.wait(10)
                    raise CliError("the firmware process did not start (see its error above)")
        status.start()
        if args.role != "plant" and fw_node is None:
            time.sleep(0.05)  # the child's socket is bound; give it a moment to poll
        if args.role == "plant" or child is not None:
            _send_control(pport, codec.RigCommand.START, args.mode)
        if args.mode == "lockstep":
            if fw_node is not None and fport is not None:
                lockstep_both(plant, fw_node, pport, fport, n_ticks, stopper.event, rec)
            else:
                _, missing = lockstep_plant(
                    plant, pport, n_ticks, stopper.event, rec, ANSWER_TIMEOUT_S
                )
        else:
            with no_gc_pauses():
                spin = args.spin_us * 1000
                start = time.perf_counter_ns() + 2 * PERIOD_NS
                psched = Schedule(start + PERIOD_NS, catch_up=True, spin_ns=spin)
                if fw_node is not None and fport is not None:
                    # One thread serves both nodes: a stall freezes both, so both catch up,
                    # in deadline order, and each late plant tick still gets its torque.
                    fsched = Schedule(start + FW_PHASE_NS, catch_up=True, spin_ns=spin)
                    realtime_both(
                        plant,
                        fw_node,
                        pport,
                        fport,
                        n_ticks,
                        stopper.event,
                        rec,
                        psched,
                        fsched,
                        cpu_plant,
                        cpu_fw,
                    )
                else:
                    realtime_plant(plant, pport, n_ticks, stopper.event, rec, psched, cpu_plant)
    except can.CanError as e:
        error = f"bus error during the run: {e}"
    finally:
        stop_ms = stopper.stop_ms()
        status.stop()
        with contextlib.suppress(can.CanError):
            if args.role == "plant" or child is not None:
                _send_control(pport, codec.RigCommand.STOP, args.mode)
        if child is not None:
            try:
                child.wait(10)
            except subprocess.TimeoutExpired:
                child.kill()
        pbus.shutdown()
        if fbus is not None:
            fbus.shutdown()
        if logger is not None:
            logger.stop()
    wall = time.perf_counter() - t0
    cpu_s = time.process_time() - cpu0
    trace = _trace(rec)
    m = _plant_metrics(
        args,
        plant,
        rec,
        trace,
        bus_load(db, args.bitrate)["total_percent"],
        pport,
        fport,
        fw_node,
        psched,
        fsched,
        cpu_plant,
        cpu_fw,
        wall,
        missing,
        interface,
        channel,
    )
    if args.mode == "realtime":
        m.update(_schedule_cost(args, cpu_s, wall))
    if child_metrics is not None:
        with contextlib.suppress(OSError, ValueError):
            cm = json.loads(child_metrics.read_text())
            m["firmware"] = cm.get("firmware")
            m["firmware_process"] = cm
            _merge_child(m, cm)
        child_metrics.unlink(missing_ok=True)
    if faults is not None:
        plant_counters = {"rx": m["plant_rx"], "lost_frames": plant.lost_frames}
        detected = detected_from_counters(faults, m.get("firmware"), plant_counters)
        m["faults"] = fault_report(faults, faulty, detected)
        if fw_node is not None and args.mode == "lockstep":
            m["faults"]["outage_windows"] = _outage_windows(faults.outages, fw_node, cfg)
        child_faults = (m.get("firmware_process") or {}).get("faults")
        if child_faults:
            for kind, v in child_faults.items():
                if isinstance(v, dict) and kind in m["faults"]:
                    m["faults"][kind]["injected"] += v["injected"]
                    m["faults"][kind]["injected_e2e"] += v["injected_e2e"]
    m["interrupted"] = bool(stopper.signum)
    m["stop_latency_ms"] = stop_ms
    if error:
        m["error"] = error
    if args.trace and trace.ticks:
        write_trace_csv(trace, args.trace)
    if args.metrics:
        write_json(args.metrics, m)
    if args.plot and trace.ticks:
        from rig.analysis.plot import plot_run

        plot_run({"q15 over CAN": trace}, args.plot, title=f"rig.run {args.mode} on {interface}")
    if not args.quiet:
        _print_summary(m)
    if error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 1
    return stopper.exit_code


def _outage_windows(
    outages: tuple[tuple[float, float], ...], fw: FirmwareNode, cfg: FwConfig
) -> list[dict[str, Any]]:
    """Per outage (lock-step, one process): when the watchdog tripped and when RUN came back.

    Firmware tick k answers plant tick k - 1, and the outage swallows the frames of
    plant ticks [start, end); reaction_ticks counts the ticks from the first one without
    frames to the trip, both included, so a prompt watchdog shows exactly N.
    """
    out = []
    for start_s, length_s in outages:
        first = round(start_s / DT)
        end = round((start_s + length_s) / DT)
        trip = next((t - 1 for t, st in fw.transitions if st == FW_FAULT and t - 1 >= first), None)
        back = None
        if trip is not None:
            back = next((t - 1 for t, st in fw.transitions if st == FW_RUN and t - 1 > trip), None)
        out.append(
            {
                "start_tick": first,
                "ticks": end - first,
                "tripped": trip is not None and trip < end + cfg.watchdog_ticks,
                "reaction_ticks": None if trip is None else trip - first + 1,
                "recovered_after_end_ticks": None if back is None else back - end + 1,
            }
        )
    return out


def _trace(rec: Recorder) -> Trace:
    n = len(rec.x)
    raw = np.array(rec.raw, dtype=np.int64).reshape(n, 8)
    return Trace(
        controller="q15",
        dt=DT,
        x=np.array(rec.x, dtype=float).reshape(n, 8),
        u=raw[:, 6:8] * U_LSB_NM,
        raw=raw,
    )


def _merge_child(m: dict[str, Any], cm: dict[str, Any]) -> None:
    m["frames_tx"] += cm.get("frames_tx", 0)
    m["frames_rx"] += cm.get("frames_rx", 0)
    fwm = cm.get("firmware") or {}
    rej = fwm.get("rejected", {})
    m["e2e_errors"] += rej.get("bad_crc", 0) + rej.get("stale_counter", 0)
    m["lost_frames"] += fwm.get("lost_frames", 0)
    sched = cm.get("firmware_schedule")
    if sched:
        m["deadline_misses"] += sched["deadline_misses"]
        m["lateness_us_max"] = max(m["lateness_us_max"], sched["lateness_us_max"])
        m["firmware_schedule"] = sched
        m["cpu_us_per_tick_firmware"] = cm.get("cpu_us_per_tick_firmware", 0.0)
        # This process's CPU leaves the child's out; a polling child holds a core of its own.
        m["firmware_process_cpu_percent"] = cm.get("process_cpu_percent", 0.0)


def _plant_metrics(
    args: argparse.Namespace,
    plant: PlantNode,
    rec: Recorder,
    trace: Trace,
    dbc_load_percent: float,
    pport: Port,
    fport: Port | None,
    fw: FirmwareNode | None,
    psched: Schedule | None,
    fsched: Schedule | None,
    cpu_plant: list[int],
    cpu_fw: list[int],
    wall: float,
    missing: int,
    interface: str,
    channel: str | None,
) -> dict[str, Any]:
    ticks = len(rec.x)
    sim_s = ticks * DT
    lat50, lat99 = _percentiles(rec.latency_s)
    m: dict[str, Any] = {
        "mode": args.mode,
        "role": args.role,
        "interface": interface,
        "channel": channel or "tlfm",
        "bitrate": args.bitrate,
        "duration_s": args.duration,
        "ticks": ticks,
        "wall_s": wall,
        "realtime_factor": sim_s / wall if wall > 0 else 0.0,
        "frames_tx": pport.frames_tx + (fport.frames_tx if fport else 0),
        "frames_rx": pport.frames_rx + (fport.frames_rx if fport else 0),
        "e2e_errors": plant.e2e_errors,
        "lost_frames": plant.lost_frames + missing,
        "unanswered_ticks": missing,
        "logged_frames": pport.frames_tx + pport.frames_rx if pport.logger is not None else 0,
        "driver_off_ticks": plant.driver_off_ticks,
        "sensor_saturated_frames": plant.sensor_sat_frames,
        "deadline_misses": 0,
        "overruns": 0,
        "lateness_us_p50": 0.0,
        "lateness_us_p99": 0.0,
        "lateness_us_max": 0.0,
        "latency_us_p50": lat50,
        "latency_us_p99": lat99,
        # The load this traffic puts on a bus at --bitrate when it runs at 1 kHz.
        "bus_load_percent": 100.0 * pport.bits / sim_s / args.bitrate if sim_s else 0.0,
        "bus_load_dbc_percent": dbc_load_percent,
        "plant_rx": {r.name.lower(): plant.rx[r] for r in PlantRxReason},
    }
    if fw is not None:
        m["firmware"] = _firmware_metrics(fw)
        rej = fw.rejects()
        m["e2e_errors"] += rej["bad_crc"] + rej["stale_counter"]
        m["lost_frames"] += fw.fw.lost_frames
    lat = []
    for s in (psched, fsched):
        if s is not None:
            st = s.stats()
            m["deadline_misses"] += st["deadline_misses"]
            m["overruns"] += st["overruns"]
            lat += s.lateness
    if lat:
        a = np.asarray(lat, dtype=float) / 1000.0
        m["lateness_us_p50"] = float(np.percentile(a, 50))
        m["lateness_us_p99"] = float(np.percentile(a, 99))
        m["lateness_us_max"] = float(a.max())
    if psched is not None:
        m["plant_schedule"] = psched.stats()
        m["cpu_us_per_tick_plant"] = float(np.mean(cpu_plant)) / 1000 if cpu_plant else 0.0
    if fsched is not None:
        m["firmware_schedule"] = fsched.stats()
        m["cpu_us_per_tick_firmware"] = float(np.mean(cpu_fw)) / 1000 if cpu_fw else 0.0
    if ticks:
        tm = metrics(trace)
        for k in (
            "theta1_final",
            "theta2_final",
            "phi_abs_max",
            "theta1_mean",
            "theta2_mean",
            "u1_mean",
            "u2_mean",
            "phi1_mean",
            "phi2_mean",
            "theta1_dot_final",
            "theta2_dot_final",
        ):
            m[k] = tm[k]
    return m


SUMMARY_KEYS = (
    ("mode", "mode"),
    ("role", "role"),
    ("interface", "interface"),
    ("ticks", "ticks"),
    ("wall_s", "wall time, s"),
    ("realtime_factor", "x real time"),
    ("frames_tx", "frames sent"),
    ("frames_rx", "frames received"),
    ("e2e_errors", "E2E errors"),
    ("lost_frames", "lost frames"),
    ("deadline_misses", "deadline misses"),
    ("lateness_us_p50", "lateness p50, us"),
    ("lateness_us_p99", "lateness p99, us"),
    ("lateness_us_max", "lateness max, us"),
    ("cpu_us_per_tick_plant", "CPU/tick plant, us"),
    ("cpu_us_per_tick_firmware", "CPU/tick firmware, us"),
    ("spin_us", "spin before tick, us"),
    ("process_cpu_percent", "process CPU, % core"),
    ("firmware_process_cpu_percent", "firmware proc CPU, %"),
    ("latency_us_p50", "latency p50, us"),
    ("latency_us_p99", "latency p99, us"),
    ("bus_load_percent", "bus load, %"),
    ("theta1_final", "theta1 final, rad"),
    ("theta2_final", "theta2 final, rad"),
    ("phi_abs_max", "|phi| max, rad"),
)


def _print_summary(m: dict[str, Any]) -> None:
    print("rig.run summary" + ("  (interrupted)" if m.get("interrupted") else ""))
    for key, label in SUMMARY_KEYS:
        if key in m:
            v = m[key]
            text = f"{v:.6g}" if isinstance(v, float) else str(v)
            print(f"  {label:<22} {text}")
    fw = m.get("firmware")
    if fw:
        print(
            f"  {'firmware state':<22} {fw['state']} ({fw['fault_code']}), "
            f"{fw['watchdog_trips']} watchdog trips"
        )
        rej = ", ".join(f"{k} {v}" for k, v in fw["rejected"].items() if v) or "none"
        print(f"  {'rejected frames':<22} {rej}")
    sys.stdout.flush()


if __name__ == "__main__":
    sys.exit(run_main(PROG, main, None))
