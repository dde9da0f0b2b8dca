"""python -m rig.campaign: the smoke campaign on a LocalCluster and through a separately
started scheduler with two workers; the same table for 1 and 2 workers, another chunk
size and after a resume; failures recorded, never dropped; bad input is one line."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow as pa
import pytest

from rig.analysis.verdict import failures
from rig.campaign.command import PROG, main
from rig.campaign.results import ResultStore
from rig.campaign.spec import load_spec
from rig.campaign.summary import write_worst_scenario
from rig.cli import EXIT_FAILED_EXPECTATION, EXIT_OK, EXIT_RUN_FAILED, EXIT_USAGE, run_main
from rig.run import main as run_main_entry
from rig.simulate import main as simulate_main

REPO = Path(__file__).resolve().parents[3]


def _table(out: Path) -> pa.Table:
    spec = load_spec("smoke")
    return ResultStore(out, spec, spec.chunk).read()


@pytest.fixture(scope="module")
def smoke_2w(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, pa.Table]:
    out = tmp_path_factory.mktemp("smoke2")
    assert main(["smoke", "--out", str(out), "--workers", "2", "--quiet"]) == EXIT_OK
    return out, _table(out)


@pytest.mark.slow
def test_smoke_holds_and_writes_parquet_and_manifest(smoke_2w) -> None:
    out, table = smoke_2w
    assert table.num_rows == load_spec("smoke").instances
    assert table.column("instance").to_pylist() == list(range(table.num_rows))
    assert set(table.column("verdict").to_pylist()) == {"pass"}
    assert {p.suffix for p in (out / "results").iterdir()} == {".parquet"}
    assert (out / "manifest.json").exists()
    lockstep = table.filter(pa.compute.equal(table.column("part"), "faults"))
    assert lockstep.num_rows >= 4
    assert all(n > 0 for n in lockstep.column("faults_injected").to_pylist())


@pytest.mark.slow
def test_one_worker_and_another_chunking_give_the_same_table(smoke_2w, tmp_path) -> None:
    _, ref = smoke_2w
    args = ["smoke", "--out", str(tmp_path), "--workers", "1", "--chunk", "17", "--quiet"]
    assert main(args) == EXIT_OK
    spec = load_spec("smoke")
    assert ResultStore(tmp_path, spec, 17).read().equals(ref)


@pytest.mark.slow
def test_resume_finishes_missing_chunks_to_the_same_table(smoke_2w, tmp_path) -> None:
    src, ref = smoke_2w
    out = tmp_path / "c"
    subprocess.run(["cp", "-r", str(src), str(out)], check=True)
    chunks = sorted((out / "results").glob("*.parquet"))
    for p in chunks[1::2]:  # as a kill mid-run leaves it: some chunks never written
        p.unlink()
    refused = run_main("rig.campaign", main, ["smoke", "--out", str(out), "--quiet"])
    assert refused == 2  # results there, no --resume: refused
    assert main(["smoke", "--out", str(out), "--resume", "--workers", "1", "--quiet"]) == 0
    assert _table(out).equals(ref)


@pytest.mark.slow
def test_interrupted_mid_run_then_resumed_equals_an_uninterrupted_run(smoke_2w, tmp_path):
    _, ref = smoke_2w
    out = tmp_path / "k"
    args = ["rig.campaign", "smoke", "--out", str(out), "--workers", "1", "--chunk", "10"]
    p = _spawn([*args, "--quiet"], tmp_path)
    try:
        deadline = time.monotonic() + 120
        while not list((out / "results").glob("chunk-*.parquet")):
            assert p.poll() is None and time.monotonic() < deadline, "no chunk written"
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        code = p.wait(60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    written = len(list((out / "results").glob("chunk-*.parquet")))
    assert code == 130 and written < 16, (code, written)  # 12 batch + 4 lock-step tasks
    resumed = ["smoke", "--out", str(out), "--resume", "--chunk", "10", "--workers", "1"]
    assert main([*resumed, "--quiet"]) == EXIT_OK
    assert ResultStore(out, load_spec("smoke"), 10).read().equals(ref)


@pytest.mark.slow
def test_report_and_a_worst_case_reruns_to_the_same_numbers(smoke_2w, tmp_path) -> None:
    src, ref = smoke_2w
    rep = tmp_path / "rep"
    assert main(["smoke", "--out", str(src), "--resume", "--report", str(rep), "--quiet"]) == 0
    for name in ("summary.json", "summary.md", "histograms.png", "worst-traces.png"):
        assert (rep / name).stat().st_size > 0, name
    spec = load_spec("smoke")
    worst = sorted((rep / "worst").glob("*.toml"))
    assert worst and all("--scenario" in p.read_text().splitlines()[1] for p in worst)
    rows = ref.to_pylist()
    for i in (3, spec.parts[1].offset + 1):  # a batch and a lock-step instance
        one = tmp_path / f"i{i}.toml"
        write_worst_scenario(spec, i, one)
        m = _rerun(one, spec.part_of(i).path, tmp_path / f"m{i}.json")
        row = rows[i]
        lockstep = spec.part_of(i).path == "lockstep"
        for k in ("theta1_final", "theta2_final", "theta1_dot_final", "phi_abs_max"):
            assert m[k] == row[k], (i, k)  # the states: bit for bit
        for k in ("theta1_mean", "u2_mean", "phi2_mean"):
            # the batch sums its means tick by tick, rig.simulate's trace pairwise (numpy)
            assert m[k] == (row[k] if lockstep else pytest.approx(row[k], rel=1e-12, abs=0))
        if lockstep:  # rig.run's verdict is the campaign's
            for k in ("e2e_errors", "lost_frames", "driver_off_ticks", "theta_settle_s"):
                assert m[k] == row[k], (i, k)
            assert m["firmware"]["watchdog_trips"] == row["watchdog_trips"]
            assert (row["verdict"] == "pass") == m["verdict"]["passed"]
            assert row["failed"] == "; ".join(failures(m["verdict"]))
        else:
            assert m["output_saturations"] == row["output_saturations"]


def _rerun(scenario: Path, path: str, metrics: Path) -> dict:
    """A worst case's scenario file through rig.run (lock-step) or rig.simulate (batch)."""
    argv = ["--scenario", str(scenario), "--metrics", str(metrics), "--quiet"]
    entry = run_main_entry if path == "lockstep" else simulate_main
    assert run_main("rerun", entry, argv) in (EXIT_OK, EXIT_FAILED_EXPECTATION)
    return json.loads(metrics.read_text())


