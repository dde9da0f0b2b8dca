"""Running a scenario: offline (``rig.simulate``'s closed loop), lock-step on any bus
or in real time (``rig.run``'s role runners), against any `rig.api.firmware` target.

`run` is the user's entry; `run_offline`, `run_config` and the writers below are the
steps ``rig.simulate`` and ``rig.run`` are made of (the command lines parse, call these
and print).
"""

__all__ = [
    "MODES",
    "RunFailedError",
    "check_run",
    "dbc_load",
    "run",
    "run_config",
    "run_offline",
    "write_junit",
    "write_offline",
    "write_plot",
    "write_report",
]

from pathlib import Path
from typing import Any

from rig.analysis.trace import ControlSpec
from rig.analysis.trace import metrics as trace_metrics
from rig.analysis.verdict import (
    RUN_METRICS,
    SIMULATE_METRICS,
    ExpectationError,
    SettleWatch,
    evaluate,
    junit_xml,
)
from rig.api.firmware import FirmwareCommand, PythonFirmware, Target
from rig.api.result import RunResult
from rig.api.scenario import Scenario, SetupError
from rig.hil.config import RunConfig
from rig.hil.firmware_role import run_firmware_role
from rig.hil.logformats import LogFormatError, log_format, require_support
from rig.hil.output_paths import OutputPathError, check_paths
from rig.hil.outputs import OutputError, write_json, write_trace
from rig.hil.roles import RoleError, RunError, Stopper, run_plant_role
from rig.hil.run_report import ReportData, check_report, report_outputs
from rig.hil.run_report import write_report as write_report_folder
from rig.hil.sections import KNOWN_METRICS
from rig.hil.settings import ConfigError
from rig.offline.closed_loop import run_f64, run_q15
from rig.wire.dbc import DbcError, check_dbc, load_dbc
from rig.wire.frame_bits import bus_load

MODES = ("offline", "lockstep", "realtime")
CONTROLLERS = ("q15", "f64")
_RUN_OUTPUTS = ("log", "trace", "metrics", "plot", "junit", "daq")


class RunFailedError(RuntimeError):
    """The run started but could not complete (``rig.run`` exits 3): no firmware
    answered, a firmware process died, a bus or a write failed. ``result``: what the
    run measured until then, when it got that far."""

    def __init__(self, message: str, result: RunResult | None = None) -> None:
        super().__init__(message)
        self.result = result


# -- offline: rig.simulate's closed loop -----------------------------------------------------


def run_offline(cfg: RunConfig, controller: str = "q15", judged: bool = True) -> RunResult:
    """The closed loop without a bus: the firmware step (``q15``, on the rig's quantised
    sensors, the lock-step trace bit for bit) or the float law (``f64``).

    ``judged``: add the verdict's measurements, the scenario and the verdict to the
    metrics (``rig.simulate`` leaves them out when nothing is expected).
    """
    if controller not in CONTROLLERS:
        raise SetupError(f"controller {controller!r}: use q15 or f64")
    loop = run_q15 if controller == "q15" else run_f64
    c = cfg.controller.params
    trace = loop(cfg.run.duration, c, cfg.plant.params, cfg.plant.x0, calibrations=cfg.calibrations)
    control = ControlSpec(zeta=cfg.controller.zeta, u_max=cfg.controller.u_max)
    m: dict[str, Any] = dict(trace_metrics(trace, control))
    if judged:
        watch = SettleWatch(cfg.expect.band_rad, trace.dt)
        for x, u in zip(trace.x.tolist(), trace.u.tolist(), strict=True):
            watch.add(x, u)
        m.update(watch.values())
        m["scenario"] = cfg.document()
        # Checks on what only the rig measures (bus, supervisor) are skipped offline.
        m["verdict"] = evaluate(cfg.expectations(KNOWN_METRICS), m, SIMULATE_METRICS)
    return RunResult(cfg, "offline", m, trace)


def write_offline(cfg: RunConfig, result: RunResult, suite: str) -> None:
    """The offline run's outputs: trace CSV (``rig.run``'s bytes), metrics JSON, JUnit.

    Raises OutputPathError (a trace path refused) or OutputError (a write failed)."""
    if cfg.outputs.trace and result.trace is not None:
        write_trace(result.trace, cfg.outputs.trace)
    if cfg.outputs.metrics:
        write_json(cfg.outputs.metrics, result.metrics)
    if cfg.outputs.junit:
        write_junit(cfg, result, suite)


# -- on a bus: rig.run's role runners --------------------------------------------------------


