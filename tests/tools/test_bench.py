"""tools/bench.py: the model rows run and print numbers; the loop helpers return sane
figures. No assertion is on a time: the benchmark is the measurement."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "tools" / "bench.py"


def load_bench():
    spec = importlib.util.spec_from_file_location("tlfm_bench", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_bare_loop_reports_every_tick():
    b = load_bench().bare_loop_lateness(0.05, spin_ns=0)
    assert set(b) == {"p50", "p99", "max", "miss_percent"}
    assert 0 <= b["p50"] <= b["p99"] <= b["max"]
    assert 0 <= b["miss_percent"] <= 100


def test_model_rows_print_and_write_json(tmp_path):
    out = tmp_path / "bench.json"
    r = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--skip-rig", "--json", str(out)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    for key in ("q15_step_us", "loop_q15_15s_s", "batch_instance_ticks_per_s_2w"):
        assert res[key] > 0
    assert "scalar Q15 step" in r.stdout
