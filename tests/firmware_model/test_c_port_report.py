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


# objdump -d --no-show-raw-insn of an M0 image, cut down: libgcc's __aeabi_lmul (two pushes),
# __aeabi_uidivmod (a tail branch into __udivsi3, which calls __aeabi_idiv0) and a function
# that branches through a register.
M0_OBJDUMP = """\

firmware.elf:     file format elf32-littlearm


Disassembly of section .text:

00008aa4 <__aeabi_lmul>:
    8aa4:	push	{r4, r5, r6, r7, lr}
    8aa6:	mov	lr, r9
    8abe:	push	{r7, lr}
    8ad6:	bls.n	8ae0 <__aeabi_lmul+0x3c>
    8af6:	pop	{r6, r7}
    8afc:	pop	{r4, r5, r6, r7, pc}

00008a98 <__aeabi_uidivmod>:
    8a98:	cmp	r1, #0
    8a9a:	beq.n	8a8c <__udivsi3+0x100>
    8a9c:	b.n	898c <__udivsi3>

0000898c <__udivsi3>:
    898c:	sub	sp, #8
    8a8c:	push	{r0, lr}
    8a90:	bl	8aa0 <__aeabi_idiv0>
    8a94:	pop	{r1, pc}

00008aa0 <__aeabi_idiv0>:
    8aa0:	bx	lr

00008b00 <through_pointer>:
    8b00:	push	{r4, lr}
    8b02:	blx	r3

00008b10 <alloca_like>:
    8b10:	str.w	lr, [sp, #-4]!
    8b14:	sub	sp, r0

00008b20 <one_push>:
    8b20:	str.w	lr, [sp, #-4]!
    8b24:	sub.w	sp, sp, #16
    8b28:	b.w	8aa4 <__aeabi_lmul>
"""


def test_library_frames_come_from_the_machine_code():
    funcs = port_report.disassembly(M0_OBJDUMP)
    assert port_report.machine_frame("__aeabi_lmul", funcs["__aeabi_lmul"]) == (28, set())
    assert port_report.machine_frame("__aeabi_uidivmod", funcs["__aeabi_uidivmod"]) == (
        0,
        {"__udivsi3"},
    )
    assert port_report.machine_frame("__udivsi3", funcs["__udivsi3"]) == (16, {"__aeabi_idiv0"})
    with pytest.raises(
        ReportError, match="through_pointer branches or moves sp through a register"
    ):
        port_report.machine_frame("through_pointer", funcs["through_pointer"])
    with pytest.raises(ReportError, match="alloca_like branches or moves sp"):
        port_report.machine_frame("alloca_like", funcs["alloca_like"])
    assert port_report.machine_frame("one_push", funcs["one_push"]) == (20, {"__aeabi_lmul"})


def test_library_callees_join_the_call_graph_and_undefined_ones_stay_refused():
    funcs = port_report.disassembly(M0_OBJDUMP)
    g = _graph({"tick": {"law", "__aeabi_uidivmod"}, "law": {"__aeabi_lmul"}},
               {"tick": 40, "law": 32})  # fmt: skip
    port_report.add_library_frames(g, funcs, ("tick",))
    # tick 40 + __aeabi_uidivmod 0 + __udivsi3 16 + __aeabi_idiv0 0 < tick 40 + law 32 + lmul 28
    assert g.worst_stack("tick") == (100, ("tick", "law", "__aeabi_lmul"))
    assert g.worst_stack("__aeabi_uidivmod") == (16, ("__aeabi_uidivmod", "__udivsi3"))
    g2 = _graph({"tick": {"memcpy"}}, {"tick": 40})
    port_report.add_library_frames(g2, funcs, ("tick",))  # memcpy: not in the image
    with pytest.raises(ReportError, match=r"memcpy has no \.su entry"):
        g2.worst_stack("tick")


def _core(cpu: str, tick: int, frame: int) -> dict:
    budgets = port_report.stack_budgets(cpu)
    return {
        "cpu": cpu, "flash": 3494, "ram": 154, "from_libraries": ["__aeabi_lmul"],
        "stack": {
            "fw_node_tick": {"bytes": tick, "budget": budgets["fw_node_tick"],
                             "path": ["fw_node_tick", "fw_tick"]},
            "fw_node_on_frame": {"bytes": frame, "budget": budgets["fw_node_on_frame"],
                                 "path": ["fw_node_on_frame"]},
        },
    }  # fmt: skip


