"""dbc/tlfm.dbc agrees with firmware_model.formats and .codec; check_dbc catches drift."""

import re

import pytest

from firmware_model import codec, formats
from firmware_model.e2e_p2 import DATA_ID_LISTS
from rig.wire.dbc import DBC_PATH, EXPECTED_MESSAGES, DbcError, check_dbc, load_dbc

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
