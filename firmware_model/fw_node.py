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
``codec.encode_torque``/``codec.encode_status`` here; its static ``meas_fill`` is
``_meas_fill``.
"""

__all__ = ["STATUS_EVERY", "FirmwareNode"]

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
from firmware_model.xcp_map import MEAS, XCP_CMD_ID, XCP_RES_ID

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
        self.last.sgn1 = 0
        self.last.sgn2 = 0
        self.last.s1 = 0
        self.last.s2 = 0
        self.last.u_eq1 = 0
        self.last.u_eq2 = 0
        self.last.u_sw1 = 0
        self.last.u_sw2 = 0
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
    """The tick's values onto the XCP measurement page (`firmware_model.xcp_map.MEASUREMENTS`)."""
    x = fw.xcp
    xcp_meas_put(x, MEAS["ticks"], fw.ticks, 4)
    xcp_meas_put(x, MEAS["rx_ok"], fw.rx_ok, 4)
    xcp_meas_put(x, MEAS["rx_rejected"], fw.rx_rejected, 4)
    xcp_meas_put(x, MEAS["lost_frames"], fw.lost_frames, 4)
    xcp_meas_put(x, MEAS["trips"], fw.trips, 4)
    xcp_meas_put(x, MEAS["trip_tick"], fw.trip_tick, 4)
    xcp_meas_put(x, MEAS["smc_ticks"], fw.smc.ticks, 4)
    xcp_meas_put(x, MEAS["cal_commits"], x.cal_commits, 4)
    xcp_meas_put(x, MEAS["s1"], out.s1, 4)
    xcp_meas_put(x, MEAS["u_eq1"], out.u_eq1, 4)
    xcp_meas_put(x, MEAS["u_sw1"], out.u_sw1, 4)
    xcp_meas_put(x, MEAS["s2"], out.s2, 4)
    xcp_meas_put(x, MEAS["u_eq2"], out.u_eq2, 4)
    xcp_meas_put(x, MEAS["u_sw2"], out.u_sw2, 4)
    xcp_meas_put(x, MEAS["u1"], out.u1, 2)
    xcp_meas_put(x, MEAS["u2"], out.u2, 2)
    xcp_meas_put(x, MEAS["th1"], fw.link1.th, 2)
    xcp_meas_put(x, MEAS["thd1"], fw.link1.thd, 2)
    xcp_meas_put(x, MEAS["ph1"], fw.link1.ph, 2)
    xcp_meas_put(x, MEAS["th2"], fw.link2.th, 2)
    xcp_meas_put(x, MEAS["thd2"], fw.link2.thd, 2)
    xcp_meas_put(x, MEAS["ph2"], fw.link2.ph, 2)
    xcp_meas_put(x, MEAS["age1"], fw.link1.age, 2)
    xcp_meas_put(x, MEAS["age2"], fw.link2.age, 2)
    xcp_meas_put(x, MEAS["seq"], fw.seq, 2)
    xcp_meas_put(x, MEAS["sat_count"], fw.smc.sat_count, 2)
    xcp_meas_put(x, MEAS["good_ticks"], fw.good_ticks, 2)
    xcp_meas_put(x, MEAS["state"], fw.state, 1)
    xcp_meas_put(x, MEAS["fault_code"], fw.fault_code, 1)
    xcp_meas_put(x, MEAS["fault"], out.fault, 1)
    xcp_meas_put(x, MEAS["sat1"], out.sat1, 1)
    xcp_meas_put(x, MEAS["sat2"], out.sat2, 1)
    xcp_meas_put(x, MEAS["sgn1"], out.sgn1, 1)
    xcp_meas_put(x, MEAS["sgn2"], out.sgn2, 1)
