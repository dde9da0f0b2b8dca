"""Campaign specs: fields, grids and draws, each instance's inputs from the spec and its
index alone, and one clear line for every bad spec."""

import numpy as np
import pytest

from rig.analysis.verdict import evaluate
from rig.campaign.base import fault_text
from rig.campaign.spec import (
    SpecError,
    instance_inputs,
    load_spec,
    parse_spec,
    shipped_specs,
)
from rig.campaign.tasks import instance_config
from rig.campaign.verdict_columns import row_verdict
from rig.hil.config import RunConfig
from rig.hil.scenario_file import scenario_config
from rig.hil.settings import coerce

TWO_PARTS = """
name = "t"
seed = 9
chunk = 4
expect = ["phi_abs_max < 1e-3"]
[set]
"run.duration" = 0.5
[[part]]
name = "spread"
count = 3
[part.grid]
"controller.k_sw" = [0.01, 0.02]
"plant.x0.th1_dot" = { linspace = [0.0, 0.2, 3] }
[part.random]
"plant.b_eq" = { uniform = [0.9, 1.1], relative = true }
"plant.payload[1]" = { loguniform = [1e-4, 1e-2] }
[[part]]
name = "faults"
count = 2
[part.grid]
"faults.spec" = ["drop=0.1", "corrupt=0.1"]
"""


def test_parts_grid_and_draws() -> None:
    s = parse_spec(TWO_PARTS)
    assert [p.size for p in s.parts] == [18, 4]
    assert [p.path for p in s.parts] == ["batch", "lockstep"]
    assert s.varied == ("controller.k_sw", "plant.x0.th1_dot", "plant.b_eq", "plant.payload[1]",
                        "faults.spec", "run.seed")  # fmt: skip
    first = [instance_inputs(s, i) for i in range(18)]
    # The last grid field varies fastest; `count` draws per grid point.
    assert [d["plant.x0.th1_dot"] for d in first[:9:3]] == [0.0, 0.1, 0.2]
    assert {d["controller.k_sw"] for d in first[:9]} == {0.01}
    b = np.array([d["plant.b_eq"] for d in first])
    assert ((b >= 0.9 * 1.99) & (b <= 1.1 * 1.99)).all() and len(set(b)) == 18
    pay = np.array([d["plant.payload[1]"] for d in first])
    assert ((pay >= 1e-4) & (pay <= 1e-2)).all()
    assert all(d["run.duration"] == 0.5 for d in first)


def test_inputs_depend_on_spec_and_index_only() -> None:
    s = parse_spec(TWO_PARTS)
    forward = [instance_inputs(s, i) for i in range(s.instances)]
    backward = [instance_inputs(s, i) for i in reversed(range(s.instances))][::-1]
    assert forward == backward
    reseeded = parse_spec(TWO_PARTS.replace("seed = 9", "seed = 10"))
    assert instance_inputs(reseeded, 0)["plant.b_eq"] != forward[0]["plant.b_eq"]
    # Lock-step repeats differ in their fault seed, the run's seed (rig.run --seed).
    seeds = {d["run.seed"] for d in forward[18:]}
    assert len(seeds) == 4
    assert fault_text(forward[18]) == "drop=0.1" and fault_text(forward[0]) is None
    cfg = instance_config(s, 18)
    assert cfg.run.seed == forward[18]["run.seed"] and cfg.fault_spec is not None
    assert cfg.fault_spec.seed == cfg.run.seed


def test_shipped_specs_load() -> None:
    names = shipped_specs()
    assert {"smoke", "paper-spread", "payloads", "x0-grid", "gains", "sensor-faults"} <= set(names)
    for name in names:
        s = load_spec(name)
        assert s.instances >= 1
    assert load_spec("paper-spread").instances == 10_000
    smoke = load_spec("smoke")
    sizes = {p.path: p.size for p in smoke.parts}
    assert 50 <= sizes["batch"] <= 200 and sizes["lockstep"] >= 4


