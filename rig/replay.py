"""``python -m rig.replay LOG``: replay a recorded CAN log through the firmware and compare.

Reads any log python-can reads (``can.LogReader``: .asc .blf .csv .log .trc, the
text ones gzipped too, .mf4 with asammdf), feeds the frames the firmware receives
(SensorLink1 0x110, SensorLink2 0x111, RigControl 0x010, and any other frame on the
bus, which the firmware rejects and counts) in the log's order to the Python firmware model
(`FirmwareNode`) and to its C twin (``libtlfm_fw.so`` through
`rig.native.twin`), and compares the frames they send (TorqueCmd 0x100,
FwStatus 0x300 when the log holds any) with the recorded ones, field by field.

When the firmware ticks: when both links are fresh, the lock-step rule of
``rig.hil.loops.lockstep_firmware`` and ``sil_node.c`` (and, without faults,
``lockstep_both``). Frame order decides, never timestamps (in lock-step they
are wall-clock). The n-th tick's frames are compared with the n-th recorded
TorqueCmd (and the k-th FwStatus with the k-th recorded one): a lock-step log
replays exactly.

Real-time logs: the firmware ticked on its own timer, so the rule holds only
where every recorded torque follows a fresh pair of sensor frames. Where the
timer ticked without one (a lost or late frame, the watchdog counting down, the
ticks after START before the first sensor frame), the replay reports a
difference from that tick on: replay a real-time log to find where it stopped
being lock-step, not to prove it equal (a ``rig.run`` real-time log of one
process without deadline misses does replay exactly). A ``--role plant`` log
holds the lock-step protocol: the handshake's repeated START with the FwStatus
answers (counted, not compared: a firmware answers only the STARTs it heard) and
an end-of-tick marker per tick, on which the replay ticks the firmware. A log of
a run with ``--fault`` is recorded on the plant's side of the faulty bus, so it
holds what the plant sent, not what the firmware received: it does not replay.

The C twin is built on first use with ``make -C firmware_model/c`` into
``$XDG_CACHE_HOME/tlfm-hil/c-twin/<digest of the C sources>/`` (default
``~/.cache/tlfm-hil/...``). Without a cached build and without a compiler
(``$CC``, else ``gcc``, and ``make``) the replay compares the Python model alone
and says so; ``--python-only`` does that on purpose.
"""

import argparse
import ctypes
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import can

from firmware_model import codec
from firmware_model.fw_node import FirmwareNode
from firmware_model.params import SmcParams
from firmware_model.smc_q15 import smc_init_q15
from firmware_model.supervisor import FwConfig
from rig import cli
from rig.hil.lockstep_protocol import is_start_answer, marker_seq
from rig.hil.logformats import READ_SUFFIXES, LogFormat, LogFormatError, log_format, require_support
from rig.native import twin as c_twin

PROG = "python -m rig.replay"
FW_OUTPUT_IDS = (codec.TORQUE_ID, codec.STATUS_ID, codec.PROFILE_ID)  # sent, not received
SENSOR_IDS = (codec.SENSOR1_ID, codec.SENSOR2_ID)
# The DBC's signal names, in the order a difference is reported.
TORQUE_FIELDS = (
    "TorqueCmd_U1", "TorqueCmd_U2", "TorqueCmd_Sat1", "TorqueCmd_Sat2", "TorqueCmd_Fault",
    "TorqueCmd_Tick", "TorqueCmd_Counter", "TorqueCmd_CRC",
)  # fmt: skip
STATUS_FIELDS = (
    "FwStatus_State", "FwStatus_FaultCode", "FwStatus_RxOk", "FwStatus_RxRejected",
    "FwStatus_Ticks", "FwStatus_SatCount",
)  # fmt: skip


class Node(Protocol):
    """What the replay needs of a firmware: `FirmwareNode` and `c_twin.CNode` are one."""

    def on_frame(
        self, can_id: int, is_extended: bool, is_remote: bool, is_error: bool, data: bytes
    ) -> int: ...

    def both_fresh(self) -> bool: ...

    def tick(self) -> list[tuple[int, bytes]]: ...


