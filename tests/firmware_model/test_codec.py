"""firmware_model.codec against cantools (``scaling=False``) on dbc/tlfm.dbc: bytes, raw values."""

import numpy as np
import pytest
from cantools.autosar.end_to_end import apply_profile2_crc
from hypothesis import given
from hypothesis import strategies as st

from firmware_model import codec
from firmware_model.e2e_p2 import DATA_ID_LISTS
from rig.wire.dbc import load_dbc

INT16_MIN = -32768
INT16_MAX = 32767
INT16_EDGES = (INT16_MIN, INT16_MIN + 1, -1, 0, 1, INT16_MAX - 1, INT16_MAX)

int16 = st.integers(INT16_MIN, INT16_MAX)
uint16 = st.integers(0, 0xFFFF)
counters = st.integers(0, 15)
links = st.sampled_from((1, 2))

DB = load_dbc()


def cantools_frame(frame_id: int, raw: dict[str, int]) -> bytes:
    """The oracle: cantools' raw encoding plus cantools' profile 2 CRC where E2E applies."""
    data = db_encode(frame_id, raw)
    ids = DATA_ID_LISTS.get(frame_id)
    if ids is not None:
        data = bytes(apply_profile2_crc(data, ids[data[1] & 0x0F]))
    return data


def db_encode(frame_id: int, raw: dict[str, int]) -> bytes:
    return DB.encode_message(frame_id, raw, scaling=False)


def db_decode(frame_id: int, data: bytes) -> dict[str, int]:
    return DB.decode_message(frame_id, data, scaling=False, decode_choices=False)


def sensor_raw(link, counter, th, thd, ph, sat) -> dict[str, int]:
    p = f"SensorLink{link}_"
    return {
        p + "CRC": 0,
        p + "Counter": counter,
        p + "Sat": int(sat),
        p + "Theta": th,
        p + "ThetaDot": thd,
        p + "Phi": ph,
    }


def torque_raw(counter, u1, u2, sat1, sat2, fault, tick) -> dict[str, int]:
    return {
        "TorqueCmd_CRC": 0,
        "TorqueCmd_Counter": counter,
        "TorqueCmd_Sat1": int(sat1),
        "TorqueCmd_Sat2": int(sat2),
        "TorqueCmd_Fault": int(fault),
        "TorqueCmd_U1": u1,
        "TorqueCmd_U2": u2,
        "TorqueCmd_Tick": tick & 0xFFFF,
    }


def status_raw(state, fault_code, rx_ok, rx_rejected, ticks, sat_count) -> dict[str, int]:
    return {
        "FwStatus_State": state,
        "FwStatus_FaultCode": fault_code,
        "FwStatus_RxOk": rx_ok,
        "FwStatus_RxRejected": rx_rejected,
        "FwStatus_Ticks": ticks,
        "FwStatus_SatCount": sat_count,
    }


def control_raw(command, mode, seq) -> dict[str, int]:
    return {"RigControl_Command": command, "RigControl_Mode": mode, "RigControl_Seq": seq}


# -- all-zero frames first ---------------------------------------------------------------


def test_all_zero_frames():
    sensor = codec.encode_sensor(1, 0, 0, 0, 0)
    assert sensor[1:] == bytes(7)
    assert codec.decode_sensor(sensor) == (0, 0, 0, 0, 0)
    torque = codec.encode_torque(0, 0, 0, False, False, False, 0)
    assert torque[1:] == bytes(7)
    assert codec.decode_torque(torque) == (0, 0, 0, 0, 0, 0, 0)
    assert codec.encode_status(0, 0, 0, 0, 0, 0) == bytes(8)
    assert codec.decode_status(bytes(8)) == (0, 0, 0, 0, 0, 0)
    assert codec.encode_control(0, 0, 0) == bytes(8)
    assert codec.decode_control(bytes(8)) == (0, 0, 0)


def test_constants_match_the_dbc():
    names = {
        codec.TORQUE_ID: "TorqueCmd",
        codec.SENSOR1_ID: "SensorLink1",
        codec.SENSOR2_ID: "SensorLink2",
        codec.STATUS_ID: "FwStatus",
        codec.CONTROL_ID: "RigControl",
        codec.PROFILE_ID: "FwProfile",
    }
    for frame_id, name in names.items():
        msg = DB.get_message_by_frame_id(frame_id)
        assert msg.name == name
        assert msg.length == codec.DLC
    assert codec.SENSOR_ID == {1: 0x110, 2: 0x111}
    assert (codec.TORQUE_ID, codec.STATUS_ID, codec.CONTROL_ID) == (0x100, 0x300, 0x010)


