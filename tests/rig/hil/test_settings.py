"""One check per value, on every path: every setting, given a value it refuses, is
refused with the same line whichever path brought it (the command line, a scenario
file, `rig.api.Scenario.replace`, a campaign spec's ``[set]``), with exit 2 or a
`SetupError`; a setting without an invalid example here fails the walk, unless it
accepts every value of its type (its metadata says why)."""

import json
import math
from pathlib import Path
from typing import Any

import pytest

from rig import cli
from rig.api import Scenario, SetupError
from rig.campaign import command
from rig.campaign.spec import SpecError, parse_spec
from rig.hil import settings, toml_writer
from rig.hil.config import RunConfig
from rig.hil.settings import ConfigError
from rig.run import PROG
from rig.run import main as run_main
from tests.conftest import UNCHECKED

NAN = math.nan
# An invalid value of every setting that refuses some (as TOML and Python give it), and
# the command line's words for it where the setting has an option.
INVALID: dict[str, tuple[Any, list[str] | None]] = {
    "plant.b_eq": (-1.0, None),
    "plant.k_stiff": (-1.0, None),
    "plant.j_eq": ([0.0, 0.092], None),
    "plant.j_link": ([0.0, 0.00933], None),
    "plant.payload": ([-0.01, 0.0], None),
    "plant.x0": ({"th1": NAN}, None),
    "controller.zeta": (-1.0, ["--zeta", "-1"]),
    "controller.k_sw": (0.0, ["--k-sw", "0"]),
    "controller.u_max": (-0.5, ["--u-max", "-0.5"]),
    "controller.phi": (-0.1, ["--phi", "-0.1"]),
    "controller.b_eq": (-1.0, None),
    "controller.k_stiff": (-1.0, None),
    "controller.j_eq": ([0.0, 0.092], None),
    "calibrate.schedule": (["controller.zeta=0.2"], ["--calibrate", "controller.zeta=0.2"]),
    "supervisor.watchdog": (0, ["--watchdog", "0"]),
    "run.mode": ("fast", ["--mode", "fast"]),
    "run.role": ("boss", ["--role", "boss"]),
    "run.duration": (-5.0, ["--duration", "-5"]),
    "run.seed": (-1, ["--seed", "-1"]),
    "run.spin_us": (1001, ["--spin-us", "1001"]),
    "run.start_timeout": (0.0, ["--start-timeout", "0"]),
    "bus.interface": ("nosuchbus", ["-i", "nosuchbus"]),
    "bus.bitrate": (7, ["-b", "7"]),
    "bus.kwargs": ({"bitrate": 5}, ["--bus-kwargs", "bitrate=5"]),
    "bus.dbc": ("/nonexistent.dbc", ["--dbc", "/nonexistent.dbc"]),
    "faults.spec": ("drop=2", ["--fault", "drop=2"]),
    "outputs.log": ("x.zip", ["--log", "x.zip"]),
    "outputs.plot": ("x.jpg", ["--plot", "x.jpg"]),
    "outputs.daq": ("x.csv", ["--daq", "x.csv"]),
    "daq.measure": (["nosuch"], ["--measure", "nosuch"]),
    "live.group": ("10.0.0.1", ["--live", "10.0.0.1"]),
    "live.port": (0, ["--live-port", "0"]),
    "live.plotjuggler": ("nohost", ["--plotjuggler", "nohost"]),
    "expect.checks": (["nosuch < 1"], ["--expect", "nosuch < 1"]),
    "expect.firmware_ran": (1.5, None),
    "expect.fault_within_ticks": (-1, None),
    "expect.settle_time_s": (-1.0, None),
    "expect.settle_band_rad": (-1.0, None),
    "expect.phi_abs_max": (0.0, None),
    "expect.u_abs_max": (-1.0, None),
    "expect.deadline_misses": (-1, None),
    "expect.latency_us_p99": (-1.0, None),
    "expect.e2e_errors": (-1, None),
}
# Settings another needs to be checked at all (a settling time needs its band).
NEEDS = {"expect.settle_time_s": {"expect.settle_band_rad": 0.02}}
# The bases a campaign may set a setting over: the first whose fields have it.
CAMPAIGN_BASES = ("paper", "sensor_loss")
# A few values beside the table's, refused the same way on every path.
MORE = {
    "bus.bitrate": [(250_000, ["-b", "250000"]), (1_000_001, ["-b", "1000001"])],
    "run.duration": [(0.0001, ["--duration", "0.0001"]), (NAN, ["--duration", "nan"])],
    "calibrate.schedule": [
        (["controller.zeta=-1@5s"], ["--calibrate", "controller.zeta=-1@5s"]),
        (["controller.zeta=0.2@15s"], ["--calibrate", "controller.zeta=0.2@15s"]),
        (["controller.j_eq=0.1@5s"], ["--calibrate", "controller.j_eq=0.1@5s"]),
        (["controller.zeta=0.2@1.0005s"], ["--calibrate", "controller.zeta=0.2@1.0005s"]),
        (["controller.phi=0.1@1s"], ["--calibrate", "controller.phi=0.1@1s"]),
    ],
}
ALL = settings.names(RunConfig)


def _any_value(name: str) -> str:
    return settings.meta(ALL[name][1]).any_value


def test_every_setting_has_an_invalid_example_or_says_why_it_has_none() -> None:
    untested = [n for n in ALL if n not in INVALID and not _any_value(n)]
    assert untested == [], f"give these an invalid example: {untested}"
    both = [n for n in INVALID if _any_value(n)]
    assert both == [], f"these say they accept every value, yet refuse one: {both}"
    assert set(INVALID) <= set(ALL)


