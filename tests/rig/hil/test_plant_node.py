"""The plant defends itself as a motor driver does, whatever the firmware under test sends."""

from hypothesis import given
from hypothesis import strategies as st

from firmware_model import codec
from firmware_model.formats import U_LSB_NM
from rig.hil.plant_node import ACTUATOR_LIMIT_NM, PlantNode, PlantRxReason
from rig.plant.simulator import PlantSim

LIMIT = round(ACTUATOR_LIMIT_NM / U_LSB_NM)  # 16384 raw
int16 = st.integers(-32768, 32767)


def _torque(counter: int, u1: int, u2: int, fault: bool = False, tick: int = 0) -> bytes:
    return codec.encode_torque(counter, u1, u2, False, False, fault, tick)


def test_all_zero_frame_is_applied_as_zero() -> None:
    plant = PlantNode(PlantSim())
    assert plant.on_frame(codec.TORQUE_ID, False, False, _torque(0, 0, 0)) == PlantRxReason.OK
    plant.step()
    assert plant.applied == (0, 0)
    assert plant.clamped_ticks == 0


def test_torque_beyond_the_actuator_limit_is_clamped_and_counted() -> None:
    plant = PlantNode(PlantSim())
    plant.on_frame(codec.TORQUE_ID, False, False, _torque(0, 32767, -32768))
    plant.step()
    assert plant.applied == (LIMIT, -LIMIT)
    assert plant.clamped_ticks == 1


def test_the_fault_flag_forces_zero_torque() -> None:
    plant = PlantNode(PlantSim())
    plant.on_frame(codec.TORQUE_ID, False, False, _torque(0, 1000, -1000, fault=True))
    plant.step()
    assert plant.applied == (0, 0)
    assert plant.fault_flag_ticks == 1


def test_error_and_remote_frames_are_counted_and_never_data() -> None:
    plant = PlantNode(PlantSim())
    good = _torque(0, 1000, 1000)
    assert plant.on_frame(codec.TORQUE_ID, False, False, good, True) == PlantRxReason.ERROR_FRAME
    assert plant.on_frame(codec.TORQUE_ID, False, True, good) == PlantRxReason.REMOTE_FRAME
    plant.step()
    assert plant.applied == (0, 0)
    assert plant.rx[PlantRxReason.ERROR_FRAME] == 1 and plant.rx[PlantRxReason.REMOTE_FRAME] == 1


def test_lockstep_refuses_a_torque_for_another_tick() -> None:
    plant = PlantNode(PlantSim())
    plant.expect_tick = 5
    assert plant.on_frame(codec.TORQUE_ID, False, False, _torque(0, 9, 9, tick=4)) == (
        PlantRxReason.WRONG_TICK
    )
    assert plant.on_frame(codec.TORQUE_ID, False, False, _torque(1, 9, 9, tick=5)) == (
        PlantRxReason.OK
    )
    assert plant.e2e_errors == 1


def test_a_frame_for_another_tick_does_not_move_the_counter_window() -> None:
    # An impostor that passes the 8-bit CRC (1 in 256 babbled frames do) with a random
    # counter and no current tick: before, it moved the window, so the genuine frames
    # after it were refused as stale (the babbling_node scenario). Only a refused frame
    # with the very next counter (a late answer) moves it now.
    plant = PlantNode(PlantSim())
    plant.expect_tick = 5
    assert plant.on_frame(codec.TORQUE_ID, False, False, _torque(0, 0, 0, tick=5)) == 0
    plant.expect_tick = 6
    impostor = _torque(4, 999, 999, tick=40000)
    assert plant.on_frame(codec.TORQUE_ID, False, False, impostor) == PlantRxReason.WRONG_TICK
    genuine = _torque(1, 7, 7, tick=6)
    assert plant.on_frame(codec.TORQUE_ID, False, False, genuine) == PlantRxReason.OK
    assert plant.rx[PlantRxReason.STALE] == 0 and plant.lost_frames == 0


