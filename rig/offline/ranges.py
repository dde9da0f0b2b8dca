"""Range instrumentation of the Q15 step (analysis only, never in the hot path).

Like Fixed-Point Designer's min/max logging: replay the raw sensor inputs of
a recorded run through ``smc_law_q15`` on arrays (one element per tick), and
report for every intermediate its min, max, how often it saturated, and the
headroom in bits between what was used and what its C container holds.
"""

__all__ = ["CONTAINER_BITS", "RangeRow", "format_ranges", "law_ranges"]

import math
from dataclasses import dataclass

import numpy as np

from firmware_model.params import SmcParams
from firmware_model.q15 import INT16_MAX, INT16_MIN
from firmware_model.smc_q15 import LAW_INTERMEDIATES, SW_ONE, smc_init_q15, smc_law_q15
from rig.analysis.trace import Trace
from rig.offline.batch import NumpyOps

# C container of each intermediate, in bits (q15_t, q31_t, q63_t).
CONTAINER_BITS = {
    "th": 16,
    "thd": 16,
    "ph": 16,
    "u": 16,
    "sgn_s": 16,
    "s_zeta": 64,
    "s_acc": 64,
    "sw": 32,
    "k_term": 32,
    "t_thd": 32,
    "t_ph": 32,
    "acc": 32,
}


@dataclass(frozen=True)
class RangeRow:
    """Observed range of one intermediate of one link."""

    link: int
    name: str
    vmin: int
    vmax: int
    saturations: int
    bits: int

    @property
    def used_bits(self) -> int:
        """Magnitude bits needed for the largest |value| seen (sign excluded)."""
        m = max(abs(self.vmin), abs(self.vmax))
        return 0 if m == 0 else math.ceil(math.log2(m + 1))

    @property
    def headroom_bits(self) -> int:
        """Unused magnitude bits of the container."""
        return self.bits - 1 - self.used_bits


def law_ranges(trace: Trace, smc_params: SmcParams | None = None) -> list[RangeRow]:
    """Ranges of the inputs and every intermediate of a q15 trace's steps."""
    if trace.raw is None:
        raise ValueError("range instrumentation needs a q15 trace (raw sensor values)")
    s = smc_init_q15(smc_params or SmcParams())
    rows: list[RangeRow] = []
    for link, c, base in ((1, s.link1, 0), (2, s.link2, 3)):
        th, thd, ph = (trace.raw[:, base + i] for i in range(3))
        for name, v in (("th", th), ("thd", thd), ("ph", ph)):
            sat = int(((v == INT16_MAX) | (v == INT16_MIN)).sum())
            rows.append(RangeRow(link, name, int(v.min()), int(v.max()), sat, 16))
        out = smc_law_q15(c, s.boundary, th, thd, ph, NumpyOps)
        values = {name: getattr(out, name) for name in LAW_INTERMEDIATES}
        for name in LAW_INTERMEDIATES:
            v = np.asarray(values[name])
            sat = 0
            if name == "u":
                sat = int((values["acc"] != values["u"]).sum())
            elif name == "sw" and s.boundary:
                sat = int((np.abs(v) == SW_ONE).sum())
            rows.append(RangeRow(link, name, int(v.min()), int(v.max()), sat, CONTAINER_BITS[name]))
    return rows


def format_ranges(rows: list[RangeRow]) -> str:
    """A fixed-width table of the rows."""
    head = (
        f"{'link':>4} {'signal':<8} {'min':>16} {'max':>16} {'sat':>6} {'type':>6} {'headroom':>9}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r.link:>4} {r.name:<8} {r.vmin:>16} {r.vmax:>16} {r.saturations:>6} "
            f"{'q' + str(r.bits - 1) + '_t':>6} {r.headroom_bits:>6} bit"
        )
    return "\n".join(lines)
