"""A pyxcp session against the firmware, as an engineer would script one (run by
``tests/rig/hil/test_pyxcp.py`` and the PIL test, in a process of its own).

Usage::

    python tests/rig/hil/pyxcp_session.py -c dbc/pyxcp_conf.py \\
        --Can.interface=udp_multicast --Can.channel=239.74.163.52 --Udp_Multicast.port=N \\
        --out session.json [--ticks 10000] [--lists 4] [--rtt 200] [--k-sw 0.015]

CONNECT, GET_COMM_MODE_INFO, unlock CAL/PAG and DAQ with the configuration's key
function, time SHORT_UPLOADs of the tick counter (``--rtt``), read the gain page (by
SHORT_UPLOADs), wait until the firmware ticks (a plant started it), download a new
switching gain K for both links and write the commit byte (``--k-sw``; 0: none), wait
until the firmware took the set, then run up to four DAQ lists (``--lists``) on event
channel 0 (the 1 ms tick; each list one ODT: the tick counter, or its low half, and link
1's values)
until ``--ticks`` ticks went by (0: no DAQ). Writes one JSON document to ``--out``: the
gains read before and after, the commit, the round trips in microseconds, every DTO's
decoded values per list with the names of the values (pyxcp's order, its headers).
"""

import argparse
import json
import statistics
import sys
import threading
import time
from typing import Any

from pyxcp.cmdline import ArgumentParser
from pyxcp.daq_stim import DaqList, DaqOnlinePolicy

from firmware_model import formats, xcp_map
from firmware_model.supervisor import FW_RUN
from firmware_model.xcp import MAX_CTO
from firmware_model.xcp_map import measurement

DAQ_WAIT_S = 60.0  # against a hang only: the DAQ normally ends after --ticks ticks
START_WAIT_S = 60.0  # against a hang only: until a plant started the firmware
COMMIT_WAIT_S = 10.0  # against a hang only: a committed set is taken at the next tick

# (list name, measurements): each list one DTO a tick, <= 8 bytes (PID_OFF); the first
# measurement keys a sample to its tick (the low 16 bits of the counter after list 0).
LISTS: tuple[tuple[str, tuple[tuple[str, str, str], ...]], ...] = (
    ("tick", (("ticks", "ticks", "U32"), ("u1", "u1", "I16"), ("u2", "u2", "I16"))),
    ("surface", (("ticks16", "ticks", "U16"), ("s1", "s1", "I32"), ("state", "state", "U8"),
                 ("fault_code", "fault_code", "U8"))),
    ("equivalent", (("ticks16", "ticks", "U16"), ("u_eq1", "u_eq1", "I32"),
                    ("sat1", "sat1", "U8"), ("sat2", "sat2", "U8"))),
    ("switching", (("ticks16", "ticks", "U16"), ("u_sw1", "u_sw1", "I32"),
                   ("sgn1", "sgn1", "I8"), ("sgn2", "sgn2", "I8"))),
)  # fmt: skip


class Collect(DaqOnlinePolicy):  # type: ignore[misc]
    """Every DTO's decoded values, per list, as they arrive; ``ticks`` counts list 0's."""

    def __init__(self, daq_lists: list[Any]) -> None:
        super().__init__(daq_lists)
        self.samples: list[list[list[int]]] = [[] for _ in daq_lists]
        self.enough = threading.Event()
        self.want = 0

    def initialize(self) -> None:
        pass

    def finalize(self) -> None:
        pass

    def on_daq_list(self, daq_list: int, ts0: int, ts1: int, payload: list[Any]) -> None:
        self.samples[daq_list].append([int(v) for v in payload])
        if daq_list == 0 and self.want and len(self.samples[0]) >= self.want:
            self.enough.set()  # list 0 counts the ticks


def daq_lists(n: int) -> list[Any]:
    """The first ``n`` of `LISTS` as pyxcp's DAQ lists."""
    out = []
    for name, entries in LISTS[:n]:
        meas = [(label, measurement(src).address, 0, kind) for label, src, kind in entries]
        out.append(
            DaqList(name=name, event_num=xcp_map.DAQ_EVENT_TICK, stim=False,
                    enable_timestamps=False, measurements=meas, priority=0, prescaler=1)
        )  # fmt: skip
    return out


def read_u(x: Any, name: str) -> int:
    m = measurement(name)
    size = xcp_map.CTYPES[m.ctype].size
    return int.from_bytes(x.shortUpload(size, m.address), "little")


def round_trips(x: Any, n: int) -> dict[str, float]:
    """SHORT_UPLOAD of the tick counter, ``n`` times: request to response, in us."""
    addr = measurement("ticks").address
    us = []
    for _ in range(n):
        t0 = time.perf_counter_ns()
        x.shortUpload(4, addr)
        us.append((time.perf_counter_ns() - t0) / 1000.0)
    if not us:
        return {}
    us.sort()
    return {"n": n, "median": statistics.median(us), "p99": us[int(0.99 * (n - 1))],
            "min": us[0], "max": us[-1]}  # fmt: skip


