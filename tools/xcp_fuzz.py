"""Fuzz the firmware's XCP slave with random CTOs: no crash, no write outside the
calibration page, the protection state machine never skipped.

Usage::

    python -m tools.xcp_fuzz --count 1000000 --seed 0
    python -m tools.xcp_fuzz --count 20000 --python     # the Python model too, compared

Drives the C twin (``fw_node.c`` under ``-fsanitize=undefined``, through
`rig.native.twin`: a crash or undefined behaviour aborts the run) with ``--count``
random command frames on the XCP command ID, in two phases of half the count each:

*babbler*: a connected slave that nobody unlocks. Every frame is random (a known
command code with random parameters, or any 0..8 bytes), a tick follows one frame in
eight. Invariants after every frame: CAL/PAG and DAQ stay locked whenever the slave
is connected (no sequence without the key function unlocks it), the calibration
pages and the controller's coefficients never change, no DTO goes out.

*master*: the same, on a slave unlocked with the key function after each CONNECT it
sees (a legitimate master gone wild). Invariants after every frame: nothing outside
the slave's state changes (the supervisor's and the controller's bytes of ``fw_t``),
the reference page and the running set never change, the measurement page changes
only at ticks; after every tick the controller runs the running set (a committed set
is taken whole at the tick, nothing else reaches it).

With ``--python`` the same frames go to the Python model too and every response and
frame is compared with the C's (bit-exact); it is ~50 times slower, so use a smaller
count. Prints the counts and the rate; exits 1 if an invariant failed. The key is
guessed with probability 2**-32 a try: a babbler unlock is reported as a violation.
"""

import ctypes
import random
import sys
import time
from typing import Any

from firmware_model import xcp, xcp_map
from firmware_model.fw_node import FirmwareNode
from firmware_model.params import PAPER_PARAMS
from firmware_model.smc_q15 import smc_init_q15
from firmware_model.supervisor import FwConfig
from firmware_model.xcp_key import KEY_LEN, RESOURCE_CAL_PAG, RESOURCE_DAQ, seed_n_key
from rig.cli import CliError, Parser, int_at_least, run_main
from rig.native import twin

PROG = "python -m tools.xcp_fuzz"
EXIT_FAIL = 1
CMD = xcp_map.XCP_CMD_ID
CODES = (
    xcp.CMD_CONNECT,
    xcp.CMD_DISCONNECT,
    xcp.CMD_GET_STATUS,
    xcp.CMD_SYNCH,
    xcp.CMD_GET_COMM_MODE_INFO,
    xcp.CMD_GET_ID,
    xcp.CMD_GET_SEED,
    xcp.CMD_UNLOCK,
    xcp.CMD_SET_MTA,
    xcp.CMD_UPLOAD,
    xcp.CMD_SHORT_UPLOAD,
    xcp.CMD_BUILD_CHECKSUM,
    xcp.CMD_TRANSPORT_LAYER,
    xcp.CMD_DOWNLOAD,
    xcp.CMD_SET_CAL_PAGE,
    xcp.CMD_GET_CAL_PAGE,
    xcp.CMD_FREE_DAQ,
    xcp.CMD_ALLOC_DAQ,
    xcp.CMD_ALLOC_ODT,
    xcp.CMD_ALLOC_ODT_ENTRY,
    xcp.CMD_SET_DAQ_PTR,
    xcp.CMD_WRITE_DAQ,
    xcp.CMD_SET_DAQ_LIST_MODE,
    xcp.CMD_START_STOP_DAQ_LIST,
    xcp.CMD_START_STOP_SYNCH,
    xcp.CMD_GET_DAQ_CLOCK,
    xcp.CMD_GET_DAQ_PROCESSOR_INFO,
    xcp.CMD_GET_DAQ_RESOLUTION_INFO,
    xcp.CMD_GET_DAQ_EVENT_INFO,
)
# Addresses a fuzzer should hit: every area's edges and inside, and anywhere.
BASES = (xcp_map.CAL_BASE, xcp_map.MEAS_BASE, xcp_map.ID_BASE)
TICK_EVERY = 8  # one tick per this many frames, on average


def random_cto(rng: random.Random) -> bytes:
    """A CTO: a known command with small or edge parameters and an address near the map,
    or (one in eight) any 0..8 bytes."""
    if rng.random() < 0.125:
        return rng.randbytes(rng.randint(0, 8))
    addr = rng.choice(BASES) + rng.randint(-4, 96) if rng.random() < 0.8 else rng.getrandbits(32)
    params = [rng.choice((0, 1, 2, 4, 0xFF, rng.getrandbits(8))) for _ in range(3)]
    cto = bytes([rng.choice(CODES), *params]) + (addr & 0xFFFFFFFF).to_bytes(4, "little")
    return cto[: rng.randint(1, 8)] if rng.random() < 0.2 else cto


def _le32(v: int) -> bytes:
    return (v & 0xFFFFFFFF).to_bytes(4, "little")