@given(st.lists(st.tuples(int16, int16, st.booleans(), st.booleans()), max_size=50))
def test_applied_torque_never_exceeds_the_limit(cmds: list[tuple[int, int, bool, bool]]) -> None:
    plant = PlantNode(PlantSim())
    for k, (u1, u2, fault, is_error) in enumerate(cmds):
        plant.on_frame(codec.TORQUE_ID, False, False, _torque(k & 0xF, u1, u2, fault), is_error)
        plant.step()
        assert all(abs(u) <= LIMIT for u in plant.applied)
        if fault and not is_error:
            assert plant.applied == (0, 0)


def test_the_metrics_name_each_reason_by_its_own_count() -> None:
    import dataclasses

    from rig.hil.measure import _PLANT_RX_FIELDS
    from rig.hil.metrics import PlantRx

    plant = PlantNode(PlantSim())
    plant.rx = [10 * r + 1 for r in range(len(PlantRxReason))]  # a count each, all different
    rx = dataclasses.asdict(PlantRx(**dict(zip(_PLANT_RX_FIELDS, plant.rx, strict=True))))
    assert rx == {r.name.lower(): plant.rx[r] for r in PlantRxReason}


def _status(state: int) -> bytes:
    return codec.encode_status(state, 0, 0, 0, 0, 0)


def test_ticks_without_a_fresh_torque_are_counted() -> None:
    plant = PlantNode(PlantSim())
    plant.step()  # nothing came: the firmware sent none, or it was dropped
    for k in range(3):
        plant.on_frame(codec.TORQUE_ID, False, False, _torque(k, 0, 0, tick=k + 1))
        plant.step()
    plant.step()  # a tick without one again
    assert plant.no_fresh_torque_ticks == 2
    assert plant.fresh_torque_share() == 3 / 5


def test_a_late_torque_is_no_fresh_torque() -> None:
    plant = PlantNode(PlantSim())
    for _ in range(5):
        plant.step()
    plant.on_frame(codec.TORQUE_ID, False, False, _torque(0, 0, 0, tick=1))  # answers tick 1
    plant.step()  # tick 5: late
    assert plant.late_ticks == 1
    assert plant.no_fresh_torque_ticks == 6


def test_the_plant_learns_from_fwstatus_that_the_firmware_reached_run() -> None:
    plant = PlantNode(PlantSim())
    assert plant.fresh_torque_share() == 0.0  # before a step
    assert (plant.fw_state, plant.fw_reached_run) == (None, False)
    assert plant.on_frame(codec.STATUS_ID, False, False, _status(codec.FwState.INIT)) == (
        PlantRxReason.NOT_FOR_PLANT
    )
    assert (plant.fw_state, plant.fw_reached_run) == (codec.FwState.INIT, False)
    bogus = bytes([0x07]) + _status(0)[1:]  # State 7: no such state, no report
    assert codec.decode_status(bogus)[0] == 7
    plant.on_frame(codec.STATUS_ID, False, False, bogus)
    plant.on_frame(codec.STATUS_ID, True, False, _status(codec.FwState.RUN))  # extended ID
    plant.on_frame(codec.STATUS_ID, False, False, _status(codec.FwState.RUN)[:7])  # short
    assert (plant.fw_state, plant.fw_reached_run) == (codec.FwState.INIT, False)
    plant.on_frame(codec.STATUS_ID, False, False, _status(codec.FwState.RUN))
    plant.on_frame(codec.STATUS_ID, False, False, _status(codec.FwState.FAULT))
    assert (plant.fw_state, plant.fw_reached_run) == (codec.FwState.FAULT, True)
    assert plant.rx[PlantRxReason.NOT_FOR_PLANT] == 6  # counted as before: ignored


def test_the_plant_counts_each_report_of_the_firmware_entering_fault() -> None:
    plant = PlantNode(PlantSim())
    states = [codec.FwState.INIT, codec.FwState.FAULT, codec.FwState.FAULT,  # one entry
              codec.FwState.RUN, codec.FwState.FAULT, codec.FwState.INIT]  # fmt: skip
    counts = []
    for state in states:
        plant.on_frame(codec.STATUS_ID, False, False, _status(state))
        counts.append(plant.fw_fault_reports)
    assert counts == [0, 1, 1, 1, 2, 2]
