"""The loops that run the nodes: lock-step and real time, in one process or against a peer.

Every loop here composes the same steps: receive -> decode/check (the node)
-> step (the node) -> encode (the node) -> send. Nodes never see a bus or a
clock; this module never computes physics or control.

Lock-step (deterministic): the plant publishes tick n, the firmware answers
it, the plant integrates with that answer. In one process `lockstep_both` drives
both nodes in turn. Across processes `start_handshake`, `lockstep_plant` and
`lockstep_firmware` speak the lock-step protocol (`rig.hil.lockstep_protocol`): the
firmware ticks once per new end-of-tick marker whatever arrived (as in one process:
a lost sensor frame is a stale link, not a missing tick), and the plant waits until
the firmware's TorqueCmd for that marker (valid CRC, alive counter n mod 16) has come
off the wire. Faults never touch the protocol's own frames, so fault injection
against a firmware in another process or on a board gives the trace of the same
faults in one process.

Real-time: each node runs its own 1 kHz `rig.hil.clocks.Schedule` and never
stretches dt: a late tick still integrates exactly 1 ms and the schedule catches up.
The firmware runs half a period after the plant, so with no misses every torque
answers the sensor frames of the same tick. The loops read ``time.monotonic`` only
for their answer and idle timeouts, and ``thread_time_ns`` for the CPU a tick took.
"""

__all__ = [
    "BothNodes",
    "lockstep_both",
    "lockstep_firmware",
    "lockstep_plant",
    "realtime_both",
    "realtime_firmware",
    "realtime_plant",
    "start_handshake",
    "xcp_connect",
]

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import can

from firmware_model import codec
from firmware_model.fw_node import FirmwareNode
from rig.hil.clocks import Schedule
from rig.hil.histogram import Tally
from rig.hil.lockstep_protocol import (
    HANDSHAKE_RESEND_S,
    command_frame,
    is_start,
    is_start_answer,
    is_stop,
    is_xcp,
    marker_frame,
    marker_seq,
)
from rig.hil.plant_node import PlantNode
from rig.hil.port import Port
from rig.hil.recorder import Recorder
from rig.hil.xcp_master import PlantXcp, Transport
from rig.plant.physics import DT


def _feed_plant(
    plant: PlantNode, msg: can.Message, rec: Recorder, xcp: PlantXcp | None = None
) -> int:
    if xcp is not None and is_xcp(msg):  # the master's: never the plant's input
        xcp.take(msg)
        return -1
    r = plant.on_frame(
        msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.data, msg.is_error_frame
    )
    if r == 0:
        sent = rec.sent_s.pop(plant.cmd.tick, None)
        if sent is not None:
            # The bus's receive timestamp (the kernel's, on SocketCAN): when the answer
            # arrived, not when the plant's next deadline got round to reading it.
            rec.latency.add_ns(round((msg.timestamp - sent) * 1e9))  # add_s, one call fewer
    return r


def _feed_fw(fw: FirmwareNode, msg: can.Message, port: Port) -> int:
    """A frame to the firmware; an XCP command's response goes out at once (in any state)."""
    r = fw.on_frame(
        msg.arbitration_id,
        msg.is_extended_id,
        msg.is_remote_frame,
        msg.is_error_frame,
        bytes(msg.data),
    )
    for can_id, data in fw.reply():
        port.send(can_id, data)
    return r


def _publish(plant: PlantNode, port: Port, rec: Recorder) -> tuple[int, ...]:
    frames = plant.sensor_frames()
    rec.sent_s[plant.tick & 0xFFFF] = port.now()
    for can_id, data in frames:
        port.send(can_id, data)
    return plant.sensed


@dataclass(frozen=True)
class BothNodes:
    """Both nodes in this process, each on its own port, and the recorder of the
    plant's rows: what `lockstep_both` and `realtime_both` drive."""

    plant: PlantNode
    fw: FirmwareNode
    pport: Port
    fport: Port
    rec: Recorder


def lockstep_both(
    nodes: BothNodes,
    n_ticks: int,
    stop: threading.Event,
    progress: Callable[[int], None] | None = None,
    xcp: PlantXcp | None = None,
) -> int:
    """Both nodes in this process, driven in turn: bit-identical to rig.simulate.

    ``xcp``: the plant's XCP master, whose CTOs of tick n the firmware answers before
    it ticks (each request lets it take its frames: ``pump``).
    Returns the number of ticks run (fewer than n_ticks if stopped).
    """
    plant, fw, pport, fport, rec = nodes.plant, nodes.fw, nodes.pport, nodes.fport, nodes.rec
    if xcp is not None:
        xcp.open(_xcp_transport(plant, pport, rec, xcp, lambda: _serve_fw(fw, fport)))
    for n in range(n_ticks):
        if stop.is_set():
            _close_xcp(xcp)
            return n
        sensed = _publish(plant, pport, rec)
        if xcp is not None:
            xcp.before_marker(n)
        _serve_fw(fw, fport)
        for can_id, data in fw.tick():
            fport.send(can_id, data)
        plant.expect_tick = n & 0xFFFF
        while (msg := pport.recv(0)) is not None:
            _feed_plant(plant, msg, rec, xcp)
        rec.row(plant, plant.step(), sensed)
        if progress is not None and n % 100 == 0:
            progress(n)
    _close_xcp(xcp)
    return n_ticks