def daq_setup(rng: random.Random) -> list[bytes]:
    """A DAQ list of 1..2 ODTs on random measurements, started: what makes DTOs flow."""
    n_odt = rng.randint(1, 2)
    pid_off = n_odt == 1 and rng.random() < 0.5
    ctos = [bytes([xcp.CMD_FREE_DAQ]), bytes([xcp.CMD_ALLOC_DAQ, 0, 1, 0])]
    ctos.append(bytes([xcp.CMD_ALLOC_ODT, 0, 0, 0, n_odt]))
    picks = [rng.sample(xcp_map.MEASUREMENTS, rng.randint(1, 3)) for _ in range(n_odt)]
    for j, ms in enumerate(picks):
        ctos.append(bytes([xcp.CMD_ALLOC_ODT_ENTRY, 0, 0, 0, j, len(ms)]))
    for j, ms in enumerate(picks):
        ctos.append(bytes([xcp.CMD_SET_DAQ_PTR, 0, 0, 0, j, 0]))
        for m in ms:
            size = min(xcp_map.CTYPES[m.ctype].size, 2)
            ctos.append(bytes([xcp.CMD_WRITE_DAQ, 0xFF, size, 0]) + _le32(m.address))
    mode = xcp.MODE_PID_OFF if pid_off else 0
    ctos.append(bytes([xcp.CMD_SET_DAQ_LIST_MODE, mode, 0, 0, 0, 0, 1, 0]))
    ctos.append(bytes([xcp.CMD_START_STOP_DAQ_LIST, 1, 0, 0]))
    return ctos


def page_push(rng: random.Random, page: bytes) -> list[bytes]:
    """The working page with a few bytes changed, pushed in 6-byte DOWNLOADs, committed."""
    new = bytearray(page)
    for _ in range(rng.randint(0, 3)):
        new[rng.randrange(xcp_map.CAL_SIZE - 1)] = rng.getrandbits(8)
    new[-1] = xcp_map.COMMIT_REQUEST
    ctos = [bytes([xcp.CMD_SET_MTA, 0, 0, 0]) + _le32(xcp_map.CAL_BASE)]
    for i in range(0, xcp_map.CAL_SIZE, 6):
        ctos.append(bytes([xcp.CMD_DOWNLOAD, len(new[i : i + 6]), *new[i : i + 6]]))
    return ctos


class Harness:
    """The C node (and, with ``python``, the Python model beside it) and the checks."""

    def __init__(self, lib: ctypes.CDLL, python: bool) -> None:
        s = smc_init_q15(PAPER_PARAMS)
        self.cn = twin.CNode(lib, s, FwConfig())
        self.py = FirmwareNode(s, FwConfig()) if python else None
        x = twin.FwC.xcp
        self.xcp_lo, self.xcp_hi = x.offset, x.offset + x.size
        self.violations: list[str] = []
        self.counts = {"ctos": 0, "responses": 0, "errors": 0, "ticks": 0, "dtos": 0}
        self.counts |= {"commits": 0, "unlocks": 0, "mismatches": 0}

    def _violate(self, what: str, cto: bytes) -> None:
        if len(self.violations) < 10:
            self.violations.append(f"{what} (after CTO {cto.hex() or '-'})")
        self.counts["violations"] = self.counts.get("violations", 0) + 1

    def cto(self, cto: bytes) -> bytes:
        self.counts["ctos"] += 1
        self.cn.on_frame(CMD, False, False, False, cto)
        got = self.cn.reply()
        if self.py is not None:
            self.py.on_frame(CMD, False, False, False, cto)
            if self.py.reply() != got:
                self.counts["mismatches"] += 1
                self._violate("Python and C responses differ", cto)
        res = got[0][1] if got else b""
        self.counts["responses"] += bool(res)
        self.counts["errors"] += res[:1] == b"\xfe"
        return res

    def tick(self) -> list[tuple[int, bytes]]:
        self.counts["ticks"] += 1
        before = self.cn.fw.xcp.cal_commits
        frames = self.cn.tick()
        if self.py is not None and self.py.tick() != frames:
            self.counts["mismatches"] += 1
            self._violate("Python and C tick frames differ", b"")
        self.counts["dtos"] += sum(1 for can_id, _ in frames if can_id in xcp_map.XCP_DAQ_IDS)
        self.counts["commits"] += self.cn.fw.xcp.cal_commits - before
        return frames

    def snapshot(self) -> bytes:
        return ctypes.string_at(ctypes.addressof(self.cn.fw), ctypes.sizeof(self.cn.fw))

    def outside_xcp(self, raw: bytes) -> bytes:
        return raw[: self.xcp_lo] + raw[self.xcp_hi :]

    def unlock(self) -> None:
        for resource in (RESOURCE_CAL_PAG, RESOURCE_DAQ):
            seed = self.cto(bytes([xcp.CMD_GET_SEED, 0, resource]))
            if seed[:2] == bytes([0xFF, 4]):
                self.cto(bytes([xcp.CMD_UNLOCK, KEY_LEN, *seed_n_key(resource, seed[2:6])]))
                self.counts["unlocks"] += 1


