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
    "parse_bus_kwargs",
]

import argparse
import dataclasses
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_model.params import SmcParamError, SmcParams
from firmware_model.smc_q15 import smc_init_q15
from rig.hil.faults import BABBLE_DLC, FaultSpec, FaultSpecError, parse_fault_spec
from rig.hil.loop import PERIOD_NS
from rig.wire.busload import frame_bits
from rig.wire.dbc import DBC_PATH

LOG_SUFFIXES = (".asc", ".blf", ".log", ".csv", ".trc", ".mf4", ".txt")
MODES = ("realtime", "lockstep")
ROLES = ("both", "plant", "firmware")
SPIN_US_DEFAULT = 1000  # real time: poll the clock, never sleep (a HIL rig's dedicated core)
_PATHS = ("dbc", "log", "trace", "metrics", "plot")
RIG_FRAMES_PER_S = 3 * 1000 + 10  # two sensor frames and a torque a tick; FwStatus at 10 Hz
BUS_KWARG_RESERVED = ("interface", "channel", "bitrate", "bustype")  # options of their own
_BUS_KWARG_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
BusValue = int | float | bool | str
_BABBLE_BITS = frame_bits(BABBLE_DLC)[1]  # an 8-byte frame without stuff bits: 111 bits
# Fields that are the rig.run option of the same name, as given.
_SAME_AS_OPTION = (
    "bitrate", "dbc", "duration", "mode", "role", "watchdog", "spin_us", "start_timeout", "fault",
    "log", "trace", "metrics", "plot", "force", "quiet",
)  # fmt: skip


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
    fault : str or None
        The ``--fault`` spec as given (parsed once by `faults`).
    fault_stream : int
        Which random stream this process's fault injector draws from.
    latch : bool
        The supervisor latches FAULT (``--no-latch`` clears it).
    log, trace, metrics, plot : Path or None
        Outputs.
    force, quiet : bool
        Overwrite outputs; print nothing but errors.
    smc : SmcParams
        Controller parameters.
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
    force: bool = False
    quiet: bool = False
    smc: SmcParams = field(default_factory=SmcParams)

    def __post_init__(self) -> None:
        self._check()

    @property
    def cross_process(self) -> bool:
        """Every interface but python-can's in-process ``virtual`` reaches other processes."""
        return self.interface != "virtual"

    @property
    def faults(self) -> FaultSpec | None:
        """The parsed fault spec (validated at construction)."""
        return None if self.fault is None else parse_fault_spec(self.fault)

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
        self._check_faults()
        try:
            smc_init_q15(self.smc)
        except SmcParamError as e:
            raise ConfigError(f"controller parameters: {e}") from None

    def _check_outputs(self) -> None:
        if self.log is not None and self.log.suffix.lower() not in LOG_SUFFIXES:
            raise ConfigError(
                f"--log {self.log}: unknown log format {self.log.suffix!r}; "
                f"use one of {' '.join(LOG_SUFFIXES)}"
            )
        if self.plot is not None and self.plot.suffix.lower() != ".png":
            raise ConfigError(f"--plot {self.plot}: must end in .png")
        if self.role == "firmware" and (self.trace or self.plot):
            raise ConfigError("--trace and --plot record the plant; a firmware-only run has none")

    def _check_faults(self) -> None:
        if self.fault is None:
            return
        try:
            spec = parse_fault_spec(self.fault)
        except FaultSpecError as e:
            raise ConfigError(f"--fault: {e}") from None
        self._check_babble_rate(spec)
        if self.mode == "lockstep" and self.cross_process:
            # A lock-step firmware ticks when both links are fresh: a frame the plant drops
            # leaves it silent, and the plant could only wait out its answer timeout (wall
            # time, so not reproducible). In real time the plant injects both ways.
            raise ConfigError(
                "--fault in lock-step needs both nodes in one process (the virtual bus); "
                "against a firmware in another process or on a board use --mode realtime"
            )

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
    def from_args(cls, args: argparse.Namespace) -> "RunConfig":
        """The configuration of a parsed ``rig.run`` command line."""
        interface, channel = _resolve_bus(args.iface, args.interface, args.channel)
        smc = SmcParams(zeta=args.zeta, k_sw=args.k_sw, u_max=args.u_max, phi=args.phi)
        same: dict[str, Any] = {name: getattr(args, name) for name in _SAME_AS_OPTION}
        bus_kwargs = parse_bus_kwargs(args.bus_kwargs)
        return cls(
            interface=interface, channel=channel, bus_kwargs=bus_kwargs,
            latch=not args.no_latch, smc=smc, **same,
        )  # fmt: skip

    def for_child(self, metrics: Path) -> "RunConfig":
        """The firmware child's configuration: this one, as the firmware role.

        The parent owns the plant's outputs and the log; the child writes only its
        metrics. The parent's plant injects the faults both ways (as against any external
        firmware), so the child runs clean.
        """
        return dataclasses.replace(
            self, role="firmware", log=None, trace=None, plot=None, metrics=metrics,
            force=True, quiet=True, fault=None, fault_stream=1,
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
        d["bus_kwargs"] = tuple((k, v) for k, v in d["bus_kwargs"])
        return cls(smc=SmcParams(**smc), **d)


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


def _resolve_bus(
    iface: str | None, interface: str | None, channel: str | None
) -> tuple[str, str | None]:
    if iface:
        if interface and interface != "socketcan":
            raise ConfigError(f"--iface implies socketcan; drop -i {interface} or --iface")
        if channel and channel != iface:
            raise ConfigError("--iface is the channel; drop -c/--channel")
        return "socketcan", iface
    return interface or "virtual", channel
