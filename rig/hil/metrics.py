"""What a run measured: the metrics document as typed records, and its printed summary.

Each record is a frozen dataclass whose field names are the metrics JSON's keys; a
section of the JSON (``firmware``, ``plant_rx``, ``faults``, ...) is a record of its
own. `as_json` turns a record into the JSON document: a field marked *optional* is
left out when it is None (a real-time figure in lock-step, a section a run does not
have), and the trace's figures (`TraceFigures`) sit at the top level, as they always
have. `rig.hil.measure` builds the records from a run's objects, once at the end (and
as a snapshot while it goes); ``python -m tools.metrics_doc`` writes their table into
``docs/api/metrics.rst``.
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
from typing import Any


def _doc(text: str, optional: bool = False, flat: bool = False) -> dict[str, Any]:
    """A field's metadata: its documentation; ``optional``: None leaves the key out;
    ``flat``: its record's fields sit in this one's JSON."""
    return {"doc": text, "optional": optional, "flat": flat}


@dataclass(frozen=True, kw_only=True)
class Rejected:
    """``firmware.rejected``: the sensor frames the firmware refused, by reason."""

    bad_crc: int = field(metadata=_doc("CRC-8 wrong"))
    out_of_range: int = field(metadata=_doc("a value outside its physical range"))
    stale_counter: int = field(metadata=_doc("alive counter repeated or behind"))
    wrong_id: int = field(metadata=_doc("an ID the firmware does not consume"))
    wrong_length: int = field(metadata=_doc("DLC not 8"))


@dataclass(frozen=True, kw_only=True)
class FirmwareMetrics:
    """``firmware``: the firmware model's own counters at the end of the run."""

    state: str = field(metadata=_doc("supervisor state: INIT, RUN or FAULT"))
    fault_code: str = field(metadata=_doc("why it is in FAULT (NONE otherwise)"))
    rx_ok: int = field(metadata=_doc("sensor frames accepted"))
    rejected: Rejected = field(metadata=_doc("sensor frames refused, by reason"))
    lost_frames: int = field(metadata=_doc("sensor frames lost, from alive-counter jumps"))
    watchdog_trips: int = field(metadata=_doc("entries into FAULT"))
    ticks: int = field(metadata=_doc("firmware ticks run"))
    output_saturations: int = field(metadata=_doc("ticks whose torque the controller saturated"))


@dataclass(frozen=True, kw_only=True)
class PlantRx:
    """``plant_rx``: every frame the plant received, by what it did with it."""

    ok: int = field(metadata=_doc("valid torque frames taken"))
    not_for_plant: int = field(metadata=_doc("other traffic (sensors, status): ignored"))
    wrong_length: int = field(metadata=_doc("torque frames with DLC not 8"))
    bad_crc: int = field(metadata=_doc("torque frames with a wrong CRC-8"))
    stale: int = field(metadata=_doc("torque frames repeated or behind the alive counter"))
    error_frame: int = field(metadata=_doc("bus error frames"))
    remote_frame: int = field(metadata=_doc("remote frames"))
    wrong_tick: int = field(metadata=_doc("lock-step: valid torque frames answering another tick"))


@dataclass(frozen=True, kw_only=True)
class ScheduleStats:
    """``plant_schedule``, ``firmware_schedule``: one real-time schedule's timing."""

    lateness_us_p50: float = field(metadata=_doc("median lateness of a wake-up, us"))
    lateness_us_p99: float = field(metadata=_doc("p99 lateness, us"))
    lateness_us_max: float = field(metadata=_doc("largest lateness, us"))
    deadline_misses: int = field(metadata=_doc("wake-ups later than the deadline-miss threshold"))
    overruns: int = field(metadata=_doc("deadlines a full period past when the tick began"))
    skipped_ticks: int = field(metadata=_doc("deadlines dropped (the firmware's timer skips)"))


@dataclass(frozen=True, kw_only=True)
class FaultCount:
    """``faults.<kind>``: one kind of fault, injected and detected."""

    injected: int = field(metadata=_doc("frames the fault hit"))
    injected_e2e: int = field(metadata=_doc("of them, E2E-protected frames (the detectable ones)"))
    detected: int | None = field(
        metadata=_doc("what the receivers' counters caught (None: no counter)")
    )


@dataclass(frozen=True, kw_only=True)
class OutageWindow:
    """``faults.outage_windows[]``: one outage and the watchdog's answer to it."""

    start_tick: int = field(metadata=_doc("first tick without frames"))
    ticks: int = field(metadata=_doc("length, ticks"))
    tripped: bool = field(metadata=_doc("the watchdog tripped within the window and its timeout"))
    reaction_ticks: int | None = field(
        metadata=_doc("ticks from the first without frames to the trip")
    )
    recovered_after_end_ticks: int | None = field(
        metadata=_doc("ticks from the window's end to RUN")
    )


