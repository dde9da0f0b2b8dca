"""What a run measured: the metrics document as typed records, and its printed summary.

Each record is a frozen dataclass whose field names are the metrics JSON's keys; a
section of the JSON (``firmware``, ``plant_rx``, ``faults``, ...) is a record of its
own, each field a `_key`. `as_json` turns a record into the JSON document: a key whose
default is None is optional, left out when it is None (a real-time figure in lock-step,
a section a run does not have), and the trace's figures (`TraceFigures`) sit at the top
level, as they always have. `rig.hil.measure` builds the records from a run's objects,
once at the end (and as a snapshot while it goes); ``python -m tools.metrics_doc`` writes
their table into ``docs/api/metrics.rst``.
"""

__all__ = [
    "RECORDS",
    "SUMMARY_KEYS",
    "TRACE_KEYS",
    "FaultCount",
    "FaultsReport",
    "FirmwareMetrics",
    "FirmwareRoleMetrics",
    "OutageWindow",
    "PlantMetrics",
    "PlantRx",
    "PlantSnapshot",
    "Rejected",
    "ScheduleStats",
    "TraceFigures",
    "XcpReport",
    "as_json",
    "print_summary",
    "print_verdict",
    "verdict_lines",
]

import dataclasses
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, TypeVar, dataclass_transform


def _key(doc: str, *, default: Any = dataclasses.MISSING, flat: bool = False) -> Any:
    """A record's field, one key of the JSON: ``doc`` what it holds; ``default=None``: an
    optional key, left out when None; ``flat``: its record's keys sit in this one's JSON
    (the field's metadata: ``doc``, ``optional``, ``flat``)."""
    optional = default is None and not flat
    return field(default=default, metadata={"doc": doc, "optional": optional, "flat": flat})


_T = TypeVar("_T")


@dataclass_transform(frozen_default=True, kw_only_default=True, field_specifiers=(_key,))
def _record(cls: type[_T]) -> type[_T]:
    """A metrics record: a frozen dataclass of keyword-only fields, each a `_key`."""
    return dataclass(frozen=True, kw_only=True)(cls)


@_record
class Rejected:
    """``firmware.rejected``: the sensor frames the firmware refused, by reason."""

    bad_crc: int = _key("CRC-8 wrong")
    out_of_range: int = _key("a value outside its physical range")
    stale_counter: int = _key("alive counter repeated or behind")
    wrong_id: int = _key("an ID the firmware does not consume")
    wrong_length: int = _key("DLC not 8")


@_record
class FirmwareMetrics:
    """``firmware``: the firmware model's own counters at the end of the run."""

    state: str = _key("supervisor state: INIT, RUN or FAULT")
    fault_code: str = _key("why it is in FAULT (NONE otherwise)")
    rx_ok: int = _key("sensor frames accepted")
    rejected: Rejected = _key("sensor frames refused, by reason")
    lost_frames: int = _key("sensor frames lost, from alive-counter jumps")
    watchdog_trips: int = _key("entries into FAULT")
    ticks: int = _key("firmware ticks run")
    output_saturations: int = _key("ticks whose torque the controller saturated")


@_record
class PlantRx:
    """``plant_rx``: every frame the plant received, by what it did with it."""

    ok: int = _key("valid torque frames taken")
    not_for_plant: int = _key("other traffic (sensors, status): ignored")
    wrong_length: int = _key("torque frames with DLC not 8")
    bad_crc: int = _key("torque frames with a wrong CRC-8")
    stale: int = _key("torque frames repeated or behind the alive counter")
    error_frame: int = _key("bus error frames")
    remote_frame: int = _key("remote frames")
    wrong_tick: int = _key("lock-step: valid torque frames answering another tick")


@_record
class ScheduleStats:
    """``plant_schedule``, ``firmware_schedule``: one real-time schedule's timing."""

    lateness_us_p50: float = _key("median lateness of a wake-up, us")
    lateness_us_p99: float = _key("p99 lateness, us")
    lateness_us_max: float = _key("largest lateness, us")
    deadline_misses: int = _key("wake-ups later than the deadline-miss threshold")
    overruns: int = _key("deadlines a full period past when the tick began")
    skipped_ticks: int = _key("deadlines dropped (the firmware's timer skips)")


@_record
class FaultCount:
    """``faults.<kind>``: one kind of fault, injected and detected."""

    injected: int = _key("frames the fault hit")
    injected_e2e: int = _key("of them, E2E-protected frames (the detectable ones)")
    detected: int | None = _key("what the receivers' counters caught (None: no counter)")


