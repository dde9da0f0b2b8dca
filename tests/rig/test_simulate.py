"""``python -m rig.simulate`` as a user runs it: outputs, trace format, ranges, errors."""

import csv
import json

import pytest

from rig.analysis.trace import RAW_COLUMNS, TRACE_COLUMNS
from rig.offline.closed_loop import run_q15
from rig.simulate import main

METRIC_KEYS = {"theta1_mean", "theta2_mean", "u1_mean", "u2_mean", "phi1_mean", "phi2_mean"}


def test_q15_trace_and_metrics(tmp_path):
    trace, met = tmp_path / "t.csv", tmp_path / "m.json"
    assert main(["--duration", "0.5", "--trace", str(trace), "--metrics", str(met), "--quiet"]) == 0
    rows = list(csv.reader(trace.open()))
    assert tuple(rows[0]) == TRACE_COLUMNS + RAW_COLUMNS
    assert len(rows) == 1 + 500
    assert rows[1][0] == "0" and float(rows[1][1]) == pytest.approx(1e-3)
    ref = run_q15(0.5)
    # Every value reads back to the exact double the loop computed.
    assert [float(v) for v in rows[-1][2:10]] == ref.x[-1].tolist()
    assert [int(v) for v in rows[-1][12:]] == ref.raw[-1].tolist()
    m = json.loads(met.read_text())
    assert m.keys() >= METRIC_KEYS and m["ticks"] == 500 and "theta1_final" in m


def test_f64_trace_has_no_raw_columns(tmp_path):
    trace = tmp_path / "f.csv"
    assert main(["--controller", "f64", "--duration", "0.1", "--trace", str(trace), "--quiet"]) == 0
    assert tuple(trace.read_text().splitlines()[0].split(",")) == TRACE_COLUMNS


def test_ranges_table(capsys):
    assert main(["--duration", "0.3", "--ranges", "--quiet"]) == 0
    out = capsys.readouterr().out
    for name in ("s_acc", "t_thd", "acc", "headroom", "q31_t", "q63_t"):
        assert name in out


def test_batch_summary(tmp_path, capsys):
    met = tmp_path / "b.json"
    assert main(["--batch", "8", "--duration", "0.2", "--metrics", str(met)]) == 0
    m = json.loads(met.read_text())
    assert m["instances"] == 8 and set(m["theta1_mean"]) == {"mean", "std", "min", "max"}
    assert "8 instances" in capsys.readouterr().out


BAD_COMMAND_LINES = {  # options as typed -> words of the one-line error
    "--duration 0": "run.duration = 0.0: must be a number of s, at least one tick",
    "--duration -1": "run.duration = -1.0: must be a number of s, at least one tick",
    "--controller q31": "invalid choice",
    "--u-max 3": "exceeds the torque full scale",
    "--zeta 0": "zeta",
    "--batch 4 --controller f64": "--batch runs the q15",
    "--trace /nonexistent-dir/t.csv": "does not exist",
    "--controller f64 --ranges": "drop --controller f64",
}


@pytest.mark.parametrize("line", list(BAD_COMMAND_LINES))
def test_bad_input_one_line_exit_2(run_module, one_line_error, line):
    args, words = line.split(), BAD_COMMAND_LINES[line]
    one_line_error(run_module("rig.simulate", *args), words)


def test_existing_output_kept_without_force(run_module, tmp_path):
    met = tmp_path / "m.json"
    met.write_text("keep me")
    r = run_module("rig.simulate", "--duration", "0.1", "--metrics", str(met))
    assert r.returncode == 2 and "already exists" in r.stderr and met.read_text() == "keep me"
    assert main(["--duration", "0.1", "--metrics", str(met), "--force", "--quiet"]) == 0
    assert json.loads(met.read_text())["ticks"] == 100
