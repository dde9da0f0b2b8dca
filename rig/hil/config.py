"""The run configuration: typed sections, built and validated once, handed whole to
every role.

`RunConfig`'s fields are the scenario file's sections (`rig.hil.sections`) and their
fields its keys (`rig.hil.settings`): ``cfg.controller.zeta`` is ``[controller] zeta``,
the command line's dest ``controller.zeta``, a scenario change's and a campaign
field's name. Each section checks its values when it is made; `RunConfig` checks what
spans sections. The command line (`rig.cli`), a scenario file
(`rig.hil.scenario_file`), `rig.api.Scenario` and a campaign instance give
``{name: value}`` layers to `RunConfig.layered`; a firmware child process receives the
configuration serialized (`RunConfig.to_json` / `RunConfig.from_json`), never a
hand-built argument list.
"""

__all__ = ["RunConfig", "parse_bus_kwargs", "python_can_bus"]

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from firmware_model.params import SmcParams
from rig.analysis.verdict import RUN_METRICS, Expectation
from rig.hil import settings
from rig.hil.calibrate_spec import Calibration, parse_entry
from rig.hil.fault_spec import FaultSpec, parse_fault_spec
from rig.hil.live import LIVE_PORT
from rig.hil.sections import (
    RIG_FRAMES_PER_S,
    Bus,
    BusValue,
    Calibrate,
    Controller,
    Daq,
    Expect,
    Faults,
    Live,
    Outputs,
    Plant,
    Run,
    Supervisor,
    babble_bits,
    frames_room,
)
from rig.hil.settings import ConfigError
from rig.hil.xcp_master import daq_layout
from rig.plant.physics import DT


