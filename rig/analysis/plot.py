"""Plots of closed-loop runs, the paper's Figures 1 and 2 among them. Plotting only: no simulation.

Anything plotted here is *trace-like*: it needs only

* ``.x``, array of shape (n, 8): the state after each tick, order
  ``rig.plant.physics.STATE_NAMES`` (th1, th1', ph1, ph1', th2, th2', ph2, ph2'), rad and rad/s;
* ``.u``, array of shape (n, 2): the torque held during each tick, N m;
* ``.dt``, float: the tick, s.

Row i is plotted at ``t = (i + 1) dt`` (the state at the end of tick i; the torque
held during it). ``rig.analysis.trace.Trace`` and the CAN rig's traces both qualify.
The figures are drawn with matplotlib's Agg backend and written atomically as PNG.
"""

__all__ = ["TraceLike", "plot_figures", "plot_run"]

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

DPI = 110
LINK_COLOURS = ("#1f4e9c", "#c0392b")  # link 1 blue, link 2 red
LINESTYLES = ("-", "--", ":", "-.")
ZOOM_REACH_S = 1.5  # s: the reaching phase and the onset of chattering
ZOOM_WINDOW_S = 0.050  # s: the window after the first switch that resolves single ticks
ZOOM_LEAD_S = 0.010  # s: how much of that window lies before the first switch
PH_ZOOM_S = 0.5  # s: a deflection window that resolves the link oscillation
MEAN_WINDOW_S = 0.020  # s: running mean over whole chattering periods, ~ the equivalent control

# (state column, symbol, panel label) per link
_TH = ((0, r"$\theta_1$"), (4, r"$\theta_2$"))
_PH = ((2, r"$\phi_1$"), (6, r"$\phi_2$"))
_U = ((0, r"$u_1$"), (1, r"$u_2$"))


class TraceLike(Protocol):
    """What the plots read from a run (see the module docstring)."""

    x: Any
    u: Any
    dt: float


class _Run:
    """A validated trace: float arrays and its time axis."""

    def __init__(self, label: str, tr: TraceLike) -> None:
        x = np.asarray(tr.x, dtype=float)
        u = np.asarray(tr.u, dtype=float)
        dt = float(tr.dt)
        if x.ndim != 2 or x.shape[1] != 8 or x.shape[0] == 0:
            raise ValueError(f"trace {label!r}: .x has shape {x.shape}; expected (n, 8), n >= 1")
        if u.shape != (x.shape[0], 2):
            raise ValueError(f"trace {label!r}: .u has shape {u.shape}; expected {(len(x), 2)}")
        if not math.isfinite(dt) or dt <= 0:
            raise ValueError(f"trace {label!r}: .dt = {dt}; expected a tick > 0 s")
        self.label = label
        self.x = x
        self.u = u
        self.dt = dt
        self.t = (np.arange(len(x)) + 1) * dt


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _shade(colour: str, k: int, n: int) -> tuple[float, float, float]:
    """The k-th of n shades of a colour: 0 is the colour, later ones are mixed with white."""
    rgb = np.array([int(colour[i : i + 2], 16) / 255 for i in (1, 3, 5)])
    mix = 0.55 * k / max(n - 1, 1)
    r, g, b = rgb + (1.0 - rgb) * mix
    return float(r), float(g), float(b)


def _sci(ax: Any) -> None:
    """Scientific y tick labels with one shared exponent (the deflection is ~1e-5 rad)."""
    ax.ticklabel_format(axis="y", style="sci", scilimits=(0, 0), useMathText=True)


def _finish(ax: Any, ylabel: str, title: str, legend_cols: int = 1) -> None:
    ax.set_ylabel(ylabel)
    ax.set_title(title, loc="left", fontsize=10)
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=8, ncol=legend_cols, framealpha=0.85)


def _save(fig: Any, path: Path) -> None:
    """Write the PNG atomically: a reader never sees half a file."""
    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, format="png", dpi=DPI)
    os.replace(tmp, path)


