"""The ``--fault`` grammar: `FaultSpec` (what to inject), its parser and its printer.

`parse_fault_spec` reads the ``--fault`` text (``drop=0.05,delay=2ms,...``) into a
checked `FaultSpec`, with a one-line `FaultSpecError` naming the first bad item;
`format_fault_spec` prints it back. `rig.hil.buses.FaultyBus` applies a spec to a
bus's frames and `rig.hil.fault_report` reports what it did.
"""

__all__ = [
    "BABBLE_DLC",
    "FAULT_KINDS",
    "FaultSpec",
    "FaultSpecError",
    "format_fault_spec",
    "parse_fault_spec",
]

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from typing import Any

FAULT_KINDS = ("drop", "duplicate", "corrupt", "delay", "reorder", "outage", "babble")
BABBLE_HZ_MAX = 1_000_000  # one frame per microsecond: far beyond any CAN bus; catches typos
STD_ID_MAX = 0x7FF
BABBLE_DLC = 8


class FaultSpecError(ValueError):
    """A fault spec that cannot be used; the message is one line naming the bad item."""


def _is_real(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True)
class FaultSpec:
    """What `FaultyBus` does to the frames through it. The default injects nothing.

    Attributes
    ----------
    drop : float
        Probability, per frame sent, that it is lost.
    duplicate : float
        Probability, per frame sent, that a second copy follows it.
    corrupt : float
        Probability, per frame sent, that exactly one random bit of its data
        is flipped (a single-bit error; frames without data are left alone).
    delay_s : float
        Fixed extra latency, s of the clock, >= 0.
    jitter_s : float
        Extra latency drawn uniformly from [0, jitter_s] per frame, s, >= 0.
    reorder : float
        Probability, per frame sent, that it is held back and sent right
        after the next frame.
    outages : tuple of (start_s, length_s)
        Windows [start, start + length) of the clock in which every frame is
        lost, both directions. start >= 0, length > 0.
    babble_id : int or None
        11-bit ID of a babbling node that floods the receive path.
    babble_hz : float
        Its rate, frames/s: > 0 exactly when ``babble_id`` is set.
    seed : int
        Seed of every random draw, >= 0.
    """

    drop: float = 0
    duplicate: float = 0
    corrupt: float = 0
    delay_s: float = 0
    jitter_s: float = 0
    reorder: float = 0
    outages: tuple[tuple[float, float], ...] = ()
    babble_id: int | None = None
    babble_hz: float = 0
    seed: int = 0

    def __post_init__(self) -> None:
        self._check_rates()
        object.__setattr__(self, "outages", _checked_outages(self.outages))
        _check_babble(self.babble_id, self.babble_hz)
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise FaultSpecError(f"FaultSpec.seed = {self.seed!r}: must be an integer >= 0")

    def _check_rates(self) -> None:
        for name in ("drop", "duplicate", "corrupt", "reorder"):
            p = getattr(self, name)
            if not _is_real(p) or not 0 <= p <= 1:
                raise FaultSpecError(f"FaultSpec.{name} = {p!r}: must be a probability in [0, 1]")
        for name in ("delay_s", "jitter_s"):
            t = getattr(self, name)
            if not _is_real(t) or t < 0:
                raise FaultSpecError(f"FaultSpec.{name} = {t!r}: must be a time >= 0, s")


def _checked_outages(
    given: tuple[tuple[float, float], ...],
) -> tuple[tuple[float, float], ...]:
    # Checked at run time too: a FaultSpec may be built by hand with anything in it.
    try:
        outages = tuple((start, length) for start, length in given)
    except (TypeError, ValueError):
        raise FaultSpecError(
            f"FaultSpec.outages = {given!r}: must be (start_s, length_s) pairs"
        ) from None
    for start, length in outages:
        if not (_is_real(start) and _is_real(length) and start >= 0 and length > 0):
            raise FaultSpecError(
                f"FaultSpec.outages has ({start!r}, {length!r}): needs start >= 0 and length > 0, s"
            )
    return outages


