"""Fuzz both rig nodes with random CAN frames: nothing crashes, every invariant holds.

Usage::

    python -m tools.fuzz --frames 1000000 --seed 0

Pushes N frames through ``FirmwareNode.on_frame`` and ``PlantNode.on_frame``
(every frame to both, as on a shared bus), interleaved with firmware ticks and
plant steps, in phases of about 200 ticks each: *nominal*, where every tick gets
the rig's own three frames plus now and then a noise frame, so the firmware
spends long stretches in RUN; and *chaos*, where each frame is drawn from the
mix below and a tick follows a quarter of them (so some ticks see no frame and
starve the watchdog). The frames, from one seeded `random.Random`:

* valid sensor and torque frames (alive counters mostly in sequence, sometimes
  repeated or jumping; values anywhere in int16, rails included) that drive the
  firmware through INIT, RUN and FAULT and the controller over its whole input
  range;
* the same frames with one random data bit flipped, which must be rejected
  (``bad_crc`` at either node);
* valid RigControl frames (a RESET now and then);
* random frames: 11- and 29-bit IDs biased to 0x100, 0x110, 0x111 and 0x010,
  DLC 0..8 and CAN FD lengths, remote and error frames, random data.

Invariants, checked after every tick: the firmware state is INIT, RUN or
FAULT; both torques are within +-u_lim, and 0 outside RUN; the torque frame
passes its own E2E check and carries those torques; the plant applies the
latest valid torque or zero and its state stays finite. Per frame: a
single-bit-flipped frame is rejected as ``bad_crc``, a valid in-range sensor
frame is never rejected for its ID, length or CRC. An exception from a node
is a crash: counted, the first few printed with the frame that raised it.

Prints counts and the rate; exits 1 if any crash or violation occurred. A
benchmark as much as a check: it never fails on time.
"""

import math
import random
import sys
import time
import traceback
from typing import Any

from firmware_model import codec
from firmware_model.fw_node import FirmwareNode
from firmware_model.params import PAPER_PARAMS
from firmware_model.smc_q15 import smc_init_q15
from firmware_model.supervisor import (
    FW_FAULT,
    FW_INIT,
    FW_RUN,
    REJ_CRC,
    REJ_ID,
    REJ_LEN,
    FwConfig,
)
from rig.cli import Parser, int_at_least
from rig.hil.plant_node import PlantNode, PlantRxReason
from rig.plant.simulator import PlantSim

PROG = "python -m tools.fuzz"
DEFAULT_FRAMES = 1_000_000
EXIT_FAIL = 1
POOL_BITS = 5
POOL = 1 << POOL_BITS  # valid payloads per (frame, counter)
MAX_SHOWN = 5  # crashes and violations printed in full
INT16_MIN = -32768
INT16_MAX = 32767
PROTECTED_IDS = (codec.TORQUE_ID, codec.SENSOR1_ID, codec.SENSOR2_ID, codec.CONTROL_ID)
FD_LENGTHS = (12, 16, 20, 24, 32, 48, 64)  # payloads no classic frame has
IDS = (codec.SENSOR1_ID, codec.SENSOR2_ID, codec.TORQUE_ID)  # by K_SENSOR1..K_TORQUE
STATE_NAMES = {FW_INIT: "INIT", FW_RUN: "RUN", FW_FAULT: "FAULT"}

