"""The lock-step parts on the SIL batch give the rig's rows: every column of sampled
instances of `smoke`, `sensor-faults` and `fault-matrix` (one of each fault kind), any
chunking; an instance the SIL batch refuses runs on the rig; a resume keeps its backend."""

import dataclasses
import json

import pytest

from rig.campaign import tasks
from rig.campaign.command import main
from rig.campaign.results import ResultsError, ResultStore, chunk_plan
from rig.campaign.spec import Spec, load_spec, parse_spec
from rig.campaign.tasks import run_chunk
from rig.cli import EXIT_USAGE, run_main
from rig.offline import c_batch
from rig.offline.c_fault_lane import FAULT_OUTAGES_MAX

pytestmark = pytest.mark.skipif(c_batch.unavailable() is not None, reason="no C compiler")


def _on(spec: Spec, lockstep: str) -> Spec:
    return dataclasses.replace(spec, lockstep=lockstep)


def _mid(spec: Spec) -> list[int]:
    """An instance half-way through each part: a middling rate of each fault kind."""
    return [p.offset + p.size // 2 + 7 for p in spec.parts]


SAMPLES = {
    "smoke": [120, 121, 122, 123],  # its faults part: drop, corrupt, dup, an outage
    "sensor-faults": [2, 29, 47, 48],  # drop latching, corrupt not, reorder, a 20 ms outage
}


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=[pytest.mark.slow] * (n != "smoke")) for n in sorted(SAMPLES)]
)
def test_sil_rows_equal_the_rigs(name: str) -> None:
    spec = load_spec(name)
    for i in SAMPLES[name]:
        sil, rig = run_chunk(_on(spec, "sil"), i, i + 1), run_chunk(_on(spec, "rig"), i, i + 1)
        assert sil == rig, i  # every column, the same keys in the same order
        assert sil[0]["faults_injected"] > 0


@pytest.mark.slow
def test_fault_matrix_sample_equals_the_rig_one_instance_of_each_kind() -> None:
    spec = load_spec("fault-matrix")
    picked = _mid(spec)
    assert len(picked) == 7  # drop, corrupt, dup, reorder, delay, outage, babble
    for i in picked:
        assert run_chunk(_on(spec, "sil"), i, i + 1) == run_chunk(_on(spec, "rig"), i, i + 1), i


def test_a_sil_chunk_is_its_instances_one_by_one() -> None:
    spec = _on(load_spec("sensor-faults"), "sil")
    whole = run_chunk(spec, 40, 48)
    assert whole == [run_chunk(spec, i, i + 1)[0] for i in range(40, 48)]


def test_an_instance_the_sil_batch_refuses_runs_on_the_rig(monkeypatch) -> None:
    spec = load_spec("smoke")
    ran: list[int] = []
    rig = tasks._run_lockstep

    def on_rig(s: Spec, i: int) -> dict:
        ran.append(i)
        return rig(s, i)

    monkeypatch.setattr(tasks, "sil_refusal", lambda cfg: "refused" if cfg.run.seed % 2 else None)
    monkeypatch.setattr(tasks, "_run_lockstep", on_rig)
    rows = run_chunk(_on(spec, "sil"), 120, 124)
    assert ran and len(ran) < 4  # some on the rig, the rest on the SIL batch
    monkeypatch.setattr(tasks, "sil_refusal", lambda cfg: "refused")
    assert rows == run_chunk(_on(spec, "sil"), 120, 124)  # all on the rig: the same rows


def test_more_outage_windows_than_the_sil_batch_holds_run_on_the_rig(monkeypatch) -> None:
    windows = ",".join(f"outage={0.1 + 0.05 * k:.2f}+0.01" for k in range(FAULT_OUTAGES_MAX + 1))
    text = f'[set]\n"run.duration" = 0.6\n[grid]\n"faults.spec" = ["{windows}", "drop=0.1"]\n'
    spec = parse_spec(text, "w.toml")
    ran: list[int] = []
    rig = tasks._run_lockstep
    monkeypatch.setattr(tasks, "_run_lockstep", lambda s, i: ran.append(i) or rig(s, i))
    rows = run_chunk(_on(spec, "sil"), 0, 2)
    assert ran == [0]  # the windows on the rig, the drops on the SIL batch
    assert rows == [rig(_on(spec, "rig"), i) for i in (0, 1)]
    assert rows[0]["driver_off_ticks"] > 0


def test_the_sil_batch_runs_chunks_the_rig_one_instance_a_task() -> None:
    spec = load_spec("sensor-faults")
    assert chunk_plan(_on(spec, "sil"), 16) == [(a, a + 16) for a in range(0, 64, 16)]
    assert chunk_plan(_on(spec, "rig"), 16) == [(i, i + 1) for i in range(64)]


def test_a_resume_on_the_other_backend_is_refused(tmp_path) -> None:
    spec = load_spec("sensor-faults")
    ResultStore(tmp_path, _on(spec, "rig"), spec.chunk).write_manifest({"status": "running"})
    assert json.loads((tmp_path / "manifest.json").read_text())["lockstep"] == "rig"
    ResultStore(tmp_path, _on(spec, "rig"), spec.chunk).check(resume=True, force=False)
    with pytest.raises(ResultsError, match="--lockstep rig"):
        ResultStore(tmp_path, _on(spec, "sil"), spec.chunk).check(resume=True, force=False)


def test_a_bad_lockstep_backend_is_one_line(tmp_path, capsys) -> None:
    bad = tmp_path / "b.toml"
    bad.write_text('[run]\nlockstep = "fpga"\n[grid]\n"faults.drop" = [0.1]\n')
    assert run_main("p", main, [str(bad), "--out", str(tmp_path / "o")]) == EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "[run] lockstep = 'fpga'" in err[0] and "sil, rig" in err[0]
    assert not (tmp_path / "o").exists()
    assert run_main("p", main, ["smoke", "--count", "--lockstep", "rig"]) == EXIT_USAGE
    assert "--lockstep" in capsys.readouterr().err


def test_no_compiler_is_one_line_naming_the_rig_and_writes_nothing(
    monkeypatch, tmp_path, capsys
) -> None:
    monkeypatch.setattr(c_batch, "unavailable", lambda: "no C compiler (gcc, cc)")
    out = tmp_path / "o"
    assert run_main("p", main, ["sensor-faults", "--out", str(out)]) == EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "SIL batch" in err[0] and "--lockstep rig" in err[0]
    assert not out.exists()
