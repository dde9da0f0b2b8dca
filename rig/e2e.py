"""AUTOSAR E2E profile 2 for the 1 kHz frames: CRC8H2F and the DataIDLists.

Profile 2 puts an alive counter (0..15) in the low nibble of byte 1 and, in
byte 0, ``Crc_CalculateCRC8H2F`` over bytes 1..7 of the payload followed by one
data ID byte picked from the message's 16-entry DataIDList by that counter.
Pure functions, no I/O; ``cantools.autosar.end_to_end`` is the test oracle.

The table and the DataIDLists are the firmware's (``firmware_model.e2e_p2``,
ported to C), whose docstring gives the choice of the lists. Why that choice
catches every single-bit error: for an 8-byte frame CRC8H2F misses a flip of
counter bit k (0..3) only together with a data ID change of exactly 0xF4, 0xC7,
0xA1 or 0x6D, and flipping counter bit k changes the ID by ``0x11 << k``, none
of them. A naive list (e.g. ``base + c``) does not guarantee this.
"""

__all__ = [
    "CRC8H2F_INIT",
    "CRC8H2F_POLY",
    "CRC8H2F_TABLE",
    "CRC8H2F_XOR_OUT",
    "DATA_ID_LISTS",
    "SENSOR1_DATA_IDS",
    "SENSOR2_DATA_IDS",
    "TORQUE_DATA_IDS",
    "crc8_h2f",
    "data_id",
    "profile2_crc",
]

# The firmware owns the wire protection (firmware_model.e2e_p2 is ported to C); the rig
# uses the very same table and DataIDLists.
from firmware_model.e2e_p2 import (
    CRC8H2F_INIT,
    CRC8H2F_POLY,
    CRC8H2F_TABLE,
    CRC8H2F_XOR_OUT,
    DATA_ID_LISTS,
    SENSOR1_DATA_IDS,
    SENSOR2_DATA_IDS,
    TORQUE_DATA_IDS,
)


def crc8_h2f(
    data: bytes | bytearray | memoryview,
    start_value: int = CRC8H2F_INIT,
    is_first_call: bool = True,
) -> int:
    """AUTOSAR ``Crc_CalculateCRC8H2F``: CRC8, poly 0x2F, init 0xFF, xor-out 0xFF.

    Parameters
    ----------
    data : bytes-like
        Bytes to checksum.
    start_value : int, optional
        Result of the previous call when chaining (``is_first_call=False``);
        ignored on a first call, as in AUTOSAR.
    is_first_call : bool, optional
        True starts from the init value 0xFF.

    Returns
    -------
    int
        CRC, 0..255. ``crc8_h2f(a + b) == crc8_h2f(b, crc8_h2f(a), False)``.
    """
    table = CRC8H2F_TABLE
    # Chaining undoes the previous call's xor-out to resume the register.
    crc = CRC8H2F_INIT if is_first_call else (start_value & 0xFF) ^ CRC8H2F_XOR_OUT
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ CRC8H2F_XOR_OUT


def profile2_crc(payload: bytes | bytearray | memoryview, data_id: int) -> int:
    """E2E profile 2 CRC of ``payload``: CRC8H2F over ``payload[1:]`` then ``data_id``.

    Byte 0 (the CRC field itself) is skipped, so the result is the same whatever
    it holds. Matches ``cantools.autosar.end_to_end.compute_profile2_crc`` with
    an integer data ID.

    Parameters
    ----------
    payload : bytes-like
        Whole frame payload, at least 2 bytes (CRC byte + counter byte).
    data_id : int
        Data ID byte 0..255 for this frame's counter (see `data_id`).

    Returns
    -------
    int
        CRC for byte 0, 0..255.

    Raises
    ------
    ValueError
        If ``payload`` is shorter than 2 bytes.
    """
    # The 8-byte hot path is the firmware's unrolled e2e_p2_crc, which the codec calls.
    t = CRC8H2F_TABLE
    if len(payload) < 2:
        raise ValueError(f"profile 2 needs at least 2 payload bytes, got {len(payload)}")
    crc = CRC8H2F_INIT
    for byte in payload[1:]:
        crc = t[crc ^ byte]
    crc = t[crc ^ data_id]
    return crc ^ CRC8H2F_XOR_OUT


def data_id(frame_id: int, counter: int) -> int:
    """Data ID byte that profile 2 appends for ``counter`` in frame ``frame_id``.

    Raises
    ------
    ValueError
        If ``frame_id`` is not E2E protected or ``counter`` is not 0..15.
    """
    ids = DATA_ID_LISTS.get(frame_id)
    if ids is None:
        known = ", ".join(f"0x{fid:03X}" for fid in DATA_ID_LISTS)
        raise ValueError(f"frame 0x{frame_id:X} has no E2E DataIDList (protected: {known})")
    if not 0 <= counter <= 15:
        raise ValueError(f"counter must be in 0..15, got {counter}")
    return ids[counter]
