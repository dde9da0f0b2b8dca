"""Vectorised closed loop: N instances of the Q15 firmware and the plant at once.

For Monte Carlo over parameter spreads and initial states. Nothing here
re-states the law or the physics: ``smc_law_q15`` and ``rk4_link`` run
unchanged on numpy arrays of shape (2, N) (link, instance), with numpy's
``sign`` and ``clip`` in place of the scalar helpers. int64 holds every
intermediate of the law (the widest, the boundary-layer product, is below
2**60), float64 operations are the same IEEE operations in the same order,
so each instance is bit-identical to a scalar
``rig.offline.closed_loop.run_q15`` with the same parameters (tested), and to
itself in any other batch: chunking the instances changes no bit. Spreading the
chunks over processes or machines is ``rig.campaign.engine``'s (Dask).
"""

__all__ = [
    "BACKENDS",
    "BatchResult",
    "NumpyOps",
    "concat_results",
    "run_batch_q15",
    "sample_instances",
]

import ctypes
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from firmware_model.formats import PH_LSB_RAD, TH_LSB_RAD, THD_LSB_RAD_S, U_LSB_NM
from firmware_model.params import SmcParams
from firmware_model.smc_q15 import SmcLinkQ15, smc_init_q15, smc_law_q15
from rig.offline.backend_io import LoopInputs, LoopSums
from rig.plant.physics import DT, LinkCoeffs, PlantParams, link_coeffs, rk4_link
from rig.plant.sensors import quantise_array
from rig.plant.simulator import PAPER_X0

_M_TRIM_THRESHOLD = -1  # glibc mallopt parameters
_M_MMAP_THRESHOLD = -3


class NumpyOps:
    """Array versions of the law's non-arithmetic helpers (``clip_q63``: ``clip`` on int64)."""

    sign = staticmethod(np.sign)
    clip = staticmethod(np.clip)
    clip_q63 = staticmethod(np.clip)


@dataclass
class BatchResult:
    """Per-instance summary of a batch run (arrays of shape (N,) or (N, 8))."""

    theta1_mean: np.ndarray
    theta2_mean: np.ndarray
    u1_mean: np.ndarray
    u2_mean: np.ndarray
    phi1_mean: np.ndarray
    phi2_mean: np.ndarray
    x_final: np.ndarray
    phi_abs_max: np.ndarray
    output_saturations: np.ndarray
    x_history: np.ndarray | None = None  # (n, 8, N) when record=True


def sample_instances(
    n: int, spread_pct: float, seed: int
) -> tuple[list[SmcParams], list[PlantParams], list[tuple[float, ...]]]:
    """Draw n parameter sets and initial states around the paper's.

    Plant parameters (b, k, Je, Jl) vary uniformly by +-spread_pct %, and
    the controller is built from the *nominal* plant (a firmware does not
    know its arm's spread). Initial joint rates vary by +-spread_pct % too.
    """
    rng = np.random.default_rng(seed)
    f = spread_pct / 100.0
    nominal = PlantParams()
    smc = SmcParams()
    smcs, plants, x0s = [], [], []
    for _ in range(n):
        r = rng.uniform(1.0 - f, 1.0 + f, size=7)
        plants.append(
            PlantParams(
                b_eq=nominal.b_eq * r[0],
                k_stiff=nominal.k_stiff * r[1],
                j_eq=(nominal.j_eq[0] * r[2], nominal.j_eq[1] * r[3]),
                j_link=(nominal.j_link[0] * r[4], nominal.j_link[1] * r[5]),
            )
        )
        smcs.append(smc)
        x0 = list(PAPER_X0)
        x0[1] *= r[6]
        x0[5] *= r[6]
        x0s.append(tuple(x0))
    return smcs, plants, x0s


def _stack_links(smcs: list[SmcParams]) -> tuple[SmcLinkQ15, bool]:
    insts = [smc_init_q15(p) for p in smcs]
    boundary = insts[0].boundary
    if any(s.boundary != boundary for s in insts):
        raise ValueError("all instances of a batch must share the boundary-layer setting")
    cols: dict[str, object] = {}
    for f in fields(SmcLinkQ15):
        col = np.array(
            [[getattr(s.link1, f.name) for s in insts], [getattr(s.link2, f.name) for s in insts]],
            dtype=np.int64,
        )
        # A field shared by every instance stays a Python int: numpy broadcasts it, and a
        # shift by one scalar count is several times faster than by an array of counts.
        cols[f.name] = int(col[0, 0]) if (col == col[0, 0]).all() else col
    return SmcLinkQ15(**cols), boundary


def _keep_freed_memory_in_heap() -> None:
    # Each (2, N) temporary is ~160 KB, above glibc's mmap threshold: without this every
    # numpy operation maps fresh pages and faults them in, which costs 3-4x the arithmetic.
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:  # not glibc: nothing to tune
        return
    libc.mallopt(_M_TRIM_THRESHOLD, 1 << 30)
    libc.mallopt(_M_MMAP_THRESHOLD, 32 << 20)


