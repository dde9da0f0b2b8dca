"""``python -m tools.export_gains``: the committed gains header is a fresh generation, and it
compiles."""

import re
from pathlib import Path

import pytest

from firmware_model.params import SmcParams
from firmware_model.smc_q15 import smc_init_q15

REPO = Path(__file__).resolve().parents[2]
C_DIR = REPO / "firmware_model" / "c"
COMMITTED = C_DIR / "smc_gains_paper.h"
LINK_FIELDS = (
    "thd_fract", "thd_rshift", "ph_fract", "ph_rshift", "zeta_fract", "zeta_lshift",
    "zeta_rshift", "k_sw", "u_lim", "bl_fract", "bl_rshift",
)  # fmt: skip


@pytest.fixture
def run(run_module):
    return lambda *args: run_module("tools.export_gains", *args)


def _initialiser(text: str, link: str) -> dict[str, int]:
    block = re.search(rf"\.{link} = \{{(.*?)\}}", text, flags=re.S)
    assert block is not None
    return {k: int(v) for k, v in re.findall(r"\.(\w+) = (-?\d+)u?", block.group(1))}


def test_committed_paper_header_is_a_fresh_generation(run, tmp_path):
    out = tmp_path / "smc_gains_paper.h"
    r = run("--out", str(out))
    assert r.returncode == 0, r.stderr
    assert out.read_bytes() == COMMITTED.read_bytes(), (
        "firmware_model/c/smc_gains_paper.h is stale: "
        "python -m tools.export_gains --force --out firmware_model/c/smc_gains_paper.h"
    )


def test_header_holds_smc_init_q15_of_the_paper_parameters():
    text = COMMITTED.read_text()
    s = smc_init_q15(SmcParams())
    for name, link in (("link1", s.link1), ("link2", s.link2)):
        assert _initialiser(text, name) == {f: getattr(link, f) for f in LINK_FIELDS}
    assert ".boundary = false" in text
    assert "#define SMC_GAINS_PAPER " in text and "#ifndef SMC_GAINS_PAPER_H" in text
    assert "zeta    = 0.1 1/s" in text and "phi     = off" in text
    assert "rel. error" in text


def test_stdout_and_parameters(run):
    r = run("--phi", "0.05", "--u-max", "0.25", "--name", "smc_gains_bl")
    assert r.returncode == 0, r.stderr
    s = smc_init_q15(SmcParams(phi=0.05, u_max=0.25))
    assert _initialiser(r.stdout, "link2")["bl_fract"] == s.link2.bl_fract == 20480
    assert _initialiser(r.stdout, "link1")["u_lim"] == 8192
    assert ".boundary = true" in r.stdout and "#define SMC_GAINS_BL " in r.stdout
    assert "--u-max 0.25 --phi 0.05 --out smc_gains_bl.h" in r.stdout
    assert run("--phi", "0.05", "--u-max", "0.25", "--name", "smc_gains_bl").stdout == r.stdout


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("--zeta", "-1"), "zeta"),
        (("--u-max", "2"), "exceeds the torque full scale"),
        (("--phi", "1e-12"), "too large"),
        (("--name", "9lives"), "not a C identifier"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(run, one_line_error, args, words):
    one_line_error(run(*args), words)


def test_generated_headers_compile_into_an_instance(run, gcc_strict, tmp_path):
    """Both flavours compile as C99 with the strict flags and initialise an smc_q15_t."""
    bl = tmp_path / "smc_gains_bl.h"
    assert run("--phi", "0.05", "--out", str(bl)).returncode == 0
    src = tmp_path / "use.c"
    src.write_text(
        '#include "smc_gains_paper.h"\n#include "smc_gains_bl.h"\n'
        "const smc_q15_t paper = SMC_GAINS_PAPER;\nconst smc_q15_t bl = SMC_GAINS_BL;\n"
    )
    gcc_strict(f"-I{C_DIR}", f"-I{tmp_path}", "-c", str(src), "-o", str(tmp_path / "use.o"))


def test_existing_header_is_refused_without_force_then_overwritten_with_it(
    run, one_line_error, tmp_path
):
    out = tmp_path / "smc_gains_paper.h"
    out.write_text("precious")
    line = one_line_error(run("--out", str(out)), str(out), "--force")
    assert "already exists" in line and out.read_text() == "precious"
    r = run("--out", str(out), "--force")
    assert r.returncode == 0, r.stderr
    assert out.read_bytes() == COMMITTED.read_bytes()


def test_unwritable_out_is_one_line_exit_2(run, one_line_error):
    one_line_error(run("--out", "/sys/smc_gains_x.h"), "/sys/smc_gains_x.h", "Permission denied")