@pytest.mark.slow
def test_c_backend_gives_the_numpy_table(smoke_2w, tmp_path) -> None:
    from rig.offline import c_batch

    if c_batch.unavailable():
        pytest.skip(c_batch.unavailable())
    _, ref = smoke_2w
    out = tmp_path / "c"
    args = ["smoke", "--out", str(out), "--workers", "2", "--backend", "c", "--quiet"]
    assert main(args) == EXIT_OK
    assert _table(out).equals(ref)


@pytest.mark.slow
def test_failed_verdicts_exit_1_and_unrunnable_instances_exit_3(tmp_path) -> None:
    failing = tmp_path / "f.toml"
    failing.write_text(
        'expect = ["phi_abs_max < 1e-9"]\n[set]\n"run.duration" = 0.05\n'
        '[grid]\n"controller.k_sw" = [0.01, 0.02]\n'
    )
    assert main([str(failing), "--out", str(tmp_path / "f"), "--workers", "1"]) == (
        EXIT_FAILED_EXPECTATION
    )
    # u_max too large for the Q15 torque format: a grid value is refused as the setting
    # refuses it, before anything runs (exit 2); drawn values can only fail as they run.
    refused = tmp_path / "r.toml"
    refused.write_text('[set]\n"run.duration" = 0.05\n[grid]\n"controller.u_max" = [0.5, 1e9]\n')
    code = run_main(PROG, main, [str(refused), "--out", str(tmp_path / "r"), "--quiet"])
    assert code == EXIT_USAGE
    assert not (tmp_path / "r").exists()
    broken = tmp_path / "b.toml"
    broken.write_text('count = 2\n[set]\n"run.duration" = 0.05\n'
                      '[random]\n"controller.u_max" = { uniform = [1e8, 1e9] }\n')  # fmt: skip
    out = tmp_path / "b"
    assert main([str(broken), "--out", str(out), "--workers", "1", "--quiet"]) == EXIT_RUN_FAILED
    rows = ResultStore(out, load_spec(str(broken)), 250).read().to_pylist()
    assert [r["verdict"] for r in rows] == ["error", "error"]  # one chunk: both recorded
    assert "cannot run" in rows[1]["error"]


