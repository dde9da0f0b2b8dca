"""Scenario files: every key reaches the run configuration, bad files are refused in one
line, the printed configuration reads back to the same configuration and the same trace,
and the bus comes from the command line, then the scenario, then python-can's own
configuration, then the in-process virtual bus."""

import json
import math
import tomllib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rig import scenarios
from rig.hil import toml_writer
from rig.hil.config import RunConfig
from rig.hil.scenario_file import (
    ScenarioError,
    default_checks,
    load_scenario,
    scenario_config,
    sections,
)
from rig.run import build_parser, configure
from tests.conftest import RunModule

# A valid, non-default value for every scenario key (section -> key -> TOML text).
NON_DEFAULT: dict[str, dict[str, str]] = {
    "plant": {
        "b_eq": "2.5", "k_stiff": "19.0", "j_eq": "[0.1, 0.09]", "j_link": "[0.002, 0.009]",
        "payload": "[0.01, 0.02]", "x0": "{ph1 = 0.05}",
    },
    "controller": {
        "zeta": "0.2", "k_sw": "0.02", "u_max": "0.4", "phi": "0.05", "b_eq": "2.0",
        "k_stiff": "20.0", "j_eq": "[0.1, 0.093]",
    },
    "calibrate": {"schedule": '["controller.zeta=0.2@1s"]'},
    "daq": {"measure": '["u1", "s1"]'},
    "supervisor": {"watchdog": "7", "latch": "false"},
    "run": {
        "mode": '"lockstep"', "role": '"plant"', "duration": "2.5", "seed": "9",
        "spin_us": "250", "start_timeout": "4.5",
    },
    "bus": {
        "interface": '"udp_multicast"', "channel": '"239.74.163.9"', "bitrate": "500000",
        "kwargs": "{port = 43999}", "dbc": '"dbc/../dbc/tlfm.dbc"',
    },
    "faults": {"spec": '"drop=0.05"', "outage": "[{start = 1.0, end = 1.2}]"},
    "outputs": {
        "trace": '"t.csv"', "log": '"l.asc"', "metrics": '"m.json"', "plot": '"p.png"',
        "junit": '"j.xml"', "daq": '"d.mf4"',
    },
    "expect": {
        "checks": '["theta1_final < 0.02"]', "no_fault": "true", "fault_within_ticks": "3",
        "settle_time_s": "11.0", "settle_band_rad": "0.02", "phi_abs_max": "1e-4",
        "u_abs_max": "0.3", "deadline_misses": "3", "latency_us_p99": "900.0",
        "e2e_errors": "1", "firmware_ran": "0.5",
    },
}  # fmt: skip
# Keys that need others: a role of its own needs a bus to another process; a channel
# needs its interface; a FAULT expected within N ticks is not also "no FAULT"; a settle
# time needs its band; faults in lock-step need one process.
PREREQUISITE: dict[tuple[str, str], str] = {
    ("run", "role"): '[bus]\ninterface = "udp_multicast"\nchannel = "239.74.163.9"\n',
    ("bus", "channel"): '[bus]\ninterface = "udp_multicast"\n',
    ("expect", "settle_time_s"): "[expect]\nsettle_band_rad = 0.02\n",
    # The rig's XCP master runs in lock-step; a DAQ file and its measurements go together.
    ("calibrate", "schedule"): '[run]\nmode = "lockstep"\n',
    ("outputs", "daq"): '[run]\nmode = "lockstep"\n[daq]\nmeasure = ["u1"]\n',
    ("daq", "measure"): '[run]\nmode = "lockstep"\n',
}
# A role of its own has no trace, plot or expectations: those keys are walked with role both.
REPO = Path(__file__).resolve().parents[3]


