"""The run configuration: built and validated once, then handed whole to every role.

``rig.run`` builds a `RunConfig` from its command line (`RunConfig.from_args`);
the role runners take it; a firmware child process receives it serialized
(`RunConfig.to_json` / `RunConfig.from_json`), never a hand-built argument
list, so an option cannot be forgotten on its way to the child.
"""

__all__ = [
    "BUS_KWARG_RESERVED",
    "LOG_SUFFIXES",
    "MODES",
    "RIG_FRAMES_PER_S",
    "ROLES",
    "SPIN_US_DEFAULT",
    "ConfigError",
    "RunConfig",
    "default_checks",
    "parse_bus_kwargs",
    "python_can_bus",
]

import argparse
import dataclasses
import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_model.params import SmcParamError, SmcParams
from firmware_model.smc_q15 import smc_init_q15
from rig.analysis.verdict import (
    RUN_METRICS,
    SIMULATE_METRICS,
    TIMING_CHECKS,
    Checks,
    Expectation,
    ExpectationError,
    parse_expectation,
)
from rig.hil.clocks import PERIOD_NS
from rig.hil.fault_spec import BABBLE_DLC, FaultSpec, FaultSpecError, parse_fault_spec
from rig.hil.live import LIVE_PORT, LiveError, check_group, parse_host_port
from rig.hil.logformats import WRITE_SUFFIXES, LogFormatError, log_format
from rig.hil.scenario_file import fields_of
from rig.plant.physics import STATE_NAMES, PlantParams
from rig.plant.simulator import PAPER_X0
from rig.wire.dbc import DBC_PATH
from rig.wire.frame_bits import frame_bits

LOG_SUFFIXES = WRITE_SUFFIXES  # and the text ones gzipped (rig.hil.logformats)
MODES = ("realtime", "lockstep")
ROLES = ("both", "plant", "firmware")
SPIN_US_DEFAULT = 1000  # real time: poll the clock, never sleep (a HIL rig's dedicated core)
_PATHS = ("dbc", "log", "trace", "metrics", "plot", "report", "junit")
KNOWN_METRICS = tuple(dict.fromkeys(RUN_METRICS + SIMULATE_METRICS))  # rig.run's and rig.simulate's
RIG_FRAMES_PER_S = 3 * 1000 + 10  # two sensor frames and a torque a tick; FwStatus at 10 Hz
BUS_KWARG_RESERVED = ("interface", "channel", "bitrate", "bustype")  # options of their own
_BUS_KWARG_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
BusValue = int | float | bool | str
_BABBLE_BITS = frame_bits(BABBLE_DLC)[1]  # an 8-byte frame without stuff bits: 111 bits
# Fields that are the rig.run option of the same name, as given (None: not given).
_SAME_AS_OPTION = (
    "bitrate", "dbc", "duration", "mode", "role", "watchdog", "spin_us", "start_timeout", "fault",
    "log", "trace", "metrics", "plot", "junit", "force", "quiet", "latch", "seed", "report",
    "live", "live_port", "plotjuggler",
)  # fmt: skip
_SMC_OPTIONS = ("zeta", "k_sw", "u_max", "phi")


class ConfigError(ValueError):
    """A configuration that cannot run: the message names the problem and the fix."""


