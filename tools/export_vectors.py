"""Write the golden vectors the C twin is checked against (``firmware_model/c/vectors/``).

Usage::

    python -m tools.export_vectors --out firmware_model/c/vectors [--force]

Files that exist are replaced only with ``--force``; bad input (an existing file
without it, a folder that is missing or cannot be written) prints one line on
stderr and exits 2 before anything is written.

Every expected value comes from the Python firmware model (`firmware_model`)
and the Python node (`firmware_model.fw_node.FirmwareNode`); the C runner
(``firmware_model/c/test/vector_runner.c``, ``make -C firmware_model/c test``)
replays the inputs and requires every output to be equal.

Files (deterministic: fixed inputs and seeded randomness, no dates)
-------------------------------------------------------------------
``edge_q15.txt``     Q15 primitives at their corners (libfixmath-style table).
``edge_smc.txt``     the law and the step at the corners of the input and
                     coefficient domains: zero case, int16 rails, actuator
                     saturation (acc at u_lim and +-1), S exactly 0 and +-1
                     LSB, the boundary layer at and around its clip, counter
                     wrap and saturation of the run state.
``edge_fw.txt``      supervisor scenarios: start-up, watchdog trips, CRC,
                     stale counters, counter jumps, out-of-range values, bad
                     frames, RESET, un-latched recovery, status frames.
``paper_run.txt``    the 15 s paper run of ``rig.offline.closed_loop.run_q15``: per
                     tick the raw sensor inputs, the torques and the flags.
``random_smc.txt``   seeded random coefficient sets (``smc_init_q15`` over
                     random parameters) and random int16 inputs.
``random_fw.txt``    seeded random frame sequences (good, corrupted, stale,
                     jumping, out-of-range, foreign and control frames).

Format (a text pattern file, CMSIS-DSP style: read with fgets and strtoll)
--------------------------------------------------------------------------
Line 1 is the header ``TLFMVEC <version> <name> <records>``; lines starting
with ``#`` are comments; every other line is one record, a tag and
whitespace-separated decimal integers:

``P op args... expected``
    primitive ``op`` of q15.h (``ssat x bits``, ``clip x lo hi``,
    ``clip_q63 x lo hi``, ``add_q15 a b``, ``sub_q15 a b``, ``mult_q15 a b``,
    ``scale_q15 x fract shift``, ``shift_q15 x shift``, ``negate_q15 x``,
    ``abs_q15 x``, ``sign x``).
``G boundary ticks sat_count link1[11] link2[11]``
    new controller instance; a link is the 11 fields of ``smc_link_q15_t`` in
    declaration order (thd_fract thd_rshift ph_fract ph_rshift zeta_fract
    zeta_lshift zeta_rshift k_sw u_lim bl_fract bl_rshift).
``H``
    the current instance must equal the compiled-in ``SMC_GAINS_PAPER``.
``L link th thd ph u sgn_s s_zeta s_acc sw k_term t_thd t_ph acc``
    ``smc_law_q15`` on link 1 or 2 of the current instance.
``S th1 thd1 ph1 th2 thd2 ph2 u1 u2 sat1 sat2 sgn1 sgn2``
    ``smc_step_q15`` on the current instance.
``E ticks sat_count``
    the current instance's run state.
``W watchdog_ticks latch clear_ticks``
    new firmware: ``fw_init`` with this config around the current instance.
``R can_id is_extended is_remote is_error len data[len] result``
    ``fw_rx``; ``result`` is RX_OK (0) or the REJ_* reason.
``T u1 u2 sat1 sat2 fault state fault_code rx_ok rx_rejected ticks sat_count
seq lost_frames trips trip_tick tx_counter nframes (id len data[8])*nframes``
    ``fw_node_tick`` (``FirmwareNode.tick``): ``fw_tick``'s outputs, then
    ``fw_status``, internal counters, and the frames to send, byte for byte.
"""

import argparse
import copy
import itertools
import random
import sys
from collections.abc import Callable, Iterable
from dataclasses import astuple, fields
from pathlib import Path

from firmware_model import codec, q15
from firmware_model import e2e_p2 as e2e
from firmware_model.fw_node import FirmwareNode
from firmware_model.params import SmcParamError, SmcParams
from firmware_model.smc_q15 import (
    SmcLawOutQ15,
    SmcLinkQ15,
    SmcOutQ15,
    SmcQ15,
    smc_init_q15,
    smc_law_q15,
    smc_step_q15,
)
from firmware_model.supervisor import FwConfig, FwOut, fw_rx, fw_status
from rig.cli import Parser, run_main
from rig.offline.closed_loop import run_q15
from tools.corners import BL_RSHIFT_MAX, PARAM_RANGES, ZETA_SHIFTS, extreme_link
from tools.out_dir import check_out_dir, write_texts