def _file(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _config(*argv: str) -> RunConfig:
    return configure(build_parser().parse_args(list(argv)))


def test_the_table_covers_every_key() -> None:
    assert {s: set(keys) for s, keys in sections().items()} == {
        s: set(keys) for s, keys in NON_DEFAULT.items()
    }


def _one_key(section: str, key: str) -> str:
    pre = PREREQUISITE.get((section, key), "")
    if pre.startswith(f"[{section}]"):
        return f"{pre}{key} = {NON_DEFAULT[section][key]}\n"
    return f"{pre}[{section}]\n{key} = {NON_DEFAULT[section][key]}\n"


@pytest.mark.parametrize(
    ("section", "key"), [(s, k) for s, keys in NON_DEFAULT.items() for k in keys]
)
def test_every_key_changes_the_config(tmp_path: Path, section: str, key: str) -> None:
    base = PREREQUISITE.get((section, key), "")
    with_key = _config("--scenario", str(_file(tmp_path, _one_key(section, key))))
    without = _config("--scenario", str(_file(tmp_path, base, "base.toml")))
    assert with_key != without, f"[{section}] {key} did not reach RunConfig"


@pytest.mark.parametrize("name", scenarios.names())
def test_a_printed_config_reads_back_to_the_same_config(tmp_path: Path, name: str) -> None:
    cfg = _config("--scenario", name)
    printed = _file(tmp_path, toml_writer.dumps(cfg.document()))
    again = _config("--scenario", str(printed))
    assert again == cfg
    assert again.document() == cfg.document()


def test_the_child_gets_the_effective_scenario(tmp_path: Path) -> None:
    text = (
        '[bus]\ninterface = "udp_multicast"\nchannel = "239.74.163.9"\n'
        "kwargs = {port = 43999}\n[plant]\npayload = [0.01, 0.02]\n"
        "[controller]\nzeta = 0.2\n[supervisor]\nwatchdog = 5\n"
    )
    cfg = _config("--scenario", str(_file(tmp_path, text)), "--watchdog", "6")
    child = RunConfig.from_json(cfg.for_child(tmp_path / "fw.json").to_json())
    assert child.controller == cfg.controller and child.controller.zeta == 0.2
    assert child.supervisor.watchdog == 6  # the command line over the scenario
    assert child.bus.kwargs == (("port", 43999),)
    assert child.plant.params == cfg.plant.params


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("[plantt]\nb_eq = 1.0\n", ["unknown section [plantt]", "sections: plant, controller"]),
        ("[bus]\nbitrte = 5\n", ["[bus] unknown key 'bitrte'", "known: interface"]),
        ("[run]\nduration = 'long'\n", ["[run] duration = 'long' must be a number"]),
        ("[supervisor]\nlatch = 1\n", ["[supervisor] latch = 1 must be true or false"]),
        ("[plant]\nj_eq = [1.0]\n", ["[plant] j_eq = [1.0] must be a list of 2 numbers"]),
        ("[plant.x0]\nth3 = 1.0\n", ["[plant] x0", "unknown state 'th3'"]),
        ("[faults]\noutage = [{start = 2.0, end = 1.0}]\n", ["needs 0 <= start < end"]),
        ("[expect]\nchecks = 'theta1_final < 1'\n", ["must be a list of strings"]),
        ("[run\n", ["not TOML"]),
    ],
)
def test_a_bad_file_is_one_line_naming_the_file_and_the_key(
    tmp_path: Path, text: str, words: list[str]
) -> None:
    path = _file(tmp_path, text)
    with pytest.raises(ScenarioError) as e:
        load_scenario(path)
    line = str(e.value)
    assert "\n" not in line
    assert line.startswith(f"scenario {path}: ")
    for word in words:
        assert word in line


@given(
    st.dictionaries(
        st.from_regex(r"[a-z_][a-z0-9_]{0,8}", fullmatch=True),
        st.one_of(
            st.booleans(),
            st.integers(-(2**63), 2**63 - 1),
            st.floats(allow_nan=False),
            st.text(),
            st.lists(st.floats(allow_nan=False, allow_infinity=False), max_size=3),
        ),
        max_size=6,
    )
)
def test_the_toml_writer_round_trips(values: dict[str, Any]) -> None:
    doc = {"sec": values, "other": {"t": {"x": 1}, "w": [{"a": 1.5}, {"a": 2.0}]}}
    back = tomllib.loads(toml_writer.dumps(doc))
    assert back == doc
    for k, v in values.items():  # the same doubles, not merely equal-looking ones
        if isinstance(v, float):
            assert math.copysign(1, back["sec"][k]) == math.copysign(1, v)


def _bus(cfg: RunConfig) -> tuple[str, str | None, int]:
    return cfg.bus.interface, cfg.bus.channel, cfg.bus.bitrate


def test_with_no_configuration_anywhere_the_bus_is_the_virtual_one() -> None:
    assert _bus(_config()) == ("virtual", None, 1_000_000)


def test_bus_precedence(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HOME", str(tmp_path))
    (tmp_path / ".canrc").write_text(
        "[default]\ninterface = udp_multicast\nchannel = 239.74.163.50\nbitrate = 800000\n"
    )
    assert _bus(_config()) == ("udp_multicast", "239.74.163.50", 800_000)
    monkeypatch.setenv("CAN_INTERFACE", "udp_multicast")
    monkeypatch.setenv("CAN_CHANNEL", "239.74.163.51")
    assert _bus(_config()) == ("udp_multicast", "239.74.163.51", 800_000)  # env over file
    sc = _file(tmp_path, '[bus]\ninterface = "virtual"\nbitrate = 500000\n')
    # The scenario names the bus: python-can's configuration is not asked at all.
    assert _bus(_config("--scenario", str(sc))) == ("virtual", None, 500_000)
    assert _bus(_config("--scenario", str(sc), "-b", "800000")) == ("virtual", None, 800_000)
    # The command line names the bus: neither the scenario's nor python-can's counts.
    cli = _config("--scenario", str(sc), "-i", "udp_multicast", "-c", "239.74.163.52")
    assert _bus(cli) == ("udp_multicast", "239.74.163.52", 500_000)


def test_bus_kwargs_merge_key_by_key_and_belong_to_their_interface(tmp_path: Path) -> None:
    sc = _file(tmp_path, '[bus]\ninterface = "udp_multicast"\nchannel = "239.74.163.53"\n'
                         "kwargs = {port = 43990, hop_limit = 2}\n")  # fmt: skip
    cfg = _config("--scenario", str(sc), "--bus-kwargs", "port=43991")
    assert cfg.bus.kwargs == (("hop_limit", 2), ("port", 43991))
    other = _config("--scenario", str(sc), "-i", "virtual", "--bus-kwargs", "x=1")
    assert other.bus.kwargs == (("x", 1),) and other.bus.channel is None


def test_a_bad_python_can_configuration_is_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, run_module: RunModule, one_line_error: Any
) -> None:
    r = run_module(
        "rig.run", "--duration", "0.01", cwd=tmp_path,
        env={**__import__("os").environ, "CAN_INTERFACE": "nosuchbus"},
    )  # fmt: skip
    one_line_error(r, "python-can's configuration", "nosuchbus")