# What comes next. K_SENSOR1..K_TORQUE index the payload pools and the counters.
K_SENSOR1, K_SENSOR2, K_TORQUE, K_FLIPPED, K_CONTROL, K_RANDOM, K_TICK = range(7)
KIND_NAMES = ("sensor 1", "sensor 2", "torque", "bit-flipped", "control", "random")
P_PHASE_SWITCH = 1 / 200  # per tick: nominal and chaos phases last 200 ticks on average
# Nominal phase: each tick gets SensorLink1, SensorLink2 and TorqueCmd, plus with
# probability P_NOISE one bit-flipped or random frame among them.
P_NOISE = 0.3
# Chaos phase: one uniform draw picks the frame; cumulative thresholds.
P_SENSOR = 0.25  # valid sensor frame, either link
P_TORQUE = 0.33  # valid torque frame
P_FLIPPED = 0.50  # valid sensor/torque frame with one data bit flipped
P_CONTROL = 0.51  # valid RigControl frame (a quarter of them RESET)
# the rest: random frames
TICK_P = 0.25  # chaos phase: a tick after a frame with this probability
# Alive counters by phase (index: nominal): next in sequence, a random jump; else a repeat.
P_IN_SEQUENCE = (0.85, 0.98)
P_JUMP = (0.10, 0.01)


def _value(rng: random.Random) -> int:
    """A raw int16 sensor or torque value: small, anywhere, or on a rail."""
    r = rng.random()
    if r < 0.5:
        return rng.randint(-2000, 2000)
    if r < 0.98:
        return rng.randint(INT16_MIN, INT16_MAX)
    return rng.choice((INT16_MIN, INT16_MIN + 1, INT16_MAX - 1, INT16_MAX))


def _pools(rng: random.Random) -> tuple[list[list[bytes]], list[list[bytes]], list[list[bytes]]]:
    """Valid payloads by counter: link 1 sensor, link 2 sensor, torque."""
    s1 = [
        [codec.encode_sensor(1, c, _value(rng), _value(rng), _value(rng)) for _ in range(POOL)]
        for c in range(16)
    ]
    s2 = [
        [codec.encode_sensor(2, c, _value(rng), _value(rng), _value(rng)) for _ in range(POOL)]
        for c in range(16)
    ]
    tq = [
        [
            codec.encode_torque(
                c, _value(rng), _value(rng), rng.random() < 0.1, rng.random() < 0.1, False, n
            )
            for n in range(POOL)
        ]
        for c in range(16)
    ]
    return s1, s2, tq


def _in_range(data: bytes) -> bool:
    """A sensor payload whose three values are off the int16 rails (fw_rx's range check)."""
    _, th, thd, ph, _ = codec.decode_sensor(data)
    return INT16_MIN < th < INT16_MAX and INT16_MIN < thd < INT16_MAX and INT16_MIN < ph < INT16_MAX


Frame = tuple[int, bool, bool, bool, bytes]  # can_id, is_extended, is_remote, is_error, data


