"""One run configuration: every option of ``rig.run`` reaches the config, and a firmware
child receives the parent's configuration whole (not a hand-built argument list)."""

import dataclasses
import json
import os
import sys
from pathlib import Path

import pytest

from firmware_model.params import SmcParams
from rig.hil.config import ConfigError, RunConfig, parse_bus_kwargs
from rig.run import build_parser, configure
from tests.conftest import NO_CHECKS

REPO = Path(__file__).resolve().parents[3]

# A valid, non-default value for every user-facing option (dest -> argv words).
NON_DEFAULT = {
    "iface": ["--iface", "vcan7"],
    "interface": ["-i", "udp_multicast"],
    "channel": ["-c", "239.74.163.9"],
    "bitrate": ["-b", "500000"],
    "bus_kwargs": ["--bus-kwargs", "port=43999", "hop_limit=2"],
    "dbc": ["--dbc", str(REPO / "dbc" / ".." / "dbc" / "tlfm.dbc")],
    "duration": ["--duration", "2.5"],
    "mode": ["--mode", "lockstep"],
    "role": ["--role", "plant"],
    "watchdog": ["--watchdog", "7"],
    "spin_us": ["--spin-us", "250"],
    "start_timeout": ["--start-timeout", "4.5"],
    "fault": ["--fault", "drop=0.05,seed=3"],
    "latch": ["--no-latch"],
    "seed": ["--seed", "5"],
    "scenario": ["--scenario", "bus_500k"],
    "expect": ["--expect", "theta1_final < 0.02"],
    "junit": ["--junit", "run.xml"],
    "log": ["--log", "run.asc"],
    "trace": ["--trace", "run.csv"],
    "metrics": ["--metrics", "run.json"],
    "plot": ["--plot", "run.png"],
    "report": ["--report", "report"],
    "live": ["--live", "239.74.163.77"],
    "live_port": ["--live-port", "43999"],
    "plotjuggler": ["--plotjuggler", "127.0.0.1:9870"],
    "force": ["--force"],
    "quiet": ["--quiet"],
    "zeta": ["--zeta", "0.2"],
    "k_sw": ["--k-sw", "0.02"],
    "u_max": ["--u-max", "0.4"],
    "phi": ["--phi", "0.05"],
}
# Not a user's option, or an action that runs nothing.
INTERNAL = {"help", "child_config", "ready_fd", "print_config", "list_scenarios"}
# Options that need others to be valid: a channel needs its interface; a plant or a
# firmware alone needs a bus that reaches another process (never the virtual bus).
PREREQUISITE = {
    "channel": NON_DEFAULT["interface"],
    "role": [*NON_DEFAULT["interface"], *NON_DEFAULT["channel"]],
    # A live view beside a udp_multicast bus needs a port of its own.
    "live": [*NON_DEFAULT["interface"], *NON_DEFAULT["channel"], *NON_DEFAULT["live_port"]],
}


def _user_dests() -> list[str]:
    return [a.dest for a in build_parser()._actions if a.dest not in INTERNAL]


def test_the_table_covers_every_option() -> None:
    # A new option without a row here fails: it must be shown to reach the config.
    assert sorted(_user_dests()) == sorted(NON_DEFAULT)


def _config(words: list[str]) -> RunConfig:
    # --fault in lock-step across processes is refused; give each option its own run.
    return configure(build_parser().parse_args(words))


@pytest.mark.parametrize("dest", sorted(NON_DEFAULT))
def test_every_option_changes_the_config(dest: str) -> None:
    base = PREREQUISITE.get(dest, [])
    words = [*base, *NON_DEFAULT[dest]]
    assert _config(words) != _config(base), f"{words} did not reach RunConfig"


@pytest.mark.parametrize("dest", sorted(NON_DEFAULT))
def test_child_receives_the_parents_config(dest: str, tmp_path: Path) -> None:
    # A child exists only on a bus that reaches other processes.
    bus = PREREQUISITE["role"] if dest not in ("iface", "interface", "channel") else []
    parent = _config([*PREREQUISITE.get(dest, bus), *NON_DEFAULT[dest]])
    want = parent.for_child(tmp_path / "fw.json")
    child_args = build_parser().parse_args(["--child-config", want.to_json()])
    assert configure(child_args) == want
    # What the child changes is only what makes it the firmware role.
    same = {f.name for f in dataclasses.fields(RunConfig)} - {
        "role", "log", "trace", "plot", "report", "metrics", "force", "quiet", "fault",
        "fault_stream", "live", "plotjuggler", "expect", "checks", "junit",
    }  # fmt: skip
    for name in same:
        assert getattr(want, name) == getattr(parent, name), name


