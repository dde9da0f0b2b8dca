"""CAN frame codec for ``dbc/tlfm.dbc``: bytes in, raw integers out, and the reverse.

Pure and fast (each node runs it about 3000 times a second): one precompiled
`struct.Struct` per layout and the table CRC of `firmware_model.e2e_p2`, no cantools at run
time. The tests check every encoder byte for byte against cantools
(``scaling=False``) and `rig.wire.dbc.check_dbc` checks a DBC against this layout.

Layouts (8 bytes, little-endian; ``r`` = reserved, sent as 0)::

    TorqueCmd   0x100  CRC | r F S2 S1 ctr | U1 int16 | U2 int16 | Tick uint16
    SensorLinkN 0x11N  CRC | r r r Sat ctr | Theta int16 | ThetaDot int16 | Phi int16
    FwStatus    0x300  Fault<<4 | State | RxOk u16 | RxRejected u16 | Ticks u16 | SatCount u8
    FwProfile   0x301  Section | Samples | Min u16 | Mean u16 (1/16) | Max u16   (target only)
    RigControl  0x010  Command | Mode | Seq uint16 | r r r r

Q15 values are raw int16 (real = raw * FS / 32768, FS in
`firmware_model.formats`). Encoders accept exactly the DBC ``[min|max]`` raw
range of each field and raise `ValueError` naming the field otherwise.
Decoders return raw integers, flags as 0/1, and never check the CRC: that is
`check_e2e`, so a receiver can count CRC and sequence faults separately.
"""

__all__ = [
    "CONTROL_ID",
    "DLC",
    "PROFILE_ID",
    "SENSOR1_ID",
    "SENSOR2_ID",
    "SENSOR_ID",
    "STATUS_ID",
    "TORQUE_ID",
    "FaultCode",
    "FwState",
    "ProfileSection",
    "RigCommand",
    "RigMode",
    "check_e2e",
    "decode_control",
    "decode_profile",
    "decode_sensor",
    "decode_status",
    "decode_torque",
    "encode_control",
    "encode_profile",
    "encode_sensor",
    "encode_status",
    "encode_torque",
]

import operator
import struct
from enum import IntEnum
from typing import Any, NoReturn, SupportsIndex, cast

from firmware_model.e2e_p2 import (
    DATA_ID_LISTS,
    SENSOR1_DATA_IDS,
    SENSOR2_DATA_IDS,
    TORQUE_DATA_IDS,
    e2e_p2_crc,
)
from firmware_model.formats import Q15_MAX, Q15_MIN

TORQUE_ID = 0x100  # FW -> PLANT, 1 ms; below the sensors so it wins arbitration
SENSOR1_ID = 0x110  # PLANT -> FW, 1 ms
SENSOR2_ID = 0x111  # PLANT -> FW, 1 ms
STATUS_ID = 0x300  # FW -> RIG, 100 ms
PROFILE_ID = 0x301  # FW -> RIG, 100 ms, the Cortex-M4 target's cycle profile (debug)
CONTROL_ID = 0x010  # RIG -> PLANT, FW, on event
DLC = 8  # every frame, classic CAN
SENSOR_ID: dict[int, int] = {1: SENSOR1_ID, 2: SENSOR2_ID}


class FwState(IntEnum):
    """``FwStatus_State`` value table."""

    INIT = 0
    RUN = 1
    FAULT = 2


class FaultCode(IntEnum):
    """``FwStatus_FaultCode`` value table."""

    NONE = 0
    SENSOR_TIMEOUT = 1
    E2E_CRC = 2
    E2E_SEQUENCE = 3
    SENSOR_RANGE = 4
    BAD_FRAME = 5


class ProfileSection(IntEnum):
    """``FwProfile_Section`` value table: what a profile frame measured."""

    STEP = 0  # fw_node_tick
    FRAME = 1  # fw_node_on_frame


class RigCommand(IntEnum):
    """``RigControl_Command`` value table."""

    NOP = 0
    START = 1
    STOP = 2
    RESET = 3


class RigMode(IntEnum):
    """``RigControl_Mode`` value table."""

    REALTIME = 0
    LOCKSTEP = 1


