"""The run configuration's sections: one frozen dataclass a scenario file's section,
each field a setting with its meaning, its option and its rule (`rig.hil.settings`).

A section checks its values when it is made (its fields' rules, or its own
``__post_init__`` where one check covers them: the controller's is the firmware's
`smc_init_q15`, the built-in checks' is `rig.analysis.verdict.Checks`); what spans
sections is `rig.hil.config.RunConfig`'s to check.
"""

__all__ = [
    "BUS_KWARG_RESERVED",
    "CAN_BITRATES",
    "KNOWN_METRICS",
    "LOG_SUFFIXES",
    "MODES",
    "RIG_FRAMES_PER_S",
    "ROLES",
    "SPIN_US_DEFAULT",
    "Bus",
    "BusValue",
    "Calibrate",
    "Controller",
    "Daq",
    "Expect",
    "Faults",
    "Live",
    "Outputs",
    "Plant",
    "Run",
    "Supervisor",
    "babble_bits",
    "frames_room",
]

import dataclasses
import difflib
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from firmware_model.params import SmcParamError, SmcParams
from firmware_model.smc_q15 import smc_init_q15
from firmware_model.xcp_map import MEASUREMENTS
from rig.analysis.verdict import (
    RUN_METRICS,
    SIMULATE_METRICS,
    Checks,
    Expectation,
    ExpectationError,
    parse_expectation,
)
from rig.hil import settings
from rig.hil.calibrate_spec import CalibrateSpecError, parse_entry
from rig.hil.clocks import PERIOD_NS
from rig.hil.fault_spec import BABBLE_DLC, FaultSpecError, parse_fault_spec
from rig.hil.live import LIVE_PORT, LiveError, check_group, parse_host_port
from rig.hil.logformats import WRITE_SUFFIXES, LogFormatError, log_format
from rig.hil.settings import ConfigError, Rule, Section, TypeProblem, setting
from rig.plant.physics import DT, STATE_NAMES, PlantParams
from rig.plant.simulator import PAPER_X0
from rig.wire.dbc import DBC_PATH
from rig.wire.frame_bits import frame_bits

LOG_SUFFIXES = WRITE_SUFFIXES  # and the text ones gzipped (rig.hil.logformats)
MODES = ("realtime", "lockstep")
ROLES = ("both", "plant", "firmware")
SPIN_US_DEFAULT = 1000  # real time: poll the clock, never sleep (a HIL rig's dedicated core)
KNOWN_METRICS = tuple(dict.fromkeys(RUN_METRICS + SIMULATE_METRICS))  # rig.run's and rig.simulate's
RIG_FRAMES_PER_S = 3 * 1000 + 10  # two sensor frames and a torque a tick; FwStatus at 10 Hz
BUS_KWARG_RESERVED = ("interface", "channel", "bitrate", "bustype")  # settings of their own
# The classic CAN bit rates (CiA 301's table, what SocketCAN's and the adapters' drivers
# set up), bit/s; a controller runs at no other.
CAN_BITRATES = (10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 800_000, 1_000_000)
_BUS_KWARG_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
BusValue = int | float | bool | str
_BABBLE_BITS = frame_bits(BABBLE_DLC)[1]  # an 8-byte frame without stuff bits: 111 bits
_TABLE1 = PlantParams()
_SMC = SmcParams()


def babble_bits() -> int:
    """Bits of an 8-byte frame on the wire at best (no stuff bits)."""
    return _BABBLE_BITS


def frames_room(bitrate: int) -> int:
    """Frames a second a ``bitrate`` bus carries beside the rig's own (negative: the
    rig's do not fit). Physics: at best (no stuff bits) a frame takes 111 bits, so the
    bus carries at most bitrate / 111 frames a second."""
    return bitrate // _BABBLE_BITS - RIG_FRAMES_PER_S


def _finite(v: Any) -> bool:
    return settings.is_finite_number(v)


_NONNEG = Rule.where("a finite number >= 0", lambda v: _finite(v) and v >= 0)
_POSITIVE = Rule.where("a finite number > 0", lambda v: _finite(v) and v > 0)
_EACH_NONNEG = Rule.where(
    "two finite numbers >= 0", lambda v: all(_finite(x) and x >= 0 for x in v)
)
_EACH_POSITIVE = Rule.where(
    "two finite numbers > 0", lambda v: all(_finite(x) and x > 0 for x in v)
)


