"""A campaign's report: the summary, each metric's distribution, the worst cases.

``--report DIR`` writes ``summary.json`` and ``summary.md`` (pass rate, the
failed instances and what failed, each metric's distribution, the worst N
instances per metric, the boundaries along each part's swept input:
`rig.campaign.boundaries`), the figures of `rig.campaign.figures`, and each worst
case of the judged metrics as ``worst/METRIC-RANK.toml``: a scenario file (the
base scenario with the instance's fields set, its checks and the spec's
expectations) that ``python -m rig.run --scenario FILE`` (a lock-step instance)
or ``python -m rig.simulate --scenario FILE`` (a batch instance) reruns to the
same numbers.
"""

__all__ = ["worst_cases", "write_report", "write_worst_scenario"]

import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from rig.campaign.base import scenario_of
from rig.campaign.boundaries import Boundary, boundaries
from rig.campaign.figures import write_figures
from rig.campaign.spec import Spec
from rig.campaign.tasks import instance_config
from rig.campaign.verdict_columns import METRICS, known_metrics, worse_of
from rig.hil import toml_writer

QUANTILES = (5, 50, 95)
FAILED_LISTED = 100  # failed instances named in the summary


def _column(table: pa.Table, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(instances, values) where the metric was measured."""
    vals = table.column(name).to_pylist()
    inst = table.column("instance").to_pylist()
    keep = [(i, v) for i, v in zip(inst, vals, strict=True) if v is not None]
    return np.array([i for i, _ in keep], dtype=np.int64), np.array([v for _, v in keep], float)


def judged_metrics(spec: Spec) -> dict[str, str]:
    """Metric -> the direction that is worse ("max" or "min"), from each part's checks
    (the scenario's and the spec's) on a row's column; phi_abs_max is always judged
    (the paper's vibration figure)."""
    worse = {"phi_abs_max": "max"}
    for p in spec.parts:
        for e in instance_config(spec, p.offset).expectations(known_metrics(p.path)):
            column, direction = worse_of(e)
            if column in METRICS:
                worse[column] = direction
    return worse


def worst_cases(table: pa.Table, name: str, worse: str, n: int) -> list[tuple[int, float]]:
    """The n worst (instance, value) of a metric: largest (``max``), smallest (``min``) or
    largest in magnitude (``abs``); ties by instance."""
    inst, v = _column(table, name)
    key = {"max": -v, "min": v, "abs": -np.abs(v)}[worse]
    order = np.lexsort((inst, key))[:n]
    return [(int(inst[k]), float(v[k])) for k in order]


def _distribution(v: np.ndarray) -> dict[str, float]:
    if not len(v):
        return {}
    d = {"count": float(len(v)), "mean": float(v.mean()), "std": float(v.std())}
    d["min"] = float(v.min())
    d.update({f"p{q}": float(np.percentile(v, q)) for q in QUANTILES})
    d["max"] = float(v.max())
    return d


def _boundary(b: Boundary) -> dict[str, Any]:
    return {
        "part": b.part, "field": b.field, "group": dict(b.group), "outcome": b.outcome,
        "before": b.before, "at": b.at, "values": list(b.values), "shares": list(b.shares),
        "counts": list(b.counts),
    }  # fmt: skip


def summarise(table: pa.Table, spec: Spec, n_worst: int) -> dict[str, Any]:
    verdicts = table.column("verdict").to_pylist()
    judged = judged_metrics(spec)
    rows = table.to_pylist()
    bad = [r for r in rows if r["verdict"] != "pass"][:FAILED_LISTED]
    n_pass = verdicts.count("pass")
    return {
        "spec": spec.name,
        "instances": spec.instances,
        "rows": len(rows),
        "pass": n_pass,
        "fail": verdicts.count("fail"),
        "error": verdicts.count("error"),
        "pass_rate": n_pass / len(rows) if rows else 0.0,
        "not_passed": [
            {"instance": r["instance"], "verdict": r["verdict"], "why": r["failed"] or r["error"]}
            for r in bad
        ],
        "metrics": {k: _distribution(_column(table, k)[1]) for k in METRICS},
        "worst": {
            k: [
                {"instance": i, "value": v}
                for i, v in worst_cases(table, k, judged.get(k, "abs"), n_worst)
            ]
            for k in METRICS
            if _column(table, k)[1].size
        },
        "boundaries": [_boundary(b) for b in boundaries(table, spec)],
    }


RERUN = {"batch": "python -m rig.simulate", "lockstep": "python -m rig.run"}


def write_worst_scenario(spec: Spec, index: int, path: Path) -> None:
    """Instance ``index`` as a scenario file that rig.run (lock-step) or rig.simulate
    (batch) reruns to the same numbers."""
    part = spec.part_of(index)
    head = (
        f"# instance {index} of campaign {spec.name!r} ({spec.source}), part {part.name!r}, "
        f"base {spec.base_name!r}\n# rerun: {RERUN[part.path]} --scenario {path.name}\n"
    )
    doc = scenario_of(instance_config(spec, index))
    path.write_text(head + toml_writer.dumps(doc), encoding="utf-8")


def _boundaries_markdown(rows: list[dict[str, Any]]) -> list[str]:
    """The boundaries as a table: where each outcome reaches half the instances."""
    if not rows:
        return []
    out = [
        "",
        "Boundaries: the first swept value at which half the instances have the outcome "
        "(and the value before it; none: no value reaches half):",
        "",
        "| part | swept | group | outcome | before | at | share at each value |",
        "|---|---|---|---|---|---|---|",
    ]
    for b in rows:
        group = ", ".join(f"{k} = {v}" for k, v in b["group"].items()) or "all"
        shares = " ".join(f"{x:.2f}" for x in b["shares"])
        cells = [b["part"], b["field"], group, b["outcome"], _value(b["before"]), _value(b["at"])]
        out.append(f"| {' | '.join(cells)} | {shares} |")
    return out


def _value(v: float | None) -> str:
    return "none" if v is None else f"{v:g}"


def _markdown(s: dict[str, Any]) -> str:
    out = [
        f"# Campaign {s['spec']}",
        "",
        f"{s['rows']} of {s['instances']} instances: {s['pass']} passed, {s['fail']} failed, "
        f"{s['error']} could not run (pass rate {100 * s['pass_rate']:.2f} %).",
        "",
        "| metric | count | mean | std | min | p5 | p50 | p95 | max | worst instances |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for k, d in s["metrics"].items():
        if d:
            worst = ", ".join(str(w["instance"]) for w in s["worst"].get(k, []))
            cells = " | ".join(
                f"{d[c]:.4g}" for c in ("mean", "std", "min", "p5", "p50", "p95", "max")
            )
            out.append(f"| {k} | {int(d['count'])} | {cells} | {worst} |")
    out += _boundaries_markdown(s["boundaries"])
    if s["not_passed"]:
        out += ["", "Not passed:", ""]
        out += [f"- instance {r['instance']} ({r['verdict']}): {r['why']}" for r in s["not_passed"]]
    return "\n".join(out) + "\n"


def write_report(table: pa.Table, spec: Spec, out: Path, n_worst: int) -> dict[str, Any]:
    """Write the summary, the worst cases' specs and the figures; return the summary."""
    out.mkdir(parents=True, exist_ok=True)
    s = summarise(table, spec, n_worst)
    (out / "summary.json").write_text(json.dumps(s, indent=2) + "\n", encoding="utf-8")
    (out / "summary.md").write_text(_markdown(s), encoding="utf-8")
    worst_dir = out / "worst"
    worst_dir.mkdir(exist_ok=True)
    worst: list[int] = []
    for k in judged_metrics(spec):
        for rank, w in enumerate(s["worst"].get(k, []), 1):
            write_worst_scenario(spec, w["instance"], worst_dir / f"{k}-{rank}.toml")
            if rank == 1 and w["instance"] not in worst:
                worst.append(w["instance"])
    write_figures(table, spec, out, list(judged_metrics(spec)), worst)
    return s
