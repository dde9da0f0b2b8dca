"""The firmware behind a CAN interface: Python twin of ``c/fw_node.c``.

Bus-free and clock-free: frames in (``on_frame``, C ``fw_node_on_frame``),
frames out (``tick``, C ``fw_node_tick``). The torque and status frames are
packed by ``firmware_model.codec`` (C: the cantools-generated ``tlfm.c``) and
protected with the E2E profile 2 CRC of ``firmware_model.e2e_p2``. Whoever
owns the bus and the clock (``rig.hil.loops`` in the rig, ``sil_node.c`` on
Linux, the ISRs on a target) moves the frames.

Method ``X`` is C ``fw_node_X`` (the instance is the C's ``fw_t *fw``), in the
C's order. Python-side only: ``__init__`` (the C caller runs ``fw_init``),
``last`` and ``transitions`` (what the rig reports), ``rejects``
(diagnostics). The C's static ``encode_torque``/``encode_status`` are
``codec.encode_torque``/``codec.encode_status`` here.
"""

__all__ = ["STATUS_EVERY", "FirmwareNode"]

from firmware_model import codec
from firmware_model.smc_q15 import SmcQ15
from firmware_model.supervisor import (
    N_REASONS,
    REASON_NAMES,
    RX_OK,
    FwConfig,
    FwOut,
    fw_init,
    fw_rx,
    fw_status,
    fw_tick,
)

STATUS_EVERY = 100  # ticks: FwStatus goes out at 10 Hz (its GenMsgCycleTime)


class FirmwareNode:
    """The firmware model behind a CAN interface.

    Parameters
    ----------
    smc : SmcQ15
        Controller instance (from ``smc_init_q15``).
    cfg : FwConfig
        Supervisor parameters.
    """

    def __init__(self, smc: SmcQ15, cfg: FwConfig | None = None) -> None:
        self.fw = fw_init(cfg or FwConfig(), smc)
        self.last = FwOut()  # fw_tick's last output: all zero before the first tick
        self.last.u1 = 0
        self.last.u2 = 0
        self.last.sat1 = 0
        self.last.sat2 = 0
        self.last.fault = 0
        self.transitions: list[tuple[int, int]] = []  # (fw tick, new state), for reports

    def on_frame(
        self, can_id: int, is_extended: bool, is_remote: bool, is_error: bool, data: bytes
    ) -> int:
        """Pass a received frame to the firmware's checks (``fw_rx``)."""
        if can_id == codec.TORQUE_ID or can_id == codec.STATUS_ID:
            return RX_OK  # our own transmissions echoed by the bus: not input
        return fw_rx(self.fw, can_id, is_extended, is_remote, is_error, data)

    def both_fresh(self) -> bool:
        """Both links delivered a good sample since the last tick (lock-step trigger)."""
        return bool(self.fw.link1.fresh and self.fw.link2.fresh)

    def tick(self) -> list[tuple[int, bytes]]:
        """Run ``fw_tick`` and return the frames to send: torque, and status every 100 ticks."""
        fw = self.fw
        before = fw.state
        out = fw_tick(fw)
        self.last = out
        if fw.state != before:
            self.transitions.append((fw.ticks, fw.state))
        frames = [
            (
                codec.TORQUE_ID,
                codec.encode_torque(
                    fw.tx_counter,
                    out.u1,
                    out.u2,
                    bool(out.sat1),
                    bool(out.sat2),
                    bool(out.fault),
                    fw.seq,
                ),
            )
        ]
        fw.tx_counter = (fw.tx_counter + 1) & 0x0F
        if fw.ticks % STATUS_EVERY == 0:
            st = fw_status(fw)
            frames.append(
                (
                    codec.STATUS_ID,
                    codec.encode_status(
                        st.state, st.fault_code, st.rx_ok, st.rx_rejected, st.ticks, st.sat_count
                    ),
                )
            )
        return frames

    def status_frame(self) -> tuple[int, bytes]:
        """The FwStatus frame of now (lock-step: the answer to a RigControl START)."""
        st = fw_status(self.fw)
        return (
            codec.STATUS_ID,
            codec.encode_status(
                st.state, st.fault_code, st.rx_ok, st.rx_rejected, st.ticks, st.sat_count
            ),
        )

    def rejects(self) -> dict[str, int]:
        """Rejected frames by reason."""
        return {REASON_NAMES[i]: self.fw.rejects[i] for i in range(1, N_REASONS)}
