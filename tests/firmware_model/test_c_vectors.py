"""``make -C firmware_model/c test``: the C runner over every golden vector, bit-exact.

The runner is built twice (plain -O2 and -fsanitize=undefined,address) with
-std=c99 -Wall -Wextra -Wconversion -Wsign-conversion -Werror; both must
report 0 mismatches. A corrupted vector must make it fail, and the SIL node
must compile warning-free (it only runs where there is SocketCAN).
"""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
C_DIR = REPO / "firmware_model" / "c"
VECTORS = C_DIR / "vectors"


@pytest.fixture
def make(make_c):
    """``make(target, build, *vars)``: the conftest's make_c, skipped without gcc or make."""
    if shutil.which("gcc") is None or shutil.which("make") is None:
        pytest.skip("gcc or make not found: the C twin cannot be built here")
    return make_c


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    return tmp_path_factory.mktemp("c_build")


def test_make_test_is_bit_exact_plain_and_sanitized(build, make):
    r = make("test", build)
    assert r.returncode == 0, r.stdout + r.stderr
    totals = re.findall(
        r"^total: (\d+) records in (\d+) files, (\d+) mismatches: (.*)$", r.stdout, flags=re.M
    )
    assert len(totals) == 2, r.stdout  # plain, then sanitized
    n_files = len(list(VECTORS.glob("*.txt")))
    for records, files, mismatches, verdict in totals:
        assert int(files) == n_files and int(records) > 25_000
        assert mismatches == "0" and verdict == "PASS (bit-exact)"
    assert "runtime error" not in r.stderr and "AddressSanitizer" not in r.stderr


def test_runner_fails_on_a_wrong_output(build, make, tmp_path):
    r = make(str(build / "vector_runner"), build)
    assert r.returncode == 0, r.stderr
    lines = (VECTORS / "edge_smc.txt").read_text().splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith("S "))
    fields = lines[i].split()
    fields[7] = str(int(fields[7]) + 1)  # u1 off by one LSB
    lines[i] = " ".join(fields)
    bad = tmp_path / "bad.txt"
    bad.write_text("\n".join(lines) + "\n")
    r = subprocess.run([str(build / "vector_runner"), str(bad)], capture_output=True, text=True)
    assert r.returncode == 1
    assert "1 mismatches" in r.stdout and "step u1: expected" in r.stderr


def test_runner_fails_on_a_malformed_file(build, make, tmp_path):
    r = make(str(build / "vector_runner"), build)
    assert r.returncode == 0, r.stderr
    bad = tmp_path / "bad.txt"
    bad.write_text("TLFMVEC 1 bad 2\nS 1 2 3\nQ 1\n")
    r = subprocess.run([str(build / "vector_runner"), str(bad)], capture_output=True, text=True)
    assert r.returncode == 1 and "malformed" in r.stderr


def test_sil_node_compiles_warning_free(build, make):
    if not Path("/usr/include/linux/can.h").exists():
        pytest.skip("no Linux CAN headers (linux-libc-dev)")
    r = make("sil", build)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (build / "sil_node").exists()
    usage = subprocess.run([str(build / "sil_node")], capture_output=True, text=True)
    assert usage.returncode == 2 and "usage: sil_node IFACE" in usage.stderr
