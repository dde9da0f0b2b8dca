"""The plant role of ``rig.run`` (the firmware in-process, in a child process, or
outside), and what every role runner shares: the signals that stop a run (`Stopper`),
the errors that refuse or end one, the run's buses with their faults (`RunBuses`), its
outputs and live view. The firmware alone is `rig.hil.firmware_role`.

Each role takes the validated `RunConfig` and a `Stopper`, opens what it needs,
runs the loops of `rig.hil.loops`, always closes what it opened, and returns
what it measured. Nothing here parses a command line or prints a summary.
"""

__all__ = [
    "ANSWER_TIMEOUT_S",
    "PlantResult",
    "RoleError",
    "RunBuses",
    "RunError",
    "Stopper",
    "fw_config",
    "open_outputs",
    "open_view",
    "run_plant_role",
]

import contextlib
import json
import signal
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from firmware_model import codec
from firmware_model.fw_node import FirmwareNode
from firmware_model.smc_q15 import smc_init_q15
from firmware_model.supervisor import FwConfig
from rig.analysis.trace import ControlSpec, Trace
from rig.analysis.verdict import SettleWatch
from rig.hil.bus_errors import BusOpenError
from rig.hil.buses import VIRTUAL_CHANNEL, FaultyBus, open_bus
from rig.hil.child import FirmwareChild
from rig.hil.clocks import (
    FW_PHASE_NS,
    PERIOD_NS,
    Clock,
    Schedule,
    TickClock,
    WallClock,
    no_gc_pauses,
)
from rig.hil.config import RunConfig
from rig.hil.daq_file import write_daq
from rig.hil.fault_spec import FaultSpec
from rig.hil.histogram import Tally, UsHistogram
from rig.hil.live import LiveError, LiveView, tee
from rig.hil.lockstep_protocol import is_rig_protocol, is_xcp
from rig.hil.loops import (
    BothNodes,
    lockstep_both,
    lockstep_plant,
    realtime_both,
    realtime_plant,
    start_handshake,
    xcp_connect,
)
from rig.hil.measure import (
    Ending,
    plant_metrics,
    plant_snapshot,
    trace_of,
)
from rig.hil.metrics import as_json
from rig.hil.output_paths import OutputPathError
from rig.hil.outputs import FLUSH_TICKS, OutputError, Outputs
from rig.hil.plant_node import PlantNode
from rig.hil.port import Port
from rig.hil.recorder import Recorder
from rig.hil.status import StatusLine
from rig.hil.xcp_master import PlantXcp, XcpError
from rig.plant.physics import DT
from rig.plant.simulator import PlantSim

FIRMWARE_IDS = frozenset((codec.TORQUE_ID, codec.STATUS_ID))  # what a firmware sends
DRAIN_QUIET_S = 0.2  # a firmware elsewhere: the run's log waits this long for its last frames
ANSWER_TIMEOUT_S = 1.0  # lock-step: how long the plant waits for the torque of a tick
SOCKET_RETRY_S = 0.2  # an slcan socket:// channel that refused: try again this often
# Real time: the trace rows the outputs take in one slack after a tick (a divisor of
# FLUSH_TICKS: every flush comes at its tick). Ten cost half of ten one a tick, sleeping
# (9-11 against 17-21 us a tick), and keep the slack's work near 50 us.
SLACK_BATCH_TICKS = 10


class RoleError(Exception):
    """A refused set-up: the run cannot start (a bus or a log that does not open)."""


class RunError(Exception):
    """The run could not complete (a firmware child that did not start or died)."""