@dataclass(frozen=True)
class RunConfig:
    """Everything one run of the rig needs, validated: one field a section.

    ``source`` is the scenario it came from (a name or a file; not compared: a printed
    config is the same configuration).
    """

    plant: Plant = dataclasses.field(default_factory=Plant)
    controller: Controller = dataclasses.field(default_factory=Controller)
    calibrate: Calibrate = dataclasses.field(default_factory=Calibrate)
    daq: Daq = dataclasses.field(default_factory=Daq)
    supervisor: Supervisor = dataclasses.field(default_factory=Supervisor)
    run: Run = dataclasses.field(default_factory=Run)
    bus: Bus = dataclasses.field(default_factory=Bus)
    faults: Faults = dataclasses.field(default_factory=Faults)
    outputs: Outputs = dataclasses.field(default_factory=Outputs)
    live: Live = dataclasses.field(default_factory=Live)
    expect: Expect = dataclasses.field(default_factory=Expect)
    source: str = dataclasses.field(default="", compare=False)

    def __post_init__(self) -> None:
        self._check_role()
        self._check_live()
        self._check_babble_rate()
        _ = self.calibrations  # each scheduled gain set is one the firmware takes
        self._check_xcp()
        self._check_daq_load()

    @property
    def fault_spec(self) -> FaultSpec | None:
        """The parsed fault spec (validated at construction); without its own ``seed=``,
        it draws from ``run.seed``."""
        text = self.faults.spec
        if text is None:
            return None
        spec = parse_fault_spec(text)
        return spec if "seed=" in text else dataclasses.replace(spec, seed=self.run.seed)

    @property
    def calibrations(self) -> tuple[tuple[int, SmcParams], ...]:
        """The scheduled gain sets, by tick: ``(n, params)``, tick n's step and the ones
        after it run on ``params`` (the run's controller with every change up to tick n).
        Raises ConfigError for a tick past the run's end, a set the firmware refuses
        (`smc_init_q15`, the controller's line) or a boundary layer switched on."""
        by_tick: dict[int, list[Calibration]] = {}
        for text in self.calibrate.schedule:
            c = parse_entry(text)
            by_tick.setdefault(c.tick, []).append(c)
        out: list[tuple[int, SmcParams]] = []
        controller = self.controller
        last = round(self.run.duration / DT) - 1
        for tick in sorted(by_tick):
            controller = self._calibrated(controller, by_tick[tick], last)
            out.append((tick, controller.params))
        return tuple(out)

    def _calibrated(
        self, controller: Controller, changes: list[Calibration], last: int
    ) -> Controller:
        """``controller`` with one tick's changes; ConfigError names the entry."""
        for c in changes:
            at = f"calibrate.schedule: {c.name}={c.value!r}@{c.tick * DT:g}s"
            if c.tick > last:
                raise ConfigError(
                    f"{at}: the run's last tick is at {last * DT:g}s (run.duration "
                    f"{self.run.duration:g} s); give an earlier time or a longer run"
                )
            if c.name == "controller.phi" and self.controller.phi is None:
                raise ConfigError(
                    f"{at}: the run uses sgn(S) (controller.phi none); the boundary layer is "
                    "on or off for a whole run: give controller.phi for the run"
                )
        values: dict[str, Any] = {c.name.split(".", 1)[1]: c.value for c in changes}
        try:
            return dataclasses.replace(controller, **values)
        except ConfigError as e:
            raise ConfigError(f"calibrate.schedule at {changes[0].tick * DT:g}s: {e}") from None

    def expectations(self, known: tuple[str, ...] = RUN_METRICS) -> list[Expectation]:
        """The verdict's expectations (`Expect.expectations`)."""
        return self.expect.expectations(known)

    def _check_role(self) -> None:
        role = self.run.role
        if role != "both" and not self.bus.cross_process:
            raise ConfigError(
                f"--role {role} needs a peer in another process, which the in-process "
                "virtual bus cannot reach; use -i udp_multicast (python-can, needs msgpack), "
                "--iface vcan0 or a real adapter"
            )
        if role != "firmware":
            return
        out = self.outputs
        if self.expect != Expect() or out.junit:
            raise ConfigError(
                "expectations judge the plant's run; a firmware-only run has none "
                "(give them to the plant)"
            )
        if out.trace or out.plot or out.report:
            raise ConfigError(
                "--trace, --plot and --report record the plant; a firmware-only run has none"
            )

    def _check_live(self) -> None:
        if self.live.group is None:
            return
        if self.bus.interface == "udp_multicast" and self.live.port == LIVE_PORT:
            # Linux hands a socket bound to a port the datagrams of every group joined on
            # that port: the rig's own bus would receive the view's copies of its frames.
            raise ConfigError(
                f"--live: the rig's bus is udp_multicast on port {LIVE_PORT}, which the live "
                "view would echo into; give the view another port (--live-port 43114)"
            )

    @property
    def uses_xcp(self) -> bool:
        """The run has the rig's XCP master talk to the firmware (a calibration or DAQ)."""
        return bool(self.calibrate.schedule or self.daq.measure)

    def _check_xcp(self) -> None:
        if self.outputs.daq and not self.daq.measure:
            raise ConfigError(
                "--daq FILE.mf4 records the measurements --measure names: give --measure NAME..."
            )
        if not self.uses_xcp:
            return
        if self.run.role == "firmware":
            raise ConfigError(
                "--calibrate, --daq and --measure are the plant's XCP master's; give them "
                "to the plant (a firmware-only run has none)"
            )

    def _check_daq_load(self) -> None:
        dto_hz = daq_layout(self.daq.measure).dtos_per_tick * 1000 if self.daq.measure else 0
        if not dto_hz:
            return
        spec = None if self.faults.spec is None else parse_fault_spec(self.faults.spec)
        babble_hz = spec.babble_hz if spec is not None and spec.babble_id is not None else 0.0
        room = frames_room(self.bus.bitrate) - babble_hz
        if dto_hz > room:
            raise ConfigError(
                f"--measure: {len(self.daq.measure)} measurements take {dto_hz // 1000} DTOs a "
                f"tick, {dto_hz} frames/s; a {self.bus.bitrate} bit/s bus carries at most "
                f"{max(int(room), 0)} frames/s beside the rig's {RIG_FRAMES_PER_S}"
                f"{' and the babbler' if babble_hz else ''} ({babble_bits()}-bit frames at "
                "best); measure fewer, or give a higher --bitrate"
            )

    def _check_babble_rate(self) -> None:
        spec = None if self.faults.spec is None else parse_fault_spec(self.faults.spec)
        room = frames_room(self.bus.bitrate)
        if spec is not None and spec.babble_id is not None and spec.babble_hz > room:
            raise ConfigError(
                f"--fault babble at {spec.babble_hz:g} frames/s: a {self.bus.bitrate} bit/s "
                f"bus carries at most {max(room, 0)} frames/s beside the rig's "
                f"{RIG_FRAMES_PER_S} ({babble_bits()}-bit frames at best); give "
                f"@{max(room, 0)} or less, or a higher --bitrate"
            )

    @classmethod
    def layered(
        cls,
        given: Mapping[str, Any] | None = None,
        scenario: Mapping[str, Any] | None = None,
        bus_defaults: Mapping[str, Any] | None = None,
        source: str = "",
    ) -> "RunConfig":
        """The configuration of settings ``given`` (the command line's, a change's:
        ``{"controller.zeta": 0.2}``) over a scenario's (`rig.hil.scenario_file`) over
        python-can's own configuration (``bus_defaults``: ``bus.interface``,
        ``bus.channel``, ``bus.bitrate``). ``expect.checks`` and ``calibrate.schedule``
        add up."""
        sc, top = dict(scenario or {}), dict(given or {})
        over = {**sc, **top}
        for adds in ("expect.checks", "calibrate.schedule"):  # the given add to the file's
            over[adds] = (*sc.get(adds, ()), *top.get(adds, ()))
        over.update(_pick_bus([top, sc, dict(bus_defaults or {})]))
        if over["calibrate.schedule"] and "run.mode" not in over:
            # a scheduled gain set lands on its tick only in lock-step (the XCP master
            # commits it before that tick's marker): the mode no layer chose is lock-step
            over["run.mode"] = "lockstep"
        return settings.build(cls, over, source=source)

    def changed(self, values: Mapping[str, Any]) -> "RunConfig":
        """This configuration with some settings changed, checked again."""
        return settings.changed(self, values)

    def document(self) -> dict[str, Any]:
        """The configuration as a scenario document (``--print-config``, the metrics'
        ``scenario``): a file of it is the same run."""
        return settings.document(self)

    def for_child(self, metrics: Path) -> "RunConfig":
        """The firmware child's configuration: this one, as the firmware role.

        The parent owns the plant's outputs and the log; the child writes only its
        metrics. The parent's plant injects the faults both ways (as against any external
        firmware), so the child runs clean.
        """
        return dataclasses.replace(
            self,
            run=dataclasses.replace(self.run, role="firmware", fault_stream=1),
            outputs=Outputs(metrics=metrics, force=True, quiet=True),
            live=Live(),
            faults=Faults(),
            expect=Expect(),
            calibrate=Calibrate(),  # the plant's XCP master downloads the gains
            daq=Daq(),  # and records the DAQ list
        )

    def to_json(self) -> str:
        return json.dumps({**settings.to_plain(self), "source": self.source}, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "RunConfig":
        d = json.loads(text)
        source = d.pop("source")
        return settings.from_plain(cls, d, source=source)


def python_can_bus() -> dict[str, Any]:
    """python-can's own configuration (``~/.canrc``, ``can.ini``, ``CAN_INTERFACE`` /
    ``CAN_CHANNEL`` / ``CAN_BITRATE``, through ``can.util.load_config``): its
    ``bus.interface``, ``bus.channel`` and ``bus.bitrate``; {} when it names no
    interface."""
    import can

    try:
        c = can.util.load_config()
    except can.CanInterfaceNotImplementedError as e:
        if '"None"' in str(e):  # no source names an interface: nothing configured
            return {}
        raise ConfigError(
            f"python-can's configuration (~/.canrc, CAN_INTERFACE): {e}; fix it, or give -i"
        ) from None
    out: dict[str, Any] = {"bus.interface": str(c["interface"])}
    if c.get("channel") is not None:
        out["bus.channel"] = str(c["channel"])
    if c.get("bitrate") is not None:
        try:
            out["bus.bitrate"] = int(c["bitrate"])
        except (TypeError, ValueError):
            raise ConfigError(
                f"python-can's configuration: bitrate {c['bitrate']!r} is not an integer"
            ) from None
    return out


def parse_bus_kwargs(words: list[str] | None) -> tuple[tuple[str, BusValue], ...]:
    """``key=value`` words as python-can's own tools read them: a value that looks like an
    int, a float or True/False becomes one (``can.util.cast_from_string``). Sorted by key;
    a key given twice is refused."""
    from can.util import cast_from_string

    out: dict[str, BusValue] = {}
    for word in words or ():
        key, eq, value = word.partition("=")
        if not eq or not key:
            raise ConfigError(f"--bus-kwargs {word!r}: give key=value, e.g. port=43114")
        if key in out:
            raise ConfigError(f"--bus-kwargs: {key} given twice")
        out[key] = cast_from_string(value)
    return tuple(sorted(out.items()))


def _pick_bus(layers: list[dict[str, Any]]) -> dict[str, Any]:
    """``bus.interface``, ``bus.channel``, ``bus.kwargs`` and ``bus.bitrate`` from the
    layers: the command line, the scenario, python-can's configuration. The first layer
    that names an interface picks it (none: the in-process virtual bus); the channel and
    the bus kwargs (merged key by key) come from that layer or one above it (they belong
    to the interface); the bitrate from the command line, else the scenario (the bus it
    describes, whichever adapter runs it), else python-can's configuration when its
    interface was picked."""
    picked: dict[str, Any] = {"bus.interface": "virtual", "bus.channel": None}
    chosen = next((i for i, layer in enumerate(layers) if layer.get("bus.interface")), None)
    if chosen is not None:
        picked["bus.interface"] = layers[chosen]["bus.interface"]
    upto = layers[: chosen + 1] if chosen is not None else layers[:-1]
    channels = [layer["bus.channel"] for layer in upto if layer.get("bus.channel") is not None]
    if channels:
        picked["bus.channel"] = channels[0]
    kwargs: dict[str, Any] = {}  # driver options belong to their interface too, key by key
    for layer in reversed(upto):
        kwargs.update(layer.get("bus.kwargs", ()))
    picked["bus.kwargs"] = tuple(sorted(kwargs.items()))
    bitrate_from = layers[:-1] + ([layers[-1]] if chosen == len(layers) - 1 else [])
    rates = [layer["bus.bitrate"] for layer in bitrate_from if layer.get("bus.bitrate") is not None]
    if rates:
        picked["bus.bitrate"] = rates[0]
    return picked
