"""The C batch backend: the C twin against the C plant, through ctypes, per chunk.

``rig/offline/c/batch_q15.c`` runs the firmware's own step
(``firmware_model/c/smc_q15.c``) against the C plant of ``rig/plant/c``
(RK4 of eqs. 1-2, the sensor quantiser) tick-major over a chunk of instances.
Its doubles are the numpy path's IEEE operations in the same order and it is
built with ``-ffp-contract=off``, so `run_loop` hands ``run_batch_q15`` the
same sums as the numpy loop, bit for bit (for states that stay finite).

The library is built with its Makefile into the C twin's cache mechanism
(`rig.native.twin.cached_library`, under ``.../tlfm-hil/c-batch/<digest>/``,
the digest over this folder's, the plant's and the twin's sources) on first
use, and needs ``make`` and a C compiler (`unavailable` says why not).
"""

__all__ = [
    "CHUNK",
    "C_DIR",
    "LIBRARY",
    "SOURCES",
    "BatchConfigC",
    "BatchInstanceC",
    "LinkCoeffsC",
    "LinkStateC",
    "bare_loop_path",
    "cache_root",
    "instance_array",
    "library",
    "library_path",
    "run_loop",
    "unavailable",
]

import ctypes
import functools
import math
from ctypes import POINTER, Structure, c_double, c_int64, c_size_t, c_uint32, c_void_p
from dataclasses import fields
from pathlib import Path

import numpy as np

from firmware_model.formats import PH_LSB_RAD, TH_LSB_RAD, THD_LSB_RAD_S, U_LSB_NM
from firmware_model.smc_q15 import SmcLinkQ15
from rig.native import twin as c_twin
from rig.native.twin import SmcC
from rig.offline.backend_io import LoopInputs, LoopSums
from rig.plant.physics import LinkCoeffs

C_DIR = Path(__file__).resolve().parent / "c"
PLANT_C_DIR = Path(__file__).resolve().parents[1] / "plant" / "c"
LIBRARY = "libtlfm_batch.so"
BARE_LOOP = "bench_bare"
# Instances per call: ~250 B each, so a chunk's state stays in L2 over its ticks.
CHUNK = 256
SOURCES = (PLANT_C_DIR, c_twin.C_DIR)  # the folders the Makefile compiles besides its own
_STATE = ("th", "thd", "ph", "phd")


class LinkCoeffsC(Structure):
    _fields_ = [("b_je", c_double), ("k_je", c_double), ("inv_je", c_double), ("k_sum", c_double)]


class LinkStateC(Structure):
    _fields_ = [(name, c_double) for name in _STATE]


class BatchConfigC(Structure):
    _fields_ = [
        ("inv_th_lsb", c_double),
        ("inv_thd_lsb", c_double),
        ("inv_ph_lsb", c_double),
        ("u_lsb", c_double),
        ("dt", c_double),
        ("ticks", c_uint32),
    ]


class BatchInstanceC(Structure):
    _fields_ = [
        ("smc", SmcC),
        ("c", LinkCoeffsC * 2),
        ("x", LinkStateC * 2),
        ("th_sum", c_double * 2),
        ("ph_sum", c_double * 2),
        ("u_sum", c_double * 2),
        ("phi_abs_max", c_double),
        ("saturations", c_int64),
    ]


_SIGNATURES = {
    "batch_q15_run": (None, [POINTER(BatchConfigC), c_void_p, c_size_t, c_void_p, c_size_t]),
    "quantise": (ctypes.c_int16, [c_double, c_double]),
    "rk4_link": (None, [POINTER(LinkCoeffsC), POINTER(LinkStateC), c_double, c_double]),
}


def cache_root() -> Path:
    """The C batch backends' build cache (``.../tlfm-hil/c-batch``)."""
    return c_twin.cache_dir().parent / "c-batch"


def unavailable() -> str | None:
    """Why the C backend cannot run here (no compiler, no make), or None."""
    if library_path().is_file():
        return None
    return c_twin.find_compiler()