@_record
class OutageWindow:
    """``faults.outage_windows[]``: one outage and the watchdog's answer to it."""

    start_tick: int = _key("first tick without frames")
    ticks: int = _key("length, ticks")
    tripped: bool = _key("the watchdog tripped within the window and its timeout")
    reaction_ticks: int | None = _key("ticks from the first without frames to the trip")
    recovered_after_end_ticks: int | None = _key("ticks from the window's end to RUN")


@_record
class FaultsReport:
    """``faults``: the run's ``--fault`` spec and what each kind did."""

    spec: str = _key("the fault spec, normalised")
    in_flight: int = _key("frames still held (delayed, reordered) at the end")
    drop: FaultCount = _key("frames dropped")
    duplicate: FaultCount = _key("frames sent twice")
    corrupt: FaultCount = _key("frames with a bit flipped")
    delay: FaultCount = _key("frames held back")
    reorder: FaultCount = _key("frames swapped with the next")
    outage: FaultCount = _key("frames swallowed by outage windows")
    babble: FaultCount = _key("frames a babbling node sent")
    outage_windows: tuple[OutageWindow, ...] | None = _key(
        "per outage (lock-step, one process)", default=None
    )


@_record
class TraceFigures:
    """The trace's figures (`rig.analysis.trace.RunningMetrics`), at the JSON's top level;
    none before the first row."""

    theta1_final: float = _key("theta1 at the end, rad")
    theta2_final: float = _key("theta2 at the end, rad")
    phi_abs_max: float = _key("largest |deflection|, rad")
    theta1_mean: float = _key("mean theta1, rad")
    theta2_mean: float = _key("mean theta2, rad")
    u1_mean: float = _key("mean torque 1, N m")
    u2_mean: float = _key("mean torque 2, N m")
    phi1_mean: float = _key("mean deflection 1, rad")
    phi2_mean: float = _key("mean deflection 2, rad")
    theta1_dot_final: float = _key("theta1 rate at the end, rad/s")
    theta2_dot_final: float = _key("theta2 rate at the end, rad/s")
    theta1_peak_rad: float = _key("link 1: largest |theta| on the first excursion's side")
    theta1_overshoot_rad: float = _key("link 1: largest |theta| on the other side")
    theta1_overshoot_percent: float = _key("link 1: overshoot, % of the peak")
    theta1_settling_s: float | None = _key("link 1: time into its band for good (None: never)")
    theta1_settling_band_rad: float = _key("link 1: that band, rad")
    s1_abs_integral: float = _key("link 1: integral of |s| dt")
    u1_sign_changes: int = _key("link 1: torque sign changes")
    u1_sign_changes_per_s: float = _key("link 1: ... per second")
    u1_saturated_s: float = _key("link 1: time at the torque limit, s")
    theta2_peak_rad: float = _key("link 2: largest |theta| on the first excursion's side")
    theta2_overshoot_rad: float = _key("link 2: largest |theta| on the other side")
    theta2_overshoot_percent: float = _key("link 2: overshoot, % of the peak")
    theta2_settling_s: float | None = _key("link 2: time into its band for good (None: never)")
    theta2_settling_band_rad: float = _key("link 2: that band, rad")
    s2_abs_integral: float = _key("link 2: integral of |s| dt")
    u2_sign_changes: int = _key("link 2: torque sign changes")
    u2_sign_changes_per_s: float = _key("link 2: ... per second")
    u2_saturated_s: float = _key("link 2: time at the torque limit, s")


# The trace's metrics that a rig run reports beside its own.
TRACE_KEYS = tuple(f.name for f in dataclasses.fields(TraceFigures))


@_record
class XcpReport:
    """What the rig's XCP master did (``--calibrate``, ``--daq``)."""

    ctos: int = _key("commands sent, each answered")
    commits: int = _key("gain sets downloaded and committed")
    daq_dtos_per_tick: int = _key("DTOs the DAQ list sends a tick (0: no DAQ)")
    daq_ticks: int = _key("ticks the DAQ list ran for: the samples expected")
    daq_samples: int = _key("complete samples received (written to --daq)")
    daq_dtos: int = _key("DTOs received")
    daq_broken: int = _key("samples begun but missing a DTO")
    daq_bus_load_percent: float = _key("the DAQ list's worst-case load at --bitrate, %")
    close_error: str | None = _key(
        "real time: the command at the end left unanswered", default=None
    )


