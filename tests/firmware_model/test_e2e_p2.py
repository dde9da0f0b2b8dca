"""firmware_model.e2e_p2 and codec.check_e2e against cantools' AUTOSAR E2E profile 2 (oracle)."""

import pytest
from cantools.autosar.end_to_end import check_profile2_crc, compute_profile2_crc
from hypothesis import given
from hypothesis import strategies as st

from firmware_model import codec
from firmware_model.e2e_p2 import (
    CRC8H2F_TABLE,
    DATA_ID_LISTS,
    SENSOR1_DATA_IDS,
    SENSOR2_DATA_IDS,
    TORQUE_DATA_IDS,
    crc8_h2f,
    data_id,
    profile2_crc,
)

E2E_IDS = (codec.TORQUE_ID, codec.SENSOR1_ID, codec.SENSOR2_ID)
COUNTERS = range(16)
FRAME_BITS = 8 * codec.DLC

# AUTOSAR SWS CRC Library, CRC8H2F check values (all verified against crccheck's Crc8Autosar).
CRC8H2F_VECTORS = [
    ("00 00 00 00", 0x12),
    ("F2 01 83", 0xC2),
    ("0F AA 00 55", 0xC6),
    ("00 FF 55 11", 0x77),
    ("33 22 55 AA BB CC DD EE FF", 0x11),
    ("92 6B 55", 0x33),
    ("FF FF FF FF", 0x6C),
]

# Data ID changes that CRC8H2F cannot see together with a flip of counter bit k (k = 0..3)
# in an 8-byte frame: the reason the DataIDLists are built as they are (see firmware_model.e2e_p2).
BLIND_DATA_ID_DELTAS = (0xF4, 0xC7, 0xA1, 0x6D)