XCP_CLOSE_WAIT_S = 1.0  # at the end: how long the last tick's DTOs may take to arrive


def _close_xcp(xcp: PlantXcp | None, ticks: int | None = None) -> None:
    """The master's session closed after the run; ``ticks``: the real-time ticks run
    (lock-step counts its ticks itself)."""
    if xcp is not None:
        if ticks is not None:
            xcp.ticks = ticks
        lockstep = ticks is None
        xcp.close(XCP_CLOSE_WAIT_S if lockstep else 0.0, strict=lockstep)


def _serve_fw(fw: FirmwareNode, fport: Port) -> None:
    """The in-process firmware takes what reached it (its XCP slave answers at once)."""
    while (msg := fport.recv(0)) is not None:
        _feed_fw(fw, msg, fport)


def _xcp_transport(
    plant: PlantNode,
    port: Port,
    rec: Recorder,
    xcp: PlantXcp,
    pump: Callable[[], None],
    answers: "_Answers | None" = None,
) -> Transport:
    """The master's way to the slave over the plant's port: what is not its answer goes
    where the loop would have sent it (the plant, the DTO recorder)."""

    def other(msg: can.Message) -> None:
        if answers is not None:
            answers.delivered(msg)
        _feed_plant(plant, msg, rec, xcp)

    return Transport(port.send, port.recv, other, pump)


def start_handshake(
    plant: PlantNode,
    port: Port,
    rec: Recorder,
    stop: threading.Event,
    timeout: float,
    lockstep: bool,
    resend: float = HANDSHAKE_RESEND_S,
) -> bool:
    """Repeat RigControl START until a firmware answers: with a FwStatus in lock-step
    (the run then begins at tick 0), with a valid torque frame in real time (a
    real-time firmware ticks on its own timer once started; the plant's first
    deadline follows at once, so the firmware sees no gap in its samples).

    Whichever side starts first, and however late the other joins within
    ``timeout`` s, the lock-step trace is the same. Faults on the plant's bus are
    paused meanwhile: they begin with the run. Returns False if no firmware
    answered (or ``stop`` was set).
    """
    start = command_frame(codec.RigCommand.START, lockstep)
    end = time.monotonic() + timeout
    due = 0.0
    with port.faults.paused():
        while not stop.is_set():
            now = time.monotonic()
            if now >= end:
                return False
            if now >= due:
                port.send(codec.CONTROL_ID, start)
                if not lockstep:
                    rec.sent_s[0] = port.now()
                due = now + resend
            msg = port.recv(min(due, end) - now)
            if msg is None:
                continue
            if lockstep and is_start_answer(msg):
                return True
            if not lockstep and _feed_plant(plant, msg, rec) == 0:
                return True
    return False


class _Answers:
    """The firmware's answers to the end-of-tick markers, seen as they come off the wire.

    The firmware's alive counter steps once per tick, so the answer to tick n is the
    TorqueCmd with a valid CRC and counter n mod 16. It is seen before any fault touches
    it (``Port.faults.tap_rx`` on a FaultyBus), so the plant stops waiting when the answer came,
    whether the faults then delivered, dropped or held it; on a bus without faults, as
    the frames arrive. Other traffic on the torque's ID (a flood, a babbler, a late
    answer) does not count, however much of it there is.
    """

    def __init__(self, port: Port) -> None:
        self.want = 0  # the tick whose answer the plant waits for
        self.tick = -1  # the latest tick answered
        # A received frame counts as sent at the tick its firmware answered, however
        # late the link delivers it: in one process a tick's frames leave at that tick.
        self.tapped = port.faults.tap_rx(self.see, lambda: max(self.tick, 0) * DT)

    def see(self, msg: can.Message) -> None:
        if msg.arbitration_id != codec.TORQUE_ID or msg.is_extended_id:
            return
        data = bytes(msg.data)
        if (
            len(data) == codec.DLC
            and data[1] & 0x0F == self.want & 0x0F
            and codec.check_e2e(codec.TORQUE_ID, data)
        ):
            self.tick = self.want

    def delivered(self, msg: can.Message) -> None:
        if not self.tapped:
            self.see(msg)

    @property
    def answered(self) -> bool:
        return self.tick == self.want


