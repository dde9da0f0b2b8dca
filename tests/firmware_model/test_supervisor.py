"""Firmware supervisor: frame checks, watchdog, state machine, recovery policies, fuzzing."""

from dataclasses import astuple

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from firmware_model import codec
from firmware_model import supervisor as sv
from firmware_model.params import PAPER_PARAMS
from firmware_model.smc_q15 import smc_init_q15, smc_step_q15


def make_fw(**cfg) -> sv.Firmware:
    return sv.fw_init(sv.FwConfig(**cfg), smc_init_q15(PAPER_PARAMS))


def feed(fw, link, counter, th=100, thd=200, ph=3) -> int:
    data = codec.encode_sensor(link, counter, th, thd, ph)
    return sv.fw_rx(fw, codec.SENSOR_ID[link], False, False, False, data)


def good_tick(fw, counter, values=(100, 200, 3)):
    assert feed(fw, 1, counter & 15, *values) == sv.RX_OK
    assert feed(fw, 2, counter & 15, *values) == sv.RX_OK
    return sv.fw_tick(fw)


def test_all_zero_start_is_init_with_zero_torque():
    fw = make_fw()
    assert astuple(sv.fw_tick(fw)) == (0,) * 13
    assert fw.state == sv.FW_INIT and fw.fault_code == sv.FAULT_NONE


def test_run_steps_the_controller_on_the_received_samples():
    fw = make_fw()
    out = good_tick(fw, 0, (500, -800, 12))
    assert fw.state == sv.FW_RUN and out.fault == 0
    ref = smc_step_q15(smc_init_q15(PAPER_PARAMS), 500, -800, 12, 500, -800, 12)
    assert (out.u1, out.u2, out.sat1, out.sat2) == (ref.u1, ref.u2, ref.sat1, ref.sat2)


@pytest.mark.parametrize(
    ("mutate", "reason"),
    [
        (lambda d: (0x7FF, False, False, False, d), sv.REJ_ID),
        (lambda d: (0x110, True, False, False, d), sv.REJ_ID),
        (lambda d: (0x110, False, True, False, d), sv.REJ_ID),
        (lambda d: (0x110, False, False, True, d), sv.REJ_ID),
        (lambda d: (0x110, False, False, False, d[:7]), sv.REJ_LEN),
        (lambda d: (0x110, False, False, False, bytes([d[0] ^ 1]) + d[1:]), sv.REJ_CRC),
        (lambda d: (0x111, False, False, False, d), sv.REJ_CRC),  # link 1's frame as link 2's
    ],
)
def test_rejects_keep_the_last_good_sample(mutate, reason):
    fw = make_fw()
    good_tick(fw, 0, (100, 200, 3))
    bad = codec.encode_sensor(1, 1, 9999, 9999, 9999)
    assert sv.fw_rx(fw, *mutate(bad)) == reason
    assert (fw.link1.th, fw.link1.thd, fw.link1.ph) == (100, 200, 3)
    assert fw.rejects[reason] == 1 and fw.rx_rejected == 1


def test_stale_counter_and_jump():
    fw = make_fw()
    good_tick(fw, 0)
    assert feed(fw, 1, 0) == sv.REJ_STALE
    assert feed(fw, 1, 4) == sv.RX_OK  # counters 1, 2, 3 lost
    assert fw.lost_frames == 3 and fw.seq == 4


@pytest.mark.parametrize("value", [(-32768, 0, 0), (0, 32767, 0), (0, 0, -32768)])
def test_out_of_range_rejected_counter_taken(value):
    fw = make_fw()
    good_tick(fw, 0)
    assert feed(fw, 1, 1, *value) == sv.REJ_RANGE
    assert fw.link1.counter == 1 and fw.link1.th == 100


@pytest.mark.parametrize("n", [1, 3, 5])
def test_watchdog_trips_within_n_ticks(n):
    fw = make_fw(watchdog_ticks=n)
    good_tick(fw, 0)
    for k in range(1, n):
        assert feed(fw, 2, k) == sv.RX_OK  # link 2 alive, link 1 silent
        assert sv.fw_tick(fw).fault == 0 and fw.state == sv.FW_RUN
    feed(fw, 2, n)
    assert astuple(sv.fw_tick(fw)) == (0, 0, 0, 0, 1) + (0,) * 8
    assert fw.state == sv.FW_FAULT and fw.fault_code == sv.FAULT_SENSOR_TIMEOUT
    assert fw.trips == 1 and fw.trip_tick == n + 1


