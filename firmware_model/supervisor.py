"""Firmware supervisor: frame checks, sensor watchdog and the state machine (C: ``fw.c``).

What runs around ``smc_step_q15`` on the microcontroller. Two entry points:

* ``fw_rx`` -- the CAN receive interrupt: checks one frame and, if it is a
  good sensor sample, stores it. It never replaces the last good sample with a
  bad one.
* ``fw_tick`` -- the 1 kHz timer: runs the watchdog and the state machine,
  steps the controller in RUN, and returns the torque command.

State machine::

            both links have a valid sample
    INIT ---------------------------------> RUN
      ^                                      |  a link without a valid frame
      | RESET command (any state)            |  for watchdog_ticks ticks
      |                                      v
      +----------------------------------- FAULT  (safe state: torque 0)
                                             |
          latch = False and clear_ticks      |
          consecutive ticks with fresh       |
          samples on both links: back to RUN +--> RUN

Frame checks, in order (the first that fails is the reason counted):

1. ``REJ_ID``: extended, remote or error frame, or an ID the firmware does not
   consume;
2. ``REJ_LEN``: DLC other than 8;
3. ``REJ_CRC``: E2E profile 2 CRC mismatch;
4. ``REJ_STALE``: the alive counter repeats the last accepted one, or lies
   more than MAX_DELTA_COUNTER (7) ahead of it, which is a late or reordered
   older frame (the expected counter does not move). After the watchdog has
   run out on a link, any new counter is taken, to resynchronise;
5. ``REJ_RANGE``: a raw value sits on an int16 rail, where the plant's
   quantiser clips: the sensor is out of range, the value is not a
   measurement. The frame's counter is still taken (it is authentic and in
   sequence), its values are not.

A counter that jumps by 1 < k <= 7 is accepted and counts k - 1 lost frames.
The fault code says why the watchdog tripped: the reason of the last rejected
frame of that link since its last good one, or SENSOR_TIMEOUT if none came.

RigControl frames carry no E2E protection, so a command is taken only from a
well-formed frame: 8 bytes, command 0..3, mode 0..1, reserved bytes 4..7 zero
(a random frame passes with probability below 2**-35). RESET acts at once:
back to INIT, samples and fault cleared; the alive counters and the 16-bit
sequence carry on, so the plant's tick numbering survives a reset, and the
receive statistics are kept as diagnostics.
"""

__all__ = [
    "CMD_RESET",
    "FAULT_BAD_FRAME",
    "FAULT_E2E_CRC",
    "FAULT_E2E_SEQUENCE",
    "FAULT_NONE",
    "FAULT_SENSOR_RANGE",
    "FAULT_SENSOR_TIMEOUT",
    "FW_FAULT",
    "FW_INIT",
    "FW_RUN",
    "MAX_DELTA_COUNTER",
    "REASON_NAMES",
    "REJ_CRC",
    "REJ_ID",
    "REJ_LEN",
    "REJ_RANGE",
    "REJ_STALE",
    "RX_OK",
    "Firmware",
    "FwConfig",
    "FwLink",
    "FwOut",
    "FwStatus",
    "control_valid",
    "fw_config_check",
    "fw_init",
    "fw_reset",
    "fw_rx",
    "fw_status",
    "fw_tick",
]

from dataclasses import dataclass, field, fields

from firmware_model.e2e_p2 import SENSOR1_DATA_IDS, SENSOR2_DATA_IDS, e2e_p2_crc
from firmware_model.params import SmcParamError
from firmware_model.q15 import INT16_MAX, INT16_MIN
from firmware_model.smc_q15 import SmcOutQ15, SmcQ15, smc_reset_q15, smc_step_q15
from firmware_model.xcp import XCP_MAX_DTO_DEFAULT, Xcp, xcp_init
from firmware_model.xcp_map import MAX_DTO_PER_TICK

# Frame IDs the firmware consumes (the DBC's; a test keeps them equal).
SENSOR1_ID = 0x110
SENSOR2_ID = 0x111
CONTROL_ID = 0x010
FRAME_LEN = 8

FW_INIT = 0
FW_RUN = 1
FW_FAULT = 2

