"""The firmware behind a CAN interface: Python twin of ``c/fw_node.c``.

Bus-free and clock-free: frames in (``on_frame``, C ``fw_node_on_frame``),
frames out (``tick``, C ``fw_node_tick``). The torque and status frames are
packed by ``firmware_model.codec`` (C: the cantools-generated ``tlfm.c``) and
protected with the E2E profile 2 CRC of ``firmware_model.e2e_p2``. Whoever
owns the bus and the clock (``rig.hil.loops`` in the rig, ``sil_node.c`` on
Linux, the ISRs on a target) moves the frames.

The node carries the XCP slave (``fw.xcp``, `firmware_model.xcp`): a frame on an
XCP ID goes to it and never to ``fw_rx`` (not counted, not rejected), in any state;
its response waits in the slave until the caller takes it (``reply``, C
``fw_node_reply``), which the caller does after every ``on_frame``. ``tick`` takes a
committed calibration set before ``fw_tick`` (the tick boundary), and after the
tick's TorqueCmd (and FwStatus) appends the DTOs of the running DAQ lists, so the
control frames' latency does not change.

Method ``X`` is C ``fw_node_X`` (the instance is the C's ``fw_t *fw``), in the
C's order. Python-side only: ``__init__`` (the C caller runs ``fw_init``),
``last`` and ``transitions`` (what the rig reports), ``rejects``
(diagnostics). The C's static ``encode_torque``/``encode_status`` are
``codec.encode_torque``/``codec.encode_status`` here; its static ``meas_fill``
(generated from `firmware_model.xcp_map`'s table) is ``_meas_fill``, which walks it.
"""

__all__ = ["STATUS_EVERY", "FirmwareNode"]

from dataclasses import fields
from operator import attrgetter

from firmware_model import codec
from firmware_model.smc_q15 import SmcQ15
from firmware_model.supervisor import (
    N_REASONS,
    REASON_NAMES,
    RX_OK,
    Firmware,
    FwConfig,
    FwOut,
    fw_init,
    fw_rx,
    fw_status,
    fw_tick,
)
from firmware_model.xcp import xcp_event, xcp_meas_put, xcp_on_cto, xcp_owns, xcp_take
from firmware_model.xcp_map import CTYPES, MEASUREMENTS, XCP_CMD_ID, XCP_RES_ID, Measurement

STATUS_EVERY = 100  # ticks: FwStatus goes out at 10 Hz (its GenMsgCycleTime)


def _meas_put(m: Measurement) -> tuple[str, "attrgetter[int]", int, int]:
    """A measurement as `_meas_fill` writes it: its source's root ("fw", "out", "xcp"), a
    getter of the rest of the source, its address and size."""
    root, path = m.source.split(".", 1)
    return (root, attrgetter(path), m.address, CTYPES[m.ctype].size)


_MEAS_PUTS = tuple(_meas_put(m) for m in MEASUREMENTS)  # in page order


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
        for f in fields(FwOut):
            setattr(self.last, f.name, 0)
        self.transitions: list[tuple[int, int]] = []  # (fw tick, new state), for reports

    def on_frame(
        self, can_id: int, is_extended: bool, is_remote: bool, is_error: bool, data: bytes
    ) -> int:
        """Pass a received frame to the XCP slave (its IDs) or the firmware's checks (``fw_rx``)."""
        if can_id == codec.TORQUE_ID or can_id == codec.STATUS_ID:
            return RX_OK  # our own transmissions echoed by the bus: not input
        if xcp_owns(can_id, is_extended, is_remote, is_error):
            if can_id == XCP_CMD_ID:
                xcp_on_cto(self.fw.xcp, data)  # the response waits in fw.xcp.res
            return RX_OK  # XCP's, never fw_rx's
        return fw_rx(self.fw, can_id, is_extended, is_remote, is_error, data)

    def reply(self) -> list[tuple[int, bytes]]:
        """The XCP response to the last command, if it has one (taken: asked again, none)."""
        x = self.fw.xcp
        if x.res_len == 0:
            return []
        x.res_len = 0
        return [(XCP_RES_ID, bytes(x.res))]

    def both_fresh(self) -> bool:
        """Both links delivered a good sample since the last tick (lock-step trigger)."""
        return bool(self.fw.link1.fresh and self.fw.link2.fresh)

    def tick(self) -> list[tuple[int, bytes]]:
        """Run ``fw_tick`` and return the frames to send: torque, and status every 100 ticks."""
        fw = self.fw
        before = fw.state
        xcp_take(fw.xcp, fw.smc)  # the tick boundary: a committed gain set, whole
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
        if fw.xcp.connected:
            _meas_fill(fw, out)
        frames.extend(xcp_event(fw.xcp))  # the DTOs go out after the control frames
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


def _meas_fill(fw: Firmware, out: FwOut) -> None:
    """The tick's values onto the XCP measurement page: one ``xcp_meas_put`` a measurement
    of `firmware_model.xcp_map.MEASUREMENTS`, in page order (C: ``meas_fill``, this walk
    unrolled into ``c/generated/xcp_meas_fill.h`` by ``tools.export_xcp_map``)."""
    x = fw.xcp
    roots = {"fw": fw, "out": out, "xcp": x}
    for root, value_of, address, size in _MEAS_PUTS:
        xcp_meas_put(x, address, value_of(roots[root]), size)
