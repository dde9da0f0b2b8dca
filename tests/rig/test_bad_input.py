"""The bad-input table: each input a user can type is refused in one line, never a
traceback, with the exit code of the table in ``rig.cli``, and nothing is written.

The rows are the bad-input table of docs/cli.md (section "Exit codes and bad input"), in the
same order.
"""

import ctypes
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from rig.cli import EXIT_RUN_FAILED, EXIT_USAGE

REPO = Path(__file__).resolve().parents[2]


def _has_module(name: str) -> bool:
    return importlib.util.find_spec(name) is not None


def _has_library(name: str) -> bool:
    try:
        ctypes.cdll.LoadLibrary(name)
    except OSError:
        return False
    return True


def _skip_if(condition: bool, reason: str) -> pytest.MarkDecorator:
    return pytest.mark.skipif(condition, reason=reason)


# (entry module, arguments ({tmp}: an empty folder), words in the one line, exit code)
BAD_INPUT = [
    ("rig.simulate", ["--duration", "0.0001"], "at least one tick (0.001)", EXIT_USAGE),
    ("rig.simulate", ["--duration", "nan"], "run.duration = nan: must be a number", EXIT_USAGE),
    ("rig.simulate", ["--batch", "4", "--seed", "-1"], "run.seed = -1: must be an integer >= 0",
     EXIT_USAGE),
    ("rig.simulate", ["--batch", "0"], "--batch: '0' must be an integer >= 1", EXIT_USAGE),
    ("rig.simulate", ["--batch", "2", "--workers", "0"], "--workers: '0' must be", EXIT_USAGE),
    ("rig.simulate", ["--batch", "2", "--spread", "-3"], "--spread -3.0: must be in [0, 100)",
     EXIT_USAGE),
    ("rig.simulate", ["--trace", "{tmp}/missing/x.csv"], "does not exist; create it first",
     EXIT_USAGE),
    ("rig.simulate", ["--controller", "f64", "--ranges", "--trace", "{tmp}/x.csv"],
     "--ranges instruments the q15 step", EXIT_USAGE),
    ("rig.run", ["--duration", "0.0001"], "at least one tick (0.001)", EXIT_USAGE),
    ("rig.run", ["--duration", "nan"], "run.duration = nan: must be a number", EXIT_USAGE),
    ("rig.run", ["--watchdog", "abc"], "invalid int value: 'abc'", EXIT_USAGE),
    ("rig.run", ["--fault", "garbage"], "unknown key 'garbage'", EXIT_USAGE),
    ("rig.run", ["-b", "-5"], "bus.bitrate = -5: must be a CAN bit rate", EXIT_USAGE),
    ("rig.run", ["-b", "7"], "bus.bitrate = 7: must be a CAN bit rate, one of 10000,", EXIT_USAGE),
    ("rig.run", ["-b", "250000"], "the rig's own 3010 frames/s need at least 334110 bit/s",
     EXIT_USAGE),
    ("rig.run", ["--dbc", "/nonexistent.dbc"], "bus.dbc = '/nonexistent.dbc': must be an existing",
     EXIT_USAGE),
    ("rig.run", ["--dbc", str(REPO / "ARCHITECTURE.md")], "cannot parse DBC", EXIT_USAGE),
    ("rig.run", ["--trace", "{tmp}/missing/x.csv"], "does not exist; create it first",
     EXIT_USAGE),
    ("rig.run", ["--role", "plant"], "use -i udp_multicast", EXIT_USAGE),
    ("rig.run", ["--role", "firmware"], "use -i udp_multicast", EXIT_USAGE),
    ("rig.run", ["--scenario", "{scen}/typo.toml"],
     "typo.toml: [bus] unknown key 'bitrte'; known: interface, channel, bitrate", EXIT_USAGE),
    ("rig.run", ["--scenario", "{scen}/type.toml"],
     "type.toml: [run] duration = 'long' must be a number", EXIT_USAGE),
    ("rig.run", ["--scenario", "{scen}/negative.toml"],
     "run.duration = -5.0: must be a number of s, at least one tick", EXIT_USAGE),
    ("rig.run", ["--scenario", "nosuch"], "--scenario nosuch: no such file or shipped scenario",
     EXIT_USAGE),
    ("rig.simulate", ["--scenario", "nosuch"], "no such file or shipped scenario", EXIT_USAGE),
    ("rig.run", ["--expect", "theta_final < 0.02"],
     "unknown metric 'theta_final'; close names: theta2_final, theta1_final", EXIT_USAGE),
    ("rig.run", ["--expect", "theta1_final < abc"], "'abc' is not a number", EXIT_USAGE),
    ("rig.simulate", ["--expect", "e2e_errors == 0"], "unknown metric 'e2e_errors'", EXIT_USAGE),
    ("rig.run", ["--bus-kwargs", "port"], "--bus-kwargs 'port': give key=value", EXIT_USAGE),
    ("rig.run", ["--bus-kwargs", "bitrate=5"], "key bitrate: it is a setting of its own",
     EXIT_USAGE),
    pytest.param(
        "rig.run", ["-i", "udp_multicast", "-c", "239.74.163.98", "--bus-kwargs", "port=70000"],
        "Port config must be inside 0-65535 range", EXIT_USAGE,
        marks=_skip_if(not _has_module("msgpack"), "udp_multicast needs msgpack"),
    ),
    ("rig.run", ["--ready-fd", "99"], "--ready-fd 99: not an open file descriptor", EXIT_USAGE),
    ("rig.run", ["--child-config", "{{"], "--child-config: not a run configuration",
     EXIT_USAGE),
    ("rig.run", ["--log", "{tmp}/x.pcap"], "unknown log format '.pcap'", EXIT_USAGE),
    ("rig.run", ["--log", "{tmp}/x.blf.gz"], ".blf compresses its own data", EXIT_USAGE),
    pytest.param(
        "rig.run", ["--log", "{tmp}/x.mf4"], "needs the asammdf package (the mf4 extra); "
        "install it (pip install '.[mf4]')", EXIT_USAGE,
        marks=_skip_if(_has_module("asammdf"), "asammdf is installed"),
    ),
    pytest.param(
        "rig.run", ["-i", "kvaser", "-c", "0"], "install Kvaser's CANlib", EXIT_USAGE,
        marks=_skip_if(_has_library("libcanlib.so"), "Kvaser CANlib is installed"),
    ),
    pytest.param(
        "rig.run", ["-i", "neovi", "-c", "0"], "install python-ics", EXIT_USAGE,
        marks=_skip_if(_has_module("ics"), "python-ics is installed"),
    ),
    pytest.param(
        "rig.run", ["-i", "pcan", "-c", "PCAN_USBBUS1"], "install PEAK's PCAN-Basic", EXIT_USAGE,
        marks=_skip_if(_has_library("libpcanbasic.so"), "PCAN-Basic is installed"),
    ),
]  # fmt: skip