FAULT_NONE = 0
FAULT_SENSOR_TIMEOUT = 1
FAULT_E2E_CRC = 2
FAULT_E2E_SEQUENCE = 3
FAULT_SENSOR_RANGE = 4
FAULT_BAD_FRAME = 5

RX_OK = 0
REJ_ID = 1
REJ_LEN = 2
REJ_CRC = 3
REJ_STALE = 4
REJ_RANGE = 5
N_REASONS = 6
REASON_NAMES = ("ok", "wrong_id", "wrong_length", "bad_crc", "stale_counter", "out_of_range")

# Fault code reported when the watchdog trips after frames of this reason.
_FAULT_OF_REJECT = (
    FAULT_SENSOR_TIMEOUT,  # RX_OK: nothing was rejected, frames simply stopped
    FAULT_BAD_FRAME,
    FAULT_BAD_FRAME,
    FAULT_E2E_CRC,
    FAULT_E2E_SEQUENCE,
    FAULT_SENSOR_RANGE,
)

CMD_RESET = 3  # RigControl_Command value
CMD_MAX = 3  # RigControl_Command: NOP, START, STOP, RESET
MODE_MAX = 1  # RigControl_Mode: REALTIME, LOCKSTEP
MAX_DELTA_COUNTER = 7  # largest accepted alive-counter step (E2E profile 2 MaxDeltaCounter)

U16 = 0xFFFF
U32 = 0xFFFFFFFF


@dataclass(slots=True)
class FwConfig:
    """Supervisor parameters (C: ``fw_config_t``).

    Attributes
    ----------
    watchdog_ticks : int
        N, 1..255: a link with no valid sensor frame for N ticks trips FAULT.
    latch : bool
        True: FAULT holds until a RESET command. False: it clears after
        ``clear_ticks`` consecutive ticks with fresh samples on both links.
    clear_ticks : int
        M, 1..65535, used when ``latch`` is False.
    xcp_max_dto : int
        The XCP slave's most DTOs a tick (1..8): the ODTs it lets a master allocate.
    """

    watchdog_ticks: int = 3  # uint8_t
    latch: bool = True  # bool
    clear_ticks: int = 10  # uint16_t
    xcp_max_dto: int = XCP_MAX_DTO_DEFAULT  # uint8_t: DTOs a tick may send, 1..8


@dataclass(slots=True)
class FwLink:
    """Receive state of one link's sensor frame (C: ``fw_link_t``)."""

    counter: int = -1  # int8_t: last accepted alive counter, -1 before the first
    th: int = 0  # q15_t: last good sample, Q15 of TH_FS_RAD
    thd: int = 0  # q15_t: Q15 of THD_FS_RAD_S
    ph: int = 0  # q15_t: Q15 of PH_FS_RAD
    valid: int = 0  # uint8_t: a good sample has been stored since reset
    fresh: int = 0  # uint8_t: a good sample arrived since the last tick
    age: int = 0  # uint16_t: ticks since the last good sample (saturating)
    last_reject: int = RX_OK  # uint8_t: reason of the last rejected frame since a good one


@dataclass(slots=True)
class Firmware:
    """The whole firmware instance (C: ``fw_t``)."""

    cfg: FwConfig
    smc: SmcQ15
    state: int = FW_INIT  # uint8_t: FW_INIT, FW_RUN, FW_FAULT
    fault_code: int = FAULT_NONE  # uint8_t
    link1: FwLink = field(default_factory=FwLink)
    link2: FwLink = field(default_factory=FwLink)
    seq: int = 0  # uint16_t: link 1's alive counter extended to 16 bits (the plant's tick)
    tx_counter: int = 0  # uint8_t: alive counter of the next torque frame, 0..15
    good_ticks: int = 0  # uint16_t: consecutive ticks with both links fresh, in FAULT
    ticks: int = 0  # uint32_t: ticks since reset (wraps)
    rx_ok: int = 0  # uint32_t: good sensor frames
    rx_rejected: int = 0  # uint32_t: rejected frames of any reason
    rejects: list[int] = field(default_factory=lambda: [0] * N_REASONS)  # uint32_t[6]
    lost_frames: int = 0  # uint32_t: frames missed according to counter jumps
    trips: int = 0  # uint32_t: watchdog trips
    trip_tick: int = 0  # uint32_t: ticks value at the last trip
    xcp: Xcp = field(default_factory=Xcp)  # the XCP slave (firmware_model.xcp)


