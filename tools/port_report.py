"""Cross-compile the C twin for Cortex-M4 and print its flash, RAM and stack figures.

Usage::

    python -m tools.port_report [--build DIR] [--check] [--json FILE] [--cores]
                                [--pil [--pil-ticks N]]

Compiles ``firmware_model/c`` with ``arm-none-eabi-gcc -mcpu=cortex-m4
-mthumb -O2 -ffunction-sections -fdata-sections -fstack-usage
-fcallgraph-info=su`` (and the project's -std=c99 warning set with -Werror)
into a temporary directory (or ``--build DIR``), then reports

* ``.text``/``.data``/``.bss`` (``arm-none-eabi-size``) of the controller
  (smc_q15.o + q15.o), the supervisor (fw.o + e2e_p2.o), the node glue
  (fw_node.o) and the cantools-generated codec (tlfm.o), and of a linked
  image of the whole firmware with ``--gc-sections`` (what a target carries);
* the flash of the step itself: the functions ``smc_step_q15`` reaches in the
  call graph, against the 1 KiB budget;
* ``sizeof(smc_q15_t)`` (the controller's RAM, budget 64 B) and ``sizeof(fw_t)``,
  read from the cross-compiled ``test/abi.c`` (byte arrays whose symbol size
  is the struct size);
* the worst-case stack of each entry point: the largest sum of static frame
  sizes (``.su``) along a call-graph path (``.ci``). The analysis refuses what
  it cannot bound: recursion, a call through a function pointer (gcc's
  ``__indirect_call``), a callee with no ``.su`` entry (a library or undefined
  function, which would otherwise count 0 bytes) and a dynamic frame (alloca,
  a VLA); each is a ReportError, exit 2.

``--cores`` adds one table per core of `CORES` (Cortex-M0, M3, M4, M7, M33; the cores of
``make test-cm0`` ... ``test-cm33``): the same build with that core's ``-mcpu``, its
linked firmware's flash (.text + .data) and RAM (.data + .bss), and the worst-case stack
of the tick and the frame handler against that core's budget (`stack_budgets`). On the M0
the 64-bit products call libgcc's ``__aeabi_lmul``, which has no ``.su`` entry: a library
function the linked image defines gets its frame from its machine code (every push and
``sub sp`` summed, `machine_frame`) and its callees from its branches; one that branches
through a register is refused.

``--cores`` also gives each core's instructions per call of the tick and of the frame
handler on every golden vector (`insn_report`: ``make insn-cmX``, the vector runner
under QEMU ``-icount shift=0``; each tick also with ``fw_t.ticks`` near 2^32 and with the
FwStatus frame due): min, mean, max and the worst vector, exact to the instruction
(`parse_insn`), against that core's budget (`insn_budgets`), and the worst 1 ms tick
(tick + 2 frames) in cycles and % at `CORE_CLOCKS`. It needs qemu-system-arm.

``--pil`` adds the firmware image (``make target``: its sizes and stack
reservation) and its measured cycle profile: the image runs under QEMU
mps2-an386 with ``-icount shift=0`` in a lock-step run of ``--pil-ticks``
ticks (default 2050) and reports FwProfile frames; one SysTick count there is
40 guest instructions. The report turns the instructions per 1 ms tick into
cycles on a real Cortex-M4 with the CPI bounds of `CPI_BOUNDS` (flash wait
states, no cache) and prints the headroom at 168 MHz and 16 MHz.

``--check`` exits 1 when a budget is exceeded: the step's flash, sizeof(smc_q15_t), and
the worst-case stack of the tick and the frame handler (`STACK_BUDGETS`, the porting
guide's table; with --cores, each core's, and each core's instructions per call,
`INSN_BUDGETS`: deterministic counts, not times); it never judges the --pil profile. An
existing ``--json`` file is replaced only with ``--force``. If
arm-none-eabi-gcc is missing, says how to install it and exits 2.
"""

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from rig.cli import EXIT_CODES_HELP, EXIT_FAILED_EXPECTATION, EXIT_USAGE, CliError, check_output