@pytest.mark.parametrize(
    ("enum", "signal"),
    [
        (codec.FwState, "FwStatus_State"),
        (codec.FaultCode, "FwStatus_FaultCode"),
        (codec.RigCommand, "RigControl_Command"),
        (codec.RigMode, "RigControl_Mode"),
        (codec.ProfileSection, "FwProfile_Section"),
    ],
)
def test_enums_mirror_the_dbc_value_tables(enum, signal):
    msg = DB.get_message_by_name(signal.split("_")[0])
    choices = msg.get_signal_by_name(signal).choices
    assert {int(k): str(v) for k, v in choices.items()} == {e.value: e.name for e in enum}


# -- round trips and byte-for-byte agreement with cantools -------------------------------


@given(links, counters, int16, int16, int16, st.booleans())
def test_sensor_round_trip_and_cantools(link, counter, th, thd, ph, sat):
    frame = codec.encode_sensor(link, counter, th, thd, ph, sat)
    frame_id = codec.SENSOR_ID[link]
    raw = sensor_raw(link, counter, th, thd, ph, sat)
    assert isinstance(frame, bytes)
    assert frame == cantools_frame(frame_id, raw)
    assert codec.decode_sensor(frame) == (counter, th, thd, ph, int(sat))
    assert db_decode(frame_id, frame) == {**raw, f"SensorLink{link}_CRC": frame[0]}
    assert codec.check_e2e(frame_id, frame)


@given(
    counters,
    int16,
    int16,
    st.booleans(),
    st.booleans(),
    st.booleans(),
    st.integers(-(2**40), 2**40),
)
def test_torque_round_trip_and_cantools(counter, u1, u2, sat1, sat2, fault, tick):
    frame = codec.encode_torque(counter, u1, u2, sat1, sat2, fault, tick)
    raw = torque_raw(counter, u1, u2, sat1, sat2, fault, tick)
    assert frame == cantools_frame(codec.TORQUE_ID, raw)
    expected = (counter, u1, u2, int(sat1), int(sat2), int(fault), tick & 0xFFFF)
    assert codec.decode_torque(frame) == expected
    assert db_decode(codec.TORQUE_ID, frame) == {**raw, "TorqueCmd_CRC": frame[0]}
    assert codec.check_e2e(codec.TORQUE_ID, frame)


@given(
    st.sampled_from(codec.FwState),
    st.sampled_from(codec.FaultCode),
    uint16,
    uint16,
    uint16,
    st.integers(0, 255),
)
def test_status_round_trip_and_cantools(state, fault_code, rx_ok, rx_rejected, ticks, sat_count):
    fields = (state, fault_code, rx_ok, rx_rejected, ticks, sat_count)
    frame = codec.encode_status(*fields)
    raw = status_raw(*fields)
    assert frame == cantools_frame(codec.STATUS_ID, raw)
    assert codec.decode_status(frame) == fields
    assert db_decode(codec.STATUS_ID, frame) == raw


@given(st.sampled_from(codec.RigCommand), st.sampled_from(codec.RigMode), uint16)
def test_control_round_trip_and_cantools(command, mode, seq):
    frame = codec.encode_control(command, mode, seq)
    raw = control_raw(command, mode, seq)
    assert frame == cantools_frame(codec.CONTROL_ID, raw)
    assert codec.decode_control(frame) == (command, mode, seq)
    assert db_decode(codec.CONTROL_ID, frame) == raw


def profile_raw(section, samples, minimum, mean_x16, maximum) -> dict[str, int]:
    name = codec.ProfileSection(section).name.capitalize()
    return {
        "FwProfile_Section": section,
        "FwProfile_Samples": samples,
        f"FwProfile_{name}Min": minimum,
        f"FwProfile_{name}Mean": mean_x16,
        f"FwProfile_{name}Max": maximum,
    }


