"""The plots of one rig run (``rig.run --report``): the signals with S(t) and its boundary
layer, the phase plane with the sliding surface, and the real-time timing panel.

Plotting only. A trace is trace-like as in `rig.analysis.plot` (``.x`` (n, 8), ``.u``
(n, 2), ``.dt``); row i is drawn at t = (i + 1) dt. S is computed in float64 from the
trace's states, S = theta' + zeta theta (the trace does not record the firmware's Q15
S). The figures are drawn with matplotlib's Agg backend and written atomically as PNG.
"""

__all__ = [
    "DEADLINE_MISS_US",
    "HistogramLike",
    "Interval",
    "fault_intervals",
    "plot_phase_plane",
    "plot_signals",
    "plot_timing",
]

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from rig.analysis.plot import LINK_COLOURS, TraceLike, _finish, _pyplot, _Run, _save, _sci

DEADLINE_MISS_US = 500.0  # a tick more than half a period late is a deadline miss
_SHADES = {"FAULT": "#e74c3c", "outage": "0.55"}  # interval kind -> colour
_FAULT_STATE = 2  # firmware_model.codec.FwState.FAULT


@dataclass(frozen=True)
class Interval:
    """A stretch of the run to shade: ``kind`` is "FAULT" or "outage"; times in s."""

    start_s: float
    end_s: float
    kind: str


class HistogramLike(Protocol):
    """What the timing panel reads of a lateness histogram (`rig.hil.histogram.UsHistogram`):
    1 us bins, the count, the ticks over the deadline-miss limit and the maximum."""

    bins: Any
    count: int
    over: int

    @property
    def max_us(self) -> float: ...


def fault_intervals(
    transitions: Sequence[tuple[int, int]], ticks: int, dt: float
) -> list[Interval]:
    """FAULT intervals from a firmware's ``(fw tick, new state)`` transitions.

    Firmware tick k answers plant tick k - 1, whose torque is held from (k - 1) dt; an
    interval still open at the end closes at ``ticks`` dt.
    """
    out = []
    start: float | None = None
    for tick, state in transitions:
        t = max(tick - 1, 0) * dt
        if state == _FAULT_STATE and start is None:
            start = t
        elif state != _FAULT_STATE and start is not None:
            out.append(Interval(start, t, "FAULT"))
            start = None
    if start is not None:
        out.append(Interval(start, ticks * dt, "FAULT"))
    return out


def _shade(ax: Any, intervals: Sequence[Interval], labelled: set[str]) -> None:
    for iv in intervals:
        label = None if iv.kind in labelled else iv.kind
        labelled.add(iv.kind)
        colour = _SHADES.get(iv.kind, "0.7")
        ax.axvspan(iv.start_s, iv.end_s, color=colour, alpha=0.18, lw=0, label=label)


def _surface(r: _Run, zeta: float) -> np.ndarray:
    """S of both links per row, shape (n, 2), rad/s."""
    return np.stack([r.x[:, 1] + zeta * r.x[:, 0], r.x[:, 5] + zeta * r.x[:, 4]], axis=1)


def _reached(s: np.ndarray) -> int | None:
    """The first row at which S changed sign (the reaching phase ended), if any."""
    sign = np.sign(s)
    flips = np.flatnonzero(sign[1:] * sign[:-1] < 0)
    return int(flips[0]) + 1 if flips.size else None


def _panel(ax: Any, r: _Run, cols: Sequence[int], names: Sequence[str], data: np.ndarray) -> None:
    for link, (col, name) in enumerate(zip(cols, names, strict=True)):
        ax.plot(r.t, data[:, col], color=LINK_COLOURS[link], lw=0.8, label=name)


