"""rig.analysis.run_plots: the report's plots are written on full, short and all-zero
traces, and FAULT intervals come from the firmware's transitions."""

from types import SimpleNamespace

import numpy as np
import pytest

from rig.analysis.run_plots import (
    Interval,
    fault_intervals,
    plot_phase_plane,
    plot_signals,
    plot_timing,
)
from rig.hil.histogram import UsHistogram
from rig.offline.closed_loop import run_q15

pytest.importorskip("matplotlib")  # a core dependency; skip where it was left out

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FW_RUN, FW_FAULT = 1, 2  # firmware_model.codec.FwState


def _png(path):
    return path.read_bytes()[:8] == PNG_MAGIC and path.stat().st_size > 10_000


def _zero(n):
    return SimpleNamespace(x=np.zeros((n, 8)), u=np.zeros((n, 2)), dt=1e-3)


@pytest.fixture(scope="module")
def short_run():
    return run_q15(1.2)  # past the first switch of both links


TRACES = {"zero 1": lambda: _zero(1), "zero 5": lambda: _zero(5), "short": lambda: run_q15(0.05)}


@pytest.mark.parametrize("make", TRACES.values(), ids=TRACES.keys())
@pytest.mark.parametrize("phi", [None, 0.01])
def test_signals_and_phase_plane_on_any_trace(tmp_path, make, phi):
    t = make()
    sig, ph = tmp_path / "s.png", tmp_path / "p.png"
    plot_signals(t, sig, zeta=0.1, phi=phi, intervals=[Interval(0.0, 0.001, "outage")])
    plot_phase_plane(t, ph, zeta=0.1, phi=phi)
    assert _png(sig) and _png(ph)
    assert not list(tmp_path.glob("*.tmp"))


def test_signals_shade_fault_and_outage(tmp_path, short_run):
    path = tmp_path / "s.png"
    shaded = [Interval(0.2, 0.4, "outage"), Interval(0.203, 0.5, "FAULT")]
    plot_signals(short_run, path, zeta=0.1, intervals=shaded, title="faults")
    plain = tmp_path / "plain.png"
    plot_signals(short_run, plain, zeta=0.1)
    assert _png(path) and path.read_bytes() != plain.read_bytes()


def test_timing_panel_with_empty_and_filled_histograms(tmp_path):
    h = UsHistogram(over_ns=500_000)
    for ns in (0, 3_000, 40_000, 700_000):
        h.add_ns(ns)
    path = tmp_path / "t.png"
    plot_timing({"plant": h, "firmware": UsHistogram(over_ns=500_000)}, path)
    assert _png(path)


def test_timing_needs_a_histogram(tmp_path):
    with pytest.raises(ValueError, match="no histograms"):
        plot_timing({}, tmp_path / "t.png")
    assert not (tmp_path / "t.png").exists()


def test_fault_intervals_from_transitions():
    tr = [(1, FW_RUN), (101, FW_FAULT), (151, FW_RUN), (901, FW_FAULT)]
    got = fault_intervals(tr, ticks=1000, dt=1e-3)
    assert got == [Interval(0.1, 0.15, "FAULT"), Interval(0.9, 1.0, "FAULT")]
    assert fault_intervals([(1, FW_RUN)], 10, 1e-3) == []


def test_malformed_trace_is_refused(tmp_path):
    bad = SimpleNamespace(x=np.zeros((0, 8)), u=np.zeros((0, 2)), dt=1e-3)
    with pytest.raises(ValueError, match="expected"):
        plot_signals(bad, tmp_path / "s.png", zeta=0.1)