def read_page(x: Any, base: int, size: int) -> bytes:
    """``size`` bytes from ``base`` by SHORT_UPLOADs of at most 7: each names its address,
    so pyxcp's repeat after a lost frame reads the same bytes. (``fetch``'s UPLOADs run
    from the MTA, and pyxcp's recovery sets it back to the start of the fetch: the rest
    of the page would arrive 7 bytes late, e.g. ph_fract's high byte and ph_rshift read
    as k_sw.)"""
    step = MAX_CTO - 1  # the response's PID, then the data
    return b"".join(x.shortUpload(min(step, size - at), base + at) for at in range(0, size, step))


def read_gains(x: Any) -> dict[str, int]:
    page = read_page(x, xcp_map.CAL_BASE, xcp_map.CAL_SIZE)
    out = {}
    for c in xcp_map.CAL_FIELDS:
        t = xcp_map.CTYPES[c.spec.ctype]
        at = c.address - xcp_map.CAL_BASE
        out[c.name] = int.from_bytes(page[at : at + t.size], "little", signed=t.signed)
    out["cal_commit"] = page[xcp_map.CAL_COMMIT - xcp_map.CAL_BASE]
    return out


def wait_running(x: Any) -> None:
    """Until the firmware ticks (a plant's START: before it the slave answers but no tick
    takes a commit, and the measurement page stands still)."""
    end = time.monotonic() + START_WAIT_S
    while read_u(x, "state") != FW_RUN or read_u(x, "ticks") == 0:
        if time.monotonic() >= end:
            raise SystemExit(f"the firmware did not start ticking within {START_WAIT_S:.0f} s")
        time.sleep(0.05)


def commit_k_sw(x: Any, k_sw_nm: float) -> dict[str, int]:
    """Both links' k_sw (one DOWNLOAD each: a whole field), then the commit byte, last;
    waits until the firmware took the set (cal_commits counts it)."""
    raw = round(k_sw_nm / formats.U_LSB_NM)
    wait_running(x)
    before = read_u(x, "cal_commits")
    for link in (1, 2):
        x.setMta(xcp_map.cal_field(f"link{link}.k_sw").address)
        x.download(raw.to_bytes(2, "little", signed=True))
    x.setMta(xcp_map.CAL_COMMIT)
    x.download(bytes([xcp_map.COMMIT_REQUEST]))
    end = time.monotonic() + COMMIT_WAIT_S
    while read_u(x, "cal_commits") == before and time.monotonic() < end:
        time.sleep(0.005)
    return {"k_sw": raw, "commits_before": before, "commits_after": read_u(x, "cal_commits"),
            "tick_after": read_u(x, "ticks")}  # fmt: skip


def run_daq(policy: Collect, ticks: int) -> dict[str, Any]:
    policy.want = ticks
    policy.setup()
    # pyxcp orders a list's entries as it packs its ODT (larger first, neighbours merged):
    # its headers name the payload's values in that order.
    names = [[h[0] for h in dl.headers] for dl in policy.daq_lists]
    t0 = time.monotonic()
    policy.start()
    policy.enough.wait(DAQ_WAIT_S)
    policy.stop()
    time.sleep(0.2)  # the DTOs already on their way
    return {"seconds": time.monotonic() - t0, "samples": policy.samples, "lists": names}


class _NeverSet(threading.Event):
    """An event that never fires."""

    def set(self) -> None:
        pass


def no_timeout_reset_by_dtos(x: Any) -> None:
    """pyxcp restarts a command's answer timeout at every DTO, so while DAQ runs a command
    or answer lost on the way (a full UDP receive buffer on a loaded machine) is waited
    for forever; e.g. a lost START_STOP_SYNCH stop leaves the DAQ running and the session
    hung. Without the restart the command times out and pyxcp's SYNCH and repeat recover
    it, as with no DAQ running."""
    x.transport.timer_restart_event = _NeverSet()


def main() -> int:
    mine = argparse.ArgumentParser(add_help=False)
    mine.add_argument("--ticks", type=int, default=10_000)
    mine.add_argument("--lists", type=int, choices=range(1, len(LISTS) + 1), default=len(LISTS))
    mine.add_argument("--rtt", type=int, default=200)
    mine.add_argument("--k-sw", type=float, default=0.015)
    mine.add_argument("--out", required=True, help="the JSON document (pyxcp logs to stdout)")
    ap = ArgumentParser(mine)
    policy = Collect(daq_lists(ap.args.lists))
    doc: dict[str, Any] = {}
    with ap.run(policy=policy) as x:
        no_timeout_reset_by_dtos(x)
        x.connect()
        x.getCommModeInfo()
        x.cond_unlock()
        doc["rtt_us"] = round_trips(x, ap.args.rtt)
        doc["gains_before"] = read_gains(x)
        if ap.args.k_sw:
            doc["commit"] = commit_k_sw(x, ap.args.k_sw)
            doc["gains_after"] = read_gains(x)
        if ap.args.ticks:
            doc["daq"] = run_daq(policy, ap.args.ticks)
        x.disconnect()
    with open(ap.args.out, "w", encoding="utf-8") as f:
        json.dump(doc, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
