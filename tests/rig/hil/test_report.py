"""``rig.run --report DIR``: the folder's files, the output rules (refused runs touch
nothing, --force), and the hook that writes a verdict and a scenario beside them."""

import json
import os

import pytest

from rig.hil.output_paths import OutputPathError, check_paths
from rig.hil.run_report import REPORT_FILES, ReportData, check_report, report_outputs, write_report
from rig.offline.closed_loop import run_q15
from rig.run import main as run_main
from tests.conftest import UNCHECKED

pytest.importorskip("matplotlib")

PLOTS = {"signals.png", "phase_plane.png"}


@pytest.fixture
def rig(run_module):
    return lambda *args: run_module("rig.run", *args)


# rig.run writes the verdict and the effective scenario beside the metrics (the hook).
RUN_JSON = {"metrics.json", "verdict.json", "scenario.json"}


def _names(d):
    return {p.name for p in d.iterdir()}


def test_lockstep_report_holds_the_plots_and_the_runs_metrics(tmp_path):
    rep, m = tmp_path / "rep", tmp_path / "m.json"
    argv = ["--scenario", UNCHECKED, "--mode", "lockstep", "--duration", "0.3", "--quiet"]
    assert run_main([*argv, "--report", str(rep), "--metrics", str(m)]) == 0
    assert _names(rep) == PLOTS | RUN_JSON  # lock-step: no timing panel
    got, want = json.loads((rep / "metrics.json").read_text()), json.loads(m.read_text())
    assert got == want and got["complete"] is True
    assert "theta1_settling_s" in got and "s2_abs_integral" in got


def test_realtime_report_has_the_timing_panel(tmp_path):
    rep = tmp_path / "rep"
    argv = ["--duration", "0.2", "--spin-us", "0", "--quiet", "--report", str(rep)]
    assert run_main(["--scenario", UNCHECKED, *argv]) == 0
    assert _names(rep) == PLOTS | {"timing.png"} | RUN_JSON
    assert (rep / "timing.png").stat().st_size > 10_000


def test_fault_run_report(tmp_path):
    rep = tmp_path / "rep"
    fault = "outage=0.1s+0.05s,seed=3"
    argv = ["--mode", "lockstep", "--duration", "0.3", "--quiet", "--no-latch"]
    assert run_main([*argv, "--scenario", UNCHECKED, "--fault", fault, "--report", str(rep)]) == 0
    assert _names(rep) >= PLOTS


def test_existing_report_is_refused_without_force_and_left_alone(tmp_path, rig, one_line_error):
    rep = tmp_path / "rep"
    rep.mkdir()
    old = rep / "signals.png"
    old.write_bytes(b"old")
    argv = ["--mode", "lockstep", "--duration", "0.05", "--quiet", "--report", str(rep)]
    one_line_error(rig(*argv), "--report", "already exists", "--force")
    assert old.read_bytes() == b"old" and _names(rep) == {"signals.png"}
    (rep / "timing.png").write_bytes(b"an earlier real-time run's")
    assert rig(*argv, "--scenario", UNCHECKED, "--force").returncode == 0
    assert _names(rep) == PLOTS | RUN_JSON  # the stale timing panel is gone
    assert old.read_bytes() != b"old"


@pytest.mark.parametrize(
    ("where", "words"),
    [
        ("missing/rep", ["folder", "does not exist"]),
        ("a_file", ["is not a folder"]),
    ],
)
def test_bad_report_folder_is_one_line_exit_2(tmp_path, rig, one_line_error, where, words):
    (tmp_path / "a_file").write_text("x")
    before = sorted(p.name for p in tmp_path.iterdir())
    argv = ["--mode", "lockstep", "--duration", "0.05", "--report", str(tmp_path / where)]
    one_line_error(rig(*argv), "--report", *words)
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_refused_run_does_not_create_the_report_folder(tmp_path, rig, one_line_error):
    rep = tmp_path / "rep"
    argv = ["--report", str(rep), "--trace", str(tmp_path / "missing" / "x.csv")]
    one_line_error(rig("--mode", "lockstep", *argv), "--trace")
    assert not rep.exists()


def test_metrics_inside_the_report_folder_is_refused(tmp_path):
    rep = tmp_path / "rep"
    rep.mkdir()
    outputs = [("--metrics", rep / "metrics.json"), *report_outputs(rep)]
    with pytest.raises(OutputPathError, match="both name"):
        check_paths(outputs, force=True)


def test_firmware_role_has_no_report(tmp_path, rig, one_line_error):
    argv = ["-i", "udp_multicast", "-c", "239.74.163.99", "--role", "firmware"]
    one_line_error(rig(*argv, "--report", str(tmp_path / "r")), "--report", "plant")


def test_write_report_writes_the_verdict_and_the_scenario_given(tmp_path):
    t = run_q15(0.05)
    rep = tmp_path / "rep"
    data = ReportData(metrics={"ticks": t.ticks}, trace=t, zeta=0.1)
    verdict = {"passed": False, "checks": [{"expect": "theta1_final < 0.02", "ok": False}]}
    scenario = {"run": {"duration": 0.05}}
    written = write_report(rep, data, verdict=verdict, scenario=scenario)
    assert {p.name for p in written} == _names(rep) == PLOTS | {
        "metrics.json", "verdict.json", "scenario.json"
    }  # fmt: skip
    assert json.loads((rep / "verdict.json").read_text()) == verdict
    assert json.loads((rep / "scenario.json").read_text()) == scenario


def test_report_of_a_run_without_rows_has_the_metrics_only(tmp_path):
    rep = tmp_path / "rep"
    write_report(rep, ReportData(metrics={"ticks": 0}, trace=None, zeta=0.1))
    assert _names(rep) == {"metrics.json"}


def test_check_report_touches_nothing(tmp_path):
    rep = tmp_path / "rep"
    check_report(rep, force=False)
    assert not rep.exists()
    rep.mkdir()
    (rep / "notes.txt").write_text("mine")
    check_report(rep, force=False)  # other files are not ours to refuse
    for name in REPORT_FILES:
        (rep / name).write_text("x")
        with pytest.raises(OutputPathError, match=name):
            check_report(rep, force=False)
        check_report(rep, force=True)
        os.unlink(rep / name)