def _run(module: str, args: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", module, *args, "--quiet"], capture_output=True, text=True,
        timeout=120, cwd=REPO,
    )  # fmt: skip


@pytest.fixture(scope="module")
def bad_scenarios(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """{scen}: scenario files with an unknown key, a value of the wrong type and one out
    of its range (refused before anything runs: no --duration is added to them)."""
    d = tmp_path_factory.mktemp("scen")
    (d / "typo.toml").write_text("[bus]\nbitrte = 500000\n")
    (d / "type.toml").write_text('[run]\nduration = "long"\n')
    (d / "negative.toml").write_text("[run]\nduration = -5\n")
    return d


@pytest.mark.parametrize(("module", "args", "words", "code"), BAD_INPUT)
def test_bad_input_is_one_line_and_its_exit_code(
    tmp_path: Path, bad_scenarios: Path, module: str, args: list[str], words: str, code: int
) -> None:
    argv = [a.replace("{tmp}", str(tmp_path)).replace("{scen}", str(bad_scenarios)) for a in args]
    if module == "rig.run" and "--duration" not in argv and "{scen}" not in " ".join(args):
        argv += ["--duration", "0.1"]
    r = _run(module, argv)
    assert r.returncode == code, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f"python -m {module}: error: "), r.stderr
    assert words in lines[0], r.stderr
    assert list(tmp_path.iterdir()) == [], "a refused run wrote something"


def test_a_write_error_is_one_line_not_a_traceback() -> None:
    r = _run("rig.run", ["--force", "--trace", "/dev/full", "--duration", "0.05"])
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert r.returncode == EXIT_RUN_FAILED