# Byte 1 of the E2E frames: alive counter in bits 0..3, flags above.
_COUNTER_MAX = 15
_SENSOR_SAT = 0x10  # bit 12
_TORQUE_SAT1 = 0x10  # bit 12
_TORQUE_SAT2 = 0x20  # bit 13
_TORQUE_FAULT = 0x40  # bit 14

_SENSOR = struct.Struct("<BBhhh")  # CRC, counter|flags, theta, theta_dot, phi
_TORQUE = struct.Struct("<BBhhH")  # CRC, counter|flags, u1, u2, tick
_STATUS = struct.Struct("<BHHHB")  # fault_code<<4|state, rx_ok, rx_rejected, ticks, sat_count
_CONTROL = struct.Struct("<BBH4x")  # command, mode, seq, 4 reserved zero bytes
_PROFILE = struct.Struct("<BBHHH")  # section, samples, min, mean * 16, max

_SENSOR_DATA_IDS = {1: SENSOR1_DATA_IDS, 2: SENSOR2_DATA_IDS}

_INT16 = (Q15_MIN, Q15_MAX)
_UINT16 = (0, 65535)


def _raise_range(fields: tuple[tuple[str, object, int, int], ...], cause: Exception) -> NoReturn:
    """Raise the one-line error naming the first field outside its ``lo..hi`` range.

    Runs only after `struct` refused to pack, so the happy path pays nothing
    for the per-field checks.
    """
    for name, value, lo, hi in fields:
        try:
            number = operator.index(cast(SupportsIndex, value))  # not one: TypeError below
        except TypeError:
            raise TypeError(
                f"{name} must be an integer in {lo}..{hi}, got {type(value).__name__}"
            ) from None
        if not lo <= number <= hi:
            raise ValueError(f"{name} must be in {lo}..{hi}, got {number}")
    raise ValueError(f"cannot pack frame: {cause}")


def _raise_counter(counter: int) -> NoReturn:
    raise ValueError(f"counter must be in 0..{_COUNTER_MAX}, got {counter}")


def _check_choice(name: str, value: int, top: int) -> None:
    """Raise the one-line error if ``value`` is not in its value table ``0..top``."""
    if not 0 <= value <= top:
        raise ValueError(f"{name} must be in 0..{int(top)}, got {value}")


def _unpack(
    layout: struct.Struct, what: str, data: bytes | bytearray | memoryview
) -> tuple[Any, ...]:
    """``layout.unpack(data)``; data of another length than `DLC` raises `ValueError`."""
    try:
        return layout.unpack(data)
    except struct.error:
        raise ValueError(f"{what} frame must be {DLC} bytes, got {len(data)}") from None


def encode_sensor(link: int, counter: int, th: int, thd: int, ph: int, sat: bool = False) -> bytes:
    """Encode a ``SensorLink1``/``SensorLink2`` frame with its E2E CRC.

    Parameters
    ----------
    link : int
        1 or 2; picks the frame ID (`SENSOR_ID`) and its DataIDList.
    counter : int
        E2E alive counter, 0..15.
    th, thd, ph : int
        Raw int16 joint angle (LSB 2**-13 rad), joint rate (LSB 2**-13 rad/s)
        and link deflection (LSB 2**-18 rad).
    sat : bool, optional
        The plant's quantiser clipped one of the values this tick.

    Returns
    -------
    bytes
        The 8-byte payload.

    Raises
    ------
    ValueError
        If ``link`` is not 1 or 2 or a value is outside its range.
    """
    ids = _SENSOR_DATA_IDS.get(link)
    if ids is None:
        raise ValueError(f"link must be 1 or 2, got {link!r}")
    if not 0 <= counter <= _COUNTER_MAX:  # inline: no extra call on the happy path
        _raise_counter(counter)
    b1 = counter | (_SENSOR_SAT if sat else 0)
    try:
        frame = _SENSOR.pack(0, b1, th, thd, ph)
    except struct.error as exc:
        _raise_range((("th", th, *_INT16), ("thd", thd, *_INT16), ("ph", ph, *_INT16)), exc)
    # Packing twice beats splicing the CRC into a bytearray in CPython.
    return _SENSOR.pack(e2e_p2_crc(frame, ids), b1, th, thd, ph)


