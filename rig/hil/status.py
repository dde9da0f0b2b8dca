"""The live status line of ``rig.run``: at most 10 updates a second, on stderr.

A daemon thread reads the plant's counters (plain ints and list lengths, safe
to read while the loop writes them) so the 1 kHz loops never format text. On
a terminal the line is redrawn in place; otherwise one line a second is
printed, so CI logs stay short.
"""

__all__ = ["StatusLine"]

import sys
import threading
import time

from rig.hil.plant_node import PlantNode
from rig.hil.port import Port

UPDATE_S = 0.1  # 10 updates/s at most


class StatusLine:
    """Elapsed time, ticks/s, bus load, lateness and fault counts, while a run goes."""

    def __init__(
        self, enabled: bool, plant: PlantNode, port: Port, bitrate: int, sim_time: bool = False
    ) -> None:
        self.enabled = enabled
        self.sim_time = sim_time  # lock-step: bus load per simulated second (tick n at n ms)
        self.plant = plant
        self.port = port
        self.bitrate = bitrate
        self.tty = sys.stderr.isatty()
        self.lateness: list[int] | None = None  # a schedule's lateness list, when real-time
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="status", daemon=True)

    def start(self) -> None:
        if self.enabled:
            self._t0 = time.perf_counter()
            self._thread.start()

    def stop(self) -> None:
        if self.enabled and self._thread.is_alive():
            self._stop.set()
            self._thread.join(1.0)
            if self.tty:
                sys.stderr.write("\n")
                sys.stderr.flush()

    def _line(self, last: tuple[float, int, int]) -> tuple[str, tuple[float, int, int]]:
        now = time.perf_counter()
        ticks = self.plant.tick
        bits = self.port.bits
        t_prev, ticks_prev, bits_prev = last
        dt = max(now - t_prev, 1e-9)
        rate = (ticks - ticks_prev) / dt
        # The bus's load is per second of the time the frames live in: simulated in
        # lock-step (a lock-step run goes faster than real time, the wire would not).
        span = (ticks - ticks_prev) / 1000 if self.sim_time else dt
        load = 100.0 * (bits - bits_prev) / span / self.bitrate if span > 0 else 0.0
        p = self.plant
        faults = p.e2e_errors + p.lost_frames + p.driver_off_ticks
        text = (
            f"t {now - self._t0:6.1f} s | sim {ticks / 1000:6.2f} s | {rate:7.0f} ticks/s | "
            f"bus {load:5.1f} % | faults {faults}"
        )
        return text, (now, ticks, bits)

    def _run(self) -> None:
        last = (time.perf_counter(), 0, 0)
        period = UPDATE_S if self.tty else 1.0
        while not self._stop.wait(period):
            text, last = self._line(last)
            if self.tty:
                sys.stderr.write("\r" + text)
            else:
                sys.stderr.write(text + "\n")
            sys.stderr.flush()