BACKENDS = ("numpy", "c")


def run_batch_q15(
    duration: float,
    smcs: list[SmcParams],
    plants: list[PlantParams],
    x0s: list[tuple[float, ...]],
    dt: float = DT,
    record: bool = False,
    backend: str = "numpy",
) -> BatchResult:
    """Run N = len(smcs) Q15 closed loops in lock-step on arrays of shape (2, N).

    Each instance is independent of the others in the arrays, so any split into
    chunks gives the same results bit for bit (`concat_results` joins them).
    ``backend`` "c" runs the C twin against the C plant (``rig.offline.c_batch``,
    built on first use; needs a C compiler) instead of numpy: the same
    BatchResult bit for bit, about 3x faster.
    """
    n_inst = len(smcs)
    if not (len(plants) == len(x0s) == n_inst):
        raise ValueError("smcs, plants and x0s must have the same length")
    if backend not in BACKENDS:
        raise ValueError(f"backend {backend!r}: must be one of {', '.join(BACKENDS)}")
    c, boundary = _stack_links(smcs)
    pc = _plant_coeffs(plants)
    x0 = np.array(x0s, dtype=float).T  # (8, N)
    n = round(duration / dt)
    loop = LoopInputs(c, boundary, pc, x0, n, dt, record)
    if backend == "c":
        from rig.offline import c_batch  # builds a library: only when asked

        sums = c_batch.run_loop(loop)
    else:
        sums = _numpy_loop(loop)
    return BatchResult(
        theta1_mean=sums.th[0] / n,
        theta2_mean=sums.th[1] / n,
        u1_mean=sums.u[0] / n,
        u2_mean=sums.u[1] / n,
        phi1_mean=sums.ph[0] / n,
        phi2_mean=sums.ph[1] / n,
        x_final=sums.x_final,
        phi_abs_max=sums.phi_abs_max,
        output_saturations=sums.sats,
        x_history=sums.hist,
    )


def _plant_coeffs(plants: list[PlantParams]) -> LinkCoeffs:
    n_inst = len(plants)
    arr = np.array
    return link_coeffs(
        arr([p.b_eq for p in plants] * 2).reshape(2, n_inst),
        arr([p.k_stiff for p in plants] * 2).reshape(2, n_inst),
        arr([[p.j_eq[0] for p in plants], [p.j_eq[1] for p in plants]]),
        arr([[p.j_link[0] for p in plants], [p.j_link[1] for p in plants]]),
    )


def _numpy_loop(loop: LoopInputs) -> LoopSums:
    c, boundary, pc, x0, n, dt, record = (
        loop.c,
        loop.boundary,
        loop.pc,
        loop.x0,
        loop.n,
        loop.dt,
        loop.record,
    )
    _keep_freed_memory_in_heap()
    n_inst = x0.shape[1]
    th, thd, ph, phd = x0[[0, 4]], x0[[1, 5]], x0[[2, 6]], x0[[3, 7]]  # each (2, N)
    acc = {k: np.zeros((2, n_inst)) for k in ("th", "ph", "u")}
    phi_abs_max = np.zeros(n_inst)
    sats = np.zeros(n_inst, dtype=np.int64)
    hist = np.empty((n, 8, n_inst)) if record else None
    for i in range(n):
        th_r = quantise_array(th, TH_LSB_RAD)
        thd_r = quantise_array(thd, THD_LSB_RAD_S)
        ph_r = quantise_array(ph, PH_LSB_RAD)
        r = smc_law_q15(c, boundary, th_r, thd_r, ph_r, NumpyOps)
        u_raw, pre = r.u, r.acc
        sats += (u_raw != pre).any(axis=0)
        u = u_raw * U_LSB_NM
        th, thd, ph, phd = rk4_link(pc, th, thd, ph, phd, u, dt)
        acc["th"] += th
        acc["ph"] += ph
        acc["u"] += u
        np.maximum(phi_abs_max, np.abs(ph).max(axis=0), out=phi_abs_max)
        if hist is not None:
            hist[i] = (th[0], thd[0], ph[0], phd[0], th[1], thd[1], ph[1], phd[1])
    x_final = np.stack([th[0], thd[0], ph[0], phd[0], th[1], thd[1], ph[1], phd[1]], axis=1)
    return LoopSums(acc["th"], acc["ph"], acc["u"], phi_abs_max, sats, x_final, hist)


def concat_results(parts: list[BatchResult]) -> BatchResult:
    """The results of consecutive chunks as one batch, in order."""
    merged: dict[str, Any] = {}
    for f in fields(BatchResult):
        vals = [getattr(r, f.name) for r in parts]
        if vals[0] is None:
            merged[f.name] = None
        else:
            merged[f.name] = np.concatenate(vals, axis=-1 if f.name == "x_history" else 0)
    return BatchResult(**merged)