PROG = "python -m tools.export_vectors"
FORMAT_VERSION = 1
MAGIC = "TLFMVEC"
PAPER_DURATION_S = 15.0
SEED = 20240606  # random_* files; change it and the committed vectors change
LINK_FIELDS = tuple(f.name for f in fields(SmcLinkQ15))
# What an S and a T record carry of the step's and the tick's outputs: the vector format's
# fields (the outputs' later fields, S and u's parts for the XCP measurements, are not in it).
STEP_FIELDS = ("u1", "u2", "sat1", "sat2", "sgn1", "sgn2")
TICK_FIELDS = ("u1", "u2", "sat1", "sat2", "fault")
I16_MIN = q15.INT16_MIN
I16_MAX = q15.INT16_MAX
RAILS = (I16_MIN, I16_MAX)
CORNERS = (I16_MIN, 0, I16_MAX)
OUTWARD = sorted(range(I16_MIN, I16_MAX + 1), key=lambda v: (abs(v), v))  # 0, -1, 1, -2, ...


def _check_i16(*values: int) -> None:
    """The C runner stores inputs in int16_t: an exporter bug must not wrap silently."""
    for v in values:
        if not I16_MIN <= v <= I16_MAX:
            raise ValueError(f"input {v} is not an int16")


class VectorFile:
    """Records of one pattern file, replayed against the Python model as they are added.

    The methods mirror the runner's tags: each runs the Python model and
    appends the record with the expected values.
    """

    def __init__(self, name: str, description: str) -> None:
        self.name = name
        self.lines: list[str] = [f"# {line}".rstrip() for line in description.splitlines()]
        self.records = 0
        self.smc: SmcQ15 | None = None
        self.node: FirmwareNode | None = None

    def comment(self, text: str) -> None:
        self.lines.append(f"# {text}")

    def _rec(self, tag: str, *values: object) -> None:
        self.lines.append(" ".join([tag, *(str(int(v)) for v in values)]))
        self.records += 1

    def prim(self, op: str, fn: Callable[..., int], *args: int) -> None:
        self.lines.append(" ".join(["P", op, *(str(a) for a in args), str(fn(*args))]))
        self.records += 1

    def gains(self, s: SmcQ15, ticks: int = 0, sat_count: int = 0) -> None:
        self.smc = copy.deepcopy(s)
        self.smc.ticks = ticks
        self.smc.sat_count = sat_count
        l1 = [getattr(s.link1, f) for f in LINK_FIELDS]
        l2 = [getattr(s.link2, f) for f in LINK_FIELDS]
        self._rec("G", s.boundary, ticks, sat_count, *l1, *l2)

    def header_gains(self) -> None:
        self._rec("H")

    def law(self, link: int, th: int, thd: int, ph: int) -> SmcLawOutQ15:
        assert self.smc is not None
        _check_i16(th, thd, ph)
        c = self.smc.link1 if link == 1 else self.smc.link2
        r = smc_law_q15(c, self.smc.boundary, th, thd, ph)
        self._rec("L", link, th, thd, ph, *astuple(r))
        return r

    def step(self, th1: int, thd1: int, ph1: int, th2: int, thd2: int, ph2: int) -> SmcOutQ15:
        assert self.smc is not None
        _check_i16(th1, thd1, ph1, th2, thd2, ph2)
        r = smc_step_q15(self.smc, th1, thd1, ph1, th2, thd2, ph2)
        self._rec("S", th1, thd1, ph1, th2, thd2, ph2, *(getattr(r, f) for f in STEP_FIELDS))
        return r

    def state(self) -> None:
        assert self.smc is not None
        self._rec("E", self.smc.ticks, self.smc.sat_count)

    def firmware(self, watchdog_ticks: int = 3, latch: bool = True, clear_ticks: int = 10) -> None:
        assert self.smc is not None
        cfg = FwConfig(watchdog_ticks=watchdog_ticks, latch=latch, clear_ticks=clear_ticks)
        self.node = FirmwareNode(copy.deepcopy(self.smc), cfg)
        self._rec("W", watchdog_ticks, latch, clear_ticks)

    def rx(
        self,
        can_id: int,
        data: bytes,
        is_extended: bool = False,
        is_remote: bool = False,
        is_error: bool = False,
    ) -> int:
        assert self.node is not None
        r = fw_rx(self.node.fw, can_id, is_extended, is_remote, is_error, bytes(data))
        self._rec("R", can_id, is_extended, is_remote, is_error, len(data), *data, r)
        return r

    def tick(self) -> FwOut:
        assert self.node is not None
        fw = self.node.fw
        frames = self.node.tick()
        out = self.node.last
        status = fw_status(fw)
        internal = (fw.seq, fw.lost_frames, fw.trips, fw.trip_tick, fw.tx_counter)
        flat: list[int] = [len(frames)]
        for can_id, data in frames:
            flat += [can_id, len(data), *data]
        self._rec("T", *(getattr(out, f) for f in TICK_FIELDS), *astuple(status), *internal, *flat)
        return out

    def text(self) -> str:
        head = f"{MAGIC} {FORMAT_VERSION} {self.name} {self.records}"
        return "\n".join([head, *self.lines]) + "\n"


# -- helpers -----------------------------------------------------------------------------


def _link(**kw: int) -> SmcLinkQ15:
    base = dict.fromkeys(LINK_FIELDS, 0)
    base.update(kw)
    return SmcLinkQ15(**base)


def _instance(l1: SmcLinkQ15, l2: SmcLinkQ15 | None = None, boundary: bool = False) -> SmcQ15:
    return SmcQ15(link1=l1, link2=copy.deepcopy(l2 or l1), boundary=boundary)