PROG = "python -m tools.port_report"
REPO = Path(__file__).resolve().parent.parent
C_DIR = REPO / "firmware_model" / "c"
CC = "arm-none-eabi-gcc"
SIZE = "arm-none-eabi-size"
NM = "arm-none-eabi-nm"
OBJDUMP = "arm-none-eabi-objdump"
TARGET_OPT = ("-mthumb", "-O2", "-ffunction-sections", "-fdata-sections")
TARGET_CPU = "cortex-m4"  # the report's core; --cores adds the others
TARGET_FLAGS = (f"-mcpu={TARGET_CPU}", *TARGET_OPT)
# The five cores of `make test-cm0` ... `test-cm33` (firmware_model/c/Makefile CORES).
CORES = ("cortex-m0", "cortex-m3", "cortex-m4", "cortex-m7", "cortex-m33")
ANALYSIS_FLAGS = ("-fstack-usage", "-fcallgraph-info=su")
# The strict set of firmware_model/c/Makefile's WARN.
WARN_FLAGS = (
    "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wsign-conversion", "-Wshadow",
    "-Wcast-qual", "-Wstrict-prototypes", "-Wmissing-prototypes", "-Werror",
)  # fmt: skip
SOURCES = (
    "q15.c",
    "smc_q15.c",
    "e2e_p2.c",
    "xcp_key.c",
    "xcp.c",
    "fw.c",
    "fw_node.c",
    "generated/tlfm.c",
    "test/abi.c",
)
GROUPS = (
    ("controller", ("smc_q15.o", "q15.o")),
    ("supervisor", ("fw.o", "e2e_p2.o")),
    ("node glue", ("fw_node.o",)),
    ("XCP slave", ("xcp.o", "xcp_key.o")),
    ("codec (generated)", ("tlfm.o",)),
)
STEP_ROOT = "smc_step_q15"
STACK_ROOTS = ("smc_step_q15", "fw_tick", "fw_node_tick", "fw_rx", "fw_node_on_frame")
FIRMWARE_ROOTS = ("fw_init", "fw_reset", "fw_node_on_frame", "fw_node_tick", "fw_node_both_fresh")
STEP_FLASH_BUDGET = 1024  # bytes
# Worst-case stack budgets of the entry points a port calls, on the M4 (bytes; the porting
# guide, firmware_model/c/README.md, states them): the 1 kHz tick and the frame handler. The
# frame handler's is 128 B since it carries the XCP slave (fw_node_on_frame -> xcp_on_cto:
# the command handlers, 100 B on the M4), up from 64 B for fw_rx's 32 B.
STACK_BUDGETS = {"fw_node_tick": 384, "fw_node_on_frame": 128}
# Where another core needs more (the porting guide's table per core): the M0 calls libgcc's
# __aeabi_lmul for the 64-bit products, and its Thumb-1 code keeps fewer values in registers.
CORE_STACK_BUDGETS = {"cortex-m0": {"fw_node_tick": 384, "fw_node_on_frame": 160}}
CORE_ROOTS = ("fw_node_tick", "fw_node_on_frame")  # what --cores tabulates: tick, frame
# Instructions per call, on every golden vector (`make insn-cmX`, QEMU -icount shift=0), the
# porting guide's budgets: the tick (fw_node_tick) and one frame (fw_node_on_frame).
INSN_BUDGETS = {"fw_node_tick": 640, "fw_node_on_frame": 176}
# The M0 has no 64-bit multiply (libgcc's __aeabi_lmul) and no divider (__aeabi_uidivmod).
CORE_INSN_BUDGETS = {"cortex-m0": {"fw_node_tick": 1664, "fw_node_on_frame": 224}}
# The runner's `I` lines: the tick; the tick with fw_t.ticks near 2^32 (the same ticks % 100),
# and with the FwStatus frame due (test/insn_measure.c); one frame.
INSN_ROLES = {"tick": "fw_node_tick", "tick_late": "fw_node_tick",
              "tick_status": "fw_node_tick", "frame": "fw_node_on_frame"}  # fmt: skip
INSN_NULL = {"fw_node_tick": "null_tick", "fw_node_on_frame": "null_frame"}  # insn_measure.c
# Virtual ns per SysTick count of each core's QEMU board (processor clock; 1 instruction per
# ns under -icount shift=0): MPS2 25 MHz, AN505 20 MHz, micro:bit nRF51 16 MHz. The runner's
# `I calib` line checks it on a block of known length.
NS_PER_COUNT = {"cortex-m0": 62.5, "cortex-m3": 40.0, "cortex-m4": 40.0, "cortex-m7": 40.0,
                "cortex-m33": 50.0}  # fmt: skip
# A worst-case tick in cycles: a clock, its flash wait states, a CPI upper bound, per core
# (the porting guide's table states why): Hz, wait states, CPI, an example part.
CORE_CLOCKS = {
    "cortex-m0": (16_000_000, 0, 3.0, "nRF51822"),
    "cortex-m3": (72_000_000, 2, 3.0, "STM32F103"),
    "cortex-m4": (168_000_000, 5, 3.0, "STM32F407"),
    "cortex-m7": (216_000_000, 7, 3.0, "STM32F746, ART and I-cache on"),
    "cortex-m33": (110_000_000, 5, 3.0, "STM32L552"),
}
INDIRECT_CALL = "__indirect_call"  # gcc -fcallgraph-info's node for a call through a pointer
QEMU = "qemu-system-arm"
INSN_PER_COUNT = 40  # QEMU -icount shift=0: 1 instruction per ns; SysTick at 25 MHz: 40 ns
TICK_S = 1e-3
FRAMES_PER_TICK = 2  # the two sensor frames each tick handles
# Cycles per instruction, upper bounds for this code on a real Cortex-M4 running from flash
# without a cache: (clock Hz, flash wait states, CPI). The M4 retires most Thumb-2 ALU and
# multiply-accumulate instructions (SMLAL, UMULL) in 1 cycle, loads in 2, taken branches in
# 2-4; with wait states each taken branch also refills the fetch line from flash (128-bit
# lines, ~4-8 Thumb instructions each, on an STM32F4 without its ART cache).
CPI_BOUNDS = ((168_000_000, 5, 3.0), (16_000_000, 0, 1.5))
SMC_RAM_BUDGET = 64  # bytes

# A translation unit that calls every firmware entry point, so --gc-sections keeps exactly
# what a target image carries (and drops, e.g., cantools' unused *_is_in_phys_range).
ENTRY_C = """\
#include "fw_node.h"
#include "smc_gains_paper.h"

static fw_t fw;
static const smc_q15_t gains = SMC_GAINS_PAPER;
volatile uint8_t port_rx_data[8];
volatile uint32_t port_sink;

void port_entry(void);
void port_entry(void)
{
    const fw_config_t cfg = {3u, true, 10u, XCP_MAX_DTO_DEFAULT};
    uint8_t data[8];
    fw_out_t out;
    fw_frame_t frames[FW_NODE_MAX_FRAMES];
    uint32_t i;

    (void)fw_init(&fw, &cfg, &gains);
    for (i = 0u; i < 8u; i++) {
        data[i] = port_rx_data[i];
    }
    port_sink = fw_node_on_frame(&fw, port_sink, false, false, false, data, 8u);
    if (fw_node_both_fresh(&fw)) {
        port_sink = fw_node_tick(&fw, &out, frames) + (uint32_t)out.u1 + frames[0].data[0];
    }
    if (port_sink == 0u) {
        fw_reset(&fw);
    }
}
"""