@dataclass(frozen=True)
class RunConfig:
    """Everything one run of the rig needs, validated.

    Attributes
    ----------
    interface, channel : str, str or None
        python-can interface and channel (``--iface X`` is socketcan, channel X).
    bitrate : int
        Bus bit rate, bit/s.
    bus_kwargs : tuple of (str, int, float, bool or str)
        Further ``can.Bus`` keyword arguments (``--bus-kwargs port=43114``), sorted by key.
    dbc : Path
        The DBC checked against the codec at start-up.
    duration : float
        Run length, s.
    mode, role : str
        One of `MODES` and one of `ROLES`.
    watchdog : int
        Supervisor (and plant driver) watchdog, ticks, 1..255.
    spin_us : int
        Real time: poll the clock for this long before each deadline, us.
    start_timeout : float
        How long the plant repeats START until a firmware answers, s.
    seed : int
        Seed of the fault injection when the fault spec gives none (``seed=``).
    fault : str or None
        The ``--fault`` spec as given (parsed once by `faults`).
    fault_stream : int
        Which random stream this process's fault injector draws from.
    latch : bool
        The supervisor latches FAULT (``--no-latch`` clears it).
    log, trace, metrics, plot : Path or None
        Outputs.
    report : Path or None
        The report folder (``--report``: plots, metrics, verdict, scenario).
    live : str or None
        The live view's udp_multicast group (``--live``), None: no live view.
    live_port : int
        Its UDP port (``--live-port``).
    plotjuggler : str or None
        ``HOST:PORT`` that receives the trace rows as JSON over UDP.
    force, quiet : bool
        Overwrite outputs; print nothing but errors.
    smc : SmcParams
        Controller parameters.
    plant : PlantParams
        The plant's Table 1 parameters.
    payload : tuple of 2 floats
        Payload inertia at each link's tip, kg m^2, added to J_link (the controller's
        model does not know it).
    x0 : tuple of 8 floats
        Initial state, order ``rig.plant.physics.STATE_NAMES``.
    expect : tuple of str
        Expectations ``NAME OP NUMBER`` on the metrics (``--expect``, ``[expect] checks``).
    checks : Checks
        The built-in checks the scenario turns on.
    junit : Path or None
        JUnit XML of the verdict.
    source : str
        The scenario it came from (a name or a file; not compared: a printed config is
        the same configuration).
    """

    interface: str = "virtual"
    channel: str | None = None
    bitrate: int = 1_000_000
    bus_kwargs: tuple[tuple[str, BusValue], ...] = ()
    dbc: Path = DBC_PATH
    duration: float = 15.0
    mode: str = "realtime"
    role: str = "both"
    watchdog: int = 3
    spin_us: int = SPIN_US_DEFAULT
    start_timeout: float = 30.0
    fault: str | None = None
    fault_stream: int = 0
    latch: bool = True
    log: Path | None = None
    trace: Path | None = None
    metrics: Path | None = None
    plot: Path | None = None
    report: Path | None = None
    live: str | None = None
    live_port: int = LIVE_PORT
    plotjuggler: str | None = None
    force: bool = False
    quiet: bool = False
    smc: SmcParams = field(default_factory=SmcParams)
    seed: int = 0
    plant: PlantParams = field(default_factory=PlantParams)
    payload: tuple[float, float] = (0.0, 0.0)
    x0: tuple[float, ...] = PAPER_X0
    expect: tuple[str, ...] = ()
    checks: Checks = field(default_factory=Checks)
    junit: Path | None = None
    source: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        self._check()

    @property
    def plant_params(self) -> PlantParams:
        """The plant as simulated: Table 1 with the payloads added to the link inertias."""
        j = self.plant.j_link
        pay = self.payload
        return dataclasses.replace(self.plant, j_link=(j[0] + pay[0], j[1] + pay[1]))

    def expectations(self, known: tuple[str, ...] = RUN_METRICS) -> list[Expectation]:
        """The built-in checks that are on, then the expectations, parsed against the
        metrics of the entry that judges them (ExpectationError names an unknown one)."""
        return self.checks.expectations() + [parse_expectation(e, known) for e in self.expect]

    @property
    def cross_process(self) -> bool:
        """Every interface but python-can's in-process ``virtual`` reaches other processes."""
        return self.interface != "virtual"

    @property
    def faults(self) -> FaultSpec | None:
        """The parsed fault spec (validated at construction); without its own ``seed=``,
        it draws from the run's seed."""
        if self.fault is None:
            return None
        spec = parse_fault_spec(self.fault)
        return spec if "seed=" in self.fault else dataclasses.replace(spec, seed=self.seed)

    def _check(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"mode {self.mode!r}: use one of {', '.join(MODES)}")
        if self.role not in ROLES:
            raise ConfigError(f"role {self.role!r}: use one of {', '.join(ROLES)}")
        if self.role != "both" and not self.cross_process:
            raise ConfigError(
                f"--role {self.role} needs a peer in another process, which the in-process "
                "virtual bus cannot reach; use -i udp_multicast (python-can, needs msgpack), "
                "--iface vcan0 or a real adapter"
            )
        if self.bitrate <= 0:
            raise ConfigError(f"--bitrate {self.bitrate}: must be > 0")
        _check_bus_kwargs(self.bus_kwargs)
        if not 1 <= self.watchdog <= 255:
            raise ConfigError(f"--watchdog {self.watchdog}: must be in 1..255")
        if not 0 <= self.spin_us <= PERIOD_NS // 1000:
            raise ConfigError(f"--spin-us {self.spin_us}: must be in 0..{PERIOD_NS // 1000}")
        if not self.start_timeout > 0:
            raise ConfigError(f"--start-timeout {self.start_timeout}: must be > 0 s")
        self._check_outputs()
        self._check_live()
        self._check_faults()
        try:
            smc_init_q15(self.smc)
        except SmcParamError as e:
            raise ConfigError(f"controller parameters: {e}") from None
        _check_plant(self.plant, self.payload, self.x0)
        self._check_verdict()

    def _check_verdict(self) -> None:
        try:
            self.expectations(KNOWN_METRICS)
        except ExpectationError as e:
            raise ConfigError(str(e)) from None
        if self.role == "firmware" and (self.expect or self.checks != Checks() or self.junit):
            raise ConfigError(
                "expectations judge the plant's run; a firmware-only run has none "
                "(give them to the plant)"
            )

    def _check_outputs(self) -> None:
        if self.log is not None:
            try:
                log_format(self.log)
            except LogFormatError as e:
                raise ConfigError(f"--log {self.log}: {e}") from None
        if self.plot is not None and self.plot.suffix.lower() != ".png":
            raise ConfigError(f"--plot {self.plot}: must end in .png")
        if self.role == "firmware" and (self.trace or self.plot or self.report):
            raise ConfigError(
                "--trace, --plot and --report record the plant; a firmware-only run has none"
            )

    def _check_live(self) -> None:
        if not 0 < self.live_port < 65536:
            raise ConfigError(f"--live-port {self.live_port}: must be in 1..65535")
        if self.plotjuggler is not None:
            try:
                parse_host_port(self.plotjuggler)
            except ValueError as e:
                raise ConfigError(f"--plotjuggler {e}") from None
        if self.live is None:
            return
        try:
            check_group(self.live)
        except LiveError as e:
            raise ConfigError(str(e)) from None
        if self.interface == "udp_multicast" and self.live_port == LIVE_PORT:
            # Linux hands a socket bound to a port the datagrams of every group joined on
            # that port: the rig's own bus would receive the view's copies of its frames.
            raise ConfigError(
                f"--live: the rig's bus is udp_multicast on port {LIVE_PORT}, which the live "
                "view would echo into; give the view another port (--live-port 43114)"
            )

    def _check_faults(self) -> None:
        if self.seed < 0:
            raise ConfigError(f"--seed {self.seed}: must be an integer >= 0")
        if self.fault is None:
            return
        try:
            spec = parse_fault_spec(self.fault)
        except FaultSpecError as e:
            raise ConfigError(f"--fault: {e}") from None
        self._check_babble_rate(spec)

    def _check_babble_rate(self, spec: FaultSpec) -> None:
        # Physics: a babbler shares the wire with the rig; at best (no stuff bits) a frame
        # takes BABBLE_BITS, so the bus carries at most bitrate / BABBLE_BITS frames a second.
        room = self.bitrate // _BABBLE_BITS - RIG_FRAMES_PER_S
        if spec.babble_id is not None and spec.babble_hz > room:
            raise ConfigError(
                f"--fault babble at {spec.babble_hz:g} frames/s: a {self.bitrate} bit/s bus "
                f"carries at most {max(room, 0)} frames/s beside the rig's {RIG_FRAMES_PER_S} "
                f"({_BABBLE_BITS}-bit frames at best); give @{max(room, 0)} or less, or a "
                "higher --bitrate"
            )

    @classmethod
    def from_args(
        cls,
        args: argparse.Namespace,
        scenario: Mapping[str, Any] | None = None,
        bus_defaults: Mapping[str, Any] | None = None,
        source: str = "",
        overrides: Mapping[str, Any] | None = None,
    ) -> "RunConfig":
        """The configuration of a parsed command line (``rig.run``'s options, None where
        not given; ``overrides``: more of them, keyed as scenario targets) over a
        scenario's targets (`rig.hil.scenario_file.load_scenario`) over python-can's own
        configuration (``bus_defaults``: interface, channel, bitrate)."""
        cli = {**_cli_targets(args), **(overrides or {})}
        sc = dict(scenario or {})
        if not source and not sc and cli.get("role", "both") != "firmware":
            sc = default_checks()
        over = {**sc, **cli}
        over["expect"] = (*sc.get("expect", ()), *cli.get("expect", ()))  # --expect adds
        layers = [cli, sc, dict(bus_defaults or {})]
        over.update(_pick_bus(layers))
        smc = SmcParams(**fields_of(over, "smc"))
        plant = PlantParams(**fields_of(over, "plant"))
        checks = Checks(**fields_of(over, "checks"))
        x0 = dict(zip(STATE_NAMES, PAPER_X0, strict=True)) | over.pop("x0", {})
        fields = {k: v for k, v in over.items() if "." not in k}
        fields["bus_kwargs"] = tuple(sorted(fields["bus_kwargs"].items()))
        return cls(
            smc=smc, plant=plant, checks=checks, x0=tuple(x0.values()), source=source, **fields
        )

    @classmethod
    def from_scenario(
        cls, name_or_file: str | Path | None = None, overrides: Mapping[str, Any] | None = None
    ) -> "RunConfig":
        """A shipped scenario's or a file's configuration (None: the defaults), with
        ``overrides`` keyed as `rig.hil.scenario_file.SCHEMA`'s targets (``{"duration": 1.0,
        "smc.zeta": 0.2}``) laid over it, as options are. The bus is the scenario's or the
        virtual one (python-can's configuration is the command line's business).

        Raises ScenarioError (the file) or ConfigError / ValueError (the values)."""
        from rig.hil.scenario_file import load_scenario, resolve_scenario

        source = "" if name_or_file is None else str(name_or_file)
        targets = load_scenario(resolve_scenario(source)) if source else {}
        return cls.from_args(argparse.Namespace(), targets, None, source, overrides)

    def for_child(self, metrics: Path) -> "RunConfig":
        """The firmware child's configuration: this one, as the firmware role.

        The parent owns the plant's outputs and the log; the child writes only its
        metrics. The parent's plant injects the faults both ways (as against any external
        firmware), so the child runs clean.
        """
        return dataclasses.replace(
            self, role="firmware", log=None, trace=None, plot=None, report=None, metrics=metrics,
            live=None, plotjuggler=None,
            force=True, quiet=True, fault=None, fault_stream=1, expect=(), checks=Checks(),
            junit=None,
        )  # fmt: skip

    def to_json(self) -> str:
        d: dict[str, Any] = dataclasses.asdict(self)
        for k in _PATHS:
            d[k] = None if d[k] is None else str(d[k])
        return json.dumps(d, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "RunConfig":
        d = json.loads(text)
        for k in _PATHS:
            d[k] = None if d[k] is None else Path(d[k])
        smc = d.pop("smc")
        smc["j_eq"] = tuple(smc["j_eq"])
        plant: dict[str, Any] = {
            k: tuple(v) if isinstance(v, list) else v for k, v in d.pop("plant").items()
        }
        d["bus_kwargs"] = tuple((k, v) for k, v in d["bus_kwargs"])
        for k in ("payload", "x0", "expect"):
            d[k] = tuple(d[k])
        checks = Checks(**d.pop("checks"))
        return cls(smc=SmcParams(**smc), plant=PlantParams(**plant), checks=checks, **d)


def _check_bus_kwargs(items: tuple[tuple[str, BusValue], ...]) -> None:
    keys = [k for k, _ in items]
    for key, value in items:
        if not isinstance(key, str) or not _BUS_KWARG_KEY.fullmatch(key):
            raise ConfigError(f"--bus-kwargs {key!r}: a key is a Python name, e.g. port=43114")
        if key in BUS_KWARG_RESERVED:
            raise ConfigError(f"--bus-kwargs {key}=...: {key} has its own option; use -i, -c or -b")
        if not isinstance(value, int | float | str):  # bool is an int
            raise ConfigError(f"--bus-kwargs {key}: {value!r} is not a number, bool or text")
    if keys != sorted(set(keys)):
        raise ConfigError(f"--bus-kwargs: each key once, sorted (got {', '.join(keys)})")


def python_can_bus() -> dict[str, Any]:
    """python-can's own configuration (``~/.canrc``, ``can.ini``, ``CAN_INTERFACE`` /
    ``CAN_CHANNEL`` / ``CAN_BITRATE``, through ``can.util.load_config``): its interface,
    channel and bitrate; {} when it names no interface."""
    import can

    try:
        c = can.util.load_config()
    except can.CanInterfaceNotImplementedError as e:
        if '"None"' in str(e):  # no source names an interface: nothing configured
            return {}
        raise ConfigError(
            f"python-can's configuration (~/.canrc, CAN_INTERFACE): {e}; fix it, or give -i"
        ) from None
    out: dict[str, Any] = {"interface": str(c["interface"])}
    if c.get("channel") is not None:
        out["channel"] = str(c["channel"])
    if c.get("bitrate") is not None:
        try:
            out["bitrate"] = int(c["bitrate"])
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


def default_checks() -> dict[str, Any]:
    """What a run without a scenario checks, as scenario targets: the ``paper`` scenario's
    control checks, all but its timing ones (`rig.analysis.verdict.TIMING_CHECKS`): the
    control holds on a busy host whose deadlines do not."""
    from rig.hil.scenario_file import load_scenario, resolve_scenario

    targets = load_scenario(resolve_scenario("paper"))
    return {
        k: v
        for k, v in targets.items()
        if k.startswith("checks.") and k.removeprefix("checks.") not in TIMING_CHECKS
    }


def _check_plant(p: PlantParams, payload: tuple[float, float], x0: tuple[float, ...]) -> None:
    values = {
        "b_eq": p.b_eq, "k_stiff": p.k_stiff, "j_eq[0]": p.j_eq[0], "j_eq[1]": p.j_eq[1],
        "j_link[0]": p.j_link[0], "j_link[1]": p.j_link[1],
        "payload[0]": payload[0], "payload[1]": payload[1],
    }  # fmt: skip
    for name, v in values.items():
        positive = name.startswith("j_")
        if not math.isfinite(v) or v < 0 or (positive and v == 0):
            need = "> 0" if positive else ">= 0"
            raise ConfigError(f"plant {name} = {v!r}: must be a finite number {need}")
    if len(x0) != len(STATE_NAMES) or not all(math.isfinite(v) for v in x0):
        raise ConfigError(f"plant x0 = {x0!r}: needs {len(STATE_NAMES)} finite numbers")


def _cli_targets(args: argparse.Namespace) -> dict[str, Any]:
    """The options given on the command line, as scenario targets (None: not given)."""
    out: dict[str, Any] = {
        name: getattr(args, name)
        for name in _SAME_AS_OPTION
        if getattr(args, name, None) is not None
    }
    for name in _SMC_OPTIONS:
        if getattr(args, name, None) is not None:
            out[f"smc.{name}"] = getattr(args, name)
    if getattr(args, "bus_kwargs", None):
        out["bus_kwargs"] = dict(parse_bus_kwargs(args.bus_kwargs))
    if getattr(args, "expect", None):
        out["expect"] = tuple(args.expect)
    iface = getattr(args, "iface", None)
    interface, channel = getattr(args, "interface", None), getattr(args, "channel", None)
    if iface:
        if interface and interface != "socketcan":
            raise ConfigError(f"--iface implies socketcan; drop -i {interface} or --iface")
        if channel and channel != iface:
            raise ConfigError("--iface is the channel; drop -c/--channel")
        interface, channel = "socketcan", iface
    out.update({k: v for k, v in (("interface", interface), ("channel", channel)) if v})
    return out


def _pick_bus(layers: list[dict[str, Any]]) -> dict[str, Any]:
    """Interface, channel and bitrate from the layers: the command line, the scenario,
    python-can's configuration. The first layer that names an interface picks it (none:
    the in-process virtual bus); the channel and the bus kwargs (merged key by key) come
    from that layer or one above it (they belong to the interface); the bitrate from the
    command line, else the scenario (the bus it describes, whichever adapter runs it),
    else python-can's configuration when its interface was picked."""
    picked: dict[str, Any] = {"interface": "virtual", "channel": None}
    chosen = next((i for i, layer in enumerate(layers) if layer.get("interface")), None)
    if chosen is not None:
        picked["interface"] = layers[chosen]["interface"]
    upto = layers[: chosen + 1] if chosen is not None else layers[:-1]
    channels = [layer["channel"] for layer in upto if layer.get("channel") is not None]
    if channels:
        picked["channel"] = channels[0]
    kwargs: dict[str, Any] = {}  # driver options belong to their interface too, key by key
    for layer in reversed(upto):
        kwargs.update(layer.get("bus_kwargs", {}))
    picked["bus_kwargs"] = kwargs
    bitrate_from = layers[:-1] + ([layers[-1]] if chosen == len(layers) - 1 else [])
    bitrates = [layer["bitrate"] for layer in bitrate_from if layer.get("bitrate") is not None]
    if bitrates:
        picked["bitrate"] = bitrates[0]
    return picked
