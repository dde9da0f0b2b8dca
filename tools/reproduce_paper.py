"""Reproduce the paper's simulation: 15 s, both controllers, its means and Figures 1 and 2.

Usage::

    python -m tools.reproduce_paper --out out/paper [--force]

Runs the paper's set-up (section 4: RK4 at 1 ms, x0 = (th1, th1', th2, th2') =
(0, 0.1, 0, 0.1), zeta = 0.1 1/s, K = 0.01 N m, Table 1 plant) with the float
reference (``run_f64``, the paper's set-up) and the Q15 firmware on quantised
sensors (``run_q15``), then writes to the folder given by ``--out``:

* ``metrics.json``: ``paper`` (the six means the paper reports), ``f64`` and ``q15``
  (``rig.analysis.trace.metrics`` of each run), ``deviation_pct`` (each run's means
  against the paper's, %), ``q15_vs_f64`` (per link: max |th_q15 - th_f64| and the
  derived bound of ``rig.analysis.bounds.trajectory_bound``) and ``setup``;
* ``figure1.png`` and ``figure2.png`` (``rig.analysis.plot.plot_figures``),

and prints the comparison table. The paper prints phi_1 as "5984. x 10^-7 m";
it is read as 5.984e-7 (the same order as phi_2 = 2.843e-7), and the deflections
as the model's rad. Existing outputs are replaced only with ``--force``. Bad input
prints one line on stderr and exits with status 2.
"""

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from firmware_model.params import SmcParams
from rig.analysis.bounds import trajectory_bound
from rig.analysis.plot import plot_figures
from rig.analysis.trace import metrics
from rig.cli import CliError, Parser, add_scenario_arg, config_of, run_main, write_json
from rig.offline.closed_loop import run_f64, run_q15
from rig.plant.physics import PlantParams
from rig.plant.simulator import PAPER_X0
from tools.out_dir import check_out_dir

PROG = "python -m tools.reproduce_paper"
DURATION_S = 15.0  # paper, section 4
OUTPUTS = ("metrics.json", "figure1.png", "figure2.png")

# The means the paper reports (section 4), rad and N m.
PAPER_MEANS = {
    "theta1_mean": 2.764e-2,
    "theta2_mean": 2.532e-2,
    "u1_mean": 9.675e-4,
    "u2_mean": 8.765e-4,
    "phi1_mean": 5.984e-7,
    "phi2_mean": 2.843e-7,
}
UNITS = {
    "theta1_mean": "rad",
    "theta2_mean": "rad",
    "u1_mean": "N m",
    "u2_mean": "N m",
    "phi1_mean": "rad",
    "phi2_mean": "rad",
}
LINKS = (("link1", 0), ("link2", 4))  # name, th column of the state


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    p.add_argument("--force", action="store_true", default=None, help="overwrite existing files")
    add_scenario_arg(p)  # its plant, x0, controller and duration instead of the paper's
    return p


def deviation_pct(run: dict, paper: dict) -> dict[str, float]:
    """100 (run - paper) / paper per metric of the paper."""
    return {k: 100.0 * (float(run[k]) - v) / v for k, v in paper.items()}


def format_table(result: dict, name: str = "Paper set-up") -> str:
    f_dev, q_dev = result["deviation_pct"]["f64"], result["deviation_pct"]["q15"]
    lines = [
        f"{name}: {result['setup']['duration_s']:g} s, dt = {result['setup']['dt_s'] * 1e3:g} ms, "
        f"x0 = {tuple(result['setup']['x0'])}, zeta = {result['setup']['zeta']:g} 1/s, "
        f"K = {result['setup']['k_sw']:g} N m",
        "",
        f"{'metric':<12} {'unit':<4} {'paper':>11} {'f64':>11} {'q15':>11} "
        f"{'f64 dev %':>10} {'q15 dev %':>10}",
    ]
    for key, unit in UNITS.items():
        lines.append(
            f"{key:<12} {unit:<4} {result['paper'][key]:>11.4e} {result['f64'][key]:>11.4e} "
            f"{result['q15'][key]:>11.4e} {f_dev[key]:>+10.2f} {q_dev[key]:>+10.2f}"
        )
    lines.append("")
    for name, _ in LINKS:
        c = result["q15_vs_f64"][name]
        holds = "holds at every tick" if c["within_bound"] else "VIOLATED"
        lines.append(
            f"{name}: max |th_q15 - th_f64| = {c['dth_abs_max_rad']:.3e} rad; derived bound "
            f"at {result['setup']['duration_s']:g} s = {c['bound_th_final_rad']:.3e} rad ({holds})"
        )
    return "\n".join(lines)


def reproduce(
    smc: SmcParams | None = None,
    plant: PlantParams | None = None,
    x0: tuple[float, ...] = PAPER_X0,
    duration: float = DURATION_S,
) -> tuple[dict, object, object, tuple]:
    """Run both controllers on the paper's set-up (or a scenario's); the metrics.json
    object and the runs."""
    smc, plant = smc or SmcParams(), plant or PlantParams()
    f = run_f64(duration, smc, plant, x0)
    q = run_q15(duration, smc, plant, x0)
    bounds = trajectory_bound(smc, plant, x0, q, f)
    mf, mq = metrics(f), metrics(q)
    vs: dict[str, dict] = {}
    for (name, col), b in zip(LINKS, bounds, strict=True):
        d = np.abs(q.x[:, col] - f.x[:, col])
        vs[name] = {
            "dth_abs_max_rad": float(d.max()),
            "dth_abs_final_rad": float(d[-1]),
            "bound_th_final_rad": float(b.th[-1]),
            "bound_valid": bool(b.valid),
            "t_reach_bound_s": float(b.t_reach) if math.isfinite(b.t_reach) else None,
            "within_bound": bool((d <= b.th).all()),
        }
    result = {
        "paper": dict(PAPER_MEANS),
        "f64": mf,
        "q15": mq,
        "deviation_pct": {
            "f64": deviation_pct(mf, PAPER_MEANS),
            "q15": deviation_pct(mq, PAPER_MEANS),
        },
        "q15_vs_f64": vs,
        "setup": {
            "duration_s": duration,
            "dt_s": f.dt,
            "x0": list(x0),
            "zeta": smc.zeta,
            "k_sw": smc.k_sw,
            "u_max": smc.u_max,
        },
    }
    return result, f, q, bounds


def run(args: argparse.Namespace) -> int:
    """Check DIR, run, write DIR/metrics.json and the figures, print the table."""
    out: Path = args.out
    check_out_dir(out, OUTPUTS, args.force, create=True)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CliError(f"--out {out}: cannot create the folder: {e.strerror}") from None
    if args.scenario:
        cfg = config_of(args)
        result, f, q, bounds = reproduce(
            cfg.controller.params, cfg.plant.params, cfg.plant.x0, cfg.run.duration
        )
    else:
        result, f, q, bounds = reproduce()
    try:
        write_json(out / "metrics.json", result)
        plot_figures(f, q, out, bounds=bounds, paper=PAPER_MEANS)
    except OSError as e:
        raise CliError(f"--out {out}: cannot write: {e.strerror}") from None
    print(format_table(result, f"Scenario {args.scenario}" if args.scenario else "Paper set-up"))
    print("")
    print(f"wrote {', '.join(str(out / name) for name in OUTPUTS)}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """The command line; returns the exit status (2 and one line on stderr for bad input)."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as e:  # argparse: --help (0) or a one-line usage error (2)
        return e.code if isinstance(e.code, int) else 2
    return run_main(PROG, lambda _argv: run(args), argv)


if __name__ == "__main__":
    sys.exit(main())