def test_cores_table_one_per_core_and_its_budget():
    cores = {"cortex-m0": _core("cortex-m0", 348, 76), "cortex-m4": _core("cortex-m4", 256, 140)}
    text = port_report.format_cores(cores)
    blocks = [b.strip("\n") for b in text.split("\n\n") if b.strip()]
    assert [b.splitlines()[0].split()[0] for b in blocks] == ["cortex-m0", "cortex-m4"]
    m0 = blocks[0].splitlines()
    assert re.search(r"flash \(\.text \+ \.data\)\s+3494 B$", m0[1])
    assert re.search(r"RAM \(\.data \+ \.bss\)\s+154 B$", m0[2])
    assert "stack fw_node_tick" in m0[3] and "348 B  (budget 384 B: OK)" in m0[3]
    assert m0[3].endswith("fw_node_tick -> fw_tick")
    assert "76 B  (budget 160 B: OK)" in m0[4]  # the M0's own frame budget
    assert m0[5].split() == ["linked", "from", "libraries", "__aeabi_lmul"]
    m4 = blocks[1].splitlines()
    assert "140 B  (budget 128 B: OVER BUDGET)" in m4[4]
    assert not port_report.cores_within_budget(cores)
    assert port_report.cores_within_budget({"cortex-m0": cores["cortex-m0"]})


def test_cores_report_on_every_core(tmp_path):
    """--cores --check on the real toolchain: every core within its budgets, stack and
    instructions (every vector under QEMU -icount); the M0's tick goes through libgcc's
    __aeabi_lmul, bounded from its machine code."""
    for tool in (port_report.CC, port_report.QEMU, "make"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} not found (apt-get install gcc-arm-none-eabi "
                        "libnewlib-arm-none-eabi qemu-system-arm)")  # fmt: skip
    cores = port_report.cores_report(tmp_path)
    assert list(cores) == list(port_report.CORES)
    assert port_report.cores_within_budget(cores)
    assert cores["cortex-m0"]["stack"]["fw_node_tick"]["path"][-1] == "__aeabi_lmul"
    for cpu in port_report.CORES[1:]:
        assert cores[cpu]["from_libraries"] == []
    n_ticks = cores["cortex-m4"]["insn"]["roles"]["tick"]["n"]
    for cpu, c in cores.items():
        roles = c["insn"]["roles"]
        assert set(roles) == set(port_report.INSN_ROLES), cpu
        ticks = {roles[r]["n"] for r in ("tick", "tick_late", "tick_status")}
        assert ticks == {n_ticks} and n_ticks > 1000, cpu
        assert roles["frame"]["n"] > 3000, cpu  # every R record of edge_fw and random_fw
        for root, n in c["insn"]["max"].items():
            assert 0 < n <= port_report.insn_budgets(cpu)[root], (cpu, root)
    # The M0 divides ticks % 100 in libgcc: a tick count near 2^32 costs more there only.
    m0 = cores["cortex-m0"]["insn"]["roles"]
    assert m0["tick_late"]["max"] > m0["tick"]["max"]
    m4 = cores["cortex-m4"]["insn"]["roles"]
    assert m4["tick_late"]["max"] == m4["tick"]["max"]
    for cpu, c in cores.items():  # the FwStatus frame's packing on top of the worst tick
        roles = c["insn"]["roles"]
        assert roles["tick_status"]["max"] > roles["tick_late"]["max"], cpu


# The timing runner's output (make insn-cmX), cut down: 256 calls per reading at 40 ns per
# count; the empty functions take 2 instructions.
INSN_OUT = """\
I calib 256 100 640
I null 678 704
I frame vectors/edge_fw.txt 353 800
I tick vectors/edge_fw.txt 354 2000
I tick_late vectors/edge_fw.txt 354 2000
I frame vectors/edge_fw.txt 360 64
edge_fw                        1547 records: G 1 W 25 R 939 T 582; 0 mismatches
I tick vectors/random_fw.txt 381 2990
I tick_late vectors/random_fw.txt 381 3010
I tick_status vectors/edge_fw.txt 354 2400
I tick_status vectors/random_fw.txt 381 3400
total: 25668 records in 6 files, 0 mismatches: PASS (bit-exact)
"""
NULL = {"fw_node_tick": 2, "fw_node_on_frame": 2}


