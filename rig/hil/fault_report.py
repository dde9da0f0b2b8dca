"""The metrics' ``"faults"`` section: what the wrappers injected beside what the nodes'
checks detected."""

__all__ = ["detected_from_counters", "fault_report"]

from collections.abc import Mapping
from typing import Any

from firmware_model import codec
from rig.hil.buses import FaultyBus
from rig.hil.fault_spec import FAULT_KINDS, FaultSpec, format_fault_spec


def fault_report(
    spec: FaultSpec, buses: list[FaultyBus], detected: Mapping[str, int | None]
) -> dict[str, Any]:
    """The metrics JSON section ``"faults"``: per kind, what was injected and detected.

    Parameters
    ----------
    spec : FaultSpec
        The faults of the run.
    buses : list of FaultyBus
        Every wrapper of the run (plant's and firmware's); ``injected`` is summed.
    detected : mapping of str to int or None
        Per kind, what the receivers' own checks counted (None or absent: no
        counter tells), normally from `detected_from_counters`. What each
        kind's number means:

        ``corrupt``
            Frames rejected as ``bad_crc`` or ``wrong_length`` by either
            receiver (firmware: sensor frames; plant: torque frames). Only
            E2E-protected frames can be caught: a corrupted FwStatus or
            RigControl frame passes (or is ignored), so detected < injected
            by their share. Babble on a protected ID lands in the same counters.
        ``drop``
            Frames the receivers counted as lost from alive-counter jumps
            (firmware + plant ``lost_frames``). The 4-bit counter aliases: 16
            or more consecutive losses of one link show as k mod 16. Drops of
            unprotected frames are invisible. Outage and reorder losses
            raise the same counters.
        ``outage``
            Firmware watchdog trips. A window of at least ``watchdog_ticks``
            ticks trips it once; with a latching FAULT only the first trip counts.
        ``duplicate``
            ``stale_counter`` rejects at either receiver.
        ``babble``
            Rejects the babble ID earns: ``wrong_id`` at the firmware for an ID
            it does not consume; ``bad_crc`` at the firmware for 0x110/0x111 and
            at the plant for 0x100 (shared with corrupt); 0 for RigControl 0x010
            (no E2E: accepted, 1 in 256 is a RESET) and FwStatus 0x300 (ignored).
            A receiver that ignores the ID (the plant, for all but 0x100)
            discards babble without a count; that is correct, not a miss.
        ``delay``, ``reorder``
            None: the nodes have no check for either. Delay shows as latency
            (``latency_us_*``) and late Tick fields; a reordered frame whose
            successor has the same ID is taken as a 14-frame counter jump (drop).

    Returns
    -------
    dict
        ``{"spec": text, "in_flight": frames still held at the end,
        kind: {"injected": int, "injected_e2e": int, "detected": int or None}, ...}``;
        ``injected_e2e`` counts the drops, corruptions and duplicates that hit an
        E2E-protected frame, the ones a receiver can detect.
    """
    report: dict[str, Any] = {
        "spec": format_fault_spec(spec),
        "in_flight": sum(b.pending for b in buses),
    }
    for kind in FAULT_KINDS:
        report[kind] = {
            "injected": sum(b.injected[kind] for b in buses),
            "injected_e2e": sum(b.injected_e2e[kind] for b in buses),
            "detected": detected.get(kind),
        }
    return report


def detected_from_counters(
    spec: FaultSpec,
    firmware: Mapping[str, Any] | None,
    plant: Mapping[str, Any] | None,
) -> dict[str, int | None]:
    """Per kind, the receivers' counters that detect it, as `fault_report` defines them.

    Parameters
    ----------
    spec : FaultSpec
        The run's faults (the babble ID picks the counter babble lands in).
    firmware : mapping or None
        The firmware's counters in rig.run's metrics layout: ``"rejected"``
        (reason name -> count, as ``FirmwareNode.rejects()``), ``"lost_frames"``
        and ``"watchdog_trips"``. None when no firmware counters are known.
    plant : mapping or None
        ``"rx"`` (``PlantRxReason`` name in lower case -> count, as rig.run's
        ``plant_rx``) and ``"lost_frames"`` (``PlantNode.lost_frames``). None
        when unknown.

    Returns
    -------
    dict of str to int or None
        None for a kind when no given counter tells.
    """
    fw_rej = firmware["rejected"] if firmware is not None else None
    p_rx = plant["rx"] if plant is not None else None

    def total(*parts: int | None) -> int | None:
        known = [p for p in parts if p is not None]
        return sum(known) if known else None

    det: dict[str, int | None] = dict.fromkeys(FAULT_KINDS)
    det["corrupt"] = total(
        fw_rej["bad_crc"] + fw_rej["wrong_length"] if fw_rej is not None else None,
        p_rx["bad_crc"] + p_rx["wrong_length"] if p_rx is not None else None,
    )
    det["drop"] = total(
        firmware["lost_frames"] if firmware is not None else None,
        plant["lost_frames"] if plant is not None else None,
    )
    det["outage"] = firmware["watchdog_trips"] if firmware is not None else None
    det["duplicate"] = total(
        fw_rej["stale_counter"] if fw_rej is not None else None,
        p_rx["stale"] if p_rx is not None else None,
    )
    bid = spec.babble_id
    if bid is None or bid in (codec.CONTROL_ID, codec.STATUS_ID):
        det["babble"] = 0
    elif bid in (codec.SENSOR1_ID, codec.SENSOR2_ID):
        det["babble"] = fw_rej["bad_crc"] if fw_rej is not None else None
    elif bid == codec.TORQUE_ID:
        det["babble"] = p_rx["bad_crc"] if p_rx is not None else None
    else:
        det["babble"] = fw_rej["wrong_id"] if fw_rej is not None else None
    return det