def _await_answer(
    plant: PlantNode,
    port: Port,
    rec: Recorder,
    stop: threading.Event,
    timeout: float,
    answers: _Answers,
    xcp: PlantXcp | None = None,
) -> bool:
    """Feed the plant until the current tick is answered (True), then every frame the bus
    already holds; False after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not answers.answered and not stop.is_set():
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        msg = port.recv(min(left, 0.05))
        if msg is not None:
            answers.delivered(msg)
            _feed_plant(plant, msg, rec, xcp)
    while (msg := port.recv(0)) is not None:
        answers.delivered(msg)
        _feed_plant(plant, msg, rec, xcp)
    return True


def lockstep_plant(
    plant: PlantNode,
    port: Port,
    n_ticks: int,
    stop: threading.Event,
    rec: Recorder,
    answer_timeout: float,
    progress: Callable[[int], None] | None = None,
    xcp: PlantXcp | None = None,
) -> tuple[int, int]:
    """The plant alone, against a firmware elsewhere: publish, mark, wait for the answer,
    step (`rig.hil.lockstep_protocol`). ``xcp``: the plant's XCP master, connected
    before tick 0, its CTOs of tick n answered before tick n's marker.

    Returns (ticks run, ticks whose answer did not come within answer_timeout s).
    """
    missing = 0
    answers = _Answers(port)
    if xcp is not None:
        xcp.open(_xcp_transport(plant, port, rec, xcp, lambda: None, answers))
    for n in range(n_ticks):
        if stop.is_set():
            _close_xcp(xcp)
            return n, missing
        sensed = _publish(plant, port, rec)
        plant.expect_tick = n & 0xFFFF
        answers.want = n
        if xcp is not None:
            xcp.before_marker(n)  # every CTO of tick n answered before its marker
        port.send(codec.CONTROL_ID, marker_frame(n))
        if not _await_answer(plant, port, rec, stop, answer_timeout, answers, xcp):
            missing += 1
        rec.row(plant, plant.step(), sensed)
        if progress is not None and n % 100 == 0:
            progress(n)
    _close_xcp(xcp)
    return n_ticks, missing


def lockstep_firmware(
    fw: FirmwareNode, port: Port, stop: threading.Event, idle_timeout: float
) -> str:
    """The firmware alone, event-driven, by the lock-step protocol: every frame but the
    markers to the firmware (XCP frames to its XCP slave, whose responses go out at once,
    the others to its checks); a START answered with one FwStatus; one tick per new
    end-of-tick marker, whatever arrived before it.

    Runs until a RigControl STOP, ``stop``, or ``idle_timeout`` s without a frame.
    Returns why it ended: "stop", "interrupted" or "idle".
    """
    last = time.monotonic()
    ticked: int | None = None  # Seq of the marker of the latest tick
    while not stop.is_set():
        msg = port.recv(0.05)
        if msg is None:
            if time.monotonic() - last > idle_timeout:
                return "idle"
            continue
        if _from_plant(msg):
            last = time.monotonic()  # the firmware's own echoes and other traffic do not count
        if is_stop(msg):
            return "stop"
        seq = marker_seq(msg)
        if seq is not None:  # the clock, not input for the firmware's checks
            if seq != ticked:
                for can_id, data in fw.tick():
                    port.send(can_id, data)
            ticked = seq
            continue
        _feed_fw(fw, msg, port)
        if is_start(msg):
            port.send(*fw.status_frame())
    return "interrupted"


def _from_plant(msg: can.Message) -> bool:
    """A frame a plant sends (sensors, RigControl): what keeps an idle firmware alive."""
    i = msg.arbitration_id
    return not msg.is_extended_id and (
        i == codec.SENSOR1_ID or i == codec.SENSOR2_ID or i == codec.CONTROL_ID
    )


def _plant_deadline(
    plant: PlantNode,
    port: Port,
    rec: Recorder,
    sensed: tuple[int, ...],
    publish: bool,
    cpu_ns: Tally,
    xcp: PlantXcp | None = None,
) -> tuple[int, ...]:
    """One plant deadline: drain the bus, integrate one tick, publish the new sensors;
    the thread's CPU time it took goes to ``cpu_ns``."""
    c0 = time.thread_time_ns()
    while (msg := port.recv(0)) is not None:
        _feed_plant(plant, msg, rec, xcp)
    rec.row(plant, plant.step(), sensed)
    if publish:
        sensed = _publish(plant, port, rec)
    cpu_ns.append(time.thread_time_ns() - c0)
    return sensed


