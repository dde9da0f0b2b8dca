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
never cancels over an 8-byte frame, so every single-bit error is detected
(``rig.e2e`` gives the argument; the tests check it exhaustively).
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
    "e2e_p2_crc",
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


def e2e_p2_crc(d: bytes | bytearray, ids: tuple[int, ...]) -> int:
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