def plot_run(traces: Mapping[str, TraceLike], path: Path, title: str = "") -> None:
    """Draw runs as the paper does, in one PNG of three rows.

    (a) joint angles th1, th2 (rad); (b) torques u1, u2 (N m); (c) link
    deflections ph1, ph2 (rad), all against t (s). Every trace is overlaid with its
    label; the links differ in colour, the traces in shade and line style.

    Parameters
    ----------
    traces : mapping of str to trace-like
        Label -> run, e.g. ``{"f64": f, "q15": q}``; each needs ``.x``, ``.u``, ``.dt``.
    path : Path
        PNG to write (replaced if it exists).
    title : str
        Figure title.

    Raises
    ------
    ValueError
        No traces, or a trace whose arrays do not have the shapes above.
    """
    runs = [_Run(label, tr) for label, tr in traces.items()]
    if not runs:
        raise ValueError("plot_run: no traces to plot")
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(10, 9.5), sharex=True, layout="constrained")
    try:
        n = len(runs)
        for k, r in enumerate(runs):
            ls = LINESTYLES[k % len(LINESTYLES)]
            for link in (0, 1):
                colour = _shade(LINK_COLOURS[link], k, n)
                # link 1 (smaller deflection) on top of link 2; later traces over earlier ones
                kw = {
                    "color": colour,
                    "ls": ls,
                    "lw": 1.1,
                    "zorder": 2.0 + (1 - link) + k / (n + 1),
                }
                col, sym = _TH[link]
                axes[0].plot(r.t, r.x[:, col], label=f"{sym} {r.label}", **kw)
                ucol, usym = _U[link]
                axes[1].plot(r.t, r.u[:, ucol], label=f"{usym} {r.label}", alpha=0.6, **kw)
                pcol, psym = _PH[link]
                axes[2].plot(r.t, r.x[:, pcol], label=f"{psym} {r.label}", **kw)
        _finish(axes[0], "joint angle (rad)", "(a) angular position of both links", n)
        _finish(axes[1], "torque (N m)", "(b) controller torque", n)
        _sci(axes[2])
        _finish(axes[2], "deflection (rad)", "(c) link deflection", n)
        axes[2].set_xlabel("t (s)")
        axes[2].set_xlim(0.0, max(float(r.t[-1]) for r in runs))
        if title:
            fig.suptitle(title)
        _save(fig, path)
    finally:
        plt.close(fig)


def _first_switch(u: np.ndarray) -> int | None:
    """Index of the first tick of chattering, or None if the torque never chatters.

    Sliding-mode switching flips the torque by about 2K from one tick to the next,
    far more than the equivalent control moves in a tick, and the next flip goes the
    other way. Chattering starts at the first of two consecutive jumps, each over half
    the largest jump, of opposite sign (a smooth ramp has no such pair).
    """
    d = np.diff(u)
    if d.size < 2 or not np.abs(d).max() > 0.0:
        return None
    big = np.abs(d) > 0.5 * np.abs(d).max()
    flip = big[:-1] & big[1:] & (np.sign(d[:-1]) != np.sign(d[1:]))
    if not flip.any():
        return None
    return int(np.argmax(flip)) + 1