def test_all_options_at_once_round_trip(tmp_path: Path) -> None:
    cfg = RunConfig(
        interface="udp_multicast",
        channel="239.74.163.9",
        bitrate=250_000,
        bus_kwargs=(("fd", True), ("hop_limit", 2), ("port", 43999)),
        duration=3.0,
        mode="realtime",
        role="both",
        watchdog=9,
        spin_us=0,
        fault="drop=0.1,outage=1.0s+0.02s,seed=5",
        latch=False,
        smc=SmcParams(zeta=0.3, k_sw=0.02, u_max=0.45, phi=0.1),
    )
    child = cfg.for_child(tmp_path / "m.json")
    assert RunConfig.from_json(child.to_json()) == child
    assert json.loads(child.to_json())["bitrate"] == 250_000
    assert child.bus_kwargs == cfg.bus_kwargs


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"bitrate": 0}, "--bitrate 0"),
        ({"bus_kwargs": (("channel", "x"),)}, "--bus-kwargs channel=...: channel has its own"),
        ({"bus_kwargs": (("port", None),)}, "--bus-kwargs port: None is not a number"),
        ({"watchdog": 0}, "--watchdog 0"),
        ({"spin_us": 1001}, "--spin-us 1001"),
        ({"mode": "fast"}, "mode 'fast'"),
        ({"fault": "drop=2"}, "--fault"),
        ({"fault": "babble=0x100@300000"}, "at most 5999 frames/s beside the rig's 3010"),
        ({"fault": "babble=0x100@2000", "bitrate": 500_000}, "at most 1494 frames/s"),
        ({"log": Path("x.zip")}, "--log x.zip"),
        ({"smc": SmcParams(k_sw=-1.0)}, "controller parameters"),
        ({"role": "plant"}, "--role plant needs a peer in another process"),
        ({"role": "firmware"}, "use -i udp_multicast"),
    ],
)
def test_invalid_config_is_refused_with_the_option_named(
    changes: dict[str, object], needle: str
) -> None:
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(")):
        RunConfig(**changes)  # type: ignore[arg-type]


def test_two_process_run_opens_the_childs_bus_at_the_parents_bitrate(
    tmp_path: Path, udp_port: str
) -> None:
    # Before the run configuration, -b never reached the child (it opened at 1 Mbit/s).
    # The bus kwargs reach it too: on another port than the parent's it would never answer.
    pytest.importorskip("msgpack", reason="python-can's udp_multicast needs msgpack")
    import subprocess

    metrics = tmp_path / "m.json"
    cmd = [
        sys.executable, "-m", "rig.run", "-i", "udp_multicast", "-c", "239.74.163.21",
        "--bus-kwargs", f"port={udp_port}", "--mode", "lockstep", "--duration", "0.2",
        "-b", "500000", "--quiet", *NO_CHECKS,
        "--metrics", str(metrics),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    p = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    m = json.loads(metrics.read_text())
    assert m["bitrate"] == 500_000
    assert m["firmware_process"]["role"] == "firmware"
    assert m["firmware_process"]["bitrate"] == 500_000
    assert m["bus_kwargs"] == {"port": int(udp_port)}
    assert m["firmware_process"]["bus_kwargs"] == {"port": int(udp_port)}


def test_bus_kwargs_are_typed_as_python_can_types_them() -> None:
    words = ["port=43114", "fd=True", "gain=0.5", "name=can-x", "off=false", "neg=-3"]
    assert parse_bus_kwargs(words) == (
        ("fd", True), ("gain", 0.5), ("name", "can-x"), ("neg", -3), ("off", False),
        ("port", 43114),
    )  # fmt: skip


@pytest.mark.parametrize(
    ("words", "needle"),
    [(["port"], "give key=value"), (["=3"], "give key=value"), (["a=1", "a=2"], "a given twice")],
)
def test_bad_bus_kwargs_are_refused(words: list[str], needle: str) -> None:
    with pytest.raises(ConfigError, match=needle):
        parse_bus_kwargs(words)
