"""Expectations on a run's metrics and the verdict they give.

An expectation is ``NAME OP NUMBER`` (``theta1_final < 0.02``, OP one of
``< <= > >= == !=``), NAME a metric of the metrics JSON (a dotted path reaches into
a section: ``firmware.watchdog_trips``). The built-in checks a HIL engineer asks
first (`Checks`: the firmware ran the plant, no FAULT or a FAULT within N ticks,
settling of theta into a band, max |phi|, max |u|, deadline misses, latency p99, E2E
errors) are expectations too, turned on by the scenario that wants them. `evaluate`
gives every check its measured and wanted values; `junit_xml` writes them as JUnit XML
for CI servers.

`SettleWatch` is the row sink that measures what the rig's running metrics do not:
the settling time of theta into the band, max |u|; it is fed one trace row at a time
(memory does not grow with the run) by the rig and by ``rig.simulate`` alike.

Nothing here opens a file or knows what time it is.
"""

__all__ = [
    "OPERATORS",
    "RUN_METRICS",
    "SETTLE_BAND_RAD",
    "SIMULATE_METRICS",
    "TIMING_CHECKS",
    "Checks",
    "Expectation",
    "ExpectationError",
    "SettleWatch",
    "evaluate",
    "failures",
    "finite_number",
    "junit_xml",
    "parse_expectation",
]

import difflib
import math
import operator
import re
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from firmware_model.formats import U_LSB_NM

OPERATORS: dict[str, Callable[[float, float], bool]] = {
    "<=": operator.le,
    ">=": operator.ge,
    "==": operator.eq,
    "!=": operator.ne,
    "<": operator.lt,
    ">": operator.gt,
}
SETTLE_BAND_RAD = 0.02  # theta_settle_s's band when no scenario gives one, rad
# The checks on real-time timing: a run without a scenario leaves these of paper's out
# (the control checks hold on a busy host; its deadlines need not).
TIMING_CHECKS = ("deadline_misses", "latency_us_p99")
# A check that a firmware which never ran would pass (no trips): it fails then, with this.
NEVER_RAN = "the firmware never reported RUN"
_EXPR = re.compile(r"\s*([A-Za-z_][A-Za-z0-9_.]*)\s*(<=|>=|==|!=|<|>)\s*(\S+)\s*")