def _check_babble(bid: int | None, hz: float) -> None:
    if bid is not None and (
        not isinstance(bid, int) or isinstance(bid, bool) or not 0 <= bid <= STD_ID_MAX
    ):
        raise FaultSpecError(f"FaultSpec.babble_id = {bid!r}: must be an 11-bit ID or None")
    if not _is_real(hz) or not 0 <= hz <= BABBLE_HZ_MAX:
        raise FaultSpecError(
            f"FaultSpec.babble_hz = {hz!r}: must be in [0, {BABBLE_HZ_MAX}] frames/s"
        )
    if (bid is None) != (hz == 0):
        raise FaultSpecError(
            f"FaultSpec.babble_id = {bid!r}, babble_hz = {hz!r}: "
            "give both (an ID and a rate > 0) or neither"
        )


# -- parsing -------------------------------------------------------------------------------


class _Bad(Exception):
    """Raised by an item parser; the caller wraps it into the one-line FaultSpecError."""


_NUM = r"(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?"
_TIME_RE = re.compile(rf"({_NUM})(s|ms|us|µs)?")
_TIME_SCALE = {None: Decimal(1), "s": Decimal(1), "ms": Decimal(1000), "us": Decimal(10**6)}
_TIME_SCALE["µs"] = _TIME_SCALE["us"]
_TIME_NEED = "a time >= 0 with unit s, ms or us (a bare number is s)"


def _parse_prob(text: str) -> float:
    try:
        p = float(text)
    except ValueError:
        raise _Bad from None
    if not 0 <= p <= 1:  # also rejects nan
        raise _Bad
    return p


def _parse_time(text: str) -> float:
    m = _TIME_RE.fullmatch(text)
    if m is None:
        raise _Bad
    try:
        # Decimal, then one rounding: "500us" is exactly the float 0.0005.
        t = float(Decimal(m.group(1)) / _TIME_SCALE[m.group(2)])
    except InvalidOperation:
        raise _Bad from None
    if not math.isfinite(t):
        raise _Bad
    return t


def _parse_outage(text: str) -> tuple[float, float]:
    start, plus, length = text.partition("+")
    if not plus:
        raise _Bad
    s = _parse_time(start.strip())
    n = _parse_time(length.strip())
    if n <= 0:
        raise _Bad
    return s, n


def _parse_babble(text: str) -> tuple[int, float]:
    ident, at, rate = text.partition("@")
    if not at:
        raise _Bad
    try:
        can_id = int(ident.strip(), 0)
        hz = float(rate.strip())
    except ValueError:
        raise _Bad from None
    if not 0 <= can_id <= STD_ID_MAX or not 0 < hz <= BABBLE_HZ_MAX:  # also rejects nan
        raise _Bad
    return can_id, hz


def _parse_seed(text: str) -> int:
    if not text.isascii() or not text.isdigit():
        raise _Bad
    return int(text)


# key: (FaultSpec field, parser, what the value must be, example item)
_KEYS: dict[str, tuple[str, Callable[[str], Any], str, str]] = {
    "drop": ("drop", _parse_prob, "a probability in [0, 1]", "drop=0.05"),
    "dup": ("duplicate", _parse_prob, "a probability in [0, 1]", "dup=0.01"),
    "duplicate": ("duplicate", _parse_prob, "a probability in [0, 1]", "duplicate=0.01"),
    "corrupt": ("corrupt", _parse_prob, "a probability in [0, 1]", "corrupt=0.01"),
    "delay": ("delay_s", _parse_time, _TIME_NEED, "delay=2ms"),
    "jitter": ("jitter_s", _parse_time, _TIME_NEED, "jitter=500us"),
    "reorder": ("reorder", _parse_prob, "a probability in [0, 1]", "reorder=0.01"),
    "outage": (
        "outages",
        _parse_outage,
        "START+LENGTH, times in s, ms or us, LENGTH > 0",
        "outage=5.0s+0.2s",
    ),
    "babble": (
        "babble",
        _parse_babble,
        f"ID@HZ: an 11-bit ID (hex 0x.. or decimal) and a rate 0 < HZ <= {BABBLE_HZ_MAX}",
        "babble=0x123@2000",
    ),
    "seed": ("seed", _parse_seed, "an integer >= 0", "seed=7"),
}
_KNOWN = "drop, dup (or duplicate), corrupt, delay, jitter, reorder, outage, babble, seed"