def _s_zoom(ax: Any, r: _Run, s: np.ndarray, phi: float | None) -> None:
    """S after both links reached the surface, on the scale of the sliding phase."""
    starts = [_reached(s[:, link]) for link in (0, 1)]
    i0 = max((i for i in starts if i is not None), default=None)
    if i0 is None:
        ax.text(0.5, 0.5, "S has not reached the surface", transform=ax.transAxes, ha="center")
        _finish(ax, "S (rad/s)", "(e) S after reaching: none in this run")
        return
    for link in (0, 1):
        ax.plot(r.t[i0:], s[i0:, link], color=LINK_COLOURS[link], lw=0.6, label=f"$S_{link + 1}$")
    span = float(np.abs(s[i0:]).max())
    if phi is not None:
        edge = rf"boundary layer $\pm\phi$ = {phi:g} rad/s"
        for sign in (1, -1):
            ax.axhline(sign * phi, color="0.3", ls="--", lw=0.9, label=None if sign < 0 else edge)
        span = max(span, phi)
    ax.set_ylim(-1.3 * span or -1.0, 1.3 * span or 1.0)
    ax.set_xlim(float(r.t[0]), float(r.t[-1]))
    _sci(ax)
    what = "boundary layer drawn" if phi is not None else "sgn(S): no boundary layer"
    _finish(ax, "S (rad/s)", f"(e) S after reaching (t > {r.t[i0]:.3f} s), {what}", 2)


def plot_signals(
    trace: TraceLike,
    path: Path,
    *,
    zeta: float,
    phi: float | None = None,
    intervals: Sequence[Interval] = (),
    title: str = "",
) -> None:
    """theta, phi, u and S(t) of both links against t, FAULT and outage intervals shaded.

    Parameters
    ----------
    trace : trace-like
        The run (``.x``, ``.u``, ``.dt``).
    path : Path
        PNG to write (replaced if it exists).
    zeta : float
        The controller's surface slope, 1/s (S = theta' + zeta theta).
    phi : float or None
        The boundary-layer width, rad/s, drawn as +-phi around S = 0; None: sgn(S).
    intervals : sequence of Interval
        Stretches to shade (FAULT, outage).
    title : str
        Figure title.
    """
    r = _Run("run", trace)
    s = _surface(r, zeta)
    plt = _pyplot()
    fig, axes = plt.subplots(5, 1, figsize=(10, 13), sharex=True, layout="constrained")
    try:
        _panel(axes[0], r, (0, 4), (r"$\theta_1$", r"$\theta_2$"), r.x)
        _panel(axes[1], r, (2, 6), (r"$\phi_1$", r"$\phi_2$"), r.x)
        _panel(axes[2], r, (0, 1), ("$u_1$", "$u_2$"), r.u)
        _panel(axes[3], r, (0, 1), ("$S_1$", "$S_2$"), s)
        _sci(axes[1])
        _s_zoom(axes[4], r, s, phi)
        labels = (
            ("joint angle (rad)", "(a) joint angles"),
            ("deflection (rad)", "(b) link deflections"),
            ("torque (N m)", "(c) torque applied"),
            ("S (rad/s)", rf"(d) sliding variable S = $\theta'$ + {zeta:g} $\theta$"),
        )
        kinds = {iv.kind for iv in intervals}
        for k, (ax, (ylabel, what)) in enumerate(zip(axes, labels, strict=False)):
            _shade(ax, intervals, set() if k == 0 else set(kinds))  # the legend once
            _finish(ax, ylabel, what, 2)
        _shade(axes[4], intervals, set(kinds))
        axes[4].set_xlabel("t (s)")
        axes[0].set_xlim(0.0, float(r.t[-1]))
        if title:
            fig.suptitle(title)
        _save(fig, path)
    finally:
        plt.close(fig)


