"""``python -m tools.export_vectors``: the committed golden vectors are a fresh export, and
well formed."""

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
VECTORS = REPO / "firmware_model" / "c" / "vectors"
FILES = ("edge_q15", "edge_smc", "edge_fw", "paper_run", "random_smc", "random_fw")
# Tag -> number of integers after it (None: variable, checked separately).
ARITY = {"G": 25, "H": 0, "L": 13, "S": 12, "E": 2, "W": 3, "R": None, "T": None, "P": None}


@pytest.fixture(scope="module")
def fresh(tmp_path_factory, run_module):
    out = tmp_path_factory.mktemp("vectors")
    r = run_module("tools.export_vectors", "--out", str(out), timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1].startswith("total: ")
    return out


def test_exports_exactly_the_committed_files(fresh):
    assert sorted(p.name for p in fresh.iterdir()) == sorted(f"{n}.txt" for n in FILES)
    assert sorted(p.name for p in VECTORS.iterdir()) == sorted(f"{n}.txt" for n in FILES)


@pytest.mark.parametrize("name", FILES)
def test_committed_vectors_are_a_fresh_export(fresh, name):
    assert (fresh / f"{name}.txt").read_bytes() == (VECTORS / f"{name}.txt").read_bytes(), (
        f"vectors/{name}.txt is stale: python -m tools.export_vectors --force --out "
        "firmware_model/c/vectors"
    )


@pytest.mark.parametrize("name", FILES)
def test_pattern_file_format(name):
    lines = (VECTORS / f"{name}.txt").read_text(encoding="ascii").splitlines()
    magic, version, file_name, count = lines[0].split()
    assert (magic, version, file_name) == ("TLFMVEC", "1", name)
    records = [line for line in lines[1:] if line and not line.startswith("#")]
    assert len(records) == int(count)
    for line in records:
        tag, *rest = line.split()
        assert tag in ARITY, line
        if tag == "P":
            rest = rest[1:]  # the primitive's name
        values = [int(v) for v in rest]
        if ARITY[tag] is not None:
            assert len(values) == ARITY[tag], line
        elif tag == "R":
            assert len(values) == 6 + values[4], line
        elif tag == "T":
            assert len(values) == 17 + 10 * values[16], line
        assert max(len(line), 0) < 2048  # the runner's line buffer


def test_paper_run_is_15000_ticks_and_starts_with_the_paper_state():
    lines = (VECTORS / "paper_run.txt").read_text().splitlines()
    steps = [line.split()[1:] for line in lines if line.startswith("S ")]
    assert len(steps) == 15_000
    # th = 0, thd = 0.1 rad/s = 819 LSB on both links at t = 0; the torque is mid-range.
    assert steps[0][:6] == ["0", "819", "0", "0", "819", "0"]
    assert lines[-1] == "E 15000 0"


def test_edge_cases_cover_what_the_brief_lists():
    text = (VECTORS / "edge_smc.txt").read_text()
    fw = (VECTORS / "edge_fw.txt").read_text()
    for phrase in ("actuator saturation", "sign boundary", "boundary layer", "every corner"):
        assert phrase in text
    for case in (
        "watchdog N=",
        "CRC",
        "stale",
        "jumps",
        "range",
        "bad frames",
        "RESET",
        "un-latched",
    ):
        assert f"case {case}" in fw


# -- refusals: nothing is overwritten without --force, nothing written on an error ------------

FAST = ("--only", "edge_q15", "--only", "edge_smc")  # seconds, not the 15 s paper run


def test_existing_file_is_refused_without_force_and_nothing_written(
    run_module, one_line_error, tmp_path
):
    stale = tmp_path / "edge_q15.txt"
    stale.write_text("stale")
    line = one_line_error(run_module("tools.export_vectors", "--out", str(tmp_path), *FAST))
    assert str(stale) in line and "--force" in line
    assert stale.read_text() == "stale"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["edge_q15.txt"]


def test_force_overwrites(run_module, tmp_path):
    (tmp_path / "edge_q15.txt").write_text("stale")
    r = run_module("tools.export_vectors", "--out", str(tmp_path), "--force", *FAST)
    assert r.returncode == 0, r.stderr
    for name in ("edge_q15", "edge_smc"):
        assert (tmp_path / f"{name}.txt").read_bytes() == (VECTORS / f"{name}.txt").read_bytes()


def _read_only_dir(tmp_path: Path) -> Path:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        (ro / "probe").touch()
    except OSError:
        return ro
    pytest.skip("this user writes into a mode-555 folder (root): /sys covers read-only here")


@pytest.mark.parametrize("where", ["mode 555", "/sys"])
def test_read_only_folder_is_one_line_exit_2(run_module, one_line_error, tmp_path, where):
    out = _read_only_dir(tmp_path) if where == "mode 555" else Path("/sys")
    if not out.is_dir():
        pytest.skip(f"{out} does not exist here")
    line = one_line_error(run_module("tools.export_vectors", "--out", str(out), *FAST))
    assert "cannot write" in line and "writable folder" in line


def test_missing_folder_is_one_line_exit_2(run_module, one_line_error, tmp_path):
    missing = tmp_path / "nope"
    one_line_error(run_module("tools.export_vectors", "--out", str(missing)), "create it first")
    assert not missing.exists()