@dataclass(slots=True, init=False)
class FwOut:
    """What ``fw_tick`` returns (C: ``fw_out_t``).

    Built empty and filled one field per line, as the C fills ``*out`` (no
    ``__init__``: that keeps the tick as fast as the tuple it replaces).
    """

    u1: int  # q15_t, U raw: link 1 torque; 0 unless RUN
    u2: int  # q15_t, U raw: link 2 torque; 0 unless RUN
    sat1: int  # uint8_t, 0/1
    sat2: int  # uint8_t, 0/1
    fault: int  # uint8_t, 1 in the safe state
    sgn1: int  # int8_t, -1, 0, +1: sign of S, link 1; 0 unless RUN
    sgn2: int  # int8_t
    s1: int  # q31_t, THD raw: link 1 surface S; 0 unless RUN
    s2: int  # q31_t
    u_eq1: int  # q31_t, U raw: link 1 equivalent torque; 0 unless RUN
    u_eq2: int  # q31_t
    u_sw1: int  # q31_t, U raw: link 1 switching torque; 0 unless RUN
    u_sw2: int  # q31_t


@dataclass(slots=True, init=False)
class FwStatus:
    """FwStatus frame fields, what ``fw_status`` returns (C: ``fw_status_t``)."""

    state: int  # uint8_t
    fault_code: int  # uint8_t
    rx_ok: int  # uint16_t: low 16 bits
    rx_rejected: int  # uint16_t: low 16 bits
    ticks: int  # uint16_t: low 16 bits
    sat_count: int  # uint8_t: smc sat_count, saturated at 255


def fw_config_check(cfg: FwConfig) -> None:
    """Check a configuration (offline; C returns -1 where this raises).

    Raises
    ------
    SmcParamError
        For values the C types cannot hold. The C checks only the lower
        bounds: its types are the upper ones, which Python ints do not have.
    """
    if cfg.watchdog_ticks < 1 or cfg.watchdog_ticks > 255:
        raise SmcParamError(f"watchdog_ticks = {cfg.watchdog_ticks}: must be in 1..255")
    if cfg.clear_ticks < 1 or cfg.clear_ticks > U16:
        raise SmcParamError(f"clear_ticks = {cfg.clear_ticks}: must be in 1..65535")
    if cfg.xcp_max_dto < 1 or cfg.xcp_max_dto > MAX_DTO_PER_TICK:
        raise SmcParamError(f"xcp_max_dto = {cfg.xcp_max_dto}: must be in 1..{MAX_DTO_PER_TICK}")


def _link_clear(lk: FwLink) -> None:
    lk.th = 0
    lk.thd = 0
    lk.ph = 0
    lk.valid = 0
    lk.fresh = 0
    lk.age = 0
    lk.last_reject = RX_OK


def fw_init(cfg: FwConfig, smc: SmcQ15) -> Firmware:
    """Build the firmware around a Q15 controller instance (offline).

    The C fills a caller's ``fw_t`` field by field; here the dataclass
    defaults are that state (counters -1, everything else 0).

    Raises
    ------
    SmcParamError
        If ``cfg`` fails ``fw_config_check`` (the C returns -1).
    """
    fw_config_check(cfg)
    return Firmware(cfg=cfg, smc=smc, xcp=xcp_init(cfg.xcp_max_dto, smc))


def fw_reset(fw: Firmware) -> None:
    """Back to INIT with samples, fault, tick count and controller state cleared.

    The alive counters and ``seq`` carry on (the plant's numbering does not
    restart), and the receive statistics are kept as diagnostics.
    """
    fw.state = FW_INIT
    fw.fault_code = FAULT_NONE
    _link_clear(fw.link1)
    _link_clear(fw.link2)
    fw.good_ticks = 0
    fw.ticks = 0
    smc_reset_q15(fw.smc)


