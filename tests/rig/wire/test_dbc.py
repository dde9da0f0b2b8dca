"""dbc/tlfm.dbc agrees with firmware_model.formats and .codec; check_dbc catches drift."""

import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_model import codec, e2e_p2, formats
from firmware_model.e2e_p2 import DATA_ID_LISTS
from firmware_model.supervisor import MAX_DELTA_COUNTER
from rig.wire.dbc import (
    DBC_PATH,
    E2E_ATTRIBUTES,
    EXPECTED_MESSAGES,
    DbcError,
    check_dbc,
    load_dbc,
)
from tests.rig.wire.dbc_tables import FLAG_TABLES

DB = load_dbc()
DBC_TEXT = DBC_PATH.read_text(encoding="cp1252")  # cantools' default DBC encoding

# Q15 signal -> its firmware format, and the DBC spelling of the unit.
Q15_SIGNALS = {
    **{
        f"SensorLink{n}_{name}": fmt
        for n in (1, 2)
        for name, fmt in (
            ("Theta", formats.SIGNALS["theta"]),
            ("ThetaDot", formats.SIGNALS["theta_dot"]),
            ("Phi", formats.SIGNALS["phi"]),
        )
    },
    "TorqueCmd_U1": formats.SIGNALS["torque"],
    "TorqueCmd_U2": formats.SIGNALS["torque"],
}
DBC_UNIT = {"rad": "rad", "rad/s": "rad/s", "N m": "N.m"}

# name: (ID, sender, receivers, cycle ms or None for event-driven)
MESSAGES = {
    "TorqueCmd": (0x100, "FW", {"PLANT"}, 1),
    "SensorLink1": (0x110, "PLANT", {"FW"}, 1),
    "SensorLink2": (0x111, "PLANT", {"FW"}, 1),
    "FwStatus": (0x300, "FW", {"RIG"}, 100),
    "RigControl": (0x010, "RIG", {"PLANT", "FW"}, None),
    "FwProfile": (0x301, "FW", {"RIG"}, None),  # on event: two frames after each FwStatus
    "XcpCmd": (0x700, "RIG", {"FW"}, None),  # XCP: on event, above every control frame
    "XcpRes": (0x701, "FW", {"RIG"}, None),
    **{f"XcpDaq{i}": (0x702 + i, "FW", {"RIG"}, None) for i in range(4)},
}


def _signal(name: str):
    return DB.get_message_by_name(name.split("_")[0]).get_signal_by_name(name)


def _write(tmp_path, text: str):
    path = tmp_path / "modified.dbc"
    path.write_text(text, encoding="cp1252")
    return path


def _mutated(tmp_path, old: str, new: str):
    assert DBC_TEXT.count(old) == 1, old
    return load_dbc(_write(tmp_path, DBC_TEXT.replace(old, new)))


def _without_message(frame_id: int, name: str) -> str:
    """The DBC text with message ``name`` and every line that refers to it removed."""
    out, in_block = [], False
    for line in DBC_TEXT.splitlines():
        if line.startswith(f"BO_ {frame_id} "):
            in_block = True
            continue
        if in_block and line.startswith(" SG_"):
            continue
        in_block = False
        if re.search(rf"\b(BO_|SG_) {frame_id}\b|^VAL_ {frame_id}\b", line):
            continue
        out.append(line)
    text = "\n".join(out)
    assert name not in text
    return text


def test_bundled_dbc_passes_check():
    check_dbc(DB)


def test_dbc_path_is_absolute_and_works_from_any_cwd(tmp_path, monkeypatch):
    assert DBC_PATH.is_absolute()
    assert DBC_PATH.is_file()
    monkeypatch.chdir(tmp_path)
    check_dbc(load_dbc())


@pytest.mark.parametrize("name", sorted(Q15_SIGNALS))
def test_q15_signals_match_firmware_formats(name):
    fmt = Q15_SIGNALS[name]
    sig = _signal(name)
    assert sig.scale == fmt.full_scale / 32768 == fmt.lsb  # exact: both are powers of two
    assert sig.offset == 0
    assert sig.length == 16
    assert sig.is_signed
    assert not sig.is_float
    assert sig.byte_order == "little_endian"
    assert sig.minimum == formats.Q15_MIN * fmt.lsb == -fmt.full_scale
    assert sig.maximum == formats.Q15_MAX * fmt.lsb
    assert sig.unit == DBC_UNIT[fmt.unit]