def test_instance_is_the_scenario_with_its_fields_set() -> None:
    """An instance's configuration is scenario_config of its base with the same
    settings set: the checks are the scenario's plus the spec's, judged by its evaluator."""
    s = parse_spec(TWO_PARTS)
    d = instance_inputs(s, 5)
    cfg = instance_config(s, 5)
    pay = d["plant.payload[1]"]
    x0 = coerce(RunConfig, "plant.x0", {"th1_dot": d["plant.x0.th1_dot"]})
    want = scenario_config(
        "paper",
        {"controller.k_sw": d["controller.k_sw"], "plant.b_eq": d["plant.b_eq"],
         "plant.payload": (0.0, pay), "plant.x0": x0, "run.duration": 0.5,
         "expect.checks": ("phi_abs_max < 1e-3",)},
    )  # fmt: skip
    for name in ("controller", "plant", "expect", "supervisor"):
        assert getattr(cfg, name) == getattr(want, name), name
    assert cfg.run.duration == want.run.duration
    assert cfg.expect.no_fault and cfg.expect.checks[-1] == "phi_abs_max < 1e-3"
    verdict = evaluate(cfg.expectations(), {"phi_abs_max": 2e-3, "firmware": {}})
    row = row_verdict(verdict)
    assert row["verdict"] == "fail"
    assert "phi_abs_max < 1e-3: measured 0.002, wanted < 0.001" in row["failed"]
    assert "firmware.watchdog_trips == 0: not measured in this run" in row["failed"]


BAD = [
    ('[set]\n"plant.mass" = 1.0', "'plant.mass': the base scenario has no such key"),
    ('[set]\n"lab.mass" = 1.0', "unknown section 'lab'"),
    ('[set]\n"plant.b_eq" = "x"', "must be a float"),
    ('expect = ["phi_abs_max << 1"]', "write NAME OP NUMBER"),
    ('expect = ["phi_max < 1"]', "unknown metric 'phi_max'"),
    ('[run]\nbackend = "fortran"', "[run] backend = 'fortran': use one of numpy, c"),
    ('[random]\n"plant.b_eq" = { gauss = [1, 2] }', "one of uniform, normal, loguniform"),
    ('[random]\n"plant.b_eq" = { loguniform = [0, 2] }', "loguniform: > 0"),
    ('[random]\n"supervisor.watchdog" = { uniform = [1, 2] }', "only float fields"),
    ('[grid]\n"controller.k_sw" = []', "non-empty list"),
    ('[grid]\n"controller.k_sw" = { linspace = [1, 2] }', "linspace = [LOW, HIGH, COUNT]"),
    ("colour = 1", "unknown key 'colour'"),
    ("count = 0", "count 0"),
    ('path = "batch"\n[grid]\n"faults.spec" = ["drop=0.1"]', 'path = "batch" has no bus'),
    ('base = "lab"', "base = 'lab': --scenario lab: no such file or shipped scenario"),
    ("seed = -1", "seed must be >= 0"),
    ("this is not toml", "not TOML"),
]


@pytest.mark.parametrize(("text", "words"), BAD)
def test_bad_spec_is_one_line_naming_file_and_key(text: str, words: str) -> None:
    with pytest.raises(SpecError) as e:
        parse_spec(text, "bad.toml")
    msg = str(e.value)
    assert msg.startswith("bad.toml: ") and words in msg and "\n" not in msg, msg


def test_base_is_a_scenario_shipped_or_a_file(tmp_path) -> None:
    paper = parse_spec('base = "paper"').base
    assert paper["controller.k_sw"] == 0.01 and paper["plant.x0.th1_dot"] == 0.1
    assert paper["plant.j_eq[1]"] == 0.092 and paper["expect.no_fault"] is True
    heavy = parse_spec('base = "heavy_payload"').base
    assert heavy["plant.payload[1]"] > 0
    f = tmp_path / "lab.toml"
    f.write_text("[controller]\nzeta = 0.2\n[run]\nduration = 2.0\n")
    s = parse_spec(f'base = "{f}"')
    assert s.base["controller.zeta"] == 0.2 and s.base["run.duration"] == 2.0
    assert instance_config(s, 0).controller.zeta == 0.2


@pytest.mark.parametrize(
    ("section", "setting"),
    [
        ('[[calibrate]]\nat = 1.0\n"controller.zeta" = 0.2\n', "calibrate.schedule"),
        ('[daq]\nmeasure = ["s1"]\n', "daq.measure"),
    ],
)
def test_a_base_with_an_xcp_schedule_is_refused_not_run_without_it(
    tmp_path, section: str, setting: str
) -> None:
    """The batch backends have no XCP master: a base that calibrates or records a DAQ
    list would otherwise run, and be judged, without them."""
    f = tmp_path / "cal.toml"
    f.write_text("[run]\nduration = 2.0\n" + section)
    with pytest.raises(SpecError) as e:
        parse_spec(f'base = "{f}"', "c.toml")
    msg = str(e.value)
    assert msg.startswith("c.toml: ") and setting in msg and "\n" not in msg, msg
    assert "rig.run --mode lockstep" in msg