class Stopper:
    """SIGINT/SIGTERM set an event the loops poll every tick; the run then ends cleanly."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signum = 0
        self.at = 0.0  # perf_counter() when the signal came
        self._before: dict[int, Any] = {}

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._before[sig] = signal.signal(sig, self._handler)

    def uninstall(self) -> None:
        """Give the signals back their handlers from before ``install``: a process that
        goes on after a run (a test, a bench, a worker that forks) gets its own back."""
        for sig, handler in self._before.items():
            signal.signal(sig, handler)
        self._before.clear()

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


class RunBuses:
    """Opens the run's buses, each wrapped in a FaultyBus when faults are on."""

    def __init__(self, cfg: RunConfig, clock: Clock) -> None:
        self.cfg = cfg
        self.spec: FaultSpec | None = cfg.fault_spec
        self.clock = clock
        self.faulty: list[FaultyBus] = []
        self.opened: list[can.BusABC] = []

    def open(self, stream: int = 0, rx_stream: int | None = None) -> can.BusABC:
        """Open the bus; with faults on, wrap it. ``rx_stream``: the peer is in another
        process or on a board, so this side also damages what it receives (the peer's
        frames), from the stream the peer's own wrapper would draw in one process."""
        b = self._open_bus()
        if self.spec is not None:
            fb = FaultyBus(
                b, self.spec, self.clock.now, stream, rx_stream, FIRMWARE_IDS,
                simulated=isinstance(self.clock, TickClock),
                # the rig's own frames are not traffic under test (in one process the
                # protocol's frames are not sent; XCP's are, from either side)
                exempt=is_rig_protocol if rx_stream is not None else is_xcp,
            )  # fmt: skip
            self.faulty.append(fb)
            b = fb
        self.opened.append(b)
        return b

    def _open_bus(self) -> can.BusABC:
        cfg = self.cfg
        # An SLCAN device behind a TCP socket (an emulated target, a network adapter) may
        # come up after the rig: keep trying for the handshake's --start-timeout.
        retry = cfg.bus.interface == "slcan" and (cfg.bus.channel or "").startswith("socket://")
        end = time.monotonic() + (cfg.run.start_timeout if retry else 0.0)
        while True:
            try:
                return open_bus(
                    cfg.bus.interface, cfg.bus.channel, cfg.bus.bitrate, dict(cfg.bus.kwargs)
                )
            except BusOpenError as e:
                if time.monotonic() >= end:
                    raise RoleError(str(e)) from None
            time.sleep(SOCKET_RETRY_S)

    def port(self, stream: int, logger: can.Listener | None) -> Port:
        return Port(self.open(stream), logger, self.cfg.bus.channel or VIRTUAL_CHANNEL, self.stamp)

    @property
    def stamp(self) -> Callable[[], float] | None:
        """Lock-step: every frame is stamped with tick time (log, latency, status line)."""
        return self.clock.now if isinstance(self.clock, TickClock) else None

    def shutdown(self) -> None:
        for b in self.opened:
            b.shutdown()


def open_outputs(outs: Outputs, first: dict[str, Any]) -> None:
    """Create the output files once the run can start (its bus is up): a refused run
    creates or truncates nothing."""
    try:
        outs.open()
    except OutputPathError as e:
        raise RoleError(str(e)) from None
    outs.begin(first)


def open_view(cfg: RunConfig) -> LiveView | None:
    """--live and --plotjuggler (rig.hil.live): None without either."""
    if cfg.live.group is None and cfg.live.plotjuggler is None:
        return None
    try:
        return LiveView.open(cfg.live.group, cfg.live.port, cfg.live.plotjuggler, DT)
    except LiveError as e:
        raise RoleError(str(e)) from None


def fw_config(cfg: RunConfig) -> FwConfig:
    """The firmware node's supervisor settings of a run (either role's firmware)."""
    return FwConfig(watchdog_ticks=cfg.supervisor.watchdog, latch=cfg.supervisor.latch)


# -- the plant role (and both) ---------------------------------------------------------------


@dataclass
class PlantResult:
    """What a plant run produced: its metrics (already written to --metrics), its trace
    (held for --plot and the API), the error that ended it and the output that failed."""

    metrics: dict[str, Any]
    trace: Trace | None
    error: str | None = None
    write_error: OutputError | None = None
    # For --report: the lateness histograms of this process's schedules (real time) and
    # the in-process firmware's state transitions (its FAULT intervals).
    timing: dict[str, UsHistogram] = field(default_factory=dict)
    transitions: list[tuple[int, int]] | None = None


