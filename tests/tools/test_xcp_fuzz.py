"""``python -m tools.xcp_fuzz``: a CI sample passes (C and Python compared), and the checks
see a skipped protection state machine and a stray write."""

import random

import pytest

from rig.native import twin
from tools import xcp_fuzz


def test_a_sample_passes_with_the_python_model_compared(run_module):
    r = run_module("tools.xcp_fuzz", "--count", "6000", "--seed", "5", "--python", timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    counts = dict(part.rsplit(" ", 1) for part in r.stdout.splitlines()[1].split(", "))
    assert int(counts["mismatches"]) == 0 and "violations" not in counts
    assert int(counts["ctos"]) >= 6000 and int(counts["unlocks"]) > 0
    assert int(counts["dtos"]) > 0 and int(counts["commits"]) > 0


def test_bad_count_is_one_line(run_module):
    r = run_module("tools.xcp_fuzz", "--count", "1")
    assert r.returncode == 2 and "must be an integer >= 2" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.fixture(scope="module")
def lib():
    return twin.load(twin.cached_library())


class Cheater(xcp_fuzz.Harness):
    """A babbler that holds the key: the babbler phase must say so."""

    def cto(self, cto: bytes) -> bytes:
        res = super().cto(cto)
        if cto[:1] == b"\xff" and res[:1] == b"\xff":
            self.unlock()
        return res


def test_the_babbler_checks_see_an_unlock(lib):
    h = Cheater(lib, python=False)
    xcp_fuzz.babbler(h, random.Random(0), 2000)
    assert any("unlocked without the key" in v for v in h.violations)


def test_the_master_checks_see_a_write_outside_the_slave(lib, monkeypatch):
    h = xcp_fuzz.Harness(lib, python=False)
    real = h.cto

    def stray(cto: bytes) -> bytes:
        res = real(cto)
        h.cn.fw.rx_ok += 1  # as if a CTO had written the supervisor's state
        return res

    monkeypatch.setattr(h, "cto", stray)
    xcp_fuzz.master(h, random.Random(0), 200)
    assert any("outside the XCP slave" in v for v in h.violations)