Entry = tuple[int, int, bytes]  # (tick, log frame 1-based, payload)


@dataclass
class Frames:
    """One side's TorqueCmd and FwStatus frames, each with its tick and log frame."""

    torque: list[Entry] = field(default_factory=list)
    status: list[Entry] = field(default_factory=list)


@dataclass
class Recorded:
    """A log split: what the firmware received, what it sent, and counts for the summary."""

    inputs: list[tuple[int, can.Message]] = field(default_factory=list)  # (log frame, msg)
    sent: Frames = field(default_factory=Frames)  # the recorded firmware's frames
    sensors: int = 0
    commands: int = 0
    frames: int = 0
    start_answers: int = 0  # FwStatus answers to START (lock-step protocol): not compared


Diff = tuple[str, str, str]  # field, recorded value, replayed value


@dataclass
class SideResult:
    """One firmware against the log: the differing ticks, each with where and what."""

    name: str
    ticks: int = 0
    diffs: dict[int, list[Diff]] = field(default_factory=dict)  # tick -> its differences
    where: dict[int, int] = field(default_factory=dict)  # tick -> log frame (1-based)

    def add(self, tick: int, frame: int, diffs: list[Diff]) -> None:
        if diffs:
            self.diffs.setdefault(tick, []).extend(diffs)
            self.where.setdefault(tick, frame)


# -- reading ---------------------------------------------------------------------------------


def _check_readable(path: Path) -> LogFormat:
    if not path.exists():
        raise cli.CliError(f"{path}: no such file; give a CAN log recorded with --log")
    if path.is_dir():
        raise cli.CliError(f"{path}: is a directory; give a CAN log file")
    try:
        fmt = log_format(path, READ_SUFFIXES)
        require_support(fmt, "read")
    except LogFormatError as e:
        raise cli.CliError(f"{path}: {e}") from None
    return fmt


def _until_cut(reader: Iterable[can.Message], gzipped: bool) -> Iterator[can.Message]:
    """The reader's frames; for a gzipped log, a stream without its end (the log of a run
    killed before it closed the file) ends them where it was cut."""
    try:
        yield from reader
    except EOFError:
        if not gzipped:
            raise


def read_log(path: Path) -> list[can.Message]:
    """Every frame of the log, in file order (a gzipped log cut short: up to the cut).

    Raises
    ------
    rig.cli.CliError
        If the file is missing, of an unknown format or unreadable as its format.
    """
    fmt = _check_readable(path)
    try:
        with can.LogReader(str(path)) as reader:
            return list(_until_cut(reader, fmt.gzip))
    except Exception as e:  # every reader fails its own way on a bad file: all are bad input
        why = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
        raise cli.CliError(f"{path}: not a readable {path.suffix} CAN log ({why})") from None


def split_log(msgs: Iterable[can.Message]) -> Recorded:
    """The firmware's input frames and its recorded output, numbered by log frame (1-based).

    A recorded TorqueCmd's tick is its place among the recorded torques; a FwStatus
    belongs to the tick of the last TorqueCmd before it.
    """
    rec = Recorded()
    for n, msg in enumerate(msgs, start=1):
        rec.frames = n
        cid = msg.arbitration_id
        plain = not (msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame)
        if not plain or cid not in FW_OUTPUT_IDS:
            rec.inputs.append((n, msg))
            rec.sensors += plain and cid in SENSOR_IDS
            rec.commands += plain and cid == codec.CONTROL_ID
        elif cid == codec.TORQUE_ID:
            rec.sent.torque.append((len(rec.sent.torque), n, bytes(msg.data)))
        elif cid == codec.STATUS_ID and not rec.sent.torque and is_start_answer(msg):
            rec.start_answers += 1  # the lock-step handshake's, one per START heard
        elif cid == codec.STATUS_ID:
            rec.sent.status.append((len(rec.sent.torque) - 1, n, bytes(msg.data)))
    return rec


# -- replaying and comparing --------------------------------------------------------------


