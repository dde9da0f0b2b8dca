"""Fixtures shared by the C-twin, SIL, Cortex-M4 and PIL tests: the C tree's make, and
the check that a lock-step closed loop ran clean and wrote the offline run's trace."""

import json
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

C_DIR = Path(__file__).resolve().parents[2] / "firmware_model" / "c"


@pytest.fixture(scope="session")
def make_c() -> Callable[..., subprocess.CompletedProcess[str]]:
    """``make_c(target, build, *vars)``: ``make -C firmware_model/c TARGET BUILD=build``."""

    def make(target: str, build: Path, *extra: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            ["make", "-C", str(C_DIR), target, f"BUILD={build}", *extra],
            capture_output=True,
            text=True,
            timeout=600,
            check=False,
        )

    return make


@pytest.fixture(scope="session")
def check_lockstep_run(simulate_trace) -> Callable[..., dict[str, Any]]:
    """``check_lockstep_run(metrics, trace, duration_s)``: the run's metrics count every
    tick answered, with no E2E error and the driver never off, and its trace is byte-identical
    to ``rig.simulate --controller q15`` over the same duration; returns the metrics."""

    def check(metrics: Path, trace: Path, duration_s: str) -> dict[str, Any]:
        m = json.loads(metrics.read_text())
        ticks = round(float(duration_s) * 1000)
        assert m["ticks"] == ticks and m["unanswered_ticks"] == 0, m
        assert m["e2e_errors"] == 0 and m["driver_off_ticks"] == 0, m
        reference = simulate_trace("--controller", "q15", "--duration", duration_s)
        assert trace.read_bytes() == reference
        return m

    return check