@pytest.mark.parametrize(
    ("corrupt", "code"),
    [
        (lambda d: bytes([d[0] ^ 0x80]) + d[1:], sv.FAULT_E2E_CRC),
        (lambda d: d[:5], sv.FAULT_BAD_FRAME),
    ],
)
def test_fault_code_names_the_last_rejection(corrupt, code):
    fw = make_fw()
    good_tick(fw, 0)
    for k in range(1, 4):
        sv.fw_rx(fw, 0x110, False, False, False, corrupt(codec.encode_sensor(1, k, 1, 1, 1)))
        feed(fw, 2, k)
        sv.fw_tick(fw)
    assert fw.state == sv.FW_FAULT and fw.fault_code == code


def test_latched_fault_needs_reset():
    fw = make_fw(latch=True)
    good_tick(fw, 0)
    for _ in range(3):
        sv.fw_tick(fw)
    assert fw.state == sv.FW_FAULT
    for k in range(1, 50):
        assert good_tick(fw, k).fault == 1
    sv.fw_rx(fw, codec.CONTROL_ID, False, False, False, codec.encode_control(3, 1, 0))
    assert astuple(sv.fw_tick(fw)) == (0,) * 13 and fw.state == sv.FW_INIT
    assert good_tick(fw, 50).fault == 0 and fw.state == sv.FW_RUN


@pytest.mark.parametrize("m", [1, 10])
def test_unlatched_fault_clears_after_m_good_ticks(m):
    fw = make_fw(latch=False, clear_ticks=m)
    good_tick(fw, 0)
    for _ in range(3):
        sv.fw_tick(fw)
    assert fw.state == sv.FW_FAULT
    for k in range(1, m):
        assert good_tick(fw, k).fault == 1
    out = good_tick(fw, m)
    assert fw.state == sv.FW_RUN and fw.fault_code == sv.FAULT_NONE and out.fault == 0
    assert (out.u1, out.u2) != (0, 0)


def test_config_limits():
    with pytest.raises(ValueError, match="watchdog_ticks"):
        make_fw(watchdog_ticks=0)
    with pytest.raises(ValueError, match="clear_ticks"):
        make_fw(clear_ticks=0)


FRAMES = st.tuples(
    st.one_of(
        st.integers(0, 0x7FF), st.sampled_from([0x010, 0x110, 0x111]), st.integers(0, 2**29 - 1)
    ),
    st.booleans(),
    st.booleans(),
    st.booleans(),
    st.binary(min_size=0, max_size=8),
)


@given(st.lists(st.one_of(FRAMES, st.just("tick")), max_size=60), st.booleans())
def test_fuzz_frames_never_break_the_firmware(events, latch):
    """Arbitrary frames and ticks: no exception, torque within the limit, a valid state."""
    fw = make_fw(latch=latch)
    lim = fw.smc.link1.u_lim
    for ev in events:
        if ev == "tick":
            out = sv.fw_tick(fw)
            assert -lim <= out.u1 <= lim and -lim <= out.u2 <= lim
        else:
            can_id, ext, rtr, err, data = ev
            assert sv.fw_rx(fw, can_id, ext, rtr, err, data) in range(sv.N_REASONS)
        assert fw.state in (sv.FW_INIT, sv.FW_RUN, sv.FW_FAULT)
        assert sum(fw.rejects) == fw.rx_rejected


def test_older_frame_is_rejected_and_does_not_replace_the_newer():
    fw = make_fw()
    good_tick(fw, 5, (100, 200, 3))
    assert feed(fw, 1, 6, 111, 222, 4) == sv.RX_OK
    assert feed(fw, 1, 5, 999, 999, 9) == sv.REJ_STALE  # reordered: one step back
    assert feed(fw, 1, 6 + sv.MAX_DELTA_COUNTER + 1, 1, 1, 1) == sv.REJ_STALE  # 8 ahead
    assert (fw.link1.th, fw.link1.counter, fw.lost_frames) == (111, 6, 0)
    assert feed(fw, 1, 6 + sv.MAX_DELTA_COUNTER, 1, 1, 1) == sv.RX_OK  # 7 ahead: 6 lost
    assert fw.lost_frames == sv.MAX_DELTA_COUNTER - 1