@_record
class PlantSnapshot:
    """A plant-side run's metrics while it goes (rewritten every FLUSH_TICKS ticks):
    counters and trace figures, no percentiles (their histograms cost a deadline)."""

    mode: str = _key("lockstep or realtime")
    role: str = _key("both or plant")
    interface: str = _key("python-can interface")
    channel: str = _key("bus channel")
    bitrate: int = _key("bit/s")
    bus_kwargs: Mapping[str, Any] = _key("the driver's options (--bus-kwarg)")
    duration_s: float = _key("the run's planned length, s")
    ticks: int = _key("plant ticks run")
    wall_s: float = _key("wall time, s")
    realtime_factor: float = _key("simulated time over wall time")
    frames_tx: int = _key("frames sent, both nodes")
    frames_rx: int = _key("frames received, both nodes")
    e2e_errors: int = _key("CRC, alive-counter and wrong-tick rejects at both receivers")
    lost_frames: int = _key("frames lost (alive-counter jumps) plus unanswered ticks")
    unanswered_ticks: int = _key("lock-step against a firmware elsewhere: ticks never answered")
    logged_frames: int = _key("frames written to --log")
    driver_off_ticks: int = _key("ticks at zero torque by the plant's watchdog")
    torque_clamped_ticks: int = _key("ticks whose torque the actuator limit clamped")
    fault_flag_ticks: int = _key("ticks at zero torque by the frame's fault flag")
    late_answer_ticks: int = _key("ticks whose torque answered an older tick than the last")
    late_answer_run_max: int = _key("the longest run of such ticks")
    sensor_saturated_frames: int = _key("sensor values clipped to their range")
    no_fresh_torque_ticks: int = _key(
        "ticks stepped without a fresh torque answering that tick (or, real time, the one "
        "before): dropped, lost, late or never sent"
    )
    firmware_reached_run: bool = _key("a FwStatus reported the firmware in RUN")
    firmware_fault_reports: int = _key(
        "FwStatus reports of the firmware entering FAULT (check no_fault measures it when "
        "the firmware runs elsewhere and firmware.watchdog_trips is not in the run)"
    )
    firmware_ran: float = _key(
        "share of the ticks stepped with a fresh torque; 0 when the firmware never "
        "reported RUN (check firmware_ran)"
    )
    deadline_misses: int = _key("wake-ups late by the deadline-miss threshold, both nodes")
    overruns: int = _key("deadlines a full period past, both nodes")
    lateness_us_max: float = _key("largest wake-up lateness, us")
    bus_load_percent: float = _key("this traffic's load on a bus at --bitrate, %")
    bus_load_dbc_percent: float = _key("the DBC's worst-case load at --bitrate, %")
    plant_rx: PlantRx = _key("the plant's received frames, by what it did with them")
    firmware: FirmwareMetrics | None = _key("the firmware's counters", default=None)
    trace: TraceFigures | None = _key(
        "the trace's figures, at the top level", default=None, flat=True
    )


@_record
class PlantMetrics(PlantSnapshot):
    """A plant-side run's metrics (``rig.run``, ``--role plant``), at its end."""

    lateness_us_p50: float = _key("median wake-up lateness, us (real time)")
    lateness_us_p99: float = _key("p99 wake-up lateness, us (real time)")
    latency_us_p50: float = _key("median latency, sensor frames out to torque in, us")
    latency_us_p99: float = _key("p99 latency, us")
    plant_schedule: ScheduleStats | None = _key("the plant's schedule", default=None)
    cpu_us_per_tick_plant: float | None = _key("plant CPU per tick, us", default=None)
    cpu_us_per_tick_plant_outputs: float | None = _key(
        "the outputs' CPU per tick, us", default=None
    )
    firmware_schedule: ScheduleStats | None = _key("the firmware's schedule", default=None)
    cpu_us_per_tick_firmware: float | None = _key("firmware CPU per tick, us", default=None)
    spin_us: int | None = _key("--spin-us (real time)", default=None)
    process_cpu_percent: float | None = _key("this process's CPU, % of a core", default=None)
    firmware_process: Mapping[str, Any] | None = _key(
        "a firmware child's own metrics (`FirmwareRoleMetrics`)", default=None
    )
    firmware_process_cpu_percent: float | None = _key(
        "the firmware child's CPU, % of a core", default=None
    )
    faults: FaultsReport | None = _key("--fault: what was injected and detected", default=None)
    live: Mapping[str, Any] | None = _key("--live, --plotjuggler: what they sent", default=None)
    xcp: XcpReport | None = _key("--calibrate, --daq: the rig's XCP master's work", default=None)
    interrupted: bool = _key("a signal ended the run")
    stop_latency_ms: float | None = _key("signal to loops ended, ms (None: no signal)")
    error: str | None = _key("why the run did not complete", default=None)
    theta_settle_s: float | None = _key("both thetas in the checks' band from then on, s")
    u_abs_max: float = _key("largest |torque|, N m")
    phi_abs_final: float = _key("the larger |deflection| at the end, rad")
    fault_reaction_ticks: int | None = _key("the slowest watchdog reaction to an outage")
    scenario: Mapping[str, Any] = _key("the effective scenario, as a TOML document")
    verdict: Mapping[str, Any] | None = _key(
        "every check, measured against wanted (rig.analysis.verdict.evaluate)", default=None
    )