def test_q15_lsbs_are_the_documented_powers_of_two():
    assert _signal("SensorLink1_Theta").scale == 2**-13 == 0.0001220703125
    assert _signal("SensorLink1_ThetaDot").scale == 2**-13
    assert _signal("SensorLink1_Phi").scale == 2**-18 == 0.000003814697265625
    assert _signal("TorqueCmd_U1").scale == 2**-15 == 0.000030517578125


@pytest.mark.parametrize("name", sorted(MESSAGES))
def test_messages_ids_nodes_and_cycle_times(name):
    frame_id, sender, receivers, cycle_ms = MESSAGES[name]
    msg = DB.get_message_by_name(name)
    assert msg.frame_id == frame_id
    assert not msg.is_extended_frame
    assert not msg.is_fd
    assert msg.length == codec.DLC
    assert msg.senders == [sender]
    assert msg.receivers == receivers
    assert msg.cycle_time == cycle_ms
    assert msg.send_type == ("OnEvent" if cycle_ms is None else "Cyclic")


def test_nodes():
    assert [node.name for node in DB.nodes] == ["PLANT", "FW", "RIG"]
    assert all(node.comment for node in DB.nodes)


def test_torque_wins_arbitration_over_the_sensors():
    torque = DB.get_message_by_name("TorqueCmd").frame_id
    assert torque < DB.get_message_by_name("SensorLink1").frame_id
    assert torque < DB.get_message_by_name("SensorLink2").frame_id


def test_every_message_and_signal_is_commented():
    for msg in DB.messages:
        assert msg.comment, msg.name
        for sig in msg.signals:
            assert sig.comment, sig.name


def test_all_messages_and_signals_are_expected_exactly():
    # check_dbc tolerates extras in user DBCs; the bundled one has none.
    assert {m.name for m in DB.messages} == set(EXPECTED_MESSAGES)
    for name, spec in EXPECTED_MESSAGES.items():
        msg = DB.get_message_by_name(name)
        assert [s.name for s in msg.signals] == [s.name for s in spec.signals]


def test_e2e_data_id_lists_in_the_dbc_match_rig_e2e():
    for frame_id, ids in DATA_ID_LISTS.items():
        attr = DB.get_message_by_frame_id(frame_id).dbc.attributes["E2EDataIDList"]
        assert tuple(int(item, 16) for item in attr.value.split(",")) == ids


def test_bus_is_named_with_its_baudrate():
    assert DB.buses[0].baudrate == 1_000_000


# -- check_dbc and load_dbc reject bad DBCs ----------------------------------------------


def _assert_one_line(exc: pytest.ExceptionInfo, *words: str):
    text = str(exc.value)
    assert "\n" not in text
    for word in words:
        assert word in text, text


def test_check_dbc_rejects_missing_message(tmp_path):
    db = load_dbc(_write(tmp_path, _without_message(0x111, "SensorLink2")))
    with pytest.raises(DbcError) as exc:
        check_dbc(db)
    _assert_one_line(exc, "SensorLink2", "missing", "add")


def test_check_dbc_rejects_wrong_factor(tmp_path):
    line = ' SG_ SensorLink1_Theta : 16|16@1- (0.0001220703125,0) [-4|3.9998779296875] "rad" FW'
    db = _mutated(tmp_path, line, line.replace("(0.0001220703125,0)", "(0.0001,0)"))
    with pytest.raises(DbcError) as exc:
        check_dbc(db)
    _assert_one_line(exc, "SensorLink1_Theta", "factor", "0.0001220703125", "theta")


