"""The SIL batch (rig/offline/c/sil_batch.c) against the lock-step rig, bit for bit.

Each case runs ``rig.run --mode lockstep``'s plant role in this process
(`rig.hil.roles.run_plant_role`, both nodes on a virtual bus, as a campaign's lock-step
instance does) and the same configuration through `rig.offline.sil_batch.run_sil_batch`,
then requires the trace (states and raw columns, as bytes) and the whole metrics document
(`rig.hil.sil_config.sil_metrics`: every counter, the fault counts injected and detected,
the outage windows, the trace figures and the verdict) to be the rig's; only the wall
time differs. Durations are short where the proof is the same.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.formats import U_LSB_NM
from rig.hil.config import RunConfig
from rig.hil.fault_spec import FaultSpec, format_fault_spec
from rig.hil.plant_node import ACTUATOR_LIMIT_NM
from rig.hil.roles import Stopper, run_plant_role
from rig.hil.scenario_file import scenario_config
from rig.hil.sil_config import sil_instance, sil_metrics, sil_refusal
from rig.native.twin import find_compiler
from rig.offline.sil_batch import SilInstance, refusal, run_sil_batch

pytestmark = pytest.mark.skipif(find_compiler() is not None, reason="needs make and a C compiler")

DBC_LOAD = 40.0  # the DBC's load as the entry gives it: carried through as given
TIMES = ("wall_s", "realtime_factor")  # the only fields the batch measures on its own
# rig.run --fault specs of the byte-identity set (/work/tools-local/digest.sh's)
DIGEST_SPECS = (
    "drop=0.01",
    "outage=2.0s+0.1s",
    "delay=0.002s",
    "babble=0x100@5000",
    "drop=1",
    "corrupt=0.02,seed=3",
)
FAULT_SCENARIOS = ("drops_5pct", "sensor_loss", "babbling_node")  # the shipped ones with faults


def config(scenario: str | None, duration: float, **changes: object) -> RunConfig:
    return scenario_config(
        scenario,
        {"run.mode": "lockstep", "outputs.quiet": True, "run.duration": duration, **changes},
    )


def rig_run(cfg: RunConfig) -> tuple[dict[str, object], np.ndarray, np.ndarray]:
    r = run_plant_role(cfg, Stopper(), DBC_LOAD, keep_trace=True)
    assert r.error is None and r.trace is not None and r.trace.raw is not None
    return r.metrics, r.trace.x, r.trace.raw


def assert_same_run(cfg: RunConfig, sil: object) -> None:
    """The SIL instance's trace bytes and metrics document are the rig's."""
    m, x, raw = rig_run(cfg)
    assert sil.x is not None and sil.raw is not None
    assert sil.x.tobytes() == np.ascontiguousarray(x).tobytes()
    assert sil.raw.tobytes() == np.ascontiguousarray(raw, dtype=np.int64).tobytes()
    mine = sil_metrics(cfg, sil, DBC_LOAD)
    assert {k: v for k, v in mine.items() if k not in TIMES} == {
        k: v for k, v in m.items() if k not in TIMES
    }


def test_the_instance_takes_what_the_rig_takes():
    cfg = config("sensor_loss", 1.0)
    inst = sil_instance(cfg)
    assert sil_refusal(cfg) is None
    assert inst.watchdog_ticks == cfg.supervisor.watchdog and inst.latch == cfg.supervisor.latch
    assert inst.faults is not None and inst.faults.spec.outages == cfg.fault_spec.outages
    assert SilInstance(inst.controller, inst.plant, inst.x0).limit_nm == ACTUATOR_LIMIT_NM


def test_fault_free_paper_is_the_rig():
    cfg = config("paper", 2.0)
    (sil,) = run_sil_batch(cfg.run.duration, [sil_instance(cfg)], trace=True).instances
    assert sil.ticks == 2000 and sil.injected["drop"] == 0
    assert_same_run(cfg, sil)


@pytest.mark.parametrize("scenario", FAULT_SCENARIOS)
def test_every_shipped_fault_scenario_is_the_rig(scenario):
    cfg = config(scenario, 6.0)  # sensor_loss's outage is at 5.0-5.2 s
    assert cfg.fault_spec is not None
    (sil,) = run_sil_batch(cfg.run.duration, [sil_instance(cfg)], trace=True).instances
    assert sum(sil.injected.values()) > 0
    assert_same_run(cfg, sil)


def test_the_digest_specs_in_one_batch_are_each_the_rig():
    """The six fault specs of the byte-identity set, one batch (one chunk, tick-major): each
    instance is its own rig run, whatever runs beside it."""
    cfgs = [config(None, 3.0, **{"faults.spec": spec}) for spec in DIGEST_SPECS]
    batch = run_sil_batch(3.0, [sil_instance(c) for c in cfgs], trace=True).instances
    for cfg, sil in zip(cfgs, batch, strict=True):
        assert_same_run(cfg, sil)
    # without the trace the C keeps every figure itself: the same documents
    bare = run_sil_batch(3.0, [sil_instance(c) for c in cfgs]).instances
    for cfg, sil, lean in zip(cfgs, batch, bare, strict=True):
        assert lean.x is None and lean.raw is None
        assert sil_metrics(cfg, lean, DBC_LOAD) == sil_metrics(cfg, sil, DBC_LOAD)
    kinds = [k for s in batch for k, v in s.injected.items() if v]
    assert {"drop", "outage", "delay", "babble", "corrupt"} <= set(kinds)


def test_an_outage_trip_and_its_window_are_the_rigs():
    cfg = config(None, 3.0, **{"faults.spec": "outage=2.0s+0.1s"})
    (sil,) = run_sil_batch(3.0, [sil_instance(cfg)], trace=True).instances
    m = sil_metrics(cfg, sil, DBC_LOAD)
    (w,) = m["faults"]["outage_windows"]
    assert w["tripped"] and w["reaction_ticks"] == cfg.supervisor.watchdog
    assert m["firmware"]["state"] == "FAULT" and sil.transitions


def test_refused_configurations_say_why():
    assert "lock-step" in sil_refusal(config(None, 1.0, **{"run.mode": "realtime"}))
    spec = FaultSpec(outages=tuple((float(k), 0.01) for k in range(9)))
    inst = sil_instance(config(None, 1.0, **{"faults.spec": format_fault_spec(spec)}))
    assert "at most 8" in refusal(inst)
    with pytest.raises(ValueError, match="instance 0: 9 outage windows"):
        run_sil_batch(1.0, [inst])
    with pytest.raises(ValueError, match="at least one tick"):
        run_sil_batch(0.0, [sil_instance(config(None, 1.0))])


# -- the property: any fault spec, seed and plant variation ---------------------------------

PROPERTY_S = 0.4  # 400 ticks: every fault kind acts many times over
QUICK_EXAMPLES = 8  # the quick profile's count; CI draws CI_EXAMPLES' (tests/conftest.py)
_RATE = st.sampled_from([0.0, 0.0, 0.01, 0.1, 0.3, 1.0])
_BABBLE_IDS = st.sampled_from([0x100, 0x110, 0x111, 0x010, 0x300, 0x123])


@st.composite
def fault_specs(draw: st.DrawFn) -> FaultSpec:
    outages = draw(
        st.lists(
            st.tuples(
                st.integers(0, 380).map(lambda k: k / 1000),
                st.integers(1, 60).map(lambda k: k / 1000),
            ),
            max_size=2,
        )
    )
    babble = draw(st.one_of(st.none(), _BABBLE_IDS))
    return FaultSpec(
        drop=draw(_RATE),
        duplicate=draw(_RATE),
        corrupt=draw(_RATE),
        delay_s=draw(st.sampled_from([0.0, 0.001, 0.0025, 0.004])),
        jitter_s=draw(st.sampled_from([0.0, 0.0, 0.0015, 0.003])),
        reorder=draw(_RATE),
        outages=tuple(outages),
        babble_id=babble,
        babble_hz=0 if babble is None else draw(st.sampled_from([300.0, 1000.0, 4000.0])),
        seed=draw(st.integers(0, 2**40)),
    )


def test_any_faults_seed_and_plant_are_the_rig(ci_examples):
    n = ci_examples if settings().max_examples > 200 else min(ci_examples, QUICK_EXAMPLES)

    @settings(max_examples=n)
    @given(
        fault_specs(),
        st.floats(0.5, 2.0),  # the links' inertia, times the paper's
        st.floats(-0.3, 0.3),  # th1' at the start, rad/s
        st.booleans(),
        st.integers(1, 8),
    )
    def check(spec, j_scale, thd0, latch, watchdog):
        base = config(None, PROPERTY_S)
        j_link = tuple(v * j_scale for v in base.plant.j_link)
        x0 = (0.0, thd0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0)
        cfg = config(
            None,
            PROPERTY_S,
            **{
                "faults.spec": format_fault_spec(spec),
                "plant.j_link": j_link,
                "plant.x0": x0,
                "supervisor.latch": latch,
                "supervisor.watchdog": watchdog,
            },
        )
        (sil,) = run_sil_batch(PROPERTY_S, [sil_instance(cfg)], trace=True).instances
        assert_same_run(cfg, sil)
        assert math.isfinite(sil.x_final[0])

    check()


@pytest.mark.parametrize("duration", [0.001, 0.005, 0.008, 0.137, 0.257, 1.003])
def test_the_means_are_numpys_at_any_tick_count(duration):
    """The C sums the rows along numpy's pairwise tree (leaves under 8, whole groups of 8,
    tails): every mean is the rig's bit for bit, whatever the count."""
    cfg = config(None, duration, **{"faults.spec": "drop=0.2,seed=5"})
    (sil,) = run_sil_batch(duration, [sil_instance(cfg)], trace=True).instances
    assert sil.x is not None and sil.raw is not None
    u = sil.raw[:, 6:8] * U_LSB_NM
    for name, col in (
        ("theta1_mean", sil.x[:, 0]),
        ("u2_mean", u[:, 1]),
        ("phi2_mean", sil.x[:, 6]),
    ):
        assert sil.trace_metrics[name] == float(col.mean()), name
    assert_same_run(cfg, sil)
