"""The lock-step rig of the fault and protocol tests: both nodes in this process, each
on its own `FaultyBus` over one virtual channel, driven by `lockstep_both`, without the
role runners around them."""

import threading

import can

from firmware_model.fw_node import FirmwareNode
from firmware_model.params import PAPER_PARAMS
from firmware_model.smc_q15 import smc_init_q15
from rig.hil.buses import FaultyBus
from rig.hil.clocks import TickClock
from rig.hil.fault_spec import FaultSpec
from rig.hil.loops import BothNodes, lockstep_both
from rig.hil.plant_node import PlantNode
from rig.hil.port import Port
from rig.hil.recorder import Recorder
from rig.plant.simulator import PlantSim


def faulty_lockstep(
    spec: FaultSpec, n_ticks: int, channel: str
) -> tuple[PlantNode, FirmwareNode, Recorder, list[FaultyBus]]:
    """``n_ticks`` of the paper's run with ``spec``'s faults on both nodes' buses (fault
    streams 0 and 1, on tick time); the buses are shut down on return."""
    plant = PlantNode(PlantSim())
    fw = FirmwareNode(smc_init_q15(PAPER_PARAMS))
    clock = TickClock(plant).now
    pbus = FaultyBus(can.Bus(interface="virtual", channel=channel), spec, clock, 0)
    fbus = FaultyBus(can.Bus(interface="virtual", channel=channel), spec, clock, 1)
    rec = Recorder()
    try:
        lockstep_both(BothNodes(plant, fw, Port(pbus), Port(fbus), rec), n_ticks, threading.Event())
    finally:
        pbus.shutdown()
        fbus.shutdown()
    return plant, fw, rec, [pbus, fbus]