# rig.analysis.control_metrics' per-link figures, in rig.run's and rig.simulate's metrics.
_CONTROL = tuple(
    name.format(i=i)
    for i in (1, 2)
    for name in (
        "theta{i}_settling_s", "theta{i}_settling_band_rad", "theta{i}_peak_rad",
        "theta{i}_overshoot_rad", "theta{i}_overshoot_percent", "s{i}_abs_integral",
        "u{i}_sign_changes", "u{i}_sign_changes_per_s", "u{i}_saturated_s",
    )
)  # fmt: skip
# What the verdict measures itself (SettleWatch, and the fault report's reaction).
VERDICT_METRICS = ("theta_settle_s", "u_abs_max", "phi_abs_final", "fault_reaction_ticks")
_FIRMWARE = (
    "lost_frames", "output_saturations", "rx_ok", "ticks", "watchdog_trips",
    "rejected.bad_crc", "rejected.out_of_range", "rejected.stale_counter", "rejected.wrong_id",
    "rejected.wrong_length",
)  # fmt: skip
_PLANT_RX = (
    "bad_crc", "error_frame", "not_for_plant", "ok", "remote_frame", "stale", "wrong_length",
    "wrong_tick",
)  # fmt: skip
_SCHEDULE = (
    "deadline_misses", "overruns", "lateness_us_max", "lateness_us_p50", "lateness_us_p99",
    "skipped_ticks",
)  # fmt: skip
_FAULT_KINDS = ("drop", "duplicate", "corrupt", "delay", "reorder", "outage", "babble")
_DETECTED = ("drop", "duplicate", "corrupt", "outage", "babble")  # delay, reorder: no counter
# The numeric metrics of a rig.run (plant side) metrics JSON; tests/rig/analysis/
# test_verdict.py checks this list against the metrics of real runs.
RUN_METRICS = (
    "bitrate", "bus_load_dbc_percent", "bus_load_percent", "deadline_misses",
    "driver_off_ticks", "duration_s", "e2e_errors", "fault_flag_ticks", "firmware_fault_reports",
    "firmware_ran",
    "frames_rx", "frames_tx", "late_answer_run_max", "late_answer_ticks", "latency_us_p50",
    "latency_us_p99", "lateness_us_max", "lateness_us_p50", "lateness_us_p99", "logged_frames",
    "lost_frames", "no_fresh_torque_ticks", "overruns", "phi1_mean", "phi2_mean", "phi_abs_max",
    "realtime_factor", "sensor_saturated_frames", "theta1_dot_final", "theta1_final",
    "theta1_mean", "theta2_dot_final", "theta2_final", "theta2_mean", "ticks",
    "torque_clamped_ticks", "u1_mean", "u2_mean", "unanswered_ticks", "wall_s",
    # real time only
    "cpu_us_per_tick_plant", "cpu_us_per_tick_plant_outputs", "cpu_us_per_tick_firmware",
    "process_cpu_percent", "spin_us",
    *(f"plant_schedule.{k}" for k in _SCHEDULE), *(f"firmware_schedule.{k}" for k in _SCHEDULE),
    *(f"firmware.{k}" for k in _FIRMWARE), *(f"plant_rx.{k}" for k in _PLANT_RX),
    *(f"faults.{k}.injected" for k in _FAULT_KINDS),
    *(f"faults.{k}.detected" for k in _DETECTED),
    *VERDICT_METRICS, *_CONTROL,
)  # fmt: skip
# rig.simulate's (rig.analysis.trace.metrics, one run).
SIMULATE_METRICS = (
    "ticks", "duration_s", "theta1_mean", "theta2_mean", "u1_mean", "u2_mean", "phi1_mean",
    "phi2_mean", "theta1_final", "theta2_final", "theta1_dot_final", "theta2_dot_final",
    "phi1_final", "phi2_final", "u1_final", "u2_final", "phi_abs_max", "u_abs_max",
    "output_saturations", "sensor_saturations", "theta_settle_s", "phi_abs_final", *_CONTROL,
)  # fmt: skip


class ExpectationError(ValueError):
    """An expectation that cannot be checked; the message names it and the fix."""


@dataclass(frozen=True)
class Expectation:
    """``metric op wanted``, as parsed from its text (``written``, kept for the reports)."""

    metric: str
    op: str
    wanted: float
    written: str = field(default="", compare=False)
    # Fails, whatever it measures, unless the plant saw the firmware in RUN.
    needs_run: bool = field(default=False, compare=False)
    # Measured in its place when the run has no `metric`: a firmware on a board or in
    # another rig process has no counters in the plant's document.
    instead: str = field(default="", compare=False)

    @property
    def text(self) -> str:
        if self.written:
            return self.written
        w = self.wanted
        number = str(int(w)) if w.is_integer() and abs(w) < 1e15 else repr(w)
        return f"{self.metric} {self.op} {number}"


def finite_number(text: str) -> float:
    """``text`` as a finite float; a ValueError says "is not a number" or "is not a finite
    number" (the caller names what it is). Also `rig.hil.calibrate_spec`'s values."""
    try:
        v = float(text)
    except ValueError:
        raise ValueError("is not a number") from None
    if not math.isfinite(v):
        raise ValueError("is not a finite number")
    return v


def parse_expectation(text: str, known: Sequence[str]) -> Expectation:
    """Read ``NAME OP NUMBER``; NAME must be one of ``known`` (the entry's metrics).

    Raises ExpectationError naming the problem: a bad form, a number that is not one,
    or an unknown metric with the close names listed.
    """
    m = _EXPR.fullmatch(text)
    if m is None:
        raise ExpectationError(
            f"expectation {text!r}: write NAME OP NUMBER, OP one of < <= > >= == !=, "
            "e.g. 'theta1_final < 0.02'"
        )
    name, op, number = m.groups()
    try:
        wanted = finite_number(number)
    except ValueError as e:
        raise ExpectationError(f"expectation {text!r}: {number!r} {e}") from None
    if name not in known:
        close = difflib.get_close_matches(name, known, n=5, cutoff=0.5)
        hint = f"close names: {', '.join(close)}" if close else "see docs/api/metrics.rst"
        raise ExpectationError(f"expectation {text!r}: unknown metric {name!r}; {hint}")
    return Expectation(name, op, wanted, " ".join(text.split()))


