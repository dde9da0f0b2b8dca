"""Campaign specs: fields, grids and draws, each instance's inputs from the spec and its
index alone, and one clear line for every bad spec."""

import numpy as np
import pytest

from rig.sweep.spec import (
    BASE_PAPER,
    SpecError,
    fault_text,
    instance_inputs,
    load_spec,
    parse_spec,
    shipped_specs,
)
from rig.sweep.verdict import verdict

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
"controller.K" = [0.01, 0.02]
"x0.theta1_dot" = { linspace = [0.0, 0.2, 3] }
[part.random]
"plant.b_eq" = { uniform = [0.9, 1.1], relative = true }
"plant.payload" = { loguniform = [1e-4, 1e-2] }
[[part]]
name = "faults"
count = 2
[part.grid]
faults = ["drop=0.1", "corrupt=0.1"]
"""


def test_parts_grid_and_draws() -> None:
    s = parse_spec(TWO_PARTS)
    assert [p.size for p in s.parts] == [18, 4]
    assert [p.path for p in s.parts] == ["batch", "lockstep"]
    assert s.varied == ("controller.K", "x0.th1_dot", "plant.b_eq", "plant.payload", "faults",
                        "faults.seed")  # fmt: skip
    first = [instance_inputs(s, i) for i in range(18)]
    # The last grid field varies fastest; `count` draws per grid point.
    assert [d["x0.th1_dot"] for d in first[:9:3]] == [0.0, 0.1, 0.2]
    assert {d["controller.K"] for d in first[:9]} == {0.01}
    b = np.array([d["plant.b_eq"] for d in first])
    assert ((b >= 0.9 * 1.99) & (b <= 1.1 * 1.99)).all() and len(set(b)) == 18
    pay = np.array([d["plant.payload"] for d in first])
    assert ((pay >= 1e-4) & (pay <= 1e-2)).all()
    assert all(d["run.duration"] == 0.5 for d in first)


def test_inputs_depend_on_spec_and_index_only() -> None:
    s = parse_spec(TWO_PARTS)
    forward = [instance_inputs(s, i) for i in range(s.instances)]
    backward = [instance_inputs(s, i) for i in reversed(range(s.instances))][::-1]
    assert forward == backward
    reseeded = parse_spec(TWO_PARTS.replace("seed = 9", "seed = 10"))
    assert instance_inputs(reseeded, 0)["plant.b_eq"] != forward[0]["plant.b_eq"]
    # Lock-step repeats differ in their fault seed, and the seed goes into the fault spec.
    seeds = {d["faults.seed"] for d in forward[18:]}
    assert len(seeds) == 4
    assert fault_text(forward[18]) == f"drop=0.1,seed={forward[18]['faults.seed']}"
    assert fault_text(forward[0]) is None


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


def test_verdict() -> None:
    exp = ("phi_abs_max < 1e-4", "watchdog_trips == 0")
    assert verdict(exp, {"phi_abs_max": 5e-5, "watchdog_trips": 0}) == (True, [])
    ok, failed = verdict(exp, {"phi_abs_max": 2e-4})
    assert not ok and failed == list(exp)  # the missing metric fails too
    assert verdict(("phi_abs_max < 1",), {"phi_abs_max": float("nan")})[0] is False


BAD = [
    ('[set]\n"plant.mass" = 1.0', "'plant.mass': unknown"),
    ('[set]\n"plant.b_eq" = "x"', "must be a float"),
    ('expect = ["phi_abs_max << 1"]', "write NAME OP NUMBER"),
    ('expect = ["phi_max < 1"]', "no metric 'phi_max'"),
    ('[random]\n"plant.b_eq" = { gauss = [1, 2] }', "one of uniform, normal, loguniform"),
    ('[random]\n"plant.b_eq" = { loguniform = [0, 2] }', "loguniform: > 0"),
    ('[random]\n"supervisor.watchdog" = { uniform = [1, 2] }', "only float fields"),
    ('[grid]\n"controller.K" = []', "non-empty list"),
    ('[grid]\n"controller.K" = { linspace = [1, 2] }', "linspace = [LOW, HIGH, COUNT]"),
    ("colour = 1", "unknown key 'colour'"),
    ("count = 0", "count 0"),
    ('path = "batch"\n[grid]\nfaults = ["drop=0.1"]', 'path = "batch" has no bus'),
    ('base = "lab"', "base = 'lab': unknown"),
    ("seed = -1", "seed must be >= 0"),
    ("this is not toml", "not TOML"),
]


@pytest.mark.parametrize(("text", "words"), BAD)
def test_bad_spec_is_one_line_naming_file_and_key(text: str, words: str) -> None:
    with pytest.raises(SpecError) as e:
        parse_spec(text, "bad.toml")
    msg = str(e.value)
    assert msg.startswith("bad.toml: ") and words in msg and "\n" not in msg, msg


def test_base_holds_the_paper() -> None:
    assert BASE_PAPER["controller.K"] == 0.01 and BASE_PAPER["x0.th1_dot"] == 0.1