def parse_fault_spec(text: str) -> FaultSpec:
    """Read a ``--fault`` spec such as ``drop=0.05,delay=2ms,outage=5s+0.2s,seed=7``.

    Parameters
    ----------
    text : str
        Comma-separated ``key=value`` items: ``drop``, ``dup`` (``duplicate``),
        ``corrupt``, ``reorder`` take a probability in [0, 1]; ``delay`` and
        ``jitter`` a time; ``outage=START+LENGTH`` (times; may repeat);
        ``babble=ID@HZ`` (11-bit ID, hex ``0x..`` or decimal, rate in frames/s);
        ``seed`` an integer >= 0. Times take ``s``, ``ms`` or ``us`` (bare: s).
        Whitespace around items is ignored; an empty text is no faults.

    Returns
    -------
    FaultSpec

    Raises
    ------
    FaultSpecError
        One line naming the first bad item and the expected form, e.g.
        ``fault spec item 'drop=abc': drop needs a probability in [0, 1], e.g. drop=0.05``.
    """
    if not text.strip():
        return FaultSpec()
    fields: dict[str, Any] = {}
    outages: list[tuple[float, float]] = []
    seen: set[str] = set()
    for raw in text.split(","):
        item = raw.strip()
        key, eq, value = item.partition("=")
        key = key.strip()
        value = value.strip()
        where = f"fault spec item {item!r}"
        if not item:
            raise FaultSpecError(
                f"{where}: empty item; give key=value items separated by commas, "
                "e.g. drop=0.05,delay=2ms"
            )
        entry = _KEYS.get(key)
        if entry is None:
            raise FaultSpecError(f"{where}: unknown key {key!r}; known keys: {_KNOWN}")
        field, parse, need, example = entry
        if not eq or not value:
            raise FaultSpecError(f"{where}: {key} needs {need}, e.g. {example}")
        if field in seen and field != "outages":
            raise FaultSpecError(f"{where}: {key} given twice; only outage may repeat")
        seen.add(field)
        try:
            parsed = parse(value)
        except _Bad:
            raise FaultSpecError(f"{where}: {key} needs {need}, e.g. {example}") from None
        if field == "outages":
            outages.append(parsed)
        elif field == "babble":
            fields["babble_id"], fields["babble_hz"] = parsed
        else:
            fields[field] = parsed
    return FaultSpec(outages=tuple(outages), **fields)


def format_fault_spec(spec: FaultSpec) -> str:
    """The spec as ``parse_fault_spec`` text (defaults left out): parse(format(s)) == s."""
    items = []
    for key, name in (("drop", "drop"), ("dup", "duplicate"), ("corrupt", "corrupt")):
        if getattr(spec, name):
            items.append(f"{key}={getattr(spec, name)!r}")
    if spec.delay_s:
        items.append(f"delay={float(spec.delay_s)!r}s")
    if spec.jitter_s:
        items.append(f"jitter={float(spec.jitter_s)!r}s")
    if spec.reorder:
        items.append(f"reorder={spec.reorder!r}")
    for start, length in spec.outages:
        items.append(f"outage={float(start)!r}s+{float(length)!r}s")
    if spec.babble_id is not None:
        items.append(f"babble=0x{spec.babble_id:03X}@{float(spec.babble_hz)!r}")
    if spec.seed:
        items.append(f"seed={spec.seed}")
    return ",".join(items)