@dataclass(frozen=True, kw_only=True)
class FaultsReport:
    """``faults``: the run's ``--fault`` spec and what each kind did."""

    spec: str = field(metadata=_doc("the fault spec, normalised"))
    in_flight: int = field(metadata=_doc("frames still held (delayed, reordered) at the end"))
    drop: FaultCount = field(metadata=_doc("frames dropped"))
    duplicate: FaultCount = field(metadata=_doc("frames sent twice"))
    corrupt: FaultCount = field(metadata=_doc("frames with a bit flipped"))
    delay: FaultCount = field(metadata=_doc("frames held back"))
    reorder: FaultCount = field(metadata=_doc("frames swapped with the next"))
    outage: FaultCount = field(metadata=_doc("frames swallowed by outage windows"))
    babble: FaultCount = field(metadata=_doc("frames a babbling node sent"))
    outage_windows: tuple[OutageWindow, ...] | None = field(
        default=None, metadata=_doc("per outage (lock-step, one process)", optional=True)
    )


@dataclass(frozen=True, kw_only=True)
class TraceFigures:
    """The trace's figures (`rig.analysis.trace.RunningMetrics`), at the JSON's top level;
    none before the first row."""

    theta1_final: float = field(metadata=_doc("theta1 at the end, rad"))
    theta2_final: float = field(metadata=_doc("theta2 at the end, rad"))
    phi_abs_max: float = field(metadata=_doc("largest |deflection|, rad"))
    theta1_mean: float = field(metadata=_doc("mean theta1, rad"))
    theta2_mean: float = field(metadata=_doc("mean theta2, rad"))
    u1_mean: float = field(metadata=_doc("mean torque 1, N m"))
    u2_mean: float = field(metadata=_doc("mean torque 2, N m"))
    phi1_mean: float = field(metadata=_doc("mean deflection 1, rad"))
    phi2_mean: float = field(metadata=_doc("mean deflection 2, rad"))
    theta1_dot_final: float = field(metadata=_doc("theta1 rate at the end, rad/s"))
    theta2_dot_final: float = field(metadata=_doc("theta2 rate at the end, rad/s"))
    theta1_peak_rad: float = field(
        metadata=_doc("link 1: largest |theta| on the first excursion's side")
    )
    theta1_overshoot_rad: float = field(metadata=_doc("link 1: largest |theta| on the other side"))
    theta1_overshoot_percent: float = field(metadata=_doc("link 1: overshoot, % of the peak"))
    theta1_settling_s: float | None = field(
        metadata=_doc("link 1: time into its band for good (None: never)")
    )
    theta1_settling_band_rad: float = field(metadata=_doc("link 1: that band, rad"))
    s1_abs_integral: float = field(metadata=_doc("link 1: integral of |s| dt"))
    u1_sign_changes: int = field(metadata=_doc("link 1: torque sign changes"))
    u1_sign_changes_per_s: float = field(metadata=_doc("link 1: ... per second"))
    u1_saturated_s: float = field(metadata=_doc("link 1: time at the torque limit, s"))
    theta2_peak_rad: float = field(
        metadata=_doc("link 2: largest |theta| on the first excursion's side")
    )
    theta2_overshoot_rad: float = field(metadata=_doc("link 2: largest |theta| on the other side"))
    theta2_overshoot_percent: float = field(metadata=_doc("link 2: overshoot, % of the peak"))
    theta2_settling_s: float | None = field(
        metadata=_doc("link 2: time into its band for good (None: never)")
    )
    theta2_settling_band_rad: float = field(metadata=_doc("link 2: that band, rad"))
    s2_abs_integral: float = field(metadata=_doc("link 2: integral of |s| dt"))
    u2_sign_changes: int = field(metadata=_doc("link 2: torque sign changes"))
    u2_sign_changes_per_s: float = field(metadata=_doc("link 2: ... per second"))
    u2_saturated_s: float = field(metadata=_doc("link 2: time at the torque limit, s"))


# The trace's metrics that a rig run reports beside its own.
TRACE_KEYS = tuple(f.name for f in dataclasses.fields(TraceFigures))


@dataclass(frozen=True, kw_only=True)
class XcpReport:
    """What the rig's XCP master did (``--calibrate``, ``--daq``)."""

    ctos: int = field(metadata=_doc("commands sent, each answered"))
    commits: int = field(metadata=_doc("gain sets downloaded and committed"))
    daq_dtos_per_tick: int = field(metadata=_doc("DTOs the DAQ list sends a tick (0: no DAQ)"))
    daq_ticks: int = field(metadata=_doc("ticks the DAQ list ran for: the samples expected"))
    daq_samples: int = field(metadata=_doc("complete samples received (written to --daq)"))
    daq_dtos: int = field(metadata=_doc("DTOs received"))
    daq_broken: int = field(metadata=_doc("samples begun but missing a DTO"))
    daq_bus_load_percent: float = field(
        metadata=_doc("the DAQ list's worst-case load at --bitrate, %")
    )
    close_error: str | None = field(
        default=None,
        metadata=_doc("real time: the command at the end left unanswered", optional=True),
    )