class ReportError(Exception):
    """A build or tool step failed; the message says which and why."""


@dataclass
class CallGraph:
    frame: dict[str, int] = field(default_factory=dict)  # static frame size, bytes
    qualifier: dict[str, str] = field(default_factory=dict)  # static, dynamic,bounded, dynamic
    calls: dict[str, set[str]] = field(default_factory=dict)

    def reach(self, root: str) -> set[str]:
        seen: set[str] = set()
        todo = [root]
        while todo:
            fn = todo.pop()
            if fn in seen:
                continue
            seen.add(fn)
            todo += sorted(self.calls.get(fn, ()))
        return seen

    def frame_of(self, fn: str, path: tuple[str, ...]) -> int:
        """``fn``'s frame; a ReportError where there is no static bound for it."""
        via = " -> ".join((*path, fn))
        if fn == INDIRECT_CALL:
            raise ReportError(f"a call through a function pointer ({via}): no static stack bound")
        if fn not in self.frame:
            raise ReportError(
                f"{fn} has no .su entry (a library or undefined function; {via}): "
                "no static stack bound"
            )
        if self.qualifier[fn] == "dynamic":
            raise ReportError(f"{fn} has a dynamic frame (alloca, a VLA; {via}): no static bound")
        return self.frame[fn]

    def worst_stack(self, fn: str, path: tuple[str, ...] = ()) -> tuple[int, tuple[str, ...]]:
        """Largest sum of frames from ``fn`` down; refuses what it cannot bound (frame_of)."""
        if fn in path:
            raise ReportError(f"recursion through {fn}: no static stack bound")
        own = self.frame_of(fn, path)
        best: tuple[int, tuple[str, ...]] = (own, (fn,))
        for callee in sorted(self.calls.get(fn, ())):
            depth, chain = self.worst_stack(callee, (*path, fn))
            if own + depth > best[0]:
                best = (own + depth, (fn, *chain))
        return best


def _run(cmd: list[str], cwd: Path | None = None) -> str:
    r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, check=False)
    if r.returncode != 0:
        raise ReportError(f"{' '.join(cmd)} failed:\n{r.stdout}{r.stderr}")
    return r.stdout


def stack_budgets(cpu: str) -> dict[str, int]:
    return CORE_STACK_BUDGETS.get(cpu, STACK_BUDGETS)


def target_flags(cpu: str) -> tuple[str, ...]:
    return (f"-mcpu={cpu}", *TARGET_OPT)


def compile_all(build: Path, cpu: str = TARGET_CPU) -> list[Path]:
    objs = []
    for src in SOURCES:
        obj = build / (Path(src).stem + ".o")
        _run(
            [
                CC,
                *WARN_FLAGS,
                *target_flags(cpu),
                *ANALYSIS_FLAGS,
                "-c",
                str(C_DIR / src),
                "-o",
                str(obj),
            ],
            cwd=build,
        )
        objs.append(obj)
    return objs


def link_image(build: Path, objs: list[Path], cpu: str = TARGET_CPU) -> Path:
    entry = build / "port_entry.c"
    entry.write_text(ENTRY_C, encoding="ascii")
    entry_o = build / "port_entry.o"
    _run([CC, *WARN_FLAGS, *target_flags(cpu), f"-I{C_DIR}", "-c", str(entry), "-o", str(entry_o)])
    elf = build / "firmware.elf"
    fw_objs = [o for o in objs if o.name != "abi.o"]
    _run(
        [CC, *target_flags(cpu), "-nostartfiles", "--specs=nano.specs", "-Wl,--gc-sections",
         "-Wl,--entry=port_entry", "-o", str(elf), str(entry_o), *map(str, fw_objs)]
    )  # fmt: skip
    return elf


def sizes(paths: list[Path]) -> dict[str, tuple[int, int, int]]:
    out = _run([SIZE, "-B", *map(str, paths)])
    result = {}
    for line in out.splitlines()[1:]:
        text, data, bss, _dec, _hex, name = line.split()
        result[Path(name).name] = (int(text), int(data), int(bss))
    return result


def symbol_sizes(paths: list[Path]) -> dict[str, int]:
    out = _run([NM, "--print-size", "--defined-only", *map(str, paths)])
    result: dict[str, int] = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 4:
            result[parts[3]] = int(parts[1], 16)
    return result


def undefined(paths: list[Path]) -> set[str]:
    out = _run([NM, "--undefined-only", *map(str, paths)])
    return {line.split()[-1] for line in out.splitlines() if line.strip().startswith("U ")}


def call_graph(build: Path) -> CallGraph:
    g = CallGraph()
    node = re.compile(r'node: \{ title: "(\w+)" label: "[^"]*\\n(\d+) bytes \(([\w,]+)\)"')
    edge = re.compile(r'edge: \{ sourcename: "(\w+)" targetname: "(\w+)"')
    for ci in sorted(build.glob("*.ci")):
        text = ci.read_text()
        for name, size, qual in node.findall(text):
            g.frame[name] = int(size)
            g.qualifier[name] = qual
        for src, dst in edge.findall(text):
            g.calls.setdefault(src, set()).add(dst)
    return g