def test_print_config_prints_the_scenario_runs_nothing_and_reruns_the_same_trace(
    tmp_path: Path, run_module: RunModule
) -> None:
    src = tmp_path / "src"
    src.mkdir()
    _file(src, "[plant]\npayload = [0.01, 0.0]\n[run]\nmode = 'lockstep'\nseed = 4\n"
               "[faults]\nspec = 'drop=0.05'\n[[faults.outage]]\nstart = 0.5\nend = 0.6\n"
               "[supervisor]\nlatch = false\n[expect]\nchecks = ['ticks == 1500']\n")  # fmt: skip
    args = ["--scenario", "src/s.toml", "--duration", "1.5", "--trace", "a.csv"]
    printed = run_module("rig.run", *args, "--print-config", cwd=tmp_path)
    assert printed.returncode == 0, printed.stderr
    assert list(tmp_path.iterdir()) == [src]  # nothing ran, nothing was written
    doc = tomllib.loads(printed.stdout)
    assert doc["faults"]["spec"] == "drop=0.05,outage=0.5s+0.1s" and doc["run"]["duration"] == 1.5
    (tmp_path / "p.toml").write_text(printed.stdout.replace("a.csv", "b.csv"))
    first = run_module("rig.run", *args, "--quiet", "--metrics", "m.json", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    again = run_module("rig.run", "--scenario", "p.toml", "--quiet", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    m = json.loads((tmp_path / "m.json").read_text())
    m["scenario"]["outputs"].pop("metrics")  # the first run also had --metrics
    assert m["scenario"] == tomllib.loads(printed.stdout)  # the metrics record it whole


def test_plant_and_x0_reach_the_rig_and_the_offline_loop_alike(
    tmp_path: Path, run_module: RunModule
) -> None:
    sc = _file(tmp_path, "[plant]\npayload = [0.01, 0.02]\nb_eq = 2.2\n[plant.x0]\nph1 = 0.03\n")
    common = ["--scenario", str(sc), "--duration", "1", "--quiet"]
    r = run_module("rig.run", *common, "--mode", "lockstep", "--trace", "rig.csv", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    s = run_module("rig.simulate", *common, "--trace", "sim.csv", cwd=tmp_path)
    assert s.returncode == 0, s.stderr
    assert (tmp_path / "rig.csv").read_bytes() == (tmp_path / "sim.csv").read_bytes()
    default = run_module("rig.simulate", "--duration", "1", "--quiet", "--trace", "d.csv",
                         cwd=tmp_path)  # fmt: skip
    assert default.returncode == 0
    assert (tmp_path / "d.csv").read_bytes() != (tmp_path / "sim.csv").read_bytes()


def test_list_scenarios_prints_one_name_a_line(run_module: RunModule) -> None:
    r = run_module("rig.run", "--list-scenarios")
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == scenarios.names()
    assert {"paper", "heavy_payload", "large_deflection", "sensor_loss", "babbling_node",
            "bus_500k", "drops_5pct"} <= set(scenarios.names())  # fmt: skip


def test_the_scenarios_are_package_data() -> None:
    text = (REPO / "pyproject.toml").read_text()
    cfg = tomllib.loads(text)["tool"]["setuptools"]
    assert "rig.scenarios" in cfg["packages"]
    assert cfg["package-data"]["rig.scenarios"] == ["*.toml"]


def test_a_config_from_python_is_the_command_lines() -> None:
    cfg = scenario_config("bus_500k", {"run.duration": 1.0, "controller.zeta": 0.2})
    assert cfg == _config("--scenario", "bus_500k", "--duration", "1", "--zeta", "0.2")
    # no scenario: the built-in set-up with the paper's control checks
    assert cfg.bus.bitrate == 500_000
    assert scenario_config() == RunConfig.layered(default_checks())