def babbler(h: Harness, rng: random.Random, n: int) -> None:
    """Nobody holds the key: nothing unlocks, the calibration never changes."""
    x = h.cn.fw.xcp
    ref = bytes(x.cal_ref)
    coeffs = bytes(h.cn.fw.smc.link1) + bytes(h.cn.fw.smc.link2)
    h.cto(bytes([xcp.CMD_CONNECT, 0]))
    for _ in range(n):
        cto = random_cto(rng)
        h.cto(cto)
        if x.connected and x.locked != 0x05:
            h._violate(f"unlocked without the key: locked = 0x{x.locked:02X}", cto)
            h.cto(bytes([xcp.CMD_CONNECT, 0]))
        if (
            bytes(x.cal_work[: xcp_map.CAL_SIZE]) != ref
            or bytes(x.cal_run) != ref
            or bytes(x.cal_ref) != ref
        ):
            h._violate("a calibration page changed without CAL/PAG unlocked", cto)
        if rng.randrange(TICK_EVERY) == 0:
            frames = h.tick()
            if len(frames) != 1 + (h.cn.fw.ticks % 100 == 0):
                h._violate("a DTO went out without DAQ unlocked", cto)
            if bytes(h.cn.fw.smc.link1) + bytes(h.cn.fw.smc.link2) != coeffs:
                h._violate("the controller's coefficients changed", cto)


def master(h: Harness, rng: random.Random, n: int) -> None:
    """Unlocked by the key after each CONNECT: CTOs write nothing but the slave's own state."""
    x = h.cn.fw.xcp
    ref = bytes(x.cal_ref)
    h.cto(bytes([xcp.CMD_CONNECT, 0]))
    h.unlock()
    queue: list[bytes] = []
    for _ in range(n):
        if not queue and rng.random() < 0.02:  # now and then what a real master sends
            queue = (
                daq_setup(rng)
                if rng.random() < 0.5
                else page_push(rng, bytes(x.cal_work[: xcp_map.CAL_SIZE]))
            )
        cto = queue.pop(0) if queue else random_cto(rng)
        before = h.snapshot()
        run, meas = bytes(x.cal_run), bytes(x.meas[: xcp_map.MEAS_SIZE])
        h.cto(cto)
        if cto[:1] == bytes([xcp.CMD_CONNECT]):
            h.unlock()
        after = h.snapshot()
        if h.outside_xcp(after) != h.outside_xcp(before):
            h._violate("a CTO wrote outside the XCP slave's state", cto)
        if (
            bytes(x.cal_ref) != ref
            or bytes(x.cal_run) != run
            or bytes(x.meas[: xcp_map.MEAS_SIZE]) != meas
        ):
            h._violate("a CTO wrote the reference page, the running set or a measurement", cto)
        if rng.randrange(TICK_EVERY) == 0:
            h.tick()
            page = bytearray(x.cal_run)
            links = twin.SmcLinkC(), twin.SmcLinkC()
            ctypes.memmove(ctypes.addressof(links[0]), bytes(page[: xcp_map.LINK_SIZE]), 20)
            ctypes.memmove(ctypes.addressof(links[1]), bytes(page[xcp_map.LINK_SIZE : 40]), 20)
            if bytes(h.cn.fw.smc.link1) != bytes(links[0]) or bytes(h.cn.fw.smc.link2) != bytes(
                links[1]
            ):
                h._violate("the controller does not run the running set", cto)


def fuzz(count: int, seed: int, python: bool) -> dict[str, Any]:
    """Run both phases; the counts, the violations and the wall time."""
    try:
        lib = twin.load(twin.cached_library(library="libtlfm_fw_ubsan.so"))
    except twin.CTwinError as e:
        raise CliError(str(e)) from None
    rng = random.Random(seed)
    h = Harness(lib, python)
    t0 = time.perf_counter()
    babbler(h, rng, count // 2)
    master(h, rng, count - count // 2)
    return {"counts": h.counts, "violations": h.violations, "seconds": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> int:
    p = Parser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument(
        "--count", type=int_at_least(2), default=100_000, help="CTOs, in two phases (100000)"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (0)")
    p.add_argument("--python", action="store_true", help="run the Python model beside the C")
    args = p.parse_args(argv)
    res = fuzz(args.count, args.seed, args.python)
    c = res["counts"]
    print(f"{PROG} --count {args.count} --seed {args.seed}" + " --python" * args.python)
    print(", ".join(f"{k} {v}" for k, v in c.items()))
    print(f"crashes 0 (the run completed under UBSan), {c['ctos'] / res['seconds']:.0f} CTO/s")
    for v in res["violations"]:
        print(f"  violation: {v}")
    return EXIT_FAIL if c.get("violations", 0) else 0


if __name__ == "__main__":
    sys.exit(run_main(PROG, main, None))
