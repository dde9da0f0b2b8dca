"""Every ``--log`` format round trip: a lock-step ``rig.run`` writes it, ``rig.replay`` reads
it back (exit 0, every frame), python-can's reader counts the same frames.

Runs are in-process and short (0.5 s: 500 ticks, 1,505 frames); the replay compares
the Python model only (the C twin's replay is tests/rig/test_replay.py's).
The ``.mf4`` cases skip without asammdf (the ``mf4`` extra).
"""

import gzip
import json
import re
from pathlib import Path

import can
import pytest

from rig import cli
from rig.hil.can_internals import asammdf_loaded
from rig.replay import PROG as REPLAY
from rig.replay import main as replay_main
from rig.run import PROG as RUN
from rig.run import main as run_main
from tests.conftest import NO_CHECKS

TICKS = 500
HAVE_ASAMMDF = asammdf_loaded()
needs_asammdf = pytest.mark.skipif(not HAVE_ASAMMDF, reason="asammdf (the mf4 extra) is missing")
FORMATS = [
    ".asc",
    ".asc.gz",
    ".blf",
    ".csv",
    ".csv.gz",
    ".log",
    ".log.gz",
    ".trc",
    ".trc.gz",
    pytest.param(".mf4", marks=needs_asammdf),
]


def record(log: Path, *extra: str) -> dict:
    """A lock-step run of TICKS logged to ``log``; its metrics."""
    metrics = log.with_name(log.name + ".json")
    argv = [*NO_CHECKS, "--mode", "lockstep", "--duration", str(TICKS / 1000), "--quiet"]
    argv += ["--log", str(log)]
    assert run_main([*argv, "--metrics", str(metrics), *extra]) == cli.EXIT_OK
    return json.loads(metrics.read_text())


def replay(capsys: pytest.CaptureFixture[str], log: Path) -> tuple[int, str]:
    code = cli.run_main(REPLAY, replay_main, [str(log), "--python-only"])
    got = capsys.readouterr()
    return code, got.out + got.err


@pytest.mark.parametrize("suffix", FORMATS)
def test_a_log_round_trips_through_rig_replay(tmp_path, capsys, suffix):
    log = tmp_path / f"run{suffix}"
    m = record(log)
    frames = m["logged_frames"]
    assert frames == 3 * TICKS + TICKS // 100  # two sensor frames and a torque, FwStatus
    code, out = replay(capsys, log)
    assert code == cli.EXIT_OK, out
    assert re.search(rf"^replay {re.escape(str(log))}: {frames} frames,", out, flags=re.M), out
    assert f"python model: {TICKS} of {TICKS} ticks agree\n" in out
    assert len(list(can.LogReader(str(log)))) == frames


@pytest.mark.parametrize("suffix", [".log", ".csv"])
def test_gzip_holds_the_plain_logs_bytes_and_repeats(tmp_path, suffix):
    # Lock-step stamps tick time, so the text is the same run after run; the gzip
    # header carries the name but no time stamp, so the compressed file is too.
    plain = tmp_path / f"run{suffix}"
    record(plain)
    gzipped = []
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        gzipped.append(tmp_path / folder / f"run{suffix}.gz")
        record(gzipped[-1])
    a, b = (p.read_bytes() for p in gzipped)
    assert gzip.decompress(a) == plain.read_bytes()  # a whole gzip file: trailer and all
    assert a == b


def _one_refusal(capsys, argv: list[str], *words: str) -> None:
    assert cli.run_main(RUN, run_main, argv) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for word in words:
        assert word in err, err


def test_mf4_without_asammdf_is_one_line_naming_the_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(can.io.mf4, "asammdf", None)  # as python-can sees a missing asammdf
    log = tmp_path / "run.mf4"
    argv = ["--mode", "lockstep", *NO_CHECKS, "--duration", "0.1", "--log", str(log), "--quiet"]
    _one_refusal(capsys, argv, f"--log {log}", "needs the asammdf package", "pip install '.[mf4]'")
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_replaying_mf4_without_asammdf_is_one_line(tmp_path, capsys, monkeypatch):
    log = tmp_path / "run.mf4"
    log.write_bytes(b"MDF     4.10    ")
    monkeypatch.setattr(can.io.mf4, "asammdf", None)
    code, out = replay(capsys, log)
    assert code == cli.EXIT_USAGE
    assert "to read MF4" in out and "pip install '.[mf4]'" in out and out.count("\n") == 1


@pytest.mark.parametrize("suffix", [".blf.gz", ".mf4.gz", ".pcap.gz"])
def test_a_gzipped_binary_or_unknown_format_is_refused_before_anything_opens(
    tmp_path, capsys, suffix
):
    log = tmp_path / f"run{suffix}"
    argv = ["--mode", "lockstep", *NO_CHECKS, "--duration", "0.1", "--log", str(log), "--quiet"]
    _one_refusal(capsys, argv, f"outputs.log = '{log}'")
    assert list(tmp_path.iterdir()) == []