def _one_of(choices: tuple[str, ...]) -> Rule:
    return Rule.where(f"one of {', '.join(choices)}", lambda v: v in choices)


def _between(lo: int, hi: int, unit: str = "") -> Rule:
    return Rule.where(f"an integer in {lo}..{hi}{unit}", lambda v: lo <= v <= hi)


def _each(parse: Callable[[Any], object]) -> Callable[[tuple[Any, ...]], object]:
    """A parser of a tuple from its entries' (a repeated option)."""
    return lambda v: [parse(x) for x in v]


def _x0_table(x0: tuple[float, ...]) -> dict[str, float]:
    return dict(zip(STATE_NAMES, x0, strict=True))


def _x0_parse(v: Any) -> tuple[float, ...]:
    """A table of some states (the others the paper's), as TOML gives it."""
    if not isinstance(v, dict):
        raise TypeProblem(f"must be a table of {', '.join(STATE_NAMES)}")
    for k in v:
        if k not in STATE_NAMES:
            raise TypeProblem(f"has unknown state {k!r}; known: {', '.join(STATE_NAMES)}")
    out = _x0_table(PAPER_X0)
    for k, x in v.items():
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise TypeProblem(f"state {k} must be a number")
        out[k] = float(x)
    return tuple(out.values())


@dataclass(frozen=True)
class Plant(Section):
    """``[plant]``: the simulated plant (Table 1 of the paper), its payload and its
    initial state."""

    NAME = "plant"
    b_eq: float = setting(_TABLE1.b_eq, help="equivalent viscous damping, N m s/rad", rule=_NONNEG)
    k_stiff: float = setting(_TABLE1.k_stiff, help="link stiffness, N m/rad", rule=_NONNEG)
    j_eq: tuple[float, float] = setting(
        _TABLE1.j_eq, help="equivalent joint inertias, link 1 and 2, kg m^2", rule=_EACH_POSITIVE
    )
    j_link: tuple[float, float] = setting(
        _TABLE1.j_link, help="link inertias, link 1 and 2, kg m^2", rule=_EACH_POSITIVE
    )
    payload: tuple[float, float] = setting(
        (0.0, 0.0),
        help="payload inertia at each link's tip, kg m^2, added to j_link (the "
        "controller's model does not know it)",
        rule=_EACH_NONNEG,
    )
    x0: tuple[float, ...] = setting(
        PAPER_X0,
        help=f"initial state, a table of {', '.join(STATE_NAMES)} (rad, rad/s); the "
        "states not given are the paper's",
        rule=Rule.where("finite numbers", lambda v: all(_finite(x) for x in v)),
        parse=_x0_parse,
        dump=_x0_table,
    )

    @property
    def params(self) -> PlantParams:
        """The plant as simulated: Table 1 with the payloads added to the link inertias."""
        j, pay = self.j_link, self.payload
        return PlantParams(self.b_eq, self.k_stiff, self.j_eq, (j[0] + pay[0], j[1] + pay[1]))


_BY_FIRMWARE = "accepted by the firmware's smc_init_q15 (> 0; b_eq, k_stiff >= 0; in Q15 range)"


@dataclass(frozen=True)
class Controller(Section):
    """``[controller]``: the sliding-mode controller's parameters (its plant model is
    Table 1's; the simulated plant is ``[plant]``). The firmware's own check
    (`smc_init_q15`) is the one that validates them."""

    NAME = "controller"
    zeta: float = setting(
        _SMC.zeta, help="surface slope, 1/s", option=("--zeta",), valid=_BY_FIRMWARE
    )
    k_sw: float = setting(
        _SMC.k_sw, help="switching gain K, N m", option=("--k-sw",), valid=_BY_FIRMWARE
    )
    u_max: float = setting(
        _SMC.u_max, help="actuator limit, N m", option=("--u-max",), valid=_BY_FIRMWARE
    )
    phi: float | None = setting(
        _SMC.phi,
        help="boundary-layer width, rad/s (none: sgn(S))",
        option=("--phi",),
        valid=_BY_FIRMWARE,
    )
    b_eq: float = setting(
        _SMC.b_eq, help="the model's viscous damping, N m s/rad", valid=_BY_FIRMWARE
    )
    k_stiff: float = setting(
        _SMC.k_stiff, help="the model's link stiffness, N m/rad", valid=_BY_FIRMWARE
    )
    j_eq: tuple[float, float] = setting(
        _SMC.j_eq, help="the model's joint inertias, kg m^2", valid=_BY_FIRMWARE
    )

    def __post_init__(self) -> None:
        try:
            smc_init_q15(self.params)
        except (SmcParamError, TypeError) as e:
            text = str(e)
            named = text.split(" ", 1)[0].split("[", 1)[0] in {f.name for f in _fields(self)}
            raise ConfigError(f"controller.{text}" if named else f"controller: {text}") from None

    @property
    def params(self) -> SmcParams:
        """The firmware's parameter set."""
        return SmcParams(
            zeta=self.zeta, k_sw=self.k_sw, b_eq=self.b_eq, k_stiff=self.k_stiff,
            j_eq=self.j_eq, u_max=self.u_max, phi=self.phi,
        )  # fmt: skip


