"""Fuzz both rig nodes with random CAN frames: nothing crashes, every invariant holds.

Usage::

    python tools/fuzz.py --frames 1000000 --seed 0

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

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import argparse
import math
import random
import time
import traceback
from typing import NoReturn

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
from rig.cli import EXIT_CODES_HELP, EXIT_FAILED_EXPECTATION, EXIT_USAGE
from rig.hil.plant_node import PlantNode, PlantRxReason
from rig.plant.simulator import PlantSim

DEFAULT_FRAMES = 1_000_000
EXIT_FAIL = EXIT_FAILED_EXPECTATION  # a crash or an invariant violation
POOL_BITS = 5
POOL = 1 << POOL_BITS  # valid payloads per (frame, counter)
MAX_SHOWN = 5  # crashes and violations printed in full
INT16_MIN = -32768
INT16_MAX = 32767
PROTECTED_IDS = (codec.TORQUE_ID, codec.SENSOR1_ID, codec.SENSOR2_ID, codec.CONTROL_ID)
FD_LENGTHS = (12, 16, 20, 24, 32, 48, 64)  # payloads no classic frame has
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


class _OneLineParser(argparse.ArgumentParser):
    """Argument errors as one line on stderr, exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{n} must be >= 1")
    return n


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


def fuzz(n_frames: int, seed: int) -> dict:
    """Run the fuzzer; return every count it prints."""
    rng = random.Random(seed)
    pools = _pools(rng)  # link 1 sensor, link 2 sensor, torque
    in_range = {d for pool in pools[:2] for by_counter in pool for d in by_counter if _in_range(d)}
    ids = (codec.SENSOR1_ID, codec.SENSOR2_ID, codec.TORQUE_ID)
    fw = FirmwareNode(smc_init_q15(PAPER_PARAMS), FwConfig(latch=False, clear_ticks=5))
    plant = PlantNode(PlantSim())
    u_lim1 = fw.fw.smc.link1.u_lim
    u_lim2 = fw.fw.smc.link2.u_lim
    counters = [0, 0, 0]  # next alive counter: link 1, link 2, torque
    mix = dict.fromkeys(KIND_NAMES, 0)
    states = {FW_INIT: 0, FW_RUN: 0, FW_FAULT: 0}
    violations: list[str] = []
    n_violations = 0
    crashes: list[str] = []
    n_crashes = 0
    flips_rejected = 0
    ticks = 0
    nominal = False  # phase: the rig's own traffic plus some noise, or chaos
    script: list[int] = []  # what comes before the next draw (nominal: a tick's frames, TICK)

    def violation(text: str) -> None:
        nonlocal n_violations
        n_violations += 1
        if len(violations) < MAX_SHOWN:
            violations.append(text)

    def crash(where: str, frame: tuple, exc: Exception) -> None:
        nonlocal n_crashes
        n_crashes += 1
        if len(crashes) < MAX_SHOWN:
            tb = traceback.format_exception_only(type(exc), exc)[-1].strip()
            crashes.append(f"{where} on {frame!r}: {tb}")

    uniform = rng.random  # bound methods: the loop is the hot path
    bits = rng.getrandbits
    t0 = time.perf_counter()
    c0 = time.process_time()
    frames_done = 0
    while frames_done < n_frames:
        # -- what comes next: a frame of some kind, or a tick ----------------------------
        if script:
            kind = script.pop(0)
        elif nominal:
            script = [K_SENSOR1, K_SENSOR2, K_TORQUE]
            if uniform() < P_NOISE:
                script.insert(bits(2), K_FLIPPED if uniform() < 0.5 else K_RANDOM)
            script.append(K_TICK)
            kind = script.pop(0)
        else:
            r = uniform()
            if r < P_SENSOR:
                kind = K_SENSOR1 if uniform() < 0.5 else K_SENSOR2
            elif r < P_TORQUE:
                kind = K_TORQUE
            elif r < P_FLIPPED:
                kind = K_FLIPPED
            elif r < P_CONTROL:
                kind = K_CONTROL
            else:
                kind = K_RANDOM
            if uniform() < TICK_P:
                script = [K_TICK]  # after this frame

        if kind == K_TICK:
            ticks += 1
            if uniform() < P_PHASE_SWITCH:
                nominal = not nominal
                script = []
            try:
                frames = fw.tick()
            except Exception as exc:  # a crash is a finding: count it and go on
                crash("firmware tick", ("tick", ticks), exc)
                frames = None
            f = fw.fw
            state = f.state
            if state in states:
                states[state] += 1
            else:
                violation(f"tick {ticks}: firmware state {state!r} is not INIT, RUN or FAULT")
            u1, u2, _sat1, _sat2, fault = fw.last
            if not (-u_lim1 <= u1 <= u_lim1 and -u_lim2 <= u2 <= u_lim2):
                violation(f"tick {ticks}: torque ({u1}, {u2}) outside +-({u_lim1}, {u_lim2})")
            if state != FW_RUN and (u1 != 0 or u2 != 0):
                violation(f"tick {ticks}: torque ({u1}, {u2}) in state {state!r}")
            if frames:
                tid, tdata = frames[0]
                if tid != codec.TORQUE_ID or not codec.check_e2e(codec.TORQUE_ID, tdata):
                    violation(f"tick {ticks}: bad torque frame 0x{tid:03X} {tdata.hex()}")
                else:
                    _, d1, d2, _, _, dfault, _ = codec.decode_torque(tdata)
                    if (d1, d2, dfault) != (u1, u2, fault):
                        violation(f"tick {ticks}: torque frame {(d1, d2, dfault)}, fw {fw.last}")
            try:
                x = plant.step()
            except Exception as exc:
                crash("plant step", ("step", ticks), exc)
                continue
            applied = plant.applied
            if applied != (0, 0) and applied != (plant.u1, plant.u2):
                violation(f"tick {ticks}: plant applied {applied}, command {plant.u1, plant.u2}")
            if not all(map(math.isfinite, x)):
                violation(f"tick {ticks}: plant state not finite: {x}")
            continue

        # -- make the frame --------------------------------------------------------------
        frames_done += 1
        mix[KIND_NAMES[kind]] += 1
        is_ext = is_remote = is_error = False
        check_sensor = False
        if kind <= K_TORQUE:
            can_id = ids[kind]
            c = counters[kind]
            s = uniform()
            if s < P_IN_SEQUENCE[nominal]:
                counters[kind] = (c + 1) & 0x0F
            elif s < P_IN_SEQUENCE[nominal] + P_JUMP[nominal]:
                counters[kind] = bits(4)  # a jump (or, 1 in 16, a repeat)
            # else: the next frame repeats this counter (stale)
            data = pools[kind][c][bits(POOL_BITS)]
            check_sensor = kind != K_TORQUE and data in in_range
        elif kind == K_FLIPPED:
            k = int(uniform() * 3)
            can_id = ids[k]
            bad = bytearray(pools[k][bits(4)][bits(POOL_BITS)])
            bit = bits(6)
            bad[bit >> 3] ^= 1 << (bit & 7)
            data = bytes(bad)
        elif kind == K_CONTROL:
            can_id = codec.CONTROL_ID
            data = codec.encode_control(bits(2), bits(1), bits(16))
        else:
            s = uniform()
            if s < 0.40:
                can_id = PROTECTED_IDS[bits(2)]
                is_ext = uniform() < 0.05  # the right number in a 29-bit frame
            elif s < 0.45:
                can_id = codec.STATUS_ID
            elif s < 0.75:
                can_id = bits(11)
            else:
                can_id = bits(29)
                is_ext = True
            d = uniform()
            if d < 0.60:
                n = 8
            elif d < 0.95:
                n = int(uniform() * 9)
            else:
                n = FD_LENGTHS[int(uniform() * len(FD_LENGTHS))]
            is_remote = uniform() < 0.05
            is_error = uniform() < 0.03
            data = b"" if is_remote else rng.randbytes(n)

        # -- both nodes receive it -------------------------------------------------------
        try:
            rf = fw.on_frame(can_id, is_ext, is_remote, is_error, data)
        except Exception as exc:
            crash("firmware on_frame", (hex(can_id), is_ext, is_remote, is_error, data), exc)
            rf = None
        try:
            rp = plant.on_frame(can_id, is_ext, is_remote, data)
        except Exception as exc:
            crash("plant on_frame", (hex(can_id), is_ext, is_remote, data), exc)
            rp = None
        if kind == K_FLIPPED:
            if (rp if can_id == codec.TORQUE_ID else rf) == (
                PlantRxReason.BAD_CRC if can_id == codec.TORQUE_ID else REJ_CRC
            ):
                flips_rejected += 1
            else:
                violation(
                    f"single-bit error not rejected as bad_crc: 0x{can_id:03X} {data.hex()} "
                    f"-> firmware {rf}, plant {rp}"
                )
        elif check_sensor and rf in (REJ_ID, REJ_LEN, REJ_CRC):
            violation(f"valid sensor frame rejected: 0x{can_id:03X} {data.hex()} -> {rf}")
    seconds = time.perf_counter() - t0
    cpu_seconds = time.process_time() - c0

    return {
        "frames": n_frames,
        "ticks": ticks,
        "seconds": seconds,
        "cpu_seconds": cpu_seconds,
        "frames_per_s": n_frames / seconds if seconds > 0 else 0.0,
        "mix": mix,
        "firmware_accepted": fw.fw.rx_ok,
        "firmware_rejects": fw.rejects(),
        "firmware_states": {STATE_NAMES[s]: n for s, n in states.items()},
        "firmware_trips": fw.fw.trips,
        "plant_rx": {r.name.lower(): plant.rx[r] for r in PlantRxReason},
        "flips_sent": mix["bit-flipped"],
        "flips_rejected": flips_rejected,
        "violations": n_violations,
        "violation_examples": violations,
        "crashes": n_crashes,
        "crash_examples": crashes,
    }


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
    p = _OneLineParser(
        prog="tools/fuzz.py",
        description=__doc__.splitlines()[0],
        epilog=EXIT_CODES_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--frames", type=_positive_int, default=DEFAULT_FRAMES, help=f"({DEFAULT_FRAMES})"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (0)")
    args = p.parse_args(argv)
    res = fuzz(args.frames, args.seed)
    print(f"tools/fuzz.py --frames {args.frames} --seed {args.seed}")
    print(report(res))
    return EXIT_FAIL if res["violations"] or res["crashes"] else 0


if __name__ == "__main__":
    sys.exit(main())