def test_insn_lines_become_instructions_per_call():
    roles = port_report.parse_insn(INSN_OUT, 40.0, NULL)
    tick, late, frame = roles["tick"], roles["tick_late"], roles["frame"]
    # 2000 counts x 40 / 256 = 312.5 -> 312 (round half to even) + 2; 2990 -> 467.19 -> 469
    assert (tick["n"], tick["min"], tick["max"]) == (2, 314, 469)
    assert tick["max_at"] == "random_fw.txt:381"
    assert tick["mean"] == (314 + 469) / 2 and tick["max_case"] == ""
    assert late["max"] == 472  # 3010 x 40 / 256 = 470.3
    assert roles["tick_status"]["max"] == 533  # 3400 x 40 / 256 = 531.25
    # 800 -> 125 + 2; 64 -> 10 + 2; the max is under edge_fw's RESET case
    assert (frame["min"], frame["max"], frame["max_at"]) == (12, 127, "edge_fw.txt:353")
    assert frame["max_case"].startswith("RESET: from FAULT and from RUN")
    assert frame["resolution"] == 2 * 40.0 / 256 < 0.5


@pytest.mark.parametrize(
    ("text", "words"),
    [
        (INSN_OUT.replace("I calib 256 100 640", "I calib 256 100 512"), "wrong board clock"),
        (INSN_OUT.replace("0 mismatches: PASS", "3 mismatches: FAIL"), "did not pass"),
        (INSN_OUT.replace("I calib 256 100 640\n", ""), "no `I calib` line"),
        ("\n".join(x for x in INSN_OUT.splitlines() if " frame " not in x), "expected `I`"),
        (INSN_OUT.replace("I tick_late", "I tock"), "unknown role"),
    ],
)  # fmt: skip
def test_insn_output_that_cannot_be_trusted_is_refused(text, words):
    with pytest.raises(ReportError, match=words):
        port_report.parse_insn(text, 40.0, NULL)


def test_check_fails_above_an_instruction_budget():
    """--cores --check fails when a core's worst case exceeds its instruction budget; the
    table says OVER BUDGET on that line and gives the worst vector."""
    roles = port_report.parse_insn(INSN_OUT, 40.0, NULL)
    budgets = {"fw_node_tick": 532, "fw_node_on_frame": 176}
    insn = {"ns_per_count": 40.0, "null_insns": NULL, "roles": roles, "budget": budgets,
            "max": {"fw_node_tick": 533, "fw_node_on_frame": 127}}  # fmt: skip
    core = _core("cortex-m4", 256, 32)
    core["insn"] = insn
    core["tick_bound"] = port_report.tick_bound("cortex-m4", 533, 127)
    assert not port_report.cores_within_budget({"cortex-m4": core})
    text = port_report.format_cores({"cortex-m4": core})
    assert "fw_node_tick max 533 (budget 532: OVER BUDGET)" in text
    assert "fw_node_on_frame max 127 (budget 176: OK)" in text
    assert re.search(r"fw_node_tick, ticks ~2\^32\s+2\s+314\s+393\.0\s+472  random_fw.txt:381",
                     text)  # fmt: skip
    assert "worst 1 ms tick (tick + 2 frames): 787 instructions" in text
    budgets["fw_node_tick"] = 533
    assert port_report.cores_within_budget({"cortex-m4": core})


def test_tick_bound_in_cycles_and_percent():
    b = port_report.tick_bound("cortex-m4", 468, 137)
    assert b["instructions"] == 468 + 2 * 137
    assert b["cycles"] == 742 * 3.0 and b["hz"] == 168_000_000
    assert b["load_percent"] == pytest.approx(100 * 2226 / 168_000)


def test_core_targets_are_the_makefiles():
    text = (README.parent / "Makefile").read_text(encoding="utf-8")
    cores = re.search(r"^CORES := (.*)$", text, re.M)
    assert cores is not None
    assert [port_report.core_target(c) for c in port_report.CORES] == cores.group(1).split()


def test_porting_guide_states_the_instruction_budgets():
    """The instruction budgets --check applies are the porting guide's, per core."""
    text = README.read_text(encoding="utf-8")
    for cpu in port_report.CORES:
        for root, budget in port_report.insn_budgets(cpu).items():
            row = rf"^\| `{cpu}` \| `{root}` \|.*\| \*\*{budget}\*\* \|$"
            assert re.search(row, text, re.M), (cpu, root)


def test_porting_guide_states_the_m0_budgets():
    text = README.read_text(encoding="utf-8")
    for cpu, budgets in port_report.CORE_STACK_BUDGETS.items():
        for root, budget in budgets.items():
            assert re.search(rf"^\| `{cpu}` \| `{root}` \|.*\| \*\*{budget} B\*\* \|$", text, re.M)
