"""Both rig nodes under arbitrary frames: no exception escapes, torque and state stay valid.

The fast, wide sweep is ``python -m tools.fuzz``; these are the shrinking property tests.
"""

from hypothesis import given
from hypothesis import strategies as st

from firmware_model import codec
from firmware_model.fw_node import FirmwareNode
from firmware_model.params import PAPER_PARAMS
from firmware_model.smc_q15 import smc_init_q15
from firmware_model.supervisor import FW_FAULT, FW_INIT, FW_RUN, REJ_CRC, FwConfig
from rig.hil.plant_node import PlantNode, PlantRxReason
from rig.plant.simulator import PlantSim

INT16_MIN = -32768
INT16_MAX = 32767
STD_ID_MAX = 0x7FF
EXT_ID_MAX = 0x1FFF_FFFF
RIG_IDS = (
    codec.TORQUE_ID,
    codec.SENSOR1_ID,
    codec.SENSOR2_ID,
    codec.CONTROL_ID,
    codec.STATUS_ID,
)
TICK = ("tick",)

int16 = st.integers(INT16_MIN, INT16_MAX)
in_range = st.integers(INT16_MIN + 1, INT16_MAX - 1)  # off the rails fw_rx rejects
payloads = st.one_of(
    st.binary(min_size=8, max_size=8),  # the right length, random content
    st.binary(max_size=7),  # too short
    st.binary(min_size=9, max_size=64),  # longer than any classic frame
)
std_ids = st.one_of(st.sampled_from(RIG_IDS), st.integers(0, STD_ID_MAX))
ext_ids = st.one_of(st.sampled_from(RIG_IDS), st.integers(0, EXT_ID_MAX))


@st.composite
def raw_frames(draw):
    """Any frame: ``("frame", id, is_ext, is_remote, is_error, data)``."""
    is_ext = draw(st.booleans())
    can_id = draw(ext_ids if is_ext else std_ids)
    is_remote = draw(st.booleans())
    is_error = draw(st.booleans())
    data = b"" if is_remote and draw(st.booleans()) else draw(payloads)
    return ("frame", can_id, is_ext, is_remote, is_error, data)


@st.composite
def valid_frames(draw):
    """A well-formed sensor, torque or control frame, optionally with one data bit flipped."""
    kind = draw(st.sampled_from(("sensor1", "sensor2", "torque", "control")))
    c = draw(st.integers(0, 15))
    if kind == "torque":
        can_id = codec.TORQUE_ID
        data = codec.encode_torque(
            c, draw(int16), draw(int16), draw(st.booleans()), draw(st.booleans()), False, c
        )
    elif kind == "control":
        can_id = codec.CONTROL_ID
        data = codec.encode_control(draw(st.integers(0, 3)), draw(st.integers(0, 1)), c)
    else:
        link = 1 if kind == "sensor1" else 2
        can_id = codec.SENSOR_ID[link]
        data = codec.encode_sensor(link, c, draw(int16), draw(int16), draw(int16))
    bit = draw(st.one_of(st.none(), st.integers(0, 63)))
    if bit is not None:
        bad = bytearray(data)
        bad[bit >> 3] ^= 1 << (bit & 7)
        data = bytes(bad)
    return ("frame", can_id, False, False, False, data)


# A tick whose two sensor frames are valid and in sequence (the test numbers them), so
# the firmware reaches RUN and the controller sees arbitrary int16 samples.
good_ticks = st.tuples(st.just("good"), st.tuples(*[in_range] * 6))
events = st.lists(st.one_of(raw_frames(), valid_frames(), good_ticks, st.just(TICK)), max_size=200)


def run(evts, cfg: FwConfig) -> dict[int, int]:
    """Feed the events to both nodes, checking the invariants after every tick.

    Returns ticks per firmware state.
    """
    fw = FirmwareNode(smc_init_q15(PAPER_PARAMS), cfg)
    plant = PlantNode(PlantSim())
    u_lim = (fw.fw.smc.link1.u_lim, fw.fw.smc.link2.u_lim)
    counter = 0
    states = {FW_INIT: 0, FW_RUN: 0, FW_FAULT: 0}

    def feed(can_id: int, is_ext: bool, is_remote: bool, is_error: bool, data: bytes) -> None:
        fw.on_frame(can_id, is_ext, is_remote, is_error, data)
        plant.on_frame(can_id, is_ext, is_remote, data, is_error)

    for ev in evts:
        if ev[0] == "frame":
            feed(*ev[1:])
            continue
        if ev[0] == "good":
            th1, thd1, ph1, th2, thd2, ph2 = ev[1]
            s1 = codec.encode_sensor(1, counter, th1, thd1, ph1)
            s2 = codec.encode_sensor(2, counter, th2, thd2, ph2)
            feed(codec.SENSOR1_ID, False, False, False, s1)
            feed(codec.SENSOR2_ID, False, False, False, s2)
            counter = (counter + 1) & 0x0F
        frames = fw.tick()
        state = fw.fw.state
        assert state in states
        states[state] += 1
        u1 = fw.last.u1
        u2 = fw.last.u2
        assert -u_lim[0] <= u1 <= u_lim[0] and -u_lim[1] <= u2 <= u_lim[1]
        if state != FW_RUN:
            assert (u1, u2) == (0, 0)
        assert fw.last.fault == (state == FW_FAULT)
        tid, tdata = frames[0]
        assert tid == codec.TORQUE_ID and codec.check_e2e(tid, tdata)
        assert codec.decode_torque(tdata)[1:3] == (u1, u2)
        plant.step()
        # The plant defends itself: never beyond the actuator limit, zero on a fault flag.
        clamped = tuple(
            max(-plant.limit, min(plant.limit, u)) for u in (plant.cmd.u1, plant.cmd.u2)
        )
        assert plant.applied in ((0, 0), clamped)
        assert all(abs(u) <= plant.limit for u in plant.applied)
        if plant.cmd.fault:
            assert plant.applied == (0, 0)
    return states


@given(events)
def test_any_frames_latching(evts):
    run(evts, FwConfig())


@given(events)
def test_any_frames_self_clearing(evts):
    run(evts, FwConfig(latch=False, clear_ticks=2, watchdog_ticks=2))


@given(st.lists(good_ticks, min_size=1, max_size=50))
def test_good_ticks_run_the_controller_within_the_limit(evts):
    states = run(evts, FwConfig())
    assert states[FW_RUN] == len(evts)


@given(valid_frames())
def test_a_flipped_bit_is_a_crc_reject_at_its_receiver(ev):
    _, can_id, _, _, _, data = ev
    if can_id == codec.CONTROL_ID or codec.check_e2e(can_id, data):
        return  # unprotected, or not flipped
    fw = FirmwareNode(smc_init_q15(PAPER_PARAMS))
    plant = PlantNode(PlantSim())
    if can_id == codec.TORQUE_ID:
        assert plant.on_frame(can_id, False, False, data) == PlantRxReason.BAD_CRC
    else:
        assert fw.on_frame(can_id, False, False, False, data) == REJ_CRC