def control_valid(data: bytes) -> int:
    """1 if an 8-byte RigControl payload is well formed (command, mode, zero reserved bytes)."""
    if data[0] > CMD_MAX or data[1] > MODE_MAX:
        return 0
    if (data[4] | data[5] | data[6] | data[7]) != 0:
        return 0
    return 1


def _reject(fw: Firmware, lk: FwLink | None, reason: int) -> int:
    fw.rejects[reason] = (fw.rejects[reason] + 1) & U32
    fw.rx_rejected = (fw.rx_rejected + 1) & U32
    if lk is not None:
        lk.last_reject = reason
    return reason


def _s16(lo: int, hi: int) -> int:
    """Little-endian int16 from two bytes, sign-extended explicitly (no cast, as in the C)."""
    v = lo | (hi << 8)  # uint16_t
    return (v ^ 0x8000) - 0x8000  # int16_t


def _ticks_since(delta: int, age: int) -> int:
    """Plant ticks since a link's last good sample (uint16_t).

    ``delta`` is the 4-bit alive counter's step (1..15), ``age`` the firmware's own
    count of ticks without a good sample. The result is the value congruent to delta
    mod 16 nearest age + 1: a gap longer than the counter can tell (an outage of 16
    ticks or more) still advances ``seq`` by the plant's true tick count, as long as
    the two clocks drift apart by fewer than 8 ticks over the gap. A firmware that
    ticks only on fresh samples (lock-step) has age 0, so the step is delta.

    Scaling and overflow: span < 2^17 in a uint32_t; the result wraps in uint16_t.
    """
    span = age + 9  # uint32_t: age + 1, plus half the counter's period for rounding
    if span <= delta:
        return delta
    return (delta + (((span - delta) >> 4) << 4)) & U16


def fw_rx(  # noqa: C901, RUF100 -- fw.c's fw_rx, check by check: split, it would not mirror it
    fw: Firmware, can_id: int, is_extended: bool, is_remote: bool, is_error: bool, data: bytes
) -> int:
    """Check one received frame; store it if it is a good sensor sample.

    Parameters
    ----------
    can_id : int
        Arbitration ID (11 or 29 bits).
    is_extended, is_remote, is_error : bool
        Frame kind flags.
    data : bytes
        Payload, 0..8 bytes (its length is the DLC).

    Returns
    -------
    int
        RX_OK or the REJ_* reason it was rejected for.
    """
    if is_extended or is_remote or is_error:
        return _reject(fw, None, REJ_ID)
    if can_id == CONTROL_ID:
        if len(data) != FRAME_LEN:
            return _reject(fw, None, REJ_LEN)
        if not control_valid(data):
            return _reject(fw, None, REJ_RANGE)
        if data[0] == CMD_RESET:
            fw_reset(fw)
        return RX_OK
    if can_id == SENSOR1_ID:
        lk = fw.link1
        ids = SENSOR1_DATA_IDS
    elif can_id == SENSOR2_ID:
        lk = fw.link2
        ids = SENSOR2_DATA_IDS
    else:
        return _reject(fw, None, REJ_ID)
    if len(data) != FRAME_LEN:
        return _reject(fw, lk, REJ_LEN)
    if e2e_p2_crc(data, ids) != data[0]:
        return _reject(fw, lk, REJ_CRC)
    counter = data[1] & 0x0F
    delta = 1
    if lk.counter >= 0:
        delta = (counter - lk.counter) & 0x0F  # 1 in sequence, k > 1 after k - 1 losses
        if delta == 0:
            return _reject(fw, lk, REJ_STALE)
        if delta > MAX_DELTA_COUNTER and lk.age < fw.cfg.watchdog_ticks:
            return _reject(fw, lk, REJ_STALE)  # an older frame, late or reordered
        delta = _ticks_since(delta, lk.age)  # resynchronises seq after an outage
        fw.lost_frames = (fw.lost_frames + delta - 1) & U32
    if lk is fw.link1:
        fw.seq = (fw.seq + delta) & U16 if lk.counter >= 0 else counter
    lk.counter = counter
    th = _s16(data[2], data[3])
    thd = _s16(data[4], data[5])
    ph = _s16(data[6], data[7])
    # The C's == chains, not `x in (a, b)` (SIM109 would have the Python idiom).
    if th == INT16_MIN or th == INT16_MAX or thd == INT16_MIN or thd == INT16_MAX:  # noqa: SIM109
        return _reject(fw, lk, REJ_RANGE)
    if ph == INT16_MIN or ph == INT16_MAX:  # noqa: SIM109
        return _reject(fw, lk, REJ_RANGE)
    lk.th = th
    lk.thd = thd
    lk.ph = ph
    lk.valid = 1
    lk.fresh = 1
    lk.last_reject = RX_OK
    fw.rx_ok = (fw.rx_ok + 1) & U32
    return RX_OK


