"""Worst-case CAN bus load of a DBC's cyclic messages.

Frame length, classic CAN (Davis, Burns, Bril, Lukkien, "Controller Area
Network (CAN) schedulability analysis: refuted, revisited and revised",
Real-Time Systems 35, 2007): a data frame with ``n`` data bytes has

    unstuffed = g + 8n + 13
    stuffed   = g + 8n + 13 + floor((g + 8n - 1) / 4)

bits, where ``g`` = 34 bits of the frame are subject to stuffing for an 11-bit
ID (SOF, ID, RTR, IDE, r0, DLC, CRC) and ``g`` = 54 for a 29-bit ID, and 13 are
not (CRC delimiter, ACK slot and delimiter, 7-bit EOF, 3-bit inter-frame
space). At most one stuff bit follows every 4 bits after the first, hence the
floor. That is ``47 + 8n`` / ``55 + 10n`` bits for 11-bit IDs and ``67 + 8n`` /
``80 + 10n`` for 29-bit IDs, so an 8-byte standard frame takes 135 bits worst
case, and three of them every 1 ms load a 1 Mbit/s bus to 40.5 %.

The load counts the stuffed (worst-case) length; event-driven messages (no
``GenMsgCycleTime``) are listed but add nothing.
"""

__all__ = ["bus_load", "frame_bits"]

from typing import Any

from cantools.database.can import Database

_STUFFED_REGION = {False: 34, True: 54}  # g: bits subject to stuffing, 11-bit / 29-bit ID
_UNSTUFFED_TAIL = 13  # CRC delimiter, ACK slot + delimiter, EOF, 3-bit IFS
_MAX_CLASSIC_DLC = 8


def frame_bits(n_bytes: int, extended: bool = False) -> tuple[int, int]:
    """Bits on the wire of a classic CAN data frame, inter-frame space included.

    Parameters
    ----------
    n_bytes : int
        Data bytes, 0..8.
    extended : bool, optional
        29-bit identifier instead of 11-bit.

    Returns
    -------
    (stuffed, unstuffed) : tuple of int
        Worst-case length with stuff bits and length without any, bits.
    """
    if not 0 <= n_bytes <= _MAX_CLASSIC_DLC:
        raise ValueError(f"classic CAN carries 0..8 data bytes, got {n_bytes}")
    g = _STUFFED_REGION[bool(extended)]
    unstuffed = g + 8 * n_bytes + _UNSTUFFED_TAIL
    stuffed = unstuffed + (g + 8 * n_bytes - 1) // 4
    return stuffed, unstuffed


def bus_load(db: Database, bitrate: int) -> dict[str, Any]:
    """Per-message and total worst-case load from the ``GenMsgCycleTime`` attributes.

    Parameters
    ----------
    db : cantools.database.can.Database
        Classic CAN database.
    bitrate : int
        Nominal bit rate, bit/s.

    Returns
    -------
    dict
        ``bitrate`` (bit/s); ``messages``: name -> dict with ``frame_id``,
        ``extended``, ``dlc``, ``cycle_ms`` (None for event-driven),
        ``bits_stuffed``, ``bits_unstuffed``, ``bit_s`` and ``percent`` (of
        ``bitrate``), in ID (priority) order; ``by_cycle_ms``: cycle time ms ->
        dict with ``bit_s``, ``percent`` and ``messages`` (names), fastest
        first, so ``by_cycle_ms[1]`` is the 1 kHz set; ``total_bit_s`` and
        ``total_percent`` over all cyclic messages.

    Raises
    ------
    ValueError
        If ``bitrate`` is not positive or a message is CAN FD or longer than 8 bytes.
    """
    if bitrate <= 0:
        raise ValueError(f"bitrate must be a positive number of bit/s, got {bitrate}")
    messages: dict[str, dict[str, Any]] = {}
    by_cycle: dict[int, dict[str, Any]] = {}
    for msg in sorted(db.messages, key=lambda m: (m.is_extended_frame, m.frame_id)):
        if msg.is_fd or msg.length > _MAX_CLASSIC_DLC:
            raise ValueError(
                f"message {msg.name} is CAN FD or longer than 8 bytes; only classic CAN is modelled"
            )
        stuffed, unstuffed = frame_bits(msg.length, msg.is_extended_frame)
        cycle_ms = msg.cycle_time or None  # cantools gives None (or 0) for event-driven
        bit_s = stuffed * 1000.0 / cycle_ms if cycle_ms else 0.0
        messages[msg.name] = {
            "frame_id": msg.frame_id,
            "extended": msg.is_extended_frame,
            "dlc": msg.length,
            "cycle_ms": cycle_ms,
            "bits_stuffed": stuffed,
            "bits_unstuffed": unstuffed,
            "bit_s": bit_s,
            "percent": 100.0 * bit_s / bitrate,
        }
        if cycle_ms:
            group = by_cycle.setdefault(cycle_ms, {"bit_s": 0.0, "messages": []})
            group["bit_s"] += bit_s
            group["messages"].append(msg.name)
    for group in by_cycle.values():
        group["percent"] = 100.0 * group["bit_s"] / bitrate
    total_bit_s = sum(group["bit_s"] for group in by_cycle.values())
    return {
        "bitrate": bitrate,
        "messages": messages,
        "by_cycle_ms": dict(sorted(by_cycle.items())),
        "total_bit_s": total_bit_s,
        "total_percent": 100.0 * total_bit_s / bitrate,
    }
