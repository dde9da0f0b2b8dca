"""A campaign report's figures (matplotlib, Agg): histograms of the metrics, each judged
metric against each varied input, the boundaries (each outcome's share along each part's
swept input) and the traces of the worst cases."""

__all__ = ["write_figures"]

import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from rig.analysis.plot import plot_run
from rig.campaign.boundaries import OUTCOMES, Boundary, boundaries
from rig.campaign.spec import Spec
from rig.campaign.tasks import instance_config, instance_trace
from rig.campaign.verdict_columns import METRICS

DPI = 100
COLS = 4
OUTCOME_COLORS = {"fault": "#c0392b", "unsettled": "#e67e22", "fail": "#1f4e9c"}
GROUP_STYLES: tuple[Any, ...] = ("-", "--", "-.", (0, (1, 1)))


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _measured(table: pa.Table) -> dict[str, np.ndarray]:
    out = {}
    for k in METRICS:
        v = np.array([x for x in table.column(k).to_pylist() if x is not None], dtype=float)
        if v.size and np.isfinite(v).any():
            out[k] = v[np.isfinite(v)]
    return out


def _histograms(table: pa.Table, path: Path) -> None:
    plt = _pyplot()
    data = _measured(table)
    rows = max(1, math.ceil(len(data) / COLS))
    fig, axes = plt.subplots(rows, COLS, figsize=(4 * COLS, 2.6 * rows), squeeze=False)
    for ax, (k, v) in zip(axes.flat, data.items(), strict=False):
        ax.hist(v, bins=40, color="#1f4e9c")
        ax.set_title(k, fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(data) :]:
        ax.set_visible(False)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def _against_inputs(table: pa.Table, spec: Spec, judged: list[str], out: Path) -> None:
    plt = _pyplot()
    numeric = [
        k for k in spec.varied if isinstance(spec.base[k], int | float) and k != "faults.seed"
    ]
    names = [k for k in judged if k in table.column_names]
    for inp in numeric:
        fig, axes = plt.subplots(1, len(names), figsize=(4 * len(names), 3), squeeze=False)
        x = np.array(table.column(inp).to_pylist(), dtype=float)
        ok = np.array([v == "pass" for v in table.column("verdict").to_pylist()])
        for ax, k in zip(axes.flat, names, strict=True):
            y = np.array([np.nan if v is None else v for v in table.column(k).to_pylist()], float)
            ax.scatter(x[ok], y[ok], s=4, color="#1f4e9c", label="pass")
            ax.scatter(x[~ok], y[~ok], s=8, color="#c0392b", label="fail")
            ax.set_xlabel(inp, fontsize=8)
            ax.set_ylabel(k, fontsize=8)
            ax.tick_params(labelsize=7)
        axes.flat[0].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / f"vs-{inp}.png", dpi=DPI)
        plt.close(fig)


def _boundaries(found: list[Boundary], path: Path) -> None:
    """One panel a part: each group's share of each outcome against the swept value, the
    boundary (the first value at which it reaches half) marked."""
    plt = _pyplot()
    parts = list(dict.fromkeys(b.part for b in found))
    rows = max(1, math.ceil(len(parts) / COLS))
    fig, axes = plt.subplots(rows, COLS, figsize=(4 * COLS, 3 * rows), squeeze=False)
    for ax, part in zip(axes.flat, parts, strict=False):
        mine = [b for b in found if b.part == part]
        groups = list(dict.fromkeys(b.group for b in mine))
        for b in mine:  # a colour an outcome, a line style a group
            color = OUTCOME_COLORS[b.outcome]
            style = GROUP_STYLES[groups.index(b.group) % len(GROUP_STYLES)]
            label = f"{b.outcome}: {b.label()}"
            ax.plot(b.values, b.shares, color=color, ls=style, marker="o", ms=3, label=label)
            if b.at is not None:
                ax.axvline(b.at, color=color, ls=":", lw=1)
        if min(mine[0].values) > 0 and max(mine[0].values) > 10 * min(mine[0].values):
            ax.set_xscale("log")
        ax.axhline(0.5, color="#888888", lw=0.5)
        ax.set_ylim(-0.03, 1.03)
        ax.set_title(part, fontsize=9)
        ax.set_xlabel(mine[0].field, fontsize=8)
        ax.set_ylabel("share of instances", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=5)
    for ax in list(axes.flat)[len(parts) :]:
        ax.set_visible(False)
    fig.suptitle(", ".join(f"{k}: {v[0]}" for k, v in OUTCOMES.items()), fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def _worst_traces(spec: Spec, worst: list[int], path: Path) -> None:
    traces = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i in worst:
            csv = Path(tmp) / f"{i}.csv"
            traces[f"instance {i}"] = instance_trace(
                instance_config(spec, i), spec.part_of(i).path, csv
            )
    plot_run(traces, path, title=f"campaign {spec.name}: worst cases")


def write_figures(
    table: pa.Table, spec: Spec, out: Path, judged: list[str], worst: list[int]
) -> None:
    """histograms.png, vs-INPUT.png for each numeric varied input, boundaries.png (where a
    part sweeps a numeric input), worst-traces.png."""
    _histograms(table, out / "histograms.png")
    _against_inputs(table, spec, judged, out)
    found = boundaries(table, spec)
    if found:
        _boundaries(found, out / "boundaries.png")
    if worst:
        _worst_traces(spec, worst[:4], out / "worst-traces.png")
