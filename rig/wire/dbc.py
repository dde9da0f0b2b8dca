"""Load the wire contract ``dbc/tlfm.dbc`` and check a DBC against the codec.

`firmware_model.codec` hard-codes the frame layouts and `firmware_model.formats` the Q15
scales; the DBC repeats both for tools (cantools, bus monitors). `check_dbc`
is run on a user-supplied ``--dbc`` at rig start-up so that a DBC that
disagrees with the firmware fails loudly instead of mis-scaling a log. The
DBC's E2E attributes (``E2EDataIDList``, ``E2EProfile`` and the profile's
parameters, `E2E_ATTRIBUTES`) are checked against `firmware_model.e2e_p2` and
the codec's layout the same way, so the DBC cannot drift from what the firmware
computes. The firmware itself never parses the DBC.
"""

__all__ = [
    "DBC_PATH",
    "E2E_ATTRIBUTES",
    "EXPECTED_MESSAGES",
    "DbcError",
    "MessageSpec",
    "SignalSpec",
    "check_dbc",
    "load_dbc",
]

import os
import re
from pathlib import Path
from typing import NamedTuple

import cantools
from cantools.database.can import Database, Message, Signal

from firmware_model.codec import (
    CONTROL_ID,
    DLC,
    PROFILE_ID,
    SENSOR1_ID,
    SENSOR2_ID,
    STATUS_ID,
    TORQUE_ID,
    ProfileSection,
)
from firmware_model.e2e_p2 import CRC8H2F_INIT, CRC8H2F_POLY, CRC8H2F_XOR_OUT, DATA_ID_LISTS
from firmware_model.formats import Q15_MAX, Q15_MIN, SIGNALS, SignalFormat
from firmware_model.supervisor import MAX_DELTA_COUNTER
from firmware_model.xcp_map import XCP_CMD_ID, XCP_DAQ_IDS, XCP_RES_ID

# rig/ sits beside dbc/ in the source tree (editable install or checkout).
DBC_PATH: Path = Path(__file__).resolve().parents[2] / "dbc" / "tlfm.dbc"


class DbcError(ValueError):
    """A DBC file is missing, unparsable or disagrees with the codec and formats."""


class SignalSpec(NamedTuple):
    """Expected layout of one signal (Intel byte order, offset 0)."""

    name: str
    start: int  # start bit, DBC little-endian numbering
    length: int  # bits
    signed: bool
    scale: float  # DBC factor: FS / 32768 for Q15 signals, 1 for integers
    minimum: float  # physical value of the lowest raw value
    maximum: float  # physical value of the highest raw value
    source: str  # where the expectation comes from, for error messages


class MessageSpec(NamedTuple):
    """Expected frame: ID, signals and DLC."""

    frame_id: int
    signals: tuple[SignalSpec, ...]
    length: int = DLC  # every frame of the contract is classic CAN, 8 bytes


def _q15(name: str, start: int, fmt: SignalFormat) -> SignalSpec:
    # Raw range -32768..32767 maps to -FS..FS - LSB.
    source = f"firmware_model.formats {fmt.name}: FS {fmt.full_scale:g} {fmt.unit} / 32768"
    return SignalSpec(name, start, 16, True, fmt.lsb, Q15_MIN * fmt.lsb, Q15_MAX * fmt.lsb, source)


def _uint(name: str, start: int, length: int, maximum: int | None = None) -> SignalSpec:
    top = (1 << length) - 1 if maximum is None else maximum
    return SignalSpec(name, start, length, False, 1, 0, top, "firmware_model.codec layout")


def _mean_x16(name: str, start: int) -> SignalSpec:
    # A 16-bit unsigned mean in 1/16 count.
    return SignalSpec(name, start, 16, False, 1 / 16, 0, 65535 / 16, "firmware_model.codec layout")


# Profile 2's header in every protected frame: CRC in byte 0, alive counter in bits 8..11.
_CRC_START, _CRC_BITS = 0, 8
_COUNTER_START, _COUNTER_BITS = 8, 4


def _e2e_header(prefix: str) -> tuple[SignalSpec, ...]:
    return (
        _uint(f"{prefix}_CRC", _CRC_START, _CRC_BITS),
        _uint(f"{prefix}_Counter", _COUNTER_START, _COUNTER_BITS),
    )