@dataclass
class _PlantRun:
    """The state of one plant-side run, from open to metrics."""

    cfg: RunConfig
    stopper: Stopper
    plant: PlantNode
    buses: RunBuses
    pport: Port
    outs: Outputs
    rec: Recorder
    fw: FirmwareNode | None = None
    fport: Port | None = None
    child: FirmwareChild | None = None
    child_metrics: Path | None = None
    psched: Schedule | None = None
    fsched: Schedule | None = None
    cpu_plant: Tally = field(default_factory=Tally)
    cpu_fw: Tally = field(default_factory=Tally)
    missing: int = 0
    t0: float = 0.0  # perf_counter() at the start
    dbc_load: float = 0.0  # the DBC's bus load at --bitrate, %
    view: LiveView | None = None  # --live, --plotjuggler
    xcp: PlantXcp | None = None  # --calibrate, --daq: the plant's XCP master

    @property
    def n_ticks(self) -> int:
        return round(self.cfg.run.duration / DT)

    @property
    def external_firmware(self) -> bool:
        """The firmware is another process (our child, or a board): it needs START/STOP."""
        return self.cfg.run.role == "plant" or self.child is not None


def _start_child(run: _PlantRun) -> None:
    mfile = tempfile.mkstemp(prefix="tlfm-fw-", suffix=".json")[1]
    run.child_metrics = Path(mfile)
    child_cfg = run.cfg.for_child(run.child_metrics)
    run.child = FirmwareChild(child_cfg.to_json(), run.stopper.event)
    if not run.child.ready:
        run.child.finish(10)
        end = (run.child.describe_end() or "").removeprefix("the firmware process ")
        raise RunError(f"the firmware process did not start: {end or 'no ready line'}")


def _send_control(port: Port, command: codec.RigCommand, mode: str) -> None:
    m = codec.RigMode.LOCKSTEP if mode == "lockstep" else codec.RigMode.REALTIME
    port.send(codec.CONTROL_ID, codec.encode_control(command, m, 0))


def _handshake(run: _PlantRun) -> None:
    cfg = run.cfg
    lockstep = cfg.run.mode == "lockstep"
    stop = run.stopper.event
    if start_handshake(run.plant, run.pport, run.rec, stop, cfg.run.start_timeout, lockstep):
        return
    if run.stopper.event.is_set():
        return
    where = f"{cfg.bus.interface} channel {cfg.bus.channel or VIRTUAL_CHANNEL}"
    raise RunError(
        f"no firmware answered on {where} within {cfg.run.start_timeout:g} s "
        "(--start-timeout); start the firmware on that bus, or check the bus"
    )


def _start_firmware(run: _PlantRun) -> None:
    cfg = run.cfg
    if cfg.run.role == "both" and not cfg.bus.cross_process:
        run.fw = FirmwareNode(smc_init_q15(cfg.controller.params), fw_config(cfg))
        run.fport = run.buses.port(1, None)
    elif cfg.run.role == "both":
        _start_child(run)


def _lockstep(run: _PlantRun) -> None:
    stop, xcp = run.stopper.event, run.xcp
    if run.fw is not None and run.fport is not None:
        nodes = BothNodes(run.plant, run.fw, run.pport, run.fport, run.rec)
        lockstep_both(nodes, run.n_ticks, stop, xcp=xcp)
    else:
        _, run.missing = lockstep_plant(
            run.plant, run.pport, run.n_ticks, stop, run.rec, ANSWER_TIMEOUT_S, xcp=xcp
        )


def _write_daq(run: _PlantRun) -> str | None:
    """--daq: the DAQ list's samples to its MF4 file; an error's line, or None."""
    path, xcp = run.cfg.outputs.daq, run.xcp
    if path is None or xcp is None or xcp.recorder is None:
        return None
    try:
        write_daq(path, xcp.recorder)
    except OSError as e:
        return f"--daq {path}: cannot write it ({e.strerror or e})"
    return None