FUNCTION = re.compile(r"^[0-9a-f]+ <([\w.$]+)>:$")
INSN = r"^\s*[0-9a-f]+:\s+"
PUSH = re.compile(INSN + r"(?:push|stmdb\s+sp!,)(?:\.w)?\s+\{([^}]*)\}")
PUSH_ONE = re.compile(INSN + r"str(?:\.w)?\s+\w+,\s+\[sp,\s+#-(\d+)\]!")
SUB_SP = re.compile(INSN + r"sub(?:\.w)?\s+sp,\s+(?:sp,\s+)?#(\d+)")
BRANCH = re.compile(INSN + r"b[a-z]*(?:\.[nw])?\s+[0-9a-f]+ <([\w.$]+)(?:\+0x[0-9a-f]+)?>")
# No static bound: a branch through a register, or sp moved by a register (alloca).
UNBOUNDED = re.compile(
    INSN + r"(?:blx\s+r|bx\s+(?!lr\b)|mov\s+pc,|ldr(?:\.w)?\s+pc,|(?:sub|add)\S*\s+sp,.*\br\d)"
)


def disassembly(text: str) -> dict[str, list[str]]:
    """``objdump -d`` output split by function: name -> its instruction lines."""
    funcs: dict[str, list[str]] = {}
    lines: list[str] = []
    for line in text.splitlines():
        m = FUNCTION.match(line)
        if m is not None:
            lines = funcs.setdefault(m.group(1), [])
        elif line.strip():
            lines.append(line)
    return funcs


def machine_frame(name: str, code: list[str]) -> tuple[int, set[str]]:
    """Bound of a library function's frame from its machine code, and the functions it
    branches to. Every push and ``sub sp`` counts, pops never (an upper bound for the
    straight-line helpers of libgcc); a branch through a register or an sp moved by a
    register has no bound (ReportError)."""
    frame = 0
    calls: set[str] = set()
    for line in code:
        if UNBOUNDED.match(line):
            raise ReportError(
                f"{name} branches or moves sp through a register ({line.strip()}): no bound"
            )
        push = PUSH.match(line)
        if push is not None:
            frame += 4 * len(push.group(1).split(","))
        for one in (PUSH_ONE.match(line), SUB_SP.match(line)):
            if one is not None:
                frame += int(one.group(1))
        branch = BRANCH.match(line)
        if branch is not None and branch.group(1) != name:
            calls.add(branch.group(1))
    return frame, calls


def add_library_frames(g: CallGraph, funcs: dict[str, list[str]], roots: tuple[str, ...]) -> None:
    """Give the library functions the roots reach (libgcc's __aeabi_lmul, __aeabi_uidivmod
    on the M0) their frames from the linked image's machine code: they have no .su entry.
    What the image does not define stays without one, and worst_stack refuses it."""
    todo = sorted({f for root in roots for f in g.reach(root)} - set(g.frame))
    while todo:
        fn = todo.pop()
        if fn in g.frame or fn not in funcs:
            continue
        g.frame[fn], callees = machine_frame(fn, funcs[fn])
        g.qualifier[fn] = "static"
        g.calls[fn] = callees
        todo += sorted(callees - set(g.frame))


def report(build: Path, cpu: str = TARGET_CPU) -> dict:
    objs = compile_all(build, cpu)
    elf = link_image(build, objs, cpu)
    per_obj = sizes(objs)
    image = sizes([elf])["firmware.elf"]
    syms = symbol_sizes(objs)
    g = call_graph(build)
    code = disassembly(_run([OBJDUMP, "-d", "--no-show-raw-insn", str(elf)]))
    add_library_frames(g, code, STACK_ROOTS)
    entry_syms = set(symbol_sizes([build / "port_entry.o"]))
    from_libs = sorted(set(symbol_sizes([elf])) - set(syms) - entry_syms)
    from_libs = [f for f in from_libs if not f.startswith(("_", "$")) or f.startswith("__aeabi")]
    libcalls = sorted(undefined([o for o in objs if o.name != "abi.o"]) - set(syms))
    step_fns = sorted(g.reach(STEP_ROOT) & set(syms))
    step_flash = sum(syms[f] for f in step_fns)
    step_libcalls = sorted(g.reach(STEP_ROOT) - set(syms))
    firmware_fns: set[str] = set()
    for root in FIRMWARE_ROOTS:
        firmware_fns |= g.reach(root)
    codec_fns = sorted(f for f in firmware_fns if f.startswith("tlfm_") and f in syms)
    stacks = {}
    for root in STACK_ROOTS:
        depth, chain = g.worst_stack(root)
        dynamic = sorted(f for f in g.reach(root) if g.qualifier.get(f, "static") != "static")
        stacks[root] = {"bytes": depth, "path": list(chain), "not_static": dynamic,
                        "budget": stack_budgets(cpu).get(root)}  # fmt: skip
    version = _run([CC, "--version"]).splitlines()[0]
    return {
        "compiler": version,
        "cpu": cpu,
        "flags": " ".join((*target_flags(cpu), *ANALYSIS_FLAGS)),
        "objects": {
            k: dict(zip(("text", "data", "bss"), v, strict=True)) for k, v in per_obj.items()
        },
        "groups": {
            name: dict(
                zip(
                    ("text", "data", "bss"),
                    [sum(per_obj[o][i] for o in members) for i in range(3)],
                    strict=True,
                ),
                objects=list(members),
            )
            for name, members in GROUPS
        },
        "codec_used": {f: syms[f] for f in codec_fns},
        "image": dict(zip(("text", "data", "bss"), image, strict=True), from_libraries=from_libs),
        "step": {"functions": {f: syms[f] for f in step_fns}, "flash": step_flash,
                 "budget": STEP_FLASH_BUDGET, "libcalls": step_libcalls},
        "sizeof": {
            "smc_q15_t": syms["abi_bytes_smc_q15_t"],
            "smc_link_q15_t": syms["abi_bytes_smc_link_q15_t"],
            "fw_t": syms["abi_bytes_fw_t"],
            "smc_budget": SMC_RAM_BUDGET,
        },
        "stack": stacks,
        "libcalls": libcalls,
    }  # fmt: skip


