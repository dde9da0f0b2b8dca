"""The lock-step protocol between a plant and a firmware elsewhere (docs/wire.md, "The lock-step
protocol"): START answered by one FwStatus, an end-of-tick marker after each tick's sensor
frames, one firmware tick per new marker, faults kept off the rig's own frames.

The two nodes run in two threads over python-can's in-process virtual bus, as they would in
two processes (tests/rig/hil/test_cross_process.py does that over udp_multicast): the plant
through `lockstep_plant` and a `FaultyBus` with a receive lane, the firmware through
`lockstep_firmware` on a clean bus. Each run must give the trace of the same faults with
both nodes driven in turn by `lockstep_both`, and no tick may wait out the answer timeout.
"""

import itertools
import threading

import can
import pytest

from firmware_model import codec
from firmware_model.fw_node import FirmwareNode
from firmware_model.params import PAPER_PARAMS
from firmware_model.smc_q15 import smc_init_q15
from firmware_model.supervisor import FW_INIT
from rig.hil.buses import FaultyBus
from rig.hil.clocks import TickClock
from rig.hil.fault_spec import FaultSpec, parse_fault_spec
from rig.hil.lockstep_protocol import is_rig_protocol, marker_frame
from rig.hil.loops import lockstep_firmware, lockstep_plant, start_handshake
from rig.hil.plant_node import PlantNode
from rig.hil.port import Port
from rig.hil.recorder import Recorder
from rig.hil.roles import FIRMWARE_IDS
from rig.plant.simulator import PlantSim
from tests.rig.hil.one_process import faulty_lockstep

_channels = itertools.count()
N_TICKS = 400
ANSWER_TIMEOUT_S = 5.0  # generous: a tick that waits it out is a failure below anyway


def _one_process(spec: FaultSpec) -> Recorder:
    return faulty_lockstep(spec, N_TICKS, f"test-protocol-{next(_channels)}")[2]


def _firmware(fw: FirmwareNode, port: Port, stop: threading.Event, ended: list[str]) -> None:
    """The firmware's thread: a failure in it stops the plant at once, not after a timeout
    per tick."""
    try:
        ended.append(lockstep_firmware(fw, port, stop, 30))
    except BaseException as e:
        ended.append(f"raised {e!r}")
        stop.set()
        raise


def _against_a_thread(
    plant: PlantNode, pbus: can.BusABC, fbus: can.BusABC, fw_port: type[Port], stop_at_end: bool
) -> tuple[Recorder, int, list[str]]:
    """The plant on ``pbus``, N_TICKS ticks, against a lock-step firmware in a thread on
    ``fw_port(fbus)``; ``stop_at_end``: then a STOP, which ends the firmware. Both buses
    are shut down on return. The recorder, the ticks without an answer, how the firmware
    ended."""
    fw = FirmwareNode(smc_init_q15(PAPER_PARAMS))
    ended: list[str] = []
    stop = threading.Event()
    t = threading.Thread(target=_firmware, args=(fw, fw_port(fbus), stop, ended))
    t.start()
    port = Port(pbus)
    rec = Recorder()
    try:
        assert start_handshake(plant, port, rec, stop, 30, lockstep=True)
        _, missing = lockstep_plant(plant, port, N_TICKS, stop, rec, ANSWER_TIMEOUT_S)
        if stop_at_end:
            port.send(codec.CONTROL_ID, codec.encode_control(codec.RigCommand.STOP, 1, 0))
            t.join(30)
    finally:
        stop.set()
        t.join(30)
        pbus.shutdown()
        fbus.shutdown()
    return rec, missing, ended


def _two_nodes(spec: FaultSpec) -> tuple[Recorder, int, str, FaultyBus]:
    """The plant here, the firmware in a thread on a clean bus: as against another process."""
    plant = PlantNode(PlantSim())
    channel = f"test-protocol-{next(_channels)}"
    pbus = FaultyBus(
        can.Bus(interface="virtual", channel=channel), spec, TickClock(plant).now, 0,
        rx_stream=1, rx_ids=FIRMWARE_IDS, simulated=True, exempt=is_rig_protocol,
    )  # fmt: skip
    fbus = can.Bus(interface="virtual", channel=channel)
    rec, missing, ended = _against_a_thread(plant, pbus, fbus, Port, stop_at_end=True)
    return rec, missing, ended[0], pbus


SPECS = [
    "",
    "drop=0.2,seed=3",
    "drop=1.0",  # every sensor and torque frame lost: the firmware still ticks every tick
    "corrupt=0.05,seed=4",
    "delay=2ms,jitter=1ms,seed=5",
    "dup=0.05,reorder=0.05,seed=6",
    "outage=0.1s+0.03s",
    "drop=0.05,corrupt=0.02,delay=2ms,outage=0.2s+0.05s,seed=7",
]