def _realtime(run: _PlantRun) -> None:
    with no_gc_pauses():
        spin = run.cfg.run.spin_us * 1000
        start = time.perf_counter_ns() + 2 * PERIOD_NS
        run.psched = Schedule(start + PERIOD_NS, catch_up=True, spin_ns=spin)
        stop = run.stopper.event
        if run.fw is not None and run.fport is not None:
            # One thread serves both nodes: a stall freezes both, so both catch up,
            # in deadline order, and each late plant tick still gets its torque.
            run.fsched = Schedule(start + FW_PHASE_NS, catch_up=True, spin_ns=spin)
            realtime_both(
                BothNodes(run.plant, run.fw, run.pport, run.fport, run.rec),
                run.n_ticks,
                stop,
                run.psched,
                run.fsched,
                run.cpu_plant,
                run.cpu_fw,
                xcp=run.xcp,
            )
        else:
            realtime_plant(
                run.plant, run.pport, run.n_ticks, stop, run.rec, run.psched, run.cpu_plant,
                xcp=run.xcp,
            )  # fmt: skip


def _loops(run: _PlantRun, status: StatusLine) -> None:
    _start_firmware(run)
    open_outputs(run.outs, _snapshot(run))
    run.pport.logger = tee(run.outs.log, run.view.listener if run.view else None)
    run.outs.snapshot = lambda: _snapshot(run)
    status.start()
    if run.xcp is not None and run.cfg.run.mode == "realtime":
        # Before START: once started, a real-time firmware wants its samples at once.
        xcp_connect(run.xcp, run.plant, run.pport, run.rec, run.fw, run.fport)
    if run.external_firmware:
        _handshake(run)
        if run.stopper.event.is_set():
            return
    if run.cfg.run.mode == "lockstep":
        _lockstep(run)
    else:
        _realtime(run)


def _close(run: _PlantRun) -> None:
    if run.child is not None:
        run.child.expect_end()
    with contextlib.suppress(can.CanError):
        if run.external_firmware:
            _send_control(run.pport, codec.RigCommand.STOP, run.cfg.run.mode)
    if run.child is not None:
        run.child.finish(10)
    # The firmware's last frames: sent, so they belong in the log. A firmware elsewhere
    # may still be sending what followed its last torque; even a child that has ended may
    # have frames on their way, since the kernel hands a looped-back datagram (UDP
    # multicast) to the receiving socket later, from its softirq, not in the sender's call.
    quiet = DRAIN_QUIET_S if run.external_firmware else 0.0
    with contextlib.suppress(can.CanError, OutputError):
        run.pport.drain(quiet)
    run.buses.shutdown()
    run.outs.close_log()


def _child_metrics(run: _PlantRun) -> dict[str, Any] | None:
    """The firmware child's metrics JSON (None: no child, or it wrote none)."""
    if run.child_metrics is None:
        return None
    cm = None
    with contextlib.suppress(OSError, ValueError):
        cm = json.loads(run.child_metrics.read_text())
    run.child_metrics.unlink(missing_ok=True)
    return cm


def _snapshot(run: _PlantRun) -> dict[str, Any]:
    """The metrics so far, while the run goes (rewritten every FLUSH_TICKS ticks)."""
    return as_json(plant_snapshot(run, time.perf_counter() - run.t0))


def _run_failure(run: _PlantRun) -> str | None:
    """Why a run that was not interrupted did not complete: its firmware child died."""
    if run.stopper.signum:
        return None
    # An external firmware that never answered is refused by the handshake, before the
    # run; a child that died is the one failure left to report here.
    return None if run.child is None else run.child.describe_end()


