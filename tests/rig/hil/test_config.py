"""One run configuration: every option of ``rig.run`` reaches the config, and a firmware
child receives the parent's configuration whole (not a hand-built argument list)."""

import json
import os
import sys
from pathlib import Path

import pytest

from rig.hil import settings
from rig.hil.config import RunConfig, parse_bus_kwargs
from rig.hil.settings import ConfigError
from rig.run import build_parser, configure
from tests.conftest import NO_CHECKS

REPO = Path(__file__).resolve().parents[3]

# A valid, non-default value for every user-facing option (dest -> argv words).
NON_DEFAULT = {
    "iface": ["--iface", "vcan7"],
    "bus.interface": ["-i", "udp_multicast"],
    "bus.channel": ["-c", "239.74.163.9"],
    "bus.bitrate": ["-b", "500000"],
    "bus.kwargs": ["--bus-kwargs", "port=43999", "hop_limit=2"],
    "bus.dbc": ["--dbc", str(REPO / "dbc" / ".." / "dbc" / "tlfm.dbc")],
    "run.duration": ["--duration", "2.5"],
    "run.mode": ["--mode", "lockstep"],
    "run.role": ["--role", "plant"],
    "supervisor.watchdog": ["--watchdog", "7"],
    "run.spin_us": ["--spin-us", "250"],
    "run.start_timeout": ["--start-timeout", "4.5"],
    "faults.spec": ["--fault", "drop=0.05,seed=3"],
    "supervisor.latch": ["--no-latch"],
    "run.seed": ["--seed", "5"],
    "scenario": ["--scenario", "bus_500k"],
    "expect.checks": ["--expect", "theta1_final < 0.02"],
    "outputs.junit": ["--junit", "run.xml"],
    "outputs.log": ["--log", "run.asc"],
    "outputs.trace": ["--trace", "run.csv"],
    "outputs.metrics": ["--metrics", "run.json"],
    "outputs.plot": ["--plot", "run.png"],
    "outputs.report": ["--report", "report"],
    "live.group": ["--live", "239.74.163.77"],
    "live.port": ["--live-port", "43999"],
    "live.plotjuggler": ["--plotjuggler", "127.0.0.1:9870"],
    "outputs.force": ["--force"],
    "outputs.quiet": ["--quiet"],
    "controller.zeta": ["--zeta", "0.2"],
    "controller.k_sw": ["--k-sw", "0.02"],
    "controller.u_max": ["--u-max", "0.4"],
    "controller.phi": ["--phi", "0.05"],
    "calibrate.schedule": ["--calibrate", "controller.zeta=0.2@1s"],
    "outputs.daq": ["--daq", "d.mf4"],
    "daq.measure": ["--measure", "u1", "s1"],
}
# Not a user's option, or an action that runs nothing.
INTERNAL = {"help", "child_config", "ready_fd", "print_config", "list_scenarios"}
# Options that need others to be valid: a channel needs its interface; a plant or a
# firmware alone needs a bus that reaches another process (never the virtual bus).
PREREQUISITE = {
    "bus.channel": NON_DEFAULT["bus.interface"],
    "run.role": [*NON_DEFAULT["bus.interface"], *NON_DEFAULT["bus.channel"]],
    # The XCP master runs in lock-step; a DAQ file records the measurements named.
    # (On a bus to another process, where a child gets the configuration.)
    "calibrate.schedule": [*NON_DEFAULT["bus.interface"], "--mode", "lockstep"],
    "outputs.daq": [*NON_DEFAULT["bus.interface"], "--mode", "lockstep", "--measure", "u1"],
    "daq.measure": [*NON_DEFAULT["bus.interface"], "--mode", "lockstep"],
    # A live view beside a udp_multicast bus needs a port of its own.
    "live.group": [
        *NON_DEFAULT["bus.interface"], *NON_DEFAULT["bus.channel"], *NON_DEFAULT["live.port"],
    ],
}  # fmt: skip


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
    bus = PREREQUISITE["run.role"] if dest not in ("iface", "bus.interface", "bus.channel") else []
    parent = _config([*PREREQUISITE.get(dest, bus), *NON_DEFAULT[dest]])
    want = parent.for_child(tmp_path / "fw.json")
    child_args = build_parser().parse_args(["--child-config", want.to_json()])
    assert configure(child_args) == want
    # What the child changes is only what makes it the firmware role (the plant's XCP
    # master downloads the calibrations).
    changed = {"run.role", "run.fault_stream", "calibrate.schedule", "daq.measure"} | {
        name for name in settings.names(RunConfig)
        if name.startswith(("outputs.", "live.", "faults.", "expect."))
    }  # fmt: skip
    for name in settings.names(RunConfig).keys() - changed:
        section, key = name.split(".")
        assert getattr(getattr(want, section), key) == getattr(getattr(parent, section), key)


def test_all_options_at_once_round_trip(tmp_path: Path) -> None:
    cfg = settings.build(RunConfig, {
        "bus.interface": "udp_multicast",
        "bus.channel": "239.74.163.9",
        "bus.bitrate": 500_000,
        "bus.kwargs": (("fd", True), ("hop_limit", 2), ("port", 43999)),
        "run.duration": 3.0,
        "run.mode": "realtime",
        "run.role": "both",
        "supervisor.watchdog": 9,
        "run.spin_us": 0,
        "faults.spec": "drop=0.1,outage=1.0s+0.02s,seed=5",
        "supervisor.latch": False,
        "controller.zeta": 0.3, "controller.k_sw": 0.02, "controller.u_max": 0.45,
        "controller.phi": 0.1,
    })  # fmt: skip
    child = cfg.for_child(tmp_path / "m.json")
    assert RunConfig.from_json(child.to_json()) == child
    assert json.loads(child.to_json())["bus"]["bitrate"] == 500_000
    assert child.bus.kwargs == cfg.bus.kwargs


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"bus.bitrate": 0}, "bus.bitrate = 0: must be a CAN bit rate"),
        ({"bus.kwargs": (("channel", "x"),)}, "key channel: it is a setting of its own"),
        ({"bus.kwargs": (("port", None),)}, "key port: None is not a number"),
        ({"supervisor.watchdog": 0}, "supervisor.watchdog = 0: must be an integer in 1..255"),
        ({"run.spin_us": 1001}, "run.spin_us = 1001"),
        ({"run.mode": "fast"}, "run.mode = 'fast': must be one of realtime, lockstep"),
        ({"faults.spec": "drop=2"}, "faults.spec = 'drop=2'"),
        ({"faults.spec": "babble=0x100@300000"}, "at most 5999 frames/s beside the rig's 3010"),
        ({"faults.spec": "babble=0x100@2000", "bus.bitrate": 500_000}, "at most 1494 frames/s"),
        ({"outputs.log": Path("x.zip")}, "outputs.log = 'x.zip'"),
        ({"controller.k_sw": -1.0}, "controller.k_sw = -1: must be > 0"),
        ({"run.role": "plant"}, "--role plant needs a peer in another process"),
        ({"run.role": "firmware"}, "use -i udp_multicast"),
    ],
)
def test_invalid_config_is_refused_with_the_setting_named(
    changes: dict[str, object], needle: str
) -> None:
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(")):
        settings.build(RunConfig, changes)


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