@given(st.sampled_from(codec.ProfileSection), st.integers(0, 255), uint16, uint16, uint16)
def test_profile_round_trip_and_cantools(section, samples, minimum, mean_x16, maximum):
    fields = (section, samples, minimum, mean_x16, maximum)
    frame = codec.encode_profile(*fields)
    raw = profile_raw(*fields)
    assert frame == cantools_frame(codec.PROFILE_ID, raw)
    assert codec.decode_profile(frame) == fields
    assert db_decode(codec.PROFILE_ID, frame) == raw


def test_profile_out_of_range_names_the_field():
    with pytest.raises(ValueError, match=r"section must be in 0\.\.1, got 2"):
        codec.encode_profile(2, 0, 0, 0, 0)
    with pytest.raises(ValueError, match=r"samples must be in 0\.\.255, got 256"):
        codec.encode_profile(0, 256, 0, 0, 0)
    with pytest.raises(ValueError, match=r"mean_x16 must be in 0\.\.65535, got 65536"):
        codec.encode_profile(1, 0, 0, 65536, 0)
    with pytest.raises(ValueError, match="profile frame must be 8 bytes, got 7"):
        codec.decode_profile(bytes(7))


@given(st.binary(min_size=8, max_size=8))
def test_decoders_agree_with_cantools_on_any_bytes(data):
    counter, th, thd, ph, sat = codec.decode_sensor(data)
    got = db_decode(codec.SENSOR1_ID, data)
    assert (counter, th, thd, ph, sat) == (
        got["SensorLink1_Counter"],
        got["SensorLink1_Theta"],
        got["SensorLink1_ThetaDot"],
        got["SensorLink1_Phi"],
        got["SensorLink1_Sat"],
    )
    got = db_decode(codec.TORQUE_ID, data)
    assert codec.decode_torque(data) == tuple(
        got[f"TorqueCmd_{s}"] for s in ("Counter", "U1", "U2", "Sat1", "Sat2", "Fault", "Tick")
    )
    got = db_decode(codec.STATUS_ID, data)
    assert codec.decode_status(data) == tuple(got.values())
    got = db_decode(codec.CONTROL_ID, data)
    assert codec.decode_control(data) == tuple(got.values())


@pytest.mark.parametrize("value", INT16_EDGES)
@pytest.mark.parametrize("field", range(3))
def test_sensor_int16_edges(field, value):
    values = [0, 0, 0]
    values[field] = value
    for link in (1, 2):
        frame = codec.encode_sensor(link, 15, *values, sat=True)
        assert frame == cantools_frame(codec.SENSOR_ID[link], sensor_raw(link, 15, *values, True))
        assert codec.decode_sensor(frame) == (15, *values, 1)


@pytest.mark.parametrize("value", INT16_EDGES)
def test_torque_int16_edges(value):
    for u1, u2 in ((value, 0), (0, value), (value, value)):
        frame = codec.encode_torque(15, u1, u2, True, False, True, 0xFFFF)
        raw = torque_raw(15, u1, u2, True, False, True, 0xFFFF)
        assert frame == cantools_frame(codec.TORQUE_ID, raw)
        assert codec.decode_torque(frame) == (15, u1, u2, 1, 0, 1, 0xFFFF)


def test_reserved_bits_are_sent_as_zero_and_ignored_on_receive():
    torque = codec.encode_torque(15, -1, -1, True, True, True, 0xFFFF)
    assert torque[1] == 0x7F  # bit 15 reserved
    sensor = codec.encode_sensor(2, 15, -1, -1, -1, True)
    assert sensor[1] == 0x1F  # bits 13..15 reserved
    assert codec.encode_control(3, 1, 0xFFFF)[4:] == bytes(4)
    assert codec.decode_sensor(b"\x00\xff" + bytes(6))[::4] == (15, 1)
    assert codec.decode_torque(b"\x00\xff" + bytes(6))[3:6] == (1, 1, 1)


def test_torque_tick_is_masked_to_16_bits():
    assert codec.decode_torque(codec.encode_torque(0, 0, 0, 0, 0, 0, 0x12345))[6] == 0x2345
    assert codec.decode_torque(codec.encode_torque(0, 0, 0, 0, 0, 0, -1))[6] == 0xFFFF


def test_decoders_accept_bytearray_and_memoryview():
    frame = codec.encode_sensor(1, 7, -5, 6, -7, True)
    expected = codec.decode_sensor(frame)
    assert codec.decode_sensor(bytearray(frame)) == expected
    assert codec.decode_sensor(memoryview(frame)) == expected


