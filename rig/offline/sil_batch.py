"""The SIL batch backend: N whole lock-step rigs in C, tick-major, frames as bytes.

Each instance is what ``rig.run --mode lockstep`` runs in one process
(`rig.hil.loops.lockstep_both` on two `rig.hil.buses.FaultyBus` wrappers of one
virtual bus), in C (``rig/offline/c/sil_batch.c``):

* the plant (``rig/plant/c``: ``quantise``, the hold, ``rk4_link``) behind the C
  twin of the plant node (``rig/offline/c/plant_node.c``: the torque clamp, the fault
  flag, the CRC, counter and Tick checks and their counters);
* the firmware as the SIL node runs it (``firmware_model/c``: ``fw_node.c``, ``fw.c``,
  ``e2e_p2.c``, the generated codec, ``smc_q15.c``);
* between them the frames as bytes, through the bus fault model in tick time (the C
  mirror of `rig.hil.fault_model`: a send lane, an outage-only receive lane and a
  babbler per node, streams 0 (plant) and 1 (firmware)), fed in the order
  ``FaultyBus`` feeds them.

This module is bus-free and clock-free (``rig.offline`` imports no ``rig.hil``): an
instance is plain data. ``rig.hil.sil_config`` builds one from a `RunConfig` and turns
a result into the rig's metrics document and verdict.

The library is built with ``rig/offline/c``'s Makefile into the C batch backend's
cache (`rig.offline.c_batch`), on first use.
"""

__all__ = [
    "SIL_CHUNK",
    "SilBatchResult",
    "SilFaults",
    "SilInstance",
    "SilInstanceResult",
    "run_sil_batch",
]

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from firmware_model.params import SmcParams
from rig.analysis.trace import ControlSpec
from rig.plant.physics import PlantParams

SIL_CHUNK = 32  # instances per C call: their states and lanes stay in cache over a tick


@dataclass(frozen=True)
class SilFaults:
    """A `rig.hil.fault_spec.FaultSpec` as plain data, with its streams' seeds.

    Attributes
    ----------
    drop, duplicate, corrupt, reorder : float
        Probabilities per frame sent, 0..1.
    delay_s, jitter_s : float
        Fixed extra latency and the bound of the uniform jitter, s.
    outages : tuple of (start_s, length_s)
        Windows in which every frame is lost, both directions.
    babble_id : int or None
        The babbling node's 11-bit ID (None: no babbler).
    babble_hz : float
        Its rate, frames/s.
    send_seeds : (int, int)
        ``stream_seed(seed, stream, "send")`` of streams 0 (plant) and 1 (firmware).
    babble_seeds : (int, int)
        ``stream_seed(seed, stream, "babble")`` of the same streams.
    """

    drop: float = 0.0
    duplicate: float = 0.0
    corrupt: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    reorder: float = 0.0
    outages: tuple[tuple[float, float], ...] = ()
    babble_id: int | None = None
    babble_hz: float = 0.0
    send_seeds: tuple[int, int] = (0, 0)
    babble_seeds: tuple[int, int] = (0, 0)


@dataclass(frozen=True)
class SilInstance:
    """One lock-step rig: what `rig.hil.roles.run_plant_role` takes of its `RunConfig`.

    One process has no exemptions: the rig's own protocol frames (START, the
    end-of-tick marker) are sent only to a firmware in another process, so every frame
    of an instance goes through the faults.

    Attributes
    ----------
    controller : SmcParams
        The controller's parameters (``controller.*``).
    plant : PlantParams
        The plant's (``plant.*``).
    x0 : tuple of 8 floats
        Initial state (``plant.x0``).
    watchdog_ticks : int
        ``supervisor.watchdog``: the firmware's and the plant's watchdog, ticks.
    latch : bool
        ``supervisor.latch``.
    faults : SilFaults or None
        None: no fault wrapper at all (``faults.spec`` unset).
    control : ControlSpec
        The controller metrics' zeta and u_max (``controller.zeta``, ``controller.u_max``).
    band_rad : float
        The verdict's settling band (``expect.band_rad``), rad: `SettleWatch`'s.
    """

    controller: SmcParams
    plant: PlantParams
    x0: tuple[float, ...]
    watchdog_ticks: int = 3
    latch: bool = True
    faults: SilFaults | None = None
    control: ControlSpec = field(default_factory=ControlSpec)
    band_rad: float = 0.02


@dataclass
class SilInstanceResult:
    """What one instance counted, in the rig's names (`rig.hil.measure`'s sources).

    Attributes
    ----------
    ticks : int
        Plant ticks run.
    x : ndarray (ticks, 8) or None
        The trace's states (``trace=True``): the rig's ``Recorder`` rows.
    raw : ndarray of int64 (ticks, 8) or None
        The trace's raw columns: the six sensed values and the applied torques.
    x_final : tuple of 8 floats
        The state after the last tick.
    plant : dict of str to int
        `rig.hil.plant_node.PlantNode`'s counters by attribute name (``rx`` as
        ``rx_<reason>``), ``fw_state`` -1 for None.
    firmware : dict of str to int
        ``fw_t``'s state, fault code and counters (`rig.hil.measure.firmware_metrics`'
        sources) and ``sat_count``.
    rejects : tuple of int
        ``fw_t.rejects`` by reason (index 0 unused).
    transitions : list of (int, int)
        ``FirmwareNode.transitions``: (firmware tick, new state).
    ports : dict of str to int
        ``frames_tx``, ``frames_rx`` and ``bits`` of the plant's port, ``fw_frames_tx``
        and ``fw_frames_rx`` of the firmware's.
    latency_count : int
        Answers whose latency the rig measured (each is 0 ns in one process).
    injected, injected_e2e : dict of str to int
        Per fault kind (`rig.hil.fault_spec.FAULT_KINDS`), summed over both wrappers.
    in_flight : int
        Frames still held for delay or reorder at the end.
    trace_metrics : dict
        `rig.analysis.trace.RunningMetrics.values` of the run's rows.
    settle : dict
        `rig.analysis.verdict.SettleWatch.values` of the run's rows.
    """

    ticks: int
    x_final: tuple[float, ...]
    plant: dict[str, int]
    firmware: dict[str, int]
    rejects: tuple[int, ...]
    transitions: list[tuple[int, int]]
    ports: dict[str, int]
    latency_count: int
    injected: dict[str, int]
    injected_e2e: dict[str, int]
    in_flight: int
    trace_metrics: dict[str, float | int | None] = field(default_factory=dict)
    settle: dict[str, float | None] = field(default_factory=dict)
    x: np.ndarray | None = None
    raw: np.ndarray | None = None


@dataclass
class SilBatchResult:
    """Every instance's result, in the order given."""

    duration: float
    instances: list[SilInstanceResult]


def run_sil_batch(
    duration: float,
    instances: Sequence[SilInstance],
    trace: bool = False,
) -> SilBatchResult:
    """Run every instance for ``duration`` s of lock-step, in C, `SIL_CHUNK` at a time.

    Parameters
    ----------
    duration : float
        Simulated time, s (``round(duration / DT)`` ticks, as the rig).
    instances : sequence of SilInstance
        The rigs to run.
    trace : bool
        Keep each instance's trace rows (``x``, ``raw``).

    Returns
    -------
    SilBatchResult
        Per instance, what the lock-step rig's metrics are made of, bit for bit.
    """
    raise NotImplementedError("the SIL batch's C core is being built (branch h23sil)")