def library_path() -> Path:
    """Where the cached ``libtlfm_batch.so`` of these sources is (or will be)."""
    return c_twin.library_path(C_DIR, cache_root(), LIBRARY, SOURCES)


def bare_loop_path() -> Path:
    """The bare C loop (``bench_bare``) of these sources, built into the cache if need be."""
    return c_twin.cached_library(C_DIR, cache_root(), BARE_LOOP, SOURCES)


@functools.cache
def library() -> ctypes.CDLL:
    """The backend's library, built on first use and loaded by `rig.native.twin.load_sized`:
    a `CTwinError` if it cannot be built or loaded, or its structs differ from the mirrors."""
    path = c_twin.cached_library(C_DIR, cache_root(), LIBRARY, SOURCES)
    return c_twin.load_sized(
        path, "the batch backend's library", _SIGNATURES, _SIZES, "rig.offline.c_batch"
    )


_SIZES = {"batch_q15_sizeof_instance": BatchInstanceC, "batch_q15_sizeof_config": BatchConfigC}


def _inverse_lsb(lsb: float) -> float:
    # x * (1/lsb) equals x / lsb only for a power-of-two lsb (see rig/plant/c/sensors.h).
    if math.frexp(lsb)[0] != 0.5:
        raise ValueError(f"LSB {lsb!r} is not a power of two: the C quantiser needs one")
    return 1.0 / lsb


def instance_array(c: SmcLinkQ15, boundary: bool, pc: LinkCoeffs, x0: np.ndarray) -> np.ndarray:
    """The ``batch_q15_instance_t`` array of N instances (numpy, the C layout), sums zero.

    ``c`` and ``pc`` are the batch path's stacked coefficients (fields of shape
    (2, N) or one shared int), ``x0`` the initial states, shape (8, N).
    """
    inst = np.zeros(x0.shape[1], dtype=np.dtype(BatchInstanceC))
    smc = inst["smc"]
    for f in fields(SmcLinkQ15):
        col = np.broadcast_to(np.asarray(getattr(c, f.name)), (2, x0.shape[1]))
        smc["link1"][f.name] = col[0]
        smc["link2"][f.name] = col[1]
    smc["boundary"] = boundary
    for name in ("b_je", "k_je", "inv_je", "k_sum"):
        inst["c"][name] = np.asarray(getattr(pc, name)).T
    for k, name in enumerate(_STATE):
        inst["x"][name] = x0[[k, 4 + k]].T
    return inst


def _config(n: int, dt: float) -> BatchConfigC:
    return BatchConfigC(
        _inverse_lsb(TH_LSB_RAD),
        _inverse_lsb(THD_LSB_RAD_S),
        _inverse_lsb(PH_LSB_RAD),
        U_LSB_NM,
        dt,
        n,
    )


def run_loop(loop: LoopInputs) -> LoopSums:
    """``loop.n`` ticks of every instance in C, one call per `CHUNK` instances.

    The same inputs as ``rig.offline.batch``'s numpy loop, the same `LoopSums` back.
    """
    lib = library()
    inst = instance_array(loop.c, loop.boundary, loop.pc, loop.x0)
    n_inst = inst.shape[0]
    hist = np.empty((loop.n, 8, n_inst)) if loop.record else None
    cfg = _config(loop.n, loop.dt)
    base, size = inst.ctypes.data, inst.dtype.itemsize
    for a in range(0, n_inst, CHUNK):
        b = min(a + CHUNK, n_inst)
        h = None if hist is None else hist.ctypes.data + a * hist.itemsize
        lib.batch_q15_run(ctypes.byref(cfg), base + a * size, b - a, h, n_inst)
    x = inst["x"]
    x_final = np.stack([x[name][:, link] for link in (0, 1) for name in _STATE], axis=1)
    return LoopSums(
        th=np.ascontiguousarray(inst["th_sum"].T),
        ph=np.ascontiguousarray(inst["ph_sum"].T),
        u=np.ascontiguousarray(inst["u_sum"].T),
        phi_abs_max=inst["phi_abs_max"].copy(),
        sats=inst["saturations"].astype(np.int64),
        x_final=x_final,
        hist=hist,
    )