def _firmware_deadline(fw: FirmwareNode, port: Port) -> int:
    """One firmware deadline: drain the bus, tick, send.

    Returns the number of plant frames received, or -1 on a RigControl STOP.
    """
    n = 0
    while (msg := port.recv(0)) is not None:
        if is_stop(msg):
            return -1
        _feed_fw(fw, msg, port)
        n += _from_plant(msg)
    for can_id, data in fw.tick():
        port.send(can_id, data)
    return n


def realtime_plant(
    plant: PlantNode,
    port: Port,
    n_ticks: int,
    stop: threading.Event,
    rec: Recorder,
    sched: Schedule,
    cpu_ns: Tally,
    xcp: PlantXcp | None = None,
) -> int:
    """The plant on its own 1 kHz schedule: each deadline drains the bus, integrates one
    tick with the latest valid torque and publishes the new state's sensors. ``xcp``:
    the DAQ list's DTOs go to it (connected before the run, `xcp_connect`)."""
    sensed = _publish(plant, port, rec)
    for n in range(n_ticks):
        sched.wait(stop)
        if stop.is_set():
            _close_xcp(xcp, n)
            return n
        sensed = _plant_deadline(plant, port, rec, sensed, n + 1 < n_ticks, cpu_ns, xcp)
        rec.slack()  # the outputs, once the sensors are out
    _close_xcp(xcp, n_ticks)
    return n_ticks


def xcp_connect(
    xcp: PlantXcp,
    plant: PlantNode,
    port: Port,
    rec: Recorder,
    fw: FirmwareNode | None = None,
    fport: Port | None = None,
) -> None:
    """Real time: the plant's XCP session, opened before the START handshake (the slave
    answers in any state; after it the firmware ticks and wants its samples at once).
    ``fw``, ``fport``: a firmware in this process, which answers as each command goes."""
    pump = (lambda: _serve_fw(fw, fport)) if fw is not None and fport is not None else None
    xcp.open(_xcp_transport(plant, port, rec, xcp, pump or (lambda: None)))


def realtime_firmware(
    fw: FirmwareNode,
    port: Port,
    n_ticks: int | None,
    stop: threading.Event,
    sched: Schedule,
    cpu_ns: Tally,
    idle_ticks: int | None = None,
) -> str:
    """The firmware on its own 1 kHz schedule: drain the bus, tick, send the torque.

    Runs n_ticks ticks (None: until a RigControl STOP or ``stop``), or until
    ``idle_ticks`` deadlines in a row received nothing: a plant that died
    without its STOP must not leave a polling firmware holding a core.
    Returns why it ended: "done", "stop", "interrupted" or "idle".
    """
    n = 0
    quiet = 0
    while n_ticks is None or n < n_ticks:
        sched.wait(stop)
        if stop.is_set():
            return "interrupted"
        c0 = time.thread_time_ns()
        got = _firmware_deadline(fw, port)
        if got < 0:
            return "stop"
        cpu_ns.append(time.thread_time_ns() - c0)
        quiet = 0 if got else quiet + 1
        if idle_ticks is not None and quiet >= idle_ticks:
            return "idle"
        n += 1
    return "done"


def realtime_both(
    nodes: BothNodes,
    n_ticks: int,
    stop: threading.Event,
    psched: Schedule,
    fsched: Schedule,
    cpu_plant: Tally,
    cpu_fw: Tally,
    xcp: PlantXcp | None = None,
) -> int:
    """Both nodes in this process, each on its own schedule, served by one thread.

    The thread sleeps until the earlier of the two next deadlines and runs that
    node's tick: two threads would add GIL hand-overs and cold caches to every
    tick for nothing, since the in-process bus delivers synchronously anyway.
    """
    plant, fw, pport, fport, rec = nodes.plant, nodes.fw, nodes.pport, nodes.fport, nodes.rec
    sensed = _publish(plant, pport, rec)
    n_p = n_f = 0
    while n_p < n_ticks:
        if n_f < n_ticks and fsched.due <= psched.due:
            fsched.wait(stop)
            if stop.is_set():
                _close_xcp(xcp, n_p)
                return n_p
            c0 = time.thread_time_ns()
            _firmware_deadline(fw, fport)
            cpu_fw.append(time.thread_time_ns() - c0)
            n_f += 1
        else:
            psched.wait(stop)
            if stop.is_set():
                _close_xcp(xcp, n_p)
                return n_p
            sensed = _plant_deadline(plant, pport, rec, sensed, n_p + 1 < n_ticks, cpu_plant, xcp)
            n_p += 1
            rec.slack()  # the outputs, in the half period before the firmware's tick
    _close_xcp(xcp, n_ticks)
    return n_ticks
