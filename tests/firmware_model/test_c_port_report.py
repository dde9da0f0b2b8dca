"""``python -m tools.port_report``: the Cortex-M4 build fits the budgets; a missing toolchain
is exit 2; the stack analysis refuses what it cannot bound, and --check fails above the
stack budgets the porting guide states."""

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from tools import port_report
from tools.port_report import CallGraph, ReportError

README = Path(__file__).resolve().parents[2] / "firmware_model" / "c" / "README.md"

STEP_FLASH_BUDGET = 1024
SMC_RAM_BUDGET = 64


@pytest.fixture
def run(run_module):
    return lambda *args, **kw: run_module("tools.port_report", *args, timeout=600, **kw)


def test_missing_toolchain_says_how_to_install(run, tmp_path):
    env = dict(os.environ, PATH=str(tmp_path))  # nothing on PATH
    r = run(env=env)
    assert r.returncode == 2
    assert "arm-none-eabi-gcc" in r.stderr and "apt-get install gcc-arm-none-eabi" in r.stderr


def test_cortex_m4_build_within_budget(run, tmp_path):
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc not installed (apt-get install gcc-arm-none-eabi)")
    out = tmp_path / "report.json"
    r = run("--check", "--json", str(out), "--build", str(tmp_path / "build"))
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(out.read_text())
    assert rep["step"]["flash"] <= STEP_FLASH_BUDGET
    assert set(rep["step"]["functions"]) == {"smc_step_q15", "smc_law_q15"}
    assert rep["step"]["libcalls"] == []  # no libgcc helpers (64-bit shifts, soft float)
    assert rep["sizeof"]["smc_q15_t"] <= SMC_RAM_BUDGET
    assert rep["sizeof"]["smc_link_q15_t"] * 2 < rep["sizeof"]["smc_q15_t"]
    for group in ("controller", "supervisor", "node glue", "codec (generated)"):
        assert rep["groups"][group]["data"] == 0 and rep["groups"][group]["bss"] == 0
    # The step's stack is the step's and the law's frames; every frame is static.
    step = rep["stack"]["smc_step_q15"]
    assert step["path"] == ["smc_step_q15", "smc_law_q15"] and not step["not_static"]
    assert 0 < step["bytes"] < 512
    # Soft-float helpers appear only for cantools' unused range checks, and the linked image
    # (--gc-sections) drops them along with every other unused generated function.
    assert all(c.startswith("__aeabi_d") for c in rep["libcalls"])
    assert rep["image"]["from_libraries"] == []
    assert set(rep["codec_used"]) == {"tlfm_torque_cmd_pack", "tlfm_fw_status_pack"}
    assert "step flash:" in r.stdout and "sizeof(smc_q15_t) = " in r.stdout
    for root, budget in port_report.STACK_BUDGETS.items():
        assert rep["stack"][root]["budget"] == budget
        assert 0 < rep["stack"][root]["bytes"] <= budget
    assert rep["stack"]["fw_node_tick"]["bytes"] <= 512  # the ceiling for the tick


def _graph(calls: dict[str, set[str]], frames: dict[str, int]) -> CallGraph:
    return CallGraph(frame=frames, qualifier=dict.fromkeys(frames, "static"), calls=calls)


def test_static_graph_sums_the_deepest_path():
    g = _graph({"a": {"b", "c"}, "b": {"c"}}, {"a": 8, "b": 16, "c": 4})
    assert g.worst_stack("a") == (28, ("a", "b", "c"))


@pytest.mark.parametrize(
    ("calls", "frames", "words"),
    [
        ({"a": {"__indirect_call"}}, {"a": 8}, "function pointer (a -> __indirect_call)"),
        ({"a": {"b"}, "b": {"memcpy"}}, {"a": 8, "b": 8}, "memcpy has no .su entry"),
        ({"a": {"b"}, "b": {"a"}}, {"a": 8, "b": 8}, "recursion through a"),
    ],
)  # fmt: skip
def test_unbounded_stack_is_refused(calls, frames, words):
    """Today's bug: an indirect or undefined callee counted 0 bytes and the bound was wrong."""
    with pytest.raises(ReportError, match=re.escape(words)):
        _graph(calls, frames).worst_stack("a")


def test_dynamic_frame_is_refused_bounded_is_not():
    g = _graph({"a": {"b"}}, {"a": 8, "b": 16})
    g.qualifier["b"] = "dynamic,bounded"
    assert g.worst_stack("a") == (24, ("a", "b"))
    g.qualifier["b"] = "dynamic"
    with pytest.raises(ReportError, match="b has a dynamic frame"):
        g.worst_stack("a")


CALLS_C = """\
void (*hook)(int);
void ext(int);
void via_pointer(int x);
void via_pointer(int x) { hook(x); }
void to_undefined(int x);
void to_undefined(int x) { ext(x + 1); ext(x); }
int with_vla(int n);
int with_vla(int n) { volatile int v[n]; v[0] = n; return v[0]; }
"""


def test_gcc_call_graph_of_pointer_undefined_and_vla_calls_is_refused(tmp_path):
    """The same three on what arm-none-eabi-gcc -fcallgraph-info=su really writes."""
    if shutil.which(port_report.CC) is None:
        pytest.skip("arm-none-eabi-gcc not installed (apt-get install gcc-arm-none-eabi)")
    src = tmp_path / "calls.c"
    src.write_text(CALLS_C)
    subprocess.run(
        [port_report.CC, *port_report.TARGET_FLAGS, *port_report.ANALYSIS_FLAGS, "-c", str(src)],
        cwd=tmp_path, check=True,
    )  # fmt: skip
    g = port_report.call_graph(tmp_path)
    for root, words in [
        ("via_pointer", "function pointer"),
        ("to_undefined", "ext has no .su entry"),
        ("with_vla", "dynamic frame"),
    ]:
        with pytest.raises(ReportError, match=words):
            g.worst_stack(root)


def test_check_fails_above_a_stack_budget(tmp_path, monkeypatch, capsys):
    """--check exits 1 when the tick's worst-case stack exceeds its budget (today it ignored
    the stack); the report says OVER BUDGET on that line."""
    if shutil.which(port_report.CC) is None:
        pytest.skip("arm-none-eabi-gcc not installed (apt-get install gcc-arm-none-eabi)")
    monkeypatch.setitem(port_report.STACK_BUDGETS, "fw_node_tick", 16)
    assert port_report.main(["--check", "--build", str(tmp_path)]) == 1
    line = next(x for x in capsys.readouterr().out.splitlines() if "  fw_node_tick " in x)
    assert "(budget 16 B: OVER BUDGET)" in line


def test_porting_guide_states_the_stack_budgets():
    """The budgets --check applies are the ones the porting guide's table gives."""
    text = README.read_text(encoding="utf-8")
    for root, budget in port_report.STACK_BUDGETS.items():
        assert re.search(rf"^\| `{root}` \|.*\| \*\*{budget} B\*\* \|$", text, re.M), root


def test_existing_json_is_refused_without_force(run, one_line_error, tmp_path):
    out = tmp_path / "report.json"
    out.write_text("precious")
    line = one_line_error(run("--json", str(out)))
    assert str(out) in line and "--force" in line and out.read_text() == "precious"