def run_plant_role(
    cfg: RunConfig,
    stopper: Stopper,
    dbc_load_percent: float,
    keep_trace: bool = False,
) -> PlantResult:
    """The plant, with the firmware in this process, in a child, or outside (``plant``).

    ``dbc_load_percent``: the DBC's worst-case bus load at ``cfg.bus.bitrate`` (the entry
    loaded and checked the DBC once, at start-up). ``keep_trace``: hold the whole trace
    for the result (``rig.api``; ``--plot`` holds it too).
    """
    plant = PlantNode(PlantSim(cfg.plant.params, cfg.plant.x0), cfg.supervisor.watchdog)
    clock: Clock = TickClock(plant) if cfg.run.mode == "lockstep" else WallClock()
    buses = RunBuses(cfg, clock)
    # The firmware elsewhere (a child, another process, a board): the plant injects the
    # faults both ways, on simulated time in lock-step, so a campaign against an external
    # firmware is reproducible too.
    pbus = buses.open(0, rx_stream=1 if cfg.bus.cross_process else None)
    try:
        view = open_view(cfg)
    except RoleError:
        buses.shutdown()
        raise
    pport = Port(pbus, None, cfg.bus.channel or VIRTUAL_CHANNEL, buses.stamp)
    n_ticks = round(cfg.run.duration / DT)
    control = ControlSpec(zeta=cfg.controller.zeta, u_max=cfg.controller.u_max)
    outs = Outputs(cfg.outputs.log, cfg.outputs.trace, cfg.outputs.metrics, n_ticks, DT, control)
    watch = SettleWatch(cfg.expect.band_rad, DT)  # what the verdict measures itself
    sinks = view.sinks if view else ()
    keep = keep_trace or cfg.outputs.plot is not None or cfg.outputs.report is not None
    # Real time: the outputs take the rows in the loop's slack after a tick's work,
    # SLACK_BATCH_TICKS at a time; lock-step: a numpy block of FLUSH_TICKS rows at a time.
    realtime = cfg.run.mode == "realtime"
    rec = Recorder(
        outs,
        watch,
        *sinks,
        keep=keep,
        deferred=SLACK_BATCH_TICKS if realtime else 0,
        block=0 if realtime else FLUSH_TICKS,
    )
    run = _PlantRun(cfg, stopper, plant, buses, pport, outs, rec, view=view)
    if cfg.uses_xcp:
        run.xcp = PlantXcp(cfg.calibrations, cfg.daq.measure)
    run.dbc_load = dbc_load_percent
    status = StatusLine(
        enabled=not cfg.outputs.quiet,
        plant=plant,
        port=pport,
        bitrate=cfg.bus.bitrate,
        sim_time=cfg.run.mode == "lockstep",
    )
    run.t0 = time.perf_counter()
    cpu0 = time.process_time()
    error: str | None = None
    try:
        _loops(run, status)
        rec.drain()  # the rows still held
    except can.CanError as e:
        error = f"bus error during the run: {e}"
        with contextlib.suppress(OutputError):
            rec.drain()
    except XcpError as e:
        error = str(e)
        with contextlib.suppress(OutputError):
            rec.drain()
    except OutputError:
        pass  # in outs.errors: the run stops, the other outputs are finished
    finally:
        stop_ms = stopper.stop_ms()
        status.stop()
        _close(run)
        ended, cpu_end = time.perf_counter(), time.process_time()  # before the view drains
        if view is not None:
            view.stop()  # also when the run raised (a child that did not start)
    error = error or _run_failure(run) or _write_daq(run)
    end = Ending(
        interrupted=bool(stopper.signum),
        stop_latency_ms=stop_ms,
        error=error,
        live=view.stats() if view is not None else None,
        child=_child_metrics(run),
        fault_spec=buses.spec,
        faulty=tuple(buses.faulty),
        watch=watch,
    )
    m = as_json(plant_metrics(run, ended - run.t0, cpu_end - cpu0, end))
    write_error = outs.finish(m)
    trace = trace_of(rec) if rec.keep and rec.ticks else None
    timing = {name: s.lateness for name, s in (("plant", run.psched), ("firmware", run.fsched))
              if s is not None}  # fmt: skip
    transitions = list(run.fw.transitions) if run.fw is not None else None
    return PlantResult(m, trace, error, write_error, timing, transitions)