def _line(name: str, value: Any) -> str:
    """The one line: the setting's own refusal of the value."""
    held = {k: settings.coerce(RunConfig, k, v) for k, v in NEEDS.get(name, {}).items()}
    held[name] = settings.coerce(RunConfig, name, value)
    with pytest.raises(ConfigError) as e:
        settings.build(RunConfig, held)
    return str(e.value)


def _cases() -> list[tuple[str, Any, list[str] | None]]:
    out = [(n, v, words) for n, (v, words) in INVALID.items()]
    out += [(n, v, words) for n, more in MORE.items() for v, words in more]
    return out


CASES = _cases()
IDS = [f"{n}={v!r}" for n, v, _ in CASES]


def _rig_run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = cli.run_main(PROG, run_main, argv)
    return code, capsys.readouterr().err


def _has_option(name: str) -> bool:
    return bool(settings.meta(ALL[name][1]).option)


@pytest.mark.parametrize(("name", "value", "words"), CASES, ids=IDS)
def test_the_command_line_refuses_it_in_the_settings_line(
    name: str, value: Any, words: list[str] | None, capsys: pytest.CaptureFixture[str]
) -> None:
    assert (words is not None) == _has_option(name), "an option needs its words, and only one"
    if words is None:
        pytest.skip(f"{name} has no option")
    code, err = _rig_run(words, capsys)
    assert (code, err) == (cli.EXIT_USAGE, f"{PROG}: error: {_line(name, value)}\n")


def _toml_doc(name: str, value: Any) -> dict[str, Any]:
    doc: dict[str, Any] = {}
    for k, v in {**NEEDS.get(name, {}), name: value}.items():
        section, key = k.split(".")
        doc.setdefault(section, {})[key] = v
    return doc


@pytest.mark.parametrize(("name", "value", "words"), CASES, ids=IDS)
def test_a_scenario_file_refuses_it_in_the_same_line(
    name: str, value: Any, words: list[str] | None, tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    if not settings.meta(ALL[name][1]).toml:
        pytest.skip(f"{name} is no key of the scenario file")
    path = tmp_path / "bad.toml"
    path.write_text(toml_writer.dumps(_toml_doc(name, value)), encoding="utf-8")
    code, err = _rig_run(["--scenario", str(path)], capsys)
    assert (code, err) == (cli.EXIT_USAGE, f"{PROG}: error: {_line(name, value)}\n")


@pytest.mark.parametrize(("name", "value", "words"), CASES, ids=IDS)
def test_scenario_replace_refuses_it_in_the_same_line(
    name: str, value: Any, words: list[str] | None
) -> None:
    with pytest.raises(SetupError) as e:  # over no checks, as the file's: the value alone
        Scenario(UNCHECKED).replace({**NEEDS.get(name, {}), name: value})
    assert str(e.value) == _line(name, value)


def _toml_value(v: Any) -> str:
    if isinstance(v, float) and math.isnan(v):
        return "nan"
    return json.dumps(v)


def _campaign_field(name: str, value: Any) -> tuple[str, Any]:
    """The campaign's field of a setting: a pair's link 1, a state of x0."""
    if isinstance(value, dict) and name == "plant.x0":
        ((state, v),) = value.items()
        return f"plant.x0.{state}", v
    if isinstance(value, list) and name != "expect.checks":
        return f"{name}[0]", value[0]
    return name, value


def _campaign_base(field: str) -> str | None:
    for base in CAMPAIGN_BASES:
        if field in parse_spec(f'base = "{base}"').base:
            return base
    return None


@pytest.mark.parametrize(("name", "value", "words"), CASES, ids=IDS)
def test_a_campaign_spec_refuses_it_in_the_same_line(
    name: str, value: Any, words: list[str] | None
) -> None:
    field, v = _campaign_field(name, value)
    base = _campaign_base(field)
    if base is None:  # outputs, the live view, the bus's and the run's own: the campaign's
        pytest.skip(f"a campaign does not set {name}")
    text = f'base = "{base}"\n[set]\n"{field}" = {_toml_value(v)}\n'
    with pytest.raises(SpecError) as e:
        parse_spec(text, "bad.toml")
    assert str(e.value) == f"bad.toml: [set] {_line(name, value)}"


def test_the_campaign_paths_are_the_settings_a_campaign_decides_not() -> None:
    # What a campaign has no path for: it decides it itself (a private bus, no files).
    no_path = {n for n, v, _ in CASES if _campaign_base(_campaign_field(n, v)[0]) is None}
    assert no_path == {
        "run.mode", "run.role", "run.spin_us", "run.start_timeout", "bus.interface",
        "bus.kwargs", "bus.dbc", "outputs.log", "outputs.plot", "live.group", "live.port",
        "live.plotjuggler", "expect.checks", "calibrate.schedule",
        "daq.measure", "outputs.daq",
    }  # fmt: skip


def test_a_campaign_refuses_it_with_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text('base = "paper"\n[set]\n"run.duration" = -5.0\n', encoding="utf-8")
    code = cli.run_main(command.PROG, command.main, [str(spec), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == cli.EXIT_USAGE
    assert err == f"{command.PROG}: error: {spec}: [set] {_line('run.duration', -5.0)}\n"
    assert not (tmp_path / "o").exists()