def _crc8_h2f_bitwise(data: bytes) -> int:
    """Bit-at-a-time CRC8H2F straight from the definition, to check the table."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def _with_counter(payload: bytes, counter: int) -> bytes:
    return payload[:1] + bytes([(payload[1] & 0xF0) | counter]) + payload[2:]


def _flip(frame: bytes, bit: int) -> bytes:
    out = bytearray(frame)
    out[bit // 8] ^= 1 << (bit % 8)
    return bytes(out)


def _sealed(frame_id: int, payload: bytes) -> bytes:
    """``payload`` with a correct profile 2 CRC in byte 0, via the cantools oracle."""
    crc = compute_profile2_crc(payload, DATA_ID_LISTS[frame_id][payload[1] & 0x0F])
    return bytes([crc]) + payload[1:]


payloads8 = st.binary(min_size=8, max_size=8)


def test_crc_of_empty_input_is_init_xor_out():
    assert crc8_h2f(b"") == 0x00


@pytest.mark.parametrize(("hex_data", "expected"), CRC8H2F_VECTORS)
def test_crc8_h2f_known_answers(hex_data, expected):
    data = bytes.fromhex(hex_data)
    assert crc8_h2f(data) == expected
    # Profile 2 appends the data ID last, so the oracle can compute a plain CRC8H2F too.
    assert compute_profile2_crc(b"\x00" + data[:-1], data[-1]) == expected


def test_table_matches_bitwise_definition():
    assert len(CRC8H2F_TABLE) == 256
    for i in range(256):
        assert crc8_h2f(bytes([i])) == _crc8_h2f_bitwise(bytes([i]))


@given(st.binary(max_size=64))
def test_crc8_h2f_matches_bitwise(data):
    assert crc8_h2f(data) == _crc8_h2f_bitwise(data)
    assert crc8_h2f(bytearray(data)) == crc8_h2f(memoryview(data))


@given(st.binary(max_size=32), st.binary(max_size=32))
def test_crc8_h2f_chains_like_autosar(a, b):
    assert crc8_h2f(b, crc8_h2f(a), is_first_call=False) == crc8_h2f(a + b)


@given(st.binary(min_size=2, max_size=16), st.integers(0, 255))
def test_profile2_crc_matches_cantools_any_length(payload, did):
    assert profile2_crc(payload, did) == compute_profile2_crc(payload, did)


@given(payloads8, st.integers(0, 255))
def test_profile2_crc_matches_cantools_8_bytes(payload, did):
    assert profile2_crc(payload, did) == compute_profile2_crc(payload, did)
    assert profile2_crc(bytearray(payload), did) == profile2_crc(memoryview(payload), did)


@given(payloads8, st.integers(0, 255))
def test_profile2_crc_ignores_the_crc_byte(payload, crc_byte):
    assert profile2_crc(bytes([crc_byte]) + payload[1:], 0x42) == profile2_crc(payload, 0x42)


def test_profile2_crc_rejects_short_payload():
    with pytest.raises(ValueError, match="at least 2"):
        profile2_crc(b"\x00", 1)


@pytest.mark.parametrize("frame_id", E2E_IDS)
@given(payload=payloads8)
def test_every_counter_matches_cantools(frame_id, payload):
    for counter in COUNTERS:
        frame = _with_counter(payload, counter)
        did = data_id(frame_id, counter)
        assert profile2_crc(frame, did) == compute_profile2_crc(frame, did)
        sealed = _sealed(frame_id, frame)
        assert check_profile2_crc(sealed, did)
        assert codec.check_e2e(frame_id, sealed)


def test_data_id_lists_are_distinct_and_disjoint():
    assert set(DATA_ID_LISTS) == set(E2E_IDS)
    assert DATA_ID_LISTS[codec.TORQUE_ID] is TORQUE_DATA_IDS
    assert DATA_ID_LISTS[codec.SENSOR1_ID] is SENSOR1_DATA_IDS
    assert DATA_ID_LISTS[codec.SENSOR2_ID] is SENSOR2_DATA_IDS
    seen: set[int] = set()
    for ids in DATA_ID_LISTS.values():
        assert len(ids) == 16
        assert len(set(ids)) == 16
        assert all(0 <= d <= 255 for d in ids)
        assert seen.isdisjoint(ids)
        seen.update(ids)


def test_data_id_lists_avoid_the_blind_deltas():
    for ids in DATA_ID_LISTS.values():
        for counter in COUNTERS:
            for k, blind in enumerate(BLIND_DATA_ID_DELTAS):
                assert ids[counter] ^ ids[counter ^ (1 << k)] != blind


@given(payloads8)
def test_blind_deltas_are_really_blind(payload):
    # Why the lists matter: with these data ID changes a counter flip would go unseen.
    for k, blind in enumerate(BLIND_DATA_ID_DELTAS):
        flipped = _flip(payload, 8 + k)
        assert profile2_crc(flipped, 0x5A ^ blind) == profile2_crc(payload, 0x5A)


def test_data_id_lookup_and_errors():
    assert data_id(codec.TORQUE_ID, 0) == TORQUE_DATA_IDS[0]
    assert data_id(codec.SENSOR2_ID, 15) == SENSOR2_DATA_IDS[15]
    with pytest.raises(ValueError, match="0x300"):
        data_id(codec.STATUS_ID, 0)
    with pytest.raises(ValueError, match="counter"):
        data_id(codec.TORQUE_ID, 16)
    with pytest.raises(ValueError, match="counter"):
        data_id(codec.TORQUE_ID, -1)


def _example_frames(frame_id: int) -> list[bytes]:
    """All-zero, all-ones and full-scale frames, sealed, for every counter."""
    frames = []
    for counter in COUNTERS:
        if frame_id == codec.TORQUE_ID:
            frames.append(codec.encode_torque(counter, 0, 0, False, False, False, 0))
            frames.append(codec.encode_torque(counter, -32768, 32767, True, True, True, 0xFFFF))
        else:
            link = 1 if frame_id == codec.SENSOR1_ID else 2
            frames.append(codec.encode_sensor(link, counter, 0, 0, 0))
            frames.append(codec.encode_sensor(link, counter, 32767, -32768, -1, True))
        frames.append(_sealed(frame_id, _with_counter(b"\xff" * 8, counter)))
    return frames


@pytest.mark.parametrize("frame_id", E2E_IDS)
def test_every_single_bit_flip_is_detected_exhaustive(frame_id):
    for frame in _example_frames(frame_id):
        assert codec.check_e2e(frame_id, frame)
        for bit in range(FRAME_BITS):
            assert not codec.check_e2e(frame_id, _flip(frame, bit)), (frame.hex(), bit)


@pytest.mark.parametrize("frame_id", E2E_IDS)
@given(payload=payloads8, bit=st.integers(0, FRAME_BITS - 1))
def test_single_bit_flip_is_detected(frame_id, payload, bit):
    frame = _sealed(frame_id, payload)
    assert codec.check_e2e(frame_id, frame)
    assert not codec.check_e2e(frame_id, _flip(frame, bit))
    did = DATA_ID_LISTS[frame_id][_flip(frame, bit)[1] & 0x0F]
    assert not check_profile2_crc(_flip(frame, bit), did)


@given(payload=payloads8)
def test_a_frame_never_passes_as_another_message(payload):
    for frame_id in E2E_IDS:
        frame = _sealed(frame_id, payload)
        for other in E2E_IDS:
            assert codec.check_e2e(other, frame) == (other == frame_id)


def test_check_e2e_rejects_wrong_length_and_unprotected_ids():
    frame = codec.encode_sensor(1, 3, 1, 2, 3)
    assert codec.check_e2e(codec.SENSOR1_ID, frame)
    assert codec.check_e2e(codec.SENSOR1_ID, bytearray(frame))
    assert not codec.check_e2e(codec.SENSOR1_ID, frame[:7])
    assert not codec.check_e2e(codec.SENSOR1_ID, frame + b"\x00")
    assert not codec.check_e2e(codec.SENSOR1_ID, b"")
    with pytest.raises(ValueError, match="not E2E protected"):
        codec.check_e2e(codec.STATUS_ID, codec.encode_status(0, 0, 0, 0, 0, 0))