def decode_sensor(data: bytes | bytearray | memoryview) -> tuple[int, int, int, int, int]:
    """Decode a sensor frame; the CRC is not checked (see `check_e2e`).

    Returns
    -------
    tuple of int
        ``(counter, th, thd, ph, sat)``: counter 0..15, raw int16 values as in
        `encode_sensor`, ``sat`` 0 or 1.

    Raises
    ------
    ValueError
        If ``data`` is not 8 bytes.
    """
    _, b1, th, thd, ph = _unpack(_SENSOR, "sensor", data)
    return b1 & _COUNTER_MAX, th, thd, ph, (b1 >> 4) & 1


def encode_torque(
    counter: int, u1: int, u2: int, sat1: bool, sat2: bool, fault: bool, tick: int
) -> bytes:
    """Encode a ``TorqueCmd`` frame with its E2E CRC.

    Byte 0 is the profile 2 CRC over bytes 1..7 and the DataID that ``counter`` picks
    from ``TORQUE_DATA_IDS`` (C: ``fw_node_tick`` packs it with the generated codec).

    Parameters
    ----------
    counter : int
        E2E alive counter, 0..15.
    u1, u2 : int
        Raw int16 joint torques, LSB 2**-15 N m.
    sat1, sat2 : bool
        Link 1/2 torque clipped at the actuator limit.
    fault : bool
        Firmware in its safe state (the caller sends zero torque then).
    tick : int
        Plant tick of the sensor frames answered; only its low 16 bits are sent.

    Returns
    -------
    bytes
        The 8-byte payload.

    Raises
    ------
    ValueError
        If ``counter``, ``u1`` or ``u2`` is outside its range.
    """
    if not 0 <= counter <= _COUNTER_MAX:  # inline: no extra call on the happy path
        _raise_counter(counter)
    b1 = (
        counter
        | (_TORQUE_SAT1 if sat1 else 0)
        | (_TORQUE_SAT2 if sat2 else 0)
        | (_TORQUE_FAULT if fault else 0)
    )
    tick &= 0xFFFF
    try:
        frame = _TORQUE.pack(0, b1, u1, u2, tick)
    except struct.error as exc:
        _raise_range((("u1", u1, *_INT16), ("u2", u2, *_INT16)), exc)
    return _TORQUE.pack(e2e_p2_crc(frame, TORQUE_DATA_IDS), b1, u1, u2, tick)


def decode_torque(
    data: bytes | bytearray | memoryview,
) -> tuple[int, int, int, int, int, int, int]:
    """Decode a torque frame; the CRC is not checked (see `check_e2e`).

    Returns
    -------
    tuple of int
        ``(counter, u1, u2, sat1, sat2, fault, tick)``: flags 0 or 1, tick 0..65535.

    Raises
    ------
    ValueError
        If ``data`` is not 8 bytes.
    """
    _, b1, u1, u2, tick = _unpack(_TORQUE, "torque", data)
    return b1 & _COUNTER_MAX, u1, u2, (b1 >> 4) & 1, (b1 >> 5) & 1, (b1 >> 6) & 1, tick


def encode_status(
    state: int, fault_code: int, rx_ok: int, rx_rejected: int, ticks: int, sat_count: int
) -> bytes:
    """Encode a ``FwStatus`` frame (no E2E protection).

    Parameters
    ----------
    state : int
        `FwState`, 0..2.
    fault_code : int
        `FaultCode`, 0..5.
    rx_ok, rx_rejected, ticks : int
        Wrapping counters, 0..65535; the caller wraps them (``& 0xFFFF``).
    sat_count : int
        Saturation counter, 0..255 (the firmware saturates it at 255).

    Raises
    ------
    ValueError
        If a value is outside its range.
    """
    _check_choice("state", state, FwState.FAULT)
    _check_choice("fault_code", fault_code, FaultCode.BAD_FRAME)
    try:
        return _STATUS.pack(fault_code << 4 | state, rx_ok, rx_rejected, ticks, sat_count)
    except struct.error as exc:
        _raise_range(
            (
                ("rx_ok", rx_ok, *_UINT16),
                ("rx_rejected", rx_rejected, *_UINT16),
                ("ticks", ticks, *_UINT16),
                ("sat_count", sat_count, 0, 255),
            ),
            exc,
        )