def replay(node: Node, inputs: Sequence[tuple[int, can.Message]]) -> Frames:
    """Feed ``inputs`` to ``node`` in order and tick it as the firmware was ticked: by the
    lock-step protocol when the log holds end-of-tick markers (a ``--role plant`` or child
    lock-step run: one tick per new marker, markers not fed), else whenever both links
    are fresh."""
    marked = any(marker_seq(msg) is not None for _, msg in inputs)
    sent = Frames()
    tick = 0
    last: int | None = None  # Seq of the marker of the latest tick
    for n, msg in inputs:
        seq = marker_seq(msg) if marked else None
        if seq is None:
            node.on_frame(
                msg.arbitration_id,
                msg.is_extended_id,
                msg.is_remote_frame,
                msg.is_error_frame,
                bytes(msg.data),
            )
            if marked or not node.both_fresh():
                continue
        elif seq == last:
            continue
        last = seq
        for can_id, data in node.tick():
            (sent.torque if can_id == codec.TORQUE_ID else sent.status).append((tick, n, data))
        tick += 1
    return sent


def _torque_values(data: bytes) -> tuple[int, ...]:
    counter, u1, u2, sat1, sat2, fault, tick = codec.decode_torque(data)
    return (u1, u2, sat1, sat2, fault, tick, counter, data[0])


def _show(name: str, value: int) -> str:
    return f"0x{value:02X}" if name.endswith("_CRC") else str(value)


def _present(entry: Entry | None) -> str:
    return "none" if entry is None else "a frame"


def frame_diffs(
    what: str,
    names: tuple[str, ...],
    values: Callable[[bytes], tuple[int, ...]],
    recorded: Entry | None,
    replayed: Entry | None,
) -> list[Diff]:
    """The fields in which two frames differ (a missing frame or a wrong length is one)."""
    if recorded is None or replayed is None:
        return [(what, _present(recorded), _present(replayed))]
    a, b = recorded[2], replayed[2]
    if a == b:
        return []
    if len(a) != codec.DLC:
        return [(f"{what} DLC", str(len(a)), str(len(b)))]
    pairs = zip(names, values(a), values(b), strict=True)
    diffs = [(name, _show(name, x), _show(name, y)) for name, x, y in pairs if x != y]
    if what == "TorqueCmd" and not codec.check_e2e(codec.TORQUE_ID, a):
        diffs.append(("TorqueCmd E2E check", "fails", "passes"))
    return diffs


def _compare_stream(
    result: SideResult,
    what: str,
    names: tuple[str, ...],
    values: Callable[[bytes], tuple[int, ...]],
    recorded: list[Entry],
    replayed: list[Entry],
) -> None:
    """Pair the k-th recorded frame with the k-th replayed one and note the differences.

    A difference is placed at the replay's tick and the recorded frame's place in the
    log, where those exist.
    """
    for k in range(max(len(recorded), len(replayed))):
        theirs = recorded[k] if k < len(recorded) else None
        mine = replayed[k] if k < len(replayed) else None
        diffs = frame_diffs(what, names, values, theirs, mine)
        if diffs:
            tick = mine[0] if mine is not None else theirs[0] if theirs is not None else -1
            frame = theirs[1] if theirs is not None else mine[1] if mine is not None else 0
            result.add(tick, frame, diffs)


def compare(name: str, sent: Frames, rec: Recorded) -> SideResult:
    """One firmware's frames against the recorded ones.

    Every TorqueCmd, and every FwStatus when the log holds any (a log without them,
    filtered or of another firmware, is not held to them).
    """
    result = SideResult(name, ticks=max(len(sent.torque), len(rec.sent.torque)))
    torque = (TORQUE_FIELDS, _torque_values, rec.sent.torque, sent.torque)
    _compare_stream(result, "TorqueCmd", *torque)
    if rec.sent.status:
        status = (STATUS_FIELDS, codec.decode_status, rec.sent.status, sent.status)
        _compare_stream(result, "FwStatus", *status)
    return result


