"""``rig.run --report DIR``: one folder with a run's plots, metrics, verdict and scenario.

The folder holds `REPORT_FILES` and nothing else of ours:

* ``signals.png``: theta, phi, u and S(t) with the boundary layer, FAULT and outage
  intervals shaded (`rig.analysis.run_plots.plot_signals`);
* ``phase_plane.png``: (theta, theta') of each link with the sliding surface;
* ``timing.png``: real time only, the lateness histogram of each schedule of this
  process, with its deadline misses;
* ``metrics.json``: the run's final metrics, as ``--metrics`` writes them;
* ``verdict.json``, ``scenario.json``: the expectations' verdict and the effective
  scenario, when the caller has them (`write_report`'s ``verdict`` and ``scenario``).

The output rules of `rig.hil.outputs` hold: `check_report` runs at start-up and
touches nothing (a regular file of `REPORT_FILES` already in DIR is refused without
``--force``); the folder is created and written after the run; with ``--force`` the
files of an earlier report that this run does not write are removed, so the folder
never mixes two runs.
"""

__all__ = [
    "REPORT_FILES",
    "ReportData",
    "check_report",
    "report_outputs",
    "write_report",
]

import os
import stat
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

from rig.analysis.run_plots import (
    HistogramLike,
    Interval,
    fault_intervals,
    plot_phase_plane,
    plot_signals,
    plot_timing,
)
from rig.analysis.trace import Trace
from rig.hil.output_paths import OutputPathError, check_path
from rig.hil.outputs import OutputError, write_json

OPTION = "--report"
REPORT_FILES = (
    "signals.png",
    "phase_plane.png",
    "timing.png",
    "metrics.json",
    "verdict.json",
    "scenario.json",
)


@dataclass
class ReportData:
    """What a run hands to its report.

    Attributes
    ----------
    metrics : dict
        The final metrics (the ``--metrics`` JSON).
    trace : Trace or None
        The run's rows (None: the run made none; the report then has no plots).
    zeta : float
        The controller's surface slope, 1/s.
    phi : float or None
        Its boundary-layer width, rad/s (None: sgn(S)).
    outages : sequence of (start s, length s)
        The fault spec's outages.
    transitions : sequence of (fw tick, state) or None
        The firmware's state changes, when it ran in this process (FAULT intervals).
    timing : mapping of str to histogram
        Real time: the lateness histogram of each schedule of this process.
    title : str
    """

    metrics: dict[str, Any]
    trace: Trace | None
    zeta: float
    phi: float | None = None
    outages: Sequence[tuple[float, float]] = ()
    transitions: Sequence[tuple[int, int]] | None = None
    timing: Mapping[str, HistogramLike] = field(default_factory=dict)
    title: str = ""

    def intervals(self) -> list[Interval]:
        """FAULT (from the transitions) and outage intervals to shade."""
        out = [Interval(start, start + length, "outage") for start, length in self.outages]
        if self.transitions is not None and self.trace is not None:
            out += fault_intervals(self.transitions, self.trace.ticks, self.trace.dt)
        return out


def report_outputs(report: Path | None) -> list[tuple[str, Path | None]]:
    """The report's files as (option, path) pairs for `rig.hil.output_paths.check_paths`
    (which refuses two outputs on one file); empty while DIR does not exist (nothing in
    it can clash with an existing file, and `check_report` checks DIR itself)."""
    if report is None or not report.is_dir():
        return []
    return [(f"{OPTION} {report / name}", report / name) for name in REPORT_FILES]


def check_report(report: Path | None, force: bool) -> None:
    """Refuse a report folder that cannot be one: an existing path that is not a
    folder, a missing folder whose parent is missing or not writable, or (without
    ``force``) a folder that already holds a report's file. Touches nothing."""
    if report is None:
        return
    try:
        st = os.stat(report)
    except FileNotFoundError:
        check_path(report, force, OPTION)  # a new folder: its parent must take it
        return
    except OSError as e:
        raise OutputPathError(f"{OPTION} {report}: {e.strerror or e}") from None
    if not stat.S_ISDIR(st.st_mode):
        raise OutputPathError(f"{OPTION} {report}: is not a folder; give a folder name")
    if not os.access(report, os.W_OK | os.X_OK):
        raise OutputPathError(f"{OPTION} {report}: cannot be written (permission denied)")
    for name in REPORT_FILES:
        path = report / name
        if path.exists() and not force:
            raise OutputPathError(
                f"{OPTION} {path}: already exists (a report is there); choose another "
                "folder or pass --force"
            )
        if path.exists():
            check_path(path, force, OPTION)


def _guarded(path: Path, fn: Callable[[], None]) -> None:
    try:
        fn()
    except OSError as e:
        raise OutputError(OPTION, path, e) from None


def _plots(report: Path, data: ReportData) -> list[str]:
    """Draw the plots the run has; return the names written."""
    trace = data.trace
    if trace is None or trace.ticks == 0:
        return []
    kw: dict[str, Any] = {"zeta": data.zeta, "phi": data.phi, "title": data.title}
    signals, phase = report / "signals.png", report / "phase_plane.png"
    intervals = data.intervals()
    _guarded(signals, lambda: plot_signals(trace, signals, intervals=intervals, **kw))
    _guarded(phase, lambda: plot_phase_plane(trace, phase, **kw))
    written = ["signals.png", "phase_plane.png"]
    if data.timing:
        timing = report / "timing.png"
        _guarded(timing, lambda: plot_timing(data.timing, timing, title=data.title))
        written.append("timing.png")
    return written


def write_report(
    report: Path,
    data: ReportData,
    *,
    verdict: Mapping[str, Any] | None = None,
    scenario: Mapping[str, Any] | None = None,
) -> list[Path]:
    """Write the report folder (the hook the scenario and verdict code calls).

    Parameters
    ----------
    report : Path
        The folder (created if missing; `check_report` accepted it at start-up).
    data : ReportData
        The run's metrics, trace and what the plots shade.
    verdict, scenario : mapping or None
        The expectations' verdict and the effective scenario; each is written as
        ``verdict.json`` / ``scenario.json`` when given.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    OutputError
        A file could not be written (exit 3).
    """
    _guarded(report, lambda: report.mkdir(exist_ok=True))
    written = _plots(report, data)
    docs = {"metrics.json": data.metrics, "verdict.json": verdict, "scenario.json": scenario}
    for name, doc in docs.items():
        if doc is not None:
            write_json(report / name, dict(doc), option=OPTION)
            written.append(name)
    for name in REPORT_FILES:  # an earlier report's files (--force): not this run's
        if name not in written:
            stale = report / name
            _guarded(stale, partial(stale.unlink, missing_ok=True))
    return [report / name for name in written]