def test_encoders_accept_numpy_integers():
    # The plant quantises with numpy; its int64 values must encode unchanged.
    th, thd, ph = np.array([-32768, 1, 32767], dtype=np.int64)
    frame = codec.encode_sensor(1, np.int64(3), th, thd, ph, np.bool_(True))
    assert frame == codec.encode_sensor(1, 3, -32768, 1, 32767, True)


# -- rejection of bad input --------------------------------------------------------------

OUT_OF_RANGE = [
    ("sensor counter 16", lambda: codec.encode_sensor(1, 16, 0, 0, 0), "counter"),
    ("sensor counter -1", lambda: codec.encode_sensor(1, -1, 0, 0, 0), "counter"),
    ("th 40000", lambda: codec.encode_sensor(1, 0, 40000, 0, 0), "th"),
    ("th -32769", lambda: codec.encode_sensor(2, 0, -32769, 0, 0), "th"),
    ("thd 32768", lambda: codec.encode_sensor(1, 0, 0, 32768, 0), "thd"),
    ("ph -40000", lambda: codec.encode_sensor(1, 0, 0, 0, -40000), "ph"),
    ("link 0", lambda: codec.encode_sensor(0, 0, 0, 0, 0), "link"),
    ("link 3", lambda: codec.encode_sensor(3, 0, 0, 0, 0), "link"),
    ("torque counter 16", lambda: codec.encode_torque(16, 0, 0, 0, 0, 0, 0), "counter"),
    ("u1 32768", lambda: codec.encode_torque(0, 32768, 0, 0, 0, 0, 0), "u1"),
    ("u2 -32769", lambda: codec.encode_torque(0, 0, -32769, 0, 0, 0, 0), "u2"),
    ("state 3", lambda: codec.encode_status(3, 0, 0, 0, 0, 0), "state"),
    ("state -1", lambda: codec.encode_status(-1, 0, 0, 0, 0, 0), "state"),
    ("fault_code 6", lambda: codec.encode_status(0, 6, 0, 0, 0, 0), "fault_code"),
    ("rx_ok 65536", lambda: codec.encode_status(0, 0, 65536, 0, 0, 0), "rx_ok"),
    ("rx_rejected -1", lambda: codec.encode_status(0, 0, 0, -1, 0, 0), "rx_rejected"),
    ("ticks 65536", lambda: codec.encode_status(0, 0, 0, 0, 65536, 0), "ticks"),
    ("sat_count 256", lambda: codec.encode_status(0, 0, 0, 0, 0, 256), "sat_count"),
    ("command 4", lambda: codec.encode_control(4, 0, 0), "command"),
    ("mode 2", lambda: codec.encode_control(0, 2, 0), "mode"),
    ("seq 65536", lambda: codec.encode_control(0, 0, 65536), "seq"),
]


@pytest.mark.parametrize(("case", "call", "field"), OUT_OF_RANGE, ids=[c[0] for c in OUT_OF_RANGE])
def test_out_of_range_raises_one_line_value_error(case, call, field):
    with pytest.raises(ValueError, match=rf"^{field} must be") as info:
        call()
    assert "\n" not in str(info.value)


def test_cantools_rejects_the_same_enum_values():
    # Encoders accept exactly the DBC [min|max]; cantools (strict) agrees.
    for raw in (status_raw(3, 0, 0, 0, 0, 0), status_raw(0, 6, 0, 0, 0, 0)):
        with pytest.raises(Exception, match="Expected signal"):
            db_encode(codec.STATUS_ID, raw)
    with pytest.raises(Exception, match="Expected signal"):
        db_encode(codec.CONTROL_ID, control_raw(4, 0, 0))


def test_non_integer_raises_type_error():
    with pytest.raises(TypeError, match="th must be an integer"):
        codec.encode_sensor(1, 0, 1.5, 0, 0)
    with pytest.raises(TypeError, match="u2 must be an integer"):
        codec.encode_torque(0, 0, 0.25, 0, 0, 0, 0)


@pytest.mark.parametrize(
    "decode",
    [codec.decode_sensor, codec.decode_torque, codec.decode_status, codec.decode_control],
)
@pytest.mark.parametrize("length", [0, 7, 9])
def test_decoders_reject_wrong_length(decode, length):
    with pytest.raises(ValueError, match=f"must be 8 bytes, got {length}"):
        decode(bytes(length))
