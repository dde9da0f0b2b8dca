"""rig.hil.buses.NoEchoBus: a node does not hear its own frames on udp_multicast."""

import can

from rig.hil.buses import NoEchoBus


class _Loopback(can.BusABC):  # type: ignore[misc]
    """A bus that hands back what was sent, in order; a test removes echoes ("lost")."""

    def __init__(self) -> None:
        self.queue: list[can.Message] = []
        self.channel_info = "loopback"
        super().__init__(channel="loopback")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.queue.append(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self.queue.pop(0) if self.queue else None), False


def _frame(i: int) -> can.Message:
    return can.Message(arbitration_id=0x100 + i, data=[i], is_extended_id=False)


def test_echoes_are_dropped_and_a_peers_frame_is_not():
    inner = _Loopback()
    bus = NoEchoBus(inner)
    bus.send(_frame(0))
    bus.send(_frame(1))
    inner.queue.append(_frame(7))  # a peer's
    assert bus.recv(0) is None and bus.recv(0) is None
    got = bus.recv(0)
    assert got is not None and got.arbitration_id == 0x107
    assert bus.echoes == 2
    bus.shutdown()


def test_echoes_lost_before_one_that_came_back_are_forgotten():
    """A loaded node's full receive buffer loses some of its echoes: the frames they
    belonged to are forgotten once a later echo comes (echoes return in order), so no
    later echo searches past them and a peer's equal frame is heard."""
    inner = _Loopback()
    bus = NoEchoBus(inner)
    for i in range(3):
        bus.send(_frame(i))
    del inner.queue[:2]  # the first two echoes lost
    assert bus.recv(0) is None  # the third's echo
    assert len(bus._order) == 0 and not bus._pending
    inner.queue.append(_frame(0))  # a peer's frame equal to a lost echo
    got = bus.recv(0)
    assert got is not None and got.arbitration_id == 0x100
    bus.shutdown()