@dataclass(frozen=True, kw_only=True)
class PlantSnapshot:
    """A plant-side run's metrics while it goes (rewritten every FLUSH_TICKS ticks):
    counters and trace figures, no percentiles (their histograms cost a deadline)."""

    mode: str = field(metadata=_doc("lockstep or realtime"))
    role: str = field(metadata=_doc("both or plant"))
    interface: str = field(metadata=_doc("python-can interface"))
    channel: str = field(metadata=_doc("bus channel"))
    bitrate: int = field(metadata=_doc("bit/s"))
    bus_kwargs: Mapping[str, Any] = field(metadata=_doc("the driver's options (--bus-kwarg)"))
    duration_s: float = field(metadata=_doc("the run's planned length, s"))
    ticks: int = field(metadata=_doc("plant ticks run"))
    wall_s: float = field(metadata=_doc("wall time, s"))
    realtime_factor: float = field(metadata=_doc("simulated time over wall time"))
    frames_tx: int = field(metadata=_doc("frames sent, both nodes"))
    frames_rx: int = field(metadata=_doc("frames received, both nodes"))
    e2e_errors: int = field(
        metadata=_doc("CRC, alive-counter and wrong-tick rejects at both receivers")
    )
    lost_frames: int = field(
        metadata=_doc("frames lost (alive-counter jumps) plus unanswered ticks")
    )
    unanswered_ticks: int = field(
        metadata=_doc("lock-step against a firmware elsewhere: ticks never answered")
    )
    logged_frames: int = field(metadata=_doc("frames written to --log"))
    driver_off_ticks: int = field(metadata=_doc("ticks at zero torque by the plant's watchdog"))
    torque_clamped_ticks: int = field(
        metadata=_doc("ticks whose torque the actuator limit clamped")
    )
    fault_flag_ticks: int = field(metadata=_doc("ticks at zero torque by the frame's fault flag"))
    late_answer_ticks: int = field(
        metadata=_doc("ticks whose torque answered an older tick than the last")
    )
    late_answer_run_max: int = field(metadata=_doc("the longest run of such ticks"))
    sensor_saturated_frames: int = field(metadata=_doc("sensor values clipped to their range"))
    no_fresh_torque_ticks: int = field(
        metadata=_doc(
            "ticks stepped without a fresh torque answering that tick (or, real time, the one "
            "before): dropped, lost, late or never sent"
        )
    )
    firmware_reached_run: bool = field(metadata=_doc("a FwStatus reported the firmware in RUN"))
    firmware_fault_reports: int = field(
        metadata=_doc(
            "FwStatus reports of the firmware entering FAULT (check no_fault measures it when "
            "the firmware runs elsewhere and firmware.watchdog_trips is not in the run)"
        )
    )
    firmware_ran: float = field(
        metadata=_doc(
            "share of the ticks stepped with a fresh torque; 0 when the firmware never "
            "reported RUN (check firmware_ran)"
        )
    )
    deadline_misses: int = field(
        metadata=_doc("wake-ups late by the deadline-miss threshold, both nodes")
    )
    overruns: int = field(metadata=_doc("deadlines a full period past, both nodes"))
    lateness_us_max: float = field(metadata=_doc("largest wake-up lateness, us"))
    bus_load_percent: float = field(metadata=_doc("this traffic's load on a bus at --bitrate, %"))
    bus_load_dbc_percent: float = field(metadata=_doc("the DBC's worst-case load at --bitrate, %"))
    plant_rx: PlantRx = field(
        metadata=_doc("the plant's received frames, by what it did with them")
    )
    firmware: FirmwareMetrics | None = field(
        default=None, metadata=_doc("the firmware's counters", optional=True)
    )
    trace: TraceFigures | None = field(
        default=None, metadata=_doc("the trace's figures, at the top level", flat=True)
    )


