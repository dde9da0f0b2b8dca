"""rig.analysis.plot: the run overview and the paper's two figures, on short runs, trace-likes."""

from types import SimpleNamespace

import numpy as np
import pytest

from firmware_model.params import SmcParams
from rig.analysis.bounds import trajectory_bound
from rig.analysis.plot import _first_switch, plot_figures, plot_run
from rig.offline.closed_loop import run_f64, run_q15
from rig.plant.physics import PlantParams
from rig.plant.simulator import PAPER_X0

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
MIN_PNG_BYTES = 20_000  # an empty 3-panel figure is smaller; a drawn one is larger
SHORT_S = 1.2  # s: past the first switch of both links (~0.93 s and ~1.0 s)


@pytest.fixture(scope="module")
def short_runs():
    return run_f64(SHORT_S), run_q15(SHORT_S)


def _is_png(path):
    return path.read_bytes()[:8] == PNG_MAGIC and path.stat().st_size > MIN_PNG_BYTES


def test_plot_run_writes_a_png(tmp_path, short_runs):
    f, q = short_runs
    path = tmp_path / "run.png"
    plot_run({"f64": f, "q15": q}, path, title="short run")
    assert _is_png(path)
    assert not list(tmp_path.glob("*.tmp"))


def test_plot_run_takes_any_trace_like_and_replaces_the_file(tmp_path, short_runs):
    """The CAN rig's traces carry only .x, .u and .dt."""
    f, _ = short_runs
    bare = SimpleNamespace(x=f.x.tolist(), u=f.u.tolist(), dt=f.dt)
    path = tmp_path / "bare.png"
    path.write_bytes(b"old")
    plot_run({"can": bare}, path)
    assert _is_png(path)


@pytest.mark.parametrize(
    ("x", "u", "dt", "words"),
    [
        (np.zeros((5, 7)), np.zeros((5, 2)), 1e-3, "(n, 8)"),
        (np.zeros((0, 8)), np.zeros((0, 2)), 1e-3, "(n, 8)"),
        (np.zeros((5, 8)), np.zeros((4, 2)), 1e-3, ".u has shape"),
        (np.zeros((5, 8)), np.zeros((5, 2)), 0.0, ".dt"),
    ],
)
def test_plot_run_rejects_malformed_traces(tmp_path, x, u, dt, words):
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)")):
        plot_run({"bad": SimpleNamespace(x=x, u=u, dt=dt)}, tmp_path / "bad.png")
    assert not (tmp_path / "bad.png").exists()


def test_plot_run_rejects_no_traces(tmp_path):
    with pytest.raises(ValueError, match="no traces"):
        plot_run({}, tmp_path / "none.png")


def test_plot_figures_writes_both_figures(tmp_path, short_runs):
    f, q = short_runs
    bounds = trajectory_bound(SmcParams(), PlantParams(), PAPER_X0, q, f)
    out = tmp_path / "new" / "dir"
    p1, p2 = plot_figures(f, q, out, bounds=bounds, paper={"theta1_mean": 2.764e-2})
    assert (p1, p2) == (out / "figure1.png", out / "figure2.png")
    assert _is_png(p1) and _is_png(p2)


def test_plot_figures_without_bounds_on_trace_likes(tmp_path, short_runs):
    f, q = (SimpleNamespace(x=t.x, u=t.u, dt=t.dt) for t in short_runs)
    p1, p2 = plot_figures(f, q, tmp_path)
    assert _is_png(p1) and _is_png(p2)


def test_plot_figures_rejects_runs_of_different_length(tmp_path, short_runs):
    f, q = short_runs
    short = SimpleNamespace(x=q.x[:-1], u=q.u[:-1], dt=q.dt)
    with pytest.raises(ValueError, match="same set-up"):
        plot_figures(f, short, tmp_path)


def test_plot_figures_rejects_bounds_of_the_wrong_length(tmp_path, short_runs):
    f, q = short_runs
    bad = (SimpleNamespace(th=np.zeros(3)), SimpleNamespace(th=np.zeros(3)))
    with pytest.raises(ValueError, match="bounds"):
        plot_figures(f, q, tmp_path, bounds=bad)


# -- the chattering detector behind the zoom window ---------------------------------------


def test_first_switch_of_the_paper_run(short_runs):
    """The switching term flips sign from tick to tick once S reaches 0."""
    f, _ = short_runs
    i1 = _first_switch(f.u[:, 0])
    i2 = _first_switch(f.u[:, 1])
    assert i1 is not None and i2 is not None
    assert 0.9 < (i1 + 1) * f.dt < 1.1
    assert 0.85 < (i2 + 1) * f.dt < 1.0
    assert abs(f.u[i1, 0] - f.u[i1 - 1, 0]) > SmcParams().k_sw


@pytest.mark.parametrize(
    "u",
    [np.zeros(100), np.linspace(0.2, 0.0, 100), np.array([1.0]), np.r_[np.zeros(50), np.ones(50)]],
    ids=["zero", "ramp", "one tick", "one step"],
)
def test_first_switch_none_without_chattering(u):
    assert _first_switch(u) is None