def _sensor(link: int, counter: int, th: int, thd: int, ph: int, sat: bool = False) -> bytes:
    return codec.encode_sensor(link, counter & 0x0F, th, thd, ph, sat)


def _control(command: int, seq: int = 0) -> bytes:
    return codec.encode_control(command, codec.RigMode.LOCKSTEP, seq)


def _flip(data: bytes, byte: int, mask: int) -> bytes:
    b = bytearray(data)
    b[byte] ^= mask
    return bytes(b)


def _s_acc(c: SmcLinkQ15, th: int, thd: int) -> int:
    return smc_law_q15(c, False, th, thd, 0).s_acc


# -- edge_q15 ----------------------------------------------------------------------------

V16 = (-32768, -32767, -16385, -16384, -1, 0, 1, 16383, 16384, 32767)
V32 = (-(2**31), -(2**31) + 1, -65536, -32769, -32768, -1, 0, 1, 32767, 32768, 2**31 - 1)
V64 = (-(2**63), -(2**60), -(2**31) - 1, -32769, -1, 0, 1, 32769, 2**31, 2**60, 2**63 - 1)


BINARY = (("add_q15", q15.add_q15), ("sub_q15", q15.sub_q15), ("mult_q15", q15.mult_q15))
SCALE_FRACTS = (-32768, -16384, -1, 0, 1, 16384, 32767)
SCALE_SHIFTS = (-14, -7, -1, 0, 1, 8, 15)
SHIFTS = (-31, -16, -15, -8, -1, 0, 1, 2, 8, 15, 16)
SSAT_BITS = (1, 2, 8, 15, 16, 17, 24, 31, 32)
CLIP_RANGES = ((-3, 3), (0, 0), (-(2**31), 2**31 - 1), (1, 5), (-16384, 16384))
CLIP_Q63_RANGES = ((-32768, 32768), (0, 0), (-(2**63), 2**63 - 1), (-(2**40), 2**40))


def _prims(vf: VectorFile, op: str, fn: Callable[..., int], argsets: Iterable[tuple]) -> None:
    """One P record per argument tuple (nested tuples are flattened: (x, (lo, hi)))."""
    for args in argsets:
        flat = [a for arg in args for a in (arg if isinstance(arg, tuple) else (arg,))]
        vf.prim(op, fn, *flat)


def edge_q15() -> VectorFile:
    vf = VectorFile(
        "edge_q15",
        "Q15 primitives of firmware_model/q15.py at their corners (C: q15.h).\n"
        "Record: P op args... expected",
    )
    vf.comment("zero case first")
    for op, fn in BINARY:
        vf.prim(op, fn, 0, 0)
    vf.comment("saturating add, subtract, multiply: every pair of corner values")
    for op, fn in BINARY:
        _prims(vf, op, fn, itertools.product(V16, V16))
    vf.comment("negate and abs: -(-32768) and |-32768| saturate to 32767")
    for x in V16:
        vf.prim("negate_q15", q15.negate_q15, x)
        vf.prim("abs_q15", q15.abs_q15, x)
    vf.comment("scale_q15: shift in -14..15 (right shift 15 - shift in 0..29), floor then ssat")
    _prims(vf, "scale_q15", q15.scale_q15, itertools.product(V16, SCALE_FRACTS, SCALE_SHIFTS))
    vf.comment("shift_q15: shift in -31..16; left saturates, right floors")
    _prims(vf, "shift_q15", q15.shift_q15, itertools.product(V16, SHIFTS))
    vf.comment("ssat on int32 values, bits 1..32")
    _prims(vf, "ssat", q15.ssat, itertools.product(V32, SSAT_BITS))
    vf.comment("clip (int32) and clip_q63 (int64)")
    _prims(vf, "clip", q15.clip, itertools.product(V32, CLIP_RANGES))
    _prims(vf, "clip_q63", q15.clip, itertools.product(V64, CLIP_Q63_RANGES))
    vf.comment("sign of int64 values")
    _prims(vf, "sign", q15.sign, ((x,) for x in V64))
    return vf


# -- edge_smc ----------------------------------------------------------------------------


def _extreme_links(boundary: bool) -> Iterable[SmcLinkQ15]:
    """24 coefficient sets at the extremes the init allows (and beyond its sign choices)."""
    zl_max, zl_unit, zr_min = ZETA_SHIFTS
    for thd_f, ph_f in ((-32768, 32767), (32767, -32768)):
        for z_f, z_shifts in (
            (32767, zl_max),
            (-32768, zl_max),
            (32767, zl_unit),
            (-32768, zl_unit),
            (32767, zr_min),
            (16384, zr_min),
        ):
            for k in (1, 32767):
                bl = (32767, 0) if boundary else (0, 0)
                if boundary and k == 1:
                    bl = (16384, BL_RSHIFT_MAX)
                yield extreme_link(thd_f, ph_f, z_f, z_shifts, k, bl)


def _find_acc(c: SmcLinkQ15, targets: Iterable[int]) -> dict[int, tuple[int, int, int]]:
    """Inputs (th, thd, ph) whose acc hits each target exactly (paper-like gains)."""
    want = set(targets)
    found: dict[int, tuple[int, int, int]] = {}
    for thd in OUTWARD:
        for ph in range(-40, 41):
            acc = smc_law_q15(c, False, 0, thd, ph).acc
            if acc in want and acc not in found:
                found[acc] = (0, thd, ph)
        if len(found) == len(want):
            break
    return found