def _sensor(prefix: str) -> tuple[SignalSpec, ...]:
    return (
        *_e2e_header(prefix),
        _uint(f"{prefix}_Sat", 12, 1),
        _q15(f"{prefix}_Theta", 16, SIGNALS["theta"]),
        _q15(f"{prefix}_ThetaDot", 32, SIGNALS["theta_dot"]),
        _q15(f"{prefix}_Phi", 48, SIGNALS["phi"]),
    )


def _profile_stats() -> tuple[SignalSpec, ...]:
    """FwProfile's statistics: each once per Section (multiplexed), at the same bits."""
    sections = [s.name.capitalize() for s in ProfileSection]  # Step, Frame
    return (
        *(_uint(f"FwProfile_{s}Min", 16, 16) for s in sections),
        *(_mean_x16(f"FwProfile_{s}Mean", 32) for s in sections),
        *(_uint(f"FwProfile_{s}Max", 48, 16) for s in sections),
    )


def _xcp(prefix: str) -> tuple[SignalSpec, ...]:
    return (
        SignalSpec(f"{prefix}_Pid", 0, 8, False, 1, 0, 255, "firmware_model.xcp_map"),
        SignalSpec(f"{prefix}_Data", 8, 56, False, 1, 0, (1 << 56) - 1, "firmware_model.xcp_map"),
    )


EXPECTED_MESSAGES: dict[str, MessageSpec] = {
    "TorqueCmd": MessageSpec(
        TORQUE_ID,
        (
            *_e2e_header("TorqueCmd"),
            _uint("TorqueCmd_Sat1", 12, 1),
            _uint("TorqueCmd_Sat2", 13, 1),
            _uint("TorqueCmd_Fault", 14, 1),
            _q15("TorqueCmd_U1", 16, SIGNALS["torque"]),
            _q15("TorqueCmd_U2", 32, SIGNALS["torque"]),
            _uint("TorqueCmd_Tick", 48, 16),
        ),
    ),
    "SensorLink1": MessageSpec(SENSOR1_ID, _sensor("SensorLink1")),
    "SensorLink2": MessageSpec(SENSOR2_ID, _sensor("SensorLink2")),
    "FwStatus": MessageSpec(
        STATUS_ID,
        (
            _uint("FwStatus_State", 0, 4, maximum=2),
            _uint("FwStatus_FaultCode", 4, 4, maximum=5),
            _uint("FwStatus_RxOk", 8, 16),
            _uint("FwStatus_RxRejected", 24, 16),
            _uint("FwStatus_Ticks", 40, 16),
            _uint("FwStatus_SatCount", 56, 8),
        ),
    ),
    # The Cortex-M4 target's debug frame (firmware_model/c/target): multiplexed by Section,
    # listed in cantools' order (by start bit).
    "FwProfile": MessageSpec(
        PROFILE_ID,
        (
            _uint("FwProfile_Section", 0, 8, maximum=1),
            _uint("FwProfile_Samples", 8, 8),
            *_profile_stats(),
        ),
    ),
    "RigControl": MessageSpec(
        CONTROL_ID,
        (
            _uint("RigControl_Command", 0, 8, maximum=3),
            _uint("RigControl_Mode", 8, 8, maximum=1),
            _uint("RigControl_Seq", 16, 16),
        ),
    ),
    # XCP on CAN (firmware_model.xcp_map): a packet identifier and 7 bytes of parameters.
    "XcpCmd": MessageSpec(XCP_CMD_ID, _xcp("XcpCmd")),
    "XcpRes": MessageSpec(XCP_RES_ID, _xcp("XcpRes")),
    **{
        f"XcpDaq{i}": MessageSpec(daq_id, _xcp(f"XcpDaq{i}"))
        for i, daq_id in enumerate(XCP_DAQ_IDS)
    },
}