@pytest.mark.slow
def test_a_task_that_fails_twice_is_recorded(monkeypatch, tmp_path) -> None:
    from distributed import Client, LocalCluster

    from rig.campaign import execute as runner

    calls = []

    def boom(spec, a, b):
        calls.append(a)
        raise RuntimeError("worker lost its mind")

    monkeypatch.setattr(runner, "run_chunk", boom)
    spec = load_spec("smoke")
    store = ResultStore(tmp_path, spec, 200)
    store.begin(False)

    class Bar:
        def update(self, n: int) -> None:
            pass

    with LocalCluster(processes=False, n_workers=1, dashboard_address=None) as c, Client(c) as cl:
        runner.run_pending(cl, store, [0], Bar())
    rows = store.read().to_pylist()
    assert len(rows) == store.plan[0][1] and len(calls) == 2  # tried, retried, recorded
    assert all(r["verdict"] == "error" and "worker lost its mind" in r["error"] for r in rows)
    assert store.pending() == list(range(len(store.plan)))  # --resume runs it again


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _spawn(args: list[str], cwd: Path) -> subprocess.Popen[bytes]:
    """``python -m ARGS`` importing this checkout, quiet."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen(
        [sys.executable, "-m", *args],
        env=env,
        cwd=cwd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


@pytest.mark.slow
def test_smoke_through_a_separate_scheduler_and_two_workers(smoke_2w, tmp_path) -> None:
    """docs/campaigns.md's three commands: ``dask scheduler``, ``dask worker ADDRESS`` (twice),
    and the campaign with ``--scheduler``."""
    _, ref = smoke_2w
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    sched = ["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(port)]
    procs = [_spawn([*sched, "--dashboard-address", ":0"], tmp_path)]
    try:
        worker = ["distributed.cli.dask_worker", addr, "--nthreads", "1", "--no-dashboard"]
        procs += [_spawn(worker, tmp_path) for _ in range(2)]
        _wait_workers(addr, 2)
        out = tmp_path / "remote"
        assert main(["smoke", "--out", str(out), "--scheduler", addr, "--quiet"]) == EXIT_OK
        assert _table(out).equals(ref)
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def _wait_workers(addr: str, n: int, timeout: float = 60.0) -> None:
    from distributed import Client

    with Client(addr, timeout="30s") as c:
        c.wait_for_workers(n, timeout=timeout)


def test_bad_input_is_one_line_exit_2(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[grid]\n"plant.mass" = [1.0]\n')
    cases = [
        ([str(bad)], "bad.toml: field 'plant.mass': the base scenario has no such key"),
        (["no-such-spec"], "neither a file nor a shipped spec"),
        (["smoke", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "drop it with"),
        ([str(tmp_path / "missing.toml")], "cannot read it"),
    ]
    for argv, words in cases:
        assert run_main("rig.campaign", main, [*argv, "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], err
    assert not (tmp_path / "o").exists()  # a refused run touches nothing


@pytest.mark.slow
def test_unreachable_scheduler_is_one_line(tmp_path, capsys) -> None:
    addr = f"tcp://127.0.0.1:{_free_port()}"
    t0 = time.monotonic()
    code = run_main(
        "rig.campaign", main, ["smoke", "--out", str(tmp_path / "o"), "--scheduler", addr]
    )
    assert code == 2 and time.monotonic() - t0 < 120
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no Dask scheduler answered" in err[0], err


def test_list_prints_one_name_a_line(capsys) -> None:
    assert main(["--list"]) == 0
    names = capsys.readouterr().out.split()
    assert "smoke" in names and "sensor-faults" in names