def check_run(cfg: RunConfig) -> None:
    """Refuse before anything opens: an expectation on no metric of the rig, a log
    format without its writer installed, an output path that exists (without force)
    or cannot be written. Raises SetupError; creates nothing."""
    try:
        cfg.expectations(RUN_METRICS)
    except ExpectationError as e:
        raise SetupError(str(e)) from None
    if cfg.outputs.log is not None:
        try:
            require_support(log_format(cfg.outputs.log), "write")
        except LogFormatError as e:
            raise SetupError(f"--log {cfg.outputs.log}: {e}") from None
    if cfg.calibrate.schedule and cfg.run.mode != "lockstep":
        raise SetupError(
            "--calibrate lands a gain set on its tick in lock-step: add --mode lockstep "
            "(in real time, calibrate with pyxcp: docs/xcp.md)"
        )
    if cfg.outputs.daq is not None:
        try:
            require_support(log_format(cfg.outputs.daq), "write")
        except LogFormatError as e:
            raise SetupError(f"--daq {cfg.outputs.daq}: {e}") from None
    try:
        check_report(cfg.outputs.report, cfg.outputs.force)
        outputs = [(f"--{opt}", getattr(cfg.outputs, opt)) for opt in _RUN_OUTPUTS]
        check_paths(outputs + report_outputs(cfg.outputs.report), cfg.outputs.force)
    except OutputPathError as e:
        raise SetupError(str(e)) from None


def dbc_load(cfg: RunConfig) -> float:
    """Load the DBC once, check it against the codec, and return its worst-case bus load
    at the run's bitrate, % (the plant's metrics report it). Raises DbcError."""
    db = load_dbc(cfg.bus.dbc)
    check_dbc(db)
    return float(bus_load(db, cfg.bus.bitrate)["total_percent"])


def run_config(
    cfg: RunConfig,
    stopper: Stopper,
    dbc_load_percent: float,
    ready_fd: int | None = None,
    keep_trace: bool = True,
) -> RunResult:
    """One run of the rig as ``cfg`` says (mode, role, bus), checked by `check_run`.

    ``keep_trace``: hold the whole trace for the result (the memory grows with the run;
    ``rig.run`` holds it only for ``--plot``). Raises SetupError (a refused set-up: a bus
    or a log that does not open) or RunFailedError (a firmware child that did not start);
    a run that started and failed returns with ``error`` set.
    """
    try:
        if cfg.run.role == "firmware":
            m, write_error = run_firmware_role(cfg, stopper, ready_fd)
            return RunResult(cfg, cfg.run.mode, m, None, None, write_error)
        r = run_plant_role(cfg, stopper, dbc_load_percent, keep_trace=keep_trace)
    except RoleError as e:
        raise SetupError(str(e)) from None
    except RunError as e:
        raise RunFailedError(str(e)) from None
    result = RunResult(cfg, cfg.run.mode, r.metrics, r.trace, r.error, r.write_error)
    result.timing, result.transitions = r.timing, r.transitions
    return result


def write_plot(cfg: RunConfig, result: RunResult) -> None:
    """``--plot``: the paper's figures of the run. Raises OutputError."""
    if not cfg.outputs.plot or result.trace is None:
        return
    from rig.analysis.plot import plot_run

    title = f"rig.run {cfg.run.mode} on {cfg.bus.interface}"
    try:
        plot_run({"q15 over CAN": result.trace}, cfg.outputs.plot, title=title)
    except OSError as e:
        raise OutputError("--plot", cfg.outputs.plot, e) from None


def write_report(cfg: RunConfig, result: RunResult) -> None:
    """``--report DIR``: the plots, the metrics, the verdict and the effective scenario
    together (`rig.hil.run_report`). Raises OutputError."""
    if cfg.outputs.report is None:
        return
    spec = cfg.fault_spec
    data = ReportData(
        metrics=result.metrics,
        trace=result.trace,
        zeta=cfg.controller.zeta,
        phi=cfg.controller.phi,
        outages=spec.outages if spec is not None else (),
        transitions=result.transitions,
        timing=result.timing,
        title=f"rig.run {cfg.run.mode} on {cfg.bus.interface}",
    )
    m = result.metrics
    write_report_folder(cfg.outputs.report, data, verdict=m["verdict"], scenario=m["scenario"])


def write_junit(cfg: RunConfig, result: RunResult, suite: str) -> None:
    """``--junit``: the verdict as JUnit XML, a test case a check. Raises OutputError."""
    if cfg.outputs.junit is None:
        return
    time_s = result.metrics.get("wall_s", 0.0) if result.mode != "offline" else 0.0
    text = junit_xml(result.verdict, suite, time_s)
    try:
        cfg.outputs.junit.write_text(text, encoding="utf-8")
    except OSError as e:
        raise OutputError("--junit", cfg.outputs.junit, e) from None


