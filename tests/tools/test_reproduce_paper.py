"""``python -m tools.reproduce_paper``: metrics.json, both figures, the table, refusals."""

import json
from pathlib import Path

import pytest

from tools import reproduce_paper

OUTPUTS = ("metrics.json", "figure1.png", "figure2.png")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
MIN_PNG_BYTES = 50_000  # a blank figure of that size is a few kB; these hold 15 000 ticks
ANGLE_TOLERANCE_PCT = 8.0  # f64 angle means against the paper (see test_closed_loop)
PAPER = reproduce_paper.PAPER_MEANS  # the six means of the paper, section 4
EXTRA_METRICS = {"theta1_final", "theta2_final", "phi_abs_max", "u_abs_max", "ticks"}


@pytest.fixture(scope="module")
def run(run_module):
    return lambda *args, **kw: run_module("tools.reproduce_paper", *args, timeout=300, **kw)


def _snapshot(out: Path) -> dict[str, tuple[bytes, int]]:
    return {n: ((out / n).read_bytes(), (out / n).stat().st_mtime_ns) for n in OUTPUTS}


@pytest.fixture(scope="module")
def paper_run(run, tmp_path_factory):
    """One run from another cwd into a folder that does not exist yet."""
    base = tmp_path_factory.mktemp("reproduce")
    out = base / "x"
    result = run("--out", str(out), cwd=base)
    return out, result


@pytest.mark.slow
def test_run_succeeds_and_writes_every_output(paper_run):
    out, result = paper_run
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUTS)


@pytest.mark.slow
def test_metrics_json_structure(paper_run):
    out, _ = paper_run
    m = json.loads((out / "metrics.json").read_text())
    assert {"paper", "f64", "q15", "deviation_pct", "q15_vs_f64"} <= m.keys()
    assert m["paper"] == PAPER
    for ctl in ("f64", "q15"):
        assert m[ctl].keys() >= PAPER.keys() | EXTRA_METRICS
        assert m[ctl]["controller"] == ctl and m[ctl]["ticks"] == 15_000
        assert m["deviation_pct"][ctl].keys() == PAPER.keys()
        for key, paper in PAPER.items():
            expected = 100.0 * (m[ctl][key] - paper) / paper
            assert m["deviation_pct"][ctl][key] == pytest.approx(expected)
    for link in ("link1", "link2"):
        c = m["q15_vs_f64"][link]
        assert 0.0 < c["dth_abs_max_rad"] <= c["bound_th_final_rad"]
        assert c["within_bound"] is True and c["bound_valid"] is True


@pytest.mark.slow
def test_f64_angle_means_within_8_percent_of_the_paper(paper_run):
    out, _ = paper_run
    m = json.loads((out / "metrics.json").read_text())
    for key in ("theta1_mean", "theta2_mean"):
        assert abs(m["deviation_pct"]["f64"][key]) < ANGLE_TOLERANCE_PCT, key
        assert m["f64"][key] == pytest.approx(PAPER[key], rel=ANGLE_TOLERANCE_PCT / 100)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["figure1.png", "figure2.png"])
def test_figures_are_non_trivial_pngs(paper_run, name):
    out, _ = paper_run
    data = (out / name).read_bytes()
    assert data[:8] == PNG_MAGIC
    assert len(data) > MIN_PNG_BYTES


@pytest.mark.slow
def test_table_has_the_six_metrics_and_the_bound_lines(paper_run):
    out, result = paper_run
    m = json.loads((out / "metrics.json").read_text())
    rows = {line.split()[0]: line for line in result.stdout.splitlines() if line.strip()}
    for key in PAPER:
        assert key in rows, result.stdout
        assert f"{m['deviation_pct']['f64'][key]:+.2f}" in rows[key]
        assert f"{m['deviation_pct']['q15'][key]:+.2f}" in rows[key]
    assert "paper" in result.stdout and "f64 dev %" in result.stdout
    for link in ("link1:", "link2:"):
        assert "derived bound" in rows[link] and "holds at every tick" in rows[link]


@pytest.mark.slow
def test_second_run_without_force_refuses_and_keeps_the_files(run, one_line_error, paper_run):
    out, _ = paper_run
    before = _snapshot(out)
    one_line_error(run("--out", str(out)), "--force", *(str(out / name) for name in OUTPUTS))
    assert _snapshot(out) == before


@pytest.mark.slow
def test_force_overwrites(run, tmp_path):
    out = tmp_path / "x"
    out.mkdir()
    (out / "metrics.json").write_text("stale")
    refused = run("--out", str(out))
    assert refused.returncode == 2 and str(out / "metrics.json") in refused.stderr
    assert (out / "metrics.json").read_text() == "stale"
    result = run("--out", str(out), "--force")
    assert result.returncode == 0, result.stderr
    assert json.loads((out / "metrics.json").read_text())["paper"] == PAPER
    assert not list(out.glob("*.tmp"))


@pytest.mark.parametrize(
    ("case", "args", "words"),
    [
        ("no arguments", [], "required"),
        ("out is a file", ["--out", "@file"], "is not a folder"),
        ("out under a file", ["--out", "@file/sub"], "cannot create the folder"),
        ("output is a folder", ["--out", "@dirclash"], "is a folder"),
        ("unknown option", ["--out", "x", "--fast"], "unrecognized arguments"),
    ],
    ids=lambda v: v if isinstance(v, str) else None,
)
def test_bad_input_one_line_exit_2(run, one_line_error, tmp_path, case, args, words):
    (tmp_path / "file").write_text("not a folder")
    (tmp_path / "dirclash" / "figure1.png").mkdir(parents=True)
    args = [str(tmp_path / a[1:]) if a.startswith("@") else a for a in args]
    one_line_error(run(*args, cwd=tmp_path), words)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--out", "@file"], "is not a folder"),
        (["--out", "@file", "--bogus"], "unrecognized arguments"),
    ],
)
def test_main_in_process_returns_2(tmp_path, capsys, args, words):
    (tmp_path / "file").write_text("not a folder")
    args = [str(tmp_path / a[1:]) if a.startswith("@") else a for a in args]
    assert reproduce_paper.main(args) == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1