def _find_s(c: SmcLinkQ15, targets: Iterable[int], hits: int = 2) -> list[tuple[int, int, int]]:
    """(target, th, thd) with s_acc exactly target, up to ``hits`` per target."""
    out: list[tuple[int, int, int]] = []
    for target in targets:
        n = 0
        for th in OUTWARD:
            s_zeta = (th * c.zeta_fract * (1 << c.zeta_lshift)) >> c.zeta_rshift
            rest = target - s_zeta
            if rest % 32768 == 0 and I16_MIN <= rest // 32768 <= I16_MAX:
                thd = rest // 32768
                assert _s_acc(c, th, thd) == target
                out.append((target, th, thd))
                n += 1
                if n == hits:
                    break
    return out


def _find_sw(c: SmcLinkQ15, targets: Iterable[int]) -> list[tuple[int, int, int]]:
    """(pre-clip sw, th, thd) hitting each target of (s_acc * bl_fract) >> bl_rshift."""
    out: list[tuple[int, int, int]] = []
    for target in targets:
        for th in range(-32768, 32768, 7):
            s_zeta = smc_law_q15(c, False, th, 0, 0).s_zeta
            # smallest s_acc with pre >= target: s_acc * bl_fract >= target * 2**bl_rshift
            num = target * (1 << c.bl_rshift)
            s_min = -((-num) // c.bl_fract)  # ceil
            thd = -((-(s_min - s_zeta)) // 32768)  # ceil
            if not I16_MIN <= thd <= I16_MAX:
                continue
            s_acc = thd * 32768 + s_zeta
            if (s_acc * c.bl_fract) >> c.bl_rshift == target:
                out.append((target, th, thd))
                break
    return out


CORNERS3 = tuple(itertools.product(CORNERS, repeat=3))  # (th, thd, ph), th outermost
ACC_NEAR_LIMIT = (-1, 0, 1)  # acc at -u_lim + d and u_lim + d, plus one beyond each
S_TARGETS = (-32769, -32768, -32767, -1, 0, 1, 32767, 32768, 32769)
SW_TARGETS = (-32770, -32769, -32768, -32767, -16384, -1, 0, 1, 16384, 32767, 32768, 32769)
U_LIMIT_INPUTS = ((0, 1, 0), (0, -1, 0), (0, 0, 0), (0, 32767, -32768), (0, -32768, 32767))
# A hand-made link with no power-of-two gains and the boundary layer on.
CUSTOM_LINK = dict(
    thd_fract=-20000,
    thd_rshift=9,
    ph_fract=30000,
    ph_rshift=14,
    zeta_fract=-23171,
    zeta_lshift=3,
    zeta_rshift=0,
    k_sw=1000,
    u_lim=30000,
    bl_fract=24000,
    bl_rshift=20,
)


def _smc_zero(vf: VectorFile, paper: SmcQ15) -> None:
    vf.comment("zero case: the paper's gains, all-zero inputs give zero torque")
    vf.gains(paper)
    vf.header_gains()
    vf.law(1, 0, 0, 0)
    vf.law(2, 0, 0, 0)
    vf.step(0, 0, 0, 0, 0, 0)
    vf.state()


def _smc_corners(vf: VectorFile) -> None:
    vf.comment("paper gains: every corner of (th, thd, ph) in {-32768, 0, 32767}^3, both links")
    for link in (1, 2):
        for th, thd, ph in CORNERS3:
            vf.law(link, th, thd, ph)
    for th, thd, ph in CORNERS3:
        vf.step(th, thd, ph, q15.negate_q15(th), thd, q15.negate_q15(ph))
    vf.state()


def _smc_saturation(vf: VectorFile, paper: SmcQ15) -> None:
    vf.comment("actuator saturation: acc at -u_lim-1, -u_lim, -u_lim+1, u_lim-1, u_lim, u_lim+1")
    c = paper.link1
    lim = c.u_lim
    targets = [-lim + d for d in ACC_NEAR_LIMIT] + [lim + d for d in ACC_NEAR_LIMIT]
    found = _find_acc(c, targets)
    for acc in sorted(found):
        th, thd, ph = found[acc]
        r = vf.law(1, th, thd, ph)
        assert r.acc == acc
        vf.step(th, thd, ph, th, thd, ph)
    vf.state()
    vf.comment("actuator limit 1 LSB and 32767 LSB (the init's extremes)")
    for u_max in (q15.INT16_MAX / 32768.0, 1.0 / 32768.0):
        vf.gains(smc_init_q15(SmcParams(u_max=u_max)))
        for th, thd, ph in U_LIMIT_INPUTS:
            vf.law(1, th, thd, ph)
            vf.step(th, thd, ph, th, thd, ph)
        vf.state()


def _sign_cases(vf: VectorFile, inst: SmcQ15) -> None:
    vf.gains(inst)
    for target, th, thd in _find_s(inst.link1, S_TARGETS):
        r = vf.law(1, th, thd, 0)
        assert r.s_acc == target
        vf.law(1, th, thd, 1)
        vf.law(1, th, thd, -1)
        vf.step(th, thd, 0, th, thd, 0)
    vf.state()


def _smc_sign_boundary(vf: VectorFile, paper: SmcQ15) -> None:
    vf.comment("sign boundary: s_acc exactly 0, +-1 (the q63 LSB) and +-32768 (one thd LSB)")
    bl = smc_init_q15(SmcParams(phi=0.05))
    custom = _instance(_link(**CUSTOM_LINK))
    for s in (paper, bl, custom):
        for boundary in (False, True):
            if boundary and s.link1.bl_fract == 0:
                continue
            inst = copy.deepcopy(s)
            inst.boundary = boundary
            _sign_cases(vf, inst)


def _smc_boundary_layer(vf: VectorFile) -> None:
    vf.comment("boundary layer: pre-clip sw at +-32768 +-1, +-1, 0 and mid-layer; three widths")
    for phi in (0.05, 1e-3, 5.0):
        s = smc_init_q15(SmcParams(phi=phi))
        vf.comment(f"phi = {phi!r} rad/s: bl_fract {s.link1.bl_fract} >> {s.link1.bl_rshift}")
        vf.gains(s)
        for _target, th, thd in _find_sw(s.link1, SW_TARGETS):
            for ph in (0, 100, -100):
                vf.law(1, th, thd, ph)
            vf.step(th, thd, 0, th, thd, 0)
        for th, thd in itertools.product(CORNERS, CORNERS):
            vf.law(2, th, thd, 0)
        vf.state()


def _smc_extremes(vf: VectorFile) -> None:
    vf.comment("extreme coefficient sets x every corner input, sgn(S) and boundary layer")
    for boundary in (False, True):
        for c in _extreme_links(boundary):
            vf.gains(_instance(c, boundary=boundary))
            for th, thd, ph in CORNERS3:
                vf.law(1, th, thd, ph)
            vf.step(I16_MAX, I16_MIN, I16_MAX, I16_MIN, I16_MAX, I16_MIN)
            vf.state()


def _smc_run_state(vf: VectorFile, paper: SmcQ15) -> None:
    vf.comment("run state: ticks wraps at 2**32, sat_count saturates at 65535")
    vf.gains(paper, ticks=0xFFFFFFFF, sat_count=0xFFFE)
    for thd1, thd2 in ((0, 0), (I16_MAX, 0), (0, I16_MIN), (I16_MAX, I16_MAX)):
        vf.step(0, thd1, 0, 0, thd2, 0)
        vf.state()


def edge_smc() -> VectorFile:
    vf = VectorFile(
        "edge_smc",
        "smc_law_q15 / smc_step_q15 at the corners of their domains (C: smc_q15.c).\n"
        "Records: G (instance), L (law), S (step), E (run state), H (gains header)",
    )
    paper = smc_init_q15(SmcParams())
    _smc_zero(vf, paper)
    _smc_corners(vf)
    _smc_saturation(vf, paper)
    _smc_sign_boundary(vf, paper)
    _smc_boundary_layer(vf)
    _smc_extremes(vf)
    _smc_run_state(vf, paper)
    return vf


# -- edge_fw -----------------------------------------------------------------------------

# Small sensor values of the paper run's first ticks: the controller's output is mid-range.
TH, THD, PH = 3, 800, 1


def _pair(vf: VectorFile, counter: int, values: tuple[int, ...] = (TH, THD, PH)) -> None:
    vf.rx(codec.SENSOR1_ID, _sensor(1, counter, *values[:3]))
    vf.rx(codec.SENSOR2_ID, _sensor(2, counter, *values[-3:]))


def _run(vf: VectorFile, first: int, n: int, values: tuple[int, ...] = (TH, THD, PH)) -> int:
    """n ticks with both links fresh, counters first, first + 1, ...; returns the next."""
    for k in range(n):
        _pair(vf, first + k, values)
        vf.tick()
    return first + n


def _quiet(vf: VectorFile, n: int) -> None:
    """n ticks with no frames: the links starve."""
    for _ in range(n):
        vf.tick()


def _fw_start_up(vf: VectorFile) -> None:
    """Cases: start-up: no frames, both links, one link only."""
    vf.comment("case zero: no frames at all, stays INIT with zero torque, no fault")
    vf.firmware()
    _quiet(vf, 4)

    vf.comment("case start: both links valid -> RUN at the first tick, torque from the step")
    vf.firmware()
    _run(vf, 0, 6)

    vf.comment("case one link only: INIT has no watchdog, stays INIT")
    vf.firmware()
    for k in range(6):
        vf.rx(codec.SENSOR1_ID, _sensor(1, k, TH, THD, PH))
        vf.tick()


def _fw_watchdog(vf: VectorFile) -> None:
    """Cases: watchdog trips: one link stops, both starve."""
    for n in (1, 3, 5):
        vf.comment(
            f"case watchdog N={n}: link 2 stops; FAULT SENSOR_TIMEOUT after {n} ticks, latched"
        )
        vf.firmware(watchdog_ticks=n)
        c = _run(vf, 0, 3)
        for k in range(n + 2):
            vf.rx(codec.SENSOR1_ID, _sensor(1, c + k, TH, THD, PH))
            vf.tick()
        _run(vf, c + n + 2, 3)

    vf.comment("case both links starve together: link 1 is reported")
    vf.firmware()
    _run(vf, 0, 2)
    _quiet(vf, 4)


def _fw_e2e(vf: VectorFile) -> None:
    """Cases: E2E checks: CRC, stale and jumping counters, the first counter."""
    vf.comment("case CRC: link 1 frames with a flipped CRC bit, then a flipped data bit")
    vf.firmware()
    c = _run(vf, 0, 2)
    for k in range(4):
        f = _sensor(1, c + k, TH, THD, PH)
        vf.rx(codec.SENSOR1_ID, _flip(f, 0, 0x01) if k % 2 == 0 else _flip(f, 5, 0x80))
        vf.rx(codec.SENSOR2_ID, _sensor(2, c + k, TH, THD, PH))
        vf.tick()

    vf.comment("case stale: link 2 repeats its counter; FAULT E2E_SEQUENCE")
    vf.firmware()
    c = _run(vf, 0, 2)
    for k in range(4):
        vf.rx(codec.SENSOR1_ID, _sensor(1, c + k, TH, THD, PH))
        vf.rx(codec.SENSOR2_ID, _sensor(2, c - 1, TH, THD + k, PH))
        vf.tick()

    vf.comment(
        "case jumps: counters 0, 1, 4 (2 lost), 3 (14 lost), wrap 15 -> 0; seq follows link 1"
    )
    vf.firmware(watchdog_ticks=5)
    for c1, c2 in ((0, 5), (1, 6), (4, 9), (3, 8), (15, 13), (0, 14), (1, 15), (2, 0)):
        vf.rx(codec.SENSOR1_ID, _sensor(1, c1, TH, THD, PH))
        vf.rx(codec.SENSOR2_ID, _sensor(2, c2, TH, THD, PH))
        vf.tick()

    vf.comment("case first counter not 0: seq starts at it")
    vf.firmware()
    _run(vf, 11, 7)


def _fw_range(vf: VectorFile) -> None:
    """Cases: out-of-range values, and the rails' neighbours that are not."""
    vf.comment("case range: rails in th, thd, ph; counter taken, values not; FAULT SENSOR_RANGE")
    vf.firmware()
    c = _run(vf, 0, 2)
    for k, values in enumerate(
        ((I16_MAX, THD, PH), (TH, I16_MIN, PH), (TH, THD, I16_MAX), (I16_MIN, I16_MAX, I16_MIN))
    ):
        vf.rx(codec.SENSOR1_ID, _sensor(1, c + k, *values))
        vf.rx(codec.SENSOR1_ID, _sensor(1, c + k, TH, THD, PH))  # same counter: stale now
        vf.rx(codec.SENSOR2_ID, _sensor(2, c + k, TH, THD, PH))
        vf.tick()

    vf.comment("rails -32767 and 32766 are measurements: accepted")
    vf.firmware()
    _run(vf, 0, 2, (-32767, 32766, -32767))


def _fw_bad_frames(vf: VectorFile) -> None:
    """Cases: frames that are not sensor frames of this link, and the fault code."""
    vf.comment("case bad frames: wrong ID, extended, remote, error, short DLC; FAULT BAD_FRAME")
    vf.firmware()
    c = _run(vf, 0, 2)
    good1 = _sensor(1, c, TH, THD, PH)
    vf.rx(0x112, good1)
    vf.rx(codec.SENSOR1_ID, good1, is_extended=True)
    vf.rx(codec.SENSOR1_ID, good1, is_remote=True)
    vf.rx(codec.SENSOR1_ID, good1, is_error=True)
    vf.rx(codec.SENSOR1_ID, good1[:7])
    vf.rx(codec.SENSOR1_ID, b"")
    vf.rx(codec.SENSOR2_ID, _sensor(2, c, TH, THD, PH))
    vf.tick()
    for k in range(1, 4):
        vf.rx(codec.SENSOR1_ID, _sensor(1, c + k, TH, THD, PH)[:6])
        vf.rx(codec.SENSOR2_ID, _sensor(2, c + k, TH, THD, PH))
        vf.tick()
    vf.rx(codec.SENSOR1_ID, good1[:3])

    vf.comment("case torque and status IDs, sensor frame swapped onto the other link's ID")
    vf.firmware()
    c = _run(vf, 0, 1)
    vf.rx(codec.TORQUE_ID, codec.encode_torque(0, 1, 2, False, False, False, 0))
    vf.rx(codec.STATUS_ID, codec.encode_status(0, 0, 0, 0, 0, 0))
    vf.rx(codec.SENSOR2_ID, _sensor(1, c, TH, THD, PH))
    vf.rx(codec.SENSOR1_ID, _sensor(2, c, TH, THD, PH))
    vf.tick()

    vf.comment("case sensor sat bit and reserved bits set: covered by the CRC, ignored")
    vf.firmware()
    f1 = bytearray(_sensor(1, 0, TH, THD, PH, sat=True))
    f1[1] |= 0xE0
    f1[0] = e2e.profile2_crc(bytes(f1), codec.SENSOR1_DATA_IDS[0])
    vf.rx(codec.SENSOR1_ID, bytes(f1))
    vf.rx(codec.SENSOR2_ID, _sensor(2, 0, TH, THD, PH, sat=True))
    vf.tick()

    vf.comment("case fault code from the last reject since a good frame: bad CRC, good, starve")
    vf.firmware()
    c = _run(vf, 0, 2)
    vf.rx(codec.SENSOR1_ID, _flip(_sensor(1, c, TH, THD, PH), 0, 0x10))
    vf.rx(codec.SENSOR1_ID, _sensor(1, c, TH, THD, PH))
    vf.rx(codec.SENSOR2_ID, _sensor(2, c, TH, THD, PH))
    vf.tick()
    for k in range(1, 5):
        vf.rx(codec.SENSOR2_ID, _sensor(2, c + k, TH, THD, PH))
        vf.tick()


def _fw_recovery(vf: VectorFile) -> None:
    """Cases: RESET and un-latched recovery."""
    vf.comment("case RESET: from FAULT and from RUN; acts at once in fw_rx; NOP/START/STOP no-ops")
    vf.firmware()
    c = _run(vf, 0, 2)
    _quiet(vf, 3)
    vf.rx(codec.CONTROL_ID, _control(codec.RigCommand.NOP))
    vf.rx(codec.CONTROL_ID, _control(codec.RigCommand.START))
    vf.rx(codec.CONTROL_ID, _control(codec.RigCommand.STOP))
    vf.rx(codec.CONTROL_ID, _control(codec.RigCommand.RESET, 7)[:7])
    vf.tick()
    vf.rx(codec.CONTROL_ID, _control(codec.RigCommand.RESET, 8))
    vf.tick()
    c = _run(vf, 9, 3)
    vf.rx(codec.CONTROL_ID, _control(codec.RigCommand.RESET, 9))
    _pair(vf, c)
    vf.tick()
    _run(vf, c + 1, 2)
    vf.rx(codec.CONTROL_ID, _control(codec.RigCommand.RESET), is_extended=True)
    vf.tick()

    vf.comment("case un-latched: clear_ticks 4; a gap restarts the count; back to RUN, NONE")
    vf.firmware(watchdog_ticks=2, latch=False, clear_ticks=4)
    c = _run(vf, 0, 2)
    _quiet(vf, 3)
    c = _run(vf, c, 3)
    vf.rx(codec.SENSOR1_ID, _sensor(1, c, TH, THD, PH))
    vf.tick()
    _run(vf, c + 1, 6)

    for gap in (7, 16, 20, 50):
        vf.comment(
            f"case resync: a {gap}-tick outage, un-latched; seq steps by the plant's ticks "
            "(the 4-bit counter's step, rounded by the link's age)"
        )
        vf.firmware(watchdog_ticks=3, latch=False, clear_ticks=4)
        c = _run(vf, 0, 5)
        _quiet(vf, gap)
        _run(vf, c + gap, 6)


def _fw_outputs(vf: VectorFile) -> None:
    """Cases: saturation flags and status frames."""
    vf.comment("case saturation: large rates clip at u_lim; sat flags and sat_count in the status")
    vf.firmware()
    _run(vf, 0, 4, (0, 30000, 0, 0, -30000, 0))

    vf.comment("case status frames: every 100 ticks, after a RESET the count restarts")
    vf.firmware()
    c = _run(vf, 0, 205)
    vf.rx(codec.CONTROL_ID, _control(codec.RigCommand.RESET))
    _run(vf, c, 101)


def edge_fw() -> VectorFile:
    vf = VectorFile(
        "edge_fw",
        "Supervisor scenarios (C: fw.c, fw_node.c) as sequences of frames and ticks.\n"
        "Records: G (gains), W (fw_init), R (fw_rx), T (fw_node_tick and fw_status)",
    )
    vf.gains(smc_init_q15(SmcParams()))
    _fw_start_up(vf)
    _fw_watchdog(vf)
    _fw_e2e(vf)
    _fw_range(vf)
    _fw_bad_frames(vf)
    _fw_recovery(vf)
    _fw_outputs(vf)
    return vf


# -- paper_run ---------------------------------------------------------------------------


def paper_run() -> VectorFile:
    vf = VectorFile(
        "paper_run",
        f"The {PAPER_DURATION_S:g} s paper run: "
        f"rig.offline.closed_loop.run_q15({PAPER_DURATION_S!r}).raw\n"
        "per tick (sensor inputs, torques), flags recomputed with smc_step_q15.\n"
        "Records: G (paper gains), H, S per tick, E at the end",
    )
    trace = run_q15(PAPER_DURATION_S)
    assert trace.raw is not None and trace.sat is not None
    vf.gains(smc_init_q15(SmcParams()))
    vf.header_gains()
    for n, row in enumerate(trace.raw.tolist()):
        r = vf.step(*row[:6])
        if (r.u1, r.u2) != (row[6], row[7]) or (r.sat1, r.sat2) != tuple(trace.sat[n].tolist()):
            raise AssertionError(f"tick {n}: smc_step_q15 does not reproduce run_q15's trace")
    vf.state()
    return vf


# -- random ------------------------------------------------------------------------------


def _random_params(rng: random.Random) -> SmcParams:
    """A parameter set drawn from tools.corners.PARAM_RANGES (as the property tests draw)."""
    r = PARAM_RANGES
    while True:
        p = SmcParams(
            zeta=rng.uniform(*r["zeta"]),
            k_sw=rng.uniform(*r["k_sw"]),
            b_eq=rng.uniform(*r["b_eq"]),
            k_stiff=rng.uniform(*r["k_stiff"]),
            j_eq=(rng.uniform(*r["j_eq"]), rng.uniform(*r["j_eq"])),
            u_max=rng.uniform(*r["u_max"]),
            phi=rng.uniform(*r["phi"]) if rng.random() < 0.5 else None,
        )
        try:
            smc_init_q15(p)
        except SmcParamError:
            continue
        return p


def _random_i16(rng: random.Random) -> int:
    r = rng.random()
    if r < 0.5:
        return rng.randint(I16_MIN, I16_MAX)
    if r < 0.8:
        return rng.randint(-300, 300)
    if r < 0.9:
        return rng.choice((I16_MIN, I16_MIN + 1, -1, 0, 1, I16_MAX - 1, I16_MAX))
    return rng.randint(-5000, 5000)


def random_smc(seed: int = SEED, sets: int = 40, laws: int = 40, steps: int = 20) -> VectorFile:
    vf = VectorFile(
        "random_smc",
        f"Seeded random coefficient sets and inputs (random.Random({seed})).\nRecords: G, L, S, E",
    )
    rng = random.Random(seed)
    for _ in range(sets):
        p = _random_params(rng)
        vf.comment(repr(p))
        vf.gains(smc_init_q15(p))
        for _ in range(laws):
            vf.law(rng.choice((1, 2)), _random_i16(rng), _random_i16(rng), _random_i16(rng))
        for _ in range(steps):
            vf.step(*(_random_i16(rng) for _ in range(6)))
        vf.state()
    return vf


def _random_frame(rng: random.Random, link: int, counter: int) -> tuple[int, bytes, dict]:
    """One sensor-ish frame for ``link``: mostly good, sometimes damaged in one of many ways."""
    can_id = codec.SENSOR_ID[link]
    values = [rng.randint(-2000, 2000) for _ in range(3)]
    if rng.random() < 0.05:
        values[rng.randrange(3)] = rng.choice(RAILS)
    frame = _sensor(link, counter, *values, sat=rng.random() < 0.05)
    flags: dict = {}
    r = rng.random()
    if r < 0.06:
        frame = _flip(frame, rng.randrange(8), 1 << rng.randrange(8))
    elif r < 0.08:
        frame = frame[: rng.randrange(8)]
    elif r < 0.09:
        flags[rng.choice(("is_extended", "is_remote", "is_error"))] = True
    elif r < 0.10:
        can_id = rng.choice((0x112, 0x000, 0x7FF, codec.TORQUE_ID + 1))
    return can_id, frame, flags


def random_fw(seed: int = SEED + 1, sequences: int = 30, ticks: int = 40) -> VectorFile:
    vf = VectorFile(
        "random_fw",
        f"Seeded random frame sequences (random.Random({seed})).\nRecords: G, W, R, T",
    )
    rng = random.Random(seed)
    for _ in range(sequences):
        p = SmcParams() if rng.random() < 0.5 else _random_params(rng)
        vf.gains(smc_init_q15(p))
        vf.firmware(
            watchdog_ticks=rng.choice((1, 2, 3, 3, 5, 255)),
            latch=rng.random() < 0.5,
            clear_ticks=rng.choice((1, 2, 4, 10)),
        )
        counters = [rng.randrange(16), rng.randrange(16)]
        for _ in range(ticks):
            for link in (1, 2):
                r = rng.random()
                if r < 0.08:
                    continue  # frame lost
                step = 1 if r > 0.16 else rng.choice((0, 2, 3, 15))
                counters[link - 1] = (counters[link - 1] + step) & 0x0F
                can_id, frame, flags = _random_frame(rng, link, counters[link - 1])
                vf.rx(can_id, frame, **flags)
            if rng.random() < 0.03:
                cmd = rng.choice(list(codec.RigCommand))
                data = _control(cmd, rng.randrange(65536))
                vf.rx(codec.CONTROL_ID, data if rng.random() < 0.8 else data[:4])
            vf.tick()
    return vf


BUILDERS: dict[str, Callable[[], VectorFile]] = {
    "edge_q15": edge_q15,
    "edge_smc": edge_smc,
    "edge_fw": edge_fw,
    "paper_run": paper_run,
    "random_smc": random_smc,
    "random_fw": random_fw,
}


def export(out: Path, names: Iterable[str] | None = None) -> dict[str, int]:
    """Build every file first, then write them into ``out``; returns records per file."""
    files = [BUILDERS[name]() for name in names or BUILDERS]
    write_texts(out, {f"{vf.name}.txt": vf.text() for vf in files})
    return {vf.name: vf.records for vf in files}


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True, help="directory to write the files into")
    p.add_argument("--only", choices=sorted(BUILDERS), action="append", help="just this file")
    p.add_argument("--quiet", action="store_true", help="no summary")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    names = args.only or list(BUILDERS)
    check_out_dir(args.out, [f"{name}.txt" for name in names], args.force)
    counts = export(args.out, names)
    if not args.quiet:
        for name, n in counts.items():
            print(f"{args.out / (name + '.txt')}: {n} records")
        print(f"total: {sum(counts.values())} records")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(PROG, main, None))
