"""BatchedMF4Writer writes what python-can's own MF4Writer writes, read back by its reader."""

import pytest

can = pytest.importorskip("can")

from rig.hil import can_internals  # noqa: E402
from rig.hil.mf4log import BatchedMF4Writer  # noqa: E402

if not can_internals.asammdf_loaded():
    pytest.skip("asammdf (the mf4 extra) is missing", allow_module_level=True)

T0 = 1_765_000_000.0  # a wall-clock time, as a real-time run stamps


def frames(t0: float) -> list[can.Message]:
    """Data frames (standard, extended, FD, rx and tx), error and remote frames, in time order."""
    msgs = []
    for i in range(700):  # more than one flush's worth
        t = t0 + i * 1e-3
        kind = i % 7
        if kind == 5:
            msgs.append(can.Message(timestamp=t, arbitration_id=0x155, is_remote_frame=True, dlc=3))
        elif kind == 6:
            msgs.append(can.Message(timestamp=t, is_error_frame=True, dlc=0, channel=1))
        elif kind == 4:
            data = bytes(range(i % 7, i % 7 + 12))
            msgs.append(
                can.Message(timestamp=t, arbitration_id=0x1ABCDE, is_extended_id=True, data=data,
                            is_fd=True, bitrate_switch=True, channel=1)
            )  # fmt: skip
        else:
            data = bytes((i + k) & 0xFF for k in range(8))
            msgs.append(
                can.Message(timestamp=t, arbitration_id=0x110 + kind, data=data, is_rx=kind != 0,
                            channel=1)
            )  # fmt: skip
    return msgs


def write(writer: can.io.generic.MessageWriter, msgs: list[can.Message], flush_every: int) -> None:
    for i, msg in enumerate(msgs, start=1):
        writer.on_message_received(msg)
        if flush_every and i % flush_every == 0:
            writer.flush_batch()
    writer.stop()


@pytest.mark.parametrize("t0", [T0, 0.0], ids=["wall clock", "tick time"])
def test_batched_writer_matches_python_cans_writer(tmp_path, t0):
    msgs = frames(t0)
    theirs, ours = tmp_path / "theirs.mf4", tmp_path / "ours.mf4"
    if t0 == T0:
        write(can.MF4Writer(str(theirs)), msgs, 0)
        expected = list(can.LogReader(str(theirs)))
    else:  # python-can's writer counts tick time from the wall clock: 1e-7 s off
        expected = msgs
    write(BatchedMF4Writer(str(ours)), msgs, 300)
    got = list(can.LogReader(str(ours)))
    assert len(got) == len(msgs)
    for mine, want in zip(got, expected, strict=True):
        # The reader gives a frame without a channel channel 0, as python-can's does.
        same = mine.equals(want, timestamp_delta=1e-6, check_channel=False)
        assert same and mine.channel == (want.channel or 0), (mine, want)


def test_tick_times_are_kept_to_the_bit(tmp_path):
    msgs = frames(0.0)
    path = tmp_path / "ticks.mf4"
    write(BatchedMF4Writer(str(path)), msgs, 300)
    got = [m.timestamp for m in can.LogReader(str(path))]
    assert got == [m.timestamp for m in msgs]


def test_nothing_reaches_the_file_before_stop(tmp_path):
    path = tmp_path / "run.mf4"
    w = BatchedMF4Writer(str(path))
    for msg in frames(0.0)[:600]:
        w.on_message_received(msg)
    w.flush_batch()
    assert path.stat().st_size == 0  # asammdf writes the file at stop (a SIGKILL: empty)
    w.stop()
    assert len(list(can.LogReader(str(path)))) == 600


def test_without_python_cans_internals_the_writer_is_python_cans_own(tmp_path, monkeypatch):
    # A python-can whose MF4Writer lacks `_start_time`: every frame goes through its own
    # on_message_received, one at a time; the file holds the same frames.
    msgs = frames(T0)
    batched, plain = tmp_path / "batched.mf4", tmp_path / "plain.mf4"
    write(BatchedMF4Writer(str(batched)), msgs, 300)
    monkeypatch.setattr(can_internals, "MF4_ATTRS", ("_mdf", "_start_time_gone"))
    w = BatchedMF4Writer(str(plain))
    assert not w.batched
    write(w, msgs, 300)
    want, got = list(can.LogReader(str(batched))), list(can.LogReader(str(plain)))
    assert len(got) == len(want) == len(msgs)
    for mine, ref in zip(got, want, strict=True):
        assert mine.equals(ref, timestamp_delta=1e-6), (mine, ref)