# The E2E message attributes of a protected frame, as the firmware does profile 2; a frame
# without protection has E2EProfile NONE. A DBC that does not define one is not checked on it.
E2E_ATTRIBUTES: dict[str, int | str] = {
    "E2EProfile": "P02",
    "E2EDataLength": 8 * DLC,  # bits protected: the whole frame
    "E2ECRCOffset": _CRC_START,
    "E2ECounterOffset": _COUNTER_START,
    "E2ECounterLength": _COUNTER_BITS,
    "E2EMaxDeltaCounter": MAX_DELTA_COUNTER,
    "E2ECRCPolynomial": CRC8H2F_POLY,
    "E2ECRCInit": CRC8H2F_INIT,
    "E2ECRCXorOut": CRC8H2F_XOR_OUT,
}
_E2E_SOURCES = {
    "E2EMaxDeltaCounter": "firmware_model.supervisor",
    "E2ECRCPolynomial": "firmware_model.e2e_p2",
    "E2ECRCInit": "firmware_model.e2e_p2",
    "E2ECRCXorOut": "firmware_model.e2e_p2",
}
_NO_E2E = "NONE"


def _one_line(text: str, limit: int = 160) -> str:
    """Collapse a parser message (which may quote binary garbage) to one short line."""
    flat = re.sub(r"[^\x20-\x7e]+", " ", text).strip()
    return flat if len(flat) <= limit else flat[: limit - 3] + "..."


def load_dbc(path: str | os.PathLike[str] = DBC_PATH) -> Database:
    """Parse a DBC file.

    Parameters
    ----------
    path : str or path-like, optional
        DBC file; default the bundled ``dbc/tlfm.dbc``.

    Returns
    -------
    cantools.database.can.Database

    Raises
    ------
    DbcError
        If the file is missing, unreadable or not a valid DBC (one-line message).
    """
    path = Path(path)
    if not path.exists():
        raise DbcError(f"DBC file not found: {path} (pass an existing .dbc, e.g. {DBC_PATH})")
    if not path.is_file():
        raise DbcError(f"DBC path is not a file: {path} (pass a .dbc file, e.g. {DBC_PATH})")
    try:
        db = cantools.database.load_file(path, database_format="dbc")
    except Exception as exc:  # cantools raises its own, Unicode and OS errors alike
        raise DbcError(f"cannot parse DBC {path}: {_one_line(str(exc))}") from exc
    if not isinstance(db, Database):  # load_file may return other database kinds
        raise DbcError(f"{path} is not a CAN database")
    return db


def _check_signal(msg: Message, sig: Signal, spec: SignalSpec) -> None:
    where = f"signal {msg.name}.{spec.name}"
    kind = "signed" if spec.signed else "unsigned"
    if (sig.start, sig.length, sig.byte_order) != (spec.start, spec.length, "little_endian"):
        order = 1 if sig.byte_order == "little_endian" else 0  # DBC @1 Intel, @0 Motorola
        raise DbcError(
            f"{where} is {sig.start}|{sig.length}@{order}, expected "
            f"{spec.start}|{spec.length}@1 (little-endian) per {spec.source}; fix its layout"
        )
    if sig.is_signed != spec.signed or sig.is_float:
        raise DbcError(f"{where} must be a {kind} integer per {spec.source}; fix its @1+/@1- sign")
    if sig.scale != spec.scale or sig.offset != 0:
        raise DbcError(
            f"{where} has factor,offset ({sig.scale!r},{sig.offset!r}), expected "
            f"({spec.scale!r},0) per {spec.source}; set it to ({spec.scale!r},0)"
        )
    # Min/max are written in decimal, so allow half an LSB of rounding.
    tol = spec.scale / 2
    limits = (("min", sig.minimum, spec.minimum), ("max", sig.maximum, spec.maximum))
    for label, got, want in limits:
        if got is None or abs(got - want) > tol:
            raise DbcError(
                f"{where} has {label} {got!r}, expected {want!r} (raw range of a {spec.length}-bit "
                f"{kind} field per {spec.source}); fix [min|max]"
            )


def _check_data_ids(msg: Message) -> None:
    """If the DBC carries an E2EDataIDList, it must be the one firmware_model.e2e_p2 uses."""
    attr = msg.dbc.attributes.get("E2EDataIDList") if msg.dbc is not None else None
    if attr is None or not str(attr.value).strip():
        return
    want = DATA_ID_LISTS[msg.frame_id]
    try:
        got = tuple(int(item, 0) for item in str(attr.value).split(","))
    except ValueError:
        got = None
    if got != want:
        expected = ",".join(f"0x{d:02X}" for d in want)
        shown = _one_line(str(attr.value), 60)
        raise DbcError(
            f"message {msg.name} has E2EDataIDList {shown!r}, the firmware uses {expected!r}; "
            "fix the attribute"
        )


