"""The run configuration: built and validated once, then handed whole to every role.

``rig.run`` builds a `RunConfig` from its command line (`RunConfig.from_args`);
the role runners take it; a firmware child process receives it serialized
(`RunConfig.to_json` / `RunConfig.from_json`), never a hand-built argument
list, so an option cannot be forgotten on its way to the child.
"""

__all__ = [
    "LOG_SUFFIXES",
    "MODES",
    "RIG_FRAMES_PER_S",
    "ROLES",
    "SPIN_US_DEFAULT",
    "ConfigError",
    "RunConfig",
]

import argparse
import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_model.params import SmcParamError, SmcParams
from firmware_model.smc_q15 import smc_init_q15
from rig.hil.faults import BABBLE_DLC, FaultSpec, FaultSpecError, parse_fault_spec
from rig.hil.live import LIVE_PORT, LiveError, check_group, parse_host_port
from rig.hil.logformats import WRITE_SUFFIXES, LogFormatError, log_format
from rig.hil.loop import PERIOD_NS
from rig.wire.busload import frame_bits
from rig.wire.dbc import DBC_PATH

LOG_SUFFIXES = WRITE_SUFFIXES  # and the text ones gzipped (rig.hil.logformats)
MODES = ("realtime", "lockstep")
ROLES = ("both", "plant", "firmware")
SPIN_US_DEFAULT = 1000  # real time: poll the clock, never sleep (a HIL rig's dedicated core)
_PATHS = ("dbc", "log", "trace", "metrics", "plot", "report")
RIG_FRAMES_PER_S = 3 * 1000 + 10  # two sensor frames and a torque a tick; FwStatus at 10 Hz
_BABBLE_BITS = frame_bits(BABBLE_DLC)[1]  # an 8-byte frame without stuff bits: 111 bits
# Fields that are the rig.run option of the same name, as given.
_SAME_AS_OPTION = (
    "bitrate", "dbc", "duration", "mode", "role", "watchdog", "spin_us", "start_timeout", "fault",
    "log", "trace", "metrics", "plot", "force", "quiet", "report", "live", "live_port",
    "plotjuggler",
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
    """

    interface: str = "virtual"
    channel: str | None = None
    bitrate: int = 1_000_000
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
    def from_args(cls, args: argparse.Namespace) -> "RunConfig":
        """The configuration of a parsed ``rig.run`` command line."""
        interface, channel = _resolve_bus(args.iface, args.interface, args.channel)
        smc = SmcParams(zeta=args.zeta, k_sw=args.k_sw, u_max=args.u_max, phi=args.phi)
        same: dict[str, Any] = {name: getattr(args, name) for name in _SAME_AS_OPTION}
        return cls(interface=interface, channel=channel, latch=not args.no_latch, smc=smc, **same)

    def for_child(self, metrics: Path) -> "RunConfig":
        """The firmware child's configuration: this one, as the firmware role.

        The parent owns the plant's outputs and the log; the child writes only its
        metrics. The parent's plant injects the faults both ways (as against any external
        firmware), so the child runs clean.
        """
        return dataclasses.replace(
            self, role="firmware", log=None, trace=None, plot=None, report=None, metrics=metrics,
            live=None, plotjuggler=None,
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
        return cls(smc=SmcParams(**smc), **d)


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