@dataclass(frozen=True, kw_only=True)
class PlantMetrics(PlantSnapshot):
    """A plant-side run's metrics (``rig.run``, ``--role plant``), at its end."""

    lateness_us_p50: float = field(metadata=_doc("median wake-up lateness, us (real time)"))
    lateness_us_p99: float = field(metadata=_doc("p99 wake-up lateness, us (real time)"))
    latency_us_p50: float = field(
        metadata=_doc("median latency, sensor frames out to torque in, us")
    )
    latency_us_p99: float = field(metadata=_doc("p99 latency, us"))
    plant_schedule: ScheduleStats | None = field(
        default=None, metadata=_doc("the plant's schedule", optional=True)
    )
    cpu_us_per_tick_plant: float | None = field(
        default=None, metadata=_doc("plant CPU per tick, us", optional=True)
    )
    cpu_us_per_tick_plant_outputs: float | None = field(
        default=None, metadata=_doc("the outputs' CPU per tick, us", optional=True)
    )
    firmware_schedule: ScheduleStats | None = field(
        default=None, metadata=_doc("the firmware's schedule", optional=True)
    )
    cpu_us_per_tick_firmware: float | None = field(
        default=None, metadata=_doc("firmware CPU per tick, us", optional=True)
    )
    spin_us: int | None = field(default=None, metadata=_doc("--spin-us (real time)", optional=True))
    process_cpu_percent: float | None = field(
        default=None, metadata=_doc("this process's CPU, % of a core", optional=True)
    )
    firmware_process: Mapping[str, Any] | None = field(
        default=None,
        metadata=_doc("a firmware child's own metrics (`FirmwareRoleMetrics`)", optional=True),
    )
    firmware_process_cpu_percent: float | None = field(
        default=None, metadata=_doc("the firmware child's CPU, % of a core", optional=True)
    )
    faults: FaultsReport | None = field(
        default=None, metadata=_doc("--fault: what was injected and detected", optional=True)
    )
    live: Mapping[str, Any] | None = field(
        default=None, metadata=_doc("--live, --plotjuggler: what they sent", optional=True)
    )
    xcp: XcpReport | None = field(
        default=None,
        metadata=_doc("--calibrate, --daq: the rig's XCP master's work", optional=True),
    )
    interrupted: bool = field(metadata=_doc("a signal ended the run"))
    stop_latency_ms: float | None = field(
        metadata=_doc("signal to loops ended, ms (None: no signal)")
    )
    error: str | None = field(
        default=None, metadata=_doc("why the run did not complete", optional=True)
    )
    theta_settle_s: float | None = field(
        metadata=_doc("both thetas in the checks' band from then on, s")
    )
    u_abs_max: float = field(metadata=_doc("largest |torque|, N m"))
    phi_abs_final: float = field(metadata=_doc("the larger |deflection| at the end, rad"))
    fault_reaction_ticks: int | None = field(
        metadata=_doc("the slowest watchdog reaction to an outage")
    )
    scenario: Mapping[str, Any] = field(metadata=_doc("the effective scenario, as a TOML document"))
    verdict: Mapping[str, Any] | None = field(
        default=None,
        metadata=_doc(
            "every check, measured against wanted (rig.analysis.verdict.evaluate)", optional=True
        ),
    )


@dataclass(frozen=True, kw_only=True)
class FirmwareRoleMetrics:
    """A firmware-only run's metrics (``--role firmware``, and the firmware child)."""

    role: str = field(metadata=_doc("firmware"))
    ended: str = field(
        metadata=_doc("why it ended: stop, done, idle, interrupted, no plant or error")
    )
    wall_s: float | None = field(default=None, metadata=_doc("wall time, s", optional=True))
    bitrate: int | None = field(default=None, metadata=_doc("bit/s", optional=True))
    bus_kwargs: Mapping[str, Any] | None = field(
        default=None, metadata=_doc("the driver's options", optional=True)
    )
    frames_tx: int | None = field(default=None, metadata=_doc("frames sent", optional=True))
    frames_rx: int | None = field(default=None, metadata=_doc("frames received", optional=True))
    firmware: FirmwareMetrics | None = field(
        default=None, metadata=_doc("the firmware's counters", optional=True)
    )
    firmware_schedule: ScheduleStats | None = field(
        default=None, metadata=_doc("its schedule (real time)", optional=True)
    )
    cpu_us_per_tick_firmware: float | None = field(
        default=None, metadata=_doc("CPU per tick, us", optional=True)
    )
    spin_us: int | None = field(default=None, metadata=_doc("--spin-us (real time)", optional=True))
    process_cpu_percent: float | None = field(
        default=None, metadata=_doc("this process's CPU, % of a core", optional=True)
    )
    stop_latency_ms: float | None = field(
        metadata=_doc("signal to loops ended, ms (None: no signal)")
    )
    interrupted: bool = field(metadata=_doc("a signal ended the run"))
    faults: FaultsReport | None = field(
        default=None, metadata=_doc("--fault: what was injected", optional=True)
    )
    live: Mapping[str, Any] | None = field(
        default=None, metadata=_doc("--live: what it sent", optional=True)
    )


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