def _fields(obj: Any) -> tuple[dataclasses.Field[Any], ...]:
    return dataclasses.fields(obj)


@dataclass(frozen=True)
class Supervisor(Section):
    """``[supervisor]``: the firmware's watchdog and latch."""

    NAME = "supervisor"
    watchdog: int = setting(
        3, help="ticks without a frame on a link before FAULT (also the plant driver's)",
        option=("--watchdog",), rule=_between(1, 255, " ticks"),
    )  # fmt: skip
    latch: bool = setting(
        True, help="FAULT holds until reset (false: it clears after good frames)",
        option=("--latch",), any_value="either way is a run",
    )  # fmt: skip


def _positive(v: Any) -> bool:
    return _finite(v) and v > 0


def _one_tick(v: Any) -> bool:
    return _finite(v) and round(v / DT) >= 1


@dataclass(frozen=True)
class Run(Section):
    """``[run]``: how long, in which mode, as which role."""

    NAME = "run"
    mode: str = setting(
        "realtime", help="realtime (a wall clock) or lockstep (simulated time)",
        option=("--mode",), rule=_one_of(MODES),
    )  # fmt: skip
    role: str = setting(
        "both", help="both, or the plant or the firmware alone (a peer in another process)",
        option=("--role",), rule=_one_of(ROLES),
    )  # fmt: skip
    duration: float = setting(
        15.0, help="run length, s", option=("--duration",),
        rule=Rule.where(f"a number of s, at least one tick ({DT:g})", _one_tick),
    )  # fmt: skip
    seed: int = setting(
        0, help="seed of the fault injection when the fault spec gives none",
        option=("--seed",), rule=Rule.where("an integer >= 0", lambda v: v >= 0),
    )  # fmt: skip
    spin_us: int = setting(
        SPIN_US_DEFAULT,
        help="real time only: poll the clock for the last US before each deadline "
        f"({SPIN_US_DEFAULT}: the whole period; 0: sleep), us",
        option=("--spin-us",), rule=_between(0, PERIOD_NS // 1000, " us"),
    )  # fmt: skip
    start_timeout: float = setting(
        30.0, help="plant: repeat START until a firmware answers, this long at most, s",
        option=("--start-timeout",), rule=Rule.where("a number of s > 0", _positive),
    )  # fmt: skip
    fault_stream: int = setting(
        0, help="which random stream this process's fault injector draws from (the "
        "firmware child's is 1)", toml=False, any_value="internal: set for the child only",
    )  # fmt: skip


def _interface_problem(v: str) -> str | None:
    from can.interfaces import VALID_INTERFACES

    if v in VALID_INTERFACES:
        return None
    close = difflib.get_close_matches(v, sorted(VALID_INTERFACES), n=3)
    hint = f"close: {', '.join(close)}; " if close else ""
    return (
        f"must be an interface python-can knows ({hint}e.g. virtual, socketcan, "
        "udp_multicast, pcan, kvaser, vector, slcan; all: can.interfaces.VALID_INTERFACES)"
    )


def _bitrate_problem(v: int) -> str | None:
    if v not in CAN_BITRATES:
        rates = ", ".join(str(r) for r in CAN_BITRATES)
        return f"must be a CAN bit rate, one of {rates} bit/s"
    if frames_room(v) < 0:
        need = RIG_FRAMES_PER_S * _BABBLE_BITS
        return (
            f"the rig's own {RIG_FRAMES_PER_S} frames/s need at least {need} bit/s "
            f"({_BABBLE_BITS}-bit frames at best); give 500000 or more"
        )
    return None


def _kwargs_problem(items: tuple[tuple[str, BusValue], ...]) -> str | None:
    for key, value in items:
        if not isinstance(key, str) or not _BUS_KWARG_KEY.fullmatch(key):
            return f"key {key!r}: a key is a Python name, e.g. port=43114"
        if key in BUS_KWARG_RESERVED:
            return f"key {key}: it is a setting of its own (bus.{key}); give -i, -c or -b"
        if not isinstance(value, int | float | str):  # bool is an int
            return f"key {key}: {value!r} is not a number, bool or text"
    return None


def _kwargs_parse(v: Any) -> tuple[tuple[str, BusValue], ...]:
    if not isinstance(v, dict):
        raise TypeProblem("must be a table of can.Bus arguments, e.g. {port = 43114}")
    for k, x in v.items():
        if not isinstance(x, int | float | str):  # bool is an int
            raise TypeProblem(f"key {k!r} must be a number, a bool or a string")
    return tuple(sorted(v.items()))


@dataclass(frozen=True)
class Bus(Section):
    """``[bus]``: the python-can bus and the wire contract."""

    NAME = "bus"
    interface: str = setting(
        "virtual", help="python-can interface (--iface X: socketcan, channel X)",
        option=("-i", "--interface"), rule=Rule("a python-can interface", _interface_problem),
    )  # fmt: skip
    channel: str | None = setting(
        None, help="interface channel (virtual: tlfm)", option=("-c", "--channel"),
        any_value="each driver names its channels; opening the bus checks it",
    )  # fmt: skip
    bitrate: int = setting(
        1_000_000, help="bus bit rate, bit/s", option=("-b", "--bitrate"),
        rule=Rule("a CAN bit rate the rig's frames fit in (500000, 800000, 1000000)",
                  _bitrate_problem),
    )  # fmt: skip
    kwargs: tuple[tuple[str, BusValue], ...] = setting(
        (), help="more can.Bus arguments for the driver, e.g. port=43114 fd=True",
        option=("--bus-kwargs",), rule=Rule("Python names, not the bus's own settings",
                                            _kwargs_problem),
        parse=_kwargs_parse, dump=dict,
    )  # fmt: skip
    dbc: Path = setting(
        DBC_PATH, help="the DBC checked against the codec at start-up", option=("--dbc",),
        rule=Rule.where("an existing file", lambda v: v.is_file()), omit=(DBC_PATH,),
    )  # fmt: skip

    @property
    def cross_process(self) -> bool:
        """Every interface but python-can's in-process ``virtual`` reaches other processes."""
        return self.interface != "virtual"


@dataclass(frozen=True)
class Faults(Section):
    """``[faults]``: bus faults injected by the plant (``[[faults.outage]]`` windows
    are read into ``spec``)."""

    NAME = "faults"
    spec: str | None = setting(
        None,
        help="inject bus faults, e.g. drop=0.05,corrupt=0.01,delay=2ms,outage=5.0s+0.2s,seed=7",
        option=("--fault",),
        rule=Rule.parses("a --fault spec (docs/faults)", parse_fault_spec, FaultSpecError),
    )


@dataclass(frozen=True)
class Calibrate(Section):
    """``[calibrate]``: gain changes scheduled at ticks, which the rig's XCP master
    downloads to the firmware in lock-step (``rig.simulate``: swapped in offline). A
    scenario file gives them as ``[[calibrate]]`` tables (``at`` and the settings)."""

    NAME = "calibrate"
    schedule: tuple[str, ...] = setting(
        (), help="at a run time, a controller setting's new value: SETTING=VALUE@TIME, e.g. "
        "controller.zeta=0.2@5s (repeat it; the entries of one time are one gain set)",
        option=("--calibrate",),
        rule=Rule.parses("SETTING=VALUE@TIME, a scalar controller setting on a tick",
                         _each(parse_entry), CalibrateSpecError),
    )  # fmt: skip


_ANY_PATH = "any path; the run checks it can write there when it starts (exists: --force)"


@dataclass(frozen=True)
class Outputs(Section):
    """``[outputs]``: the files a run writes (``report``, ``force`` and ``quiet``: the
    command line's only)."""

    NAME = "outputs"
    trace: Path | None = setting(
        None, help="per-tick CSV, the columns of rig.simulate", option=("--trace",),
        any_value=_ANY_PATH,
    )  # fmt: skip
    log: Path | None = setting(
        None, help="CAN log, by extension: .asc .blf .csv .log .trc .mf4 (asammdf); .asc.gz etc.",
        option=("--log",),
        rule=Rule.parses("a log format's extension", log_format, LogFormatError),
    )  # fmt: skip
    metrics: Path | None = setting(
        None, help="metrics JSON", option=("--metrics",), any_value=_ANY_PATH
    )
    plot: Path | None = setting(
        None, help="PNG like the paper's figures 1 and 2", option=("--plot",),
        rule=Rule.where("a .png file", lambda v: v.suffix.lower() == ".png"),
    )  # fmt: skip
    junit: Path | None = setting(
        None, help="JUnit XML of the verdict, a case a check", option=("--junit",),
        any_value=_ANY_PATH,
    )  # fmt: skip
    daq: Path | None = setting(
        None, help="MF4 file of the DAQ list's values, every tick (asammdf: the mf4 extra); "
        "needs --measure", option=("--daq",),
        rule=Rule.where("an .mf4 file", lambda v: v.suffix.lower() == ".mf4"),
    )  # fmt: skip
    report: Path | None = setting(
        None, help="folder for the run's plots (signals, phase plane, timing) and metrics JSON",
        option=("--report",), toml=False, any_value=_ANY_PATH,
    )  # fmt: skip
    force: bool = setting(
        False, help="overwrite existing output files", option=("--force",), toml=False,
        any_value="either way",
    )  # fmt: skip
    quiet: bool = setting(
        False, help="no status line and no summary", option=("--quiet",), toml=False,
        any_value="either way",
    )  # fmt: skip


def _measure_problem(v: tuple[str, ...]) -> str | None:
    known = [m.name for m in MEASUREMENTS]
    for name in v:
        if name not in known:
            close = difflib.get_close_matches(name, known, n=3)
            hint = f"close: {', '.join(close)}; " if close else ""
            return f"{name} is no measurement of the firmware ({hint}all: docs/xcp.md)"
    if len(set(v)) != len(v):
        return "names a measurement twice"
    return None


@dataclass(frozen=True)
class Daq(Section):
    """``[daq]``: the measurements the rig's XCP master records every tick with a DAQ
    list on event 0 (the control tick), to ``outputs.daq`` (none: counted in the
    metrics only)."""

    NAME = "daq"
    measure: tuple[str, ...] = setting(
        (), help="measurements of the firmware (firmware_model.xcp_map), e.g. s1 u_eq1 u1",
        option=("--measure",), rule=Rule("measurements of the firmware's map", _measure_problem),
    )  # fmt: skip


@dataclass(frozen=True)
class Live(Section):
    """The live view (the command line's and the API's only; no TOML section)."""

    NAME = "live"
    group: str | None = setting(
        None,
        help="publish every frame on python-can's udp_multicast group (--live alone: "
        "python-can's, which `python -m can.viewer -i udp_multicast` watches)",
        option=("--live",), toml=False,
        rule=Rule.parses("a multicast group", check_group, LiveError),
    )  # fmt: skip
    port: int = setting(
        LIVE_PORT, help="the live view's UDP port", option=("--live-port",), toml=False,
        rule=_between(1, 65535),
    )  # fmt: skip
    plotjuggler: str | None = setting(
        None, help="HOST:PORT that receives each trace row as JSON over UDP",
        option=("--plotjuggler",), toml=False,
        rule=Rule.parses("HOST:PORT", parse_host_port, ValueError),
    )  # fmt: skip


@dataclass(frozen=True)
class Expect(Checks, Section):
    """``[expect]``: the verdict. ``checks`` are expectations ``NAME OP NUMBER`` on the
    metrics (the command line's ``--expect`` adds to them); the other keys turn on the
    built-in checks (`rig.analysis.verdict.Checks`, which checks them)."""

    NAME = "expect"
    checks: tuple[str, ...] = setting(
        (), help="expectations on the metrics, e.g. 'theta1_final < 0.02' (OP: < <= > >= "
        "== !=); --expect adds to them", option=("--expect",),
        rule=Rule.parses("NAME OP NUMBER on a known metric",
                         _each(lambda text: parse_expectation(text, KNOWN_METRICS)),
                         ExpectationError),
    )  # fmt: skip

    def __post_init__(self) -> None:
        try:
            Checks.__post_init__(self)
        except ExpectationError as e:
            raise ConfigError(str(e)) from None
        Section.__post_init__(self)

    def expectations(self, known: tuple[str, ...] = RUN_METRICS) -> list[Expectation]:
        """The built-in checks that are on, then the expectations, parsed against the
        metrics of the entry that judges them (ExpectationError names an unknown one)."""
        return Checks.expectations(self) + [parse_expectation(e, known) for e in self.checks]
