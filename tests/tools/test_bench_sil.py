"""tools.bench_sil prints its rows and writes its numbers (no figure is judged)."""

import json

import pytest

from rig.native.twin import find_compiler
from tools import bench_sil

pytestmark = pytest.mark.skipif(find_compiler() is not None, reason="needs make and a C compiler")


def test_the_rows_print_and_the_numbers_are_written(tmp_path, capsys):
    out = tmp_path / "sil.json"
    assert bench_sil.main(["--n", "3", "--duration", "0.05", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "SIL batch, its C loop (sil_run)" in text and "C batch backend" in text
    numbers = json.loads(out.read_text())
    assert numbers["instances"] == 3
    assert all(v > 0 for k, v in numbers.items() if k.endswith("_per_s"))


def test_the_mix_gives_each_instance_its_spec_and_seed():
    cfgs = bench_sil.configs(9, 0.1)
    assert [c.faults.spec for c in cfgs[:8]] == list(bench_sil.FAULT_MIX)
    assert cfgs[8].faults.spec == bench_sil.FAULT_MIX[0] and cfgs[8].run.seed == 8