MUTATIONS = [
    # (case, old text, new text, words in the error)
    (
        "unsigned Q15",
        "SensorLink2_Phi : 48|16@1- (",
        "SensorLink2_Phi : 48|16@1+ (",
        ("SensorLink2_Phi", "signed"),
    ),
    (
        "8-bit Q15",
        "TorqueCmd_U2 : 32|16@1-",
        "TorqueCmd_U2 : 32|8@1-",
        ("TorqueCmd_U2", "32|8"),
    ),
    (
        "moved counter",
        "TorqueCmd_Counter : 8|4@1+",
        "TorqueCmd_Counter : 9|3@1+",
        ("TorqueCmd_Counter", "layout"),
    ),
    (
        "big-endian Q15",
        "SensorLink1_ThetaDot : 32|16@1-",
        "SensorLink1_ThetaDot : 39|16@0-",
        ("SensorLink1_ThetaDot", "little-endian"),
    ),
    (
        "wrong max",
        '[-1|0.999969482421875] "N.m" PLANT\n SG_ TorqueCmd_U2',
        '[-1|1] "N.m" PLANT\n SG_ TorqueCmd_U2',
        ("TorqueCmd_U1", "max"),
    ),
    (
        "offset",
        "SensorLink2_Theta : 16|16@1- (0.0001220703125,0)",
        "SensorLink2_Theta : 16|16@1- (0.0001220703125,0.5)",
        ("SensorLink2_Theta", "offset"),
    ),
    ("wrong DLC", "BO_ 16 RigControl: 8 RIG", "BO_ 16 RigControl: 4 RIG", ("RigControl", "DLC")),
    (
        "missing signal",
        ' SG_ FwStatus_SatCount : 56|8@1+ (1,0) [0|255] "" RIG\n',
        "",
        ("FwStatus_SatCount", "missing"),
    ),
    (
        "data ID list",
        '"0x01,0x10,0x23',
        '"0x00,0x10,0x23',
        ("TorqueCmd", "E2EDataIDList"),
    ),
    (
        "CRC polynomial",
        'BA_ "E2ECRCPolynomial" BO_ 272 47;',
        'BA_ "E2ECRCPolynomial" BO_ 272 29;',
        ("SensorLink1", "E2ECRCPolynomial", "29", "47", "e2e_p2"),
    ),
    (
        "counter length",
        'BA_ "E2ECounterLength" BO_ 273 4;',
        'BA_ "E2ECounterLength" BO_ 273 8;',
        ("SensorLink2", "E2ECounterLength", "4"),
    ),
    (
        "max delta counter left to its default",
        'BA_ "E2EMaxDeltaCounter" BO_ 256 7;\n',
        "",
        ("TorqueCmd", "E2EMaxDeltaCounter", "0", "7", "supervisor"),
    ),
    (
        "unprotected frame marked P02",
        'BA_ "GenMsgCycleTime" BO_ 768 100;',
        'BA_ "GenMsgCycleTime" BO_ 768 100;\nBA_ "E2EProfile" BO_ 768 1;',
        ("FwStatus", "E2EProfile", "P02", "NONE"),
    ),
    (
        "profile of a protected frame",
        'BA_ "E2EProfile" BO_ 256 1;',
        'BA_ "E2EProfile" BO_ 256 0;',
        ("TorqueCmd", "E2EProfile", "NONE", "P02"),
    ),
]


@pytest.mark.parametrize(("case", "old", "new", "words"), MUTATIONS, ids=[m[0] for m in MUTATIONS])
def test_check_dbc_rejects_drift(tmp_path, case, old, new, words):
    db = _mutated(tmp_path, old, new)
    with pytest.raises(DbcError) as exc:
        check_dbc(db)
    _assert_one_line(exc, *words)


def test_check_dbc_rejects_wrong_id(tmp_path):
    # Renumber FwStatus everywhere it is referred to (BO_, CM_, BA_, VAL_).
    text, count = re.subn(r"\b768\b", "769", DBC_TEXT)
    assert count > 5
    with pytest.raises(DbcError) as exc:
        check_dbc(load_dbc(_write(tmp_path, text)))
    _assert_one_line(exc, "FwStatus", "0x301", "0x300")


def test_check_dbc_accepts_rounded_min_max_and_extra_signals(tmp_path):
    text = DBC_TEXT.replace("[-4|3.9998779296875]", "[-4|3.99988]").replace(
        ' SG_ RigControl_Seq : 16|16@1+ (1,0) [0|65535] "" PLANT,FW',
        ' SG_ RigControl_Seq : 16|16@1+ (1,0) [0|65535] "" PLANT,FW\n'
        ' SG_ RigControl_Spare : 32|8@1+ (1,0) [0|255] "" PLANT',
    )
    check_dbc(load_dbc(_write(tmp_path, text)))


def test_dbc_error_is_a_value_error():
    assert issubclass(DbcError, ValueError)