def _age(lk: FwLink) -> None:
    if lk.fresh:
        lk.age = 0
    elif lk.age < U16:
        lk.age = lk.age + 1


def _smc_idle() -> SmcOutQ15:
    """The law's output when it does not run: all zero (C: the constant ``SMC_IDLE``)."""
    r = SmcOutQ15()
    for f in fields(SmcOutQ15):
        setattr(r, f.name, 0)
    return r


_SMC_IDLE = _smc_idle()


def _out_fill(out: FwOut, r: SmcOutQ15, fault: int) -> None:
    """The tick's output: the law's (`_SMC_IDLE` when it does not run) and the safe-state flag."""
    out.u1 = r.u1
    out.u2 = r.u2
    out.sat1 = r.sat1
    out.sat2 = r.sat2
    out.fault = fault
    out.sgn1 = r.sgn1
    out.sgn2 = r.sgn2
    out.s1 = r.s1
    out.s2 = r.s2
    out.u_eq1 = r.u_eq1
    out.u_eq2 = r.u_eq2
    out.u_sw1 = r.u_sw1
    out.u_sw2 = r.u_sw2


def fw_tick(fw: Firmware) -> FwOut:
    """One 1 kHz tick: watchdog, state machine, controller step.

    Returns
    -------
    FwOut
        Torques (int16, Q15 of U_FS_NM; 0 unless RUN), saturation flags, and
        ``fault`` 1 when in the safe state.
    """
    out = FwOut()
    fw.ticks = (fw.ticks + 1) & U32
    _age(fw.link1)
    _age(fw.link2)
    both_fresh = fw.link1.fresh & fw.link2.fresh
    fw.link1.fresh = 0
    fw.link2.fresh = 0
    n = fw.cfg.watchdog_ticks
    if fw.state == FW_INIT and fw.link1.valid and fw.link2.valid:
        fw.state = FW_RUN
    if fw.state == FW_RUN and (fw.link1.age >= n or fw.link2.age >= n):
        starving = fw.link1 if fw.link1.age >= n else fw.link2
        fw.state = FW_FAULT
        fw.fault_code = _FAULT_OF_REJECT[starving.last_reject]
        fw.trips = (fw.trips + 1) & U32
        fw.trip_tick = fw.ticks
        fw.good_ticks = 0
    elif fw.state == FW_FAULT and not fw.cfg.latch:
        fw.good_ticks = fw.good_ticks + 1 if both_fresh else 0
        if fw.good_ticks >= fw.cfg.clear_ticks:
            fw.state = FW_RUN
            fw.fault_code = FAULT_NONE
            fw.good_ticks = 0
    if fw.state != FW_RUN:
        _out_fill(out, _SMC_IDLE, 1 if fw.state == FW_FAULT else 0)
        return out
    l1 = fw.link1
    l2 = fw.link2
    r = smc_step_q15(fw.smc, l1.th, l1.thd, l1.ph, l2.th, l2.thd, l2.ph)
    _out_fill(out, r, 0)
    return out


def fw_status(fw: Firmware) -> FwStatus:
    """FwStatus frame fields: state, fault code, rx_ok, rx_rejected, ticks (16 bits), sat count."""
    st = FwStatus()
    sat = fw.smc.sat_count if fw.smc.sat_count < 0xFF else 0xFF
    st.state = fw.state
    st.fault_code = fw.fault_code
    st.rx_ok = fw.rx_ok & U16
    st.rx_rejected = fw.rx_rejected & U16
    st.ticks = fw.ticks & U16
    st.sat_count = sat
    return st
