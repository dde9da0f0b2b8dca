"""The plant's ECU of the rig as a bus-free, clock-free object.

``PlantNode`` is the HIL simulator: it publishes quantised sensor frames,
checks the torque frames it receives, and integrates the plant with the
latest valid torque (zero after ``watchdog_ticks`` ticks without one: the
driver disables itself).

It defends itself as a motor driver does, whatever the firmware under test
sends: the applied torque is clamped to the actuator limit (counted), a torque
frame with the fault flag set drives zero torque, error and remote frames are
counted and ignored, CRC and alive counter are checked as strictly as the
firmware checks the sensor frames, and in lock-step a torque frame must answer
the current tick (``expect_tick``). Its peer, ``firmware_model.fw_node.FirmwareNode``,
is the firmware's side.

It touches no bus and no clock: the loops of ``rig.hil.loops`` move frames
(``(can_id, data)`` pairs) between nodes and the bus, on ``rig.hil.clocks``'s time.
"""

__all__ = ["ACTUATOR_LIMIT_NM", "PlantNode", "PlantRxReason", "TorqueCmd"]

from enum import IntEnum
from typing import NamedTuple

from firmware_model import codec
from firmware_model.formats import U_LSB_NM
from firmware_model.supervisor import MAX_DELTA_COUNTER
from rig.plant.simulator import PlantSim

ACTUATOR_LIMIT_NM = 0.5  # the motor driver's torque limit, N m (the paper's actuators)
_FW_STATES = frozenset(codec.FwState)


class PlantRxReason(IntEnum):
    """Why the plant ignored or rejected a received frame."""

    OK = 0
    NOT_FOR_PLANT = 1  # not a torque frame (sensors, status, other traffic): ignored
    WRONG_LENGTH = 2
    BAD_CRC = 3
    STALE = 4
    ERROR_FRAME = 5  # a bus error frame: never data
    REMOTE_FRAME = 6
    WRONG_TICK = 7  # lock-step: a valid torque frame that does not answer the current tick


class TorqueCmd(NamedTuple):
    """The torque command the plant latches from a valid torque frame (the frame's counter
    is the sequence window, ``PlantNode.cmd_counter``, which refused frames move too)."""

    u1: int  # raw torque, link 1
    u2: int  # raw torque, link 2
    fault: int  # the frame's fault flag: drive zero torque
    tick: int  # the frame's Tick field; -1: no torque frame yet