# -- the user's entry ------------------------------------------------------------------------


def _effective(sc: Scenario | RunConfig | str | Path | None, mode: str | None) -> RunConfig:
    cfg = sc.config if isinstance(sc, Scenario) else sc
    if not isinstance(cfg, RunConfig):
        cfg = Scenario(cfg).config
    if mode is not None and mode not in MODES:
        raise SetupError(f"mode {mode!r}: use one of {', '.join(MODES)}")
    if mode in ("lockstep", "realtime"):
        cfg = _changed(cfg, {"run.mode": mode})
    return cfg


def _on_target(cfg: RunConfig, firmware: Target) -> RunConfig:
    return _changed(cfg, firmware.bus())


def _changed(cfg: RunConfig, values: dict[str, Any]) -> RunConfig:
    try:
        return cfg.changed(values)
    except ConfigError as e:
        raise SetupError(str(e)) from None


def _suite(cfg: RunConfig, entry: str) -> str:
    return f"{entry}.{Path(cfg.source).stem or 'run'}"


def run(
    scenario: Scenario | RunConfig | str | Path | None = None,
    *,
    mode: str | None = None,
    firmware: Target | None = None,
    controller: str = "q15",
    quiet: bool = True,
) -> RunResult:
    """Run a scenario and return its result (metrics, verdict, trace as numpy arrays).

    Parameters
    ----------
    scenario : Scenario, RunConfig, str, Path or None
        What to run: a `Scenario`, a shipped scenario's name, a TOML file, or None for
        the built-in defaults.
    mode : {"offline", "lockstep", "realtime"} or None
        ``offline``: ``rig.simulate``'s closed loop, no bus; ``lockstep``: tick by tick on
        the scenario's bus (deterministic, the offline trace byte for byte); ``realtime``:
        1 kHz on the wall clock. None: the scenario's ``[run] mode``.
    firmware : PythonFirmware, FirmwareCommand or Board, optional
        What the plant runs against (default: the Python firmware model). A
        `FirmwareCommand` is started first and stopped after the run; its end is in
        ``result.firmware_end``.
    controller : {"q15", "f64"}
        Offline only: the firmware step or the float law.
    quiet : bool
        No status line on stderr while the run goes (``rig.run --quiet``).

    Returns
    -------
    RunResult
        A failed expectation is ``result.passed == False``, not an exception; the
        scenario's output files (trace, metrics, log, plot, JUnit) are written.

    Raises
    ------
    SetupError
        The scenario or the set-up cannot run (``rig.run`` exit 2); nothing was written.
    RunFailedError
        The run could not complete (``rig.run`` exit 3).
    """
    cfg = _changed(_effective(scenario, mode), {"outputs.quiet": quiet})
    firmware = firmware or PythonFirmware()
    if mode == "offline":
        if not isinstance(firmware, PythonFirmware):
            raise SetupError("offline runs the firmware model; give a bus mode for this target")
        return _offline(cfg, controller)
    return _on_bus(_on_target(cfg, firmware), firmware)


def _offline(cfg: RunConfig, controller: str) -> RunResult:
    try:
        check_paths(
            [("--trace", cfg.outputs.trace), ("--metrics", cfg.outputs.metrics)], cfg.outputs.force
        )
        check_paths([("--junit", cfg.outputs.junit)], cfg.outputs.force)
    except OutputPathError as e:
        raise SetupError(str(e)) from None
    result = run_offline(cfg, controller)
    try:
        write_offline(cfg, result, _suite(cfg, "rig.simulate"))
    except (OutputPathError, OutputError) as e:
        raise RunFailedError(str(e)) from None
    return result


def _on_bus(cfg: RunConfig, firmware: Target) -> RunResult:
    check_run(cfg)
    try:
        load = dbc_load(cfg)
    except DbcError as e:
        raise SetupError(f"--dbc: {e}") from None
    proc = firmware.start() if isinstance(firmware, FirmwareCommand) else None
    try:
        result = run_config(cfg, Stopper(), load)
    except BaseException:
        if proc is not None:
            proc.end(grace_s=1.0)  # no STOP will come: do not wait the stop timeout
        raise
    if proc is not None:
        result.firmware_end = proc.end()
    try:
        write_plot(cfg, result)
        write_report(cfg, result)
        write_junit(cfg, result, _suite(cfg, "rig.run"))
    except OutputError as e:
        result.write_error = result.write_error or e
    failed = result.write_error or result.error
    if failed is not None:
        raise RunFailedError(str(failed), result)
    return result