@_record
class FirmwareRoleMetrics:
    """A firmware-only run's metrics (``--role firmware``, and the firmware child)."""

    role: str = _key("firmware")
    ended: str = _key("why it ended: stop, done, idle, interrupted, no plant or error")
    wall_s: float | None = _key("wall time, s", default=None)
    bitrate: int | None = _key("bit/s", default=None)
    bus_kwargs: Mapping[str, Any] | None = _key("the driver's options", default=None)
    frames_tx: int | None = _key("frames sent", default=None)
    frames_rx: int | None = _key("frames received", default=None)
    firmware: FirmwareMetrics | None = _key("the firmware's counters", default=None)
    firmware_schedule: ScheduleStats | None = _key("its schedule (real time)", default=None)
    cpu_us_per_tick_firmware: float | None = _key("CPU per tick, us", default=None)
    spin_us: int | None = _key("--spin-us (real time)", default=None)
    process_cpu_percent: float | None = _key("this process's CPU, % of a core", default=None)
    stop_latency_ms: float | None = _key("signal to loops ended, ms (None: no signal)")
    interrupted: bool = _key("a signal ended the run")
    faults: FaultsReport | None = _key("--fault: what was injected", default=None)
    live: Mapping[str, Any] | None = _key("--live: what it sent", default=None)


# The records, in the order the docs list them.
RECORDS = (
    PlantMetrics, TraceFigures, FirmwareMetrics, Rejected, PlantRx, ScheduleStats,
    FaultsReport, FaultCount, OutageWindow, FirmwareRoleMetrics, XcpReport,
)  # fmt: skip


_LAYOUTS: dict[type, tuple[tuple[str, bool, bool], ...]] = {}


def _layout(cls: type) -> tuple[tuple[str, bool, bool], ...]:
    """A record's fields as (name, optional, flat), once per type (snapshots are hot)."""
    if cls not in _LAYOUTS:
        _LAYOUTS[cls] = tuple(
            (f.name, f.metadata["optional"], f.metadata["flat"]) for f in dataclasses.fields(cls)
        )
    return _LAYOUTS[cls]


def as_json(record: Any) -> dict[str, Any]:
    """The JSON document of a record: optional fields left out when None, flat ones
    spread into it, records and tuples of records turned into dicts and lists."""
    out: dict[str, Any] = {}
    for name, optional, flat in _layout(type(record)):
        v = getattr(record, name)
        if flat:
            if v is not None:
                out.update(as_json(v))
        elif not (optional and v is None):
            out[name] = _json_value(v)
    return out


def _json_value(v: Any) -> Any:
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return as_json(v)
    if isinstance(v, tuple):
        return [_json_value(x) for x in v]
    if isinstance(v, Mapping):
        return dict(v)
    return v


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
    ("cpu_us_per_tick_plant_outputs", "  + its outputs, us"),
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


def print_summary(m: Mapping[str, Any]) -> None:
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


def verdict_lines(verdict: Mapping[str, Any]) -> list[str]:
    """The verdict as lines: a heading, then each check, measured against wanted
    (none without checks)."""
    from rig.analysis.verdict import describe

    checks = verdict["checks"]
    if not checks:
        return []
    word = "PASS" if verdict["passed"] else "FAIL"
    failed = sum(not c["passed"] for c in checks)
    skipped = sum(bool(c.get("skipped")) for c in checks)
    skip = f", {skipped} skipped" if skipped else ""
    lines = [f"verdict: {word} ({failed} of {len(checks)} checks failed{skip})"]
    for c in checks:
        mark = "skip" if c.get("skipped") else "ok  " if c["passed"] else "FAIL"
        lines.append(f"  {mark} {describe(c)}")
    return lines


def print_verdict(verdict: Mapping[str, Any]) -> None:
    """The verdict under the summary: each check, measured against wanted."""
    lines = verdict_lines(verdict)
    if not lines:
        return
    print("\n".join(lines))
    sys.stdout.flush()