class PlantNode:
    """HIL plant: sensor publisher, torque receiver, integrator.

    Parameters
    ----------
    sim : PlantSim
        The plant and its quantiser.
    watchdog_ticks : int
        Ticks without a valid torque frame after which the torque is zero.
    limit_nm : float
        Actuator limit, N m: the applied torque is clamped to +-limit_nm.
    """

    def __init__(
        self, sim: PlantSim, watchdog_ticks: int = 3, limit_nm: float = ACTUATOR_LIMIT_NM
    ) -> None:
        self.sim = sim
        self.watchdog_ticks = watchdog_ticks
        self.limit = int(limit_nm / U_LSB_NM)  # raw torque LSB
        self.expect_tick: int | None = None  # lock-step: the Tick a torque frame must carry
        self.clamped_ticks = 0  # ticks whose commanded torque exceeded the limit
        self.fault_flag_ticks = 0  # ticks driven at zero because the frame's fault flag was set
        self.late_ticks = 0  # ticks whose torque answered an older tick than the last one
        self.late_run = 0  # ... in a row, now
        self.late_run_max = 0  # the longest such run
        self.cmd = TorqueCmd(u1=0, u2=0, fault=0, tick=-1)  # the latest valid torque command
        self.cmd_counter = -1
        self.fresh = False
        self.age = 0  # ticks since the latest valid torque frame
        self.rx = [0] * len(PlantRxReason)
        self.lost_frames = 0
        self.driver_off_ticks = 0  # ticks integrated with zero torque by the watchdog
        self.sensor_sat_frames = 0
        self.sensed: tuple[int, ...] = (0,) * 6  # raw sensor values of the current tick
        # Ticks whose step held no fresh torque answering this tick (or, real time, the
        # one before): dropped, lost, late or never sent (a firmware that never ran).
        self.no_fresh_torque_ticks = 0
        # The firmware as its FwStatus frames report it (10 Hz): the latest state and
        # whether it was ever RUN, so the plant side knows it ran, wherever it runs.
        self.fw_state: int | None = None
        self.fw_reached_run = False
        # Reports of the firmware entering FAULT (a FAULT after any other state): the
        # plant's own count, for a firmware whose counters it cannot read.
        self.fw_fault_reports = 0
        self.applied = (0, 0)  # raw torque held over the latest step

    @property
    def tick(self) -> int:
        return self.sim.tick

    def sensor_frames(self) -> tuple[tuple[int, bytes], tuple[int, bytes]]:
        """The two sensor frames of the current tick (counter = tick mod 16)."""
        th1, thd1, ph1, th2, thd2, ph2, sat1, sat2 = self.sim.sense()
        self.sensed = (th1, thd1, ph1, th2, thd2, ph2)
        c = self.sim.tick & 0x0F
        self.sensor_sat_frames += sat1 + sat2
        return (
            (codec.SENSOR1_ID, codec.encode_sensor(1, c, th1, thd1, ph1, sat1)),
            (codec.SENSOR2_ID, codec.encode_sensor(2, c, th2, thd2, ph2, sat2)),
        )

    def on_frame(
        self,
        can_id: int,
        is_extended: bool,
        is_remote: bool,
        data: bytes | bytearray,
        is_error: bool = False,
    ) -> int:
        """Check a received frame; keep it if it is a valid torque command."""
        if is_error:
            return self._ignore(PlantRxReason.ERROR_FRAME)
        if is_remote:
            return self._ignore(PlantRxReason.REMOTE_FRAME)
        if can_id != codec.TORQUE_ID or is_extended:
            return self._not_torque(can_id, is_extended, data)
        if len(data) != codec.DLC:
            self.rx[PlantRxReason.WRONG_LENGTH] += 1
            return PlantRxReason.WRONG_LENGTH
        if not codec.check_e2e(codec.TORQUE_ID, data):
            self.rx[PlantRxReason.BAD_CRC] += 1
            return PlantRxReason.BAD_CRC
        counter, u1, u2, _s1, _s2, fault, tick = codec.decode_torque(data)
        delta = 1
        if self.cmd_counter >= 0:
            # The firmware's sequence window: a repeat, or an older (late, reordered) frame.
            delta = (counter - self.cmd_counter) & 0x0F
            late = delta > MAX_DELTA_COUNTER and self.age < self.watchdog_ticks
            if delta == 0 or late:
                self.rx[PlantRxReason.STALE] += 1
                return PlantRxReason.STALE
        if self.expect_tick is not None and tick != self.expect_tick:
            # Refused, and it moves the window only as the firmware's very next frame (a
            # late answer): an impostor through the 8-bit CRC with some other counter
            # would otherwise make the genuine frames after it stale.
            if self.cmd_counter >= 0 and delta == 1:
                self.cmd_counter = counter
            self.rx[PlantRxReason.WRONG_TICK] += 1
            return PlantRxReason.WRONG_TICK
        self.lost_frames += delta - 1
        self.cmd_counter = counter
        self.cmd = TorqueCmd(u1, u2, fault, tick)
        self.fresh = True
        self.rx[PlantRxReason.OK] += 1
        return PlantRxReason.OK

    def step(self) -> tuple[float, ...]:
        """Integrate one tick with the latest valid torque (or zero, by the watchdog)."""
        if self.fresh:
            # The torque integrated over tick n answers the sensors of tick n (in-process
            # and lock-step) or n - 1 (real time: it arrived after the sensors went out);
            # older is late.
            if (self.sim.tick - self.cmd.tick) & 0xFFFF > 1:
                self.no_fresh_torque_ticks += 1
                self.late_ticks += 1
                self.late_run += 1
                if self.late_run > self.late_run_max:
                    self.late_run_max = self.late_run
            else:
                self.late_run = 0
            self.age = 0
            self.fresh = False
        else:
            self.no_fresh_torque_ticks += 1
            self.age += 1
        if self.age >= self.watchdog_ticks:
            self.driver_off_ticks += 1
            self.applied = (0, 0)
        elif self.cmd.fault:
            self.fault_flag_ticks += 1
            self.applied = (0, 0)
        else:
            u1, u2, lim = self.cmd.u1, self.cmd.u2, self.limit
            if -lim <= u1 <= lim and -lim <= u2 <= lim:
                self.applied = (u1, u2)
            else:
                self.applied = (max(-lim, min(lim, u1)), max(-lim, min(lim, u2)))
                self.clamped_ticks += 1
        return self.sim.apply_raw(*self.applied)

    def _not_torque(self, can_id: int, is_extended: bool, data: bytes | bytearray) -> int:
        """Ignored, but a FwStatus tells the firmware's state (no E2E protection: a state
        outside the enum is not a report)."""
        if can_id == codec.STATUS_ID and not is_extended and len(data) == codec.DLC:
            state = codec.decode_status(data)[0]
            if state in _FW_STATES:
                if state == codec.FwState.FAULT and self.fw_state != codec.FwState.FAULT:
                    self.fw_fault_reports += 1
                self.fw_state = state
                self.fw_reached_run = self.fw_reached_run or state == codec.FwState.RUN
        return self._ignore(PlantRxReason.NOT_FOR_PLANT)

    def fresh_torque_share(self) -> float:
        """The share of the ticks stepped whose torque was fresh (0.0 before a step)."""
        n = self.sim.tick
        return (n - self.no_fresh_torque_ticks) / n if n > 0 else 0.0

    def _ignore(self, reason: PlantRxReason) -> int:
        self.rx[reason] += 1
        return reason

    @property
    def e2e_errors(self) -> int:
        return (
            self.rx[PlantRxReason.BAD_CRC]
            + self.rx[PlantRxReason.STALE]
            + self.rx[PlantRxReason.WRONG_TICK]
        )