def decode_status(data: bytes | bytearray | memoryview) -> tuple[int, int, int, int, int, int]:
    """Decode a status frame.

    Returns
    -------
    tuple of int
        ``(state, fault_code, rx_ok, rx_rejected, ticks, sat_count)`` as raw
        integers; a state or fault code outside the value table is passed on.

    Raises
    ------
    ValueError
        If ``data`` is not 8 bytes.
    """
    b0, rx_ok, rx_rejected, ticks, sat_count = _unpack(_STATUS, "status", data)
    return b0 & 0x0F, b0 >> 4, rx_ok, rx_rejected, ticks, sat_count


def encode_profile(section: int, samples: int, minimum: int, mean_x16: int, maximum: int) -> bytes:
    """Encode a ``FwProfile`` frame (the target's debug frame, no E2E protection).

    Parameters
    ----------
    section : int
        `ProfileSection`, 0..1 (the multiplexor).
    samples : int
        Measurements in the window, 0..255.
    minimum, maximum : int
        Shortest and longest measurement, SysTick counts (core cycles), 0..65535.
    mean_x16 : int
        Mean measurement in 1/16 count, 0..65535.

    Raises
    ------
    ValueError
        If a value is outside its range.
    """
    _check_choice("section", section, ProfileSection.FRAME)
    try:
        return _PROFILE.pack(section, samples, minimum, mean_x16, maximum)
    except struct.error as exc:
        _raise_range(
            (
                ("samples", samples, 0, 255),
                ("minimum", minimum, *_UINT16),
                ("mean_x16", mean_x16, *_UINT16),
                ("maximum", maximum, *_UINT16),
            ),
            exc,
        )


def decode_profile(data: bytes | bytearray | memoryview) -> tuple[int, int, int, int, int]:
    """Decode a ``FwProfile`` frame.

    Returns
    -------
    tuple of int
        ``(section, samples, minimum, mean_x16, maximum)``, raw: counts, the
        mean in 1/16 count; a section outside the value table is passed on.

    Raises
    ------
    ValueError
        If ``data`` is not 8 bytes.
    """
    return _unpack(_PROFILE, "profile", data)


def encode_control(command: int, mode: int, seq: int) -> bytes:
    """Encode a ``RigControl`` frame (no E2E protection).

    Parameters
    ----------
    command : int
        `RigCommand`, 0..3.
    mode : int
        `RigMode`, 0..1.
    seq : int
        Command sequence number, 0..65535.

    Raises
    ------
    ValueError
        If a value is outside its range.
    """
    _check_choice("command", command, RigCommand.RESET)
    _check_choice("mode", mode, RigMode.LOCKSTEP)
    try:
        return _CONTROL.pack(command, mode, seq)
    except struct.error as exc:
        _raise_range((("seq", seq, *_UINT16),), exc)


def decode_control(data: bytes | bytearray | memoryview) -> tuple[int, int, int]:
    """Decode a rig control frame.

    Returns
    -------
    tuple of int
        ``(command, mode, seq)`` as raw integers.

    Raises
    ------
    ValueError
        If ``data`` is not 8 bytes.
    """
    return _unpack(_CONTROL, "control", data)


def check_e2e(frame_id: int, data: bytes | bytearray | memoryview) -> bool:
    """True if ``data`` is 8 bytes and its profile 2 CRC is right for ``frame_id``.

    Checks integrity only; the counter sequence is the receiver's to check.

    Raises
    ------
    ValueError
        If ``frame_id`` is not one of the E2E-protected frames (a caller bug,
        not a wire fault).
    """
    ids = DATA_ID_LISTS.get(frame_id)
    if ids is None:
        raise ValueError(f"frame 0x{frame_id:X} is not E2E protected")
    if len(data) != DLC:
        return False
    return e2e_p2_crc(data, ids) == data[0]