def test_counter_resynchronises_after_the_watchdog_ran_out():
    fw = make_fw(latch=False, clear_ticks=1)
    good_tick(fw, 0)
    for _ in range(3):
        sv.fw_tick(fw)
    assert fw.state == sv.FW_FAULT
    assert good_tick(fw, 12).fault == 0  # 12 steps ahead: taken, the old counter is stale
    assert fw.state == sv.FW_RUN


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (bytes([3, 1, 0, 0, 0, 0, 0, 1]), sv.REJ_RANGE),  # reserved byte set
        (bytes([4, 0, 0, 0, 0, 0, 0, 0]), sv.REJ_RANGE),  # no such command
        (bytes([3, 2, 0, 0, 0, 0, 0, 0]), sv.REJ_RANGE),  # no such mode
        (bytes([3, 1, 0, 0]), sv.REJ_LEN),
    ],
)
def test_malformed_control_frames_are_not_obeyed(payload, reason):
    fw = make_fw()
    good_tick(fw, 0)
    assert sv.fw_rx(fw, codec.CONTROL_ID, False, False, False, payload) == reason
    assert fw.state == sv.FW_RUN


def test_reset_keeps_the_sequence_of_the_plant_ticks():
    fw = make_fw()
    for k in range(20):
        good_tick(fw, k)
    assert fw.seq == 19
    sv.fw_rx(fw, codec.CONTROL_ID, False, False, False, codec.encode_control(3, 1, 0))
    assert fw.state == sv.FW_INIT and fw.ticks == 0
    out = good_tick(fw, 20)  # the frames after the RESET count, in the same tick
    assert fw.seq == 20 and fw.state == sv.FW_RUN and (out.u1, out.u2) != (0, 0)


# -- resynchronisation after an outage (simulated time: one loop step is one tick) --------


def _sensor_pair(fw: sv.Firmware, tick: int) -> None:
    c = tick & 0x0F
    sv.fw_rx(fw, codec.SENSOR1_ID, False, False, False, codec.encode_sensor(1, c, 100, 10, 0))
    sv.fw_rx(fw, codec.SENSOR2_ID, False, False, False, codec.encode_sensor(2, c, 100, 10, 0))


@given(st.integers(1, 2000), st.integers(-7, 7))
def test_seq_follows_the_plant_after_any_outage(gap: int, drift: int) -> None:
    """After an outage of any length, seq is the plant's tick again from the first sample
    the firmware accepts, as long as its clock drifted by fewer than 8 ticks over the gap
    (the bound). (After a gap of exactly 16 k ticks the first frame repeats the last
    counter and is refused as stale, as a repeat must be; the next one resynchronises.)

    Before the fix, a gap of 16 ticks or more left seq behind by a multiple of 16 for the
    rest of the run: a real-time firmware answered "old" ticks forever.

    A counter jump beyond the reorder window (MAX_DELTA_COUNTER) is taken only from a link
    the firmware has counted as starved (age >= N ticks), by design: otherwise it is an
    old frame, late or reordered. So the gap is either within the window, or the firmware
    counted at least N ticks of it.
    """
    n = 3
    assume(gap + 1 <= sv.MAX_DELTA_COUNTER or gap + drift >= n)
    fw = sv.fw_init(sv.FwConfig(watchdog_ticks=n, latch=False), smc_init_q15(PAPER_PARAMS))
    for t in range(5):
        _sensor_pair(fw, t)
        sv.fw_tick(fw)
    resume = 5 + gap  # the plant's tick at the first frame after the outage
    for _ in range(max(0, gap + drift)):  # the firmware's own count of the gap
        sv.fw_tick(fw)
    _sensor_pair(fw, resume)
    sv.fw_tick(fw)
    _sensor_pair(fw, resume + 1)
    assert fw.seq == (resume + 1) & 0xFFFF


def test_seq_beyond_the_bound_is_off_by_the_counter_period() -> None:
    # 8 ticks of drift is where the rounding picks the neighbouring period: the bound is tight.
    fw = sv.fw_init(sv.FwConfig(watchdog_ticks=3, latch=False), smc_init_q15(PAPER_PARAMS))
    _sensor_pair(fw, 0)
    sv.fw_tick(fw)
    for _ in range(40 + 8):
        sv.fw_tick(fw)
    _sensor_pair(fw, 41)
    assert fw.seq == 41 + 16