class Fuzzer:
    """One fuzzing run's nodes, random source and counts; `run` drives it."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)
        self.pools = _pools(self.rng)  # link 1 sensor, link 2 sensor, torque
        self.in_range = {
            d for pool in self.pools[:2] for by_counter in pool for d in by_counter if _in_range(d)
        }
        self.fw = FirmwareNode(smc_init_q15(PAPER_PARAMS), FwConfig(latch=False, clear_ticks=5))
        self.plant = PlantNode(PlantSim())
        self.u_lim = (self.fw.fw.smc.link1.u_lim, self.fw.fw.smc.link2.u_lim)
        self.counters = [0, 0, 0]  # next alive counter: link 1, link 2, torque
        self.mix = dict.fromkeys(KIND_NAMES, 0)
        self.states = {FW_INIT: 0, FW_RUN: 0, FW_FAULT: 0}
        self.violations: list[str] = []
        self.n_violations = 0
        self.crashes: list[str] = []
        self.n_crashes = 0
        self.flips_rejected = 0
        self.ticks = 0
        self.nominal = False  # phase: the rig's own traffic plus some noise, or chaos
        self.script: list[int] = []  # what comes before the next draw (a tick's frames, TICK)
        self.uniform = self.rng.random  # bound methods: the loop is the hot path
        self.bits = self.rng.getrandbits

    # -- findings ------------------------------------------------------------------------

    def violation(self, text: str) -> None:
        self.n_violations += 1
        if len(self.violations) < MAX_SHOWN:
            self.violations.append(text)

    def crash(self, where: str, frame: tuple[object, ...], exc: Exception) -> None:
        self.n_crashes += 1
        if len(self.crashes) < MAX_SHOWN:
            tb = traceback.format_exception_only(type(exc), exc)[-1].strip()
            self.crashes.append(f"{where} on {frame!r}: {tb}")

    # -- what comes next: a frame of some kind, or a tick --------------------------------

    def _chaos_kind(self) -> int:
        r = self.uniform()
        if r < P_SENSOR:
            kind = K_SENSOR1 if self.uniform() < 0.5 else K_SENSOR2
        elif r < P_TORQUE:
            kind = K_TORQUE
        elif r < P_FLIPPED:
            kind = K_FLIPPED
        elif r < P_CONTROL:
            kind = K_CONTROL
        else:
            kind = K_RANDOM
        if self.uniform() < TICK_P:
            self.script = [K_TICK]  # after this frame
        return kind

    def next_kind(self) -> int:
        if self.script:
            return self.script.pop(0)
        if not self.nominal:
            return self._chaos_kind()
        self.script = [K_SENSOR1, K_SENSOR2, K_TORQUE]
        if self.uniform() < P_NOISE:
            self.script.insert(self.bits(2), K_FLIPPED if self.uniform() < 0.5 else K_RANDOM)
        self.script.append(K_TICK)
        return self.script.pop(0)

    # -- a tick of both nodes, and its invariants ----------------------------------------

    def _check_firmware(self, frames: list[tuple[int, bytes]] | None) -> None:
        ticks, fw = self.ticks, self.fw
        state = fw.fw.state
        if state in self.states:
            self.states[state] += 1
        else:
            self.violation(f"tick {ticks}: firmware state {state!r} is not INIT, RUN or FAULT")
        out = fw.last
        u1 = out.u1
        u2 = out.u2
        lim1, lim2 = self.u_lim
        if not (-lim1 <= u1 <= lim1 and -lim2 <= u2 <= lim2):
            self.violation(f"tick {ticks}: torque ({u1}, {u2}) outside +-({lim1}, {lim2})")
        if state != FW_RUN and (u1 != 0 or u2 != 0):
            self.violation(f"tick {ticks}: torque ({u1}, {u2}) in state {state!r}")
        if not frames:
            return
        tid, tdata = frames[0]
        if tid != codec.TORQUE_ID or not codec.check_e2e(codec.TORQUE_ID, tdata):
            self.violation(f"tick {ticks}: bad torque frame 0x{tid:03X} {tdata.hex()}")
            return
        _, d1, d2, _, _, dfault, _ = codec.decode_torque(tdata)
        if (d1, d2, dfault) != (u1, u2, out.fault):
            self.violation(f"tick {ticks}: torque frame {(d1, d2, dfault)}, fw {out}")

    def _step_plant(self) -> None:
        plant = self.plant
        try:
            x = plant.step()
        except Exception as exc:  # a crash is a finding: count it and go on
            self.crash("plant step", ("step", self.ticks), exc)
            return
        applied = plant.applied
        lim = plant.limit
        clamped = (max(-lim, min(lim, plant.cmd.u1)), max(-lim, min(lim, plant.cmd.u2)))
        # The plant defends itself: the command clamped to the actuator limit, or zero
        # (watchdog, or the frame's fault flag).
        if applied != (0, 0) and (applied != clamped or plant.cmd.fault):
            self.violation(
                f"tick {self.ticks}: plant applied {applied}, command {plant.cmd.u1, plant.cmd.u2}"
            )
        if not all(map(math.isfinite, x)):
            self.violation(f"tick {self.ticks}: plant state not finite: {x}")

    def tick(self) -> None:
        self.ticks += 1
        if self.uniform() < P_PHASE_SWITCH:
            self.nominal = not self.nominal
            self.script = []
        frames: list[tuple[int, bytes]] | None
        try:
            frames = self.fw.tick()
        except Exception as exc:  # a crash is a finding: count it and go on
            self.crash("firmware tick", ("tick", self.ticks), exc)
            frames = None
        self._check_firmware(frames)
        self._step_plant()

    # -- make a frame --------------------------------------------------------------------

    def _valid_frame(self, kind: int) -> tuple[Frame, bool]:
        """A valid sensor or torque frame, its alive counter mostly in sequence; and
        whether it is an in-range sensor frame (the firmware must accept its ID, DLC, CRC)."""
        c = self.counters[kind]
        s = self.uniform()
        if s < P_IN_SEQUENCE[self.nominal]:
            self.counters[kind] = (c + 1) & 0x0F
        elif s < P_IN_SEQUENCE[self.nominal] + P_JUMP[self.nominal]:
            self.counters[kind] = self.bits(4)  # a jump (or, 1 in 16, a repeat)
        # else: the next frame repeats this counter (stale)
        data = self.pools[kind][c][self.bits(POOL_BITS)]
        check_sensor = kind != K_TORQUE and data in self.in_range
        return (IDS[kind], False, False, False, data), check_sensor

    def _flipped_frame(self) -> Frame:
        k = int(self.uniform() * 3)
        bad = bytearray(self.pools[k][self.bits(4)][self.bits(POOL_BITS)])
        bit = self.bits(6)
        bad[bit >> 3] ^= 1 << (bit & 7)
        return IDS[k], False, False, False, bytes(bad)

    def _random_id(self) -> tuple[int, bool]:
        s = self.uniform()
        if s < 0.40:
            return PROTECTED_IDS[self.bits(2)], self.uniform() < 0.05  # maybe 29-bit
        if s < 0.45:
            return codec.STATUS_ID, False
        if s < 0.75:
            return self.bits(11), False
        return self.bits(29), True

    def _random_frame(self) -> Frame:
        can_id, is_ext = self._random_id()
        d = self.uniform()
        if d < 0.60:
            n = 8
        elif d < 0.95:
            n = int(self.uniform() * 9)
        else:
            n = FD_LENGTHS[int(self.uniform() * len(FD_LENGTHS))]
        is_remote = self.uniform() < 0.05
        is_error = self.uniform() < 0.03
        data = b"" if is_remote else self.rng.randbytes(n)
        return can_id, is_ext, is_remote, is_error, data

    def make_frame(self, kind: int) -> tuple[Frame, bool]:
        if kind <= K_TORQUE:
            return self._valid_frame(kind)
        if kind == K_FLIPPED:
            return self._flipped_frame(), False
        if kind == K_CONTROL:
            data = codec.encode_control(self.bits(2), self.bits(1), self.bits(16))
            return (codec.CONTROL_ID, False, False, False, data), False
        return self._random_frame(), False

    # -- both nodes receive it -----------------------------------------------------------

    def deliver(self, kind: int, frame: Frame, check_sensor: bool) -> None:
        can_id, is_ext, is_remote, is_error, data = frame
        rf: int | None
        rp: int | None
        try:
            rf = self.fw.on_frame(can_id, is_ext, is_remote, is_error, data)
        except Exception as exc:
            self.crash("firmware on_frame", (hex(can_id), is_ext, is_remote, is_error, data), exc)
            rf = None
        try:
            rp = self.plant.on_frame(can_id, is_ext, is_remote, data, is_error)
        except Exception as exc:
            self.crash("plant on_frame", (hex(can_id), is_ext, is_remote, data), exc)
            rp = None
        if kind == K_FLIPPED:
            self._check_flip(can_id, data, rf, rp)
        elif check_sensor and rf in (REJ_ID, REJ_LEN, REJ_CRC):
            self.violation(f"valid sensor frame rejected: 0x{can_id:03X} {data.hex()} -> {rf}")

    def _check_flip(self, can_id: int, data: bytes, rf: int | None, rp: int | None) -> None:
        """A single-bit error must be rejected as bad_crc by the node it is addressed to."""
        if can_id == codec.TORQUE_ID:
            caught = rp == PlantRxReason.BAD_CRC
        else:
            caught = rf == REJ_CRC
        if caught:
            self.flips_rejected += 1
        else:
            self.violation(
                f"single-bit error not rejected as bad_crc: 0x{can_id:03X} {data.hex()} "
                f"-> firmware {rf}, plant {rp}"
            )

    # -- the run -------------------------------------------------------------------------

    def run(self, n_frames: int) -> None:
        frames_done = 0
        while frames_done < n_frames:
            kind = self.next_kind()
            if kind == K_TICK:
                self.tick()
                continue
            frames_done += 1
            self.mix[KIND_NAMES[kind]] += 1
            frame, check_sensor = self.make_frame(kind)
            self.deliver(kind, frame, check_sensor)

    def result(self, n_frames: int, seconds: float, cpu_seconds: float) -> dict[str, Any]:
        fw, plant = self.fw, self.plant
        return {
            "frames": n_frames,
            "ticks": self.ticks,
            "seconds": seconds,
            "cpu_seconds": cpu_seconds,
            "frames_per_s": n_frames / seconds if seconds > 0 else 0.0,
            "mix": self.mix,
            "firmware_accepted": fw.fw.rx_ok,
            "firmware_rejects": fw.rejects(),
            "firmware_states": {STATE_NAMES[s]: n for s, n in self.states.items()},
            "firmware_trips": fw.fw.trips,
            "plant_rx": {r.name.lower(): plant.rx[r] for r in PlantRxReason},
            "flips_sent": self.mix["bit-flipped"],
            "flips_rejected": self.flips_rejected,
            "violations": self.n_violations,
            "violation_examples": self.violations,
            "crashes": self.n_crashes,
            "crash_examples": self.crashes,
        }


def fuzz(n_frames: int, seed: int) -> dict[str, Any]:
    """Run the fuzzer; return every count it prints."""
    fuzzer = Fuzzer(seed)
    t0 = time.perf_counter()
    c0 = time.process_time()
    fuzzer.run(n_frames)
    return fuzzer.result(n_frames, time.perf_counter() - t0, time.process_time() - c0)


def _counts(d: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in d.items())


def report(res: dict) -> str:
    """The printed summary: one ``label: value`` line each."""
    rows = [
        ("frames", res["frames"]),
        ("ticks", res["ticks"]),
        ("seconds", f"{res['seconds']:.2f}"),
        ("cpu seconds", f"{res['cpu_seconds']:.2f}"),
        ("frames/s", f"{res['frames_per_s']:.0f}"),
        ("frame mix", _counts(res["mix"])),
        ("firmware accepted", res["firmware_accepted"]),
        ("firmware rejects", _counts(res["firmware_rejects"])),
        ("firmware ticks by state", _counts(res["firmware_states"])),
        ("firmware watchdog trips", res["firmware_trips"]),
        ("plant rx", _counts(res["plant_rx"])),
        ("single-bit flips", f"{res['flips_sent']} sent, {res['flips_rejected']} rejected"),
        ("invariant violations", res["violations"]),
        ("crashes", res["crashes"]),
    ]
    lines = [f"{label + ':':<25} {value}" for label, value in rows]
    lines += [f"  violation: {v}" for v in res["violation_examples"]]
    lines += [f"  crash: {c}" for c in res["crash_examples"]]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = Parser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument(
        "--frames", type=int_at_least(1), default=DEFAULT_FRAMES, help=f"({DEFAULT_FRAMES})"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (0)")
    args = p.parse_args(argv)
    res = fuzz(args.frames, args.seed)
    print(f"{PROG} --frames {args.frames} --seed {args.seed}")
    print(report(res))
    return EXIT_FAIL if res["violations"] or res["crashes"] else 0


if __name__ == "__main__":
    sys.exit(main())
