"""Time `firmware_model.codec` against cantools on the same frames (for ``tools.bench``).

Prints nothing and asserts nothing about speed: it returns the numbers.
"""

__all__ = ["codec_bench"]

import timeit
from collections.abc import Callable

from cantools.autosar.end_to_end import compute_profile2_crc

from firmware_model import codec
from firmware_model.e2e_p2 import data_id
from rig.wire.dbc import DBC_PATH, load_dbc


def _us_per_call(func: Callable[[], object], number: int, repeat: int) -> float:
    """Best-of-``repeat`` time of one call, µs (the minimum is the least disturbed run)."""
    return min(timeit.repeat(func, number=number, repeat=repeat)) / number * 1e6


def codec_bench(number: int = 20_000, repeat: int = 5) -> dict:
    """Encode/decode time per frame, ours vs ``cantools`` with ``scaling=False``.

    Parameters
    ----------
    number : int, optional
        Calls per timing run.
    repeat : int, optional
        Timing runs; the fastest is kept.

    Returns
    -------
    dict
        ``number``, ``repeat`` and, per frame kind (``sensor``, ``torque``,
        ``status``, ``control``), a dict of times in µs per frame:
        ``ours_encode_us`` (E2E CRC included), ``ours_decode_us`` (no CRC
        check), ``ours_us`` (their sum), ``cantools_encode_us``,
        ``cantools_decode_us``, ``cantools_us`` (``db.encode_message`` +
        ``db.decode_message``, raw values, no E2E: cantools does not apply it
        for DBC messages) and ``speedup`` = ``cantools_us / ours_us``. The E2E
        frames add ``ours_check_us`` (`firmware_model.codec.check_e2e`), ``ours_e2e_us``
        (encode + decode + check), ``cantools_e2e_us`` (encode + decode + two
        ``compute_profile2_crc``, to apply and to check) and ``speedup_e2e``.
    """
    db = load_dbc(DBC_PATH)
    sensor_raw = {
        "SensorLink1_CRC": 0,
        "SensorLink1_Counter": 5,
        "SensorLink1_Sat": 0,
        "SensorLink1_Theta": 1234,
        "SensorLink1_ThetaDot": -2345,
        "SensorLink1_Phi": 32767,
    }
    torque_raw = {
        "TorqueCmd_CRC": 0,
        "TorqueCmd_Counter": 5,
        "TorqueCmd_Sat1": 1,
        "TorqueCmd_Sat2": 0,
        "TorqueCmd_Fault": 0,
        "TorqueCmd_U1": -32768,
        "TorqueCmd_U2": 4321,
        "TorqueCmd_Tick": 54321,
    }
    status_raw = {
        "FwStatus_State": 1,
        "FwStatus_FaultCode": 0,
        "FwStatus_RxOk": 40000,
        "FwStatus_RxRejected": 3,
        "FwStatus_Ticks": 20000,
        "FwStatus_SatCount": 17,
    }
    control_raw = {"RigControl_Command": 1, "RigControl_Mode": 1, "RigControl_Seq": 7}

    sensor = codec.encode_sensor(1, 5, 1234, -2345, 32767)
    torque = codec.encode_torque(5, -32768, 4321, True, False, False, 54321)
    status = codec.encode_status(1, 0, 40000, 3, 20000, 17)
    control = codec.encode_control(1, 1, 7)

    cases = {
        "sensor": (
            codec.SENSOR1_ID,
            sensor_raw,
            sensor,
            lambda: codec.encode_sensor(1, 5, 1234, -2345, 32767),
            lambda: codec.decode_sensor(sensor),
        ),
        "torque": (
            codec.TORQUE_ID,
            torque_raw,
            torque,
            lambda: codec.encode_torque(5, -32768, 4321, True, False, False, 54321),
            lambda: codec.decode_torque(torque),
        ),
        "status": (
            codec.STATUS_ID,
            status_raw,
            status,
            lambda: codec.encode_status(1, 0, 40000, 3, 20000, 17),
            lambda: codec.decode_status(status),
        ),
        "control": (
            codec.CONTROL_ID,
            control_raw,
            control,
            lambda: codec.encode_control(1, 1, 7),
            lambda: codec.decode_control(control),
        ),
    }

    result: dict = {"number": number, "repeat": repeat}
    for kind, (frame_id, raw, frame, ours_encode, ours_decode) in cases.items():
        t = {
            "ours_encode_us": _us_per_call(ours_encode, number, repeat),
            "ours_decode_us": _us_per_call(ours_decode, number, repeat),
            "cantools_encode_us": _us_per_call(
                lambda fid=frame_id, r=raw: db.encode_message(fid, r, scaling=False),
                number,
                repeat,
            ),
            "cantools_decode_us": _us_per_call(
                lambda fid=frame_id, f=frame: db.decode_message(
                    fid, f, scaling=False, decode_choices=False
                ),
                number,
                repeat,
            ),
        }
        t["ours_us"] = t["ours_encode_us"] + t["ours_decode_us"]
        t["cantools_us"] = t["cantools_encode_us"] + t["cantools_decode_us"]
        t["speedup"] = t["cantools_us"] / t["ours_us"]
        if frame_id in (codec.TORQUE_ID, codec.SENSOR1_ID):
            did = data_id(frame_id, frame[1] & 0x0F)
            t["ours_check_us"] = _us_per_call(
                lambda fid=frame_id, f=frame: codec.check_e2e(fid, f), number, repeat
            )
            crc_us = _us_per_call(lambda f=frame, d=did: compute_profile2_crc(f, d), number, repeat)
            t["ours_e2e_us"] = t["ours_us"] + t["ours_check_us"]
            t["cantools_e2e_us"] = t["cantools_us"] + 2 * crc_us
            t["speedup_e2e"] = t["cantools_e2e_us"] / t["ours_e2e_us"]
        result[kind] = t
    return result