def _attribute(db: Database, msg: Message, name: str) -> object | None:
    """A message attribute's value (its default where the message sets none), an ENUM's
    as its name; None if the DBC does not define the attribute."""
    definition = db.dbc.attribute_definitions.get(name) if db.dbc is not None else None
    if definition is None:
        return None
    attr = msg.dbc.attributes.get(name) if msg.dbc is not None else None
    value = definition.default_value if attr is None else attr.value
    choices = definition.choices or []
    if definition.type_name == "ENUM" and isinstance(value, int) and 0 <= value < len(choices):
        return choices[value]
    return value


def _check_e2e_attributes(db: Database, msg: Message) -> None:
    """The E2E attributes the DBC defines must say what `E2E_ATTRIBUTES` says (protected
    frames) or ``E2EProfile`` NONE (the others)."""
    if msg.frame_id not in DATA_ID_LISTS:
        profile = _attribute(db, msg, "E2EProfile")
        if profile is not None and profile != _NO_E2E:
            raise DbcError(
                f"message {msg.name} has E2EProfile {profile!r}, but the firmware sends and "
                f"checks it unprotected; set it to {_NO_E2E!r}"
            )
        return
    for name, want in E2E_ATTRIBUTES.items():
        got = _attribute(db, msg, name)
        if got is not None and got != want:
            source = _E2E_SOURCES.get(name, "firmware_model.codec layout")
            shown = _one_line(repr(got), 60)
            raise DbcError(
                f"message {msg.name} has {name} {shown}, the firmware uses {want!r} "
                f"({source}); fix the attribute"
            )


def check_dbc(db: Database) -> None:
    """Check that ``db`` describes exactly the frames `firmware_model.codec` sends and receives.

    Every message of `EXPECTED_MESSAGES` must be present with its ID, classic
    11-bit frame, DLC 8, and every signal with its start bit, length, Intel
    byte order, signedness, factor (exactly ``FS / 32768`` for Q15 signals, as
    in `firmware_model.formats`), offset 0 and min/max (the physical values of
    the raw range ends, within half an LSB). Extra messages or signals are
    allowed; an ``E2EDataIDList`` attribute, if present, must match `firmware_model.e2e_p2`,
    and every E2E attribute of `E2E_ATTRIBUTES` the DBC defines must hold its value on the
    protected frames (``E2EProfile`` NONE on the others).

    Raises
    ------
    DbcError
        On the first disagreement, with a one-line message naming it and the fix.
    """
    for name, spec in EXPECTED_MESSAGES.items():
        try:
            msg = db.get_message_by_name(name)
        except KeyError:
            raise DbcError(
                f"message {name} (0x{spec.frame_id:03X}) is missing; add it as in {DBC_PATH.name}"
            ) from None
        if msg.frame_id != spec.frame_id or msg.is_extended_frame:
            raise DbcError(
                f"message {name} has ID 0x{msg.frame_id:X}"
                f"{' (extended)' if msg.is_extended_frame else ''}, expected standard "
                f"0x{spec.frame_id:03X} (firmware_model.codec); fix its BO_ ID"
            )
        if msg.length != spec.length or msg.is_fd:
            raise DbcError(
                f"message {name} has DLC {msg.length}{' (CAN FD)' if msg.is_fd else ''}, "
                f"expected classic CAN DLC {spec.length}; fix its BO_ length"
            )
        for sig_spec in spec.signals:
            try:
                sig = msg.get_signal_by_name(sig_spec.name)
            except KeyError:
                raise DbcError(
                    f"signal {name}.{sig_spec.name} is missing; add it as in {DBC_PATH.name}"
                ) from None
            _check_signal(msg, sig, sig_spec)
        if spec.frame_id in DATA_ID_LISTS:
            _check_data_ids(msg)
        _check_e2e_attributes(db, msg)