def format_report(r: dict) -> str:
    ok = {True: "OK", False: "OVER BUDGET"}
    lines = [
        f"Cortex-M4 port report ({r['compiler']})",
        f"flags: {r['flags']}",
        "",
        f"{'group':<20} {'objects':<22} {'.text':>7} {'.data':>6} {'.bss':>6}",
    ]
    for name, g in r["groups"].items():
        objs = " ".join(g["objects"])
        lines.append(f"{name:<20} {objs:<22} {g['text']:>7} {g['data']:>6} {g['bss']:>6}")
    img = r["image"]
    lines.append(
        f"{'linked firmware':<20} {'--gc-sections image':<22} "
        f"{img['text']:>7} {img['data']:>6} {img['bss']:>6}"
    )
    lines.append("  (.text includes .rodata: the CRC table, DataIDLists, fault table; the image")
    lines.append("   also holds the report's 52 B gains and its entry function port_entry)")
    lines.append(f"  linked from libraries: {', '.join(img['from_libraries']) or 'nothing'}")
    used = ", ".join(f"{f} {n}" for f, n in r["codec_used"].items())
    lines += ["", f"codec functions the firmware calls: {used} B"]
    st = r["step"]
    fns = " + ".join(f"{f} {n}" for f, n in st["functions"].items())
    lines += [
        "",
        f"step flash: {fns} = {st['flash']} B (budget {st['budget']} B): "
        f"{ok[st['flash'] <= st['budget']]}",
        f"step library calls: {', '.join(st['libcalls']) or 'none'}",
    ]
    sz = r["sizeof"]
    lines += [
        f"step state: sizeof(smc_q15_t) = {sz['smc_q15_t']} B "
        f"(2 x smc_link_q15_t {sz['smc_link_q15_t']} B + run state; budget {sz['smc_budget']} B): "
        f"{ok[sz['smc_q15_t'] <= sz['smc_budget']]}",
        f"firmware state: sizeof(fw_t) = {sz['fw_t']} B",
        "",
        "worst-case stack (static frames from .su along the .ci call graph):",
    ]
    for root, s in r["stack"].items():
        note = f"; not static: {', '.join(s['not_static'])}" if s["not_static"] else ""
        if s["budget"] is not None:
            note += f"  (budget {s['budget']} B: {ok[s['bytes'] <= s['budget']]})"
        lines.append(f"  {root:<18} {s['bytes']:>4} B  {' -> '.join(s['path'])}{note}")
    lines.append(
        f"library calls (all objects): {', '.join(r['libcalls']) or 'none'}"
        + ("  [soft-float: only cantools' unused *_is_in_phys_range]"
           if any(c.startswith("__aeabi_d") for c in r["libcalls"]) else "")
    )  # fmt: skip
    return "\n".join(lines)


def within_budget(r: dict) -> bool:
    stacks = r["stack"].values()
    return (
        r["step"]["flash"] <= r["step"]["budget"]
        and r["sizeof"]["smc_q15_t"] <= r["sizeof"]["smc_budget"]
        and all(s["bytes"] <= s["budget"] for s in stacks if s["budget"] is not None)
    )


def core_summary(r: dict) -> dict:
    """One core's row of ``--cores``: the linked firmware's flash and RAM, the entry
    points' worst-case stack, from a ``report`` of that core."""
    img = r["image"]
    return {
        "cpu": r["cpu"],
        "flash": img["text"] + img["data"],
        "ram": img["data"] + img["bss"],
        "from_libraries": img["from_libraries"],
        "stack": {root: r["stack"][root] for root in CORE_ROOTS},
    }


def cores_report(build: Path) -> dict[str, dict]:
    """``report`` and ``insn_report`` on each of CORES, each in its own subdirectory of
    ``build``."""
    out = {}
    with ThreadPoolExecutor() as pool:  # the QEMU runs in parallel with the stack builds
        insn = {cpu: pool.submit(insn_report, build / cpu / "insn", cpu) for cpu in CORES}
        for cpu in CORES:
            sub = build / cpu
            sub.mkdir(parents=True, exist_ok=True)
            out[cpu] = core_summary(report(sub, cpu))
        for cpu in CORES:
            out[cpu]["insn"] = insn[cpu].result()
            m = out[cpu]["insn"]["max"]
            out[cpu]["tick_bound"] = tick_bound(cpu, m["fw_node_tick"], m["fw_node_on_frame"])
    return out