# -- the command line -------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = cli.Parser(prog=PROG, description=__doc__.splitlines()[0])  # epilog: the exit codes
    p.add_argument(
        "log", type=Path, metavar="LOG", help="CAN log: .asc .blf .csv .log .trc .mf4, .asc.gz etc."
    )
    fw = p.add_argument_group("firmware configuration (as rig.run's; defaults: the paper's)")
    cli.add_setting(fw, "supervisor.watchdog", metavar="N")
    cli.add_setting(fw, "supervisor.latch", action=argparse.BooleanOptionalAction)
    p.add_argument(
        "--python-only",
        action="store_true",
        help="compare the Python model alone (what happens without a C compiler)",
    )
    cli.add_param_args(p)
    return p


def firmware_config(args: argparse.Namespace) -> tuple[SmcParams, FwConfig]:
    """The controller parameters and supervisor configuration, checked as rig.run's
    settings are (CliError if bad: the setting's line)."""
    run = cli.config_of(args)
    sup = run.supervisor
    return run.controller.params, FwConfig(watchdog_ticks=sup.watchdog, latch=sup.latch)


def c_library(python_only: bool) -> tuple[ctypes.CDLL | None, str]:
    """The C twin's library, built if need be, or None; and the line that says which.

    Raises
    ------
    rig.cli.RunFailed
        If a compiler exists but the build or the load fails.
    """
    if python_only:
        return None, "--python-only: comparing against the Python model alone"
    path = c_twin.library_path()
    if not path.is_file():
        why = c_twin.find_compiler()
        if why is not None:
            return None, f"{why}: comparing against the Python model alone"
    try:
        path = c_twin.cached_library()
        return c_twin.load(path), f"C twin: {path}"
    except c_twin.CTwinError as e:
        raise cli.RunFailed(f"{e}; pass --python-only to compare the Python model alone") from None


def _first(r: SideResult) -> str:
    tick = min(r.diffs)
    what = "; ".join(f"{f} recorded {a}, replayed {b}" for f, a, b in r.diffs[tick])
    return f"; the first at tick {tick} (log frame {r.where[tick]}): {what}"


def summary(r: SideResult) -> str:
    """One line: how many ticks agree, and the first difference if any."""
    n = len(r.diffs)
    line = f"{r.name}: {r.ticks - n} of {r.ticks} ticks agree"
    if n:
        line += f", {n} differ{'s' if n == 1 else ''}{_first(r)}"
    return line


def _describe(path: Path, rec: Recorded, smc: SmcParams, cfg: FwConfig) -> list[str]:
    phi = "off" if smc.phi is None else f"{smc.phi:g}"
    return [
        f"replay {path}: {rec.frames} frames, {rec.sensors} SensorLink, {rec.commands} "
        f"RigControl; recorded {len(rec.sent.torque)} TorqueCmd, {len(rec.sent.status)} FwStatus",
        f"firmware: watchdog {cfg.watchdog_ticks}, {'latch' if cfg.latch else 'no latch'}, "
        f"zeta {smc.zeta:g}, k_sw {smc.k_sw:g}, u_max {smc.u_max:g}, phi {phi}; "
        "a tick when both links are fresh",
    ]


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    smc, cfg = firmware_config(args)
    rec = split_log(read_log(args.log))
    if rec.sensors == 0:
        raise cli.CliError(f"{args.log}: no SensorLink frames (0x110, 0x111): nothing to replay")
    if not rec.sent.torque:
        raise cli.CliError(f"{args.log}: no TorqueCmd frames (0x100): nothing to compare with")
    lib, c_line = c_library(args.python_only)
    sides: list[tuple[str, Node]] = [("python model", FirmwareNode(smc_init_q15(smc), cfg))]
    if lib is not None:
        sides.append(("C twin", c_twin.CNode(lib, smc_init_q15(smc), cfg)))
    for line in [*_describe(args.log, rec, smc, cfg), c_line]:
        print(line)
    results = [compare(name, replay(node, rec.inputs), rec) for name, node in sides]
    print(f"ticks compared: {max(r.ticks for r in results)}")
    for r in results:
        print(summary(r))
    failed = any(r.diffs for r in results)
    return cli.EXIT_FAILED_EXPECTATION if failed else cli.EXIT_OK


def console_main() -> int:
    """The console script (``[project.scripts]``): `main` with its errors as one line."""
    return cli.run_main(PROG, main, None)


if __name__ == "__main__":
    sys.exit(console_main())