def test_load_dbc_rejects_missing_file(tmp_path):
    with pytest.raises(DbcError) as exc:
        load_dbc(tmp_path / "nope.dbc")
    _assert_one_line(exc, "not found", "nope.dbc")


def test_load_dbc_rejects_a_directory(tmp_path):
    with pytest.raises(DbcError) as exc:
        load_dbc(tmp_path)
    _assert_one_line(exc, "not a file")


@pytest.mark.parametrize(
    "content",
    [
        b"",
        b"hello world\n",
        bytes(range(256)) * 2,
        DBC_TEXT.replace("RigControl_Mode : 8|8", "RigControl_Mode : 4|8").encode(),
    ],
    ids=["empty", "text", "binary", "overlapping-signals"],
)
def test_load_dbc_rejects_unparsable_file(tmp_path, content):
    path = tmp_path / "bad.dbc"
    path.write_bytes(content)
    with pytest.raises(DbcError) as exc:
        load_dbc(path)
    _assert_one_line(exc, "cannot parse DBC", "bad.dbc")


def test_profile_is_multiplexed_by_section():
    msg = DB.get_message_by_name("FwProfile")
    mux = {s.name: s.multiplexer_ids for s in msg.signals}
    assert msg.get_signal_by_name("FwProfile_Section").is_multiplexer
    assert mux["FwProfile_Section"] is None and mux["FwProfile_Samples"] is None
    for field in ("Min", "Mean", "Max"):
        assert mux[f"FwProfile_Step{field}"] == [codec.ProfileSection.STEP]
        assert mux[f"FwProfile_Frame{field}"] == [codec.ProfileSection.FRAME]


def test_check_dbc_accepts_a_dbc_without_e2e_attributes(tmp_path):
    # A user's DBC need not carry them; only the ones it defines are checked.
    lines = [line for line in DBC_TEXT.splitlines() if not re.match(r'BA_\w* +(BO_ +)?"E2E', line)]
    text = "\n".join(lines)
    assert not re.search(r'^BA_.*"E2E', text, flags=re.M)
    check_dbc(load_dbc(_write(tmp_path, text)))


# -- value tables, start values and E2E attributes ---------------------------------------


@pytest.mark.parametrize("name", sorted(FLAG_TABLES))
def test_flag_signals_have_value_tables(name):
    sig = _signal(name)
    assert sig.length == 1
    assert {int(k): str(v) for k, v in sig.choices.items()} == FLAG_TABLES[name]