def format_cores(cores: dict[str, dict]) -> str:
    ok = {True: "OK", False: "OVER BUDGET"}
    lines = []
    for cpu, c in cores.items():
        lines += [
            "",
            f"{cpu} (-mcpu={cpu} {' '.join(TARGET_OPT)}; linked firmware, --gc-sections)",
            f"  {'flash (.text + .data)':<28} {c['flash']:>5} B",
            f"  {'RAM (.data + .bss)':<28} {c['ram']:>5} B",
        ]
        for root, s in c["stack"].items():
            budget = f"budget {s['budget']} B: {ok[s['bytes'] <= s['budget']]}"
            lines.append(
                f"  {'stack ' + root:<28} {s['bytes']:>5} B  ({budget})  {' -> '.join(s['path'])}"
            )
        libs = ", ".join(c["from_libraries"]) or "nothing"
        lines.append(f"  {'linked from libraries':<28} {libs}")
        if "insn" in c:
            lines += format_insn(c["insn"], c["tick_bound"])
    return "\n".join(lines)


def format_insn(insn: dict, bound: dict) -> list[str]:
    ok = {True: "OK", False: "OVER BUDGET"}
    any_role = next(iter(insn["roles"].values()))
    lines = [
        f"  instructions per call, every vector (QEMU -icount shift=0; "
        f"{insn['ns_per_count']:g} per SysTick count, exact: < {any_role['resolution']:.2f} "
        "before rounding):",
        f"    {'':<26} {'n':>5} {'min':>5} {'mean':>7} {'max':>5}  worst vector",
    ]
    what = {"tick": "fw_node_tick", "tick_late": "fw_node_tick, ticks ~2^32",
            "tick_status": "fw_node_tick, FwStatus due", "frame": "fw_node_on_frame"}  # fmt: skip
    for role, r in insn["roles"].items():
        case = f" ({r['max_case']})" if r["max_case"] else ""
        lines.append(
            f"    {what[role]:<26} {r['n']:>5} {r['min']:>5} {r['mean']:>7.1f} {r['max']:>5}  "
            f"{r['max_at']}{case}"
        )
    for root, budget in insn["budget"].items():
        n = insn["max"][root]
        lines.append(f"    {root} max {n} (budget {budget}: {ok[n <= budget]})")
    lines.append(
        f"    worst 1 ms tick (tick + {FRAMES_PER_TICK} frames): {bound['instructions']} "
        f"instructions; at {bound['hz'] / 1e6:g} MHz, {bound['wait_states']} WS, "
        f"CPI <= {bound['cpi']:g} ({bound['part']}): <= {bound['cycles']:.0f} cycles, "
        f"{bound['load_percent']:.2f} % of 1 ms"
    )
    return lines


def cores_within_budget(cores: dict[str, dict]) -> bool:
    stacks = all(s["bytes"] <= s["budget"] for c in cores.values() for s in c["stack"].values())
    insn = all(
        n <= c["insn"]["budget"][root] for c in cores.values() if "insn" in c
        for root, n in c["insn"]["max"].items()
    )  # fmt: skip
    return stacks and insn


def insn_budgets(cpu: str) -> dict[str, int]:
    return CORE_INSN_BUDGETS.get(cpu, INSN_BUDGETS)


def core_target(cpu: str) -> str:
    """The Makefile's core name: cortex-m33 -> cm33."""
    return "cm" + cpu.removeprefix("cortex-m")


def function_lengths(funcs: dict[str, list[str]], names: dict[str, str]) -> dict[str, int]:
    """Instructions of each empty function (``INSN_NULL``) in the runner's disassembly."""
    out = {}
    for root, fn in names.items():
        if fn not in funcs:
            raise ReportError(f"{fn} is not in the timing runner: test/insn_measure.c changed?")
        out[root] = len(funcs[fn])
    return out


def vector_case(path: Path, line: int) -> str:
    """The ``# case`` comment a vector record falls under ('' before the first one)."""
    case = ""
    with path.open(encoding="ascii") as f:
        for n, text in enumerate(f, start=1):
            if n >= line:
                break
            if text.startswith("# case "):
                case = text[len("# case ") :].strip()
    return case


def parse_insn(text: str, ns_per_count: float, null: dict[str, int]) -> dict:
    """The timing runner's output as instructions per call, by entry point.

    Each ``I ROLE FILE LINE COUNTS`` is INSN_REPEAT calls less the empty function's loop:
    ``COUNTS * ns_per_count / K`` instructions to within 2 counts / K (< 0.5 instruction,
    so rounding gives the exact integer) plus the empty function's own instructions.
    The ``I calib K NOPS COUNTS`` line must give NOPS instructions to within 2 counts."""
    if not re.search(r"^total: .* 0 mismatches: PASS", text, re.M):
        raise ReportError(f"the timing runner did not pass the vectors:\n{text[-2000:]}")
    calib = re.search(r"^I calib (\d+) (\d+) (\d+)$", text, re.M)
    if calib is None:
        raise ReportError("the timing runner printed no `I calib` line")
    k, nops, counts = map(int, calib.groups())
    if abs(counts * ns_per_count - k * nops) >= 2 * ns_per_count:
        raise ReportError(
            f"calibration: {k} x {nops} instructions took {counts} counts, not "
            f"{k * nops / ns_per_count:.1f} at {ns_per_count} ns per count: wrong board clock"
        )
    by_role: dict[str, list[tuple[int, str, int]]] = {}
    for role, file, line, n in re.findall(r"^I (\w+) (\S+) (\d+) (-?\d+)$", text, re.M):
        if role == "calib":
            continue
        if role not in INSN_ROLES:
            raise ReportError(f"unknown role in the timing runner's output: {role}")
        insn = round(int(n) * ns_per_count / k) + null[INSN_ROLES[role]]
        by_role.setdefault(role, []).append((insn, file, int(line)))
    if set(by_role) != set(INSN_ROLES):
        raise ReportError(f"expected `I` lines for {sorted(INSN_ROLES)}, got {sorted(by_role)}")
    resolution = 2 * ns_per_count / k
    return {role: insn_stats(v, resolution) for role, v in by_role.items()}


