"""The lock-step protocol's frames and how to recognise them, for every side that speaks it.

Between a plant and a firmware in another process or on a board (docs/wire.md, "The
lock-step protocol"): the plant repeats RigControl START (Mode LOCKSTEP) every
`HANDSHAKE_RESEND_S` until the firmware answers it with one FwStatus (`is_start_answer`:
state INIT, Ticks 0); then each tick it sends the sensor frames of tick n and the
end-of-tick marker (`marker_frame`: RigControl NOP, Mode LOCKSTEP, Seq n mod 65536); the
firmware ticks once per new marker (`marker_seq`) whatever arrived before it, and the
plant waits until the firmware's TorqueCmd for that marker has come off the wire.
RigControl STOP (`is_stop`) ends the run. The marker and the START answer are the
rig's clock, not traffic under test: `is_rig_protocol` names the frames faults never
touch (XCP's too, `is_xcp`). The loops (`rig.hil.loops`), the replay (`rig.replay`)
and the tests read the protocol through this module.
"""

__all__ = [
    "HANDSHAKE_RESEND_S",
    "command_frame",
    "is_command",
    "is_rig_protocol",
    "is_start",
    "is_start_answer",
    "is_stop",
    "is_xcp",
    "marker_frame",
    "marker_seq",
]

import can

from firmware_model import codec
from firmware_model.supervisor import FW_INIT, control_valid
from firmware_model.xcp_map import XCP_CMD_ID, XCP_DAQ_IDS, XCP_RES_ID

HANDSHAKE_RESEND_S = 0.1  # the plant repeats START this often until answered


def marker_frame(n: int) -> bytes:
    """The end-of-tick marker of tick n: RigControl NOP, Mode LOCKSTEP, Seq n mod 65536."""
    return codec.encode_control(codec.RigCommand.NOP, codec.RigMode.LOCKSTEP, n & 0xFFFF)


def command_frame(command: codec.RigCommand, lockstep: bool) -> bytes:
    """RigControl ``command`` (START, STOP) in lock-step or real-time Mode, Seq 0."""
    mode = codec.RigMode.LOCKSTEP if lockstep else codec.RigMode.REALTIME
    return codec.encode_control(command, mode, 0)


def is_command(msg: can.Message, command: int) -> bool:
    """RigControl ``command``, by the firmware's own rule for taking a command from an
    unprotected RigControl frame."""
    return (
        msg.arbitration_id == codec.CONTROL_ID
        and not msg.is_extended_id
        and not msg.is_remote_frame
        and len(msg.data) == codec.DLC
        and bool(control_valid(bytes(msg.data)))
        and msg.data[0] == command
    )


def marker_seq(msg: can.Message) -> int | None:
    """The Seq of an end-of-tick marker, None for any other frame."""
    if is_command(msg, codec.RigCommand.NOP) and msg.data[1] == codec.RigMode.LOCKSTEP:
        return msg.data[2] | msg.data[3] << 8
    return None


def is_start_answer(msg: can.Message) -> bool:
    """A FwStatus from a firmware that has not ticked yet (state INIT, Ticks 0): what a
    lock-step firmware sends for each START."""
    if msg.arbitration_id != codec.STATUS_ID or msg.is_extended_id or len(msg.data) != 8:
        return False
    state, _fault, _ok, _rej, ticks, _sat = codec.decode_status(bytes(msg.data))
    return state == FW_INIT and ticks == 0


def is_xcp(msg: can.Message) -> bool:
    """A frame on one of the XCP IDs (command, response, DTOs; `firmware_model.xcp_map`):
    measurement and calibration, never the plant's input."""
    i = msg.arbitration_id
    return not msg.is_extended_id and (i in (XCP_CMD_ID, XCP_RES_ID) or i in XCP_DAQ_IDS)


def is_rig_protocol(msg: can.Message) -> bool:
    """The rig's own frames, which faults never touch: RigControl (START, STOP, the
    end-of-tick marker), the lock-step answer to START (a late one may come after the
    run began), a target's FwProfile (instrumentation, which a firmware in this
    process does not send) and XCP (measurement and calibration: switching DAQ on
    does not change a fault run's damage)."""
    i = msg.arbitration_id
    if msg.is_extended_id:
        return False
    return i == codec.CONTROL_ID or i == codec.PROFILE_ID or is_start_answer(msg) or is_xcp(msg)


def is_stop(msg: can.Message) -> bool:
    """RigControl STOP, by the firmware's rule for unprotected commands."""
    return is_command(msg, codec.RigCommand.STOP)


def is_start(msg: can.Message) -> bool:
    """RigControl START, by the firmware's rule for unprotected commands."""
    return is_command(msg, codec.RigCommand.START)