def _built_in(default: Any, help: str, valid: str = "", any_value: str = "") -> Any:
    """A built-in check's field: its meaning and what it accepts, for the settings'
    docs page (`rig.hil.settings`; a check that is off, None or False, is left out of
    the printed scenario); `Checks` checks the values itself."""
    meta = {"help": help, "valid": valid, "any_value": any_value, "omit": (False,)}
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class Checks:
    """The built-in checks a scenario turns on (None: off).

    Attributes
    ----------
    firmware_ran : float or None
        The firmware reported RUN and the plant stepped with a fresh torque at this
        share of the ticks, at least (``firmware_ran``, 0 to 1).
    no_fault : bool
        The firmware reached RUN and never entered FAULT (``firmware.watchdog_trips == 0``).
    fault_within_ticks : int or None
        A FAULT is expected: the watchdog trips within this many ticks of the first
        tick without frames (``fault_reaction_ticks``; lock-step in one process).
    settle_time_s, settle_band_rad : float or None
        |theta1| and |theta2| enter the band (rad) by this time (s) and stay in it.
    phi_abs_max, u_abs_max : float or None
        Largest |deflection| (rad) and |torque| (N m) allowed.
    deadline_misses, e2e_errors : int or None
        Most deadline misses and E2E errors allowed.
    latency_us_p99 : float or None
        Largest p99 latency, sensor frames out to torque in, us.
    """

    firmware_ran: float | None = _built_in(
        None, "the firmware reached RUN and the plant applied a fresh torque from it at "
        "this share of the ticks at least", "a share in (0, 1]",
    )  # fmt: skip
    no_fault: bool = _built_in(
        False, "the firmware never entered FAULT (watchdog_trips == 0)",
        any_value="true or false: the check is on or off",
    )  # fmt: skip
    fault_within_ticks: int | None = _built_in(
        None, "a FAULT is expected: the watchdog trips within this many ticks of the first "
        "tick without frames (lock-step in one process)", ">= 0",
    )  # fmt: skip
    settle_time_s: float | None = _built_in(
        None, "|theta1| and |theta2| enter the band by this time, s, and stay in it "
        "(needs settle_band_rad)", "> 0",
    )  # fmt: skip
    settle_band_rad: float | None = _built_in(None, "the settling band, rad", "> 0")
    phi_abs_max: float | None = _built_in(None, "largest |deflection| allowed, rad", "> 0")
    u_abs_max: float | None = _built_in(None, "largest |torque| allowed, N m", "> 0")
    deadline_misses: int | None = _built_in(None, "most deadline misses allowed", ">= 0")
    latency_us_p99: float | None = _built_in(
        None, "largest p99 latency, sensor frames out to torque in, us", ">= 0"
    )
    e2e_errors: int | None = _built_in(None, "most E2E errors allowed", ">= 0")

    def __post_init__(self) -> None:
        if self.no_fault and self.fault_within_ticks is not None:
            raise ExpectationError(
                "expect: no_fault and fault_within_ticks contradict each other; keep one"
            )
        if self.settle_time_s is not None and self.settle_band_rad is None:
            raise ExpectationError("expect: settle_time_s needs settle_band_rad (rad)")
        for name in ("settle_time_s", "settle_band_rad", "phi_abs_max", "u_abs_max"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ExpectationError(f"expect.{name} = {v!r}: must be a number > 0")
        for name in ("fault_within_ticks", "deadline_misses", "e2e_errors", "latency_us_p99"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ExpectationError(f"expect.{name} = {v!r}: must be a number >= 0")
        v = self.firmware_ran
        if v is not None and not (math.isfinite(v) and 0 < v <= 1):
            raise ExpectationError(f"expect.firmware_ran = {v!r}: must be a share in (0, 1]")

    @property
    def band_rad(self) -> float:
        return SETTLE_BAND_RAD if self.settle_band_rad is None else self.settle_band_rad

    def expectations(self) -> list[Expectation]:
        """The checks that are on, as expectations, in a fixed order."""
        out = []
        if self.firmware_ran is not None:
            out.append(Expectation("firmware_ran", ">=", self.firmware_ran))
        if self.no_fault:
            out.append(Expectation(
                "firmware.watchdog_trips", "==", 0.0, needs_run=True,
                instead="firmware_fault_reports",
            ))  # fmt: skip
        if self.fault_within_ticks is not None:
            out.append(Expectation("fault_reaction_ticks", "<=", float(self.fault_within_ticks)))
        if self.settle_time_s is not None:
            out.append(Expectation("theta_settle_s", "<=", self.settle_time_s))
        limits = (
            ("phi_abs_max", self.phi_abs_max),
            ("u_abs_max", self.u_abs_max),
            ("deadline_misses", self.deadline_misses),
            ("latency_us_p99", self.latency_us_p99),
            ("e2e_errors", self.e2e_errors),
        )
        out += [Expectation(name, "<=", float(v)) for name, v in limits if v is not None]
        return out


class SettleWatch:
    """Row sink (``row(x, raw)``, like the rig's outputs): the last tick at which |theta1|
    or |theta2| was outside the band, the largest |u| and the last row's |phi|.

    Parameters
    ----------
    band_rad : float
        The settling band of theta, rad.
    dt : float
        Tick, s.
    """

    def __init__(self, band_rad: float, dt: float) -> None:
        self.band = band_rad
        self.dt = dt
        self.ticks = 0
        self.last_out = -1  # the last row outside the band (-1: none yet)
        self.u_abs_max = 0.0
        self.phi_abs_final = 0.0

    def row(self, x: Sequence[float], raw: Sequence[int]) -> None:
        """A rig row: the state and the raw sensors and torques (u at raw[6:8])."""
        self.add(x, (raw[6] * U_LSB_NM, raw[7] * U_LSB_NM))

    def add(self, x: Sequence[float], u: Sequence[float]) -> None:
        """A row as state and torque in N m (``rig.simulate``'s trace)."""
        if not (abs(x[0]) <= self.band and abs(x[4]) <= self.band):  # nan counts as out
            self.last_out = self.ticks
        self.u_abs_max = max(self.u_abs_max, abs(u[0]), abs(u[1]))
        self.phi_abs_final = max(abs(x[2]), abs(x[6]))
        self.ticks += 1

    def rows(
        self,
        xs: Sequence[Sequence[float]],
        raws: Sequence[Sequence[int]],
        x: np.ndarray,
        u: np.ndarray,
    ) -> None:
        """A block of rig rows (`rig.hil.recorder.RowSink`): `add_rows`."""
        self.add_rows(x, u)

    def add_rows(self, x: np.ndarray, u: np.ndarray) -> None:
        """`add` of each row of a block (x: (n, 8), u: (n, 2), N m), with numpy: the same
        state after it."""
        k = len(x)
        if not k:
            return
        inside = (np.abs(x[:, 0]) <= self.band) & (np.abs(x[:, 4]) <= self.band)
        outside = np.flatnonzero(~inside)  # nan counts as out
        if outside.size:
            self.last_out = self.ticks + int(outside[-1])
        # max() keeps its first argument against a nan: fmax, which skips a nan, does too
        self.u_abs_max = float(np.fmax.reduce(np.abs(u).ravel(), initial=self.u_abs_max))
        last = x[-1].tolist()
        self.phi_abs_final = max(abs(last[2]), abs(last[6]))
        self.ticks += k

    def values(self) -> dict[str, float | None]:
        """``theta_settle_s``: from then on theta stays in the band (None: it is outside at
        the end of the run, or no row came); ``u_abs_max``, N m; ``phi_abs_final``, the
        larger |deflection| at the end, rad."""
        settled = self.ticks > 0 and self.last_out < self.ticks - 1
        return {
            "theta_settle_s": (self.last_out + 1) * self.dt if settled else None,
            "u_abs_max": self.u_abs_max,
            "phi_abs_final": self.phi_abs_final,
        }


def fault_reaction_ticks(m: Mapping[str, Any]) -> int | None:
    """The slowest watchdog reaction over the run's outages (None: none tripped, or the
    run has no outage report: outages are reported in lock-step, one process)."""
    windows = (m.get("faults") or {}).get("outage_windows") or []
    reactions = [w["reaction_ticks"] for w in windows]
    if not reactions or None in reactions:
        return None
    return int(max(reactions))


def _lookup(m: Mapping[str, Any], path: str) -> tuple[bool, Any]:
    node: Any = m
    for part in path.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return False, None
        node = node[part]
    return True, node


def _skipped(e: Expectation) -> dict[str, Any]:
    return {
        "check": e.text, "metric": e.metric, "op": e.op, "wanted": e.wanted, "measured": None,
        "measured_in_run": False, "passed": True, "skipped": "this entry does not measure it",
    }  # fmt: skip


def _check(e: Expectation, m: Mapping[str, Any]) -> dict[str, Any]:
    found, measured = _lookup(m, e.metric)
    if not found and e.instead:
        has_instead, instead = _lookup(m, e.instead)
        if has_instead:
            e = replace(e, metric=e.instead, written=f"{e.text} (measured as {e.instead})")
            found, measured = True, instead
    ok = (
        found
        and isinstance(measured, int | float)
        and not isinstance(measured, bool)
        and OPERATORS[e.op](float(measured), e.wanted)
    )
    if e.needs_run and not m.get("firmware_reached_run"):
        return {**_measured(e, found, measured), "passed": False, "vacuous": NEVER_RAN}
    return {**_measured(e, found, measured), "passed": bool(ok)}


def _measured(e: Expectation, found: bool, measured: Any) -> dict[str, Any]:
    return {
        "check": e.text,
        "metric": e.metric,
        "op": e.op,
        "wanted": e.wanted,
        "measured": measured if found else None,
        "measured_in_run": found,
    }


def evaluate(
    expectations: Iterable[Expectation],
    m: Mapping[str, Any],
    measures: Sequence[str] = RUN_METRICS,
) -> dict[str, Any]:
    """The verdict: every check with its measured and wanted values, and whether all held.

    A metric this run did not measure (a real-time figure in lock-step, a settling time
    never reached) fails its check: the verdict says so rather than pass it unseen. A
    metric the entry never measures (``measures``: rig.simulate has no bus, no
    supervisor) is a skipped check, listed as such.
    """
    checks = [_check(e, m) if e.metric in measures else _skipped(e) for e in expectations]
    return {"passed": all(c["passed"] for c in checks), "checks": checks}


def describe(c: Mapping[str, Any]) -> str:
    """One check as one line: ``theta1_final < 0.001: measured 0.0116, wanted < 0.001``."""
    if c.get("skipped"):
        return f"{c['check']}: skipped ({c['skipped']})"
    if not c["measured_in_run"]:
        measured = "not measured in this run"
    elif c["measured"] is None:
        measured = "measured none (never reached)"
    else:
        v = c["measured"]
        measured = f"measured {v:.6g}" if isinstance(v, float) else f"measured {v}"
    if c.get("vacuous"):
        measured += f" ({c['vacuous']})"
    return f"{c['check']}: {measured}, wanted {c['op']} {c['wanted']:g}"


def failures(verdict: Mapping[str, Any]) -> list[str]:
    """The failed checks, one line each (`describe`)."""
    return [describe(c) for c in verdict["checks"] if not c["passed"]]


def junit_xml(verdict: Mapping[str, Any], suite: str, time_s: float = 0.0) -> str:
    """JUnit XML: one testsuite named ``suite``, one testcase per check; a failed check
    is a ``<failure>`` whose message gives the measured and wanted values."""
    checks = verdict["checks"]
    failed = [c for c in checks if not c["passed"]]
    skipped = sum(bool(c.get("skipped")) for c in checks)
    root = ET.Element("testsuites", tests=str(len(checks)), failures=str(len(failed)))
    ts = ET.SubElement(
        root, "testsuite", name=suite, tests=str(len(checks)), failures=str(len(failed)),
        errors="0", skipped=str(skipped), time=f"{time_s:.3f}",
    )  # fmt: skip
    for c in checks:
        tc = ET.SubElement(ts, "testcase", classname=suite, name=c["check"], time="0")
        if c.get("skipped"):
            ET.SubElement(tc, "skipped", message=c["skipped"])
        elif not c["passed"]:
            ET.SubElement(tc, "failure", message=describe(c), type="expectation").text = describe(c)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"