def insn_stats(figures: list[tuple[int, str, int]], resolution: float) -> dict:
    values = [f[0] for f in figures]
    worst = max(figures, key=lambda f: f[0])  # the first record at the max
    best = min(figures, key=lambda f: f[0])
    return {"n": len(values), "min": best[0], "mean": sum(values) / len(values),
            "max": worst[0], "max_at": f"{Path(worst[1]).name}:{worst[2]}",
            "max_case": vector_case(C_DIR / worst[1], worst[2]),
            "min_at": f"{Path(best[1]).name}:{best[2]}", "resolution": resolution}  # fmt: skip


def insn_report(build: Path, cpu: str) -> dict:
    """``make insn-cmX`` for ``cpu`` (QEMU -icount shift=0): instructions per tick and per
    frame on every golden vector, each entry point against its budget."""
    if shutil.which(QEMU) is None:
        raise ReportError(f"{QEMU} not found (apt-get install qemu-system-arm)")
    core = core_target(cpu)
    out = _run(["make", "-s", "-C", str(C_DIR), f"BUILD={build}", f"insn-{core}"])
    elf = build / f"insn_runner_{core}.elf"
    funcs = disassembly(_run([OBJDUMP, "-d", "--no-show-raw-insn", str(elf)]))
    null = function_lengths(funcs, INSN_NULL)
    roles = parse_insn(out, NS_PER_COUNT[cpu], null)
    budgets = insn_budgets(cpu)
    return {"ns_per_count": NS_PER_COUNT[cpu], "null_insns": null, "roles": roles,
            "max": {root: max(r["max"] for role, r in roles.items() if INSN_ROLES[role] == root)
                    for root in budgets},
            "budget": budgets}  # fmt: skip


def tick_bound(cpu: str, tick_max: int, frame_max: int) -> dict:
    """The worst 1 ms tick (the tick + FRAMES_PER_TICK frames) in cycles at CORE_CLOCKS."""
    hz, ws, cpi, part = CORE_CLOCKS[cpu]
    insn = tick_max + FRAMES_PER_TICK * frame_max
    cycles = insn * cpi
    return {"hz": hz, "wait_states": ws, "cpi": cpi, "part": part, "instructions": insn,
            "cycles": cycles, "load_percent": 100.0 * cycles / (hz * TICK_S)}  # fmt: skip


def pil_report(build: Path, ticks: int) -> dict:
    """Build the image, size it, run it under QEMU -icount for ``ticks`` lock-step ticks."""
    if shutil.which(QEMU) is None:
        raise ReportError(f"{QEMU} not found (apt-get install qemu-system-arm)")
    from rig.hil.plant_node import PlantNode
    from rig.plant.simulator import PlantSim
    from tools import pil

    try:
        elf = pil.build_image(build)
    except pil.PilError as e:
        raise ReportError(str(e)) from None
    text, data, _ = sizes([elf])[elf.name]  # size's bss includes the NOLOAD .stack
    syms = {}
    for line in _run([NM, str(elf)]).splitlines():
        parts = line.split()
        if len(parts) == 3:
            syms[parts[2]] = int(parts[0], 16)
    log = pil.FrameLog()
    with pil.qemu_target(elf, icount=True) as q:
        _, missing = pil.run_lockstep(q.port, PlantNode(PlantSim()), ticks, log)
    if missing:
        raise ReportError(f"{missing} of {ticks} lock-step ticks went unanswered")
    prof = pil.profile_summary(log.frames)
    if set(prof) != {"step", "frame"}:
        raise ReportError(f"expected FwProfile frames for step and frame, got {sorted(prof)}")
    step, frame = prof["step"], prof["frame"]
    per_tick_max = (step["max"] + FRAMES_PER_TICK * frame["max"]) * INSN_PER_COUNT
    per_tick_mean = (step["mean"] + FRAMES_PER_TICK * frame["mean"]) * INSN_PER_COUNT
    headroom = []
    for hz, ws, cpi in CPI_BOUNDS:
        budget = hz * TICK_S
        cycles = per_tick_max * cpi
        headroom.append(
            {"hz": hz, "wait_states": ws, "cpi": cpi, "cycles_per_tick": cycles,
             "budget_cycles": budget, "load_percent": 100.0 * cycles / budget,
             "headroom_factor": budget / cycles}
        )  # fmt: skip
    return {
        "image": {"path": elf.name, "text": text, "data": data,
                  "bss": syms["__bss_end"] - syms["__bss_start"],
                  "stack_reserved": syms["__stack_top"] - syms["__stack_bottom"]},
        "ticks": ticks,
        "insn_per_count": INSN_PER_COUNT,
        "profile_counts": prof,
        "instructions_per_tick": {"max": per_tick_max, "mean": per_tick_mean},
        "headroom": headroom,
        "xcp": xcp_profile(elf, ticks, step),
    }  # fmt: skip


