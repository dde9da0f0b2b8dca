"""Bounded per-tick statistics: a run of an hour holds what a run of a second holds.

`UsHistogram` replaces the per-tick lists of lateness and latency: fixed 1 us bins
(p50/p99 to 1 us), an exact count and an exact maximum. `Tally` replaces the lists
of CPU times per tick: a count and an exact integer total.
"""

__all__ = ["HIST_BINS_US", "Tally", "UsHistogram"]

from array import array
from collections.abc import Iterable

import numpy as np

HIST_BINS_US = 100_000  # 1 us bins up to 100 ms; later values share the last bin


class UsHistogram:
    """Durations in 1 us bins, with the exact count, maximum and count above a limit.

    Parameters
    ----------
    over_ns : int or None
        Also count the values above this many ns exactly (the deadline misses).
    """

    def __init__(self, over_ns: int | None = None, n_bins: int = HIST_BINS_US + 1) -> None:
        self.bins = array("q", bytes(8 * n_bins))
        self.count = 0
        self.max_ns = 0
        self.over_ns = over_ns
        self.over = 0
        self._top = 0  # highest bin in use: a percentile scans no further
        self._seen: tuple[int, np.ndarray] | None = None  # (count, running counts) cached

    def add_ns(self, ns: int) -> None:
        """One duration, ns; a negative one (woken early by a stop) counts as 0."""
        if self.count == 0 or ns > self.max_ns:
            self.max_ns = ns
        self.count += 1
        if self.over_ns is not None and ns > self.over_ns:
            self.over += 1
        b = ns // 1000 if ns > 0 else 0  # min(max(ns, 0) // 1000, HIST_BINS_US), no calls
        if b > HIST_BINS_US:
            b = HIST_BINS_US
        self.bins[b] += 1
        if b > self._top:
            self._top = b

    def add_s(self, s: float) -> None:
        """One duration, s."""
        self.add_ns(round(s * 1e9))

    def percentile_us(self, q: float) -> float:
        """The q-th percentile (0..100), us: the bin holding the value of rank
        ceil(q/100 * count) (nearest rank), never above the exact maximum; 0.0 when empty."""
        if self.count == 0:
            return 0.0
        rank = max(1, -(-q * self.count // 100))
        # Vectorised: the metrics are snapshot every 100 ticks from the timed loop, and a
        # Python scan of tens of thousands of bins there stalled it for milliseconds.
        if self._seen is None or self._seen[0] != self.count:
            self._seen = (self.count, np.cumsum(self._view(self._top + 1)))
        b = int(np.searchsorted(self._seen[1], rank))  # first bin whose running count >= rank
        if b > self._top:
            return self.max_us
        return float(min(b, max(self.max_ns, 0) / 1000.0))

    def _view(self, n: int) -> np.ndarray:
        """The first ``n`` bins as an int64 array sharing this histogram's memory."""
        return np.frombuffer(self.bins, dtype=np.int64, count=n)

    @property
    def max_us(self) -> float:
        return self.max_ns / 1000.0 if self.count else 0.0

    @classmethod
    def merged(cls, hists: Iterable["UsHistogram"]) -> "UsHistogram":
        """One histogram of the values of all of ``hists``."""
        hists = list(hists)
        out = cls(n_bins=max((h._top for h in hists), default=0) + 1)  # no add_ns on it
        for h in hists:
            if h.count == 0:
                continue
            out.max_ns = h.max_ns if out.count == 0 else max(out.max_ns, h.max_ns)
            out.count += h.count
            out.over += h.over
            n = h._top + 1
            out._view(n)[:] += h._view(n)
            out._top = max(out._top, h._top)
        return out


class Tally:
    """A count and an exact integer total (ns of CPU per tick): ``append`` as on a list."""

    def __init__(self) -> None:
        self.count = 0
        self.total = 0

    def append(self, v: int) -> None:
        self.count += 1
        self.total += v

    def mean(self) -> float:
        return self.total / self.count if self.count else 0.0

    def __len__(self) -> int:
        return self.count