def _running_mean(t: np.ndarray, v: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Centred running mean over MEAN_WINDOW_S (an even number of ticks)."""
    w = max(2, 2 * round(MEAN_WINDOW_S / dt / 2))
    if len(v) < w:
        return t[:0], v[:0]
    m = np.convolve(v, np.ones(w) / w, mode="valid")
    return t[w // 2 - 1 : w // 2 - 1 + len(m)], m


def _headroom(ax: Any, lo: float, hi: float, top: float) -> None:
    """Y limits around [lo, hi] with ``top`` of the span free above the data for the legend."""
    span = hi - lo if hi > lo else max(abs(hi), 1e-12)
    ax.set_ylim(lo - 0.05 * span, hi + top * span)


def _dominant_hz(v: np.ndarray, dt: float) -> float | None:
    """Frequency of the largest spectral peak of v (mean removed), Hz; None if v is flat."""
    if len(v) < 16:
        return None
    spec = np.abs(np.fft.rfft(v - v.mean()))
    if not spec[1:].max() > 0.0:
        return None
    return float(np.fft.rfftfreq(len(v), dt)[1 + int(np.argmax(spec[1:]))])


def _hline(ax: Any, value: float | None, label: str) -> None:
    if value is not None:
        ax.axhline(value, color="0.35", ls=(0, (6, 3)), lw=0.9, label=label)


def plot_figures(
    f64: TraceLike,
    q15: TraceLike,
    out_dir: Path,
    *,
    bounds: Sequence[Any] | None = None,
    paper: Mapping[str, float] | None = None,
    title: str = "",
) -> tuple[Path, Path]:
    """Write the paper's two figures for an f64 and a q15 run of the same set-up.

    ``figure1.png``: (a) th1 and (b) th2 against t, f64 and q15 overlaid; (c)
    ``|th_q15 - th_f64|`` of both links on a log scale with the derived bound.
    ``figure2.png``, a column per link: the torque over the run with its 20 ms
    running mean (the equivalent control the switching chatters around), over the
    first 1.5 s (reaching), over 50 ms around the first switch (single ticks,
    drawn as the held steps they are), and the link deflection.

    Parameters
    ----------
    f64, q15 : trace-like
        Runs with the same number of ticks and the same dt (``.x``, ``.u``, ``.dt``).
    out_dir : Path
        Folder for the two PNGs (created if missing; the files are replaced).
    bounds : pair of objects with ``.th``, optional
        Per-link bound on ``|th_q15 - th_f64|`` per tick, rad: the ``LinkBound`` pair of
        ``rig.analysis.bounds.trajectory_bound``. Without it panel (c) shows the difference only.
    paper : mapping, optional
        The paper's means (keys ``theta1_mean``, ``theta2_mean``, ``u1_mean``,
        ``u2_mean``, ``phi1_mean``, ``phi2_mean``; rad, N m), drawn as dashed lines.
    title : str
        Appended to both figure titles.

    Returns
    -------
    (Path, Path)
        The paths of figure1.png and figure2.png.

    Raises
    ------
    ValueError
        Malformed traces, traces of different length or tick, or bounds of the
        wrong length.
    """
    f = _Run("f64", f64)
    q = _Run("q15", q15)
    if len(f.x) != len(q.x) or f.dt != q.dt:
        raise ValueError(
            f"plot_figures: f64 has {len(f.x)} ticks of {f.dt} s, q15 {len(q.x)} of {q.dt} s;"
            " the figures compare runs of the same set-up"
        )
    bound_th = _bound_arrays(bounds, len(f.x))
    paper = paper or {}
    out_dir.mkdir(parents=True, exist_ok=True)
    suffix = f" — {title}" if title else ""
    plt = _pyplot()
    p1 = out_dir / "figure1.png"
    p2 = out_dir / "figure2.png"
    _figure1(plt, f, q, bound_th, paper, suffix, p1)
    _figure2(plt, f, q, paper, suffix, p2)
    return p1, p2


def _bound_arrays(bounds: Sequence[Any] | None, n: int) -> list[np.ndarray] | None:
    if bounds is None:
        return None
    bound_th = [np.asarray(b.th, dtype=float) for b in bounds]
    if len(bound_th) != 2 or any(b.shape != (n,) for b in bound_th):
        raise ValueError(f"plot_figures: bounds must be two arrays of {n} ticks")
    return bound_th


def _figure1(
    plt: Any,
    f: _Run,
    q: _Run,
    bound_th: list[np.ndarray] | None,
    paper: Mapping[str, float],
    suffix: str,
    p1: Path,
) -> None:
    fig, axes = plt.subplots(3, 1, figsize=(10, 10.5), sharex=True, layout="constrained")
    try:
        for link, ax in enumerate(axes[:2]):
            col, sym = _TH[link]
            colour = LINK_COLOURS[link]
            ax.plot(f.t, f.x[:, col], color=colour, lw=1.6, label=f"{sym} f64 (float reference)")
            ax.plot(
                q.t,
                q.x[:, col],
                color=_shade(colour, 1, 2),
                ls="--",
                lw=1.4,
                label=f"{sym} q15 (firmware, quantised sensors)",
            )
            key = f"theta{link + 1}_mean"
            _hline(ax, paper.get(key), f"paper mean {sym} = {paper.get(key, 0.0):.3e} rad")
            for r, ls in ((f, ":"), (q, "-.")):
                m = float(r.x[:, col].mean())
                ax.axhline(m, color=colour, ls=ls, lw=0.8, label=f"{r.label} mean = {m:.3e} rad")
            _finish(ax, f"{sym} (rad)", f"({'ab'[link]}) angular position of link {link + 1}")
        ax = axes[2]
        for link in (0, 1):
            col, sym = _TH[link]
            d = np.abs(q.x[:, col] - f.x[:, col])
            ax.semilogy(
                f.t,
                np.where(d > 0, d, np.nan),
                color=LINK_COLOURS[link],
                lw=1.0,
                label=rf"$|\Delta {sym[1:-1]}|$ = |{sym} q15 $-$ {sym} f64|, max {d.max():.2e} rad",
            )
            if bound_th is not None:
                b = bound_th[link]
                ax.semilogy(
                    f.t,
                    b,
                    color=LINK_COLOURS[link],
                    ls=(0, (5, 2, 1, 2)),
                    lw=1.4,
                    label=f"derived bound, link {link + 1} ({b[-1]:.2e} at {f.t[-1]:g} s)",
                )
        what = "with the derived bound" if bound_th is not None else "(no bound given)"
        _finish(ax, "|difference| (rad)", f"(c) Q15 vs f64 joint angle difference {what}")
        ax.legend(loc="lower right", fontsize=8, framealpha=0.85)
        ax.set_xlabel("t (s)")
        ax.set_xlim(0.0, float(f.t[-1]))
        fig.suptitle(f"Figure 1: angular position of the two flexible links{suffix}")
        _save(fig, p1)
    finally:
        plt.close(fig)


def _figure2(plt: Any, f: _Run, q: _Run, paper: Mapping[str, float], suffix: str, p2: Path) -> None:
    fig, axes = plt.subplots(5, 2, figsize=(13, 16), layout="constrained")
    try:
        t_end = float(f.t[-1])
        for link in (0, 1):
            ax_full, ax_reach, ax_tick, ax_ph, ax_phz = axes[:, link]
            i_sw = _first_switch(f.u[:, _U[link][0]])
            _fig2_torque(ax_full, ax_reach, f, q, link, i_sw, paper, t_end)
            _fig2_tick(ax_tick, f, q, link, i_sw)
            _fig2_deflection(ax_ph, f, q, link, paper, t_end)
            _fig2_deflection_zoom(ax_phz, f, q, link, i_sw, t_end)
            for ax in axes[:, link]:
                ax.set_xlabel("t (s)")
        fig.suptitle(f"Figure 2: sliding-mode controller torques and link deflections{suffix}")
        _save(fig, p2)
    finally:
        plt.close(fig)


def _fig2_torque(
    ax_full: Any,
    ax_reach: Any,
    f: _Run,
    q: _Run,
    link: int,
    i_sw: int | None,
    paper: Mapping[str, float],
    t_end: float,
) -> None:
    ucol, usym = _U[link]
    colour = LINK_COLOURS[link]
    light = _shade(colour, 1, 2)
    tm, um = _running_mean(f.t, f.u[:, ucol], f.dt)
    for ax in (ax_full, ax_reach):
        ax.plot(f.t, f.u[:, ucol], color=colour, lw=0.6, label=f"{usym} f64")
        ax.plot(q.t, q.u[:, ucol], color=light, lw=0.6, alpha=0.7, label=f"{usym} q15")
        ax.plot(tm, um, color="k", lw=1.0, label=f"f64, {MEAN_WINDOW_S * 1e3:g} ms mean")
    key = f"u{link + 1}_mean"
    _hline(ax_full, paper.get(key), f"paper mean = {paper.get(key, 0.0):.3e} N m")
    ax_full.set_xlim(0.0, t_end)
    what = f"link {link + 1}: controller torque {usym}"
    if i_sw is not None and i_sw < len(f.t) - 1:
        sliding = np.r_[f.u[i_sw:, ucol], q.u[i_sw:, ucol]]
        _headroom(ax_full, float(sliding.min()), float(sliding.max()), 0.6)
        what += ", y range of the sliding phase (reaching: below)"
    _finish(ax_full, "torque (N m)", what, 2)
    t_reach = min(ZOOM_REACH_S, t_end)
    ax_reach.set_xlim(0.0, t_reach)
    _finish(ax_reach, "torque (N m)", f"{usym}, first {t_reach:g} s: reaching", 2)


def _fig2_tick(ax_tick: Any, f: _Run, q: _Run, link: int, i_sw: int | None) -> None:
    ucol, usym = _U[link]
    colour = LINK_COLOURS[link]
    light = _shade(colour, 1, 2)
    t0 = 0.0 if i_sw is None else max(0.0, float(f.t[i_sw]) - ZOOM_LEAD_S)
    t1 = t0 + ZOOM_WINDOW_S
    sel = (f.t > t0 - f.dt) & (f.t <= t1 + f.dt)
    for r, c, ls in ((f, colour, "-"), (q, light, "--")):  # single ticks, as held steps
        ax_tick.plot(
            r.t[sel], r.u[sel, ucol], color=c, lw=1.2, ls=ls, drawstyle="steps-pre",
            label=f"{usym} {r.label}",
        )  # fmt: skip
    if i_sw is not None:
        ax_tick.axvline(
            float(f.t[i_sw]),
            color="0.4",
            lw=0.8,
            ls=":",
            label=f"first switch (f64), t = {f.t[i_sw]:.3f} s",
        )
    ax_tick.set_xlim(t0, t1)
    if sel.any():
        win = np.r_[f.u[sel, ucol], q.u[sel, ucol]]
        _headroom(ax_tick, float(win.min()), float(win.max()), 0.35)
    where = "around the first switch" if i_sw is not None else "(no switching found)"
    _finish(ax_tick, "torque (N m)", f"{usym}, {ZOOM_WINDOW_S * 1e3:g} ms {where}", 3)


def _fig2_deflection(
    ax_ph: Any, f: _Run, q: _Run, link: int, paper: Mapping[str, float], t_end: float
) -> None:
    pcol, psym = _PH[link]
    colour = LINK_COLOURS[link]
    light = _shade(colour, 1, 2)
    ax_ph.plot(q.t, q.x[:, pcol], color=light, lw=0.6, label=f"{psym} q15")
    ax_ph.plot(f.t, f.x[:, pcol], color=colour, lw=0.6, alpha=0.7, label=f"{psym} f64")
    key = f"phi{link + 1}_mean"
    _hline(ax_ph, paper.get(key), f"paper mean = {paper.get(key, 0.0):.3e} rad")
    both = np.r_[f.x[:, pcol], q.x[:, pcol]]
    _headroom(ax_ph, float(both.min()), float(both.max()), 0.35)
    ax_ph.set_xlim(0.0, t_end)
    _sci(ax_ph)
    _finish(ax_ph, "deflection (rad)", f"link {link + 1}: deflection {psym}", 3)


def _fig2_deflection_zoom(
    ax_phz: Any, f: _Run, q: _Run, link: int, i_sw: int | None, t_end: float
) -> None:
    pcol, psym = _PH[link]
    colour = LINK_COLOURS[link]
    light = _shade(colour, 1, 2)
    z0 = t_end / 3.0
    z1 = min(z0 + PH_ZOOM_S, t_end)
    sel = (f.t >= z0) & (f.t <= z1)
    ax_phz.plot(f.t[sel], f.x[sel, pcol], color=colour, lw=1.2, label=f"{psym} f64")
    ax_phz.plot(q.t[sel], q.x[sel, pcol], color=light, lw=1.2, ls="--", label=f"{psym} q15")
    ax_phz.set_xlim(z0, z1)
    if sel.sum() > 1:
        win = np.r_[f.x[sel, pcol], q.x[sel, pcol]]
        _headroom(ax_phz, float(win.min()), float(win.max()), 0.35)
    _sci(ax_phz)
    i0 = 0 if i_sw is None else i_sw
    hz = _dominant_hz(f.x[i0:, pcol], f.dt)
    note = f", dominant frequency {hz:.1f} Hz (f64, after reaching)" if hz else ""
    _finish(ax_phz, "deflection (rad)", f"{psym}, {z1 - z0:g} s window{note}", 2)