def test_every_signal_has_a_raw_start_value_in_range():
    for msg in DB.messages:
        for sig in msg.signals:
            span = 1 << sig.length
            lo, hi = (-span // 2, span // 2 - 1) if sig.is_signed else (0, span - 1)
            assert sig.raw_initial is not None, sig.name
            assert lo <= sig.raw_initial <= hi, sig.name


def _start_frame(name: str) -> bytes:
    """The frame cantools packs from the DBC's start values."""
    msg = DB.get_message_by_name(name)
    return msg.encode({s.name: s.raw_initial for s in msg.signals}, scaling=False)


def test_sensor_start_values_are_the_plants_first_frames():
    from rig.hil.plant_node import PlantNode
    from rig.plant.simulator import PlantSim

    (id1, frame1), (id2, frame2) = PlantNode(PlantSim()).sensor_frames()  # tick 0
    assert (id1, id2) == (codec.SENSOR1_ID, codec.SENSOR2_ID)
    assert _start_frame("SensorLink1") == frame1
    assert _start_frame("SensorLink2") == frame2
    assert _signal("SensorLink1_ThetaDot").raw_initial == 819  # 0.1 rad/s in 2**-13 rad/s


def test_torque_and_status_start_values_are_the_firmwares_state_before_its_first_tick():
    from firmware_model.fw_node import FirmwareNode
    from firmware_model.params import PAPER_PARAMS
    from firmware_model.smc_q15 import smc_init_q15
    from firmware_model.supervisor import fw_status

    node = FirmwareNode(smc_init_q15(PAPER_PARAMS))
    fw, out = node.fw, node.last
    torque = codec.encode_torque(
        fw.tx_counter, out.u1, out.u2, bool(out.sat1), bool(out.sat2), bool(out.fault), fw.seq
    )
    st = fw_status(fw)
    status = codec.encode_status(
        st.state, st.fault_code, st.rx_ok, st.rx_rejected, st.ticks, st.sat_count
    )
    assert _start_frame("TorqueCmd") == torque
    assert _start_frame("FwStatus") == status
    assert _signal("FwStatus_State").initial == "INIT"


def test_start_frames_pass_the_e2e_check():
    for frame_id in DATA_ID_LISTS:
        assert codec.check_e2e(frame_id, _start_frame(DB.get_message_by_frame_id(frame_id).name))


def test_rig_control_and_profile_start_at_zero():
    for name in ("RigControl", "FwProfile"):
        assert {s.raw_initial for s in DB.get_message_by_name(name).signals} == {0}


def _attr(msg_name: str, name: str):
    """A message attribute as a DBC tool resolves it: the message's value, else the default,
    an ENUM by its name."""
    definition = DB.dbc.attribute_definitions[name]
    attr = DB.get_message_by_name(msg_name).dbc.attributes.get(name)
    value = definition.default_value if attr is None else attr.value
    return definition.choices[value] if definition.type_name == "ENUM" and attr else value


@pytest.mark.parametrize("frame_id", sorted(DATA_ID_LISTS))
def test_protected_frames_carry_every_e2e_attribute(frame_id):
    name = DB.get_message_by_frame_id(frame_id).name
    attrs = DB.get_message_by_frame_id(frame_id).dbc.attributes
    assert set(E2E_ATTRIBUTES) <= set(attrs), name  # set on the message, not by default
    assert {key: _attr(name, key) for key in E2E_ATTRIBUTES} == E2E_ATTRIBUTES


def test_unprotected_frames_say_no_e2e():
    for msg in DB.messages:
        if msg.frame_id not in DATA_ID_LISTS:
            assert _attr(msg.name, "E2EProfile") == "NONE", msg.name
            assert _attr(msg.name, "E2EDataIDList") == "", msg.name


def test_e2e_attributes_name_the_firmwares_constants():
    assert E2E_ATTRIBUTES["E2ECRCPolynomial"] == e2e_p2.CRC8H2F_POLY == 0x2F
    assert E2E_ATTRIBUTES["E2ECRCInit"] == e2e_p2.CRC8H2F_INIT == 0xFF
    assert E2E_ATTRIBUTES["E2ECRCXorOut"] == e2e_p2.CRC8H2F_XOR_OUT == 0xFF
    assert E2E_ATTRIBUTES["E2EMaxDeltaCounter"] == MAX_DELTA_COUNTER == 7
    assert E2E_ATTRIBUTES["E2EDataLength"] == 8 * codec.DLC


def _crc_from_the_dbc(msg_name: str, data: bytes) -> int:
    """Profile 2's CRC computed bit by bit from the DBC's attributes alone."""
    poly, crc = _attr(msg_name, "E2ECRCPolynomial"), _attr(msg_name, "E2ECRCInit")
    crc_byte = _attr(msg_name, "E2ECRCOffset") // 8
    shift, bits = _attr(msg_name, "E2ECounterOffset"), _attr(msg_name, "E2ECounterLength")
    counter = (int.from_bytes(data, "little") >> shift) & ((1 << bits) - 1)
    ids = [int(x, 16) for x in _attr(msg_name, "E2EDataIDList").split(",")]
    covered = data[: _attr(msg_name, "E2EDataLength") // 8]
    for byte in [b for i, b in enumerate(covered) if i != crc_byte] + [ids[counter]]:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ _attr(msg_name, "E2ECRCXorOut")


@given(
    st.sampled_from((1, 2)),
    st.integers(0, 15),
    st.integers(-32768, 32767),
    st.integers(-32768, 32767),
    st.booleans(),
    st.integers(0, 0xFFFF),
)
def test_the_dbcs_e2e_attributes_reproduce_the_firmwares_crc(link, counter, a, b, flag, tick):
    sensor = codec.encode_sensor(link, counter, a, b, a ^ b, flag)
    assert _crc_from_the_dbc(f"SensorLink{link}", sensor) == sensor[0]
    torque = codec.encode_torque(counter, a, b, flag, not flag, flag, tick)
    assert _crc_from_the_dbc("TorqueCmd", torque) == torque[0]