def plot_phase_plane(
    trace: TraceLike, path: Path, *, zeta: float, phi: float | None = None, title: str = ""
) -> None:
    """(theta, theta') of each link with the sliding surface theta' = -zeta theta (and
    the boundary layer's edges theta' = -zeta theta +- phi), start and end marked."""
    r = _Run("run", trace)
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.5), layout="constrained")
    try:
        for link, ax in enumerate(axes):
            th, thd = r.x[:, 4 * link], r.x[:, 4 * link + 1]
            colour = LINK_COLOURS[link]
            ax.plot(th, thd, color=colour, lw=0.7, label=f"link {link + 1}")
            ax.plot(th[0], thd[0], "o", color=colour, label=f"t = {r.t[0]:g} s")
            ax.plot(th[-1], thd[-1], "s", color=colour, label=f"t = {r.t[-1]:g} s")
            lo, hi = float(min(th.min(), 0.0)), float(max(th.max(), 0.0))
            pad = 0.05 * (hi - lo) or 1e-3
            grid = np.linspace(lo - pad, hi + pad, 2)
            ax.plot(
                grid,
                -zeta * grid,
                color="k",
                lw=1.0,
                label=rf"S = 0: $\theta'$ = -{zeta:g} $\theta$",
            )
            if phi is not None:
                edge = rf"|S| = $\phi$ = {phi:g} rad/s"
                for sign in (1, -1):
                    label = None if sign < 0 else edge
                    ax.plot(
                        grid, -zeta * grid + sign * phi, color="0.4", ls="--", lw=0.8, label=label
                    )
            ax.set_xlabel(rf"$\theta_{link + 1}$ (rad)")
            _finish(
                ax, rf"$\theta'_{link + 1}$ (rad/s)", f"({'ab'[link]}) phase plane, link {link + 1}"
            )
        if title:
            fig.suptitle(title)
        _save(fig, path)
    finally:
        plt.close(fig)


def _counts(h: HistogramLike) -> np.ndarray:
    """The histogram's bins up to the last one in use."""
    bins = np.asarray(h.bins, dtype=np.int64)
    used = np.flatnonzero(bins)
    return bins[: int(used[-1]) + 1] if used.size else bins[:0]


def _lateness_panel(ax: Any, name: str, h: HistogramLike) -> None:
    counts = _counts(h)
    if h.count == 0 or counts.size == 0:
        ax.text(0.5, 0.5, f"{name}: no timed ticks", transform=ax.transAxes, ha="center")
        _finish(ax, "ticks", f"{name}: lateness")
        return
    edges = np.arange(counts.size + 1, dtype=float)
    ax.stairs(counts, edges, fill=True, color="#1f4e9c", alpha=0.8, label="ticks per 1 us bin")
    ax.set_yscale("log")
    ax.axvline(DEADLINE_MISS_US, color="#c0392b", ls="--", lw=1.0, label="deadline miss (> 500 us)")
    ax.set_xlim(0.0, max(float(counts.size), DEADLINE_MISS_US * 1.1, h.max_us + 1.0))
    ax.set_xlabel("lateness (us)")
    share = 100.0 * h.over / h.count
    _finish(
        ax,
        "ticks",
        f"{name}: {h.count} ticks, max {h.max_us:.0f} us, {h.over} deadline misses ({share:.3f} %)",
    )


def plot_timing(hists: Mapping[str, HistogramLike], path: Path, *, title: str = "") -> None:
    """A real-time run's timing: per schedule (plant, firmware), the lateness histogram
    (1 us bins, log count) with the deadline-miss limit, the count of misses in the title.

    Raises
    ------
    ValueError
        No histograms.
    """
    if not hists:
        raise ValueError("plot_timing: no histograms (a lock-step run has no schedule)")
    plt = _pyplot()
    size = (10, 3.6 * len(hists))
    fig, axes = plt.subplots(len(hists), 1, figsize=size, layout="constrained", squeeze=False)
    try:
        for ax, (name, h) in zip(axes[:, 0], hists.items(), strict=True):
            _lateness_panel(ax, name, h)
        if title:
            fig.suptitle(title)
        _save(fig, path)
    finally:
        plt.close(fig)