@pytest.mark.parametrize("text", SPECS)
def test_a_firmware_elsewhere_gives_the_one_process_trace(text: str) -> None:
    spec = parse_fault_spec(text) if text else FaultSpec()
    ref = _one_process(spec)
    rec, missing, ended, _bus = _two_nodes(spec)
    assert ended == "stop"
    # Before the marker, a dropped sensor frame left the firmware silent and the plant
    # waited out its answer timeout: the tick went unanswered.
    assert missing == 0
    assert rec.x == ref.x and rec.raw == ref.raw


def test_the_rig_protocol_is_never_damaged() -> None:
    rec, missing, ended, bus = _two_nodes(parse_fault_spec("drop=1.0"))
    assert ended == "stop" and missing == 0
    # Every sensor frame and every torque was dropped, none of START, its answer, a marker.
    assert bus.injected["drop"] == 2 * N_TICKS + bus.raw_rx_ids[codec.TORQUE_ID] + (
        bus.raw_rx_ids[codec.STATUS_ID] - 1  # FwStatus every 100 ticks; the START answer passes
    )
    assert bus.raw_rx_ids[codec.TORQUE_ID] == N_TICKS  # one answer per marker
    assert all(u == (0, 0) for u in (r[6:] for r in rec.raw))  # never a torque applied


def _recv_all(bus: can.BusABC, timeout: float = 0.5) -> list[can.Message]:
    out = []
    while (msg := bus.recv(timeout)) is not None:
        out.append(msg)
        timeout = 0.2
    return out


def test_the_firmware_answers_start_and_ticks_once_per_new_marker() -> None:
    channel = f"test-protocol-{next(_channels)}"
    plant_bus = can.Bus(interface="virtual", channel=channel)
    fw_bus = can.Bus(interface="virtual", channel=channel)
    fw = FirmwareNode(smc_init_q15(PAPER_PARAMS))
    stop = threading.Event()
    ended: list[str] = []
    t = threading.Thread(target=_firmware, args=(fw, Port(fw_bus), stop, ended))
    t.start()
    plant = PlantNode(PlantSim())

    def send(can_id: int, data: bytes) -> None:
        plant_bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

    try:
        send(codec.CONTROL_ID, codec.encode_control(codec.RigCommand.START, 1, 0))
        (answer,) = _recv_all(plant_bus)
        assert answer.arbitration_id == codec.STATUS_ID
        state, _f, _ok, _rej, ticks, _sat = codec.decode_status(bytes(answer.data))
        assert (state, ticks) == (FW_INIT, 0)
        for can_id, data in plant.sensor_frames():
            send(can_id, data)
        assert _recv_all(plant_bus) == []  # sensor frames alone never tick it
        send(codec.CONTROL_ID, marker_frame(0))
        send(codec.CONTROL_ID, marker_frame(0))  # a repeat: no second tick
        send(codec.CONTROL_ID, marker_frame(1))  # no new sensors: it ticks anyway
        torques = _recv_all(plant_bus)
        assert [m.arbitration_id for m in torques] == [codec.TORQUE_ID] * 2
        assert fw.fw.ticks == 2
        assert fw.fw.rx_ok == 2  # the markers are its clock, not input to fw_rx
        send(codec.CONTROL_ID, codec.encode_control(codec.RigCommand.STOP, 1, 0))
        t.join(30)
        assert ended == ["stop"]
    finally:
        stop.set()
        t.join(30)
        plant_bus.shutdown()
        fw_bus.shutdown()


def test_other_traffic_on_the_torque_id_is_not_an_answer() -> None:
    """Frames on 0x100 that fail the E2E check (a flood, a babbler) or carry another tick's
    counter arrive before each real answer: the plant keeps waiting for the real one."""
    plant = PlantNode(PlantSim())
    channel = f"test-protocol-{next(_channels)}"
    pbus = can.Bus(interface="virtual", channel=channel)
    fbus = can.Bus(interface="virtual", channel=channel)

    class Flooding(Port):
        def send(self, can_id: int, data: bytes) -> None:
            if can_id == codec.TORQUE_ID:  # junk first: a bad CRC, then another tick's
                super().send(codec.TORQUE_ID, bytes([data[0] ^ 0xFF, *data[1:]]))
                tick = codec.decode_torque(data)[6]
                stale = codec.encode_torque(
                    (data[1] + 5) & 0x0F, 0, 0, False, False, False, (tick + 1000) & 0xFFFF
                )
                super().send(codec.TORQUE_ID, stale)
            super().send(can_id, data)

    rec, missing, ended = _against_a_thread(plant, pbus, fbus, Flooding, stop_at_end=False)
    assert ended == ["interrupted"], ended  # the firmware ran until the plant stopped it
    assert missing == 0
    ref = _one_process(FaultSpec())
    # Before, any frame on 0x100 counted as the answer: the plant stepped on the junk.
    assert rec.x == ref.x
