"""`rig.hil.port.Port`: the end-of-run drain."""

import can

from rig.hil.port import Port

FLOOD_CAP = 1_000_000  # frames: the fake flood stops here, so a drain that never ends fails


class FloodBus(can.BusABC):
    """A bus that always holds one more frame (a babbler, cangen): it never falls quiet."""

    def __init__(self) -> None:
        super().__init__(channel="flood")
        self.given = 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.given >= FLOOD_CAP:
            return None, False
        self.given += 1
        return can.Message(arbitration_id=0x123, data=b"\x00", is_extended_id=False), False


def test_a_drain_on_a_flooded_bus_ends_after_its_quiet_time() -> None:
    """The end of a run against a firmware elsewhere drains its last frames for
    DRAIN_QUIET_S; a flood under it (the SocketCAN suite's cangen) held the run forever
    when the drain waited for a quiet bus."""
    with FloodBus() as bus:
        n = Port(bus).drain(0.01)
    assert 0 < n == bus.given < FLOOD_CAP


def test_a_drain_without_a_quiet_time_takes_only_what_waits() -> None:
    with FloodBus() as bus:
        bus.given = FLOOD_CAP - 3
        assert Port(bus).drain() == 3
