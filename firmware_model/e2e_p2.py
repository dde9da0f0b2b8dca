"""AUTOSAR E2E profile 2 as the firmware does it: CRC8H2F table and DataIDLists.

The firmware's copy of the wire protection (C: ``e2e_p2.h``). Byte 0 of every
1 kHz frame is ``Crc_CalculateCRC8H2F`` (poly 0x2F, init 0xFF, xor-out 0xFF)
over bytes 1..7 followed by one data ID byte taken from the message's
16-entry DataIDList by the alive counter in the low nibble of byte 1.

DataIDList: ``id = 0x11 * counter ^ salt`` with ``salt`` the sum of the frame
ID's hex digits mod 16 (TorqueCmd 0x100 -> 1, SensorLink1 0x110 -> 2,
SensorLink2 0x111 -> 3), so the high nibble is the counter and the low one
``counter ^ salt``: the 16 entries of a list are distinct, lists of different
messages are disjoint (a frame never passes as another message's), and
flipping counter bit k changes the data ID by ``0x11 << k``, which CRC8H2F
never cancels over an 8-byte frame, so every single-bit error is detected:
for an 8-byte frame CRC8H2F misses a flip of counter bit k (0..3) only together
with a data ID change of exactly 0xF4, 0xC7, 0xA1 or 0x6D, none of them
``0x11 << k``. A naive list (e.g. ``base + c``) does not guarantee this; the
tests check it exhaustively.

``e2e_p2_crc`` is what the firmware runs (C ``e2e_p2_crc``); ``crc8_h2f``,
``profile2_crc`` and ``data_id`` are the general forms that the tests and the
tools use (``cantools.autosar.end_to_end`` is their oracle). All are pure.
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
    "e2e_p2_crc",
    "profile2_crc",
]

CRC8H2F_POLY = 0x2F  # x^8 + x^5 + x^3 + x^2 + x + 1
CRC8H2F_INIT = 0xFF
CRC8H2F_XOR_OUT = 0xFF


def _make_table(poly: int) -> bytes:
    """MSB-first CRC8 table: entry i is i pushed through 8 shifts (built offline in C)."""
    table = bytearray(256)
    for i in range(256):
        crc = i
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table[i] = crc
    return bytes(table)


CRC8H2F_TABLE: bytes = _make_table(CRC8H2F_POLY)  # uint8_t[256]


def _data_id_list(frame_id: int) -> tuple[int, ...]:
    salt = sum(int(digit, 16) for digit in f"{frame_id:x}") & 0xF
    return tuple(0x11 * counter ^ salt for counter in range(16))


TORQUE_DATA_IDS: tuple[int, ...] = _data_id_list(0x100)  # uint8_t[16]
SENSOR1_DATA_IDS: tuple[int, ...] = _data_id_list(0x110)  # uint8_t[16]
SENSOR2_DATA_IDS: tuple[int, ...] = _data_id_list(0x111)  # uint8_t[16]

DATA_ID_LISTS: dict[int, tuple[int, ...]] = {
    0x100: TORQUE_DATA_IDS,
    0x110: SENSOR1_DATA_IDS,
    0x111: SENSOR2_DATA_IDS,
}


def e2e_p2_crc(d: bytes | bytearray | memoryview, ids: tuple[int, ...]) -> int:
    """Profile 2 CRC of an 8-byte frame ``d`` with DataIDList ``ids`` (uint8_t).

    Scaling and overflow: every intermediate is a uint8_t table index.
    """
    t = CRC8H2F_TABLE
    crc = t[CRC8H2F_INIT ^ d[1]]
    crc = t[crc ^ d[2]]
    crc = t[crc ^ d[3]]
    crc = t[crc ^ d[4]]
    crc = t[crc ^ d[5]]
    crc = t[crc ^ d[6]]
    crc = t[crc ^ d[7]]
    crc = t[crc ^ ids[d[1] & 0x0F]]
    return crc ^ CRC8H2F_XOR_OUT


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