def xcp_profile(elf: Path, ticks: int, step: dict) -> dict:
    """The same run with the rig's XCP master connected and a DAQ list running
    (`tools.pil.DAQ_PROFILE`): fw_node_tick with the XCP work of a tick (a committed set
    taken, the measurement page, the DTOs), and the difference to ``step``, in instructions."""
    from rig.hil.plant_node import PlantNode
    from rig.hil.xcp_master import PlantXcp
    from rig.plant.simulator import PlantSim
    from tools import pil

    master = PlantXcp((), pil.DAQ_PROFILE)
    log = pil.FrameLog()
    with pil.qemu_target(elf, icount=True) as q:
        _, missing = pil.run_lockstep(q.port, PlantNode(PlantSim()), ticks, log, master)
    if missing:
        raise ReportError(f"{missing} of {ticks} lock-step ticks with DAQ went unanswered")
    daq = pil.profile_summary(log.frames)["step"]
    dtos = master.layout.dtos_per_tick if master.layout is not None else 0
    return {
        "measure": list(pil.DAQ_PROFILE),
        "dtos_per_tick": dtos,
        "step_with_daq": daq,
        "per_tick": {k: (daq[k] - step[k]) * INSN_PER_COUNT for k in ("mean", "max")},
    }


def format_pil(r: dict) -> str:
    img = r["image"]
    k = r["insn_per_count"]
    lines = [
        "",
        f"firmware image ({img['path']}, make target): .text {img['text']} B, .data "
        f"{img['data']} B, .bss {img['bss']} B, stack reserved {img['stack_reserved']} B",
        f"cycle profile: QEMU mps2-an386 -icount shift=0, {r['ticks']} lock-step ticks; "
        f"1 SysTick count = {k} instructions",
        f"  {'section':<8} {'windows':>7} {'samples':>8} {'min':>7} {'mean':>8} {'max':>7}"
        "   (instructions)",
    ]
    what = {"step": "fw_node_tick", "frame": "fw_node_on_frame"}
    for name, p in r["profile_counts"].items():
        lines.append(
            f"  {name:<8} {p['windows']:>7} {p['samples']:>8} {p['min'] * k:>7} "
            f"{p['mean'] * k:>8.1f} {p['max'] * k:>7}   {what[name]}"
        )
    ipt = r["instructions_per_tick"]
    lines.append(
        f"per 1 ms tick (step + {FRAMES_PER_TICK} frames): mean {ipt['mean']:.0f}, "
        f"max {ipt['max']} instructions"
    )
    for h in r["headroom"]:
        lines.append(
            f"  {h['hz'] / 1e6:g} MHz, {h['wait_states']} flash wait states, no cache, "
            f"CPI <= {h['cpi']:g}: <= {h['cycles_per_tick']:.0f} of {h['budget_cycles']:.0f} "
            f"cycles ({h['load_percent']:.2f} %), headroom x{h['headroom_factor']:.0f}"
        )
    x = r["xcp"]
    lines.append(
        f"XCP, a DAQ list of {len(x['measure'])} measurements in {x['dtos_per_tick']} DTOs a "
        f"tick: fw_node_tick mean {x['step_with_daq']['mean'] * k:.0f}, max "
        f"{x['step_with_daq']['max'] * k} instructions; the XCP work of a tick mean "
        f"{x['per_tick']['mean']:.0f}, max {x['per_tick']['max']} instructions"
    )
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description=__doc__.splitlines()[0],
        epilog=EXIT_CODES_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--build", type=Path, help="keep the objects here (default: a temp dir)")
    p.add_argument("--check", action="store_true", help="exit 1 if a budget is exceeded")
    p.add_argument("--json", type=Path, help="also write the figures as JSON")
    p.add_argument("--force", action="store_true", help="overwrite an existing --json file")
    p.add_argument(
        "--cores",
        action="store_true",
        help=f"also a table per core ({', '.join(CORES)}): flash, RAM, stack, instructions",
    )
    p.add_argument("--pil", action="store_true", help="also build and profile the target image")
    p.add_argument("--pil-ticks", type=int, default=2050, help="lock-step ticks (2050)")
    return p


def collect(build: Path, args: argparse.Namespace) -> dict:
    """The M4 report, with the per-core tables (--cores) and the PIL profile (--pil)."""
    r = report(build)
    if args.cores:
        r["cores"] = cores_report(build / "cores")
    if args.pil:
        r["pil"] = pil_report(build / "target", args.pil_ticks)
    return r


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        check_output(args.json, args.force, "--json")
    except CliError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    missing = [t for t in (CC, SIZE, NM, OBJDUMP) if shutil.which(t) is None]
    if missing:
        print(
            f"{PROG}: {', '.join(missing)} not found: install the Arm GNU toolchain, e.g. "
            "`apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi` (Debian/Ubuntu) "
            "or Arm's arm-gnu-toolchain release, and put it on PATH",
            file=sys.stderr,
        )
        return EXIT_USAGE
    try:
        if args.build is not None:
            args.build.mkdir(parents=True, exist_ok=True)
            r = collect(args.build.resolve(), args)
        else:
            with tempfile.TemporaryDirectory(prefix="tlfm-port-") as tmp:
                r = collect(Path(tmp), args)
    except ReportError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    print(format_report(r))
    if "cores" in r:
        print(format_cores(r["cores"]))
    if "pil" in r:
        print(format_pil(r["pil"]))
    if args.json is not None:
        args.json.write_text(json.dumps(r, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    if args.check and not (within_budget(r) and cores_within_budget(r.get("cores", {}))):
        return EXIT_FAILED_EXPECTATION
    return 0


if __name__ == "__main__":
    sys.exit(main())
